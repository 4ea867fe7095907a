"""Models, checkpoints and network features (docs/spec.md §7–§8)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from da2_tasks.grasps.gripper import load_gripper  # noqa: E402
from da2_tasks.learning import checkpoint, features, model  # noqa: E402


def _meta(config: model.ModelConfig) -> checkpoint.CheckpointMeta:
    return checkpoint.CheckpointMeta(
        model_id="test",
        model_config=config,
        threshold_medium=0.6,
        threshold_good=0.7,
        msv_max=0.02,
        scale_m=0.5,
        voxel_size_m=0.003,
        points_per_gripper=32,
        gripper="robotiq_2f85",
        split_hash="abc",
    )


def _random_poses(generator: torch.Generator, count: int) -> torch.Tensor:
    """(count, 4, 4) rigid T_canonical_tcp: random rotations (QR), positions within 0.3 m."""
    q, r = torch.linalg.qr(torch.randn(count, 3, 3, generator=generator, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r, dim1=1, dim2=2))[:, None, :]
    q[:, :, 2] *= torch.sign(torch.linalg.det(q))[:, None]  # proper rotations
    pose = torch.eye(4, dtype=torch.float64).repeat(count, 1, 1)
    pose[:, :3, :3] = q
    pose[:, :3, 3] = 0.3 * torch.randn(count, 3, generator=generator, dtype=torch.float64)
    return pose.float()


def _pair_batch(count: int = 16, n: int = 64, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    a = torch.randn(count, n, 3, generator=generator)
    b = torch.randn(count, n, 3, generator=generator)
    return a, b, _random_poses(generator, count), _random_poses(generator, count)


@pytest.mark.parametrize("kind", model.MODEL_KINDS)
@pytest.mark.parametrize("size", ["tiny", "paper"])
def test_shapes_and_log_softmax(kind, size):
    config = model.tiny_config(kind) if size == "tiny" else model.paper_config(kind)
    net = model.build_model(config).eval()
    a, b, pose_a, pose_b = _pair_batch(5, 40)
    log_probs, success = net.outputs(a, b, pose_a, pose_b)
    assert log_probs.shape == (5, 3)
    assert torch.allclose(log_probs.exp().sum(1), torch.ones(5), atol=1e-5)
    assert (success is not None) == config.has_success == (kind == "posed")
    if success is not None:
        assert success.shape == (5,) and torch.isfinite(success).all()
    if kind != "paper":
        assert net.encode(a, pose_a).shape[0] == 5


def test_parameter_counts_match_spec():
    # docs/spec.md §8 and docs/learning.md: paper ~0.8 M, siamese ~0.73 M, tiny siamese ~53 k,
    # posed ~0.95 M (tiny ~82 k)
    count = lambda config: model.count_parameters(model.build_model(config))  # noqa: E731
    assert 0.78e6 < count(model.paper_config("paper")) < 0.82e6
    assert 0.72e6 < count(model.paper_config()) < 0.75e6
    assert 50e3 < count(model.tiny_config()) < 56e3
    assert 0.93e6 < count(model.paper_config("posed")) < 0.97e6
    assert 80e3 < count(model.tiny_config("posed")) < 85e3


@pytest.mark.parametrize("kind", model.MODEL_KINDS)
def test_every_model_is_exactly_swap_invariant(kind):
    """Swapping the two grippers (crops and poses) gives the same outputs: bit for bit for
    siamese and posed (their fusion is symmetric), to 1e-6 for paper (max over the union)."""
    torch.manual_seed(0)
    net = model.build_model(model.tiny_config(kind)).eval()
    a, b, pose_a, pose_b = _pair_batch()
    forward, forward_success = net.outputs(a, b, pose_a, pose_b)
    swapped, swapped_success = net.outputs(b, a, pose_b, pose_a)
    assert torch.allclose(forward, swapped, atol=1e-6, rtol=0)
    if kind != "paper":
        assert torch.equal(forward, swapped)
        f_a, f_b = net.encode(a, pose_a), net.encode(b, pose_b)
        assert torch.equal(net.head_outputs(f_a, f_b, pose_a, pose_b)[0], forward)
    if kind == "posed":
        assert torch.equal(forward_success, swapped_success)
        # and not a constant: another pose of one gripper changes the output
        other = net.outputs(a, b, pose_b, pose_b)[1]
        assert not torch.allclose(other, forward_success)


def test_posed_pair_features_are_swap_safe_and_mean_what_they_say():
    generator = torch.Generator().manual_seed(3)
    pose_a, pose_b = _random_poses(generator, 32), _random_poses(generator, 32)
    features_ab = model.pair_features(pose_a, pose_b, 0.5)
    assert features_ab.shape == (32, model.PAIR_FEATURES)
    assert torch.equal(features_ab, model.pair_features(pose_b, pose_a, 0.5))
    t_a, t_b = pose_a[:, :3, 3].double(), pose_b[:, :3, 3].double()
    assert torch.allclose(features_ab[:, 0].double(), (t_a - t_b).norm(dim=1) / 0.5, atol=1e-5)
    # the closest point of the grasp line to the origin is on the line, orthogonal to it
    closest = features_ab[:, 5:8].double() * 0.5
    u = (t_a - t_b) / (t_a - t_b).norm(dim=1, keepdim=True)
    assert torch.allclose((closest * u).sum(1), torch.zeros(32, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(
        torch.linalg.cross(closest - t_b, u).norm(dim=1),
        torch.zeros(32, dtype=torch.float64),
        atol=1e-5,
    )


def test_posed_crop_is_in_the_tcp_frame_so_a_yaw_of_the_scene_leaves_it():
    """Turning the scene (points and poses by one yaw) leaves the TCP-frame crops and the pair
    token's yaw-free parts unchanged: what the posed encoder sees does not depend on the
    canonical frame's arbitrary x axis."""
    a, _, pose_a, pose_b = _pair_batch(8, 32, seed=5)
    angle = torch.tensor(0.7)
    turn = torch.eye(4).repeat(8, 1, 1)
    turn[:, 0, 0], turn[:, 0, 1] = torch.cos(angle), -torch.sin(angle)
    turn[:, 1, 0], turn[:, 1, 1] = torch.sin(angle), torch.cos(angle)
    turned_points = a @ turn[0, :3, :3].T
    local = model.tcp_crop(a, pose_a, 0.5)
    assert torch.allclose(model.tcp_crop(turned_points, turn @ pose_a, 0.5), local, atol=1e-5)
    # a point at the TCP lands at the origin, one along the closing axis on +x
    tcp = (pose_a[:, :3, 3] / 0.5)[:, None, :]
    axis = pose_a[:, :3, 0][:, None, :]
    at = model.tcp_crop(torch.cat([tcp, tcp + axis], dim=1), pose_a, 0.5)
    assert torch.allclose(at[:, 0], torch.zeros(8, 3), atol=1e-5)
    assert torch.allclose(at[:, 1], torch.tensor([1.0, 0.0, 0.0]).expand(8, 3), atol=1e-5)
    features_ab = model.pair_features(pose_a, pose_b, 0.5)
    turned = model.pair_features(turn @ pose_a, turn @ pose_b, 0.5)
    for column in (0, 1, 4, 7, 8, 9, 10):  # distance, tilt, heights, alignments
        assert torch.allclose(features_ab[:, column], turned[:, column], atol=1e-5), column


def test_posed_needs_poses_and_old_configs_keep_their_dict():
    net = model.build_model(model.tiny_config("posed")).eval()
    a, b, _, _ = _pair_batch(2, 8)
    with pytest.raises(ValueError, match="poses"):
        net.outputs(a, b)
    # a siamese or paper config's dict is that of the versions before posed (checkpoints and
    # exports unchanged) and round-trips; a posed one keeps its token widths and scale
    assert set(model.tiny_config().to_dict()) == {
        "kind",
        "encoder_widths",
        "head_widths",
        "dropout",
        "n_classes",
    }
    for kind in model.MODEL_KINDS:
        config = model.paper_config(kind)
        assert model.ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="pose_widths"):
        model.ModelConfig(kind="posed")


@pytest.fixture
def one_thread():
    """One intra-op thread: on shared cores two threads spin-wait (measured 9× slower)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def test_model_overfits_a_tiny_batch(one_thread):
    torch.manual_seed(0)
    net = model.build_model(dataclasses.replace(model.tiny_config(), dropout=0.0))
    a, b = torch.randn(24, 32, 3), torch.randn(24, 32, 3)
    labels = torch.arange(24) % 3
    optimiser = torch.optim.Adam(net.parameters(), lr=5e-3)
    for _ in range(150):
        optimiser.zero_grad()
        loss = torch.nn.functional.nll_loss(net.log_probs(a, b), labels)
        loss.backward()
        optimiser.step()
    net.eval()
    accuracy = (net.log_probs(a, b).argmax(1) == labels).float().mean().item()
    assert accuracy == 1.0


def test_posed_learns_success_from_the_pose_alone_with_a_masked_loss(one_thread):
    """Success depends only on where the pair is (the grasp line above or below the centroid),
    the crops are noise, and half the success labels are unknown (NaN): the masked loss
    (``train.batch_loss``) learns the known half, and the unknown half neither breaks the loss
    (no NaN) nor counts (the success term is the BCE of the known half alone)."""
    from da2_tasks.learning import train

    torch.manual_seed(0)
    net = model.build_model(dataclasses.replace(model.tiny_config("posed"), dropout=0.0))
    a, b, pose_a, pose_b = _pair_batch(64, 16, seed=1)
    truth = ((pose_a[:, 2, 3] + pose_b[:, 2, 3]) > 0).float()
    success = truth.clone()
    success[1::2] = float("nan")
    batch = {"label": torch.arange(64) % 3, "success": success}
    weight = torch.ones(3)
    optimiser = torch.optim.Adam(net.parameters(), lr=5e-3)
    for _ in range(200):
        optimiser.zero_grad()
        log_probs, logit = net.outputs(a, b, pose_a, pose_b)
        loss = train.batch_loss(log_probs, logit, batch, weight, 1.0, "cpu")
        assert torch.isfinite(loss)
        loss.backward()
        optimiser.step()
    net.eval()
    log_probs, logit = net.outputs(a, b, pose_a, pose_b)
    known = torch.isfinite(success)
    assert ((logit[known] > 0).float() == truth[known]).all()
    with torch.no_grad():
        nll = torch.nn.functional.nll_loss(log_probs, batch["label"], weight=weight)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logit[known], truth[known])
        loss = train.batch_loss(log_probs, logit, batch, weight, 2.0, "cpu")
    assert torch.allclose(loss, nll + 2.0 * bce)


@pytest.mark.parametrize("kind", model.MODEL_KINDS)
def test_checkpoint_and_portable_round_trip(tmp_path, kind):
    from da2_tasks.learning import portable

    pytest.importorskip("safetensors")
    config = model.tiny_config(kind)
    net = model.build_model(config).eval()
    meta = _meta(config)
    path = checkpoint.save_checkpoint(tmp_path / "m.pt", net, meta, epoch=3)
    folder = tmp_path / "export"
    portable.export_model(path, folder)
    a, b, pose_a, pose_b = _pair_batch(3, 32)
    expected = net.outputs(a, b, pose_a, pose_b)
    for source in (path, folder):
        loaded, loaded_meta = checkpoint.load_checkpoint(source)
        assert loaded_meta == meta
        got = loaded.outputs(a, b, pose_a, pose_b)
        assert torch.equal(got[0], expected[0])
        assert (got[1] is None and expected[1] is None) or torch.equal(got[1], expected[1])
        assert checkpoint.read_checkpoint(source)["epoch"] == 3


def test_checkpoint_of_another_config_is_one_line_error(tmp_path):
    net = model.build_model(model.tiny_config())
    path = checkpoint.save_checkpoint(tmp_path / "m.pt", net, _meta(model.paper_config()))
    with pytest.raises(checkpoint.CheckpointError, match="do not match") as info:
        checkpoint.load_checkpoint(path)
    assert "\n" not in str(info.value)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
        checkpoint.load_checkpoint(tmp_path / "junk.pt")


def test_voxelise_one_mean_point_per_voxel(rng):
    points = rng.uniform(0.0, 0.03, size=(5000, 3))
    voxels = features.voxelise(points, 0.003)
    assert voxels.dtype == np.float32
    cells = np.floor(points / 0.003)
    assert len(voxels) == len(np.unique(cells, axis=0))
    assert np.array_equal(voxels, features.voxelise(points[rng.permutation(5000)], 0.003))
    # each voxel's point lies inside its voxel
    own = np.floor(voxels.astype(np.float64) / 0.003)
    assert len(np.unique(own, axis=0)) == len(voxels)


def test_crop_index_matches_box_test_and_sampling_stays_inside(rng):
    gripper = load_gripper("robotiq_2f85")
    points = rng.uniform(-0.15, 0.15, size=(4000, 3))
    poses = np.tile(np.eye(4), (20, 1, 1))
    angle = rng.uniform(0, 2 * np.pi, 20)
    poses[:, 0, 0], poses[:, 0, 1] = np.cos(angle), -np.sin(angle)
    poses[:, 1, 0], poses[:, 1, 1] = np.sin(angle), np.cos(angle)
    poses[:, :3, 3] = rng.uniform(-0.1, 0.1, size=(20, 3))
    offsets, indices = features.crop_index(points, poses, gripper)
    for j, pose in enumerate(poses):
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        inside = np.all((local >= gripper.closing_min) & (local <= gripper.closing_max), axis=1)
        assert np.array_equal(indices[offsets[j] : offsets[j + 1]], np.flatnonzero(inside))
    rows = np.flatnonzero(np.diff(offsets) > 0)
    chosen = features.sample_crops(offsets, indices, rows, 16, rng)
    for row, j in zip(chosen, rows, strict=True):
        members = set(indices[offsets[j] : offsets[j + 1]].tolist())
        assert set(row.tolist()) <= members
        assert len(set(row.tolist())) == min(16, len(members))  # distinct while there are enough
    with pytest.raises(ValueError, match="no point"):
        features.sample_crops(np.array([0, 0]), indices[:0], np.array([0]), 4, rng)


def test_yaw_is_a_rotation_about_z(rng):
    rotations = features.yaw_rotations(rng, 10)
    assert np.allclose(rotations @ np.swapaxes(rotations, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(rotations[:, 2], [0, 0, 1]) and np.allclose(np.linalg.det(rotations), 1)
    assert np.allclose(features.network_points(np.ones((2, 3)), 0.5), 2.0)

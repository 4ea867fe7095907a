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


@pytest.mark.parametrize("kind", model.MODEL_KINDS)
@pytest.mark.parametrize("size", ["tiny", "paper"])
def test_shapes_and_log_softmax(kind, size):
    config = model.tiny_config(kind) if size == "tiny" else model.paper_config(kind)
    net = model.build_model(config).eval()
    a, b = torch.randn(5, 40, 3), torch.randn(5, 40, 3)
    log_probs = net.log_probs(a, b)
    assert log_probs.shape == (5, 3)
    assert torch.allclose(log_probs.exp().sum(1), torch.ones(5), atol=1e-5)
    if kind == "siamese":
        assert net.encode(a).shape == (5, config.feature_width)


def test_parameter_counts_match_spec():
    # docs/spec.md §8: paper ~0.8 M, siamese ~0.73 M, tiny siamese ~53 k
    assert 0.78e6 < model.count_parameters(model.build_model(model.paper_config("paper"))) < 0.82e6
    assert 0.72e6 < model.count_parameters(model.build_model(model.paper_config())) < 0.75e6
    assert 50e3 < model.count_parameters(model.build_model(model.tiny_config())) < 56e3


def test_siamese_is_exactly_swap_invariant():
    torch.manual_seed(0)
    net = model.build_model(model.tiny_config()).eval()
    a, b = torch.randn(16, 64, 3), torch.randn(16, 64, 3)
    assert torch.equal(net.log_probs(a, b), net.log_probs(b, a))
    f_a, f_b = net.encode(a), net.encode(b)
    assert torch.equal(net.head_log_probs(f_a, f_b), net.log_probs(a, b))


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


def test_checkpoint_round_trip(tmp_path):
    net = model.build_model(model.tiny_config()).eval()
    meta = _meta(model.tiny_config())
    path = checkpoint.save_checkpoint(tmp_path / "m.pt", net, meta, epoch=3)
    loaded, loaded_meta = checkpoint.load_checkpoint(path)
    assert loaded_meta == meta
    a, b = torch.randn(3, 32, 3), torch.randn(3, 32, 3)
    assert torch.equal(loaded.log_probs(a, b), net.log_probs(a, b))
    assert checkpoint.read_checkpoint(path)["epoch"] == 3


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

"""Selection ranked by a checkpoint (docs/spec.md §8): every model kind scores every candidate
pair, the siamese and posed path (N encoder passes + head over pairs) equals the model's own
outputs, selection ranks by ``scoring.score_candidates`` (P(success) for posed), and the closed
loop records the model row. Untrained weights: this tests plumbing, not quality."""

from __future__ import annotations

import json

import numpy as np
import pytest

from da2_tasks.config import load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning.cloud import largest_component
from da2_tasks.learning.select import ModelScorer, select_pairs
from flows.cli import main

CONFIG = load_config("tiny")


def _checkpoint(tmp_path, kind: str):
    import torch

    from da2_tasks.learning.checkpoint import CheckpointMeta, save_checkpoint
    from da2_tasks.learning.model import build_model, tiny_config

    torch.manual_seed(0)
    meta = CheckpointMeta(
        model_id=f"test-{kind}", model_config=tiny_config(kind), threshold_medium=0.5,
        threshold_good=0.6, msv_max=0.048, scale_m=0.5, voxel_size_m=0.003,
        points_per_gripper=32, gripper="robotiq_2f85", split_hash="s",
    )  # fmt: skip
    return save_checkpoint(tmp_path / f"{kind}.pt", build_model(tiny_config(kind)), meta)


@pytest.fixture(scope="module")
def chair_cloud(tiny_warehouse):
    from da2_tasks.store.queries import connect
    from da2_tasks.store.warehouse import Warehouse
    from flows.select import export_scene_cloud

    scene_id = sorted(
        r[0] for r in connect(tiny_warehouse).sql("select scene_id from scenes").fetchall()
    )[0]
    return export_scene_cloud(Warehouse(tiny_warehouse), scene_id, CONFIG)


@pytest.mark.parametrize("kind", ["siamese", "paper", "posed"])
def test_model_ranks_every_candidate(tmp_path, chair_cloud, kind):
    import torch

    from da2_tasks.learning import scoring
    from da2_tasks.learning.features import crop_index, network_points, sample_crops

    gripper = load_gripper()
    scorer = ModelScorer(_checkpoint(tmp_path, kind), gripper, CONFIG.select)
    candidates, selections = select_pairs(
        chair_cloud[0], gripper, CONFIG.select, 0.048, ("model", "analytic"), 4, scorer
    )
    if kind == "paper":  # a random subset of max_model_pairs is scored, the rest ranked last
        assert np.isfinite(candidates_scored(scorer, candidates)).sum() == min(
            CONFIG.select.max_model_pairs, len(candidates.index_a)
        )
    chosen = selections["model"]
    p_good = chosen.scores["p_good"]
    ranked = chosen.scores["p_success"] if kind == "posed" else p_good  # posed: P(success)
    assert ("p_success" in chosen.scores) == (kind == "posed")
    assert np.all(np.diff(ranked) <= 0) and np.all((ranked >= 0) & (ranked <= 1))
    total = chosen.scores["p_bad"] + chosen.scores["p_medium"] + p_good
    np.testing.assert_allclose(total, 1.0, rtol=1e-5)
    # The batched path equals the model's own outputs on the same crops (same rng stream).
    rng = np.random.default_rng(7)
    probs = scorer.probabilities(candidates, rng)
    scored = np.flatnonzero(np.isfinite(probs[:, 0]))
    assert kind == "paper" or len(scored) == len(probs)
    poses = candidates.grasps.poses
    offsets, indices = crop_index(candidates.cloud.points, poses, gripper)
    chosen_idx = sample_crops(offsets, indices, np.arange(len(poses)), 32, np.random.default_rng(7))
    crops = torch.from_numpy(network_points(candidates.cloud.points[chosen_idx], 0.5))
    pose = torch.from_numpy(poses.astype(np.float32))
    a = torch.from_numpy(candidates.index_a[scored[:50]])
    b = torch.from_numpy(candidates.index_b[scored[:50]])
    with torch.no_grad():
        log_probs, logit = scorer.model.outputs(crops[a], crops[b], pose[a], pose[b])
    np.testing.assert_allclose(
        probs[scored[:50], :3], log_probs.exp().numpy(), rtol=1e-4, atol=1e-6
    )
    if kind == "posed":
        np.testing.assert_allclose(
            probs[scored[:50], 3], torch.sigmoid(logit).numpy(), rtol=1e-4, atol=1e-6
        )
    else:
        assert logit is None and np.isnan(probs[:, 3]).all()
    # What selection (and so the closed loop) ranks by is score_candidates on the same crops.
    if kind != "paper":
        drawn, counts = scoring.grasp_crops(
            candidates.cloud.points, poses, gripper, 32, 0.5, np.random.default_rng(7)
        )
        ranking = scoring.score_candidates(
            scorer.model, drawn, poses, candidates.index_a, candidates.index_b, counts=counts
        )
        np.testing.assert_allclose(ranking, probs[:, 3 if kind == "posed" else 2], atol=1e-6)


def candidates_scored(scorer, candidates):
    return scorer.probabilities(candidates, np.random.default_rng(0))[:, 2]


@pytest.mark.parametrize("method", [None, "model"])
def test_select_cli_with_checkpoint(tmp_path, chair_cloud, capsys, method):
    """With a checkpoint the default is model_lift (the model's order, its first pair whose
    simulated lift holds on the cloud first); --method model ranks by the model alone."""
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, chair_cloud[0])
    out = tmp_path / "best.json"
    argv = ["select", "--cloud", str(cloud), "--checkpoint", str(_checkpoint(tmp_path, "siamese"))]
    argv += ["--out", str(out), "--warehouse", str(tmp_path / "none")]
    code = main(argv + ([] if method is None else ["--method", method]))
    assert code == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    assert result["method"] == (method or "model_lift") and result["model_id"] == "test-siamese"
    first = result["pairs"][0]
    assert 0.0 <= first["p_good"] <= 1.0
    if method is None:  # the lift check's outcome per pair: 1 held, 0 slipped, null not tried
        lifted = [p["cloud_lifted"] for p in result["pairs"]]
        assert set(lifted) <= {0.0, 1.0, None}
        assert 1.0 not in lifted or lifted[0] == 1.0  # a pair that held comes first
        rises = [p["cloud_rise_m"] for p in result["pairs"]]  # given where it held, only
        assert [r is not None for r in rises] == [h == 1.0 for h in lifted]
        assert all(r > 0 for r in rises if r is not None)


def test_largest_component_drops_separate_clutter(rng):
    cluster = rng.uniform(0.0, 0.3, size=(3000, 3))
    clutter = rng.uniform(0.0, 0.05, size=(200, 3)) + np.array([0.6, 0.0, 0.0])  # 30 cm away
    mask = largest_component(np.concatenate([cluster, clutter]), 0.01 * 3)
    assert mask[:3000].all() and not mask[3000:].any()

"""Training on selection's own candidates (cloud_pairs) and the posed model, end to end on the
tiny warehouse: the samples' labels, the candidates' crops, the masked success loss, the
cloud predictions and their SQL, ``score_candidates``, and reproducible predictions
(docs/learning.md, "Training on selection's candidates")."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from da2_tasks.config import SplitConfig, load_config, load_train_config  # noqa: E402
from tests.helpers import trained_copy  # noqa: E402

POSED = {
    "model": "posed",
    "train_on": "both",
    "epochs": 2,
    "batch_size": 16,
    "points_per_gripper": 32,
    "max_pairs_per_epoch": 0,
    "cloud_unlabelled_per_scene": 20,
    "device": "cpu",
}


def first_scene_pairs(con, limit: int | None = None):
    """The cloud file of the first scene with candidates and its cloud_pairs rows (pair_id,
    pose_a, pose_b) by pair_id, the first ``limit`` of them."""
    scene_id, path = con.sql(
        "select scene_id, any_value(cloud_path) from cloud_pairs group by 1 order by 1 limit 1"
    ).fetchall()[0]
    pairs = con.sql(
        "select pair_id, pose_a, pose_b from cloud_pairs where scene_id = ? order by pair_id "
        + ("" if limit is None else f"limit {int(limit)}"),
        params=[scene_id],
    ).to_arrow_table()
    return path, pairs


@pytest.fixture(scope="module")
def cloud_warehouse(tiny_warehouse, tmp_path_factory, prefect_harness):
    """A copy of the tiny warehouse with splits and every scene's cloud_pairs (the real stage,
    6 lifts per scene)."""
    import dataclasses

    from flows.cloud_pairs import run_cloud_pairs
    from flows.learning import update_splits

    root = tmp_path_factory.mktemp("learning-cloud") / "wh"
    shutil.copytree(tiny_warehouse, root)
    update_splits(root, SplitConfig())
    config = load_config("tiny")
    config = dataclasses.replace(
        config, select=dataclasses.replace(config.select, cloud_pair_lifts=6)
    )
    summary = run_cloud_pairs(root, config)
    assert summary["n_failed"] == 0 and summary["n_pairs"] > 0, summary
    return root


@pytest.fixture(scope="module")
def trained_posed(cloud_warehouse, tmp_path_factory, prefect_harness):
    """The posed model trained on both sources (2 epochs) and evaluated, in a copy."""
    root = tmp_path_factory.mktemp("posed") / "wh"
    return trained_copy(cloud_warehouse, root, load_train_config("tiny", **POSED))


def test_cloud_samples_label_what_the_picker_needs(cloud_warehouse):
    """learning_cloud_samples: a pair that collides or lacks force closure is 'bad' with success
    0; a true pair keeps its Q class, success 1/0 where lifted and NULL (unknown) elsewhere;
    ``simulated`` marks exactly the pairs a lift decided."""
    from da2_tasks.store.queries import connect, run_query

    con = connect(cloud_warehouse)
    rows = run_query(con, "learning_cloud_samples").to_pylist()
    truth = {
        (r[0], r[1]): r[2:]
        for r in con.sql(
            "select scene_id, pair_id, collision_free and force_closure, label, lifted "
            "from cloud_pairs"
        ).fetchall()
    }
    assert len(rows) == len(truth) > 0
    known = 0
    for r in rows:
        true_pair, label, lifted = truth[(r["scene_id"], r["pair_id"])]
        if not true_pair:
            assert (r["label"], r["success"]) == (0, 0.0)
        else:
            assert r["label"] == label
            assert r["success"] == (None if lifted is None else float(lifted))
            known += lifted is not None
        assert r["simulated"] == (true_pair and lifted is not None)
    assert known > 0  # some true pairs were lifted


def test_the_crops_of_a_candidate_are_its_grippers_closing_boxes(cloud_warehouse):
    """What training reads of a scene's candidates (``SceneCrops.from_arrays`` of its cloud
    file): each pair's two poses are cloud_pairs' pose_a/pose_b, and each crop is exactly the
    cloud's voxels inside that gripper's closing box."""
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.features import SceneCrops
    from da2_tasks.store.queries import connect
    from da2_tasks.store.warehouse import fixed_width

    path, pairs = first_scene_pairs(connect(cloud_warehouse))
    with np.load(cloud_warehouse / path) as data:
        crops = SceneCrops.from_arrays(data)
    assert np.array_equal(crops.pair_id, pairs.column("pair_id").to_numpy())
    np.testing.assert_array_equal(
        crops.poses[crops.row_a], fixed_width(pairs, "pose_a", 16).reshape(-1, 4, 4)
    )
    np.testing.assert_array_equal(
        crops.poses[crops.row_b], fixed_width(pairs, "pose_b", 16).reshape(-1, 4, 4)
    )
    gripper = load_gripper("robotiq_2f85")
    points = crops.points.astype(np.float64)
    for row in range(0, len(crops.poses), max(1, len(crops.poses) // 5)):
        local = (points - crops.poses[row, :3, 3]) @ crops.poses[row, :3, :3]
        inside = np.all((local >= gripper.closing_min) & (local <= gripper.closing_max), axis=1)
        members = crops.indices[crops.offsets[row] : crops.offsets[row + 1]]
        assert np.array_equal(np.sort(members), np.flatnonzero(inside))


def test_cloud_training_rows_keep_every_known_success_and_a_few_others(cloud_warehouse):
    from da2_tasks.learning import samples as learning
    from da2_tasks.store.queries import connect, run_query

    con = connect(cloud_warehouse)
    table = run_query(con, "learning_cloud_samples")
    scene_ids = sorted(set(table.column("scene_id").to_pylist()))
    fake = {learning.crops_key(s, "cloud_pairs"): _DenseCrops(table, s) for s in scene_ids}
    found = learning.learning_samples(table, fake, 0, "cloud_pairs")
    rows = learning.cloud_training_rows(found, 3, seed=0)
    kept = np.zeros(len(found.label), dtype=bool)
    kept[rows] = True
    known = np.isfinite(found.success)
    assert kept[known].all()  # every known success, every split
    assert not kept[~known & (found.split != "train")].any()
    for k in np.unique(found.scene):
        mine = (found.scene == k) & ~known & (found.split == "train")
        assert kept[mine].sum() == min(3, mine.sum())
    assert np.array_equal(rows, learning.cloud_training_rows(found, 3, seed=0))  # seeded


class _DenseCrops:
    """A stand-in SceneCrops of one scene's candidates with every crop dense (pair ids only)."""

    def __init__(self, table, scene_id):
        ids = np.asarray(table.column("pair_id").to_pylist())
        mine = np.asarray(table.column("scene_id").to_pylist(), dtype=object) == scene_id
        self.pair_id = np.sort(ids[mine])
        self.n_points_a = self.n_points_b = np.full(len(self.pair_id), 100)


def test_posed_trains_on_both_sources_and_is_evaluated_on_the_candidates(trained_posed):
    from da2_tasks.learning.checkpoint import load_checkpoint
    from da2_tasks.learning.train import average_precision
    from da2_tasks.store.queries import connect, run_query

    root, _, result, evaluation = trained_posed
    _, meta = load_checkpoint(root / result["checkpoint_path"])
    assert meta.model_config.kind == "posed" and meta.model_config.has_success
    con = connect(root)
    aps = con.sql(
        "select success_ap from train_epochs where model_id = ? and split = 'val'",
        params=[result["model_id"]],
    ).fetchall()
    assert len(aps) == 2
    assert evaluation["cloud"]["n_predictions"] > 0
    predictions = con.sql(
        "select p.scene_id, p.pair_id, p.score, p.p_success, p.tie_break, "
        "case when not (c.collision_free and c.force_closure) then false else c.success end, "
        "c.analytic_force_closure, c.analytic_score "
        "from cloud_predictions p join cloud_pairs c using (scene_id, pair_id) "
        "where p.model_id = ? and p.split = 'test'",
        params=[result["model_id"]],
    ).fetchall()
    assert predictions and all(r[5] is not None for r in predictions)  # known successes only
    assert all(r[2] == r[3] and 0.0 <= r[3] <= 1.0 for r in predictions)  # ranked by P(success)
    ranking = run_query(
        con, "learning_cloud_ranking", model_id=result["model_id"], split="test", k=3
    ).to_pylist()
    assert {r["method"] for r in ranking} == {"model", "analytic", "random"}
    for row in (r for r in ranking if r["method"] != "random"):
        mine = [r for r in predictions if r[0] == row["scene_id"]]
        score = np.array([r[2] for r in mine])
        truth = np.array([r[5] for r in mine])
        tie = np.array([r[4] for r in mine])
        if row["method"] == "model":
            expected = average_precision(score, truth, tie)
            order = np.lexsort((tie, -score))
        else:  # as selection's analytic: the cloud's force closure first, then its Q
            closure = np.array([r[6] for r in mine], dtype=bool)
            q = np.array([np.nan if r[7] is None else r[7] for r in mine])
            order = np.lexsort((tie, -np.nan_to_num(q, nan=-np.inf), ~closure))
            ranks = np.flatnonzero(truth[order]) + 1.0
            expected = np.mean(np.arange(1, len(ranks) + 1) / ranks) if len(ranks) else np.nan
        if np.isfinite(expected):
            assert row["average_precision"] == pytest.approx(expected)
        else:
            assert row["average_precision"] is None
        assert row["top1_success"] == float(truth[order[0]])
        assert row["top_k_precision"] == pytest.approx(truth[order[:3]].mean())
    # da2 evaluate prints the same per-scene rows as means with intervals over objects
    from da2_tasks.reports.learning import evaluation_report

    report = evaluation_report(root, result["model_id"], k=3)
    summary = report["cloud_ranking"]["test"]
    assert set(summary) == {"model", "analytic", "random"} and "AP of success" in report["text"]
    model_rows = [r for r in ranking if r["method"] == "model"]
    assert summary["model"]["n_scenes"] == len(model_rows)
    assert summary["model"]["top1_success"].mean == pytest.approx(
        np.mean([r["top1_success"] for r in model_rows])
    )
    # learning_ranking's AP of "good" (scene pairs): the same definition over p_good
    good = run_query(
        con, "learning_ranking", model_id=result["model_id"], split="test", k=10
    ).to_pylist()
    assert {r["method"] for r in good} >= {"model", "random", "oracle"}
    pairs = con.sql(
        "select pr.scene_id, pr.p_good, pr.tie_break, ps.label = 2 from predictions pr "
        "join pair_scores ps using (object_id, pair_id) "
        "where pr.model_id = ? and pr.split = 'test'",
        params=[result["model_id"]],
    ).fetchall()
    for r in good:
        if r["method"] == "oracle" and r["good_fraction"]:
            assert r["average_precision"] == pytest.approx(1.0)  # Q ranks every good pair first
        if r["method"] == "model":
            mine = [p for p in pairs if p[0] == r["scene_id"]]
            expected = average_precision(
                np.array([p[1] for p in mine]),
                np.array([p[3] for p in mine]),
                np.array([p[2] for p in mine]),
            )
            assert (r["average_precision"] is None) == (not np.isfinite(expected))
            if np.isfinite(expected):
                assert r["average_precision"] == pytest.approx(expected)


def test_score_candidates_is_swap_invariant_and_ranks_by_success(trained_posed):
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning import scoring
    from da2_tasks.learning.checkpoint import load_checkpoint
    from da2_tasks.store.queries import connect
    from da2_tasks.store.warehouse import fixed_width

    root, _, result, _ = trained_posed
    model, meta = load_checkpoint(root / result["checkpoint_path"])
    path, pairs = first_scene_pairs(connect(root), limit=300)
    poses = np.concatenate(
        [fixed_width(pairs, c, 16).reshape(-1, 4, 4) for c in ("pose_a", "pose_b")]
    )
    with np.load(root / path) as data:
        points = data["points"]
    crops, counts = scoring.grasp_crops(
        points,
        poses,
        load_gripper(meta.gripper),
        meta.points_per_gripper,
        meta.scale_m,
        np.random.default_rng(0),
    )
    n = pairs.num_rows
    a, b = np.arange(n), n + np.arange(n)
    scores = scoring.score_candidates(model, crops, poses, a, b, batch=64, counts=counts)
    assert np.array_equal(scores, scoring.score_candidates(model, crops, poses, b, a, 64, counts))
    outputs = scoring.pair_outputs(model, crops, poses, a, b, 64, counts)
    assert np.array_equal(scores, outputs[:, 3])  # posed: P(success)
    with torch.no_grad():
        log_probs, logit = model.outputs(
            torch.from_numpy(crops[a]),
            torch.from_numpy(crops[b]),
            torch.from_numpy(poses[a].astype(np.float32)),
            torch.from_numpy(poses[b].astype(np.float32)),
        )
    np.testing.assert_allclose(scores, torch.sigmoid(logit).numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(outputs[:, :3], log_probs.exp().numpy(), rtol=0, atol=1e-6)


def test_same_warehouse_preset_and_seed_give_identical_predictions(
    trained_posed, tmp_path, prefect_harness
):
    """Reproducible on a CPU: a fresh copy of the warehouse (no model, cache or crops), trained
    and evaluated again with the same preset and seed, writes bit-identical predictions (both
    tables, every column); with another seed the model's differ."""
    import dataclasses

    from da2_tasks.store.warehouse import Warehouse
    from flows.learning import run_evaluation, run_training
    from tests.helpers import table_rows

    root, config, result, _ = trained_posed

    def fresh_copy(name: str):
        copy = tmp_path / name
        shutil.copytree(root, copy, ignore=shutil.ignore_patterns("models", "cache", "crops"))
        for table in ("models", "train_epochs", "predictions", "cloud_predictions"):
            shutil.rmtree(copy / "tables" / table, ignore_errors=True)
        return copy

    def predictions(warehouse, table: str, model_id: str) -> list[dict]:
        rows = table_rows(Warehouse(warehouse), table, "model_id, scene_id, pair_id")
        return [r for r in rows if r["model_id"] == model_id]

    again = fresh_copy("again")
    retrained = run_training(again, config, SplitConfig())
    assert retrained["model_id"] == result["model_id"] and retrained["n_executed"] > 0
    run_evaluation(again, None, config)
    for table in ("predictions", "cloud_predictions"):
        first = predictions(root, table, result["model_id"])
        assert first and first == predictions(again, table, result["model_id"]), table
    other = fresh_copy("other-seed")
    seeded = dataclasses.replace(config, seed=1)
    reseeded = run_training(other, seeded, SplitConfig())
    run_evaluation(other, None, seeded)
    first = predictions(root, "cloud_predictions", result["model_id"])
    moved = predictions(other, "cloud_predictions", reseeded["model_id"])
    assert [r["score"] for r in first] != [r["score"] for r in moved]


def test_closed_loop_defaults_to_the_latest_model_and_ranks_by_its_success(trained_posed, tmp_path):
    """``da2 closed-loop`` without a checkpoint judges the warehouse's latest model (the posed
    one just trained): one 'model' pick per test scene under its id, ranked by P(success) (a
    probability), beside the references, every pick checked and lifted."""
    from da2_tasks.store.queries import connect
    from flows.select import run_closed_loop

    root, _, result, _ = trained_posed
    copy = tmp_path / "wh"
    shutil.copytree(root, copy)
    summary = run_closed_loop(copy, load_config("tiny"), None, "test")
    assert summary["n_failed"] == 0 and result["model_id"] in summary["models"]
    assert [Path(c).resolve() for c in summary["checkpoints"]] == [
        (copy / result["checkpoint_path"]).resolve()
    ]
    rows = (
        connect(copy)
        .sql(
            "select scene_id, method, model_id, status, selected_score, success "
            "from selection_checks order by scene_id, method"
        )
        .fetchall()
    )
    models = [r for r in rows if r[1] == "model"]
    assert models and len(models) == len({r[0] for r in rows})  # one model pick per scene
    for _, _, model_id, status, score, success in models:
        assert model_id == result["model_id"]
        assert status != "ok" or (0.0 <= score <= 1.0 and success is not None)
    assert {"analytic", "random", "oracle"} <= {r[1] for r in rows}
    assert summary["replaced"] == {}  # the first closed loop replaces no model's checks
    # a run without that model rewrites those scenes' shards: it says so first, and it is so
    again = run_closed_loop(copy, load_config("tiny"), [], "test")
    assert again["n_failed"] == 0
    assert again["replaced"] == {result["model_id"]: len({r[0] for r in rows})}
    left = connect(copy).sql("select count(*) from selection_checks where model_id is not null")
    assert left.fetchall()[0][0] == 0


def test_train_on_cloud_pairs_without_them_is_one_line(tiny_warehouse, tmp_path, capsys):
    """``da2 train --train-on cloud_pairs`` on a warehouse whose cloud_pairs stage never ran:
    exit 2, one line naming what is missing, nothing written."""
    from flows.cli import main

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)

    def data_files():  # zero-row shards of absent tables are views' scaffolding, not data
        return sorted(p for p in root.rglob("*") if p.is_file() and "shard=_empty" not in str(p))

    before = data_files()
    assert main(["train", "--warehouse", str(root), "--train-on", "cloud_pairs"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cloud_pairs" in err and "\n" not in err
    assert data_files() == before

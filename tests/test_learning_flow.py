"""`da2 train` / `da2 evaluate` end to end on the tiny warehouse (docs/spec.md §8), caching,
resuming,
bad input, and the metric SQL against known answers."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from da2_tasks.config import SplitConfig, load_train_config  # noqa: E402
from tests.helpers import trained_copy  # noqa: E402

TINY = {"epochs": 1, "batch_size": 32, "points_per_gripper": 32, "max_pairs_per_epoch": 0}


@pytest.fixture(scope="module")
def trained(tiny_warehouse, tmp_path_factory, prefect_harness):
    """A copy of the tiny warehouse, trained once (1 epoch, tiny widths) and evaluated."""
    root = tmp_path_factory.mktemp("learning-flow") / "wh"
    return trained_copy(tiny_warehouse, root, load_train_config("tiny", **TINY))


def test_train_writes_checkpoint_epochs_and_models_rows(trained):
    from da2_tasks.learning.checkpoint import load_checkpoint
    from da2_tasks.store.queries import connect

    root, _, result, _ = trained
    _, meta = load_checkpoint(root / result["checkpoint_path"])
    assert meta.model_id == result["model_id"] and meta.points_per_gripper == 32
    assert meta.model_config.encoder_widths == (32, 64, 128)
    con = connect(root)
    settings = con.sql(
        "select distinct threshold_good, threshold_medium from pair_scores"
    ).fetchall()
    assert (meta.threshold_good, meta.threshold_medium) == pytest.approx(settings[0])
    epochs = con.sql(
        "select split, epoch, loss, balanced_accuracy, lr from train_epochs where model_id = ?",
        params=[result["model_id"]],
    ).fetchall()
    assert sorted((s, e) for s, e, *_ in epochs) == [("train", 1), ("val", 1)]
    assert all(np.isfinite(loss) and lr == pytest.approx(5e-3) for _, _, loss, _, lr in epochs)
    assert con.sql("select count(*) from models").fetchall()[0][0] == 1
    assert con.sql("select count(distinct split) from splits").fetchall()[0][0] == 3


def test_unchanged_rerun_trains_nothing(trained):
    from flows.learning import run_training

    root, config, result, _ = trained
    last = root / "models" / result["model_id"] / "last.pt"
    mtime = last.stat().st_mtime_ns
    again = run_training(root, config, SplitConfig())
    assert again["model_id"] == result["model_id"]
    assert again["finished_at"] == result["finished_at"]  # the cached result, not a new run
    assert last.stat().st_mtime_ns == mtime


def test_killed_run_resumes_from_its_last_checkpoint(trained, capsys):
    from da2_tasks.learning.checkpoint import read_checkpoint
    from da2_tasks.store.queries import connect
    from flows.learning import run_training

    root, config, _, _ = trained
    two = dataclasses.replace(config, epochs=2)
    first = run_training(root, two, SplitConfig())
    folder = root / "models" / first["model_id"]
    # as if killed after epoch 1: last.pt says 1 epoch, no final model yet
    payload = read_checkpoint(folder / "last.pt")
    payload["epoch"] = 1
    torch.save(payload, folder / "last.pt")
    (folder / "model.pt").unlink()
    capsys.readouterr()
    resumed = run_training(root, two, SplitConfig())
    out = capsys.readouterr().out
    assert resumed["model_id"] == first["model_id"]
    assert "resumed after epoch 1" in out and "epoch   2/2" in out and "epoch   1/2" not in out
    assert (folder / "model.pt").exists() and read_checkpoint(folder / "last.pt")["epoch"] == 2
    rows = (
        connect(root)
        .sql(
            "select epoch, split from train_epochs where model_id = ? order by all",
            params=[first["model_id"]],
        )
        .fetchall()
    )
    assert rows == [(1, "train"), (1, "val"), (2, "train"), (2, "val")]


def test_evaluation_predicts_every_held_out_sample_and_reports(trained, tmp_path):
    from da2_tasks.reports.learning import evaluation_report, learning_figures
    from da2_tasks.store.queries import connect

    root, _, result, evaluation = trained
    con = connect(root)
    counts = dict(
        con.sql(
            "select split, count(*) from predictions where model_id = ? group by 1",
            params=[result["model_id"]],
        ).fetchall()
    )
    assert set(counts) == {"val", "test"} and evaluation["n_predictions"] == sum(counts.values())
    sums = con.sql(
        "select max(abs(p_bad + p_medium + p_good - 1)) from predictions where model_id = ?",
        params=[result["model_id"]],
    ).fetchall()[0][0]
    assert sums < 1e-5
    report = evaluation_report(root, result["model_id"])
    oracle = report["ranking"]["test"]["oracle"]
    assert oracle["regret_at_1"].mean == 0.0 and oracle["spearman"].mean == pytest.approx(1.0)
    assert "top-10 precision" in report["text"]
    paths = learning_figures(root, result["model_id"], report)
    assert len(paths) == 3 and all(p.stat().st_size > 1000 for p in paths)


def _write_predictions(root, model_id, probabilities_of):
    from da2_tasks.store.queries import connect
    from da2_tasks.store.warehouse import Warehouse

    rows = (
        connect(root)
        .sql(
            "select p.scene_id, p.object_id, p.pair_id, p.split, s.label from predictions p "
            "join pair_scores s using (object_id, pair_id) where p.model_id != ? "
            "and p.model_id != 'analytic-cloud' order by all",
            params=[model_id],
        )
        .fetchall()
    )
    probabilities = np.array([probabilities_of(r[4]) for r in rows], dtype=np.float64)
    Warehouse(root).write(
        "predictions",
        model_id,
        {
            "model_id": [model_id] * len(rows),
            "scene_id": [r[0] for r in rows],
            "object_id": [r[1] for r in rows],
            "pair_id": [r[2] for r in rows],
            "split": [r[3] for r in rows],
            "p_bad": probabilities[:, 0],
            "p_medium": probabilities[:, 1],
            "p_good": probabilities[:, 2],
            "tie_break": np.linspace(0, 1, len(rows), endpoint=False),
        },
    )
    return [r[4] for r in rows]


def test_metric_queries_on_known_answers(trained):
    from da2_tasks.store.queries import connect, run_query

    root = trained[0]
    labels = _write_predictions(root, "perfect", lambda y: np.eye(3)[y] * 0.9 + 0.1 / 3)
    _write_predictions(root, "shifted", lambda y: np.eye(3)[(y + 1) % 3])
    con = connect(root)
    for split in ("val", "test"):
        perfect = run_query(
            con, "learning_classification", model_id="perfect", split=split
        ).to_pylist()[0]
        assert perfect["accuracy"] == 1.0 and perfect["dangerous_rate"] in (0.0, None)
        shifted = run_query(
            con, "learning_classification", model_id="shifted", split=split
        ).to_pylist()[0]
        assert shifted["accuracy"] == 0.0
        # predicting 'good' for every true 'medium': all predicted-good pairs are medium
        assert shifted["dangerous_rate"] in (0.0, None)
        cells = run_query(con, "learning_confusion", model_id="perfect", split=split).to_pylist()
        assert len(cells) == 9
        assert all(c["n_pairs"] == 0 for c in cells if c["truth"] != c["predicted"])
        assert sum(c["n_pairs"] for c in cells) == perfect["n_pairs"]
        ranking = run_query(
            con, "learning_ranking", model_id="perfect", split=split, k=10
        ).to_pylist()
        for r in ranking:
            if r["method"] == "model" and r["good_fraction"] > 0:
                assert r["top1_good"] == 1.0
    assert len(labels) > 0
    settings = run_query(con, "learning_label_settings").to_pylist()[0]
    assert settings["threshold_medium"] < settings["threshold_good"] and settings["msv_max"] > 0


def test_bad_input_is_one_line_exit_2_nothing_written(trained, tmp_path, capsys):
    from da2_tasks.learning.checkpoint import save_checkpoint
    from da2_tasks.learning.model import build_model, paper_config
    from flows.cli import main
    from flows.cli.learning import precheck_training

    root, config, result, _ = trained
    # a warehouse whose scenes have no usable pairs
    bare = tmp_path / "bare"
    shutil.copytree(root, bare, ignore=shutil.ignore_patterns("scenes", "scene_pairs", "splits"))

    def data_files():  # zero-row shards of absent tables are views' scaffolding, not data
        return sorted(p for p in bare.rglob("*") if p.is_file() and "shard=_empty" not in str(p))

    before = data_files()
    assert main(["train", "--warehouse", str(bare)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no usable scene pairs" in err and "\n" not in err
    assert data_files() == before
    # an empty split
    message = precheck_training(root, SplitConfig(val_fraction=0.0), config)
    assert message is not None and "val split is empty" in message
    # a checkpoint from another model config
    from da2_tasks.learning.checkpoint import load_checkpoint

    _, meta = load_checkpoint(root / result["checkpoint_path"])
    wrong = dataclasses.replace(meta, model_config=paper_config())
    bad = save_checkpoint(tmp_path / "bad.pt", build_model(meta.model_config), wrong)
    assert main(["evaluate", "--warehouse", str(root), "--checkpoint", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "do not match the model config" in err and "\n" not in err

"""Every stage command runs its flow the one way (``flows.stage.run_in_warehouse``): its cache
in the warehouse, nothing left in the process environment or Prefect's settings, one summary
type, and cache hits that are never stale — after any sequence of configuration changes, and
after the warehouse is moved."""

from __future__ import annotations

import base64
import dataclasses
import json
import os
import shutil
from pathlib import Path

import pytest

from da2_tasks.config import SplitConfig, load_config, load_train_config

pytestmark = pytest.mark.slow

TRAINING = ["--epochs", "1"]  # `da2 train --epochs 1`: the tiny preset, one epoch


def _state() -> tuple[dict, dict]:
    from prefect.settings import get_current_settings

    settings = get_current_settings().to_environment_variables(exclude_unset=True)
    return dict(os.environ), settings


def _records(root: Path) -> set[str]:
    return {p.name for p in (root / "cache").iterdir()}


@pytest.fixture(scope="module")
def staged(tiny_warehouse, tmp_path_factory, prefect_harness):
    """A copy of the tiny warehouse on which every stage command ran once, each checked to
    leave ``os.environ`` and Prefect's settings as they were and to keep its cache records in
    the warehouse; returns (root, {stage: summary})."""
    from flows.learning import run_evaluation, run_training
    from flows.physics import run_lifts, run_physics
    from flows.pipeline import run_dataset
    from flows.reach import run_reach
    from flows.schedule import scheduled_dataset
    from flows.select import run_closed_loop

    root = tmp_path_factory.mktemp("staged") / "wh"
    shutil.copytree(tiny_warehouse, root)
    config = load_config("tiny")
    lifting = dataclasses.replace(
        config, physics=dataclasses.replace(config.physics, lift_pairs_per_object=2)
    )
    training = load_train_config("tiny", epochs=1)  # as `da2 train --epochs 1`
    runs = {
        "dataset": lambda: run_dataset(root, config, preset="tiny"),
        "scheduled": lambda: scheduled_dataset(str(root), config.to_dict(), None, "tiny"),
        "physics": lambda: run_physics(root, config),
        "lift": lambda: run_lifts(root, lifting),
        "reach": lambda: run_reach(root, config),
        "train": lambda: run_training(root, training, SplitConfig()),
        "evaluate": lambda: run_evaluation(root, None, training),
        "closed-loop": lambda: run_closed_loop(root, config, None, "test"),
    }
    summaries = {}
    for stage, run in runs.items():
        before, records = _state(), _records(root)
        summaries[stage] = run()
        after = _state()  # nothing leaked into the environment or settings:
        for was, now in zip(before, after, strict=True):
            changed = {k: (was.get(k), now.get(k)) for k in was.keys() | now.keys()}
            assert not {k: v for k, v in changed.items() if v[0] != v[1]}, stage
        assert summaries[stage]["failures"] == [], (stage, summaries[stage]["failures"])
        if stage in ("lift", "train", "evaluate", "closed-loop"):  # they ran tasks: recorded here
            assert _records(root) > records, stage
    return root, summaries


def test_every_stage_flow_returns_the_one_summary_and_leaks_nothing(staged):
    from flows.stage import RunSummary

    _, summaries = staged
    fields = {f.name for f in dataclasses.fields(RunSummary)} - {"outputs"}
    for stage, summary in summaries.items():
        assert fields <= set(summary), stage
        assert summary["n_tasks"] == summary["n_executed"] + summary["n_cached"], stage
        assert summary["n_failed"] == 0 and len(summary["task_states"]) == summary["n_tasks"]
    assert summaries["dataset"]["n_executed"] == summaries["scheduled"]["n_executed"] == 0
    assert summaries["physics"]["n_cached"] == summaries["physics"]["n_objects"] > 0
    assert summaries["lift"]["n_lifts"] == 2 * summaries["lift"]["n_objects"]
    assert summaries["reach"]["n_executed"] == 0 and summaries["reach"]["n_pairs"] > 0
    assert summaries["evaluate"]["model_id"] == summaries["train"]["model_id"]


# ------------------------------------------------------------------ no stale cache hit, ever

SMALL = "[sampling]\ntarget_grasps = 60\n[pairs]\nmax_pairs = 60\nper_tercile = 20\n"
SMALL_CONFIG = load_config(
    "tiny",
    limit=2,
    sampling={"target_grasps": 60},
    pairs={"max_pairs": 60, "per_tercile": 20},
    scenes={"scenes_per_object": 1},
)
OTHER_PAIRS = dataclasses.replace(
    SMALL_CONFIG, pairs=dataclasses.replace(SMALL_CONFIG.pairs, max_pairs=30, per_tercile=10)
)


@pytest.fixture(scope="module")
def small(tmp_path_factory, prefect_harness) -> Path:
    """A 2-object warehouse (tiny preset, fewer grasps and pairs), every dataset stage run."""
    from flows.pipeline import run_dataset

    root = tmp_path_factory.mktemp("small") / "wh"
    summary = run_dataset(root, SMALL_CONFIG, preset="tiny")
    assert summary["n_failed"] == 0 and summary["n_scenes"] == 2, summary["failures"]
    return root


def _copy(root: Path, to: Path) -> Path:
    shutil.copytree(root, to)
    return to


def _rows(root: Path, table: str) -> list[tuple]:
    import duckdb

    files = sorted(str(p) for p in (root / "tables" / table).glob("shard=*/data.parquet"))
    with duckdb.connect() as con:
        rows = con.execute(f"select * from read_parquet({files!r}) order by all").fetchall()
    return [tuple(_comparable(v) for v in row) for row in rows]


def _comparable(value):
    """NaN as a string (NaN != NaN would make equal tables differ), lists element-wise."""
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, list):
        return [_comparable(v) for v in value]
    return value


def _cli(argv: list[str], capsys) -> str:
    """Run ``da2 ARGV`` in this process; its last line of output (the summary)."""
    from flows.cli import main

    capsys.readouterr()
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    return out.strip().splitlines()[-1]


def test_physics_switched_back_and_forth_ends_as_a_fresh_run(small, tmp_path, capsys):
    """`da2 physics`, `--mu 0.5`, `--mu 0.5`, no flag, `--mu 0.5`: the table is what a fresh
    `--mu 0.5` writes, the repeat executes nothing, and the last summary is the table's."""
    import re

    root = _copy(small, tmp_path / "switched")
    fresh = _copy(small, tmp_path / "fresh")
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    base = ["physics", "--preset", "tiny", "--config", str(config)]  # stage commands: no --limit
    lines = [
        _cli([*base, "--warehouse", str(root), *flags], capsys)
        for flags in ([], ["--mu", "0.5"], ["--mu", "0.5"], [], ["--mu", "0.5"])
    ]
    assert "0 executed, 2 cached" in lines[2], lines  # the repeat is a hit
    _cli([*base, "--warehouse", str(fresh), "--mu", "0.5"], capsys)
    rows = _rows(root, "pair_physics")
    assert rows == _rows(fresh, "pair_physics") and {r[10] for r in rows} == {0.5}  # mu
    n_pairs, n_feasible, n_ok = (
        int(n) for n in re.findall(r"(\d+) (?:pairs|feasible|hold)", lines[-1])
    )
    assert (n_pairs, n_feasible, n_ok) == (
        len(rows),
        sum(r[2] for r in rows),
        sum(r[5] for r in rows),
    )


def test_reach_config_switched_back_and_forth_ends_as_a_fresh_run(small, tmp_path, capsys):
    root = _copy(small, tmp_path / "switched")
    fresh = _copy(small, tmp_path / "fresh")
    strict = tmp_path / "strict.toml"
    strict.write_text(SMALL + "[reach]\narm_margin_m = 0.2\n")
    loose = tmp_path / "small.toml"
    loose.write_text(SMALL)
    base = ["reach", "--preset", "tiny"]
    lines = [
        _cli([*base, "--config", str(file), "--warehouse", str(root)], capsys)
        for file in (loose, strict, strict, loose, strict)
    ]
    assert "(0 executed)" in lines[2], lines
    _cli([*base, "--config", str(strict), "--warehouse", str(fresh)], capsys)
    rows = _rows(root, "scene_reach")
    assert rows == _rows(fresh, "scene_reach")
    reachable = sum(bool(r[4]) for r in rows)
    assert f"{reachable}/{len(rows)} pairs reachable" in lines[-1], lines[-1]


def test_a_dataset_pairs_config_switched_back_leaves_no_other_configs_rows(small, tmp_path):
    """[pairs] A, B, A, B: pair_physics and scene_reach belong to B's pairs, as a fresh B run's."""
    from flows.pipeline import run_dataset

    root = _copy(small, tmp_path / "switched")
    for config in (OTHER_PAIRS, SMALL_CONFIG, OTHER_PAIRS):
        summary = run_dataset(root, config, preset="tiny")
        assert summary["n_failed"] == 0, summary["failures"]
    fresh = tmp_path / "fresh"
    assert run_dataset(fresh, OTHER_PAIRS, preset="tiny")["n_failed"] == 0
    for table in ("pairs", "pair_physics", "scene_pairs", "scene_reach"):
        assert _rows(root, table) == _rows(fresh, table), table


def test_a_moved_trained_warehouse_trains_and_evaluates_nothing(staged, tmp_path, capsys):
    """No key and no cached result holds the warehouse's path: moved elsewhere, `da2 train`
    and `da2 evaluate` execute no task (every crops, train and predict task is a hit)."""
    copied = _copy(staged[0], tmp_path / "here")
    moved = tmp_path / "elsewhere" / "wh"
    moved.parent.mkdir()
    copied.rename(moved)
    for argv in (["train", *TRAINING], ["evaluate", "--no-figures"]):
        line = _cli([*argv, "--warehouse", str(moved)], capsys)
        assert "(0 executed, " in line and " 0 cached" not in line, line
    # ... and no task's result names it (Prefect's own record metadata names its file there)
    for record in (moved / "cache").iterdir():
        result = base64.b64decode(json.loads(record.read_bytes())["result"])
        assert str(staged[0]).encode() not in result, record.name


# ------------------------------------------------------------------ grasp ids are not rows


def test_physics_and_lift_on_an_imported_warehouse_use_each_pair_ids_grasps(
    small, tmp_path, capsys
):
    """A da2-h5 import keeps the grasps of pairs only, under their ids (gaps): `da2 physics`
    and `da2 lift` find each pair's contacts by id. The payload's optimal forces at 1 kg hold
    the weight exactly at the contacts of the imported grasps the pair's ids name."""
    import numpy as np

    from da2_tasks.store.warehouse import Warehouse

    exported, imported = tmp_path / "h5", tmp_path / "imported"
    _cli(["export", "--format", "da2-h5", str(exported), "--warehouse", str(small)], capsys)
    _cli(["import", "--format", "da2-h5", str(exported), "--warehouse", str(imported)], capsys)
    wh = Warehouse(imported)
    object_ids = sorted(p.name.removeprefix("shard=") for p in wh.tables_dir.glob("pairs/shard=*"))
    object_ids.remove("_empty")
    gapped = 0
    for object_id in object_ids:
        ids = wh.read("grasps", object_id).column("grasp_id").to_pylist()
        gapped += max(ids) + 1 > len(ids)
    assert gapped == len(object_ids) == 2  # ids are not row numbers here
    _cli(["physics", "--preset", "tiny", "--warehouse", str(imported)], capsys)
    line = _cli(
        ["lift", "--preset", "tiny", "--pairs-per-object", "2", "--warehouse", str(imported)],
        capsys,
    )
    assert "2 objects, 4 lifts" in line, line
    for object_id in object_ids:
        grasps = {g["grasp_id"]: g for g in wh.read("grasps", object_id).to_pylist()}
        pairs = {p["pair_id"]: p for p in wh.read("pairs", object_id).to_pylist()}
        physics = wh.read("pair_physics", object_id).to_pylist()
        assert sorted(r["pair_id"] for r in physics) == sorted(pairs)
        for row in (r for r in physics if r["feasible"]):
            a, b = (
                grasps[pairs[row["pair_id"]]["grasp_a"]],
                grasps[pairs[row["pair_id"]]["grasp_b"]],
            )
            points = np.array([a["contact1"], a["contact2"], b["contact1"], b["contact2"]])
            forces = np.array(row["forces"]).reshape(4, 3)
            np.testing.assert_allclose(forces.sum(axis=0), [0, 0, 9.81], atol=1e-5)
            np.testing.assert_allclose(np.cross(points, forces).sum(axis=0), 0, atol=1e-5)
        lifted = wh.read("pair_lifts", object_id).column("pair_id").to_pylist()
        assert len(lifted) == 2 and set(lifted) <= set(pairs)


def test_lift_payload_never_rewrites_pair_physics(small, tmp_path, capsys):
    """`da2 lift --payload-kg 3` simulates 3 kg (its own column) and leaves pair_physics —
    payload_ok decided at the config's payload — exactly as it was."""
    from da2_tasks.store.warehouse import Warehouse

    root = _copy(small, tmp_path / "wh")
    wh = Warehouse(root)
    keys = sorted(p.name.removeprefix("shard=") for p in wh.tables_dir.glob("pair_physics/shard=*"))
    before = _rows(root, "pair_physics")
    fingerprints = [wh.shard_fingerprint("pair_physics", k) for k in keys]
    small_toml = tmp_path / "small.toml"  # the dataset's config: its payloads are cached
    small_toml.write_text(SMALL)
    argv = ["lift", "--preset", "tiny", "--config", str(small_toml), "--pairs-per-object", "2"]
    line = _cli([*argv, "--payload-kg", "3", "--warehouse", str(root)], capsys)
    assert "held 3 kg" in line, line
    assert _rows(root, "pair_physics") == before
    assert [wh.shard_fingerprint("pair_physics", k) for k in keys] == fingerprints
    assert {r[9] for r in _rows(root, "pair_lifts")} == {3.0}  # pair_lifts.payload_kg


def test_evaluating_another_checkpoint_files_its_predictions_under_its_own_id(
    staged, tmp_path, capsys
):
    """`da2 evaluate --checkpoint last.pt` writes predictions under last.pt's model id
    (``<model_id>-<sha8>``); the trained model's predictions stay as they were."""
    from da2_tasks.store.warehouse import Warehouse
    from flows import keys

    root = _copy(staged[0], tmp_path / "wh")
    model_id = staged[1]["train"]["model_id"]
    last = root / "models" / model_id / "last.pt"
    wh = Warehouse(root)
    before = wh.read("predictions", model_id)
    fingerprint = wh.shard_fingerprint("predictions", model_id)
    argv = ["evaluate", "--checkpoint", str(last), "--no-figures", "--warehouse", str(root)]
    _cli(argv, capsys)
    own = f"{model_id}-{keys.file_hash(last)[:8]}"
    ids = {p.name.removeprefix("shard=") for p in wh.tables_dir.glob("predictions/shard=*")}
    assert ids == {"_empty", model_id, own, "analytic-cloud"}
    assert wh.read("predictions", model_id).equals(before)
    assert wh.shard_fingerprint("predictions", model_id) == fingerprint
    mine = wh.read("predictions", own)
    assert set(mine.column("model_id").to_pylist()) == {own} and mine.num_rows == before.num_rows


@pytest.mark.parametrize("runner", ["process", "dask"])
def test_process_and_dask_workers_keep_their_records_in_the_warehouse(small, tmp_path, runner):
    """The result storage is the flow's (not an environment variable): workers of the process
    pool and of a Dask cluster write their cache records into <warehouse>/cache, and the next
    run finds them there."""
    from flows.physics import run_physics
    from flows.runners import ProcessRunner

    def task_runner():
        if runner == "process":
            return ProcessRunner(max_workers=2)
        from prefect_dask import DaskTaskRunner

        return DaskTaskRunner(cluster_kwargs={"n_workers": 1, "processes": True})

    root = _copy(small, tmp_path / "wh")
    config = dataclasses.replace(
        SMALL_CONFIG, physics=dataclasses.replace(SMALL_CONFIG.physics, mu=0.45)
    )
    records, before = _records(root), _state()
    first = run_physics(root, config, task_runner())
    assert first["n_executed"] == 2 and len(_records(root) - records) == 2
    assert _state() == before
    again = run_physics(root, config, task_runner())
    assert again["n_cached"] == 2 and again["n_executed"] == 0


def test_a_stage_given_no_runner_keeps_default_workers_tasks_in_flight(tmp_path):
    """Prefect's own thread pool is unbounded (every scene of a closed loop or cloud-pairs run
    in flight at once: 16.6 GB on the learn preset); run_in_warehouse's default holds at most
    DEFAULT_WORKERS tasks at a time — and a runner given still wins."""
    import threading
    import time

    from prefect import flow, task
    from prefect.task_runners import ThreadPoolTaskRunner

    from da2_tasks.config import DEFAULT_WORKERS
    from flows.stage import run_in_warehouse

    lock, state = threading.Lock(), {"now": 0, "most": 0}

    @task(persist_result=False, cache_policy=None)
    def hold(k: int) -> int:
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
        time.sleep(0.2)
        with lock:
            state["now"] -= 1
        return k

    @flow(name="in-flight")
    def in_flight(warehouse: str, n: int) -> list[int]:
        return [f.result() for f in [hold.submit(k) for k in range(n)]]

    assert run_in_warehouse(in_flight, tmp_path / "wh", record=False, n=8) == list(range(8))
    assert state["most"] == DEFAULT_WORKERS
    state["most"] = 0
    wide = ThreadPoolTaskRunner(max_workers=4)
    assert run_in_warehouse(in_flight, tmp_path / "wh", wide, record=False, n=8) == list(range(8))
    assert state["most"] == 4

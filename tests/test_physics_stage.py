"""The payload stage on the shared tiny warehouse: coverage, caching, the hook's adapter."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from da2_tasks.config import load_config
from da2_tasks.physics import payload
from da2_tasks.store.warehouse import Warehouse
from flows.physics import object_ref, run_physics
from schemas.records import GraspSet, PairSet
from tests.helpers import scalar


@pytest.fixture
def physics_warehouse(tiny_warehouse, tmp_path):
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    shutil.rmtree(root / "tables" / "pair_physics")  # the dataset run's payloads: start afresh
    return root


def test_payload_stage_covers_every_pair_and_caches_by_physics_config(physics_warehouse):
    config = load_config("tiny")
    first = run_physics(physics_warehouse, config)
    assert not first["failures"]
    assert first["n_executed"] == first["n_objects"] > 0
    con = Warehouse(physics_warehouse).connect()
    missing = scalar(
        con, "select count(*) from pairs p anti join pair_physics x using (object_id, pair_id)"
    )
    assert missing == 0
    extra = scalar(
        con, "select count(*) from pair_physics x anti join pairs p using (object_id, pair_id)"
    )
    assert extra == 0
    wrong_com = scalar(
        con,
        "select count(*) from pair_physics x join objects o using (object_id) "
        "where x.com_source <> case when o.watertight then 'volume' else 'area' end",
    )
    assert wrong_com == 0
    inconsistent = scalar(
        con,
        "select count(*) from pair_physics where payload_ok <> (max_payload_kg >= payload_kg) "
        "or feasible <> (peak_force_per_kg is not null) "
        "or (feasible and abs(max_payload_kg * peak_force_per_kg - f_max) > 1e-9 * f_max)",
    )
    assert inconsistent == 0
    # the committed AUC query and the bootstrap's point estimate are the same statistic
    from da2_tasks.reports.physics import payload_auc
    from da2_tasks.store.queries import rows

    sql_auc = {r["measure"]: r["auc"] for r in rows(con, "measure_auc_payload")}
    for row in payload_auc(physics_warehouse, n_boot=50, seed=0):
        assert row.auc == pytest.approx(sql_auc[row.measure], abs=1e-12)
        assert row.lo <= row.auc <= row.hi
    for name in ("payload_by_tercile", "payload_by_label"):
        assert sum(r["n_pairs"] for r in rows(con, name)) == first["n_pairs"]
    worst = rows(con, "payload_label_disagreement", n=3)
    good = [r["max_payload_kg"] for r in worst if r["label"] == 2]
    bad = [r["max_payload_kg"] for r in worst if r["label"] == 0]
    assert len(good) == len(bad) == 3
    all_good = scalar(
        con,
        "select min(max_payload_kg) from pair_scores join pair_physics using (object_id, pair_id) "
        "where label = 2",
    )
    assert min(good) == pytest.approx(all_good)
    # ... exactly the first n of each order, ties broken by (object_id, pair_id): deterministic
    every = con.sql(
        "select label, max_payload_kg, score, object_id, pair_id from pair_payload"
    ).fetchall()
    weak = sorted((r for r in every if r[0] == 2), key=lambda r: (r[1], -r[2], r[3], r[4]))
    strong = sorted((r for r in every if r[0] == 0), key=lambda r: (-r[1], r[2], r[3], r[4]))
    for n in (3, 1000, 1001):  # the ranked view's first n (≤ its cap of 1000), then the scan
        got = [(r["object_id"], r["pair_id"]) for r in rows(con, "payload_label_disagreement", n=n)]
        want = {(r[3], r[4]) for r in weak[:n] + strong[:n]}
        assert len(got) == len(want) and set(got) == want, n
    # the cap is one number in both files
    from da2_tasks.store.files import SQL_DIR
    from da2_tasks.store.queries import query_text

    query = query_text("payload_label_disagreement")
    assert "$n <= 1000" in query and "$n > 1000" in query
    view = (SQL_DIR / "views_stats.sql").read_text().split("payload_disagreement_ranked AS", 1)[1]
    assert view.split(";", 1)[0].count("LIMIT 1000") == 2
    counts = first["n_payload_ok"], first["n_pairs"]
    con.close()

    again = run_physics(physics_warehouse, config)
    assert again["n_cached"] == again["n_objects"] and again["n_executed"] == 0
    # a scene setting is not a physics input: still cached
    other_scenes = dataclasses.replace(
        config, scenes=dataclasses.replace(config.scenes, depth_noise_m=0.002)
    )
    assert run_physics(physics_warehouse, other_scenes)["n_cached"] == again["n_objects"]

    # another payload re-runs the payload stage only (the pairs shards stay as they were)
    wh = Warehouse(physics_warehouse)
    object_id = wh.connect().sql("select min(object_id) from pairs").fetchall()[0][0]
    pairs_fingerprint = wh.shard_fingerprint("pairs", object_id)
    lighter = dataclasses.replace(config, physics=dataclasses.replace(config.physics, payload_kg=1))
    third = run_physics(physics_warehouse, lighter)
    assert third["n_executed"] == third["n_objects"]
    assert third["n_payload_ok"] >= counts[0]
    assert wh.shard_fingerprint("pairs", object_id) == pairs_fingerprint


def test_screen_decides_most_real_pairs_exactly(tiny_warehouse):
    wh = Warehouse(tiny_warehouse)
    config = load_config("tiny").physics
    object_ids = [r[0] for r in wh.connect().sql("select distinct object_id from pairs").fetchall()]
    points, normals = [], []
    for object_id in object_ids:
        grasps = GraspSet.from_table(wh.read("grasps", object_id))
        pairs = PairSet.from_table(wh.read("pairs", object_id))
        p, n = grasps.contacts_of(pairs.grasp_a, pairs.grasp_b)
        points.append(p)
        normals.append(n)
    points, normals = np.concatenate(points), np.concatenate(normals)
    exact = payload.solve_payload(points, normals, config).payload_ok(config.payload_kg)
    ok, decided = payload.decide_payload_ok(points, normals, config, config.payload_kg)
    np.testing.assert_array_equal(ok, exact)
    assert decided.mean() > 0.8


def test_object_ref_accepts_mappings_and_typed_refs():
    mapping = {"object_id": "ab12", "source_sha256": "ff", "name": "chair_00", "n_pairs": 3}
    typed = SimpleNamespace(object_id="ab12", source_sha256="ff", name="chair_00")
    assert (
        object_ref(mapping)
        == object_ref(typed)
        == {
            "object_id": "ab12",
            "source_sha256": "ff",
            "name": "chair_00",
        }
    )
    with pytest.raises(ValueError, match="object_id"):
        object_ref({"name": "x"})


def test_cli_without_a_warehouse_is_a_one_line_error(tmp_path, isolated_prefect_env):
    result = subprocess.run(
        [sys.executable, "-m", "flows.cli", "physics", "--warehouse", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        env=isolated_prefect_env,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "no warehouse" in result.stderr

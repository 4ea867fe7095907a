"""closed_loop_success.sql (issue 20 item 5) on selection_checks rows written through the real
warehouse: success per method, its bootstrap interval over objects, the failure breakdown."""

from __future__ import annotations

import pytest

from da2_tasks.store.queries import connect, rows
from da2_tasks.store.warehouse import Warehouse
from schemas.records import SelectionChecks

# object -> its scenes' outcome per method: True (success) or the first failure
OUTCOMES = {
    "obj_a": {"always": [True, True], "never": ["collision", "slip"], "mixed": [True, True]},
    "obj_b": {"always": [True, True], "never": ["no_closure", "no_pair"], "mixed": [True, "slip"]},
    "obj_c": {"always": [True, True], "never": ["collision", "collision"], "mixed": ["slip"] * 2},
}


def _pick(method: str, outcome) -> dict:
    success = outcome is True
    clear = success or outcome == "slip"  # collision-free with closure: it was lifted
    return {
        "method": method,
        "status": "ok" if outcome != "no_pair" else "no_pair",
        "n_object_voxels": 100,
        "n_grasps": 10,
        "n_candidates": 0 if outcome == "no_pair" else 5,
        "mesh_collision": outcome == "collision",
        "table_collision": False,
        "gripper_collision": False,
        "collision_free": clear or outcome == "no_closure",
        "contacts_found": outcome != "no_pair",
        "antipodal": clear,
        "force_closure": clear,
        "label": 2 if clear else 0,
        "good": clear,
        "success": success,
        "lifted": success if clear else None,
        "failure": None if success else outcome,
        "score": 0.7 if clear else None,
    }


@pytest.fixture(scope="module")
def warehouse(tmp_path_factory):
    wh = Warehouse(tmp_path_factory.mktemp("checks") / "wh").init()
    for object_id, methods in OUTCOMES.items():
        for k in range(2):
            picks = tuple(_pick(m, outcomes[k]) for m, outcomes in methods.items())
            checks = SelectionChecks(picks, 1000, 0.08, 0.5, 0.6, 1.0)
            wh.write(
                "selection_checks",
                f"{object_id}-{k}",
                checks.to_table(f"{object_id}-{k}", object_id),
            )
    return wh


def _success(wh, scene_ids, seed=0):
    return {
        r["method"]: r
        for r in rows(
            connect(wh.root), "closed_loop_success", scene_ids=scene_ids, n_boot=400, seed=seed
        )
    }


def test_success_its_interval_and_where_picks_fail(warehouse):
    scenes = [f"{o}-{k}" for o in OUTCOMES for k in range(2)]
    found = _success(warehouse, scenes)
    assert set(found) == {"always", "never", "mixed"}
    for method, row in found.items():
        outcomes = [v for o in OUTCOMES.values() for v in o[method]]
        assert row["scenes"] == 6 and row["objects"] == 3
        assert row["success"] == pytest.approx(sum(v is True for v in outcomes) / 6)
        assert row["n_success"] == sum(v is True for v in outcomes)
        assert row["n_collision"] == outcomes.count("collision")
        assert row["n_slip"] == outcomes.count("slip") and row["n_no_pick"] == outcomes.count(
            "no_pair"
        )
        assert row["n_no_closure"] == outcomes.count("no_closure")
        failures = row["n_collision"] + row["n_no_closure"] + row["n_slip"] + row["n_no_pick"]
        assert row["n_success"] + failures == row["scenes"]
        # every draw averages objects whose success rates are 1, 0.5 and 0 (mixed) …
        per_object = [sum(v is True for v in o[method]) / 2 for o in OUTCOMES.values()]
        assert min(per_object) <= row["success_low"] <= row["success"] <= row["success_high"]
        assert row["success_high"] <= max(per_object)
    assert found["always"]["success_low"] == found["always"]["success_high"] == 1.0
    assert found["never"]["success_low"] == found["never"]["success_high"] == 0.0
    assert found["mixed"]["success_low"] < found["mixed"]["success_high"]  # objects differ
    assert _success(warehouse, scenes) == found  # seeded: the same draws every time


def test_only_the_given_scenes_count(warehouse):
    found = _success(warehouse, ["obj_a-0", "obj_a-1", "obj_c-0"])
    assert found["mixed"]["scenes"] == 3 and found["mixed"]["objects"] == 2
    assert found["mixed"]["success"] == pytest.approx(2 / 3)
    assert _success(warehouse, ["nowhere"]) == {}

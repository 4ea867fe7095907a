"""A dataset run with another gripper (issue 22): ``da2 dataset --gripper NAME|FILE``.

The real CLI and the real Prefect flow on the tiny preset: the grasps and pairs of the
Franka Hand and the 2F-140 keep today's invariants (checked independently, by the helpers of
test_gripper_sampling and test_measures), the run's tables carry the gripper; a user's file is
keyed by its content (moving it re-runs nothing, editing it re-runs every stage after ingest);
a bad ``--gripper`` is one line and exit status 2.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from da2_tasks.config import ConfigError, load_config
from da2_tasks.grasps.gripper import GRIPPER_DIR, load_gripper
from da2_tasks.grasps.pairing import GraspSet as PairingGrasps
from da2_tasks.objects import ingest
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from schemas.records import GraspSet, PairPhysics, PairSet
from tests.helpers import one_line, run_da2
from tests.test_gripper_sampling import check_grasp_invariants
from tests.test_measures import check_kept_pairs

RUN = ["dataset", "--preset", "tiny", "--limit", "2"]  # two objects, one scene each: ~40 s
# what the edit test compares: (table, shard key column of `objects` or `scenes`)
STAGE_TABLES = {
    "ingest": [("objects", "object")],
    "after": [
        ("grasps", "object"),
        ("pairs", "object"),
        ("pair_physics", "object"),
        ("scenes", "scene"),
        ("scene_reach", "scene"),
    ],
}


def _ids(root: Path) -> tuple[list[str], list[str]]:
    with Warehouse(root).connect() as con:
        objects = [r[0] for r in con.sql("select object_id from objects order by 1").fetchall()]
        scenes = [r[0] for r in con.sql("select scene_id from scenes order by 1").fetchall()]
    return objects, scenes


def _fingerprints(root: Path, which: str) -> dict[tuple[str, str], str | None]:
    wh, (objects, scenes) = Warehouse(root), _ids(root)
    return {
        (table, key): wh.shard_fingerprint(table, key)
        for table, kind in STAGE_TABLES[which]
        for key in (objects if kind == "object" else scenes)
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", ["franka_hand", "robotiq_2f140"])
def test_a_run_with_another_library_gripper_keeps_the_invariants(
    tmp_path, isolated_prefect_env, name
):
    root = tmp_path / "warehouse"
    result = run_da2([*RUN, "--gripper", name, "--warehouse", str(root)], isolated_prefect_env, 300)
    assert result.returncode == 0, result.stderr[-3000:]
    gripper, config = load_gripper(name), load_config("tiny")
    wh = Warehouse(root)
    with wh.connect() as con:
        ((stored,),) = con.execute("select config_json from runs").fetchall()
    assert json.loads(stored)["sampling"]["gripper"] == name  # the run's table says which
    objects, _scenes = _ids(root)
    assert len(objects) == 2
    for object_id in objects:
        mesh = ingest.load_normalised(wh.mesh_path(object_id))
        grasps = GraspSet.from_table(wh.read("grasps", object_id))
        assert len(grasps) > 0 and np.array_equal(grasps.grasp_id, np.arange(len(grasps)))
        check_grasp_invariants(mesh, grasps, gripper, config.sampling.approach_distance_m)
        pairs = PairSet.from_table(wh.read("pairs", object_id))
        assert len(pairs) > 0
        pairing = PairingGrasps(
            grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
        )
        check_kept_pairs(pairs, pairing, config.pairs, gripper)
        # the payload's per-contact limit: min(f_max_n, the gripper's 70 / 125 N) = 60 N
        physics = PairPhysics.from_table(wh.read("pair_physics", object_id))
        assert len(physics) == len(pairs)
        limit = min(config.physics.f_max_n, gripper.force_limit_n)
        assert np.all(np.asarray(physics.f_max) == limit)


def _edited_2f85(path: Path, palm_half_width_m: float = 0.0375) -> Path:
    """The library's 2F-85 file with its palm's half width (y) set (a user's own gripper)."""
    data = json.loads((GRIPPER_DIR / "robotiq_2f85.json").read_text())
    (palm,) = [b for b in data["boxes"] if b["name"] == "palm"]
    palm["min"][1], palm["max"][1] = -palm_half_width_m, palm_half_width_m
    data["name"] = "my_2f85"
    path.write_text(json.dumps(data, indent=2))
    return path


@pytest.mark.slow
def test_a_gripper_file_is_keyed_by_its_content(tmp_path, prefect_harness):
    """Moving the file re-runs nothing; editing one box re-runs every stage that depends on the
    gripper (sample, label, payload, render, reach) and not ingest."""
    from flows.pipeline import run_dataset

    root = tmp_path / "warehouse"
    (tmp_path / "a").mkdir()
    first = _edited_2f85(tmp_path / "a" / "gripper.json")

    def run(path: Path) -> dict:
        config = load_config("tiny", limit=1, sampling={"gripper": str(path)})
        summary = run_dataset(root, config, preset="tiny", echo=False)
        assert summary["n_failed"] == 0, summary["failures"]
        return summary

    built = run(first)
    assert built["n_cached"] == 0 and built["n_executed"] == built["n_tasks"] == 6
    ingested, after = _fingerprints(root, "ingest"), _fingerprints(root, "after")
    assert all(after.values()) and len(after) == 5

    moved = tmp_path / "b" / "renamed.json"
    moved.parent.mkdir()
    shutil.move(first, moved)
    again = run(moved)
    assert again["n_executed"] == 0 and again["n_cached"] == again["n_tasks"] == 6
    assert _fingerprints(root, "after") == after

    _edited_2f85(moved, palm_half_width_m=0.040)  # 5 mm wider palm: another gripper
    edited = run(moved)
    assert edited["n_cached"] == 1 and edited["n_executed"] == 5  # ingest alone is cached
    assert _fingerprints(root, "ingest") == ingested
    changed = _fingerprints(root, "after")
    assert all(changed[k] != after[k] for k in after), (changed, after)


def test_keys_hold_a_files_content_not_its_path(tmp_path):
    """Two paths of one content: equal keys; an edit: other keys; a library name: the keys it
    always had (its name and its file's hash)."""
    a = _edited_2f85(tmp_path / "a.json")
    b = tmp_path / "sub" / "b.json"
    b.parent.mkdir()
    shutil.copy(a, b)
    config_a = load_config("tiny", sampling={"gripper": str(a)})
    config_b = load_config("tiny", sampling={"gripper": str(b)})
    for stages in (("sampling",), ("sampling", "pairs", "scenes"), ("sampling", "physics")):
        assert config_a.stage_hash(*stages) == config_b.stage_hash(*stages)
    assert config_a.config_hash == config_b.config_hash
    assert keys.gripper_hash(str(a)) == keys.gripper_hash(str(b))
    assert str(tmp_path) not in json.dumps(config_a.key_dict())
    before = config_a.stage_hash("sampling")
    _edited_2f85(a, palm_half_width_m=0.040)
    assert config_a.stage_hash("sampling") != before
    assert keys.gripper_hash(str(a)) != keys.gripper_hash(str(b))
    library = load_config("tiny")
    assert library.key_dict()["sampling"]["gripper"] == "robotiq_2f85"
    assert keys.gripper_hash("robotiq_2f85") == load_gripper("robotiq_2f85").sha256


def test_a_relative_gripper_path_is_stored_absolute(tmp_path, monkeypatch):
    _edited_2f85(tmp_path / "mine.json")
    monkeypatch.chdir(tmp_path)
    config = load_config("tiny", sampling={"gripper": "mine.json"})
    assert config.sampling.gripper == str(tmp_path / "mine.json")
    with pytest.raises(ConfigError) as caught:
        load_config("tiny", sampling={"gripper": "missing.json"})
    assert "sampling.gripper" in str(caught.value) and "\n" not in str(caught.value)


def test_a_bad_gripper_is_one_line_and_exit_2(tmp_path, isolated_prefect_env):
    broken = _edited_2f85(tmp_path / "broken.json")
    data = json.loads(broken.read_text())
    data["boxes"][0]["max"][0] = data["boxes"][0]["min"][0] - 0.01  # an inverted pad box
    broken.write_text(json.dumps(data))
    toml = tmp_path / "c.toml"
    toml.write_text('[sampling]\ngripper = "no/such/gripper.json"\n')
    cases = {
        ("--gripper", "robotiq_2f99"): "'robotiq_2f85'",  # an unknown name lists the library
        ("--gripper", str(broken)): "broken.json",  # a broken file: its first problem
        ("--gripper", str(tmp_path / "none.json")): "no such file",
        ("--config", str(toml)): "sampling.gripper",
    }
    for flags, expected in cases.items():
        result = run_da2(
            [*RUN, *flags, "--warehouse", str(tmp_path / "w")], isolated_prefect_env, 60
        )
        assert result.returncode == 2, result.stderr
        assert expected in one_line(result), result.stderr
    assert not (tmp_path / "w").exists()  # refused before anything is written

"""The Parquet dataset: read without da2, round trip to identical tables, splits travel, and
importing our own exports does not double a dataset."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.interop import parquet
from da2_tasks.interop.common import InteropError
from da2_tasks.interop.exports import export_warehouse, import_folder
from da2_tasks.store.queries import connect
from da2_tasks.store.warehouse import Warehouse


@pytest.fixture(scope="module")
def exported(tiny_warehouse, tmp_path_factory):
    out = tmp_path_factory.mktemp("parquet") / "export"
    summary = export_warehouse(tiny_warehouse, out, parquet.PARQUET_FORMAT)
    return tiny_warehouse, out, summary


def table_rows(root: Path, table: str) -> str:
    """Every row of a view, in a canonical order, as text (NaN compares equal as 'nan')."""
    con = connect(root)
    return repr(con.sql("SELECT * FROM " + table + " ORDER BY ALL").to_arrow_table().to_pylist())


def counts(root: Path) -> dict[str, int]:
    from schemas import SCHEMAS

    con = connect(root)
    return {t: con.sql("SELECT count(*) FROM " + t).fetchall()[0][0] for t in SCHEMAS}


READER = """
import sys
for name in ("da2_tasks", "flows", "schemas", "da2"):
    sys.modules[name] = None  # any import of da2 fails: the folder must stand on its own
import hashlib, json
import duckdb, pandas as pd, pyarrow.parquet as pq
manifest = json.load(open("manifest.json"))
for entry in manifest["files"]:
    digest = hashlib.sha256(open(entry["path"], "rb").read()).hexdigest()
    assert digest == entry["sha256"], entry["path"]
report = {"pandas": {}, "duckdb": {}, "doc": {}}
for name, table in manifest["tables"].items():
    report["pandas"][name] = len(pd.read_parquet(table["file"]))
    report["duckdb"][name] = duckdb.sql(
        "SELECT count(*) FROM read_parquet(?)", params=[table["file"]]
    ).fetchall()[0][0]
schema = pq.read_schema("tables/grasps.parquet")
report["doc"] = schema.field("pose").metadata[b"doc"].decode()
labels = pd.read_parquet("views/pair_scores.parquet")
report["labels"] = sorted(int(v) for v in labels["label"].unique())
report["mesh_paths"] = pd.read_parquet("tables/objects.parquet")["mesh_path"].dropna().tolist()
print(json.dumps(report))
"""


def test_the_folder_reads_without_da2(exported):
    root, out, _ = exported
    manifest = json.loads((out / "manifest.json").read_text())
    run = subprocess.run(
        [sys.executable, "-I", "-c", READER], cwd=out, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    expected = counts(root)
    assert report["pandas"] == expected and report["duckdb"] == expected
    assert expected["grasps"] > 0 and expected["pairs"] > 0 and expected["scenes"] > 0
    assert "T_object_tcp" in report["doc"]  # the column docs travel in the schema
    assert report["labels"] == [0, 1, 2]
    assert all((out / p).is_file() for p in report["mesh_paths"]) and report["mesh_paths"]
    assert (out / "card" / "DATASET_CARD.md").is_file() and (out / "README.md").is_file()
    listed = {f["path"] for f in manifest["files"]}
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert listed == on_disk - {"manifest.json"}
    assert manifest["split"] == "all" and manifest["threshold_preset"] == "balanced"
    gripper = load_gripper("robotiq_2f85")  # the tiny run's: the manifest names it
    assert manifest["gripper"] == {
        "name": gripper.name,
        "sha256": gripper.sha256,
        "max_width_m": gripper.max_width_m,
    }


def test_round_trip_into_an_empty_warehouse_gives_identical_tables(exported, tmp_path):
    from schemas import SCHEMAS

    root, out, _ = exported
    target = tmp_path / "wh"
    summary = import_folder(target, out, parquet.PARQUET_FORMAT)
    assert summary.n_objects == counts(root)["objects"] and not summary.skipped
    for table in SCHEMAS:
        assert table_rows(target, table) == table_rows(root, table), table
    assert table_rows(target, "pair_scores") == table_rows(root, "pair_scores")
    for obj in connect(target).sql("SELECT mesh_path FROM objects").fetchall():
        assert (target / obj[0]).read_bytes() == (root / obj[0]).read_bytes()
    for scene in connect(target).sql("SELECT points_path FROM scenes").fetchall():
        assert (target / scene[0]).read_bytes() == (root / scene[0]).read_bytes()


def test_importing_our_own_exports_into_the_source_changes_nothing(exported, tmp_path):
    root, out, _ = exported
    target = tmp_path / "wh"
    shutil.copytree(root, target)
    before = counts(target)
    summary = import_folder(target, out, parquet.PARQUET_FORMAT)
    assert summary.n_objects == 0 and len(summary.skipped) == before["objects"]
    assert counts(target) == before
    h5_dir = tmp_path / "h5"
    export_warehouse(root, h5_dir, "da2-h5")
    summary = import_folder(target, h5_dir, "da2-h5")
    assert summary.n_objects == 0 and len(summary.skipped) == summary.n_files > 0
    assert "already here" in summary.skipped[0]
    assert counts(target) == before
    stripped = tmp_path / "stripped"  # the authors' datasets only: no ids, no extensions
    stripped.mkdir()
    for path in sorted(h5_dir.glob("*.h5")):
        with h5py.File(path, "r") as old, h5py.File(stripped / path.name, "w") as new:
            old.copy("grasps", new)
            old.copy("object", new)
    summary = import_folder(target, stripped, "da2-h5", meshes_dir=h5_dir)
    assert summary.n_objects == 0 and len(summary.skipped) == summary.n_files
    assert all("the same pairs" in line for line in summary.skipped)
    assert counts(target) == before


def test_a_damaged_export_is_refused(exported, tmp_path):
    _, out, _ = exported
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    with open(copy / "tables" / "pairs.parquet", "r+b") as handle:
        handle.seek(100)
        handle.write(b"\0\0\0\0")
    with pytest.raises(InteropError, match=r"pairs\.parquet: SHA-256 differs"):
        import_folder(tmp_path / "wh", copy, parquet.PARQUET_FORMAT)
    with pytest.raises(InteropError, match=r"no manifest\.json"):
        import_folder(tmp_path / "wh", tmp_path, parquet.PARQUET_FORMAT)
    with pytest.raises(InteropError, match="not empty"):
        export_warehouse(exported[0], out, parquet.PARQUET_FORMAT)


@pytest.fixture
def split_warehouse(tiny_warehouse, tmp_path):
    """A copy of the tiny warehouse with a known splits table (the real schema): two objects in
    val, one in test, the rest in train."""
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    shutil.rmtree(root / "tables" / "splits", ignore_errors=True)  # the dataset run's own split
    objects = connect(root).sql("SELECT object_id, category FROM objects ORDER BY 1").fetchall()
    names = ["val", "val", "test"] + ["train"] * (len(objects) - 3)
    n = len(objects)
    Warehouse(root).write(
        "splits",
        "default",
        {
            "split_set": ["default"] * n,
            "object_id": [o[0] for o in objects],
            "category": [o[1] for o in objects],
            "split": names,
            "seed": [0] * n,
            "val_fraction": [2 / n] * n,
            "test_fraction": [1 / n] * n,
            "split_hash": ["test-split"] * n,
        },
    )
    return root, {o[0]: s for o, s in zip(objects, names, strict=True)}


def test_exports_limited_to_a_split_record_it(split_warehouse, tmp_path):
    root, splits = split_warehouse
    val = sorted(k for k, v in splits.items() if v == "val")
    thresholds = (
        connect(root)
        .sql("SELECT any_value(threshold_medium), any_value(threshold_good) FROM pair_scores")
        .fetchall()[0]
    )
    out = tmp_path / "val"
    export_warehouse(root, out, parquet.PARQUET_FORMAT, split="val")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["split"] == "val" and manifest["objects_by_split"] == {"val": 2}
    assert (manifest["threshold_medium"], manifest["threshold_good"]) == thresholds
    assert manifest["tables"]["splits"]["rows"] == 2
    target = tmp_path / "imported"
    import_folder(target, out, parquet.PARQUET_FORMAT)
    con = connect(target)
    assert sorted(r[0] for r in con.sql("SELECT object_id FROM objects").fetchall()) == val
    assert sorted({r[0] for r in con.sql("SELECT object_id FROM pairs").fetchall()}) == val
    assert {r[0] for r in con.sql("SELECT object_id FROM scenes").fetchall()} == set(val)
    for fmt in ("da2-h5", "acronym-h5"):
        summary = export_warehouse(root, tmp_path / fmt, fmt, split="test")
        assert [p.stem for p in summary.files] == [k for k, v in splits.items() if v == "test"]
        with h5py.File(summary.files[0], "r") as h5:
            assert h5.attrs["da2_split"] == "test"
            assert h5["da2py/split"][()].decode() == "test"
            assert h5.attrs["da2_threshold_medium"] == pytest.approx(thresholds[0])
            assert h5.attrs["da2_threshold_good"] == pytest.approx(thresholds[1])
            assert h5.attrs["da2_threshold_preset"] == "balanced"


def test_split_without_a_splits_table_is_a_one_line_error(tiny_warehouse, tmp_path, capsys):
    from flows import cli

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    shutil.rmtree(root / "tables" / "splits")  # a warehouse without a split
    out, wh = str(tmp_path / "out"), str(root)
    code = cli.main(["export", "--format", "parquet", out, "--split", "train", "--warehouse", wh])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("da2 export: error: --split train:") and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_cli_export_and_import_parquet(tiny_warehouse, tmp_path, capsys):
    from flows import cli

    out = tmp_path / "out"
    assert (
        cli.main(["export", "--format", "parquet", str(out), "--warehouse", str(tiny_warehouse)])
        == 0
    )
    assert "split all" in capsys.readouterr().out
    target = str(tmp_path / "wh")
    assert cli.main(["import", "--format", "parquet", str(out), "--warehouse", target]) == 0
    assert cli.main(["import", "--format", "parquet", str(out), "--warehouse", target]) == 0
    assert "already in the warehouse" in capsys.readouterr().out
    assert cli.main(["import", "--format", "parquet", str(tmp_path), "--warehouse", target]) == 2

"""A self-contained Parquet dataset (``parquet``): one folder that pandas, polars, DuckDB or
Hugging Face ``datasets`` read without da2 installed, and that ``da2 import`` reads back.

Layout of ``da2 export --format parquet DIR [--split train|val|test]``::

    DIR/README.md                  how to load it (pandas, polars, DuckDB, datasets)
    DIR/manifest.json              format, split, label thresholds, the run's gripper (name,
                                   content hash, max width), tables (rows, doc), and every
                                   file with its size and SHA-256
    DIR/tables/<table>.parquet     every warehouse table, compacted: one file per table, its
                                   pyarrow schema with per-column docs (unit, frame)
    DIR/views/pair_scores.parquet  the derived pair_scores view (q_for, q_dex, q_tor, score,
                                   label and the thresholds), as the source warehouse computed it
    DIR/meshes/<object_id>.ply     the normalised meshes (objects.mesh_path is relative to DIR)
    DIR/clouds/<scene_id>.npz      the scenes' object clouds (scenes.points_path, relative to DIR)
    DIR/card/DATASET_CARD.md       the dataset card of the exported rows (and its manifest.json)

Rows are sorted by their scalar columns, so the same warehouse exports to the same bytes. With
``--split``, object tables keep the objects of that split of the ``splits`` table, scene tables
the scenes of those objects; the ``runs`` table travels whole. ``views/pair_scores.parquet`` keeps
the source's normalisation and thresholds (computed over its training split), which a warehouse
of one split alone would recompute differently; the manifest records the split and thresholds.

``da2 import --format parquet DIR`` checks every file against the manifest's SHA-256, every
table against its schema and the manifest's row count, every mesh and cloud the rows name
(inside DIR, listed); only then writes each table's rows as shards (by ``schemas.PARTITION_KEY``)
and copies meshes and clouds — all into a staging folder committed at the end
(``common.staged_import``), so a refused import leaves the warehouse as it was. Objects
already in the warehouse (the same object_id, or the same ``source_sha256``) are skipped with
their rows, scenes and files; runs already present are skipped too — importing our own export
into its source warehouse changes nothing. Tables this version does not know are skipped with a
message.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from da2_tasks.config import InteropConfig
from da2_tasks.interop.common import (
    ALL_SPLITS,
    ExportMetadata,
    ExportSummary,
    InteropError,
    confined,
    export_gripper,
    staged_import,
)
from da2_tasks.interop.da2_h5 import ImportSummary, present_objects
from da2_tasks.store.files import atomic_write_table, write_public
from da2_tasks.store.files import file_sha256 as sha256_file
from da2_tasks.store.warehouse import Warehouse

PARQUET_FORMAT = "parquet"
LAYOUT = "da2-parquet"
LAYOUT_VERSION = 1
MANIFEST = "manifest.json"
EXPORTED_VIEWS = ("pair_scores",)
IMPORTED_SHARD = "imported"  # shard of a table whose partition key is not one of its columns


def _scalar_columns(schema: pa.Schema) -> list[str]:
    return [
        f.name
        for f in schema
        if not (pa.types.is_list(f.type) or pa.types.is_fixed_size_list(f.type))
    ]


def sorted_rows(data: pa.Table) -> pa.Table:
    keys = _scalar_columns(data.schema)
    return data.sort_by([(k, "ascending") for k in keys]) if keys and data.num_rows else data


def read_view(con, name: str) -> pa.Table:
    """All rows of a view; ``name`` comes from schemas.SCHEMAS or EXPORTED_VIEWS, checked."""
    if not name.replace("_", "").isalnum():
        raise InteropError(f"table name {name!r} is not a plain identifier")
    return con.sql("SELECT * FROM " + name).to_arrow_table()


def _keep(data: pa.Table, objects: set[str] | None, scenes: set[str] | None) -> pa.Table:
    """Rows of the exported objects / scenes (None: all)."""
    if objects is not None and "object_id" in data.column_names:
        return data.filter(pc.is_in(data["object_id"], pa.array(sorted(objects), pa.string())))
    if scenes is not None and "scene_id" in data.column_names:
        return data.filter(pc.is_in(data["scene_id"], pa.array(sorted(scenes), pa.string())))
    return data


def _write_parquet(data: pa.Table, path: Path) -> None:
    atomic_write_table(data, path)
    os.chmod(path, 0o644)


def copy_public(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    os.chmod(target, 0o644)


def write_card_for(root: Path, out_dir: Path) -> list[Path]:
    """The reports' dataset card of warehouse ``root`` into ``out_dir`` (reports/card.py when it
    exists, else reports/stats.py)."""
    try:
        from da2_tasks.reports.card import write_card
    except ImportError:
        from da2_tasks.reports.stats import write_card
    return [Path(p) for p in write_card(root, out_dir)]


def export_parquet(
    con,
    root: Path,
    out_dir: Path,
    metadata: ExportMetadata,
    config: InteropConfig = InteropConfig(),
    card: bool = True,
) -> ExportSummary:
    """Write the self-contained Parquet dataset of warehouse ``root`` (module docstring) into
    the empty folder ``out_dir`` (``con``: the warehouse's views)."""
    from schemas import PARTITION_KEY, SCHEMAS, TABLE_DOCS

    root, out_dir = Path(root), Path(out_dir)
    summary = ExportSummary(format=PARQUET_FORMAT, out_dir=out_dir, split=metadata.split)
    objects = read_view(con, "objects")
    scenes = read_view(con, "scenes")
    keep_objects = None if metadata.split == ALL_SPLITS else set(metadata.object_splits)
    if keep_objects is not None:
        scenes = _keep(scenes, keep_objects, None)
    keep_scenes = None if keep_objects is None else set(scenes["scene_id"].to_pylist())

    tables: dict[str, dict] = {}
    for name, schema in SCHEMAS.items():
        data = sorted_rows(_keep(read_view(con, name), keep_objects, keep_scenes).cast(schema))
        rel = f"tables/{name}.parquet"
        _write_parquet(data, out_dir / rel)
        tables[name] = {
            "file": rel,
            "rows": data.num_rows,
            "partition_key": PARTITION_KEY[name],
            "doc": TABLE_DOCS.get(name, ""),
        }
        summary.n_rows += data.num_rows
    views = {}
    for name in EXPORTED_VIEWS:
        data = sorted_rows(_keep(read_view(con, name), keep_objects, keep_scenes))
        rel = f"views/{name}.parquet"
        _write_parquet(data, out_dir / rel)
        views[name] = {"file": rel, "rows": data.num_rows}

    kept = _keep(objects, keep_objects, None).to_pylist()
    summary.n_objects = sum(1 for o in kept if o["status"] == "ok")
    for path in sorted({o["mesh_path"] for o in kept if o["mesh_path"]}):
        if (root / path).is_file():
            copy_public(root / path, out_dir / path)
        else:
            summary.skipped.append(f"{path}: mesh file missing in the warehouse")
    for path in sorted({s for s in scenes["points_path"].to_pylist() if s}):
        if (root / path).is_file():
            copy_public(root / path, out_dir / path)
        else:
            summary.skipped.append(f"{path}: cloud file missing in the warehouse")
    write_public(readme(metadata).encode(), out_dir / "README.md")

    from da2_tasks.versions import kernel_versions

    manifest = {
        "format": LAYOUT,
        "layout_version": LAYOUT_VERSION,
        "kernel_versions": kernel_versions(),
        "card": "card/DATASET_CARD.md describes the exported rows alone; with a split, its "
        "classes are recomputed over that split, while views/pair_scores.parquet keeps the "
        "source warehouse's labels and the thresholds recorded here",
        **metadata.as_dict(),
        "gripper": _gripper_entry(export_gripper(con, config)),
        "objects_by_split": _split_counts(metadata),
        "tables": tables,
        "views": views,
    }
    write_manifest(out_dir, manifest)
    if card:  # the card of exactly the exported rows: built from a warehouse made of them
        with tempfile.TemporaryDirectory(prefix="da2-card-") as tmp:
            import_parquet(Path(tmp) / "warehouse", out_dir, config)
            write_card_for(Path(tmp) / "warehouse", out_dir / "card")
        write_manifest(out_dir, manifest)
    summary.files = sorted(p for p in out_dir.rglob("*") if p.is_file())
    return summary


def _gripper_entry(gripper) -> dict[str, object]:
    """The manifest's gripper: the one the grasps were made with (also in runs.config_json)."""
    return {"name": gripper.name, "sha256": gripper.sha256, "max_width_m": gripper.max_width_m}


def _split_counts(metadata: ExportMetadata) -> dict[str, int]:
    counts: dict[str, int] = {}
    for split in metadata.object_splits.values():
        counts[split] = counts.get(split, 0) + 1
    return counts


def write_manifest(out_dir: Path, manifest: dict) -> Path:
    files = [
        {
            "path": str(p.relative_to(out_dir)),
            "bytes": p.stat().st_size,
            "sha256": sha256_file(p),
        }
        for p in sorted(out_dir.rglob("*"))
        if p.is_file() and p != out_dir / MANIFEST
    ]
    text = json.dumps({**manifest, "files": files}, indent=1, sort_keys=True, default=str)
    return write_public(text.encode(), out_dir / MANIFEST)


def readme(metadata: ExportMetadata) -> str:
    """The folder's README: what it holds and how to load it without da2."""
    return f"""# DA² dual-arm grasp dataset (Parquet)

Split: `{metadata.split}`. Label thresholds ({metadata.threshold_preset}): medium ≥
{metadata.threshold_medium}, good ≥ {metadata.threshold_good}. `manifest.json` lists every file
with its SHA-256, every table with its row count; each Parquet column carries its unit and frame
in its field metadata (`doc`).

- `tables/objects.parquet`, `grasps.parquet`, `pairs.parquet`, … — one file per table
- `views/pair_scores.parquet` — pairs with q_for, q_dex, q_tor, score and label (0 bad, 1
  medium, 2 good)
- `meshes/<object_id>.ply` (object frame: z-up, metres; `objects.mesh_path`), `clouds/`
- `card/DATASET_CARD.md` — the dataset card of these rows (with a split, its classes are
  recomputed over the split; `views/pair_scores.parquet` keeps the source's labels)

Poses are row-major 4×4 `T_object_tcp` (16 floats): +z approach, +x closing axis (contact 2 →
contact 1), origin at the contacts' midpoint.

```python
import pandas as pd
pairs = pd.read_parquet("views/pair_scores.parquet")

import polars as pl
grasps = pl.read_parquet("tables/grasps.parquet")

import duckdb
duckdb.sql("SELECT label, count(*) FROM 'views/pair_scores.parquet' GROUP BY label").show()

from datasets import load_dataset
ds = load_dataset("parquet", data_files={{"train": "views/pair_scores.parquet"}})
```
"""


# ----------------------------------------------------------------------------------------------
# Import
# ----------------------------------------------------------------------------------------------


def read_manifest(in_dir: Path) -> dict:
    path = Path(in_dir) / MANIFEST
    if not path.is_file():
        raise InteropError(f"{in_dir}: no {MANIFEST} (not a da2 Parquet export)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise InteropError(f"{path}: not JSON ({error})") from error
    if manifest.get("format") != LAYOUT:
        raise InteropError(f"{path}: format {manifest.get('format')!r}, expected {LAYOUT!r}")
    return manifest


def verify(in_dir: Path, manifest: dict) -> None:
    """Every file the manifest lists is inside ``in_dir`` and exists with its SHA-256
    (InteropError naming the first that does not)."""
    for entry in manifest.get("files", []):
        path = confined(in_dir, entry["path"], f"{MANIFEST} file")
        if not path.is_file():
            raise InteropError(f"{path}: listed in {MANIFEST} but missing")
        if sha256_file(path) != entry["sha256"]:
            raise InteropError(f"{path}: SHA-256 differs from {MANIFEST} (damaged or edited)")


@dataclass
class _Export:
    """A Parquet export read and checked whole, before anything is written."""

    tables: dict[str, pa.Table]  # table → its rows, exactly its schema
    unknown: list[str]  # tables this version of da2 does not know
    files: set[str]  # the manifest's files (relative paths)


def read_export(in_dir: Path, manifest: dict) -> _Export:
    """Every table of the export, checked against its schema and the manifest's row count, and
    every mesh and cloud its rows name present (InteropError naming the first problem)."""
    from da2_tasks.store.files import SchemaError, to_table
    from schemas import SCHEMAS

    verify(in_dir, manifest)
    files = {entry["path"] for entry in manifest.get("files", [])}
    tables, unknown = {}, []
    for name, entry in sorted(manifest.get("tables", {}).items()):
        if name not in SCHEMAS:
            unknown.append(name)
            continue
        if entry["file"] not in files:
            raise InteropError(f"{entry['file']}: table {name} not listed (with its SHA-256)")
        path = confined(in_dir, entry["file"], f"table {name}'s file")
        try:
            data = pq.read_table(path)
        except (OSError, pa.ArrowException) as error:
            raise InteropError(f"{path}: not a readable Parquet file ({error})") from error
        columns, expected = set(data.column_names), set(SCHEMAS[name].names)
        if columns != expected:
            raise InteropError(
                f"{path}: table {name} has columns {sorted(columns - expected)} it should not "
                f"and lacks {sorted(expected - columns)}"
            )
        try:
            data = to_table(name, data)
        except SchemaError as error:
            raise InteropError(f"{path}: {error}") from error
        if data.num_rows != entry.get("rows"):
            raise InteropError(
                f"{path}: {data.num_rows} rows, {MANIFEST} records {entry.get('rows')} "
                "(truncated or edited)"
            )
        tables[name] = data
    for table, column, folder in (
        ("objects", "mesh_path", "meshes"),
        ("scenes", "points_path", "clouds"),
    ):
        for rel in tables[table][column].to_pylist() if table in tables else []:
            if rel is None:
                continue
            path = confined(in_dir, rel, f"{table}.{column}")
            if Path(rel).parts[0] != folder or rel not in files:
                raise InteropError(
                    f"{table}.{column} {rel!r}: not a {folder}/ file the export lists"
                )
    return _Export(tables, unknown, files)


def import_parquet(
    root: Path, in_dir: Path, config: InteropConfig = InteropConfig()
) -> ImportSummary:
    """Load a Parquet export into warehouse ``root`` (module docstring: what is skipped).

    Whole or nothing: every file is checked (``read_export``) before the rows are staged and
    committed (``common.staged_import``); on any problem the warehouse is left as it was.
    """
    from schemas import PARTITION_KEY

    in_dir = Path(in_dir)
    if not in_dir.is_dir():
        raise InteropError(f"import folder not found: {in_dir}")
    export = read_export(in_dir, read_manifest(in_dir))
    wh = Warehouse(Path(root)).init()
    ids, shas = present_objects(wh)
    with wh.connect() as con:
        present_runs = {r[0] for r in con.sql("SELECT run_id FROM runs").fetchall()}
    summary = ImportSummary(in_dir=in_dir)
    summary.skipped += [f"table {name}: unknown to this version of da2" for name in export.unknown]
    empty = pa.table({"object_id": pa.array([], pa.string())})
    objects = export.tables.get("objects", empty).to_pylist()
    skip_objects = {
        o["object_id"] for o in objects if o["object_id"] in ids or o.get("source_sha256") in shas
    }
    summary.skipped += [f"object {o}: already in the warehouse" for o in sorted(skip_objects)]
    scenes = export.tables.get("scenes", empty).to_pylist()
    skip_scenes = {s["scene_id"] for s in scenes if s["object_id"] in skip_objects}
    skip = {"object_id": skip_objects, "scene_id": skip_scenes, "run_id": present_runs}
    with staged_import(wh.root) as staging:
        for name, data in export.tables.items():
            key = PARTITION_KEY[name]
            if key not in data.column_names:  # a table kept in one shard: one shard again
                if data.num_rows:
                    staging.write(name, IMPORTED_SHARD, data)
                summary.n_rows[name] = data.num_rows
                continue
            kept = data.filter(
                pc.invert(pc.is_in(data[key], pa.array(sorted(skip.get(key, ())), data[key].type)))
            )
            for value, indices in _groups(kept[key]).items():
                staging.write(name, value, kept.take(indices))
            summary.n_rows[name] = kept.num_rows
        for obj in objects:
            if obj["object_id"] in skip_objects:
                continue
            summary.object_ids.append(obj["object_id"])
            summary.n_objects += obj["status"] == "ok"
            if obj["mesh_path"]:
                _copy_into(in_dir / obj["mesh_path"], staging.root / obj["mesh_path"])
        for scene in scenes:
            if scene["scene_id"] not in skip_scenes and scene.get("points_path"):
                _copy_into(in_dir / scene["points_path"], staging.root / scene["points_path"])
    summary.n_files = len(export.files)
    summary.n_grasps = summary.n_rows.get("grasps", 0)
    summary.n_pairs = summary.n_rows.get("pairs", 0)
    # manifest, compaction and da2.duckdb: the command's end (flows/finish.py finish_stage)
    return summary


def _groups(values: pa.ChunkedArray) -> dict[str, np.ndarray]:
    """{value as text: its row indices} of a partition-key column (first-seen order)."""
    groups: dict[str, list[int]] = {}
    for index, value in enumerate(values.to_pylist()):
        groups.setdefault(str(value), []).append(index)
    return {value: np.asarray(rows) for value, rows in groups.items()}


def _copy_into(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)

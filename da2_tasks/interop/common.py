"""What every export and import shares: errors, summaries, atomic h5 writes, the split filter
and the metadata (split, label thresholds) each export records, and the two guarantees:

- **An export is written whole or not at all** (``interop.staging.staged_folder``, the one
  mechanism of every export, model exports included): into a temporary folder beside the
  target, renamed to it at the end; a failure (disk full, Ctrl-C, a bad object) removes it.
  The target must be a new or empty folder — one holding files, or a warehouse, is refused
  unless ``overwrite`` (then replaced once the new export is complete) — and never the
  warehouse being exported, a folder inside it, or one holding it.
- **An import is committed whole or not at all** (``staged_import``): every file is read and
  checked first, its rows written into a staging warehouse inside the target (``.<pid>-import
  .tmp``), which is moved into place shard by shard under the warehouse lock only when
  everything was read; a failure removes it and leaves the warehouse exactly as it was, so the
  same import can simply be run again.

Paths that a file names (an h5 file's ``object/file``, a Parquet export's table files, meshes
and clouds) are confined to the folder they are relative to (``confined``): an absolute path or
one through ``..`` is refused, never read or written.

Splits travel: ``da2 export --split train|val|test`` limits an export to the objects of that
split of the ``splits`` table (columns object_id, category, split) and records the split and
the label thresholds (``pair_scores.threshold_preset``, ``threshold_medium``,
``threshold_good``) in the files' attributes or the Parquet manifest, so that a downstream
training repository uses the same split and the same classes.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from da2_tasks.config import InteropConfig
from da2_tasks.store.files import EMPTY_SHARD, note_write, remove_abandoned_temp_files
from da2_tasks.store.warehouse import Warehouse, warehouse_lock

SPLITS = ("train", "val", "test")
ALL_SPLITS = "all"  # the split recorded by an export that --split did not limit


class InteropError(ValueError):
    """A file that does not follow its layout, or an export/import that cannot be made."""


@dataclass
class ExportSummary:
    format: str
    out_dir: Path
    files: list[Path] = field(default_factory=list)
    n_objects: int = 0
    n_rows: int = 0  # pairs (da2-h5), single grasps (acronym-h5) or table rows (parquet)
    skipped: list[str] = field(default_factory=list)
    split: str = ALL_SPLITS


@dataclass(frozen=True)
class ExportMetadata:
    """What every export records besides its data (attributes / manifest)."""

    split: str  # 'train' | 'val' | 'test' | 'all'
    threshold_preset: str | None  # 'balanced' or 'paper'
    threshold_medium: float | None  # pair_scores: score ≥ this is medium
    threshold_good: float | None  # ... and ≥ this good
    object_splits: dict[str, str]  # object_id → its split ('' when the object has none)

    def attrs(self) -> dict[str, object]:
        """As h5 attributes (NaN / '' where unknown: h5 attributes hold no None)."""
        return {
            "da2_split": self.split,
            "da2_threshold_preset": self.threshold_preset or "",
            "da2_threshold_medium": np.nan
            if self.threshold_medium is None
            else self.threshold_medium,
            "da2_threshold_good": np.nan if self.threshold_good is None else self.threshold_good,
        }

    def as_dict(self) -> dict[str, object]:
        return {
            "split": self.split,
            "threshold_preset": self.threshold_preset,
            "threshold_medium": self.threshold_medium,
            "threshold_good": self.threshold_good,
        }


def exportable_objects(con, root: Path, metadata: ExportMetadata, summary: ExportSummary):
    """The 'ok' objects with pairs of the export's split whose normalised mesh is in the
    warehouse, each with its simulated lifts (None unless the physics stage simulated some of
    its pairs: only then does an export carry simulated-lift datasets); objects without a
    mesh are noted in ``summary.skipped``. Yields (export_objects row, lift rows | None)."""
    from da2_tasks.store.queries import rows

    for obj in rows(con, "export_objects"):
        object_id = obj["object_id"]
        if not in_split(metadata, object_id):
            continue
        if obj["mesh_path"] is None or not (Path(root) / obj["mesh_path"]).is_file():
            summary.skipped.append(f"{object_id}: no normalised mesh in the warehouse")
            continue
        yield obj, rows(con, "pair_lift_results", object_id=object_id) or None


def export_objects(con, root: Path, metadata: ExportMetadata, summary: ExportSummary, query, write):
    """The per-object exports' loop (da2-h5, acronym-h5): for each exportable object
    (``exportable_objects``), its rows of the committed ``query``, written by
    ``write(obj, rows, lifts) -> Path``; the summary counts files, rows and objects."""
    from da2_tasks.store.queries import rows

    for obj, lifts in exportable_objects(con, root, metadata, summary):
        found = rows(con, query, object_id=obj["object_id"])
        summary.files.append(write(obj, found, lifts))
        summary.n_rows += len(found)
        summary.n_objects += 1
    return summary


def export_metadata(con, split: str | None) -> ExportMetadata:
    """The split filter and label thresholds of an export; raises InteropError when ``split``
    is asked for but the warehouse has no splits."""
    from da2_tasks.store.queries import rows

    object_splits: dict[str, str] = {}
    if split is not None:
        if split not in SPLITS:
            raise InteropError(f"unknown split {split!r}; choose one of {SPLITS}")
        counts = rows(con, "split_counts")
        if not counts:
            raise InteropError(
                f"--split {split}: the warehouse has no splits table (or it is empty); "
                "make the splits first"
            )
        object_splits = {
            r["object_id"]: r["split"] for r in rows(con, "split_objects", split=split)
        }
    thresholds = rows(con, "label_thresholds")[0]
    return ExportMetadata(
        split=split or ALL_SPLITS,
        threshold_preset=thresholds["threshold_preset"],
        threshold_medium=thresholds["threshold_medium"],
        threshold_good=thresholds["threshold_good"],
        object_splits=object_splits,
    )


def in_split(metadata: ExportMetadata, object_id: str) -> bool:
    return metadata.split == ALL_SPLITS or object_id in metadata.object_splits


def write_text(group, name: str, value: str | list[str]) -> None:
    """A string dataset (or a list of strings: a 1-D one) as ACRONYM's files store theirs:
    variable-length UTF-8, which h5py reads back with ``[()]`` as ``bytes`` (their loader calls
    ``.decode('utf-8')`` on it)."""
    import h5py

    group.create_dataset(name, data=value, dtype=h5py.string_dtype("utf-8"))


def write_h5(path: Path, fill) -> Path:
    """Write an h5 file through a temporary file and os.replace (no partial file is left)."""
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{os.getpid()}-", suffix=".h5.tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as handle:
            fill(handle)
        os.chmod(tmp, 0o644)  # exports are for others to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def gripper_model(config: InteropConfig):
    """The gripper ``config`` names (imports: the grasps of a file read without a run)."""
    from da2_tasks.grasps.gripper import load_gripper

    return load_gripper(config.gripper)


def export_gripper(con, config: InteropConfig, arm: str = "gripper"):
    """The gripper an export's grasps were made with: the one the warehouse's latest run
    sampled with (``sampling.gripper`` of ``runs.config_json``; ``arm`` 'gripper_b': arm B's of
    a mixed run), else ``config``'s (a warehouse of imports only). InteropError when that
    gripper cannot be loaded; None for arm B when the run had one gripper."""
    from da2_tasks.grasps.gripper import GripperFileError, load_gripper
    from da2_tasks.reports.collect import latest_run_config

    run = latest_run_config(con)
    spec = run.get("sampling", {}).get(arm) if run else getattr(config, arm)
    if spec is None and arm == "gripper":
        spec = config.gripper
    if spec is None:
        return None
    try:
        return load_gripper(spec)
    except (FileNotFoundError, GripperFileError) as error:
        reason = str(error).splitlines()[0]
        raise InteropError(f"the run's gripper {spec!r} cannot be loaded: {reason}") from None


def arm_grippers(con, config: InteropConfig) -> tuple:
    """(arm A's, arm B's) gripper models of an export (``export_gripper``; arm B's is arm A's
    unless the run — or, without a run, ``interop.gripper_b`` — names another: mixed pairs)."""
    gripper = export_gripper(con, config)
    return gripper, export_gripper(con, config, "gripper_b") or gripper


def array(rows: list[dict], key: str, width: int) -> np.ndarray:
    """A list-valued column of row dicts as an (n, width) float64 array."""
    return np.array([r[key] for r in rows], dtype=np.float64).reshape(len(rows), width)


# ----------------------------------------------------------------------------------------------
# Whole or nothing: staged imports, confined paths (export folders: interop.staging)
# ----------------------------------------------------------------------------------------------


def confined(root: Path, name: str, what: str) -> Path:
    """``root / name`` for a relative ``name`` that stays inside ``root`` (lexically: no
    absolute path, no ``..``); InteropError naming ``what`` otherwise."""
    path = PurePosixPath(str(name).replace("\\", "/"))
    if not str(name) or path.is_absolute() or ".." in path.parts or Path(name).is_absolute():
        raise InteropError(f"{what} {name!r} is not a path inside {root} (absolute or ../)")
    return Path(root) / path


@contextlib.contextmanager
def staged_import(root: Path) -> Iterator[Warehouse]:
    """A staging warehouse inside ``root`` to write an import into, committed into ``root``
    when the with-block ends, removed either way (module docstring)."""
    wh = Warehouse(Path(root)).init()
    remove_abandoned_temp_files(wh.root, recursive=False)  # a killed import's staging folder
    staging = Warehouse(wh.root / f".{os.getpid()}-import.tmp")
    staging.root.mkdir()
    try:
        yield staging
        _commit(staging, wh)
    finally:
        shutil.rmtree(staging.root, ignore_errors=True)


def _commit(staging: Warehouse, wh: Warehouse) -> None:
    """Move every shard folder and file of ``staging`` to its place in ``wh`` (renames, under
    the warehouse lock); a failure midway moves back what was moved."""
    moves: list[tuple[Path, Path]] = []
    tables = set()
    for folder in sorted(staging.tables_dir.glob("*/shard=*")):
        if folder.name != f"shard={EMPTY_SHARD}":
            moves.append((folder, wh.tables_dir / folder.parent.name / folder.name))
            tables.add(folder.parent.name)
    for kind in ("meshes", "clouds"):
        moves += [(f, wh.root / kind / f.name) for f in sorted((staging.root / kind).glob("*"))]
    aside = staging.root / "replaced"
    done: list[tuple[Path, Path]] = []  # (from, to) of each rename made, to undo
    with warehouse_lock(wh.root):
        try:
            for index, (source, target) in enumerate(moves):
                target.parent.mkdir(parents=True, exist_ok=True)
                if target.exists():  # a shard folder of an earlier import: kept until the end
                    old = aside / str(index)
                    old.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(target, old)
                    done.append((target, old))
                os.replace(source, target)
                done.append((source, target))
        except BaseException:
            for before, after in reversed(done):
                os.replace(after, before)
            raise
        for table in sorted(tables):
            note_write(wh.root, table)

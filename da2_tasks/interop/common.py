"""What every export and import shares: errors, summaries, atomic h5 writes, the split filter
and the metadata (split, label thresholds) each export records.

Splits travel: ``da2 export --split train|val|test`` limits an export to the objects of that
split of the ``splits`` table (columns object_id, category, split) and records the split and
the label thresholds (``pair_scores.threshold_preset``, ``threshold_medium``,
``threshold_good``) in the files' attributes or the Parquet manifest, so that a downstream
training repository uses the same split and the same classes.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from da2_tasks.config import InteropConfig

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


def write_text(group, name: str, value: str) -> None:
    """A string dataset as ACRONYM's files store theirs: variable-length UTF-8, which h5py reads
    back with ``[()]`` as ``bytes`` (their loader calls ``.decode('utf-8')`` on it)."""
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
    from da2_tasks.grasps.gripper import load_gripper

    return load_gripper(config.gripper)


def array(rows: list[dict], key: str, width: int) -> np.ndarray:
    """A list-valued column of row dicts as an (n, width) float64 array."""
    return np.array([r[key] for r in rows], dtype=np.float64).reshape(len(rows), width)

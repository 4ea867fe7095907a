"""A Hugging Face dataset repository folder (``hf``): what a user would push to the Hub, loadable
with one line of ``datasets`` (``load_dataset(DIR, "pairs", split="train")``), DuckDB or pandas,
without da2. Nothing is uploaded.

Layout of ``da2 export --format hf DIR``::

    DIR/README.md                              the dataset card: YAML front matter (one config
                                               per table, its train/validation/test splits) and
                                               prose generated from the schemas and the config
    DIR/data/<config>/<split>-00000-of-0000N.parquet
                                               the rows of each config and split (zstd, row
                                               groups and file sizes: ``HubLayout``)
    DIR/meshes/<object_id>.ply                 normalised meshes (objects.mesh_path, relative)
    DIR/clouds/<scene_id>.npz                  scene clouds (scenes.points_path, relative)
    DIR/provenance/DATASET_CARD.md, manifest.json
                                               the source warehouse's card and manifest; the
                                               card states the manifest's SHA-256
    DIR/manifest.json                          format, dataset version, label settings, the
                                               latest run's configuration, rows per config and
                                               split, and every file with its SHA-256

Configs (``CONFIGS``) and their sources: objects, grasps, pairs (the ``pair_scores`` view: the
measures with Q_for, Q_dex, Q_tor, the score and the class), scenes, scene_pairs, splits,
physics (``pair_physics``), lifts (``pair_lifts``), reach (``scene_reach``). Splits follow the
``splits`` table (by object): ``train``, ``validation`` (the table's 'val'), ``test``; a row whose
object has no split (rejected objects) goes to ``unassigned``. Only splits with rows are written
and declared (``datasets`` refuses a declared split without data), and a config without any row
(``lifts`` before ``da2 lift``) is left out; the card's table says which. Each Parquet column
carries its unit and frame in its field metadata (``doc``), the card's column tables are
generated from the same docs.

The folder is written into a temporary folder beside DIR and renamed at the end
(``staging.staged_folder``, as every export): a failed export leaves nothing under DIR; a
non-empty DIR is refused unless ``--overwrite``. Rows are sorted by their scalar columns and no
time stamp is written, so the same warehouse exports to the same bytes.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from da2_tasks.config import InteropConfig
from da2_tasks.interop.common import ALL_SPLITS, ExportMetadata, ExportSummary, InteropError

HF_FORMAT = "hf"
LAYOUT = "da2-hf"
LAYOUT_VERSION = 1
MANIFEST = "manifest.json"
CARD = "README.md"
DATA_DIR = "data"
PROVENANCE_DIR = "provenance"
# The warehouse's split names → the Hub's (its loaders and viewer know these three by name).
HUB_SPLITS = {"train": "train", "val": "validation", "test": "test"}
UNASSIGNED = "unassigned"  # rows of objects the splits table does not hold (rejected objects)
DEFAULT_CONFIG = "pairs"  # what `load_dataset(DIR)` loads without a config name


@dataclass(frozen=True)
class HubLayout:
    """How the Parquet files are cut for streaming and the Hub's viewer."""

    row_group_bytes: int = 64 * 2**20  # in-memory (Arrow) bytes per row group: a streaming
    #   reader holds one row group at a time; the Hub's viewer reads row groups up to 286 MiB
    #   and recommends 100–300 MB, so 64 MiB stays well inside with decoding overhead
    max_file_bytes: int = 500 * 10**6  # in-memory bytes per file: above it a split is cut into
    #   several files (datasets' push_to_hub shards at 500 MB, the same size)
    content_defined_chunking: bool = True  # Parquet pages cut by content (pyarrow ≥ 21): a new
    #   version of the dataset re-uploads only the pages that changed (the Hub's Xet storage
    #   deduplicates equal pages); deterministic, readable by every Parquet reader
    page_index: bool = True  # page index (column and offset indexes): readers skip pages by
    #   their statistics, as the Hub's viewer does when it pages through rows

    def __post_init__(self):
        if self.row_group_bytes < 1 or self.max_file_bytes < 1:
            raise ValueError(
                f"row_group_bytes and max_file_bytes must be ≥ 1 byte, got "
                f"{self.row_group_bytes} and {self.max_file_bytes}"
            )
        if self.row_group_bytes > self.max_file_bytes:
            raise ValueError(
                f"row_group_bytes ({self.row_group_bytes}) exceeds max_file_bytes "
                f"({self.max_file_bytes}): a file holds whole row groups"
            )


@dataclass(frozen=True)
class HubConfig:
    """One config of the dataset repository: a warehouse table or view."""

    name: str  # config name (data/<name>/)
    source: str  # the warehouse table or view its rows come from

    @property
    def schema(self) -> pa.Schema:
        from schemas import SCHEMAS, VIEW_SCHEMAS

        return {**SCHEMAS, **VIEW_SCHEMAS}[self.source]

    @property
    def doc(self) -> str:
        from schemas import TABLE_DOCS, VIEW_DOCS

        return {**TABLE_DOCS, **VIEW_DOCS}[self.source]


CONFIGS = (
    HubConfig("objects", "objects"),
    HubConfig("grasps", "grasps"),
    HubConfig("pairs", "pair_scores"),
    HubConfig("scenes", "scenes"),
    HubConfig("scene_pairs", "scene_pairs"),
    HubConfig("splits", "splits"),
    HubConfig("physics", "pair_physics"),
    HubConfig("lifts", "pair_lifts"),
    HubConfig("reach", "scene_reach"),
)


def hub_splits(object_ids: pa.ChunkedArray | pa.Array, object_splits: dict[str, str]) -> np.ndarray:
    """(n,) object array: the Hub split of each row's object (``UNASSIGNED`` without one)."""
    keys = sorted(object_splits)
    names = np.array([HUB_SPLITS[object_splits[k]] for k in keys] + [UNASSIGNED], dtype=object)
    index = pc.index_in(object_ids, value_set=pa.array(keys, pa.string()))
    position = pc.fill_null(index, len(keys)).to_numpy(zero_copy_only=False)
    return names[np.asarray(position, dtype=np.int64)]


def file_shards(data: pa.Table, layout: HubLayout) -> list[pa.Table]:
    """``data`` cut into consecutive slices of at most ``layout.max_file_bytes`` each (by the
    mean row size; one slice for a small or empty table)."""
    count = max(1, math.ceil(data.nbytes / layout.max_file_bytes))
    bounds = np.linspace(0, data.num_rows, count + 1).round().astype(np.int64)
    return [data.slice(int(a), int(b - a)) for a, b in itertools.pairwise(bounds)]


def row_group_rows(data: pa.Table, layout: HubLayout) -> int:
    """Rows per row group so that a group holds about ``layout.row_group_bytes`` (≥ 1)."""
    if data.num_rows == 0 or data.nbytes == 0:
        return max(1, data.num_rows)
    return max(1, int(layout.row_group_bytes * data.num_rows // data.nbytes))


def write_split(
    data: pa.Table, folder: Path, split: str, layout: HubLayout, root: Path
) -> list[str]:
    """Write one config's split as ``<split>-<i>-of-<n>.parquet`` files into ``folder``; returns
    their paths relative to ``root``."""
    folder.mkdir(parents=True, exist_ok=True)
    shards = file_shards(data, layout)
    written = []
    for i, shard in enumerate(shards):
        path = folder / f"{split}-{i:05d}-of-{len(shards):05d}.parquet"
        pq.write_table(
            shard,
            path,
            compression="zstd",
            row_group_size=row_group_rows(shard, layout),
            use_content_defined_chunking=layout.content_defined_chunking,
            write_page_index=layout.page_index,
        )
        path.chmod(0o644)
        written.append(path.relative_to(root).as_posix())
    return written


def _object_splits(con) -> dict[str, str]:
    """object_id → its split ('train', 'val', 'test') from the splits table; InteropError when
    the warehouse has none."""
    from da2_tasks.interop.common import SPLITS
    from da2_tasks.store.queries import rows

    found = {
        r["object_id"]: r["split"] for s in SPLITS for r in rows(con, "split_objects", split=s)
    }
    if not found:
        raise InteropError(
            "the warehouse has no splits table (or it is empty): an hf export's splits come "
            "from it; `da2 dataset` or `da2 train` writes it"
        )
    return found


def export_hf(
    con,
    root: Path,
    out_dir: Path,
    metadata: ExportMetadata,
    config: InteropConfig = InteropConfig(),
    layout: HubLayout = HubLayout(),
) -> ExportSummary:
    """Write the Hugging Face dataset folder of warehouse ``root`` (module docstring) into the
    empty folder ``out_dir`` (``con``: the warehouse's views)."""
    if metadata.split != ALL_SPLITS:
        raise InteropError(
            f"--split {metadata.split}: an hf export holds every split (train, validation, "
            "test) as its own files; load one with load_dataset(DIR, config, split=...)"
        )
    root, out_dir = Path(root), Path(out_dir)
    summary = ExportSummary(format=HF_FORMAT, out_dir=out_dir, split=metadata.split)
    _fill(con, root, out_dir, summary, layout)
    summary.files = sorted(p for p in out_dir.rglob("*") if p.is_file())
    return summary


def _fill(con, root: Path, out: Path, summary: ExportSummary, layout: HubLayout) -> None:
    from da2_tasks.interop.hf_card import CardFacts, ConfigFacts, dataset_card
    from da2_tasks.interop.parquet import read_view, sorted_rows, write_manifest
    from da2_tasks.reports.card import licence_of, write_card
    from da2_tasks.store.files import file_sha256, write_public
    from da2_tasks.store.queries import rows

    object_splits = _object_splits(con)
    configs = []
    for hub in CONFIGS:
        data = sorted_rows(read_view(con, hub.source).cast(hub.schema))
        split_of = hub_splits(data["object_id"], object_splits)
        splits: dict[str, dict] = {}
        for split in [*HUB_SPLITS.values(), UNASSIGNED]:
            mask = split_of == split
            if not mask.any():  # `datasets` refuses a declared split without rows
                continue
            part = data.filter(pa.array(mask, pa.bool_()))
            files = write_split(part, out / DATA_DIR / hub.name, split, layout, out)
            splits[split] = {"rows": part.num_rows, "files": files}
        summary.n_rows += data.num_rows
        configs.append(ConfigFacts(hub.name, hub.source, hub.doc, hub.schema, splits))
    if not configs[[c.name for c in CONFIGS].index(DEFAULT_CONFIG)].n_rows:
        raise InteropError("the warehouse has no pairs to export (run `da2 dataset` first)")

    objects = read_view(con, "objects").to_pylist()
    summary.n_objects = sum(1 for o in objects if o["status"] == "ok")
    scenes = read_view(con, "scenes")
    for path in sorted({o["mesh_path"] for o in objects if o["mesh_path"]}):
        _copy_or_skip(root / path, out / path, summary, "mesh")
    for path in sorted({p for p in scenes["points_path"].to_pylist() if p}):
        _copy_or_skip(root / path, out / path, summary, "cloud")

    _card_path, manifest_path = write_card(root, out / PROVENANCE_DIR, con=con)
    runs = rows(con, "runs_summary")
    labels = rows(con, "learning_label_settings")[0]
    facts = CardFacts(
        configs=tuple(configs),
        default_config=DEFAULT_CONFIG,
        dataset_version=runs[0]["run_id"] if runs else None,
        manifest_sha256=file_sha256(manifest_path),
        manifest_path=manifest_path.relative_to(out).as_posix(),
        run=runs[0] if runs else None,
        run_config=json.loads(runs[0]["config_json"]) if runs else {},
        labels=labels,
        sources=tuple(
            {**s, "licence": licence_of(s["source_set"], runs, _stats_config())}
            for s in rows(con, "source_sets")
        ),
    )
    write_public(dataset_card(facts).encode(), out / CARD)
    from da2_tasks.versions import kernel_versions

    write_manifest(
        out,
        {
            "format": LAYOUT,
            "layout_version": LAYOUT_VERSION,
            "kernel_versions": kernel_versions(),
            "dataset_version": facts.dataset_version,
            "source_manifest": facts.manifest_path,
            "source_manifest_sha256": facts.manifest_sha256,
            "labels": labels,
            "gripper": facts.run_config.get("sampling", {}).get("gripper"),
            "run_config": facts.run_config,
            "configs": {c.name: {"source": c.source, "splits": c.splits} for c in configs},
        },
    )


def _stats_config():
    from da2_tasks.config import StatsConfig

    return StatsConfig()


def _copy_or_skip(source: Path, target: Path, summary: ExportSummary, what: str) -> None:
    from da2_tasks.interop.parquet import copy_public

    if source.is_file():
        copy_public(source, target)
    else:
        summary.skipped.append(f"{source.name}: {what} file missing in the warehouse")


def read_manifest(folder: Path) -> dict:
    """The manifest of an hf export; InteropError when ``folder`` is not one."""
    path = Path(folder) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise InteropError(f"{path}: not a da2 hf export's manifest ({error})") from None
    if manifest.get("format") != LAYOUT:
        raise InteropError(f"{path}: format {manifest.get('format')!r}, expected {LAYOUT!r}")
    return manifest

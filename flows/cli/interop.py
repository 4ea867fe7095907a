"""``da2 export`` and ``da2 import``: other tools' layouts and the Parquet dataset.

    da2 export --format da2-h5|acronym-h5|parquet|hf DIR [--split train|val|test] [--config F]
               [--overwrite]
    da2 import --format da2-h5|parquet DIR [--meshes ROOT] [--config F] [--warehouse DIR]

Formats and frames: ``da2_tasks/interop/`` (``da2_h5``, ``acronym_h5``, ``parquet``, ``frames``).
Every export records its split and the label thresholds; importing an export into the warehouse
it came from skips the objects already there. An export is written whole into a new or empty
folder (``--overwrite`` to replace one), an import committed whole or not at all
(``da2_tasks/interop/common.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from flows.cli import common

SPLIT_CHOICES = ("train", "val", "test")
# da2_tasks.interop.exports' EXPORT_FORMATS / IMPORT_FORMATS, spelled out so that building the
# parser (every `da2` command's start) does not import h5py and the exporters
# (tests/test_cli_start.py checks they agree)
EXPORT_FORMATS = ("da2-h5", "acronym-h5", "parquet", "hf")
IMPORT_FORMATS = ("da2-h5", "parquet")


def register(subparsers, show, formatter_class) -> None:
    p = common.one_line_errors(
        subparsers.add_parser(
            "export",
            formatter_class=formatter_class,
            help="write the DA² authors' h5 layout, ACRONYM's h5 layout, a Parquet dataset or a "
            "Hugging Face dataset folder (`da2 export model DIR`: portable weights)",
        )
    )
    p.add_argument(
        "--format",
        required=True,
        choices=EXPORT_FORMATS,
        dest="fmt",
        help="da2-h5: pairs in the authors' layout; acronym-h5: single grasps for ACRONYM's "
        "loader; parquet: every table, meshes, card and manifest in one folder; hf: a Hugging "
        "Face dataset repository folder (configs, splits, card; docs/export.md)",
    )
    p.add_argument(
        "dir", type=Path, help="folder to write (h5: one file per object, meshes/ beside them)"
    )
    p.add_argument(
        "--split",
        default=None,
        choices=SPLIT_CHOICES,
        help="export only the objects of this split of the splits table (None: every object; "
        "hf exports hold every split)",
    )
    common.overwrite_arg(p)
    config_arg(p)
    common.warehouse_arg(p)
    p.set_defaults(func=cmd_export)

    p = common.one_line_errors(
        subparsers.add_parser(
            "import",
            formatter_class=formatter_class,
            help="load the DA² authors' h5 files or a da2 Parquet export into the warehouse",
        )
    )
    p.add_argument(
        "--format", required=True, choices=IMPORT_FORMATS, dest="fmt", help="layout of DIR"
    )
    p.add_argument("dir", type=Path, help="folder: .h5 files (searched recursively) or an export")
    p.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help="da2-h5: root the files' object/file is relative to (None: DIR)",
    )
    config_arg(p)
    common.warehouse_arg(p)
    p.set_defaults(func=cmd_import)


def config_arg(parser) -> None:
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML/JSON file overriding InteropConfig fields under [interop], "
        "e.g. density_kg_m3 = 500",
    )


def load_interop_config(path: Path | None):
    """InteropConfig with the ``[interop]`` fields of a TOML/JSON file, validated as every
    config section (``da2_tasks.config.load_interop_config``); InteropError (one line) if bad."""
    from da2_tasks import config
    from da2_tasks.interop.common import InteropError

    try:
        loaded = config.load_interop_config(path)
    except config.ConfigError as error:
        raise InteropError(str(error)) from None
    problem = common.gripper_problem(loaded.gripper)  # a file's content, read now
    if problem is not None:
        raise InteropError(
            f"config field 'interop.gripper' = {loaded.gripper!r}: expected {problem}"
        )
    return loaded


def cmd_export(args) -> int:
    from da2_tasks.interop.common import InteropError
    from da2_tasks.interop.exports import export_warehouse

    if not common.require_warehouse(args.warehouse, "export"):
        return common.EXIT_BAD_INPUT
    try:
        config = load_interop_config(args.config)
        summary = export_warehouse(
            args.warehouse, args.dir, args.fmt, config, split=args.split, overwrite=args.overwrite
        )
    except InteropError as error:
        print(f"da2 export: error: {error}", file=sys.stderr)
        return 2
    for line in summary.skipped:
        print(f"  skipped {line}")
    what = {"da2-h5": "pairs", "acronym-h5": "single grasps"}.get(args.fmt, "table rows")
    print(
        f"da2 export: {summary.n_objects} objects, {summary.n_rows:,} {what}, split "
        f"{summary.split} -> {args.dir} ({args.fmt})"
    )
    return 0


def cmd_import(args) -> int:
    from da2_tasks.interop.common import InteropError
    from da2_tasks.interop.exports import import_folder

    since = common.stage_start()
    try:
        config = load_interop_config(args.config)
        summary = import_folder(args.warehouse, args.dir, args.fmt, args.meshes, config)
    except InteropError as error:
        print(f"da2 import: error: {error}", file=sys.stderr)
        return 2
    finally:
        if (args.warehouse / "tables").is_dir():  # a refused import may have written nothing
            common.finish_stage("import", args.warehouse, since)
    for line in summary.skipped:
        print(f"  skipped {line}")
    print(
        f"da2 import: {summary.n_files} files: {summary.n_objects} objects, "
        f"{summary.n_grasps:,} grasps, {summary.n_pairs:,} pairs -> {args.warehouse}"
    )
    return 0

"""``da2 export model``: portable weights, the ``--checkpoint`` argument that takes them, and the
``--html`` argument of ``da2 show``.

    da2 export model [--checkpoint FILE|DIR] DIR [--overwrite] [--warehouse DIR]

Writes safetensors weights, ``config.json`` and a model card with the evaluation numbers of the
committed SQL (``da2_tasks/learning/portable.py``; docs/export.md). ``da2 export model`` is
``da2 export-model`` (``flows.cli.ALIASES``). ``checkpoint_path`` is the argparse type of every
``--checkpoint``: a ``da2 export model`` folder stands for its weights file, so cache keys that
hash a checkpoint's bytes hash the weights.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flows.cli import common


def checkpoint_path(text: str) -> Path:
    """argparse type of ``--checkpoint``: a checkpoint file, or a model folder (→ its weights
    file; ``checkpoint.read_checkpoint`` reads config.json beside it)."""
    from da2_tasks.learning.portable import weights_file

    return weights_file(Path(text))


def html_arg(parser) -> None:
    """``--html FILE`` of ``da2 show object|scene``: the 3-D viewer page instead of the PNG."""
    parser.add_argument(
        "--html",
        type=Path,
        default=None,
        help="write a self-contained 3-D viewer page (three.js, offline) here instead of the PNG",
    )


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "export-model",
        "`da2 export model`: safetensors weights, config.json and a model card (no pickle)",
        formatter_class,
        cmd_export_model,
    )
    p.add_argument("dir", type=Path, help="folder to write (new or empty)")
    common.overwrite_arg(p)
    p.add_argument(
        "--checkpoint",
        type=checkpoint_path,
        default=None,
        help="a checkpoint file or model folder (default: the warehouse's latest trained model)",
    )


def _fail(message: str) -> int:
    print(f"da2 export model: error: {message}", file=sys.stderr)
    return common.EXIT_BAD_INPUT


def _evaluation_text(warehouse: Path, model_id: str) -> str | None:
    """The evaluation summary of ``model_id`` in ``warehouse`` (committed SQL), or None when
    there is no warehouse or no prediction of that model."""
    if common.missing_warehouse(warehouse):
        return None
    from da2_tasks.reports.learning import evaluation_report

    con = common.connect(warehouse)
    try:
        found = con.execute(
            "select count(*) from predictions where model_id = ?", [model_id]
        ).fetchall()
    finally:
        con.close()
    return evaluation_report(warehouse, model_id)["text"] if found[0][0] else None


def cmd_export_model(args) -> int:
    from da2_tasks.interop.staging import FolderRefused, check_target
    from da2_tasks.learning.checkpoint import CheckpointError, checkpoint_meta, read_checkpoint

    checkpoint = args.checkpoint
    source = None if common.missing_warehouse(args.warehouse) else args.warehouse
    try:
        check_target(args.dir, source, args.overwrite)  # before the checkpoint is read
    except FolderRefused as error:
        return _fail(str(error))
    if checkpoint is None:
        if not common.require_warehouse(args.warehouse, "export model"):
            return common.EXIT_BAD_INPUT
        from flows.learning import latest_model

        model = latest_model(args.warehouse)
        if model is None:
            return _fail(f"{args.warehouse}: no trained model (run `da2 train` first)")
        checkpoint = args.warehouse / model["checkpoint_path"]
    from da2_tasks.learning.portable import export_model

    try:
        meta = checkpoint_meta(read_checkpoint(checkpoint), checkpoint)
        evaluation = _evaluation_text(args.warehouse, meta.model_id)
        config = export_model(checkpoint, args.dir, evaluation, source, args.overwrite)
    except (CheckpointError, FolderRefused) as error:
        return _fail(str(error))
    print(
        f"da2 export model: {meta.model_id} ({config['architecture']['kind']}, "
        f"{config['architecture']['n_parameters']:,} parameters"
        + (", with its evaluation" if evaluation else ", not evaluated")
        + f") -> {args.dir}"
    )
    return 0

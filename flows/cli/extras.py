"""Which optional extras (``da2_tasks.extras``) a command needs, and the one line it prints
when one is missing. The check runs before the command starts (a stage that fails half-way
through a run on a missing import helps nobody):

    da2 train: needs the 'learn' extra: pip install 'da2[learn]'

and exits 2, as for any other bad input. ``da2 dataset`` needs none: without the render extra
its render stage is skipped with a line naming the extra (``scenes.render.get_renderer``), or
set ``scenes.scenes_per_object = 0``.
"""

from __future__ import annotations

import argparse

from da2_tasks.extras import EXTRAS, install_hint, installed

H5_FORMATS = ("da2-h5", "acronym-h5")


def needed_extras(args: argparse.Namespace) -> list[str]:
    """The extras the parsed command ``args`` needs, in the order of ``EXTRAS``."""
    command = args.command
    needs: set[str] = set()
    if command in ("train", "evaluate", "export-model"):
        needs.add("learn")
    if command == "select" and (args.checkpoint is not None or args.method == "model"):
        needs.add("learn")
    if command in ("closed-loop", "cloud-pairs"):
        needs |= {"render", "sim"}  # both cameras rendered again; picks lifted in MuJoCo
        if getattr(args, "checkpoint", None) is not None:
            needs.add("learn")
    if command == "lift":
        needs.add("sim")
    if command in ("render", "export-cloud") or (
        command == "show" and getattr(args, "what", None) == "object"
    ):
        needs.add("render")
    if command in ("export", "import") and args.fmt in H5_FORMATS:
        needs.add("h5")
    if getattr(args, "runner", None) == "dask":
        needs.add("dask")
    return [extra for extra in EXTRAS if extra in needs]


def missing_extras(args: argparse.Namespace) -> str | None:
    """The one line saying which extras the command lacks, or None when it has them all."""
    missing = [extra for extra in needed_extras(args) if not installed(extra)]
    if not missing:
        return None
    command = " ".join(part for part in (args.command, getattr(args, "what", None)) if part)
    return f"da2 {command}: needs {install_hint(missing)}"

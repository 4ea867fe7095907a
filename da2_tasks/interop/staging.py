"""Folders written whole or not at all — the one way every export is written (``da2 export
--format da2-h5|acronym-h5|parquet|hf`` through ``interop.exports.export_warehouse``, ``da2
export model`` through ``learning.portable.export_model``).

``staged_folder`` yields a temporary folder beside the target (``.<pid>-<name>.export.tmp``,
named for its writer's process, so the next export into the same parent removes the folder of a
killed one: ``store.files.remove_abandoned_temp_files``) and renames it to the target at the
end; a failure (disk full, Ctrl-C, a bad object) removes it, so an interrupted or failed export
leaves no half-written folder under the name asked for.

The target must be a new or empty folder. One that holds files — or a warehouse — is refused
unless ``overwrite`` (then it is replaced once the new export is complete); a file where the
folder belongs, a parent folder that cannot be written, and the warehouse being exported (a
folder inside it, or one holding it) are always refused. ``check_target`` makes these checks
alone, so a command can refuse before it computes anything.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from da2_tasks.store.files import remove_abandoned_temp_files

EXPORT_SUFFIX = ".export.tmp"  # the temporary folder of an export being written
OLD_SUFFIX = ".old.tmp"  # a replaced (--overwrite) target, until the new one is in place


class FolderRefused(ValueError):
    """A folder an export cannot be written into (the message names it and why)."""


def check_target(out_dir: Path, source: Path | None = None, overwrite: bool = False) -> None:
    """FolderRefused when ``out_dir`` cannot become an export's folder (module docstring);
    ``source``: the warehouse being exported (None: none)."""
    out = Path(out_dir).absolute()
    if out.exists() and not out.is_dir():
        raise FolderRefused(f"{out_dir} is a file, not a folder: export into a folder")
    if source is not None:
        target, source = out.resolve(), Path(source).resolve()
        if target == source or source in target.parents or target in source.parents:
            raise FolderRefused(
                f"{out_dir} is the warehouse being exported, inside it or holds it: export "
                "into another folder"
            )
    if out.is_dir() and not overwrite and any(out.iterdir()):
        warehouse = next((out / "tables").glob("*/shard=*"), None) is not None
        raise FolderRefused(
            f"{out_dir} is not empty{' (a warehouse)' if warehouse else ''}: export into a new "
            "or empty folder, or give --overwrite to replace it"
        )


@contextmanager
def staged_folder(
    out_dir: Path, source: Path | None = None, overwrite: bool = False
) -> Iterator[Path]:
    """A temporary folder to write an export into, renamed to ``out_dir`` when the with-block
    ends, removed when it raises (module docstring). FolderRefused before anything is written
    when ``out_dir`` cannot be the export's folder (``check_target``)."""
    check_target(out_dir, source, overwrite)
    out = Path(out_dir).absolute()
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise FolderRefused(f"cannot make the folder {parent} ({error.strerror})") from error
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FolderRefused(f"cannot write to the folder {parent} (read-only, or not yours)")
    remove_abandoned_temp_files(parent, recursive=False)  # a killed export's folder
    partial = parent / f".{os.getpid()}-{out.name}{EXPORT_SUFFIX}"
    shutil.rmtree(partial, ignore_errors=True)  # an earlier export of this process that failed
    partial.mkdir()
    try:
        partial.chmod(0o755)  # exports are for others to read
        yield partial
        if out.is_dir() and any(out.iterdir()):  # --overwrite (checked above)
            old = parent / f".{os.getpid()}-{out.name}{OLD_SUFFIX}"
            os.replace(out, old)
            os.replace(partial, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(partial, out)  # (an empty folder is replaced)
    finally:
        shutil.rmtree(partial, ignore_errors=True)

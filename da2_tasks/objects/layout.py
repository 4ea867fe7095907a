"""Categories from a meshes folder's layout, for sources without a metadata row.

ACRONYM (and many hand-made sets) store meshes as ``meshes/<Category>/<file>``: the folder a
file sits in is its category. Discovery uses this only when no ``metadata.csv`` row names a
category; a row always wins, and a layout that says nothing gives None (then 'unknown').
"""

from __future__ import annotations

from pathlib import Path

LAYOUT_ROOT = "meshes"  # ACRONYM's folder of category folders
# Folder names that hold files but say nothing about what they are (ShapeNetSem: models/).
GENERIC_FOLDERS = frozenset({"meshes", "models", "model", "mesh", "obj", "objs", "files", "data"})


def category_from_layout(root: Path, path: Path) -> str | None:
    """The category a file's place under ``root`` gives, or None.

    ``<Category>/<file>`` and ``meshes/<Category>/<file>`` (``root`` being the meshes folder
    or the folder above it) give ``Category``; a file at the root, deeper layouts (ShapeNetCore's
    ``<synset>/<model>/models/…``, whose folder names are ids, not names) and generic folder
    names (``models/``) give None. The folder name is kept as written (ACRONYM: ``Mug``).
    """
    try:
        parts = Path(path).relative_to(Path(root)).parts
    except ValueError:
        return None  # not under root
    if len(parts) == 3 and parts[0].lower() == LAYOUT_ROOT:
        folder = parts[1]
    elif len(parts) == 2:
        folder = parts[0]
    else:
        return None
    folder = folder.strip()
    if not folder or folder.startswith(".") or folder.lower() in GENERIC_FOLDERS:
        return None
    return folder

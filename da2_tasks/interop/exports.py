"""One entry point per direction: ``export_warehouse`` (da2-h5, acronym-h5, parquet, hf) and
``import_folder`` (da2-h5, parquet), as ``da2 export`` / ``da2 import`` call them."""

from __future__ import annotations

from pathlib import Path

from da2_tasks.config import InteropConfig
from da2_tasks.interop.acronym_h5 import ACRONYM_FORMAT, export_acronym
from da2_tasks.interop.common import ExportSummary, InteropError, export_metadata
from da2_tasks.interop.da2_h5 import DA2_FORMAT, ImportSummary, export_da2, import_da2_folder
from da2_tasks.interop.hf import HF_FORMAT, export_hf
from da2_tasks.interop.parquet import PARQUET_FORMAT, export_parquet, import_parquet
from da2_tasks.interop.staging import FolderRefused, staged_folder

EXPORT_FORMATS = (DA2_FORMAT, ACRONYM_FORMAT, PARQUET_FORMAT, HF_FORMAT)
IMPORT_FORMATS = (DA2_FORMAT, PARQUET_FORMAT)


def export_warehouse(
    root: Path,
    out_dir: Path,
    fmt: str,
    config: InteropConfig = InteropConfig(),
    split: str | None = None,
    overwrite: bool = False,
) -> ExportSummary:
    """Export warehouse ``root`` into ``out_dir`` as ``fmt``, limited to ``split`` if given.

    Whole or nothing (``staging.staged_folder``): ``out_dir`` must be new or empty unless
    ``overwrite``, and is never the warehouse itself; InteropError says why not.
    """
    from da2_tasks.store.queries import connect

    if fmt not in EXPORT_FORMATS:
        raise InteropError(f"unknown format {fmt!r}; choose one of {EXPORT_FORMATS}")
    writer = {
        DA2_FORMAT: export_da2,
        ACRONYM_FORMAT: export_acronym,
        PARQUET_FORMAT: export_parquet,
        HF_FORMAT: export_hf,
    }
    root, out_dir = Path(root), Path(out_dir)
    try:
        with staged_folder(out_dir, root, overwrite) as folder, connect(root) as con:
            metadata = export_metadata(con, split)
            summary = writer[fmt](con, root, folder, metadata, config)
    except FolderRefused as error:
        raise InteropError(str(error)) from None
    summary.out_dir = out_dir
    summary.files = [out_dir / path.relative_to(folder) for path in summary.files]
    return summary


def import_folder(
    root: Path,
    in_dir: Path,
    fmt: str,
    meshes_dir: Path | None = None,
    config: InteropConfig = InteropConfig(),
) -> ImportSummary:
    """Import folder ``in_dir`` of format ``fmt`` into warehouse ``root``."""
    if fmt == DA2_FORMAT:
        return import_da2_folder(root, in_dir, meshes_dir, config)
    if fmt == PARQUET_FORMAT:
        if meshes_dir is not None:
            raise InteropError("--meshes is for da2-h5 imports; a Parquet export holds its meshes")
        return import_parquet(root, in_dir, config)
    raise InteropError(f"unknown format {fmt!r}; choose one of {IMPORT_FORMATS}")

"""Former home of the h5 interoperability code, kept so existing imports still work.

The code now lives by topic: ``frames`` (frame kernels), ``da2_h5`` (the DA² authors' layout),
``acronym_h5`` (ACRONYM's layout), ``parquet`` (the Parquet dataset), ``common`` (shared parts),
``exports`` (the entry points ``da2 export`` / ``da2 import`` call).
"""

from __future__ import annotations

from da2_tasks.config import InteropConfig
from da2_tasks.interop.acronym_h5 import ACRONYM_FORMAT, physical_properties
from da2_tasks.interop.common import ExportSummary, InteropError
from da2_tasks.interop.da2_h5 import (
    DA2_FORMAT,
    EXTENSION_GROUP,
    N_TERCILES,
    QUALITY_NAMES,
    Da2File,
    Da2Import,
    ImportSummary,
    import_da2_file,
    import_da2_folder,
    omega_terciles,
    read_da2_file,
    unique_arms,
    write_da2_import,
)
from da2_tasks.interop.exports import export_warehouse
from da2_tasks.interop.frames import (
    Da2Arms,
    approach_angle,
    approach_from_angle,
    da2_to_tcp,
    dexnet_basis,
    rigid_inverse,
    tcp_to_da2,
    tcp_to_mesh,
    translation,
)

FORMATS = (DA2_FORMAT, ACRONYM_FORMAT)  # the h5 formats

__all__ = [
    "ACRONYM_FORMAT",
    "DA2_FORMAT",
    "EXTENSION_GROUP",
    "FORMATS",
    "N_TERCILES",
    "QUALITY_NAMES",
    "Da2Arms",
    "Da2File",
    "Da2Import",
    "ExportSummary",
    "ImportSummary",
    "InteropConfig",
    "InteropError",
    "approach_angle",
    "approach_from_angle",
    "da2_to_tcp",
    "dexnet_basis",
    "export_warehouse",
    "import_da2_file",
    "import_da2_folder",
    "omega_terciles",
    "physical_properties",
    "read_da2_file",
    "rigid_inverse",
    "tcp_to_da2",
    "tcp_to_mesh",
    "translation",
    "unique_arms",
    "write_da2_import",
]

"""Other tools' file layouts: the DA² authors' per-object h5 files and ACRONYM's (``h5``: frame
conversions, export, import)."""

"""Exports and imports: other tools' layouts and a self-contained Parquet dataset.

``frames`` (our TCP frame ↔ the DA² authors' and ACRONYM's gripper frames), ``da2_h5`` (the
authors' per-object h5: export, read, import), ``acronym_h5`` (ACRONYM's per-object h5, read by
``acronym_tools``), ``parquet`` (tables, meshes, card and manifest in one folder), ``common``
(split filter, thresholds, atomic h5 writes), ``exports`` (the entry points of ``da2 export`` /
``da2 import``). ``h5`` re-exports the former single module's names.
"""

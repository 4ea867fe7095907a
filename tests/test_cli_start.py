"""The `da2` command's start: building the parser imports no heavy library, and `da2 sql`
imports only what it uses (DuckDB, pyarrow for the result table): every command pays for
what the parser imports, and the SQL targets at 10 k objects (< 1 s) include the start."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("h5py", "torch", "prefect", "trimesh", "matplotlib", "mujoco", "scipy", "dask", "pandas")
PROBE = (
    "import sys; from flows.cli import main; main(sys.argv[1:]); "
    "print(' '.join(m for m in {heavy!r} if m in sys.modules))"
)


def _loaded(argv: list[str]) -> set[str]:
    code = PROBE.format(heavy=(*HEAVY, "duckdb", "pyarrow.compute", "da2_tasks.interop.exports"))
    out = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True
    ).stdout
    return set(out.strip().splitlines()[-1].split()) if out.strip() else set()


def test_parser_formats_match_the_exporters():
    from da2_tasks.interop import exports
    from flows.cli import interop

    assert interop.EXPORT_FORMATS == exports.EXPORT_FORMATS
    assert interop.IMPORT_FORMATS == exports.IMPORT_FORMATS


def test_sql_start_imports_only_what_it_needs(tiny_warehouse):
    # a time-zone-aware timestamp: pyarrow's to_pylist would import pandas for it
    loaded = _loaded(["sql", "select 42, now() as t", "--warehouse", str(tiny_warehouse)])
    assert "duckdb" in loaded  # the probe sees imports
    assert not loaded & {*HEAVY, "pyarrow.compute", "da2_tasks.interop.exports"}

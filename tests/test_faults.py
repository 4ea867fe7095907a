"""Fault injection, second trial (issue 25), the way a user meets each fault: the real ``da2``
command in its own process, real files, real DuckDB. Each test reproduces one finding; the
README's reliability promises point here (docs/warehouse.md, "Reliability").

The runs of the dataset flow (content damage, Ctrl-C of a run, disk full) are in
``tests/test_faults_runs.py`` (slow).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from da2_tasks.store.files import file_sha256
from da2_tasks.store.warehouse import Warehouse
from tests.helpers import (
    INTERRUPTED,
    NEEDS_TMPFS,
    UNPRIVILEGED,
    da2,
    interrupt,
    on_small_disk,
    one_line,
)


@pytest.fixture
def empty_warehouse(tmp_path) -> Path:
    return Warehouse(tmp_path / "wh").init().root


# ------------------------------------------------------------------ da2 sql: names, sandbox


def test_sql_query_names_only_the_committed_queries(
    empty_warehouse, tmp_path, isolated_prefect_env
):
    """Finding: `da2 sql --query ../NAME` ran any .sql file on disk, skipping the statement
    filter: a `COPY … TO` overwrote a shard. Now a name outside the committed set is one line,
    exit 2, and the shard is untouched."""
    from da2_tasks.store.queries import QUERY_DIR

    shard = empty_warehouse / "tables" / "objects" / "shard=_empty" / "data.parquet"
    before = file_sha256(shard)
    evil = tmp_path / "evil.sql"
    evil.write_text(f"COPY (SELECT 42 AS answer) TO '{shard}' (FORMAT parquet)\n")
    name = os.path.relpath(evil.with_suffix(""), QUERY_DIR)
    for query in (name, str(evil.with_suffix(""))):
        result = da2(
            ["sql", "--warehouse", str(empty_warehouse), "--query", query], isolated_prefect_env
        )
        assert result.returncode == 2, result.stdout + result.stderr
        assert "no committed query" in one_line(result)
        assert file_sha256(shard) == before


def test_committed_queries_pass_the_same_statement_filter(tmp_path, monkeypatch):
    """A committed file that is not a SELECT/EXPLAIN is refused by ``run_query`` as user SQL
    is (the query folder pointed at a folder holding one)."""
    from da2_tasks.store import queries

    folder = tmp_path / "queries"
    folder.mkdir()
    target = tmp_path / "written.csv"
    (folder / "writes.sql").write_text(f"COPY (SELECT 1 AS x) TO '{target}'\n")
    monkeypatch.setattr(queries, "QUERY_DIR", folder)
    con = Warehouse(tmp_path / "wh").init().connect()
    with pytest.raises(PermissionError, match="COPY statements are refused"):
        queries.run_query(con, "writes")
    assert not target.exists()


def test_sql_reaches_no_folder_but_the_warehouse(empty_warehouse, tmp_path, isolated_prefect_env):
    """Finding: DuckDB's temporary directory (``<cwd>/.tmp/``) was among the sandbox's allowed
    directories, so `da2 sql` could read files there."""
    secret = tmp_path / ".tmp" / "secret.csv"
    secret.parent.mkdir()
    secret.write_text("password\nhunter2\n")
    sql = f"select * from read_csv('{secret}')"
    result = da2(
        ["sql", "--warehouse", str(empty_warehouse), sql], isolated_prefect_env, cwd=tmp_path
    )
    assert result.returncode == 1 and "hunter2" not in result.stdout
    assert "Permission Error" in one_line(result)
    inside = da2(
        ["sql", "--warehouse", str(empty_warehouse), "select count(*) from objects"],
        isolated_prefect_env,
        cwd=tmp_path,
    )
    assert inside.returncode == 0, inside.stderr


# ------------------------------------------------------------------ da2 sql: output


def test_sql_csv_writes_nested_values_as_json_and_intervals_as_seconds(
    empty_warehouse, isolated_prefect_env
):
    """Finding: `da2 sql --csv` on a list, struct or interval column was a traceback."""
    sql = (
        "select [1, 2] as l, {'a': 1, 'b': [1.5, 'nan'::double]} as s, map {'k': 3} as m, "
        "interval 90 minute as i, interval 1 month + interval 1 day as mo, 'x' as t, "
        "null::int[] as n"
    )
    result = da2(["sql", "--warehouse", str(empty_warehouse), "--csv", sql], isolated_prefect_env)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    (row,) = list(csv.DictReader(io.StringIO(result.stdout)))
    assert json.loads(row["l"]) == [1, 2]
    assert json.loads(row["s"]) == {"a": 1, "b": [1.5, None]}
    assert json.loads(row["m"]) == {"k": 3}
    assert float(row["i"]) == 5400.0
    assert float(row["mo"]) == 31 * 86400.0  # a month counts 30 days, as DuckDB's epoch()
    assert row["t"] == "x" and row["n"] == ""


@pytest.mark.parametrize("csv_flag", [[], ["--csv"]])
def test_sql_into_a_closed_pipe_is_silent(empty_warehouse, isolated_prefect_env, csv_flag):
    """Finding: `da2 sql ... | head` ended in a BrokenPipeError traceback."""
    args = ["sql", "--warehouse", str(empty_warehouse), "--max-rows", "200000", *csv_flag]
    process = subprocess.Popen(
        [sys.executable, "-m", "flows.cli", *args, "select * from range(200000)"],
        env=isolated_prefect_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert process.stdout is not None and process.stderr is not None
    process.stdout.readline()  # what `head -1` reads, then it exits
    process.stdout.close()
    code = process.wait(60)
    assert process.stderr.read() == b""
    assert code == 141  # as a shell reports a writer ended by SIGPIPE


# ------------------------------------------------------------------ signals


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_sql_with_one_line(empty_warehouse, isolated_prefect_env, signum):
    """Finding: Ctrl-C of a long `da2 sql` was a 23-line traceback."""
    sql = "select count(*) from range(100000000000) a, range(10) b"
    args = ["sql", "--warehouse", str(empty_warehouse), sql]
    started = time.monotonic()
    code, elapsed, after, _ = interrupt(
        args, isolated_prefect_env, lambda _: time.monotonic() - started > 3, signum
    )
    assert code == 130 and elapsed < 10, (code, elapsed, after)
    assert after == f"da2 sql: {INTERRUPTED}\n"


# ------------------------------------------------------------------ exports


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """A one-object warehouse of real sampled and labelled grasps (tests/test_interop.py);
    copy it before changing it."""
    from tests.test_interop import build_real

    return build_real(tmp_path_factory.mktemp("small") / "wh").root


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: SHA-256} of every file under ``folder`` (the lock file aside)."""
    return {
        str(p.relative_to(folder)): file_sha256(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != ".da2.lock"
    }


def data_files(warehouse: Path) -> dict[str, str]:
    """The snapshot of what an import writes: tables, meshes, clouds (a finished command also
    compacts and rewrites da2.duckdb, which hold nothing of their own)."""
    return {
        path: sha
        for path, sha in snapshot(warehouse).items()
        if path.split("/")[0] in ("tables", "meshes", "clouds")
    }


def test_export_never_writes_into_the_warehouse_or_a_full_folder(
    small, tmp_path, isolated_prefect_env
):
    """Finding: `da2 export --format da2-h5 DIR` into a non-empty folder, even the warehouse
    itself, overwrote files silently (the warehouse's meshes were replaced)."""
    wh = tmp_path / "wh"
    shutil.copytree(small, wh)
    before = snapshot(wh)
    for target, flags in ((wh, []), (wh / "meshes", []), (wh, ["--overwrite"]), (tmp_path, [])):
        export = ["export", "--format", "da2-h5", str(target), "--warehouse", str(wh), *flags]
        result = da2(export, isolated_prefect_env)
        assert result.returncode == 2 and "warehouse being exported" in one_line(result)
        assert snapshot(wh) == before
    full = tmp_path / "full"
    (full / "meshes").mkdir(parents=True)
    (full / "keep.txt").write_text("mine")
    for fmt in ("da2-h5", "acronym-h5", "parquet"):
        result = da2(
            ["export", "--format", fmt, str(full), "--warehouse", str(wh)], isolated_prefect_env
        )
        assert result.returncode == 2 and "not empty" in one_line(result), result.stderr
    assert snapshot(wh) == before and (full / "keep.txt").read_text() == "mine"
    result = da2(
        ["export", "--format", "da2-h5", str(full), "--warehouse", str(wh), "--overwrite"],
        isolated_prefect_env,
    )
    assert result.returncode == 0, result.stderr
    assert not (full / "keep.txt").exists() and len(list(full.glob("*.h5"))) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full", "wh"]  # no temporary left
    assert snapshot(wh) == before


def test_export_to_a_file_or_a_read_only_folder_is_one_line(small, tmp_path, isolated_prefect_env):
    """Finding: an export to a file, or into a folder that cannot be written, was a
    traceback."""
    a_file = tmp_path / "export.h5"
    a_file.write_text("not a folder")
    result = da2(
        ["export", "--format", "da2-h5", str(a_file), "--warehouse", str(small)],
        isolated_prefect_env,
    )
    assert result.returncode == 2 and "is a file, not a folder" in one_line(result)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    export = ["export", "--format", "parquet", str(locked / "out"), "--warehouse", str(small)]
    result = subprocess.run(
        [*UNPRIVILEGED, sys.executable, "-m", "flows.cli", *export],
        env=isolated_prefect_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and "cannot write" in one_line(result)
    assert list(locked.iterdir()) == []


@NEEDS_TMPFS
def test_an_export_onto_a_full_disk_leaves_no_half_written_folder(
    small, tmp_path, isolated_prefect_env
):
    """Finding: disk full during an export left a half-written export folder (and 142–194
    lines)."""
    disk = tmp_path / "disk"
    script = (
        f"$DA2 export --format parquet {disk}/out --warehouse {small}; echo status=$?; ls -A {disk}"
    )
    result = on_small_disk("100k", disk, script, isolated_prefect_env)
    assert "status=4" in result.stdout, result.stdout + result.stderr
    assert result.stdout.strip().splitlines()[-1] == "status=4"  # the disk holds nothing
    assert "no space left on device" in one_line(result)


# ------------------------------------------------------------------ imports


@pytest.fixture(scope="module")
def exported(small, tmp_path_factory) -> Path:
    from da2_tasks.interop.exports import export_warehouse

    out = tmp_path_factory.mktemp("exported") / "parquet"
    export_warehouse(small, out, "parquet")
    return out


def _rewrite_manifest(export: Path) -> None:
    """Make the export's manifest agree with its files again (sizes, SHA-256): the damage is
    then one no checksum can see."""
    manifest = json.loads((export / "manifest.json").read_text())
    for entry in manifest["files"]:
        path = export / entry["path"]
        entry["bytes"], entry["sha256"] = path.stat().st_size, file_sha256(path)
    (export / "manifest.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize("damage", ["truncated", "other columns"])
def test_a_refused_parquet_import_leaves_the_warehouse_as_it_was(
    exported, tmp_path, isolated_prefect_env, damage
):
    """Finding: a table truncated or with other columns behind a consistent manifest
    half-imported with a traceback; re-importing the good export then skipped every object as
    "already in the warehouse", and the pairs never arrived."""
    import pyarrow.parquet as pq

    bad = tmp_path / "bad"
    shutil.copytree(exported, bad)
    table = bad / "tables" / ("pairs.parquet" if damage == "truncated" else "grasps.parquet")
    data = pq.read_table(table)
    if damage == "truncated":
        data = data.slice(0, data.num_rows // 2)
    else:
        data = data.rename_columns([*data.column_names[:-1], "renamed"])
    pq.write_table(data, table)
    _rewrite_manifest(bad)
    wh = Warehouse(tmp_path / "wh").init()
    before = data_files(wh.root)
    args = ["import", "--format", "parquet", "--warehouse", str(wh.root)]
    result = da2([*args, str(bad)], isolated_prefect_env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert ("rows" if damage == "truncated" else "columns") in one_line(result)
    assert data_files(wh.root) == before
    assert not [p for p in wh.root.iterdir() if p.name.endswith(".tmp")]  # no staging left
    good = da2([*args, str(exported)], isolated_prefect_env)
    assert good.returncode == 0 and "skipped" not in good.stdout, good.stdout + good.stderr
    manifest = json.loads((exported / "manifest.json").read_text())
    counts = da2(
        ["sql", "--warehouse", str(wh.root), "--csv", "select count(*) as n from pairs"],
        isolated_prefect_env,
    )
    assert int(counts.stdout.split()[-1]) == manifest["tables"]["pairs"]["rows"] > 0


@pytest.fixture(scope="module")
def h5_export(small, tmp_path_factory) -> Path:
    from da2_tasks.interop.exports import export_warehouse

    out = tmp_path_factory.mktemp("h5") / "export"
    export_warehouse(small, out, "da2-h5")
    return out


def _edit_h5(path: Path, name: str, value) -> None:
    import h5py

    with h5py.File(path, "r+") as h5:
        del h5[name]
        h5[name] = value


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("absolute object/file", "not a path inside"),
        ("../ object/file", "not a path inside"),
        ("missing mesh", "give --meshes"),
        ("NaN transform", "NaN or infinite"),
    ],
)
def test_a_da2_h5_import_refuses_paths_outside_nan_poses_and_missing_meshes(
    h5_export, tmp_path, isolated_prefect_env, case, expected
):
    """Findings: an h5 file's `object/file` was not confined to its folder (an absolute or
    ../ path was read and copied into the dataset); an h5 import accepted NaN transforms and
    missing meshes as 'ok'. Each is one line naming the file, and the import writes nothing
    — not even the good file beside the bad one."""
    import h5py
    import numpy as np

    folder = tmp_path / "in"
    shutil.copytree(h5_export, folder / "good")
    shutil.copytree(h5_export, folder / "bad")
    bad = next((folder / "bad").glob("*.h5"))
    with h5py.File(bad, "r+") as h5:
        del h5["da2py"]  # another object: not a duplicate of the good file
        mesh = h5["object/file"][()].decode()
    outside = tmp_path / "outside.ply"
    shutil.copy(folder / "bad" / mesh, outside)
    if case == "absolute object/file":
        _edit_h5(bad, "object/file", str(outside).encode())
    elif case == "../ object/file":
        _edit_h5(bad, "object/file", b"../../outside.ply")
    elif case == "missing mesh":
        (folder / "bad" / mesh).unlink()
    else:
        with h5py.File(bad, "r") as h5:
            transforms = np.asarray(h5["grasps/transforms"])
        transforms[0, 1, 0, 3] = np.nan
        _edit_h5(bad, "grasps/transforms", transforms)
    wh = Warehouse(tmp_path / "wh").init()
    before = data_files(wh.root)
    result = da2(
        ["import", "--format", "da2-h5", str(folder), "--warehouse", str(wh.root)],
        isolated_prefect_env,
    )
    assert result.returncode == 2, result.stdout + result.stderr
    line = one_line(result)
    assert expected in line and bad.name in line, line
    assert data_files(wh.root) == before


# ------------------------------------------------------------------ other commands


def test_unsafe_loading_advice_is_never_passed_on(tmp_path, empty_warehouse, isolated_prefect_env):
    """Finding: one-line errors passed on torch's and numpy's advice to load unsafely
    ("set weights_only=False", "allow_pickle=True")."""
    import numpy as np
    import torch

    class Payload:
        def __reduce__(self):
            return (print, ("this would have run",))

    checkpoint = tmp_path / "model.pt"
    torch.save({"format": "x", "payload": Payload()}, checkpoint)
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, np.array([{"points": 1}], dtype=object), allow_pickle=True)
    runs = [
        ["evaluate", "--warehouse", str(empty_warehouse), "--checkpoint", str(checkpoint)],
        ["select", "--cloud", str(cloud), "--out", str(tmp_path / "best.json")],
    ]
    for args in runs:
        result = da2(args, isolated_prefect_env)
        assert result.returncode == 2, result.stdout + result.stderr
        line = one_line(result)
        assert "can run code" in line and "this would have run" not in result.stdout
        for advice in ("weights_only", "allow_pickle", "trusted source"):
            assert advice not in line, line


def _closed_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]  # closed once the socket is


@pytest.mark.parametrize("command", ["physics", "reach", "lift"])
def test_stage_commands_with_a_closed_prefect_api_are_one_line(
    empty_warehouse, isolated_prefect_env, command
):
    """Finding: a closed PREFECT_API_URL gave the stage commands a traceback."""
    url = f"http://127.0.0.1:{_closed_port()}/api"
    env = {**isolated_prefect_env, "PREFECT_API_URL": url}
    result = da2([command, "--warehouse", str(empty_warehouse)], env)
    assert result.returncode == 2 and "no Prefect server answers" in one_line(result)


def test_a_closed_dask_address_and_a_bad_cron_are_one_line(empty_warehouse, isolated_prefect_env):
    """Findings: a closed Dask address, a bad `serve --cron` expression were tracebacks."""
    address = f"tcp://127.0.0.1:{_closed_port()}"
    args = ["dataset", "--warehouse", str(empty_warehouse), "--runner", "dask"]
    result = da2([*args, "--dask-address", address], isolated_prefect_env)
    assert result.returncode == 2 and "no Dask scheduler answers" in one_line(result)
    env = {**isolated_prefect_env, "PREFECT_API_URL": f"http://127.0.0.1:{_closed_port()}/api"}
    result = da2(["serve", "--cron", "every night", "--warehouse", str(empty_warehouse)], env)
    assert result.returncode == 2 and "not a cron expression" in one_line(result)


FILL_AND_WRITE = """
import os, sys
from pathlib import Path
from da2_tasks.store.warehouse import Warehouse
disk, leave = Path(sys.argv[1]), int(sys.argv[2]) * 1024
try:  # the disk full but `leave` bytes
    with open(disk / "filler", "wb", buffering=0) as filler:
        while True:
            filler.write(b"x" * 4096)
except OSError:
    pass
os.truncate(disk / "filler", max(0, os.path.getsize(disk / "filler") - leave))
try:
    Warehouse(disk / "wh").write_duckdb_file()
    print("outcome=written")
except Exception as error:
    print("outcome=refused", type(error).__name__)
"""

COUNT_VIEWS = (
    "import duckdb, sys; con = duckdb.connect(sys.argv[1], read_only=True); "
    "print('views=%d' % len(con.sql('select * from duckdb_views() where not internal')"
    ".fetchall()))"
)


@NEEDS_TMPFS
def test_da2_duckdb_is_never_replaced_half_written_on_a_full_disk(
    small, tmp_path, isolated_prefect_env
):
    """Finding: disk full left a `.duckdb.tmp.wal` that was never cleaned (the close's
    checkpoint failed silently, and a da2.duckdb without its views replaced the old one). At
    every amount of room left, the file is written whole or not at all, and nothing stays."""
    reference = tmp_path / "reference"
    shutil.copytree(small, reference)
    views = subprocess.run(
        [sys.executable, "-c", COUNT_VIEWS, str(Warehouse(reference).write_duckdb_file())],
        capture_output=True,
        text=True,
    ).stdout.strip()
    script = tmp_path / "fill.py"
    script.write_text(FILL_AND_WRITE)
    disk = tmp_path / "disk"
    python = shlex.quote(sys.executable)
    outcomes = set()
    for leave_kb in (40, 120, 200, 280, 360, 440):
        steps = (
            f"cp -r {small} {disk}/wh && {python} {script} {disk} {leave_kb}; "
            f"echo left=$(ls -A {disk}/wh | grep -c -e '[.]tmp' -e '[.]wal'); rm {disk}/filler; "
            f"test -f {disk}/wh/da2.duckdb && {python} -c {shlex.quote(COUNT_VIEWS)} "
            f"{disk}/wh/da2.duckdb"
        )
        result = on_small_disk("2m", disk, steps, isolated_prefect_env)
        found = dict(word.split("=") for word in result.stdout.split() if "=" in word)
        outcomes.add(found.get("outcome"))
        assert found.get("left") == "0", (leave_kb, result.stdout, result.stderr)
        if found.get("outcome") == "written":  # whole: every view of the complete file
            assert f"views={found['views']}" == views, (leave_kb, result.stdout, views)
        else:
            assert "views" not in found, (leave_kb, result.stdout)  # none replaced it
    assert outcomes == {"written", "refused"}  # both sides of the edge were exercised

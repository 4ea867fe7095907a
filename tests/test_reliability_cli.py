"""Inputs checked at the door: every bad flag and config value is one line on stderr and exit
2 before any task runs; ``da2 sql`` cannot write; committed queries take ``--param``.

The CLI's real entry point (``flows.cli.main``) in-process; the config values through the
real loader. Nothing here starts a flow.
"""

from __future__ import annotations

import datetime as dt
import os
import shutil
from pathlib import Path

import pyarrow as pa
import pytest

from da2_tasks.config import ConfigError, load_config
from flows.cli import main
from flows.cli.common import format_duration, format_table


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as stop:
        code = int(stop.code)
    out, err = capsys.readouterr()
    return code, out, err


BAD_FLAGS = [
    (["--limit", "-1"], "--limit"),
    (["--limit", "0"], "--limit"),
    (["--limit", "abc"], "--limit"),
    (["--seed", "-5"], "--seed"),
    (["--seed", "1" * 25], "--seed"),
    (["--workers", "0"], "--workers"),
    (["--wait", "-3"], "--wait"),
    (["--preset", "huge"], "--preset"),
    (["--runner", "mpi"], "--runner"),
    (["--tasks", "pixel"], "--tasks"),
    (["--runner", "thread", "--dask-address", "127.0.0.1:8786"], "--dask-address"),
]


@pytest.mark.parametrize(("flags", "named"), BAD_FLAGS)
def test_bad_flags_are_one_line_and_exit_2(flags, named, tmp_path, capsys):
    code, out, err = _run(["dataset", "--warehouse", str(tmp_path / "wh"), *flags], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and named in err, err
    assert not (tmp_path / "wh").exists()


def test_a_dask_address_alone_means_that_cluster(tmp_path, capsys):
    """`--dask-address` without `--runner` runs on that cluster (`--runner auto` would pick
    threads or processes and leave the address unused): the address is checked, before
    anything starts, as for `--runner dask`."""
    import socket

    with socket.socket() as probe:  # a port nothing listens on once closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    argv = ["dataset", "--preset", "tiny", "--warehouse", str(tmp_path / "wh")]
    code, out, err = _run([*argv, "--dask-address", address], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "no Dask scheduler answers" in err, err
    assert not (tmp_path / "wh").exists()


BAD_TOML = {
    'target = "many"': ("[sampling]\ntarget_grasps = 'many'\n", "sampling.target_grasps"),
    "a float for an int": ("[sampling]\ntarget_grasps = 12.7\n", "sampling.target_grasps"),
    "negative": ("[sampling]\ntarget_grasps = -5\n", "sampling.target_grasps"),
    "unknown preset name": ("[scenes]\nintrinsics = 'nope'\n", "scenes.intrinsics"),
    "unknown field": ("[pairs]\nmax_pair = 3\n", "pairs.max_pair"),
    "section as a value": ("sampling = 3\n", "sampling"),
    "tuple length": ("[scenes]\ntable_size_m = [1.0, 2.0]\n", "scenes.table_size_m"),
    "bool for a number": ("[score]\nalpha = true\n", "score.alpha"),
    "NaN": ("[score]\nalpha = nan\n", "score.alpha"),
    "limit 0": ("limit = 0\n", "limit"),
    "syntax error": ("[sampling\n", "TOML syntax error"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_bad_config_files_are_one_line_and_exit_2(case, tmp_path, capsys):
    text, named = BAD_TOML[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = _run(["config", "--config", str(path)], capsys)
    assert code == 2 and err.count("\n") == 1 and named in err, err
    assert "Traceback" not in err
    with pytest.raises(ConfigError):
        load_config("tiny", path)


def test_a_missing_config_file_is_one_line(tmp_path, capsys):
    code, _, err = _run(["config", "--config", str(tmp_path / "nope.toml")], capsys)
    assert code == 2 and err.count("\n") == 1 and "config file not found" in err


def test_good_values_still_load_and_ints_become_floats(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text("seed = 7\n[score]\nalpha = 1\n[scenes]\ntable_size_m = [1, 1, 0.05]\n")
    config = load_config("tiny", path)
    assert config.score.alpha == 1.0 and isinstance(config.score.alpha, float)
    assert config.scenes.table_size_m == (1.0, 1.0, 0.05)
    assert load_config("tiny", seed=2**63 - 1).seed == 2**63 - 1


def test_every_section_is_validated_generically():
    """A section appended to RunConfig is checked without registering anything."""
    import dataclasses
    import typing

    from da2_tasks import config as cfg

    hints = typing.get_type_hints(cfg.RunConfig, include_extras=True)
    sections = [
        f.name for f in dataclasses.fields(cfg.RunConfig) if dataclasses.is_dataclass(hints[f.name])
    ]
    assert {"ingest", "sampling", "pairs", "score", "scenes"} <= set(sections)
    for section in sections:
        for f in dataclasses.fields(getattr(cfg.RunConfig(), section)):
            with pytest.raises(ConfigError, match=f"{section}.{f.name}"):
                load_config("default", **{section: {f.name: object()}})


def test_intrinsics_choices_match_the_camera_presets():
    import typing

    from da2_tasks.config import OneOf, SceneConfig
    from da2_tasks.scenes.cameras import INTRINSICS

    hint = typing.get_type_hints(SceneConfig, include_extras=True)["intrinsics"]
    (choices,) = [c for c in typing.get_args(hint) if isinstance(c, OneOf)]
    assert set(choices.values) == set(INTRINSICS)


def test_a_stopped_prefect_server_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PREFECT_API_URL", "http://127.0.0.1:9/api")  # discard port: nothing
    code, _, err = _run(["dataset", "--warehouse", str(tmp_path / "wh")], capsys)
    assert code == 2 and err.count("\n") == 1 and "PREFECT_API_URL" in err, err


def test_a_warehouse_that_is_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "wh").write_text("")
    code, _, err = _run(["dataset", "--warehouse", str(tmp_path / "wh")], capsys)
    assert code == 2 and err.count("\n") == 1 and "is a file" in err


def test_durations_print_as_seconds_or_hms():
    assert format_duration(dt.timedelta(seconds=12.5)) == "12.5 s"
    assert format_duration(dt.timedelta(hours=1, minutes=2, seconds=3)) == "1:02:03"
    interval = pa.scalar(pa.MonthDayNano([0, 0, 75_000_000_000])).as_py()
    assert format_duration(interval) == "0:01:15"
    table = pa.table({"took": pa.array([interval], pa.month_day_nano_interval())})
    assert "MonthDayNano" not in format_table(table) and "0:01:15" in format_table(table)


# --- da2 sql: read-only --------------------------------------------------------------------

WRITES = [
    "copy (select 1) to '{outside}/x.csv'",
    "copy (select 1) to '{warehouse}/tables/x.csv'",
    "attach '{outside}/y.duckdb'",
    "install httpfs",
    "load httpfs",
    "drop view objects",
    "create table t as select 1",
    "insert into objects select * from objects",
    "set enable_external_access = true",
    "select * from read_csv('/etc/passwd')",
    "select 1; copy (select 1) to '{outside}/z.csv'",
    "pragma version",
]


@pytest.fixture(scope="module")
def small_warehouse(tmp_path_factory) -> Path:
    """A warehouse with two objects rows (the SQL tests need tables, not a run)."""
    from da2_tasks.store.warehouse import Warehouse
    from tests.helpers import object_row

    root = tmp_path_factory.mktemp("sql") / "wh"
    wh = Warehouse(root).init()
    wh.write("objects", "aaaa", object_row("aaaa"))
    wh.write("objects", "bbbb", object_row("bbbb", "chair"))
    return root


@pytest.mark.parametrize("statement", WRITES)
def test_da2_sql_refuses_every_write(statement, small_warehouse, tmp_path, capsys):
    root = tmp_path / "wh"
    shutil.copytree(small_warehouse, root)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    sql = statement.format(outside=tmp_path, warehouse=root)
    code, out, err = _run(["sql", sql, "--warehouse", str(root)], capsys)
    assert code != 0 and "Success" not in out, (out, err)
    assert err.count("\n") == 1, err
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    assert not list(tmp_path.glob("*.csv")) and not list(tmp_path.glob("*.duckdb"))
    code, out, _ = _run(
        ["sql", "select count(*) as n from objects", "--warehouse", str(root)], capsys
    )
    assert code == 0 and "2" in out  # the views are all still there


def test_committed_queries_run_by_name_with_params(small_warehouse, capsys):
    args = ["--warehouse", str(small_warehouse)]
    code, out, err = _run(["sql", "--query", "dataset_counts", *args], capsys)
    assert code == 0, err
    code, _, err = _run(["sql", "--query", "object_top_pairs", *args], capsys)
    assert code == 2 and "missing --param" in err and err.count("\n") == 1
    code, out, err = _run(["sql", "select $n + 1 as m", "--param", "n=41", *args], capsys)
    assert code == 0 and "42" in out, err
    code, _, err = _run(["sql", "--query", "no_such_query", *args], capsys)
    assert code == 2 and "no committed query" in err
    code, _, err = _run(["sql", "select 1", "--param", "x", *args], capsys)
    assert code == 2 and "NAME=VALUE" in err
    # ids stay text, even when all digits with leading zeros (hex digests can be)
    code, out, err = _run(
        [
            "sql",
            "select typeof($object_id) as t, $object_id as v",
            "--param",
            "object_id=0000000000001388",
            *args,
        ],
        capsys,
    )
    assert code == 0 and "VARCHAR" in out and "0000000000001388" in out, err
    code, out, err = _run(["sql", "select typeof($k) as t", "--param", "k=007", *args], capsys)
    assert code == 0 and "VARCHAR" in out, err
    code, out, err = _run(["sql", "select $x * 2 as y", "--param", "x=0.25", *args], capsys)
    assert code == 0 and "0.5" in out, err


def test_da2_sql_does_not_create_a_warehouse(tmp_path, capsys):
    code, _, err = _run(["sql", "select 1", "--warehouse", str(tmp_path / "none")], capsys)
    assert code == 2 and "no warehouse" in err and not (tmp_path / "none").exists()
    assert not os.path.exists(tmp_path / "none")

"""The ``da2`` command line.

    da2 dataset [--meshes DIR] [--warehouse DIR] [--preset tiny|default|paper]
                [--config FILE] [--limit N] [--seed S] [--runner thread|process|dask]
    da2 sql "QUERY"        run SQL over the warehouse's views, print the result as a table
    da2 info               what the warehouse holds
    da2 config             the resolved configuration (preset + file + flags) as TOML-like text
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

from flows.env import PROJECT_ROOT

DEFAULT_WAREHOUSE = PROJECT_ROOT / "warehouse"


def _add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="default", choices=["tiny", "default", "paper"],
                        help="named configuration preset")
    parser.add_argument("--config", type=Path, default=None,
                        help="TOML/JSON file overriding config fields, e.g. [sampling] target_grasps = 500")
    parser.add_argument("--limit", type=int, default=None,
                        help="ingest at most N source meshes (None: the preset's limit; all)")
    parser.add_argument("--seed", type=int, default=None, help="global seed (None: the preset's, 0)")


def _warehouse_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--warehouse", type=Path, default=DEFAULT_WAREHOUSE,
                        help="warehouse folder (Parquet shards, meshes, cache, da2.duckdb)")


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="da2", description=__doc__.split("\n")[0],
                                     formatter_class=fmt)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("dataset", help="ingest, sample grasps, label pairs (cached per object)",
                       formatter_class=fmt)
    p.add_argument("--meshes", type=Path, default=None,
                   help="folder of OBJ/STL/PLY/OFF/GLB meshes (ShapeNetSem metadata.csv honoured); "
                        "default: the embedded procedural set")
    _warehouse_arg(p)
    _add_config_args(p)
    p.add_argument("--runner", default="thread", choices=["thread", "process", "dask"],
                   help="Prefect task runner: threads, local processes, or a Dask cluster")
    p.add_argument("--workers", type=int, default=2, help="concurrent tasks (thread/process/local dask)")
    p.add_argument("--dask-address", default=None,
                   help="scheduler address of an existing Dask cluster (with --runner dask)")

    p = sub.add_parser("serve", help="re-generate the dataset on a cron schedule (Prefect deployment)",
                       formatter_class=fmt)
    p.add_argument("--cron", required=True, help='schedule, e.g. "0 3 * * *" (03:00 daily)')
    p.add_argument("--meshes", type=Path, default=None, help="meshes folder (default: the embedded set)")
    _warehouse_arg(p)
    _add_config_args(p)

    p = sub.add_parser("sql", help="run a SQL query over the warehouse views", formatter_class=fmt)
    p.add_argument("query", help="SQL text, e.g. \"select category, count(*) from objects group by 1\"")
    _warehouse_arg(p)
    p.add_argument("--max-rows", type=int, default=100, help="rows printed at most")
    p.add_argument("--csv", action="store_true", help="print CSV instead of a table")

    p = sub.add_parser("info", help="what the warehouse holds", formatter_class=fmt)
    _warehouse_arg(p)

    p = sub.add_parser("config", help="print the resolved configuration", formatter_class=fmt)
    _add_config_args(p)

    # Further stages register their own subcommands: register(sub, formatter_class) adds
    # parsers whose defaults carry `func`.
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub, fmt)
    return parser


def show_commands(subparsers, formatter_class):
    """The sub-commands of the shared ``show`` parser (created by whichever module asks first)."""
    parser = subparsers.choices.get("show")
    if parser is None:
        parser = subparsers.add_parser("show", help="draw warehouse contents as pictures",
                                       formatter_class=formatter_class)
    for action in parser._actions:  # argparse keeps a parser's sub-commands as one action
        if isinstance(action, argparse._SubParsersAction):
            return action
    return parser.add_subparsers(dest="what", required=True)


def _load_config(args):
    from da2_tasks.config import load_config

    return load_config(args.preset, args.config, limit=args.limit, seed=args.seed)


def _task_runner(args):
    if args.runner == "thread":
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=args.workers)
    if args.runner == "process":
        from prefect.task_runners import ProcessPoolTaskRunner

        return ProcessPoolTaskRunner(max_workers=args.workers)
    from prefect_dask import DaskTaskRunner

    if args.dask_address:
        return DaskTaskRunner(address=args.dask_address)
    return DaskTaskRunner(cluster_kwargs={"n_workers": args.workers, "threads_per_worker": 1,
                                          "processes": True})


def cmd_dataset(args) -> int:
    if args.meshes is not None and not args.meshes.is_dir():
        print(f"da2: error: meshes folder not found: {args.meshes}", file=sys.stderr)
        return 2
    config = _load_config(args)
    from flows.dataset import run_dataset

    started = time.perf_counter()
    summary = run_dataset(args.warehouse, config, args.meshes, args.preset, _task_runner(args))
    for line in summary["rejected"]:
        print(f"  rejected {line}")
    for line in summary["failures"]:
        print(f"  FAILED {line}")
    elapsed = time.perf_counter() - started
    print(f"da2 dataset: {_summary_line(summary)} in {elapsed:.1f} s -> {args.warehouse}")
    return 1 if summary["n_failed"] else 0


def cmd_serve(args) -> int:
    if args.meshes is not None and not args.meshes.is_dir():
        print(f"da2: error: meshes folder not found: {args.meshes}", file=sys.stderr)
        return 2
    import os

    if not os.environ.get("PREFECT_API_URL"):
        print("da2 serve: error: schedules need a running Prefect server (the temporary one runs "
              "none): start `make ui`, then PREFECT_API_URL=http://127.0.0.1:4200/api da2 serve ...",
              file=sys.stderr)
        return 2
    from flows.schedule import dataset_deployment, serve

    deployment = dataset_deployment(args.warehouse, _load_config(args), args.meshes, args.preset,
                                    args.cron)
    print(f"da2 serve: deployment {deployment.name!r} on {args.cron!r}; Ctrl-C stops it")
    serve(deployment)
    return 0


def _summary_line(summary: dict) -> str:
    from flows.dataset import RunSummary

    fields = {k: summary[k] for k in RunSummary.__dataclass_fields__}
    return RunSummary(**fields).line()


def _connect(warehouse: Path):
    from da2_tasks.warehouse import Warehouse

    if not (warehouse / "tables").is_dir():
        raise SystemExit(f"da2: error: no warehouse at {warehouse} (run `da2 dataset` first)")
    return Warehouse(warehouse).connect()


def cmd_sql(args) -> int:
    import duckdb

    con = _connect(args.warehouse)
    try:
        relation = con.sql(args.query)
    except duckdb.Error as error:
        print(f"da2 sql: {error}", file=sys.stderr)
        return 1
    if relation is None:
        return 0
    table = relation.to_arrow_table()
    if args.csv:
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, sys.stdout.buffer)
    else:
        print(format_table(table, args.max_rows))
    return 0


def format_table(table, max_rows: int = 100) -> str:
    """A plain-text table of a pyarrow Table (lists shown compactly)."""
    columns = table.column_names
    rows = table.slice(0, max_rows).to_pylist()

    def show(value) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, list):
            inner = ", ".join(show(v) for v in value[:4])
            return f"[{inner}{', …' if len(value) > 4 else ''}]"
        return "NULL" if value is None else str(value)

    cells = [[show(row[c]) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = [" | ".join(c.ljust(w) for c, w in zip(columns, widths)),
             "-+-".join("-" * w for w in widths)]
    lines += [" | ".join(v.ljust(w) for v, w in zip(r, widths)) for r in cells]
    if table.num_rows > max_rows:
        lines.append(f"… {table.num_rows - max_rows} more rows")
    lines.append(f"({table.num_rows} row{'s' if table.num_rows != 1 else ''})")
    return "\n".join(lines)


def cmd_info(args) -> int:
    from schemas import SCHEMAS, TABLE_DOCS

    con = _connect(args.warehouse)
    print(f"warehouse {args.warehouse.resolve()}")
    for table in SCHEMAS:
        n = con.sql(f"select count(*) from {table}").fetchall()[0][0]  # table names are ours
        print(f"  {table:<18} {n:>9} rows  {TABLE_DOCS[table]}")
    row = con.sql(
        "select count(*) filter (where status = 'ok'), count(*) filter (where status = 'rejected'),"
        " count(distinct category) from objects").fetchall()[0]
    print(f"objects: {row[0]} ok, {row[1]} rejected, {row[2]} categories")
    runs = con.sql("select run_id, finished_at, n_tasks, n_executed, n_failed from runs "
                   "order by finished_at desc limit 1").fetchall()
    if runs:
        last = runs[0]
        print(f"last run {last[0]} at {last[1]}: {last[2]} tasks, {last[3]} executed, {last[4]} failed")
    return 0


def cmd_config(args) -> int:
    print(json.dumps(_load_config(args).to_dict(), indent=2))
    return 0


COMMANDS = {"dataset": cmd_dataset, "sql": cmd_sql, "info": cmd_info, "config": cmd_config,
            "serve": cmd_serve}
COMMAND_MODULES: tuple[str, ...] = ("flows.cli_scenes", "flows.cli_stats")  # modules with register(subparsers, formatter_class)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in COMMANDS:
        return COMMANDS[args.command](args)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

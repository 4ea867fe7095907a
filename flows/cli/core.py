"""``da2 dataset``, ``serve``, ``sql``, ``info`` and ``config``.

da2 dataset [--meshes DIR] [--warehouse DIR] [--preset tiny|default|paper]
            [--config FILE] [--limit N] [--seed S] [--runner thread|process|dask]
da2 serve --cron "0 3 * * *" [--meshes DIR] ...
da2 sql "QUERY"        run SQL over the warehouse's views, print the result as a table
da2 info               what the warehouse holds
da2 config             the resolved configuration (preset + file + flags) as JSON
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from flows.cli import common


def register(subparsers, show, formatter_class) -> None:
    p = subparsers.add_parser(
        "dataset",
        help="ingest, sample grasps, label pairs (cached per object)",
        formatter_class=formatter_class,
    )
    p.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help="folder of OBJ/STL/PLY/OFF/GLB meshes (ShapeNetSem metadata.csv honoured); "
        "default: the embedded procedural set",
    )
    common.warehouse_arg(p)
    common.add_config_args(p)
    p.add_argument(
        "--runner",
        default="thread",
        choices=["thread", "process", "dask"],
        help="Prefect task runner: threads, local processes, or a Dask cluster",
    )
    p.add_argument(
        "--workers", type=int, default=2, help="concurrent tasks (thread/process/local dask)"
    )
    p.add_argument(
        "--dask-address",
        default=None,
        help="scheduler address of an existing Dask cluster (with --runner dask)",
    )

    p = subparsers.add_parser(
        "serve",
        help="re-generate the dataset on a cron schedule (Prefect deployment)",
        formatter_class=formatter_class,
    )
    p.add_argument("--cron", required=True, help='schedule, e.g. "0 3 * * *" (03:00 daily)')
    p.add_argument(
        "--meshes", type=Path, default=None, help="meshes folder (default: the embedded set)"
    )
    common.warehouse_arg(p)
    common.add_config_args(p)

    p = subparsers.add_parser(
        "sql", help="run a SQL query over the warehouse views", formatter_class=formatter_class
    )
    p.add_argument(
        "query", help='SQL text, e.g. "select category, count(*) from objects group by 1"'
    )
    common.warehouse_arg(p)
    p.add_argument("--max-rows", type=int, default=100, help="rows printed at most")
    p.add_argument("--csv", action="store_true", help="print CSV instead of a table")

    p = subparsers.add_parser(
        "info", help="what the warehouse holds", formatter_class=formatter_class
    )
    common.warehouse_arg(p)

    p = subparsers.add_parser(
        "config", help="print the resolved configuration", formatter_class=formatter_class
    )
    common.add_config_args(p)

    for name, func in COMMANDS.items():
        subparsers.choices[name].set_defaults(func=func)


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
    return DaskTaskRunner(
        cluster_kwargs={"n_workers": args.workers, "threads_per_worker": 1, "processes": True}
    )


def cmd_dataset(args) -> int:
    if args.meshes is not None and not args.meshes.is_dir():
        print(f"da2: error: meshes folder not found: {args.meshes}", file=sys.stderr)
        return 2
    config = common.load_config(args)
    from flows.pipeline import run_dataset

    started = time.perf_counter()
    summary = run_dataset(args.warehouse, config, args.meshes, args.preset, _task_runner(args))
    for line in summary["rejected"]:
        print(f"  rejected {line}")
    for line in summary["failures"]:
        print(f"  FAILED {line}")
    elapsed = time.perf_counter() - started
    print(f"da2 dataset: {common.summary_line(summary)} in {elapsed:.1f} s -> {args.warehouse}")
    return 1 if summary["n_failed"] else 0


def cmd_serve(args) -> int:
    if args.meshes is not None and not args.meshes.is_dir():
        print(f"da2: error: meshes folder not found: {args.meshes}", file=sys.stderr)
        return 2
    import os

    if not os.environ.get("PREFECT_API_URL"):
        print(
            "da2 serve: error: schedules need a running Prefect server (the temporary one runs "
            "none): start `make ui`, then PREFECT_API_URL=http://127.0.0.1:4200/api da2 serve ...",
            file=sys.stderr,
        )
        return 2
    from flows.schedule import dataset_deployment, serve

    deployment = dataset_deployment(
        args.warehouse, common.load_config(args), args.meshes, args.preset, args.cron
    )
    print(f"da2 serve: deployment {deployment.name!r} on {args.cron!r}; Ctrl-C stops it")
    serve(deployment)
    return 0


def cmd_sql(args) -> int:
    import duckdb

    con = common.connect(args.warehouse)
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
        print(common.format_table(table, args.max_rows))
    return 0


def cmd_info(args) -> int:
    from schemas import SCHEMAS, TABLE_DOCS

    con = common.connect(args.warehouse)
    print(f"warehouse {args.warehouse.resolve()}")
    for table in SCHEMAS:
        n = con.sql(f"select count(*) from {table}").fetchall()[0][0]  # table names are ours
        print(f"  {table:<18} {n:>9} rows  {TABLE_DOCS[table]}")
    row = con.sql(
        "select count(*) filter (where status = 'ok'), count(*) filter (where status = 'rejected'),"
        " count(distinct category) from objects"
    ).fetchall()[0]
    print(f"objects: {row[0]} ok, {row[1]} rejected, {row[2]} categories")
    runs = con.sql(
        "select run_id, finished_at, n_tasks, n_executed, n_failed from runs "
        "order by finished_at desc limit 1"
    ).fetchall()
    if runs:
        last = runs[0]
        print(
            f"last run {last[0]} at {last[1]}: {last[2]} tasks, {last[3]} executed, {last[4]} failed"
        )
    return 0


def cmd_config(args) -> int:
    print(json.dumps(common.load_config(args).to_dict(), indent=2))
    return 0


COMMANDS = {
    "dataset": cmd_dataset,
    "sql": cmd_sql,
    "info": cmd_info,
    "config": cmd_config,
    "serve": cmd_serve,
}

"""``da2 dataset``, ``serve``, ``sql``, ``verify``, ``info`` and ``config``.

da2 dataset [--meshes DIR] [--warehouse DIR] [--preset tiny|default|paper|learn|fresh]
            [--config FILE] [--limit N] [--seed S] [--runner auto|thread|process|dask]
            [--tasks auto|stage|object] [--wait S] [--repair]
da2 serve --cron "0 3 * * *" [--meshes DIR] [--tasks stage|object] ...
da2 sql "QUERY"        read-only SQL over the warehouse's views, printed as a table
da2 sql --query NAME [--param name=value ...]   a committed query, its $parameters bound
da2 sql --version RUN_ID "QUERY"                  the dataset as of an earlier run
da2 sql --list         every committed query with its parameters and example values
da2 verify             every file intact (manifest: hash, rows), every object complete
da2 info               what the warehouse holds
da2 config             the resolved configuration (preset + file + flags) as JSON

Exit status: 0 done, 1 some task failed (or damage found by verify), 2 bad input (one line on
stderr), 3 the warehouse is in use by another run and ``--wait`` ran out.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from da2_tasks.config import DEFAULT_WORKERS
from flows.cli import common

ADDRESS_PROBE_TIMEOUT_S = 3.0  # a --dask-address that accepts no connection in this is down


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "dataset",
        "build the dataset: ingest, sample, label, payload, render, reach, splits (cached)",
        formatter_class,
        config=True,
    )
    common.one_line_errors(p)
    p.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help="folder of OBJ/STL/PLY/OFF/GLB meshes (ShapeNetSem metadata.csv honoured); "
        "default: the embedded procedural set",
    )
    p.add_argument(
        "--runner",
        default="auto",
        choices=["auto", "thread", "process", "dask"],
        help="Prefect task runner: threads, local processes, or a Dask cluster; auto (default): "
        "threads for a small run, processes for a large one (the first line says which and why)",
    )
    p.add_argument(
        "--workers",
        type=common.positive_int,
        default=DEFAULT_WORKERS,
        help="concurrent tasks, ≥ 1 (thread/process/local dask)",
    )
    _tasks_argument(p, auto=True)
    p.add_argument(
        "--dask-address",
        type=common.dask_address,
        default=None,
        help="scheduler address of an existing Dask cluster (with --runner dask)",
    )
    p.add_argument(
        "--wait",
        type=common.seconds,
        default=None,
        help="seconds to wait while another run holds the warehouse (default: until it is "
        "free; 0: exit 3 at once)",
    )
    p.add_argument(
        "--repair",
        action="store_true",
        help="run the last run again (its preset, meshes and configuration), hashing every "
        "file the runs recorded first (as `da2 verify`), not only those changed since: the "
        "damaged files' tasks run again (what `da2 verify` suggests)",
    )

    p = common.command(
        subparsers,
        "serve",
        "re-generate the dataset on a cron schedule (Prefect deployment)",
        formatter_class,
        config=True,
    )
    p.add_argument(
        "--cron",
        type=common.cron_expression,
        required=True,
        help='schedule, e.g. "0 3 * * *" (03:00 daily)',
    )
    p.add_argument(
        "--meshes", type=Path, default=None, help="meshes folder (default: the embedded set)"
    )
    _tasks_argument(p)
    common.one_line_errors(p)

    p = subparsers.add_parser(
        "sql",
        help="read-only SQL over the warehouse views (or a committed query by name)",
        formatter_class=formatter_class,
    )
    common.one_line_errors(p)
    p.add_argument(
        "query",
        nargs="?",
        default=None,
        help='SQL text, e.g. "select category, count(*) from objects group by 1" (SELECT and '
        "EXPLAIN only: the connection cannot write, attach, install or read outside the "
        "warehouse)",
    )
    p.add_argument(
        "--query",
        dest="query_name",
        default=None,
        metavar="NAME",
        help="run the committed query da2_tasks/store/sql/queries/NAME.sql",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="bind $NAME of the query (repeatable; numbers are passed as numbers)",
    )
    common.warehouse_arg(p)
    p.add_argument(
        "--version",
        dest="dataset_version",
        default=None,
        metavar="RUN_ID",
        help="query the dataset as of a run (its objects only; `da2 versions` lists "
        "the run ids; latest: the current dataset); default: every object the warehouse holds",
    )
    p.add_argument("--max-rows", type=common.positive_int, default=100, help="rows printed at most")
    p.add_argument("--csv", action="store_true", help="print CSV instead of a table")
    p.add_argument(
        "--list",
        dest="list_queries",
        action="store_true",
        help="list the committed queries with their parameters and example values, then exit",
    )

    p = common.command(
        subparsers,
        "verify",
        "check every shard against the manifest and every object for completeness",
        formatter_class,
    )
    common.one_line_errors(p)
    p.add_argument(
        "--quick",
        action="store_true",
        help="what every run checks first: sizes, footers, and the hash of the files changed "
        "since the manifest was written (not of every file)",
    )

    common.one_line_errors(
        common.command(subparsers, "info", "what the warehouse holds", formatter_class)
    )

    p = subparsers.add_parser(
        "config", help="print the resolved configuration", formatter_class=formatter_class
    )
    common.one_line_errors(p)
    common.add_config_args(p)

    for name, func in COMMANDS.items():
        subparsers.choices[name].set_defaults(func=func)


def _tasks_argument(p, auto: bool = False) -> None:
    """``--tasks``; ``auto``: the default is chosen with the runner (``da2 dataset``)."""
    p.add_argument(
        "--tasks",
        default="auto" if auto else "stage",
        choices=["auto", "stage", "object"] if auto else ["stage", "object"],
        help="Prefect task grain: one task per stage and object (the UI shows every stage), or "
        "one per object running its stages, each cached under its stage's key (same tables and "
        "cache; an eighth of the task runs; its log and artifact list the stages)"
        + ("; auto (default): chosen with --runner" if auto else ""),
    )


def _task_runner(args, runner: str):
    if runner == "thread":
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=args.workers)
    if runner == "process":
        from flows.runners import ProcessRunner

        return ProcessRunner(max_workers=args.workers)
    from prefect_dask import DaskTaskRunner

    if args.dask_address:
        return DaskTaskRunner(address=args.dask_address)
    return DaskTaskRunner(
        cluster_kwargs={"n_workers": args.workers, "threads_per_worker": 1, "processes": True}
    )


def _check_writable(warehouse: Path) -> None:
    """One line, exit 2, when the warehouse (or the folder it would be made in) is not
    writable: before any task runs, not 245 lines of traceback later."""
    target = warehouse if warehouse.exists() else warehouse.parent
    while not target.exists() and target != target.parent:
        target = target.parent
    if warehouse.exists() and not warehouse.is_dir():
        common.fail(f"warehouse {warehouse} is a file, not a folder")
    if not os.access(target, os.W_OK | os.X_OK):
        what = "warehouse" if target == warehouse else "folder"
        common.fail(f"cannot write to the {what} {target} (read-only, or not yours)")
    tables = warehouse / "tables"
    if tables.exists() and not os.access(tables, os.W_OK | os.X_OK):
        common.fail(f"cannot write to the warehouse {warehouse} (its tables/ are read-only)")


def _check_dask_address(address: str) -> None:
    """One line, exit 2, when ``--dask-address`` (its form checked by ``common.dask_address``)
    names no scheduler that accepts a connection (before any server or task starts)."""
    import socket

    try:
        socket.create_connection(common.host_port(address), ADDRESS_PROBE_TIMEOUT_S).close()
    except OSError as error:
        common.fail(
            f"no Dask scheduler answers at --dask-address {address} "
            f"({error.strerror or type(error).__name__}); start it, or drop --dask-address"
        )


def _last_run_again(args) -> tuple:
    """``--repair``: the last run's (config, meshes, preset), from its ``runs`` row."""
    from da2_tasks.config import ConfigError, load_config_dict
    from da2_tasks.store.verify import last_run
    from da2_tasks.store.warehouse import Warehouse

    given = [f for f in ("config", "limit", "seed", "meshes") if getattr(args, f) is not None]
    if given or args.preset != "default":
        flags = ", ".join(f"--{f}" for f in given or ["preset"])
        common.fail(f"--repair runs the last run's own configuration again; drop {flags}")
    run = last_run(Warehouse(args.warehouse))
    if run is None:
        common.fail(f"--repair: no run recorded in {args.warehouse} (run `da2 dataset` first)")
    try:
        config = load_config_dict(json.loads(run["config_json"]))
    except (ConfigError, ValueError) as error:
        common.fail(f"--repair: the last run's configuration does not load here ({error})")
    meshes = None if run["meshes"] == "builtin" else Path(run["meshes"])
    return config, meshes, run["preset"]


def cmd_dataset(args) -> int:
    if args.repair:
        config, args.meshes, args.preset = _last_run_again(args)
    if args.meshes is not None and not args.meshes.is_dir():
        common.fail(f"meshes folder not found: {args.meshes}")
    if not args.repair:
        config = common.load_config(args)
    _check_writable(args.warehouse)
    from flows.runners import AUTO, choose_execution, count_sources

    if args.dask_address and args.runner not in (AUTO, "dask"):
        common.fail(f"--dask-address needs --runner dask (or no --runner), not {args.runner}")
    runner = "dask" if args.dask_address else args.runner  # an address given: its cluster
    execution = choose_execution(
        count_sources(args.meshes, config), runner, args.tasks, args.workers
    )
    if execution.runner == "dask" and args.dask_address:
        _check_dask_address(args.dask_address)
    from da2_tasks.store.warehouse import WarehouseLocked
    from flows.pipeline import run_dataset

    started = time.perf_counter()

    def note(line: str) -> None:
        print(f"da2 dataset: {line}", flush=True)

    note(execution.line())  # the run's first line
    try:
        summary = run_dataset(
            args.warehouse,
            config,
            args.meshes,
            args.preset,
            _task_runner(args, execution.runner),
            wait_s=args.wait,
            notify=note,
            tasks=execution.tasks,
            repair=args.repair,
        )
    except WarehouseLocked as error:
        common.fail(f"{error}; try again later, or --wait SECONDS", common.EXIT_LOCKED)
    for line in summary["rejected"]:
        print(f"  rejected {line}")
    common.print_failures(summary["failures"])
    elapsed = time.perf_counter() - started
    print(f"da2 dataset: {common.summary_line(summary)} in {elapsed:.1f} s -> {args.warehouse}")
    return 1 if summary["n_failed"] else 0


def cmd_serve(args) -> int:
    if args.meshes is not None and not args.meshes.is_dir():
        common.fail(f"meshes folder not found: {args.meshes}")
    if not os.environ.get("PREFECT_API_URL"):
        print(
            "da2 serve: error: schedules need a running Prefect server (the temporary one runs "
            "none): start `make ui`, then PREFECT_API_URL=http://127.0.0.1:4200/api da2 serve ...",
            file=sys.stderr,
        )
        return 2
    from flows.cli.faults import check_prefect_api
    from flows.schedule import dataset_deployment, serve

    check_prefect_api()

    deployment = dataset_deployment(
        args.warehouse,
        common.load_config(args),
        args.meshes,
        args.preset,
        args.cron,
        tasks=args.tasks,
    )
    print(f"da2 serve: deployment {deployment.name!r} on {args.cron!r}; Ctrl-C stops it")
    serve(deployment)
    return 0


def _param_value(name: str, text: str):
    """A --param value: an int or float when it reads as one, else the string.

    Ids stay text: a parameter named ``*_id`` is always a string (object ids are hex digests,
    and ``0000000000001388`` is an id, not 1388), and so is a number written with a leading
    zero, which int() would silently change.
    """
    if name.endswith("_id") or (len(text) > 1 and text.startswith("0") and text[1] != "."):
        return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _parse_params(items: list[str]) -> dict:
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.isidentifier():
            common.fail(f"--param {item!r}: expected NAME=VALUE")
        params[name] = _param_value(name, value)
    return params


def run_read_only(con, sql: str, params: dict | None = None):
    """Run user SQL on a sandboxed connection: only SELECT/EXPLAIN statements reach DuckDB
    (``queries.read_only_statements``; a `drop view` would otherwise "succeed" on the
    in-memory views and change nothing, a `COPY ... TO` write into the warehouse)."""
    from da2_tasks.store.queries import read_only_statements

    relation = None
    for statement in read_only_statements(con, sql):
        relation = con.sql(statement.query, params=params) if params else con.sql(statement.query)
    return relation


def _print_stored(path: Path, args) -> bool:
    """Print a committed query's stored answer (``queries.stored_result``) as ``cmd_sql``
    prints a computed one: the table reads only the row groups holding the first
    ``--max-rows`` rows, and the row count from the file's footer (a bulk answer of 25 M rows
    prints in the time of one row group). False when the file cannot be read (then computed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        if args.csv:
            import pyarrow.csv as pacsv

            table = pq.ParquetFile(path).read()  # (read_table would import pyarrow.dataset)
            pacsv.write_csv(common.csv_ready(table), sys.stdout.buffer)
            return True
        file = pq.ParquetFile(path)
        meta = file.metadata
        groups, rows = [], 0
        for i in range(meta.num_row_groups):
            if rows >= args.max_rows:
                break
            groups.append(i)
            rows += meta.row_group(i).num_rows
        head = file.read_row_groups(groups) if groups else file.schema_arrow.empty_table()
    except (OSError, pa.ArrowInvalid):
        return False  # damaged: computed (and stored again) as if there were none
    print(common.format_table(head, args.max_rows, n_rows=meta.num_rows))
    return True


def cmd_sql(args) -> int:
    from da2_tasks.store.queries import (
        QueryError,
        query_parameters,
        query_text,
        run_query,
        stored_result,
    )

    if args.list_queries:
        from flows.cli.query_list import print_query_list

        return print_query_list()
    params = _parse_params(args.param)
    if (args.query is None) == (args.query_name is None):
        common.fail("give SQL text or --query NAME (one of the two)")
    if args.query_name is not None:
        try:
            sql = query_text(args.query_name)
        except QueryError as error:
            common.fail(str(error))
    else:
        sql = args.query
    wanted = query_parameters(sql)
    if set(params) != wanted:
        missing, extra = sorted(wanted - set(params)), sorted(set(params) - wanted)
        common.fail(
            f"the query binds {sorted(wanted) or 'no parameters'}"
            + (f"; missing --param {', '.join(missing)}" if missing else "")
            + (f"; unknown --param {', '.join(extra)}" if extra else "")
        )
    if (
        args.query_name is not None
        and args.dataset_version is None
        and (args.warehouse / "tables").is_dir()
    ):  # a stored answer over the current compacted version: read without DuckDB or views
        path = stored_result(args.warehouse.resolve(), args.query_name, **params)
        if path is not None and _print_stored(path, args):
            return 0
    import duckdb

    con = common.connect(args.warehouse, read_only=True, version=args.dataset_version)
    try:
        if args.query_name is not None:  # committed SQL: through run_query, so its result is
            table = run_query(con, args.query_name, **params)  # stored per compacted version
        else:
            relation = run_read_only(con, sql, params)
            if relation is None:
                return 0
            table = relation.to_arrow_table()
    except (PermissionError, QueryError) as error:  # QueryRefused, or no statement at all
        print(f"da2 sql: {error}", file=sys.stderr)
        return common.EXIT_BAD_INPUT
    except duckdb.Error as error:
        print(f"da2 sql: {str(error).splitlines()[0]}", file=sys.stderr)
        return 1
    if args.csv:
        import pyarrow.csv as pacsv

        sys.stdout.flush()
        pacsv.write_csv(common.csv_ready(table), sys.stdout.buffer)
    else:
        print(common.format_table(table, args.max_rows))
    return 0


def cmd_verify(args) -> int:
    from da2_tasks.store.verify import verify
    from da2_tasks.store.warehouse import Warehouse, WarehouseError

    if not common.require_warehouse(args.warehouse):
        return common.EXIT_BAD_INPUT
    try:
        report = verify(Warehouse(args.warehouse.resolve()), full=not args.quick)
    except WarehouseError as error:
        common.fail(str(error))
    if report.ok:
        print(f"da2 verify: {report.n_checked} files intact, every object complete")
        return 0
    for line in report.lines():
        print(f"  {line}")
    n_objects = len({d.owner for d in report.damage})
    print(f"da2 verify: {len(report.damage)} damaged or missing files in {n_objects} objects")
    return 1


def cmd_info(args) -> int:
    from schemas import SCHEMAS, TABLE_DOCS

    con = common.connect(args.warehouse)
    print(f"warehouse {args.warehouse.resolve()}")
    counts = con.sql(  # one statement for every table (table names are ours): each count is
        "select " + ", ".join(f"(select count(*) from {t})" for t in SCHEMAS)  # the footers'
    ).fetchall()[0]  # row counts; one query's overhead instead of one per table
    for table, n in zip(SCHEMAS, counts, strict=True):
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
            f"last run {last[0]} at {last[1]}: {last[2]} tasks, {last[3]} executed, "
            f"{last[4]} failed"
        )
    return 0


def cmd_config(args) -> int:
    print(json.dumps(common.load_config(args).to_dict(), indent=2))
    return 0


COMMANDS = {
    "dataset": cmd_dataset,
    "sql": cmd_sql,
    "verify": cmd_verify,
    "info": cmd_info,
    "config": cmd_config,
    "serve": cmd_serve,
}

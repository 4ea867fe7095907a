"""``da2 compact`` and ``da2 versions``: the compacted query layer and dataset versions.

da2 compact [--warehouse DIR]    pack changed shards into the compacted layer the views read
da2 versions [--warehouse DIR]   the dataset versions recorded (one per run), newest last
"""

from __future__ import annotations

import sys

from flows.cli import common


def register(subparsers, show, formatter_class) -> None:
    p = subparsers.add_parser(
        "compact",
        help="pack changed shards into the compacted files the views read (incremental)",
        formatter_class=formatter_class,
    )
    common.warehouse_arg(p)
    p.set_defaults(func=cmd_compact)

    p = subparsers.add_parser(
        "versions",
        help="the dataset versions recorded (objects per run)",
        formatter_class=formatter_class,
    )
    common.warehouse_arg(p)
    p.set_defaults(func=cmd_versions)


def cmd_compact(args) -> int:
    from da2_tasks.store import compact
    from da2_tasks.store.warehouse import Warehouse, warehouse_lock
    from flows.finish import drop_damaged_version, warm_query_cache

    if not (args.warehouse / "tables").is_dir():
        print(f"da2 compact: error: no warehouse at {args.warehouse}", file=sys.stderr)
        return 2
    wh = Warehouse(args.warehouse.resolve()).init()
    with warehouse_lock(wh.root, on_wait=lambda line: print(f"da2 compact: {line}")):
        drop_damaged_version(wh, lambda line: print(f"da2 compact: {line}", file=sys.stderr))
        try:
            report = compact.compact(wh)
        except Exception as error:  # a damaged shard, a full disk: the previous version stays
            first = str(error).splitlines()[0] if str(error) else type(error).__name__
            print(f"da2 compact: error: {first} (previous version kept)", file=sys.stderr)
            return 2
        warm_query_cache(wh)
        wh.write_duckdb_file()
    print(f"da2 compact: {report.line()}")
    return 0


def cmd_versions(args) -> int:
    con = common.connect(args.warehouse)
    table = con.sql(
        "select v.run_id, max(v.recorded_at) as recorded_at, count(*) as n_objects, "
        "count(*) filter (where o.status = 'ok') as n_ok "
        "from dataset_versions v left join objects o using (object_id) "
        "group by v.run_id order by recorded_at"
    ).to_arrow_table()
    print(common.format_table(table, max_rows=1000))
    return 0

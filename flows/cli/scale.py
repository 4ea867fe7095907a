"""``da2 compact`` and ``da2 versions``: the compacted query layer and dataset versions.

da2 compact [--warehouse DIR]    pack changed shards into the compacted layer the views read
da2 versions [--warehouse DIR]   the dataset versions recorded (one per run), newest last
"""

from __future__ import annotations

import sys

from flows.cli import common


def register(subparsers, show, formatter_class) -> None:
    common.command(
        subparsers,
        "compact",
        "pack changed shards into the compacted files the views read (incremental)",
        formatter_class,
        cmd_compact,
    )
    common.command(
        subparsers,
        "versions",
        "the dataset versions recorded (objects per run)",
        formatter_class,
        cmd_versions,
    )


def cmd_compact(args) -> int:
    """What the end of every run does (``flows.finish.refresh_query_layer``): a damaged
    compacted version dropped, the warehouse compacted (a damaged changed shard named and
    left out, the rest compacted), the query cache warmed, ``da2.duckdb`` rewritten."""
    from da2_tasks.store.warehouse import Warehouse, warehouse_lock
    from flows.finish import refresh_query_layer

    if not common.require_warehouse(args.warehouse, "compact"):
        return common.EXIT_BAD_INPUT
    wh = Warehouse(args.warehouse.resolve()).init()
    with warehouse_lock(wh.root, on_wait=lambda line: print(f"da2 compact: {line}")):
        line = refresh_query_layer(
            wh,
            None,
            info=lambda text: print(f"da2 compact: {text}"),
            error=lambda text: print(f"da2 compact: {text}", file=sys.stderr),
        )
    return 0 if line is not None else 2  # None: failed, the previous version stays current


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

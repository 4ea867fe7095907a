"""The end of every command that writes shards: record, compact, rewrite ``da2.duckdb``.

A dataset run ends with ``finish_run`` (``flows.pipeline.dataset_flow``, after the ``runs`` row
and the manifest are written)::

    finish_run(wh, summary.as_dict(), [r["object_id"] for r in current], run_config, logger)

A stage command outside the dataset flow (``da2 physics``, ``lift``, ``reach``, ``train``,
``evaluate``, ``closed-loop``, ``import``) ends with ``finish_stage`` so it leaves the warehouse
as consistent as a run: the shards it wrote recorded in ``manifest.json`` (else ``da2 verify``
and the next run's start-of-run check would take a rewritten shard for a damaged one), the
compacted layer rebuilt, ``da2.duckdb`` rewritten::

    since = time.time_ns()
    summary = run_physics(...)
    finish_stage(wh, since)

Both refresh the query layer the same way (``refresh_query_layer``). A compaction that fails
leaves the previous compacted version current (the views stay exact: they read the newer
shards directly); it is reported as an error line, never raised, so the command's results
stand.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from da2_tasks.config import CompactionConfig, RunConfig
from da2_tasks.store import compact
from da2_tasks.store.files import (
    CURRENT,
    EMPTY_SHARD,
    CompactionError,
    compacted_dir,
    current_version,
    scan_shards,
    shard_file,
    shard_problem,
)
from da2_tasks.store.queries import connect, query_names, query_parameters, query_text
from da2_tasks.store.query_cache import cached_query
from da2_tasks.store.refs import Artefact
from da2_tasks.store.versions import record_dataset_version
from da2_tasks.store.warehouse import Warehouse, warehouse_lock

Say = Callable[[str], None]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def refresh_query_layer(
    wh: Warehouse, config: CompactionConfig | None, info: Say = print, error: Say = _stderr
) -> str | None:
    """Compact the warehouse, warm the committed queries' stored results, rewrite
    ``da2.duckdb`` over the new version. Call with the warehouse lock held. A current version
    whose files are damaged (``verify.compacted_problems``) is dropped first, so the
    compaction rebuilds it from the shards.

    Returns the compaction's one-line report, or None when it failed (``error`` got why; the
    previous version stays current and ``da2.duckdb`` is still rewritten, over it and the
    newer shards)."""
    line = None

    def damaged(text: str) -> None:  # a shard the compaction or the views cannot read
        error(f"damaged shard {text}")

    drop_damaged_version(wh, error)
    try:
        line = compact.compact(wh.root, config, on_damage=damaged).line()
        info(line)
    except Exception as failure:  # whatever went wrong, the previous version stands
        first = str(failure).splitlines()[0] if str(failure) else type(failure).__name__
        error(f"compaction failed, previous version kept: {first}")
    if line is not None:
        try:
            warm_query_cache(wh, config)
        except Exception as failure:  # a cache only: the queries still answer without it
            error(f"warming the committed queries failed: {str(failure).splitlines()[0]}")
    wh.write_duckdb_file(on_damage=damaged)
    return line


def drop_damaged_version(wh: Warehouse, error: Say = _stderr) -> bool:
    """Unpublish the current compacted version when its files are damaged
    (``verify.compacted_problems``): an incremental compaction would keep a damaged part, so
    the next one rebuilds every table from the shards (the views read the shards meanwhile).
    Call with the warehouse lock held. Returns whether it did."""
    from da2_tasks.store.verify import compacted_problems

    damaged = compacted_problems(wh.root)
    if not damaged:
        return False
    path, problem = sorted(damaged.items())[0]
    error(f"compacted version damaged ({path}: {problem}): rebuilding it from the shards")
    (compacted_dir(wh.root) / CURRENT).unlink(missing_ok=True)
    return True


def finish_run(
    wh: Warehouse, summary: dict, object_ids: list[str], config: RunConfig, logger
) -> str | None:
    """Record the run's dataset version (in ``manifest.json`` too), compact the warehouse,
    warm the query cache, rewrite ``da2.duckdb``, publish the run artifact.

    Called by the dataset flow with the warehouse lock held. Returns the compaction's one-line
    report, or None if it failed (logged as an error; the run's results stand).
    """
    from flows.artifacts import publish_run_artifact

    version = record_dataset_version(wh.root, summary["run_id"], object_ids)
    wh.update_manifest([wh.artefact(version)])  # which objects form the dataset as of this run

    def error(text: str) -> None:
        """The UI's log, and the console (which shows none of Prefect's log: flows/env.py)."""
        logger.error("%s", text)
        _stderr(f"da2 dataset: warning: {text}")

    line = refresh_query_layer(
        wh, config.compaction, info=lambda text: logger.info("%s", text), error=error
    )
    publish_run_artifact(summary)
    return line


def written_since(wh: Warehouse, since_ns: int) -> list[Artefact]:
    """Manifest entries of the readable shards, meshes and clouds written at or after
    ``since_ns`` (a ``time.time_ns()`` taken before the command wrote anything).

    Cheap: only the folders whose mtime is that recent are listed (every shard write bumps its
    table folder, ``note_write``; a new file bumps its folder). A shard whose footer does not
    read is left out: recording it would hide damage from ``da2 verify``.
    """
    found: list[Artefact] = []
    for folder in _recent_dirs(wh.tables_dir, since_ns):
        for key, (_size, mtime) in sorted(scan_shards(wh.root, folder.name).items()):
            path = shard_file(wh.root, folder.name, key)
            if key != EMPTY_SHARD and mtime >= since_ns and shard_problem(path, None) is None:
                found.append(wh.artefact(path))
    for folder, suffix in ((wh.meshes_dir, ".ply"), (wh.root / "clouds", ".npz")):
        try:
            if os.stat(folder).st_mtime_ns < since_ns:
                continue
            entries = list(os.scandir(folder))
        except FileNotFoundError:
            continue
        for entry in sorted(entries, key=lambda e: e.name):
            if entry.name.endswith(suffix) and entry.stat().st_mtime_ns >= since_ns:
                found.append(wh.artefact(Path(entry.path)))
    return found


def _recent_dirs(folder: Path, since_ns: int) -> list[Path]:
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return []
    return [Path(e.path) for e in entries if e.is_dir() and e.stat().st_mtime_ns >= since_ns]


def finish_stage(
    wh: Warehouse | Path,
    since_ns: int,
    config: CompactionConfig | None = None,
    info: Say = print,
    error: Say = _stderr,
    wait_s: float | None = None,
) -> str | None:
    """The end of a stage command: its new shards recorded, compacted, ``da2.duckdb`` rewritten.

    since_ns : ``time.time_ns()`` before the stage started; what it wrote is found by mtime
        (``written_since``, less ``config.racy_margin_s``: file-system clocks tick coarsely).
    Takes the warehouse lock (a dataset run writing meanwhile is waited for, ``info`` says so).
    Returns the compaction's one-line report; None when it failed (``error`` says why) or
    when the command wrote nothing and the warehouse was compacted already (nothing to do).
    """
    wh = wh if isinstance(wh, Warehouse) else Warehouse(Path(wh))
    wh = Warehouse(wh.root.resolve())
    config = config or CompactionConfig()
    with warehouse_lock(wh.root, wait_s, on_wait=info):
        written = written_since(wh, since_ns - int(config.racy_margin_s * 1e9))
        if not written and _compacted(wh):
            return None  # nothing new (a refused or fully cached command): all stays current
        if written:
            wh.update_manifest(written)
        return refresh_query_layer(wh, config, info, error)


def _compacted(wh: Warehouse) -> bool:
    try:
        return current_version(wh.root) is not None
    except CompactionError:
        return False  # unreadable: the compaction below reports why


def _arrow_result(con: Any, sql: str, params: dict[str, Any] | None) -> Any:
    """The query's rows as an Arrow table (the computation ``cached_query`` stores)."""
    return (con.sql(sql, params=params) if params else con.sql(sql)).to_arrow_table()


def warm_query_cache(wh: Warehouse, config: CompactionConfig | None = None) -> list[str]:
    """Store the committed queries' results over the new compacted version, so the first
    ``da2 stats`` / ``da2 sql --query`` / ``run_query`` after a run reads them back: every
    query without parameters (bulk answers too, up to ``CompactionConfig.warm_max_rows``:
    the training loader's and the bootstrap's inputs), and the parameterised ones with the
    values ``da2 stats`` passes (``report_parameters``). Returns the names warmed."""
    from da2_tasks.reports.collect import report_parameters

    limit = (config or CompactionConfig()).warm_max_rows
    con = connect(wh.root)
    warmed = []
    try:
        sets = report_parameters(con)
        for name in query_names():
            sql = query_text(name)
            params = {} if not query_parameters(sql) else sets.get(name)
            if params is None:
                continue  # cached at first use, per parameter set
            cached_query(
                con,
                name,
                sql,
                params,
                functools.partial(_arrow_result, con, sql, params),
                max_rows=limit,
            )
            warmed.append(name)
    finally:
        con.close()
    return warmed

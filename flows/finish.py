"""The end of a dataset run: record its dataset version, compact, publish its artifact.

One hook for ``flows.pipeline.dataset_flow``, called after the ``runs`` row is written and
before ``wh.write_duckdb_file()`` (so ``da2.duckdb`` reads the new compacted version)::

    finish_run(wh, summary.__dict__, [r["object_id"] for r in ingested], run_config, logger)
"""

from __future__ import annotations

from da2_tasks.config import RunConfig
from da2_tasks.store import compact
from da2_tasks.store.warehouse import SchemaError, Warehouse


def finish_run(
    wh: Warehouse, summary: dict, object_ids: list[str], config: RunConfig, logger
) -> str | None:
    """Record the run's dataset version, compact the warehouse, publish the run artifact.

    A compaction that fails leaves the previous compacted version current (the views stay
    correct: they read the newer shards directly); it is logged as an error, not raised, so
    the run's results stand. Returns the compaction's one-line report, or None if it failed.
    """
    from flows.artifacts import publish_run_artifact

    compact.record_dataset_version(wh, summary["run_id"], object_ids)
    line = None
    try:
        line = compact.compact(wh, config.compaction).line()
        logger.info("%s", line)
    except (SchemaError, compact.CompactionError, OSError, ValueError) as error:
        logger.error("compaction failed, previous version kept: %s", error)
    if line is not None:
        warm_query_cache(wh)
    publish_run_artifact(summary)
    return line


def warm_query_cache(wh: Warehouse) -> list[str]:
    """Run every committed query without parameters once over the new compacted version, so
    the first ``da2 stats`` / ``run_query`` after a run reads stored results."""
    from da2_tasks.store.queries import query_names, query_parameters, query_text

    con = compact.connect(wh.root)
    warmed = []
    try:
        for name in query_names():
            sql = query_text(name)
            if query_parameters(sql):
                continue  # cached at first use, per parameter set
            compact.cached_query(con, name, sql, {}, lambda sql=sql: con.sql(sql).to_arrow_table())
            warmed.append(name)
    finally:
        con.close()
    return warmed

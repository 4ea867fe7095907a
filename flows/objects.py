"""The ingest task: one source mesh → its ``objects`` row (ok or rejected) and its normalised mesh."""

from __future__ import annotations

from pathlib import Path

from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.objects import ingest
from da2_tasks.store.warehouse import Warehouse, atomic_write_bytes
from da2_tasks.versions import stage_versions
from flows.keys import guarded_key, hash_key, warehouse_part


def ingest_base_key(parameters) -> tuple[str, str]:
    """(base key, object_id) of an ingest task."""
    source: ingest.SourceMesh = parameters["source"]
    config: RunConfig = parameters["config"]
    sha = ingest.hashed(source).sha256
    base = hash_key(
        "ingest",
        *stage_versions("ingest"),
        sha,
        source.rel_path,
        source.category,
        repr(source.up),
        source.source_set,
        config.stage_hash("ingest"),
        warehouse_part(parameters),
    )
    return base, ingest.object_id_for(sha, source.up, config.ingest, config.seed)


def ingest_cache_key(context, parameters) -> str:
    base, object_id = ingest_base_key(parameters)
    return guarded_key(base, parameters["warehouse"], [("objects", object_id)])


@task(
    name="ingest",
    cache_key_fn=ingest_cache_key,
    persist_result=True,
    task_run_name="ingest-{source.name}",
)
def ingest_object(source: ingest.SourceMesh, warehouse: str, config: RunConfig) -> dict:
    """Normalise one source mesh; write its ``objects`` row (ok or rejected) and its mesh."""
    wh = Warehouse(Path(warehouse))
    fingerprint, _ = ingest_base_key({"source": source, "warehouse": warehouse, "config": config})
    row, ply = ingest.ingest_source(source, config.ingest, config.seed)
    shards = []
    if ply is not None:
        mesh_path = wh.mesh_path(row["object_id"])
        if not mesh_path.exists():  # content-addressed: written once
            atomic_write_bytes(ply, mesh_path)
        row["mesh_path"] = str(mesh_path.relative_to(wh.root))
        shards.append(str(mesh_path))
    shards.append(
        str(wh.write("objects", row["object_id"], {k: [v] for k, v in row.items()}, fingerprint))
    )
    return {
        "object_id": row["object_id"],
        "source_sha256": row["source_sha256"],
        "name": source.name,
        "category": row["category"],
        "status": row["status"],
        "reason": row["reason"],
        "shards": shards,
    }

"""The ingest task: one source mesh → its ``objects`` row (ok or rejected), its normalised mesh."""

from __future__ import annotations

from pathlib import Path

from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.objects import ingest
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.refs import ObjectRef
from da2_tasks.store.warehouse import Warehouse
from flows import keys


def ingest_object_id(source: ingest.SourceMesh, config: RunConfig) -> str:
    return ingest.object_id_for(ingest.hashed(source).sha256, source.up, config.ingest, config.seed)


@task(
    name="ingest",
    cache_key_fn=keys.ingest_cache_key,
    persist_result=True,
    task_run_name="ingest-{source.name}",
)
def ingest_object(source: ingest.SourceMesh, warehouse: str, config: RunConfig) -> ObjectRef:
    """Normalise one source mesh; write its ``objects`` row (ok or rejected) and its mesh."""
    wh = Warehouse(Path(warehouse))
    fingerprint = keys.ingest_key(source, config)
    row, ply = ingest.ingest_source(source, config.ingest, config.seed)
    shards = []
    if ply is not None:
        mesh_path = wh.mesh_path(row["object_id"])
        # Content-addressed, but rewritten when the file on disk is not these bytes (damaged).
        if not mesh_path.is_file() or mesh_path.read_bytes() != ply:
            atomic_write_bytes(ply, mesh_path)
        row["mesh_path"] = wh.relative(mesh_path)
        shards.append(wh.artefact(mesh_path))
    path = wh.write("objects", row["object_id"], {k: [v] for k, v in row.items()}, fingerprint)
    shards.append(wh.artefact(path))
    return ObjectRef(
        object_id=row["object_id"],
        source_sha256=row["source_sha256"],
        name=source.name,
        category=row["category"],
        status=row["status"],
        reason=row["reason"],
        shards=tuple(shards),
    )

"""Thin Prefect tasks: read inputs by hash/path → call one kernel → write shards atomically.

One task per (stage, object), never per grasp or pair (a task run costs ~7 ms of Prefect
overhead). Cache keys follow SPEC §9: input content hashes + the hash of the config sections
the stage depends on + the KERNEL_VERSION of the code it calls (Prefect's TASK_SOURCE would hash
only the task's body, not the kernels) + the warehouse. Tasks take paths and hashes, never
meshes or arrays.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
from prefect import task

from da2_tasks import geometry, ingest, pairing, sampling
from da2_tasks.config import RunConfig, object_rng
from da2_tasks.gripper import GRIPPER_DIR, load_gripper
from da2_tasks.warehouse import Warehouse, atomic_write_bytes

RNG_STREAM_SAMPLING = 1
RNG_STREAM_PAIRS = 2


def _key(*parts: str) -> str:
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def _warehouse_part(parameters) -> str:
    return str(Path(parameters["warehouse"]).resolve())


@functools.cache
def gripper_hash(name: str) -> str:
    """Content hash of a gripper's data file: editing its boxes changes every grasp."""
    return hashlib.sha256((GRIPPER_DIR / f"{name}.json").read_bytes()).hexdigest()[:16]


def guarded_key(base: str, warehouse: str, shards: list[tuple[str, str]]) -> str:
    """The cache key ``base`` (SPEC §9), unless the task's shards on disk are not the ones it wrote.

    Shards are keyed by object or scene, cache records by configuration: a run with another
    config rewrites the shards, and a later cache hit for the first config would then leave the
    other config's rows in place. Tasks write ``base`` into each shard's metadata; when a shard
    there carries another fingerprint, or is missing while the record remains (a deleted
    shard, a task killed between two writes), the key changes, so the task runs again.

    shards : [(table, shard key)] — every shard the task writes
    """
    wh = Warehouse(Path(warehouse))
    found = [wh.shard_fingerprint(table, key) for table, key in shards]
    if all(f == base for f in found):
        return base
    if all(f is None for f in found) and not (wh.cache_dir / base).exists():
        return base  # never run here
    return _key(base, "rewrite", *(f or "absent" for f in found))


def ingest_base_key(parameters) -> tuple[str, str]:
    """(base key, object_id) of an ingest task."""
    source: ingest.SourceMesh = parameters["source"]
    config: RunConfig = parameters["config"]
    sha = ingest.hashed(source).sha256
    base = _key(
        "ingest", ingest.KERNEL_VERSION, sha, source.rel_path, source.category, repr(source.up),
        source.source_set, config.stage_hash("ingest"), _warehouse_part(parameters),
    )
    return base, ingest.object_id_for(sha, source.up, config.ingest, config.seed)


def sample_base_key(parameters) -> str:
    obj, config = parameters["obj"], parameters["config"]
    return _key(
        "sample", sampling.KERNEL_VERSION, obj["object_id"], config.stage_hash("sampling"),
        gripper_hash(config.sampling.gripper), _warehouse_part(parameters),
    )


def label_base_key(parameters) -> str:
    obj, config = parameters["obj"], parameters["config"]
    return _key(
        "label", sampling.KERNEL_VERSION, pairing.KERNEL_VERSION, geometry.KERNEL_VERSION,
        obj["object_id"], config.stage_hash("sampling", "pairs"),
        gripper_hash(config.sampling.gripper), _warehouse_part(parameters),
    )


def ingest_cache_key(context, parameters) -> str:
    base, object_id = ingest_base_key(parameters)
    return guarded_key(base, parameters["warehouse"], [("objects", object_id)])


def sample_cache_key(context, parameters) -> str:
    object_id = parameters["obj"]["object_id"]
    return guarded_key(sample_base_key(parameters), parameters["warehouse"],
                       [("grasps", object_id), ("grasp_stats", object_id)])


def label_cache_key(context, parameters) -> str:
    object_id = parameters["obj"]["object_id"]
    return guarded_key(label_base_key(parameters), parameters["warehouse"],
                       [("pairs", object_id), ("pair_stats", object_id)])


@task(name="ingest", cache_key_fn=ingest_cache_key, persist_result=True,
      task_run_name="ingest-{source.name}")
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
    shards.append(str(wh.write("objects", row["object_id"], {k: [v] for k, v in row.items()},
                               fingerprint)))
    return {
        "object_id": row["object_id"],
        "source_sha256": row["source_sha256"],
        "name": source.name,
        "category": row["category"],
        "status": row["status"],
        "reason": row["reason"],
        "shards": shards,
    }


@task(name="sample-grasps", cache_key_fn=sample_cache_key, persist_result=True,
      task_run_name="sample-{obj[name]}")
def sample_object(obj: dict, warehouse: str, config: RunConfig) -> dict:
    """Block antipodal sampling for one object; writes ``grasps`` and ``grasp_stats``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj["object_id"]
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    gripper = load_gripper(config.sampling.gripper)
    rng = object_rng(config.seed, obj["source_sha256"], RNG_STREAM_SAMPLING)
    grasps = sampling.sample_grasps(mesh, config.sampling, gripper, rng, mesh_key=object_id)
    n = len(grasps)
    rows = {
        "object_id": [object_id] * n,
        "grasp_id": np.arange(n, dtype=np.int32),
        "pose": list(grasps.poses.reshape(n, 16)),
        "contact1": list(grasps.contact1),
        "contact2": list(grasps.contact2),
        "normal1": list(grasps.normal1),
        "normal2": list(grasps.normal2),
        "width_m": grasps.width_m,
        "block_id": grasps.block_id,
        "approach_index": grasps.approach_index,
        "cone_tan": np.full(n, config.sampling.cone_tan),
    }
    stats = {k: [grasps.stats[k]] for k in (
        "target", "n_grasps", "shortfall", "n_points", "n_antipodal", "n_collision_free",
        "n_fcl_queries", "rounds", "reason")}
    fingerprint = sample_base_key({"obj": obj, "warehouse": warehouse, "config": config})
    shards = [
        str(wh.write("grasps", object_id, rows, fingerprint)),
        str(wh.write("grasp_stats", object_id, {"object_id": [object_id], **stats}, fingerprint)),
    ]
    return {**obj, "n_grasps": n, "grasp_reason": grasps.stats["reason"], "shards": shards}


@task(name="label-pairs", cache_key_fn=label_cache_key, persist_result=True,
      task_run_name="label-{obj[name]}")
def label_object(obj: dict, warehouse: str, config: RunConfig) -> dict:
    """Pair the object's grasps, compute the dexterity measures, prune; writes ``pairs``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj["object_id"]
    grasps = wh.read("grasps", object_id)
    grasp_set = pairing.GraspSet(
        poses=_fixed(grasps, "pose", 16).reshape(-1, 4, 4),
        contact1=_fixed(grasps, "contact1", 3),
        contact2=_fixed(grasps, "contact2", 3),
        normal1=_fixed(grasps, "normal1", 3),
        normal2=_fixed(grasps, "normal2", 3),
    )
    rng = object_rng(config.seed, obj["source_sha256"], RNG_STREAM_PAIRS)
    pairs = pairing.label_pairs(
        grasp_set, config.pairs, load_gripper(config.sampling.gripper),
        config.sampling.approach_distance_m, rng,
    )
    m = len(pairs.grasp_a)
    rows = {
        "object_id": [object_id] * m,
        "pair_id": np.arange(m, dtype=np.int32),
        "grasp_a": pairs.grasp_a.astype(np.int32),
        "grasp_b": pairs.grasp_b.astype(np.int32),
        "omega": pairs.omega,
        "msv": pairs.msv,
        "lambda_min": pairs.lambda_min,
        "cos_theta_g": pairs.cos_theta_g,
        "tercile": pairs.tercile.astype(np.int8),
    }
    stats = dict(pairs.stats)
    stat_rows = {"object_id": [object_id], "n_grasps": [len(grasp_set.poses)]}
    for name in ("n_candidates", "n_too_close", "n_omega_fail", "n_lambda_fail",
                 "n_force_closure", "n_gripper_collisions_replaced", "n_kept"):
        stat_rows[name] = [stats.get(name, 0)]
    stat_rows["reason"] = [stats.get("reason")]
    fingerprint = label_base_key({"obj": obj, "warehouse": warehouse, "config": config})
    shards = [
        str(wh.write("pairs", object_id, rows, fingerprint)),
        str(wh.write("pair_stats", object_id, stat_rows, fingerprint)),
    ]
    return {**obj, "n_pairs": m, "pair_reason": stats.get("reason"), "shards": shards}


def _fixed(table, column: str, width: int) -> np.ndarray:
    """A fixed_size_list column as an (n, width) float64 array (zero-copy where possible)."""
    values = table.column(column).combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=np.float64).reshape(-1, width)

"""Thin Prefect tasks: read inputs by hash/path → call one kernel → write shards atomically.

One task per (stage, object), never per grasp or pair (a task run costs ~7 ms of Prefect
overhead). Cache keys (``flows.keys``, docs/spec.md §9): input content hashes + the hash of the
config sections the stage depends on + the KERNEL_VERSION of the code it calls (Prefect's
TASK_SOURCE would hash only the task's body, not the kernels). Tasks take paths and hashes,
never meshes or arrays.
"""

from __future__ import annotations

from pathlib import Path

from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.grasps import pairing, sampling
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.objects import ingest
from da2_tasks.rng import RngStream, object_rng
from da2_tasks.store.refs import LabelResult, ObjectRef, SampleResult
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from schemas.records import GraspSet, GraspStats, PairStats

SAMPLE_TABLES = ("grasps", "grasp_stats")  # the shards (key: object_id) a sample task writes
LABEL_TABLES = ("pairs", "pair_stats")  # ... and a label task


@task(
    name="sample-grasps",
    cache_key_fn=keys.sample_cache_key,
    persist_result=True,
    task_run_name="sample-{obj.name}",
)
def sample_object(obj: ObjectRef, warehouse: str, config: RunConfig) -> SampleResult:
    """Block antipodal sampling for one object (for each of the run's grippers); writes
    ``grasps`` and ``grasp_stats``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj.object_id
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    grippers = [load_gripper(spec) for spec in config.sampling.grippers]
    streams = (RngStream.SAMPLING, RngStream.SAMPLING_B)[: len(grippers)]
    rngs = [object_rng(config.seed, obj.source_sha256, stream) for stream in streams]
    grasps = sampling.sample_run_grasps(mesh, config.sampling, grippers, rngs, mesh_key=object_id)
    n = len(grasps)
    stats = GraspStats.from_counts(grasps.stats)
    fingerprint = keys.sample_key(obj, config)
    shards = (
        wh.artefact(wh.write("grasps", object_id, grasps.to_table(object_id), fingerprint)),
        wh.artefact(wh.write("grasp_stats", object_id, stats.to_table(object_id), fingerprint)),
    )
    return SampleResult(obj, n, grasps.stats["reason"], shards)


@task(
    name="label-pairs",
    cache_key_fn=keys.label_cache_key,
    persist_result=True,
    task_run_name="label-{obj.obj.name}",
)
def label_object(obj: SampleResult, warehouse: str, config: RunConfig) -> LabelResult:
    """Pair the object's grasps, compute the dexterity measures, prune; writes ``pairs``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj.obj.object_id
    grasp_set = GraspSet.from_table(wh.read("grasps", object_id))
    rng = object_rng(config.seed, obj.obj.source_sha256, RngStream.PAIRS)
    grippers = [load_gripper(spec) for spec in config.sampling.grippers]
    pairs = pairing.label_pairs(
        grasp_set,
        config.pairs,
        grippers[0],
        config.sampling.approach_distance_m,
        rng,
        gripper_b=grippers[1] if len(grippers) > 1 else None,
    )
    m = len(pairs)
    stats = PairStats.from_counts(len(grasp_set), pairs.stats)
    fingerprint = keys.label_key(obj.obj, config)
    shards = (
        wh.artefact(wh.write("pairs", object_id, pairs.to_table(object_id), fingerprint)),
        wh.artefact(wh.write("pair_stats", object_id, stats.to_table(object_id), fingerprint)),
    )
    return LabelResult(obj.obj, obj.n_grasps, m, obj.reason, stats.reason, shards)

"""Thin Prefect tasks: read inputs by hash/path → call one kernel → write shards atomically.

One task per (stage, object), never per grasp or pair (a task run costs ~7 ms of Prefect
overhead). Cache keys follow SPEC §9: input content hashes + the hash of the config sections
the stage depends on + the KERNEL_VERSION of the code it calls (Prefect's TASK_SOURCE would hash
only the task's body, not the kernels) + the warehouse. Tasks take paths and hashes, never
meshes or arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.grasps import pairing, sampling
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.objects import ingest
from da2_tasks.rng import RngStream, object_rng
from da2_tasks.store.refs import LabelResult, ObjectRef, SampleResult
from da2_tasks.store.warehouse import Warehouse, fixed_width
from da2_tasks.versions import stage_versions
from flows.keys import gripper_hash, hash_key

SAMPLE_TABLES = ("grasps", "grasp_stats")  # the shards (key: object_id) a sample task writes
LABEL_TABLES = ("pairs", "pair_stats")  # ... and a label task


def sample_base_key(obj: ObjectRef, config: RunConfig) -> str:
    return hash_key(
        "sample",
        *stage_versions("sample"),
        obj.object_id,
        config.stage_hash("sampling"),
        gripper_hash(config.sampling.gripper),
    )


def label_base_key(obj: ObjectRef, config: RunConfig) -> str:
    return hash_key(
        "label",
        *stage_versions("label"),
        obj.object_id,
        config.stage_hash("sampling", "pairs"),
        gripper_hash(config.sampling.gripper),
    )


def sample_cache_key(context, parameters) -> str:
    return sample_base_key(parameters["obj"], parameters["config"])


def label_cache_key(context, parameters) -> str:
    return label_base_key(parameters["obj"].obj, parameters["config"])


@task(
    name="sample-grasps",
    cache_key_fn=sample_cache_key,
    persist_result=True,
    task_run_name="sample-{obj.name}",
)
def sample_object(obj: ObjectRef, warehouse: str, config: RunConfig) -> SampleResult:
    """Block antipodal sampling for one object; writes ``grasps`` and ``grasp_stats``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj.object_id
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    gripper = load_gripper(config.sampling.gripper)
    rng = object_rng(config.seed, obj.source_sha256, RngStream.SAMPLING)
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
    stats = {
        k: [grasps.stats[k]]
        for k in (
            "target",
            "n_grasps",
            "shortfall",
            "n_points",
            "n_antipodal",
            "n_collision_free",
            "n_fcl_queries",
            "rounds",
            "reason",
        )
    }
    fingerprint = sample_base_key(obj, config)
    shards = (
        wh.artefact(wh.write("grasps", object_id, rows, fingerprint)),
        wh.artefact(
            wh.write("grasp_stats", object_id, {"object_id": [object_id], **stats}, fingerprint)
        ),
    )
    return SampleResult(obj, n, grasps.stats["reason"], shards)


@task(
    name="label-pairs",
    cache_key_fn=label_cache_key,
    persist_result=True,
    task_run_name="label-{obj.obj.name}",
)
def label_object(obj: SampleResult, warehouse: str, config: RunConfig) -> LabelResult:
    """Pair the object's grasps, compute the dexterity measures, prune; writes ``pairs``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj.obj.object_id
    grasps = wh.read("grasps", object_id)
    grasp_set = pairing.GraspSet(
        poses=fixed_width(grasps, "pose", 16).reshape(-1, 4, 4),
        contact1=fixed_width(grasps, "contact1", 3),
        contact2=fixed_width(grasps, "contact2", 3),
        normal1=fixed_width(grasps, "normal1", 3),
        normal2=fixed_width(grasps, "normal2", 3),
    )
    rng = object_rng(config.seed, obj.obj.source_sha256, RngStream.PAIRS)
    pairs = pairing.label_pairs(
        grasp_set,
        config.pairs,
        load_gripper(config.sampling.gripper),
        config.sampling.approach_distance_m,
        rng,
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
    for name in (
        "n_candidates",
        "n_too_close",
        "n_omega_fail",
        "n_lambda_fail",
        "n_force_closure",
        "n_gripper_collisions_replaced",
        "n_kept",
    ):
        stat_rows[name] = [stats.get(name, 0)]
    stat_rows["reason"] = [stats.get("reason")]
    fingerprint = label_base_key(obj.obj, config)
    shards = (
        wh.artefact(wh.write("pairs", object_id, rows, fingerprint)),
        wh.artefact(wh.write("pair_stats", object_id, stat_rows, fingerprint)),
    )
    return LabelResult(obj.obj, obj.n_grasps, m, obj.reason, stats.get("reason"), shards)

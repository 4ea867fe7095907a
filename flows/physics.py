"""The payload stage: one cached task per object → its ``pair_physics`` shard.

The task reads the object's ``grasps`` and ``pairs`` shards and its ``objects`` row (whether
the mesh is watertight says where the centre of mass is), solves the minimum-peak-force problem
of every pair (``da2_tasks.physics.payload``) and writes one shard. Its cache key holds the
pairs shard's fingerprint (the label task's key: it changes whenever the pairs do), the
sampling, pairs and physics config sections, arm B's gripper file with mixed pairs (each
contact is bounded by its own gripper's force limit: ``run_physics_limits``) and the kernels'
versions, so changing μ or the payload re-runs this stage only.

``submit_payload`` is the hook the dataset flow calls per labelled object; ``physics_flow`` /
``run_physics`` run the stage alone over a built warehouse (``da2 physics``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from prefect import flow, get_run_logger, task

from da2_tasks.config import PhysicsConfig, RunConfig
from da2_tasks.physics import payload
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from flows.stage import Run, run_in_warehouse, start_run
from schemas.records import GraspSet, PairLifts, PairPhysics, PairSet

OBJECT_FIELDS = ("object_id", "source_sha256", "name")


def run_grippers(config: RunConfig) -> list:
    """The run's grippers, arm A's first (``sampling.grippers``: one, or two for mixed pairs;
    each a library name or a file's path)."""
    from da2_tasks.grasps.gripper import load_gripper

    return [load_gripper(spec) for spec in config.sampling.grippers]


def run_physics_limits(config: RunConfig) -> tuple[PhysicsConfig, np.ndarray | None]:
    """The payload's config bounded by the run's jaws (``payload.gripper_limited``: with mixed
    pairs, the stronger one's) and, with mixed pairs, each contact's own limit
    (``payload.contact_limits``: grasp_a's contacts arm A's gripper's, grasp_b's arm B's); None
    with one gripper, whose payload is the scalar problem's."""
    limits = [g.force_limit_n for g in run_grippers(config)]
    physics = payload.gripper_limited(config.physics, *limits)
    if len(limits) == 1:
        return physics, None
    return physics, payload.contact_limits(config.physics, *limits)


def object_ref(obj: Any) -> dict:
    """``{object_id, source_sha256, name}`` of a label result: a mapping or an object with
    those attributes (a typed ``ObjectRef``)."""
    if isinstance(obj, Mapping):
        get = obj.get
    else:

        def get(key, default=None):
            return getattr(obj, key, default)

    object_id = get("object_id")
    if object_id is None:
        raise ValueError(f"payload stage: {obj!r} names no object_id")
    return {
        "object_id": str(object_id),
        "source_sha256": str(get("source_sha256", "") or ""),
        "name": str(get("name", None) or object_id),
    }


def payload_rows(wh: Warehouse, object_id: str, config: RunConfig) -> PairPhysics:
    """The ``pair_physics`` rows of one object (pure function of its shards and the config)."""
    grasps = GraspSet.from_table(wh.read("grasps", object_id))
    pairs = PairSet.from_table(wh.read("pairs", object_id))
    objects = wh.read("objects", object_id)
    watertight = bool(objects.column("watertight")[0].as_py()) if len(objects) else False
    points, normals = grasps.contacts_of(pairs.grasp_a, pairs.grasp_b)  # ids, not rows
    physics, contact_limits = run_physics_limits(config)
    result = payload.solve_payload(points, normals, physics, contact_limits)
    assert pairs.pair_id is not None
    return PairPhysics(
        pair_id=pairs.pair_id,
        feasible=result.feasible,
        peak_force_per_kg=np.where(result.feasible, result.peak_force_per_kg, np.nan),
        max_payload_kg=result.max_payload_kg,
        payload_ok=result.payload_ok(physics.payload_kg),
        forces=result.forces.reshape(-1, 12),
        status=[str(s) for s in result.status],
        iterations=result.iterations,
        com_source="volume" if watertight else "area",
        mu=physics.mu,
        f_max=physics.f_max_n,
        payload_kg=physics.payload_kg,
        torsion_m=physics.torsion_m,
        tilt_deg=physics.tilt_deg,
    )


@task(
    name="payload",
    cache_key_fn=keys.payload_cache_key,
    persist_result=True,
    task_run_name="payload-{obj[name]}",
)
def payload_object(obj: dict, warehouse: str, config: RunConfig) -> dict:
    """Force-optimised payload of every pair of one object; writes ``pair_physics``."""
    wh = Warehouse(Path(warehouse))
    object_id = obj["object_id"]
    rows = payload_rows(wh, object_id, config)
    fingerprint = keys.payload_key(object_id, warehouse, config)
    shard = wh.write(PAYLOAD_TABLE, object_id, rows.to_table(object_id), fingerprint)
    return {
        **obj,
        "n_pairs": len(rows),
        "n_feasible": int(np.sum(rows.feasible)),
        "n_payload_ok": int(np.sum(rows.payload_ok)),
        "shards": [wh.relative(shard)],
    }


PAYLOAD_TABLE = "pair_physics"  # the shard (key: object_id) a payload task writes


def submit_payload(run: Run, obj: Any, config: RunConfig):
    """Submit the payload task of one object (``object_ref`` of it), fresh (``Run.fresh``):
    the dataset flow's and the stage flows' one way in. Returns the future."""
    ref = object_ref(obj)
    object_id = ref["object_id"]
    key = keys.payload_key(object_id, run.wh.root, config)
    return run.submit(payload_object, key, [(PAYLOAD_TABLE, object_id)], [], ref, config=config)


def warehouse_objects(wh: Warehouse) -> list[dict]:
    """The 'ok' objects that have a pairs shard, as ``object_ref`` mappings."""
    with wh.connect() as con:
        rows = con.sql(
            "select object_id, source_sha256, source_name from objects "
            "where status = 'ok' and object_id in (select distinct object_id from pairs) "
            "order by object_id"
        ).fetchall()
    present = [r for r in rows if wh.shard_path("pairs", r[0]).exists()]
    return [{"object_id": r[0], "source_sha256": r[1], "name": r[2] or r[0]} for r in present]


@flow(name="physics")
def physics_flow(warehouse: str, config: dict, repair: bool = False) -> dict:
    """The payload stage over every object of a built warehouse (``repair``: every recorded
    file hashed first, ``flows.stage.Run.check_files``)."""
    from da2_tasks.config import load_config_dict

    run_config = load_config_dict(config)
    run = start_run(warehouse, "physics", get_run_logger(), repair)
    objects = warehouse_objects(run.wh)
    run.summary.n_objects = len(objects)
    futures = {submit_payload(run, o, run_config): o for o in objects}
    done = []
    for count, obj, out in run.finished(futures, _payload_name):
        run.progress(
            f"  [{count}] {obj['name']:<24} {out['n_pairs']:>5} pairs  "
            f"{out['n_payload_ok']:>5} hold {run_config.physics.payload_kg:g} kg",
            "payload",
        )
        done.append(obj["object_id"])
    run.count(
        "pair_physics",
        done,
        n_pairs="count(*)",
        n_feasible="count(*) filter (where feasible)",
        n_payload_ok="count(*) filter (where payload_ok)",
    )
    # manifest, compaction and da2.duckdb: the command's end (flows/finish.py finish_stage)
    return run.summary.as_dict()


def _payload_name(obj: dict) -> str:
    return f"payload {obj['name']} ({obj['object_id']})"


def run_physics(warehouse: Path, config: RunConfig, task_runner=None, repair: bool = False) -> dict:
    """``physics_flow`` over a warehouse (``flows.stage.run_in_warehouse``)."""
    return run_in_warehouse(
        physics_flow, warehouse, task_runner, config=config.to_dict(), repair=repair
    )


# ---------------------------------------------------------------------------------------------
# Simulated lifts (opt-in: da2 lift)
# ---------------------------------------------------------------------------------------------


def lift_rows(wh: Warehouse, obj: dict, config: RunConfig) -> PairLifts:
    """The ``pair_lifts`` rows of one object: a stratified, seeded sample of its pairs.

    config : the lift's own (its [physics] payload_kg is the simulated mass)
    """
    from da2_tasks.objects import ingest
    from da2_tasks.physics import lift
    from da2_tasks.rng import RngStream, object_rng

    object_id = obj["object_id"]
    grasps = GraspSet.from_table(wh.read("grasps", object_id))
    pairs = PairSet.from_table(wh.read("pairs", object_id))
    physics = PairPhysics.from_table(wh.read(PAYLOAD_TABLE, object_id))
    assert pairs.pair_id is not None
    # each pair's max_payload_kg (0 for a pair the payload stage has no row of)
    order = np.argsort(physics.pair_id, kind="stable")
    known = physics.pair_id[order]
    where = np.minimum(np.searchsorted(known, pairs.pair_id), max(len(known) - 1, 0))
    found = known[where] == pairs.pair_id if len(known) else np.zeros(len(pairs), bool)
    max_payload = np.where(found, physics.max_payload_kg[order][where] if len(known) else 0, 0.0)
    rng = object_rng(config.seed, obj["source_sha256"] or object_id, RngStream.LIFTS)
    chosen = lift.sample_pairs(
        pairs.tercile, max_payload, config.physics.lift_pairs_per_object, rng
    )
    grasp_a, grasp_b = pairs.grasp_a[chosen], pairs.grasp_b[chosen]
    contacts, _ = grasps.contacts_of(grasp_a, grasp_b)  # ids, not rows
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    grippers = run_grippers(config)  # arm 0 (grasp_a) and arm 1 (grasp_b) carry their own
    p, _ = run_physics_limits(config)  # each arm's jaws: min(p.grip_force_n, their own limit)
    result = lift.simulate_pairs(mesh, contacts, grasps.pair_poses(grasp_a, grasp_b), p, *grippers)
    return PairLifts(
        pair_id=pairs.pair_id[chosen].astype(np.int32),
        success=result.success,
        rise_m=result.rise_m,
        slip_m=result.slip_m,
        slip_deg=result.slip_deg,
        pads_touching=result.pads_touching.astype(np.int8),
        payload_kg=p.payload_kg,
        grip_force_n=p.grip_force_n,
        mu=p.mu,
    )


@task(
    name="lift",
    cache_key_fn=keys.lift_cache_key,
    persist_result=True,
    task_run_name="lift-{obj[name]}",
)
def lift_object(obj: dict, warehouse: str, config: RunConfig) -> dict:
    """Simulated lifts of a stratified sample of one object's pairs; writes ``pair_lifts``."""
    wh = Warehouse(Path(warehouse))
    rows = lift_rows(wh, obj, config)
    fingerprint = keys.lift_key(obj, warehouse, config)
    shard = wh.write("pair_lifts", obj["object_id"], rows.to_table(obj["object_id"]), fingerprint)
    return {
        **obj,
        "n_lifts": len(rows),
        "n_success": int(np.sum(rows.success)),
        "shards": [wh.relative(shard)],
    }


@flow(name="lift")
def lift_flow(
    warehouse: str, config: dict, payload_kg: float | None = None, repair: bool = False
) -> dict:
    """The payload stage (cached) then the simulated lifts, per object.

    payload_kg : the simulated mass [kg] (None: ``[physics] payload_kg``). The lifts' own: it
        goes into the lifts' key and ``pair_lifts.payload_kg``, never into the payload stage,
        which runs with ``config`` as ``da2 physics`` would (``pair_physics`` stays as it is).
    repair : every recorded file hashed first (``flows.stage.Run.check_files``)
    """
    from da2_tasks.config import load_config_dict

    run_config = load_config_dict(config)
    lifting = run_config
    if payload_kg is not None:
        physics = dataclasses.replace(run_config.physics, payload_kg=float(payload_kg))
        lifting = dataclasses.replace(run_config, physics=physics)
    run = start_run(warehouse, "lift", get_run_logger(), repair)
    objects = warehouse_objects(run.wh)
    run.summary.n_objects = len(objects)
    payloads = {submit_payload(run, o, run_config): o for o in objects}
    lifts = {}
    for _, obj, _ in run.finished(payloads, _payload_name):
        key = keys.lift_key(obj, warehouse, lifting)
        shards = [("pair_lifts", obj["object_id"])]
        lifts[run.submit(lift_object, key, shards, [], obj, config=lifting)] = obj
    done = []
    for count, obj, out in run.finished(lifts, lambda o: f"lift {o['name']} ({o['object_id']})"):
        run.progress(
            f"  [{count}] {obj['name']:<24} {out['n_lifts']:>3} lifts  "
            f"{out['n_success']:>3} held {lifting.physics.payload_kg:g} kg",
            "lift",
        )
        done.append(obj["object_id"])
    run.count("pair_lifts", done, n_lifts="count(*)", n_success="count(*) filter (where success)")
    # manifest, compaction and da2.duckdb: the command's end (flows/finish.py finish_stage)
    return run.summary.as_dict()


def run_lifts(
    warehouse: Path,
    config: RunConfig,
    task_runner=None,
    payload_kg: float | None = None,
    repair: bool = False,
) -> dict:
    """``lift_flow`` over a warehouse (``flows.stage.run_in_warehouse``); ``payload_kg``: the
    simulated mass (None: the config's)."""
    return run_in_warehouse(
        lift_flow,
        warehouse,
        task_runner,
        config=config.to_dict(),
        payload_kg=payload_kg,
        repair=repair,
    )

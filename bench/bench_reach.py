"""Benchmark of the reach stage: one scene's dual-arm reachability, and arm–arm checks/s.

Run: ``.venv/bin/python bench/bench_reach.py [--grasps 1000] [--pairs 2001] [--warehouse DIR]``.

Scenes: the embedded set, one object per category, normalised as ingestion does, standing at
the table centre with a random yaw, ``--grasps`` surface grasps (approach into the surface) and
``--pairs`` random pairs each, the cloud sampled from the placed mesh (30,000 points); or, with
``--warehouse``, the real scenes of a built warehouse. A scene is
``da2_tasks.reach.kernel.scene_reach``: IK of every grasp for both arms at grasp and pre-grasp,
the single-arm checks, then every (assignment, left solution, right solution) arm–arm check
of every pair.

Baseline, measured in the same run on the same solutions: a per-pair Python loop that, for
each pair, gathers its combinations and calls the same exact capsule distance on them (no box
or sphere pre-tests, no batching across pairs). Both give the same labels (checked). Prints
Markdown.
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform
import sys
import time
from pathlib import Path

import numpy as np

from da2_tasks.config import IngestConfig, ReachConfig, SceneConfig
from da2_tasks.grasps.gripper import tcp_poses
from da2_tasks.reach import kernel
from da2_tasks.reach.arms import load_setup


def synthetic_scenes(rng: np.random.Generator, n_grasps: int, n_pairs: int):
    """[(name, T_world_object, grasp poses, grasp_a, grasp_b, cloud)] of the embedded set."""
    import trimesh

    from da2_tasks.objects import ingest, procedural
    from da2_tasks.scenes import placement

    scenes = []
    for builtin in procedural.builtin_objects(1, 0):
        mesh = ingest.normalise(builtin.mesh, (0.0, 0.0, 1.0), IngestConfig(), rng).mesh
        points, faces = trimesh.sample.sample_surface(
            mesh, n_grasps, seed=int(rng.integers(1 << 31))
        )
        normals = mesh.face_normals[faces]
        helper = np.where(np.abs(normals[:, 2:]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
        closing = np.cross(normals, helper)
        closing /= np.linalg.norm(closing, axis=1, keepdims=True)
        centre = points - 0.01 * normals
        poses = tcp_poses(centre + 0.02 * closing, centre - 0.02 * closing, -normals)
        a, b = np.triu_indices(n_grasps, k=1)
        pick = rng.choice(len(a), size=min(n_pairs, len(a)), replace=False)
        rotation = placement.standing_rotation(mesh)
        pose = placement.place_object(mesh.vertices, rotation, float(rng.uniform(0, 2 * np.pi)))
        cloud, _ = trimesh.sample.sample_surface(mesh, 30000, seed=1)
        cloud = cloud @ pose[:3, :3].T + pose[:3, 3]
        scenes.append((builtin.name, pose, poses, a[pick], b[pick], cloud))
    return scenes


def warehouse_scenes(root: Path):
    from da2_tasks.store.warehouse import Warehouse
    from schemas.records import GraspSet

    wh = Warehouse(root)
    scenes = []
    query = (
        "select scene_id, object_id, T_world_object, points_path from scenes where status = 'ok'"
    )
    for scene_id, object_id, world_object, points_path in wh.connect().execute(query).fetchall():
        pairs = wh.read("pairs", object_id)
        poses = GraspSet.from_table(wh.read("grasps", object_id)).poses_by_id()
        with np.load(wh.root / points_path) as data:
            cloud = data["points"]
        scenes.append(
            (
                scene_id,
                np.array(world_object).reshape(4, 4),
                poses,
                pairs.column("grasp_a").to_numpy(),
                pairs.column("grasp_b").to_numpy(),
                cloud,
            )
        )
    return scenes


def per_pair_loop(left, right, rows_a, rows_b, radius, config) -> np.ndarray:
    """The baseline: one pair at a time, every combination through the exact distance."""
    reachable = np.zeros(len(rows_a), dtype=bool)
    for p in range(len(rows_a)):
        for gl, gr in ((rows_a[p], rows_b[p]), (rows_b[p], rows_a[p])):
            sl, sr = np.nonzero(left.valid[gl][:, None] & right.valid[gr][None, :])
            if not len(sl):
                continue
            clearance = kernel.arm_arm_clearance(
                left.p0[gl, sl], left.p1[gl, sl], right.p0[gr, sr], right.p1[gr, sr], radius
            )
            if (clearance > config.arm_margin_m).any():
                reachable[p] = True
                break
    return reachable


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=1000, help="grasps per synthetic object")
    parser.add_argument("--pairs", type=int, default=2001, help="pairs per synthetic object")
    parser.add_argument("--warehouse", type=Path, default=None, help="use a warehouse's scenes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = ReachConfig()
    setup = load_setup(config.setup)
    table = SceneConfig().table_size_m
    rng = np.random.default_rng(args.seed)
    if args.warehouse is not None:
        scenes, source = warehouse_scenes(args.warehouse), f"warehouse {args.warehouse}"
    else:
        scenes = synthetic_scenes(rng, args.grasps, args.pairs)
        source = f"embedded set, {args.grasps} grasps and {args.pairs} pairs per object"
    if not scenes:
        sys.exit("bench_reach: no scenes")

    def run(scene):
        _, pose, poses, a, b, cloud = scene
        return kernel.scene_reach(setup, pose, poses, a, b, cloud, table, config)

    run(scenes[0])  # warm-up (imports, first IK calls)
    rows = []
    for scene in scenes:
        start, cpu_start = time.perf_counter(), time.process_time()
        result = run(scene)
        total, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        _, inverse = np.unique(np.concatenate([scene[3], scene[4]]), return_inverse=True)
        rows_a, rows_b = inverse[: len(scene[3])], inverse[len(scene[3]) :]
        start = time.perf_counter()
        pairs = kernel.evaluate_pairs(
            result.left, result.right, rows_a, rows_b, setup.model.capsule_radius, config
        )
        vectorised = time.perf_counter() - start
        start = time.perf_counter()
        loop = per_pair_loop(
            result.left, result.right, rows_a, rows_b, setup.model.capsule_radius, config
        )
        looped = time.perf_counter() - start
        if not np.array_equal(loop, pairs.reachable):
            sys.exit(f"bench_reach: {scene[0]}: the loop and the vectorised labels differ")
        rows.append(
            (
                scene[0],
                len(result.grasp_ids),
                len(rows_a),
                total,
                cpu,
                int(pairs.n_checks.sum()),
                pairs.n_exact,
                vectorised,
                looped,
                float(pairs.reachable.mean()),
            )
        )

    # raw exact arm–arm checks/s on random valid configurations of the last scene
    left, right = result.left, result.right
    li, ls = np.nonzero(left.valid)
    ri, rs = np.nonzero(right.valid)
    n = 20000
    pick_l = rng.integers(len(li), size=n)
    pick_r = rng.integers(len(ri), size=n)
    start = time.perf_counter()
    kernel.arm_arm_clearance(
        left.p0[li[pick_l], ls[pick_l]],
        left.p1[li[pick_l], ls[pick_l]],
        right.p0[ri[pick_r], rs[pick_r]],
        right.p1[ri[pick_r], rs[pick_r]],
        setup.model.capsule_radius,
    )
    exact_rate = n / (time.perf_counter() - start)
    start = time.perf_counter()
    kernel.arm_arm_clearance(
        left.p0[li[pick_l], ls[pick_l]],
        left.p1[li[pick_l], ls[pick_l]],
        right.p0[ri[pick_r], rs[pick_r]],
        right.p1[ri[pick_r], rs[pick_r]],
        setup.model.capsule_radius,
        exact_below=config.arm_margin_m,
    )
    pruned_rate = n / (time.perf_counter() - start)

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    print(f"## Reach ({dt.date.today()}, {cpu}; {source}; setup {setup.name})\n")
    print(
        "| scene | grasps | pairs | scene s | scene CPU s | checks | exact | checks/s (vectorised) "
        "| checks/s (per-pair loop) | speed-up | reachable |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, g, m, total, cpu, checks, exact, vec, loop, share in rows:
        print(
            f"| {name} | {g} | {m} | {total:.2f} | {cpu:.2f} | {checks:,} | {exact:,} | "
            f"{checks / max(vec, 1e-9):,.0f} | {checks / max(loop, 1e-9):,.0f} | "
            f"{loop / max(vec, 1e-9):.1f}× | {share:.1%} |"
        )
    totals = np.array([r[3] for r in rows])
    cpus = np.array([r[4] for r in rows])
    checks = sum(r[5] for r in rows)
    vec = sum(r[7] for r in rows)
    loop = sum(r[8] for r in rows)
    print(
        f"\nscene: median {np.median(totals):.2f} s, max {totals.max():.2f} s wall, median "
        f"{np.median(cpus):.2f} s, max {cpus.max():.2f} s CPU (target ≤ 2 s); "
        f"arm–arm checks: {checks / vec:,.0f}/s vectorised vs {checks / loop:,.0f}/s per-pair "
        f"loop ({loop / vec:.1f}×; target ≥ 20,000/s); random valid configuration pairs without "
        f"the box pre-test: {exact_rate:,.0f}/s all {setup.model.n_capsules}² capsule pairs "
        f"exact, {pruned_rate:,.0f}/s with the sphere pre-test"
    )


if __name__ == "__main__":
    main()

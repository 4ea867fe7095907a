"""Benchmark of best-pair selection on a raw 300k-point camera cloud (docs/spec.md §8), stage by
stage.

Run: ``.venv/bin/python bench/bench_select.py [--points 300000] [--repeats 3]``.

The cloud: an embedded object (the first chair) standing on the table, camera 1 of its first
scene, rendered with the table at 2048×1152 (Kinect intrinsics × 1.6: ~320 k valid pixels),
subsampled to ``--points``. Selection (``learning.select.select_pairs``, method analytic) is
timed stage by stage (wall and process CPU seconds; the CPU time is what a quiet 2-core
machine would take at most, since the kernels use ≤ 2 threads here). Baselines in the same run,
on the same cloud:

- **normals loop**: a per-point KD-tree query + 3×3 eigen-decomposition in Python, for every
  object voxel (what the lazy, vectorised normals replace), timed on 2,000 voxels and scaled;
- **pairs brute force**: the gripper–gripper check one pair at a time in Python (the vectorised
  check with its sphere pre-filter replaces it), timed on 2,000 pairs and scaled.

Prints Markdown (for bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from da2_tasks.config import IngestConfig, SceneConfig, SelectConfig
from da2_tasks.grasps.collision import grippers_collide
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import cloud as cloud_ops
from da2_tasks.learning.closed_loop import camera_cloud
from da2_tasks.learning.select import select_pairs
from da2_tasks.objects import ingest, procedural
from da2_tasks.scenes import placement, render
from da2_tasks.scenes.cameras import Intrinsics

MSV_MAX = 0.048  # σ_m normaliser [m] (the tiny preset's); only rescales the analytic scores


def make_cloud(n_points: int, rng: np.random.Generator) -> np.ndarray:
    builtin = next(iter(procedural.builtin_objects(1, 0)))
    mesh = ingest.normalise(builtin.mesh, (0.0, 0.0, 1.0), IngestConfig(), rng).mesh
    config = SceneConfig()
    plan = placement.plan_scene(
        np.asarray(mesh.vertices), placement.standing_rotation(mesh), config, rng
    )
    dense = Intrinsics(631.55 * 1.6, 631.21 * 1.6, 638.44 * 1.6, 366.50 * 1.6, 2048, 1152)
    points = camera_cloud(
        render.get_renderer(), mesh, builtin.name, plan.pose_world_object,
        plan.cameras.poses[0], dense, config, rng,
    )  # fmt: skip
    if len(points) >= n_points:
        return points[np.sort(rng.choice(len(points), n_points, replace=False))]
    return points


def timed(fn, *args):
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn(*args)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def normals_loop(points: np.ndarray, k: int, viewpoint: np.ndarray, count: int) -> float:
    """Seconds per point of the per-point loop (KD-tree query + eigh per point)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    start = time.perf_counter()
    for i in range(count):  # the baseline: one point at a time
        _, nb = tree.query(points[i], k=k)
        local = points[nb] - points[nb].mean(axis=0)
        _, vectors = np.linalg.eigh(local.T @ local)
        normal = vectors[:, 0]
        if normal @ (viewpoint - points[i]) < 0:
            normal = -normal
    return (time.perf_counter() - start) / count


def pairs_loop(poses, index_a, index_b, gripper, approach, count: int) -> float:
    """Seconds per pair of the one-pair-at-a-time gripper–gripper check."""
    start = time.perf_counter()
    for i in range(count):  # the baseline: one pair at a time
        grippers_collide(gripper, poses[index_a[i : i + 1]], poses[index_b[i : i + 1]], approach)
    return (time.perf_counter() - start) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=300_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    config = SelectConfig()
    gripper = load_gripper()
    points = make_cloud(args.points, rng)
    select_pairs(points, gripper, config, MSV_MAX)  # warm-up (imports, caches)
    runs = []
    for _ in range(args.repeats):
        (candidates, _), wall, cpu = timed(select_pairs, points, gripper, config, MSV_MAX)
        runs.append((wall, cpu, dict(candidates.timings)))
    best = min(runs, key=lambda r: r[0])
    wall, cpu, timings = best
    counts = candidates.counts
    print(f"## bench_select — {dt.date.today()}, {platform.node()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print()
    print(f"Cloud: {counts['input']:,} points (camera 1, object + table); "
          f"{counts['voxels']:,} object voxels; {counts['grasps']} grasps; "
          f"{counts['pairs']:,} candidate pairs.")  # fmt: skip
    print()
    print(f"| stage | wall s (best of {args.repeats}) |")
    print("|---|---|")
    for name, seconds in timings.items():
        print(f"| {name} | {seconds:.3f} |")
    print(f"| **total** | **{wall:.3f}** (CPU {cpu:.3f} s; median wall "
          f"{np.median([r[0] for r in runs]):.3f} s) |")  # fmt: skip
    print()
    # Baselines on the same cloud.
    cloud = cloud_ops.prepare_cloud(points, config, np.random.default_rng(config.seed))
    per_point = normals_loop(cloud.points, config.normal_neighbours, cloud.camera, 2000)
    _, vec_wall, _ = timed(
        cloud_ops.pca_normals, cloud.points, config.normal_neighbours, cloud.camera, -1
    )
    grasps = cloud_ops.cloud_grasps(cloud, gripper, config, np.random.default_rng(1))
    n_lazy = int(cloud.normals._known.sum())  # normals selection actually computed
    index_a, index_b = np.triu_indices(len(grasps.poses), k=1)
    far = (
        np.linalg.norm(grasps.poses[index_a, :3, 3] - grasps.poses[index_b, :3, 3], axis=1)
        >= config.min_pair_distance_m
    )
    index_a, index_b = index_a[far], index_b[far]
    count = min(2000, len(index_a))
    per_pair = pairs_loop(
        grasps.poses, index_a, index_b, gripper, config.approach_distance_m, count
    )
    _, pair_wall, _ = timed(cloud_ops.candidate_pairs, grasps.poses, gripper, config)
    print("| baseline (same run, same cloud) | baseline s | ours s | speed-up |")
    print("|---|---|---|---|")
    loop_all = per_point * len(cloud.points)
    print(f"| normals: per-point KD-tree + eigh loop, all {len(cloud.points):,} voxels "
          f"(scaled from 2,000) | {loop_all:.2f} | {vec_wall:.3f} (all, vectorised; selection "
          f"computes only {n_lazy:,} of them, lazily) | {loop_all / vec_wall:.0f}× |")  # fmt: skip
    loop_pairs = per_pair * len(index_a)
    speed = loop_pairs / pair_wall
    print(f"| pairs: one-at-a-time gripper check, {len(index_a):,} pairs (scaled from "
          f"{count:,}) | {loop_pairs:.2f} | {pair_wall:.3f} | {speed:.0f}× |")  # fmt: skip


if __name__ == "__main__":
    main()

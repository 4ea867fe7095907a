"""Single-grasp sampling throughput against a naive per-candidate loop, in the same run.

Fast: ``sample_grasps`` (vectorised rounds, ray pre-filter, containment, FCL on the rest).
Baseline: the same contact pairs, each of the n_approach poses checked one at a time in a
Python loop with exact FCL (+ containment), as a straightforward implementation would.
Target (issue 3): ≥ 1,000 collision-free single grasps/s in one process on a ~1,000-face
object of 0.6–1.0 m.

Run: .venv/bin/python bench/bench_sampling.py
"""

from __future__ import annotations

import time

import numpy as np

from da2_tasks.config import IngestConfig, SamplingConfig
from da2_tasks.grasps.collision import MeshCollider, ray_engine
from da2_tasks.grasps.gripper import approach_directions, load_gripper, tcp_poses
from da2_tasks.grasps.sampling import antipodal_contacts, sample_grasps, surface_points
from da2_tasks.objects.ingest import normalise
from da2_tasks.objects.procedural import builtin_objects

OBJECTS = ("keyboard_00", "tripod_00", "bucket_00", "stool3_00", "chair_00")
BASELINE_PAIRS = 400  # contact pairs timed in the baseline loop (then extrapolated)


def naive_grasps_per_second(mesh, config, gripper, rng) -> float:
    """Per-candidate Python loop: each pose checked alone with FCL (+ containment)."""
    collider = MeshCollider(mesh, gripper, config.approach_distance_m)
    engine = ray_engine(mesh)
    points, faces = surface_points(mesh, 20000, rng)
    index, p2, _, _ = antipodal_contacts(
        mesh, engine, points, faces, config, gripper.max_width_m, rng
    )
    p1 = points[index][:BASELINE_PAIRS]
    p2 = p2[:BASELINE_PAIRS]
    axis = (p1 - p2) / np.linalg.norm(p1 - p2, axis=1, keepdims=True)
    approaches = approach_directions(axis, config.n_approach, rng.random(len(p1)) * 2 * np.pi)
    started = time.perf_counter()
    found = 0
    for i in range(len(p1)):
        for k in range(config.n_approach):
            pose = tcp_poses(p1[i : i + 1], p2[i : i + 1], approaches[i : i + 1, k])
            centres, _, _ = gripper.boxes_at(pose, config.approach_distance_m)
            if mesh.ray.contains_points(centres[0]).any() or collider.exact_collides(pose)[0]:
                continue
            found += 1
            break
    elapsed = time.perf_counter() - started
    return found / elapsed if found else 0.0


def main() -> str:
    gripper = load_gripper()
    config = SamplingConfig()
    objects = {o.name: o for o in builtin_objects(2)}
    rows = []
    for name in OBJECTS:
        mesh = normalise(
            objects[name].mesh, (0, 0, 1), IngestConfig(), np.random.default_rng(0)
        ).mesh
        sample_grasps(mesh, config, gripper, np.random.default_rng(1), mesh_key=name)  # warm-up
        started = time.perf_counter()
        result = sample_grasps(mesh, config, gripper, np.random.default_rng(2), mesh_key=name)
        elapsed = time.perf_counter() - started
        fast = len(result) / elapsed
        naive = naive_grasps_per_second(mesh, config, gripper, np.random.default_rng(3))
        rows.append(
            f"| {name} | {len(mesh.faces)} | {max(mesh.extents):.2f} | {len(result)} | "
            f"{elapsed:.2f} | {fast:,.0f} | {naive:,.0f} | {fast / max(naive, 1e-9):.1f}× | "
            f"{result.stats['n_fcl_queries']:,} |"
        )
    table = "\n".join(
        [
            "| object | faces | longest side [m] | grasps | seconds | grasps/s | naive loop "
            "grasps/s | speed-up | FCL queries |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    return table


if __name__ == "__main__":
    print(main())

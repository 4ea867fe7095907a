"""Benchmark of one scene: 2 views at 1280×720, the object cloud, counts for every pair.

Run: ``.venv/bin/python bench/bench_scenes.py [--scenes 12] [--pairs 2001] [--grasps 1000]``.

A scene is ``da2_tasks.scenes.build_scene`` (placement, two depth views, back-projection with
noise, the counts of all pairs' closing volumes, the table-collision test) plus serialising the
cloud (``np.savez`` to memory, as the render task writes it). Two ways:

- **reused**: one renderer per process (``render.get_renderer``), the object mesh uploaded once
  per object — what the pipeline does;
- **rebuilt**: a new offscreen renderer (GL context, pyrender scene, mesh upload) per scene and
  deleted after it — the authors' way, the baseline measured in the same run.

Objects are the embedded set, one per category, normalised as ingestion does (longest side
U[0.6, 1.0] m), with ``--grasps`` surface grasps and ``--pairs`` random pairs each (the counting
cost depends on the cloud's density and the number of grasps, not on the pairs' quality). A
stage breakdown of the reused path on the densest scene follows. Prints Markdown (for
bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import io
import os
import platform
import time

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import trimesh

from da2_tasks.config import IngestConfig, SceneConfig
from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.objects import ingest, procedural
from da2_tasks.scenes import cameras, compose, crops, placement, render


def bench_objects(rng: np.random.Generator, n_grasps: int, n_pairs: int):
    """[(name, mesh, standing rotation, grasp poses (g, 4, 4), grasp_a, grasp_b)]."""
    objects = []
    for builtin in procedural.builtin_objects(1, 0):
        name = builtin.name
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
        objects.append((name, mesh, placement.standing_rotation(mesh), poses, a[pick], b[pick]))
    return objects


def one_scene(renderer, obj, config, gripper, rng) -> compose.SceneResult:
    name, mesh, rotation, poses, grasp_a, grasp_b = obj
    result = compose.build_scene(
        renderer, mesh, name, rotation, poses, grasp_a, grasp_b, config, gripper, 0.05, rng
    )
    buffer = io.BytesIO()
    np.savez(buffer, points=result.points, view=result.view)
    return result


def timed(func) -> float:
    start = time.perf_counter()
    func()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenes", type=int, default=28, help="timed scenes per way (cycling the objects)"
    )
    parser.add_argument("--grasps", type=int, default=1000, help="grasps per object")
    parser.add_argument(
        "--pairs", type=int, default=2001, help="pairs per object (docs/spec.md §5: ≤ 2001)"
    )
    parser.add_argument("--intrinsics", default="kinect_azure", choices=sorted(cameras.INTRINSICS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    config = SceneConfig(intrinsics=args.intrinsics)
    gripper = load_gripper()
    objects = bench_objects(rng, args.grasps, args.pairs)
    intrinsics = cameras.intrinsics_preset(config.intrinsics)

    renderer = render.get_renderer()
    gl = renderer.gl_info()
    one_scene(renderer, objects[0], config, gripper, np.random.default_rng(0))  # warm-up
    order = [objects[i % len(objects)] for i in range(args.scenes)]

    reused, points, visible, plans = [], [], [], []
    for k, obj in enumerate(order):
        scene_rng = np.random.default_rng(k)
        start = time.perf_counter()
        result = one_scene(renderer, obj, config, gripper, scene_rng)
        reused.append(time.perf_counter() - start)
        points.append(len(result.points))
        visible.append(result.visible.mean())
        plans.append(result.plan)

    rebuilt = []
    for k, obj in enumerate(order):
        scene_rng = np.random.default_rng(k)
        start = time.perf_counter()
        fresh = render.DepthRenderer(intrinsics.width, intrinsics.height)
        one_scene(fresh, obj, config, gripper, scene_rng)
        fresh.close()
        rebuilt.append(time.perf_counter() - start)

    # Stage breakdown of the reused path, on the densest scene.
    densest = int(np.argmax(points))
    name, mesh, rotation, poses, grasp_a, grasp_b = order[densest]
    plan = plans[densest]
    stages = {
        "placement + cameras": timed(
            lambda: placement.plan_scene(mesh.vertices, rotation, config, np.random.default_rng(1))
        ),
        "render 2 views (SEG: depth + mask)": timed(
            lambda: renderer.render(
                name,
                mesh,
                plan.pose_world_object,
                plan.cameras.poses,
                intrinsics,
                config.znear_m,
                config.zfar_m,
            )
        ),
        "render + cloud (noise, back-projection)": timed(
            lambda: render.render_cloud(
                renderer,
                mesh,
                name,
                plan.pose_world_object,
                plan.cameras.poses,
                intrinsics,
                config,
                np.random.default_rng(2),
            )
        ),
    }
    cloud, _, _ = render.render_cloud(
        renderer,
        mesh,
        name,
        plan.pose_world_object,
        plan.cameras.poses,
        intrinsics,
        config,
        np.random.default_rng(2),
    )
    world = placement.poses_in_world(plan.pose_world_object, poses)
    used = np.unique(np.concatenate([grasp_a, grasp_b]))
    stages[f"closing-volume counts ({len(used)} grasps, {len(grasp_a)} pairs)"] = timed(
        lambda: crops.closing_volume_counts(cloud, world[used], gripper)
    )
    stages["table collisions"] = timed(
        lambda: placement.table_collisions(gripper, world[used], 0.05, config.table_size_m)
    )

    median_reused, median_rebuilt = np.median(reused), np.median(rebuilt)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}; GL: {gl} "
        f"(PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')}); {dt.date.today().isoformat()}"
    )
    print(
        f"{args.scenes} scenes per way over {len(objects)} objects (the embedded set, one per "
        f"category; {args.grasps} grasps, {args.pairs} pairs each), {intrinsics.width}×"
        f"{intrinsics.height}, 2 views; object points per scene: median "
        f"{int(np.median(points)):,}, "
        f"max {max(points):,}; {np.mean(visible):.0%} of pairs visible\n"
    )
    print("| way | s/scene (median) | s/scene (mean) | s/scene (max) | scenes/s | vs rebuilt |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| renderer reused (ours) | {median_reused:.3f} | {np.mean(reused):.3f} | "
        f"{max(reused):.3f} | {1 / np.mean(reused):.1f} | "
        f"{np.mean(rebuilt) / np.mean(reused):.2f}× |"
    )
    print(
        f"| renderer rebuilt per scene (authors') | {median_rebuilt:.3f} | {np.mean(rebuilt):.3f} "
        "| "
        f"{max(rebuilt):.3f} | {1 / np.mean(rebuilt):.1f} | 1.00× |"
    )
    print(f"\n| stage (reused renderer, densest scene: {name}, {max(points):,} points) | s |")
    print("|---|---:|")
    for stage, seconds in stages.items():
        print(f"| {stage} | {seconds:.3f} |")


if __name__ == "__main__":
    main()

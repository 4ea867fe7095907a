"""How far each estimate of the object's centre of mass from its cloud lies from the true one
(issue 20; ``select.cloud_lift_com``, docs/learning.md "Closed loop in simulation").

Run (after ``make learn-results``, on its warehouse; by hand, not by ``make bench``)::

    .venv/bin/python bench/bench_cloud_com.py --warehouse warehouse-learn [--split train]

For every scene of the split, both cameras' clouds are prepared as selection prepares them
(``select.prepare``: the canonical frame, whose origin is the mean of the object's points), and
each estimate of ``cloud.centre_of_mass`` — and the convex hull's whole centroid, for
comparison — is compared with the true centre of mass (the mesh's, through the true pose):
the error across the table (x, y) and in height (z), median and 90th percentile. Prints
Markdown.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from da2_tasks.config import load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import select
from da2_tasks.learning.cloud import CloudError, centre_of_mass
from da2_tasks.store.warehouse import Warehouse
from flows.select import judged_scene, test_scenes

ESTIMATES = ("points_mean", "hull_xy")


def errors(wh: Warehouse, scene_id: str, config, gripper) -> dict[str, np.ndarray] | None:
    """{estimate: (xy error, z error) [m]} of one scene (None: a cloud selection refuses)."""
    import trimesh

    scene = judged_scene(wh, scene_id, config, gripper)
    try:
        cloud = select.prepare(
            scene.views, config.select, np.random.default_rng(config.select.seed)
        )
    except CloudError:
        return None
    object_canonical = scene.truth.pose_object_reference @ cloud.pose_camera_canonical
    truth = np.linalg.inv(object_canonical)[:3, 3]  # the object frame's origin: its centre of mass
    points = np.asarray(cloud.points, dtype=np.float64)
    found = {name: centre_of_mass(points, name) for name in ESTIMATES}
    found["whole hull"] = trimesh.convex.convex_hull(points).center_mass
    return {
        name: np.array([np.linalg.norm((c - truth)[:2]), abs((c - truth)[2])])
        for name, c in found.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warehouse", type=Path, required=True)
    parser.add_argument("--split", default="train")
    args = parser.parse_args()
    wh = Warehouse(args.warehouse)
    config = load_config("learn")
    gripper = load_gripper(config.sampling.gripper)
    scenes, _ = test_scenes(wh, args.split)  # the closed loop's scenes of the split
    found = [errors(wh, scene_id, config, gripper) for scene_id in scenes]
    rows = [r for r in found if r is not None]
    print(f"## The centre of mass from the cloud — {dt.date.today()}\n")
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores. "
        f"Warehouse `{args.warehouse}`, split {args.split!r}: {len(rows)} scenes "
        "(`bench/bench_cloud_com.py`). Error from the true centre of mass [mm]:\n"
    )
    print("| estimate | across the table, median | 90th percentile | height, median |")
    print("|---|---|---|---|")
    for name in rows[0]:
        e = np.array([r[name] for r in rows]) * 1e3
        print(
            f"| {name} | {np.median(e[:, 0]):.1f} | {np.percentile(e[:, 0], 90):.1f} | "
            f"{np.median(e[:, 1]):.1f} |"
        )


if __name__ == "__main__":
    main()

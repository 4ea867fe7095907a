"""Selection's own candidates of every scene, labelled exactly on the mesh, with simulated lifts:
the picker's training and judging data at scale, before the ``cloud_pairs`` flow exists
(issue 20 items 3 and 5; docs/learning.md, "Training on selection's candidates").

Run (after ``da2 dataset``; by hand, not by ``make bench``)::

    .venv/bin/python bench/bench_picker_data.py --warehouse W --out DIR [--split train,val,test]
        [--lifts 40] [--max-objects N] [--write-table]

Per scene (``closed_loop.camera_views`` → ``select.find_candidates`` with the default
``SelectConfig``: both cameras fused, the free-space test — what ``judge_scene`` selects, bit for
bit): every candidate pair labelled exactly (``candidates.label_grasps`` / ``label_pairs``, with
``payload_ok`` at ``physics.payload_kg``), ``--lifts`` random truly collision-free force-closure
pairs lifted in MuJoCo (``physics.lift``), and the baselines' rankings (analytic-from-cloud, its
payload). Writes ``DIR/<scene_id>.npz`` (everything needed to lift any other candidate later:
``bench_picker.py`` does, for each method's pick) and, with ``--write-table``, the rows as the
warehouse's ``cloud_pairs`` shards and the fused canonical clouds under ``cloud_crops/`` (what the
``cloud_pairs`` flow will write), so that ``da2 train --train-on cloud_pairs`` reads them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from da2_tasks.config import RunConfig
from da2_tasks.grasps.collision import collider_for
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import candidates, closed_loop, select
from da2_tasks.learning.cloud import CloudError
from da2_tasks.objects import ingest
from da2_tasks.scenes import render
from da2_tasks.scenes.cameras import Intrinsics
from da2_tasks.store.warehouse import Warehouse
from da2_tasks.transforms import invert_rigid

GRASP_FIELDS = ("mesh_collision", "table_collision", "contact1", "contact2", "normal1", "normal2")
GRASP_FIELDS += ("contacts_found", "antipodal")
PAIR_FIELDS = ("collision_free", "force_closure", "omega", "lambda_min", "msv", "cos_theta_g")
PAIR_FIELDS += ("score", "label", "payload_ok", "true_pair", "good", "contacts_found")


def scene_data(wh: Warehouse, scene: dict, config: RunConfig, reference, n_lifts: int) -> dict:
    """The arrays of one scene (module docstring); {} when selection finds no pair."""
    import bench_closed_loop as bcl  # the closed-loop bench's scene loading and noise streams

    gripper = load_gripper(config.sampling.gripper)
    mesh = ingest.load_normalised(wh.mesh_path(scene["object_id"]))
    pose_world_object = np.array(scene["world_object"], dtype=np.float64).reshape(4, 4)
    cameras = np.stack(
        [np.array(scene[c], dtype=np.float64).reshape(4, 4) for c in ("camera1", "camera2")]
    )
    fx, fy, cx, cy, width, height = scene["intrinsics"]
    intrinsics = Intrinsics(fx, fy, cx, cy, int(width), int(height))
    scene_config = dataclasses.replace(config.scenes, depth_noise_m=float(scene["noise"]))
    views = closed_loop.camera_views(
        render.get_renderer(scene_config.platform),
        mesh,
        scene["object_id"],
        pose_world_object,
        cameras,
        intrinsics,
        scene_config,
        [bcl.noise_rng(scene["scene_id"], k, config.select.export_seed) for k in range(2)],
    )
    rng = np.random.default_rng(config.select.seed)
    try:
        found = select.find_candidates(
            views, gripper, config.select, reference.msv_max, config.score, rng
        )
    except CloudError as error:
        print(f"    {scene['scene_id']}: {error}")
        return {}
    pose_object_reference = invert_rigid(pose_world_object) @ cameras[0]
    pose_object_canonical = pose_object_reference @ found.cloud.pose_camera_canonical
    poses = np.einsum("ij,njk->nik", pose_object_canonical, found.grasps.poses)
    collider = collider_for(scene["object_id"], mesh, gripper, config.sampling.approach_distance_m)
    sampling = config.sampling
    grasp_labels = candidates.label_grasps(
        collider,
        gripper,
        poses,
        pose_world_object,
        config.scenes.table_size_m,
        sampling.approach_distance_m,
        sampling.cone_tan,
    )
    labels = candidates.label_pairs(
        grasp_labels,
        poses,
        found.index_a,
        found.index_b,
        gripper,
        sampling.approach_distance_m,
        reference,
        config.pairs,
        config.score,
        config.physics,
    )
    method_rngs = {
        m: np.random.default_rng([config.select.seed, closed_loop.JUDGED_METHODS.index(m) + 1])
        for m in ("analytic", "random", "analytic_payload")
    }
    rankings = {}
    for method, method_rng in method_rngs.items():
        order, ranking, _ = select.rank(
            method, found, method_rng, None, config.physics, config.select
        )
        rankings[method] = (order[:50], ranking)
    true_rows = np.flatnonzero(labels["true_pair"])
    lift_rng = np.random.default_rng([config.select.seed, len(closed_loop.JUDGED_METHODS) + 7])
    sampled = np.sort(lift_rng.choice(true_rows, min(n_lifts, len(true_rows)), replace=False))
    picked = np.array([o[0] for o, _ in rankings.values()], dtype=np.int64)
    todo = np.unique(np.concatenate([sampled, picked[labels["true_pair"][picked]]]))
    lifted = closed_loop._lift_rows(mesh, grasp_labels, found, poses, todo, config.physics)
    out = {
        "points": found.cloud.points.astype(np.float32),
        "table_z": np.float64(found.cloud.table_z),
        "poses_canonical": found.grasps.poses,
        "pose_object_canonical": pose_object_canonical,
        "occluded": found.grasps.occluded,
        "grasp_width": np.linalg.norm(found.grasps.contact1 - found.grasps.contact2, axis=1),
        "index_a": found.index_a.astype(np.int32),
        "index_b": found.index_b.astype(np.int32),
        "lift_rows": todo.astype(np.int64),
        "lift_sampled": np.isin(todo, sampled),
        "lift_held": np.array([lifted[int(r)][0] for r in todo], dtype=bool),
        "analytic_score": found.analytic["score"],
        "analytic_force_closure": found.analytic["force_closure"],
        "analytic_payload_kg": rankings["analytic_payload"][1],
        "random_key": rankings["random"][1],
        **{f"top_{m}": o for m, (o, _) in rankings.items()},
        **{f"grasp_{k}": getattr(grasp_labels, k) for k in GRASP_FIELDS},
        **{f"pair_{k}": labels[k] for k in PAIR_FIELDS},
    }
    return out


def cloud_pairs_table(scene: dict, data: dict, cloud_path: str):
    """The provisional ``cloud_pairs`` rows of one scene's ``scene_data`` (schemas/tables.py)."""
    import pyarrow as pa

    from schemas.tables import CLOUD_PAIRS

    a, b = data["index_a"].astype(np.int64), data["index_b"].astype(np.int64)
    m = len(a)
    poses = data["poses_canonical"]
    width = data.get("grasp_width", np.full(len(poses), np.nan))  # NaN: an older npz
    lifted = np.full(m, None, dtype=object)
    lifted[data["lift_rows"]] = data["lift_held"]
    true = data["pair_true_pair"]
    success = np.where(true, lifted, False)
    success = np.where(true & (lifted == None), None, success)  # noqa: E711 (object array)

    def pose_column(rows):
        flat = pa.array(poses[rows].reshape(-1), type=pa.float64())
        return pa.FixedSizeListArray.from_arrays(flat, 16)

    def floats(name):
        values = np.asarray(data[name], dtype=np.float64)
        return pa.array(values, mask=~np.isfinite(values), type=pa.float64())

    columns = {
        "scene_id": [scene["scene_id"]] * m,
        "object_id": [scene["object_id"]] * m,
        "pair_id": np.arange(m, dtype=np.int32),
        "pose_a": pose_column(a),
        "pose_b": pose_column(b),
        "width_a": width[a],
        "width_b": width[b],
        "collision_free": data["pair_collision_free"],
        "force_closure": data["pair_force_closure"],
        "omega": floats("pair_omega"),
        "msv": floats("pair_msv"),
        "cos_theta_g": floats("pair_cos_theta_g"),
        "score": floats("pair_score"),
        "label": data["pair_label"].astype(np.int8),
        "payload_ok": data["pair_payload_ok"],
        "max_payload_kg": pa.nulls(m, type=pa.float64()),
        "lifted": pa.array(lifted.tolist(), type=pa.bool_()),
        "success": pa.array(success.tolist(), type=pa.bool_()),
        "cloud_path": [cloud_path] * m,
    }
    arrays = [
        c if isinstance(c, pa.Array) else pa.array(c, type=f.type)
        for f, c in zip(CLOUD_PAIRS, columns.values(), strict=True)
    ]
    return pa.Table.from_arrays(arrays, schema=CLOUD_PAIRS)


def write_table(wh: Warehouse, scene: dict, data: dict) -> None:
    """The scene's ``cloud_pairs`` shard and its fused cloud file, as the flow will write them
    (fingerprint: a hash of the rows' labels and the cloud, so cached crops follow a change)."""
    import hashlib
    import io

    from da2_tasks.store.files import atomic_write_bytes

    cloud_path = f"clouds/{scene['scene_id']}-fused.npz"
    buffer = io.BytesIO()
    np.savez(buffer, points=data["points"], table_z=data["table_z"])
    atomic_write_bytes(buffer.getvalue(), wh.root / cloud_path)
    table = cloud_pairs_table(scene, data, cloud_path)
    digest = hashlib.sha256(buffer.getvalue())
    for name in ("lift_rows", "lift_held", "pair_label", "pair_true_pair", "index_a", "index_b"):
        digest.update(np.ascontiguousarray(data[name]).tobytes())
    wh.write("cloud_pairs", scene["scene_id"], table, f"bench-picker-{digest.hexdigest()[:16]}")


def main() -> None:
    import bench_closed_loop as bcl

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--warehouse", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--split", default="train,val,test")
    parser.add_argument("--lifts", type=int, default=40, help="random true pairs lifted per scene")
    parser.add_argument("--max-objects", type=int, default=None)
    parser.add_argument("--shard", default="0/1", help="K/N: every N-th scene from the K-th")
    parser.add_argument(
        "--write-table",
        action="store_true",
        help="also write each scene's cloud_pairs shard and fused cloud into the warehouse",
    )
    args = parser.parse_args()
    wh = Warehouse(args.warehouse.resolve())
    config = RunConfig()
    reference = bcl.score_reference(wh)
    scenes = bcl.scene_rows(wh, args.split, args.max_objects)
    k, n = (int(x) for x in args.shard.split("/"))
    scenes = scenes[k::n]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "reference.json").write_text(json.dumps(dataclasses.asdict(reference)))
    for number, scene in enumerate(scenes):  # one scene at a time (one GL context)
        path = args.out / f"{scene['scene_id']}.npz"
        if path.exists():
            if args.write_table:
                with np.load(path) as stored:
                    data = {k: stored[k] for k in stored.files}
                if "index_a" in data:
                    write_table(wh, scene, data)
            continue
        started = time.perf_counter()
        data = scene_data(wh, scene, config, reference, args.lifts)
        if args.write_table and data:
            write_table(wh, scene, data)
        data["object_id"] = np.array(scene["object_id"])
        data["category"] = np.array(scene["category"])
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **data)
        tmp.replace(path)
        pairs = len(data.get("index_a", []))
        held = int(data["lift_held"].sum()) if "lift_held" in data else 0
        print(
            f"  {number + 1}/{len(scenes)} {scene['scene_id']}: {pairs} pairs, "
            f"{held}/{len(data.get('lift_held', []))} lifts held, "
            f"{time.perf_counter() - started:.1f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()

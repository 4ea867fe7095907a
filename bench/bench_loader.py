"""Benchmark of the learning loader (docs/spec.md §7): pair samples per second at 128 points per
gripper.

Run: ``.venv/bin/python bench/bench_loader.py --warehouse warehouse [--scenes 16]``
(a warehouse with rendered scenes: ``da2 dataset`` first).

Two ways to produce the same samples (two crops of ``--points`` points each, canonical frame,
random yaw, fixed scale):

- **indexed** (ours): each scene's 3 mm voxel cloud and the CSR crop index of every grasp of a
  usable pair are built once (``features.build_scene_crops``, a cached task in the pipeline;
  its one-off cost is printed separately); a batch then only gathers and resamples
  (``data.PairDataset.__getitems__`` through a ``DataLoader``, batch 64, drop_last);
- **naive**: per sample, a KD-tree over the scene's voxel cloud and the two box tests
  (``features.crop_index`` on the pair's two poses), then the same resampling — what a
  per-sample ``__getitem__`` without a precomputed index does.

Both rates are process CPU time (the machine may be shared) and wall time. Prints Markdown
(for bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform
import time
from pathlib import Path

import numpy as np

from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import features
from da2_tasks.store.warehouse import Warehouse
from schemas.records import GraspSet


def load_scenes(root: Path, n_scenes: int):
    """[(SceneCrops, voxel cloud, poses (u, 4, 4) canonical)] of the first rendered scenes."""
    wh = Warehouse(root)
    con = wh.connect()
    scenes = (
        con.sql(
            "select scene_id, object_id, points_path, T_world_object from scenes "
            "where status = 'ok' and n_usable > 0 order by scene_id limit ?",
            params=[n_scenes],
        )
        .to_arrow_table()
        .to_pylist()
    )
    gripper = load_gripper("robotiq_2f85")
    out, seconds = [], 0.0
    for scene in scenes:
        with np.load(root / scene["points_path"]) as data:
            points = data["points"]
        poses = GraspSet.from_table(wh.read("grasps", scene["object_id"])).poses_by_id()
        usable = con.sql(
            "select sp.pair_id, p.grasp_a, p.grasp_b from scene_pairs sp join pairs p "
            "using (object_id, pair_id) where sp.scene_id = ? and sp.usable order by pair_id",
            params=[scene["scene_id"]],
        ).fetchnumpy()
        world_object = np.asarray(scene["T_world_object"]).reshape(4, 4)
        started = time.process_time()
        crops = features.build_scene_crops(
            points,
            world_object,
            poses,
            usable["pair_id"],
            usable["grasp_a"],
            usable["grasp_b"],
            gripper,
            0.003,
        )
        seconds += time.process_time() - started
        canonical_poses = crops.pose_canonical_world @ world_object @ poses[crops.grasp_ids]
        out.append((crops, canonical_poses))
    con.close()
    return out, seconds, gripper


def main() -> None:
    import torch

    from da2_tasks.learning.data import PairDataset, SampleSet, make_loader

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--warehouse", type=Path, default=Path("warehouse"))
    parser.add_argument("--scenes", type=int, default=16)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--naive-samples", type=int, default=1000)
    parser.add_argument("--points", type=int, default=128)
    parser.add_argument("--batch", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)

    scenes, prep_seconds, gripper = load_scenes(args.warehouse, args.scenes)
    crops = [c for c, _ in scenes]
    scene = np.concatenate([np.full(len(c.pair_id), k) for k, c in enumerate(crops)])
    row = np.concatenate([np.arange(len(c.pair_id)) for c in crops])
    dense = np.concatenate([(c.n_points_a >= 20) & (c.n_points_b >= 20) for c in crops])
    scene, row = scene[dense], row[dense]
    samples = SampleSet(scene, row, np.zeros(len(scene), np.int64))
    dataset = PairDataset(crops, samples, args.points, 0.5, augment_yaw=True, seed=0)

    n_seen, cpu, wall = 0, time.process_time(), time.perf_counter()
    epoch = 0
    while n_seen < args.samples:
        epoch += 1
        loader = make_loader(dataset, args.batch, epoch, shuffle=True, drop_last=True)
        for batch in loader:
            n_seen += len(batch["label"])
            if n_seen >= args.samples:
                break
    indexed_cpu = n_seen / (time.process_time() - cpu)
    indexed_wall = n_seen / (time.perf_counter() - wall)

    rng = np.random.default_rng(0)
    pick = rng.choice(len(scene), size=args.naive_samples, replace=False)
    cpu, wall = time.process_time(), time.perf_counter()
    for k in pick:  # the baseline: a KD-tree and two box tests per sample
        crop, poses = scenes[scene[k]]
        pair = row[k]
        two = poses[[crop.row_a[pair], crop.row_b[pair]]]
        offsets, indices = features.crop_index(crop.points, two, gripper)
        chosen = features.sample_crops(offsets, indices, np.array([0, 1]), args.points, rng)
        rotation = features.yaw_rotation(rng)
        points = crop.points[chosen] @ rotation.T.astype(np.float32)
        _ = torch.from_numpy(features.network_points(points, 0.5))
    naive_cpu = args.naive_samples / (time.process_time() - cpu)
    naive_wall = args.naive_samples / (time.perf_counter() - wall)

    n_pairs = len(scene)
    print(
        f"## Loader ({dt.date.today()}, {platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} torch thread)"
    )
    print()
    print(
        f"{len(crops)} scenes of {args.warehouse}, {n_pairs} usable pairs, "
        f"{args.points} points per gripper, batch {args.batch}"
    )
    print()
    print("| loader | pair samples/s (CPU time) | pair samples/s (wall) |")
    print("|---|---|---|")
    print(f"| indexed (ours) | {indexed_cpu:,.0f} | {indexed_wall:,.0f} |")
    print(f"| naive per-sample KD-tree | {naive_cpu:,.0f} | {naive_wall:,.0f} |")
    print(f"| ratio | {indexed_cpu / naive_cpu:.0f}× | {indexed_wall / naive_wall:.0f}× |")
    print()
    print(
        f"One-off index build: {prep_seconds / len(crops) * 1000:.0f} ms CPU per scene "
        f"(voxelise + crop index of every grasp of a usable pair)."
    )


if __name__ == "__main__":
    main()

"""Network input of a pair (docs/spec.md §7): voxel grid, canonical frame, crops, fixed scale, yaw.

numpy only (no torch): the same code prepares training samples and a robot's cloud.

The canonical frame: origin = mean of the visible object points, z = the table normal (+z of
the world in simulation; the RANSAC estimate on a real cloud), x arbitrary about z — training
draws a random yaw about z per sample, which keeps every label (ω and σ_m are rotation
invariant, cos θ_G is invariant about the gravity axis). Points are then divided by a fixed
``scale_m`` (0.5 m), never normalised per sample: per-sample normalisation would erase the lever
arms the labels depend on.

Crops. A grasp's crop is the set of cloud points inside its gripper's closing box (docs/spec.md
§2). The
crops of every grasp of a scene are computed once (``crop_index``) as CSR lists: the points of
grasp j are ``indices[offsets[j]:offsets[j + 1]]``. Each epoch then draws
``points_per_gripper`` of them (``sample_crops``, vectorised over a batch): without replacement
when there are enough, else every point once and the rest drawn again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from da2_tasks.grasps.gripper import Gripper

KERNEL_VERSION = "features-2"  # bump when voxels, crops or the frame change their output
# features-2: SceneCrops keep each cropped grasp's T_canonical_tcp (the posed model's input)


def voxelise(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel: the mean of its points.

    points : (n, 3) float — a cloud [m]; voxel_m : voxel edge [m] (grid anchored at the origin)
    Returns (m, 3) float32, ordered by voxel index (x, then y, then z): deterministic.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if voxel_m <= 0:
        raise ValueError(f"voxel size must be > 0, got {voxel_m}")
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    cells = np.floor(points / voxel_m).astype(np.int64)  # (n, 3)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1  # (3,)
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]  # (n,) row-major
    unique, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack(
        [np.bincount(inverse, weights=points[:, a], minlength=len(unique)) for a in range(3)],
        axis=1,
    )  # (m, 3)
    return (sums / counts[:, None]).astype(np.float32)


def crop_index(
    points: np.ndarray, tcp_poses: np.ndarray, gripper: Gripper
) -> tuple[np.ndarray, np.ndarray]:
    """The points inside each gripper's closing box, as CSR lists.

    points : (n, 3) — the cloud, in the frame of the poses [m]
    tcp_poses : (g, 4, 4) float64 — T_frame_tcp of each grasp
    Returns offsets (g + 1,) int64 and indices (k,) int32: grasp j's points are
    ``indices[offsets[j]:offsets[j + 1]]`` (ascending). A KD-tree over the points answers each
    box's circumscribed sphere, then the exact box test runs on those candidates only.
    """
    from da2_tasks.scenes.crops import CloudIndex

    tcp_poses = np.asarray(tcp_poses, dtype=np.float64).reshape(-1, 4, 4)
    g = len(tcp_poses)
    if len(points) == 0 or g == 0:
        return np.zeros(g + 1, dtype=np.int64), np.zeros(0, dtype=np.int32)
    box, point = CloudIndex(points).members(
        tcp_poses, gripper.closing_min, gripper.closing_max, sort=True
    )
    offsets = np.searchsorted(box, np.arange(g + 1)).astype(np.int64)  # (g + 1,)
    return offsets, point.astype(np.int32)


def sample_crops(
    offsets: np.ndarray, indices: np.ndarray, grasps: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """n point indices per grasp, for a batch of grasps (vectorised).

    offsets, indices : a ``crop_index`` (CSR); grasps : (b,) int — rows of the index
    Returns (b, n) int64 indices into the cloud: without replacement when the crop has ≥ n
    points; else each of its points once and the rest drawn with replacement. Raises
    ValueError for an empty crop (use visible pairs only).
    """
    grasps = np.asarray(grasps, dtype=np.int64)
    start = offsets[grasps]  # (b,)
    count = offsets[grasps + 1] - start  # (b,)
    if len(grasps) == 0:
        return np.zeros((0, n), dtype=np.int64)
    if (count == 0).any():
        raise ValueError("a closing volume holds no point; crop only visible pairs")
    width = max(int(count.max()), n)
    keys = rng.random((len(grasps), width))  # (b, width): random order of each crop's points
    keys[np.arange(width)[None, :] >= count[:, None]] = np.inf  # past a crop's end
    order = np.argpartition(keys, n - 1, axis=1)[:, :n]  # (b, n): the n smallest keys
    valid = np.isfinite(np.take_along_axis(keys, order, axis=1))  # (b, n): distinct members
    extra = np.floor(rng.random((len(grasps), n)) * count[:, None]).astype(np.int64)
    extra = np.minimum(extra, count[:, None] - 1)  # guards r·count rounding up to count
    position = np.where(valid, order, extra)  # (b, n) positions within each crop
    return indices[start[:, None] + position].astype(np.int64)


def sample_crop(indices: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n indices from one grasp's crop (see ``sample_crops``): (n,) int64."""
    indices = np.asarray(indices)
    offsets = np.array([0, len(indices)], dtype=np.int64)
    return sample_crops(offsets, indices, np.zeros(1, dtype=np.int64), n, rng)[0]


def network_points(points: np.ndarray, scale_m: float = 0.5) -> np.ndarray:
    """Canonical-frame points [m] → network input: divided by the fixed ``scale_m``; float32."""
    return (np.asarray(points) / scale_m).astype(np.float32)


def yaw_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) float64 rotation about z by an angle ~ U[0, 2π)."""
    return yaw_rotations(rng, 1)[0]


def yaw_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 3, 3) float64 rotations about z, angles ~ U[0, 2π)."""
    angle = rng.uniform(0.0, 2.0 * np.pi, size=count)
    c, s = np.cos(angle), np.sin(angle)
    rotations = np.zeros((count, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1] = c, -s
    rotations[:, 1, 0], rotations[:, 1, 1] = s, c
    rotations[:, 2, 2] = 1.0
    return rotations


def simulation_canonical(points_world: np.ndarray) -> np.ndarray:
    """T_canonical←world (4, 4) of a simulated cloud: origin at the mean of its points, axes
    the world's (z = table normal = world +z; x is arbitrary about z, training draws a yaw).

    points_world : (n, 3) — the visible object points, world frame [m]
    """
    pose = np.eye(4)
    pose[:3, 3] = -np.asarray(points_world, dtype=np.float64).mean(axis=0)
    return pose


@dataclass(frozen=True)
class SceneCrops:
    """A scene's network-ready cloud and the crops of the grasps of its usable pairs.

    points : (m, 3) float32 — the voxelised object cloud, canonical frame [m]
    pose_canonical_world : (4, 4) float64 — T_canonical←world of the scene
    grasp_ids : (u,) int32 — grasps with a crop (those of usable pairs), ascending
    poses : (u, 4, 4) float64 — T_canonical_tcp of those grasps [m]
    offsets : (u + 1,) int64, indices : (k,) int32 — CSR crops over ``grasp_ids``' rows
    pair_id : (p,) int32 — the scene's usable pairs (scene_pairs.usable), ascending
    row_a, row_b : (p,) int32 — each pair's two grasps as rows of ``grasp_ids``
    n_points_a, n_points_b : (p,) int32 — voxel points in each closing volume
    """

    points: np.ndarray
    pose_canonical_world: np.ndarray
    grasp_ids: np.ndarray
    poses: np.ndarray
    offsets: np.ndarray
    indices: np.ndarray
    pair_id: np.ndarray
    row_a: np.ndarray
    row_b: np.ndarray
    n_points_a: np.ndarray
    n_points_b: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_arrays(cls, data) -> SceneCrops:
        """The crops of a file's arrays: a crops file, or a ``cloud_pairs`` cloud file (the
        crops of selection's candidates), which names every grasp's pose ``grasp_poses``."""
        values = {
            f.name: np.asarray(data[f.name])
            for f in dataclasses.fields(cls)
            if f.name != "poses" or "poses" in data
        }
        if "poses" not in values:
            values["poses"] = np.asarray(data["grasp_poses"])[values["grasp_ids"]]
        return cls(**values)


def build_scene_crops(
    points_world: np.ndarray,
    pose_world_object: np.ndarray,
    grasp_poses: np.ndarray,
    pair_id: np.ndarray,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    gripper: Gripper,
    voxel_m: float,
) -> SceneCrops:
    """Voxelise a simulated scene's cloud in its canonical frame and crop every used grasp.

    points_world : (n, 3) — the stored object cloud, world frame [m]
    pose_world_object : (4, 4) — ``scenes.T_world_object``
    grasp_poses : (g, 4, 4) — T_object_tcp indexed by grasp_id
    pair_id, grasp_a, grasp_b : (p,) — the usable pairs and their grasp ids
    """
    pose_canonical_world = simulation_canonical(points_world)
    canonical = np.asarray(points_world, dtype=np.float64) @ pose_canonical_world[:3, :3].T
    canonical += pose_canonical_world[:3, 3]
    voxels = voxelise(canonical, voxel_m)  # (m, 3) on the canonical grid
    grasp_ids, inverse = np.unique(np.concatenate([grasp_a, grasp_b]), return_inverse=True)
    p = len(pair_id)
    poses = pose_canonical_world @ np.asarray(pose_world_object) @ grasp_poses[grasp_ids]
    offsets, indices = crop_index(voxels, poses, gripper)
    counts = np.diff(offsets).astype(np.int32)
    order = np.argsort(pair_id, kind="stable")
    row_a, row_b = inverse[:p][order].astype(np.int32), inverse[p:][order].astype(np.int32)
    return SceneCrops(
        points=voxels,
        pose_canonical_world=pose_canonical_world,
        grasp_ids=grasp_ids.astype(np.int32),
        poses=poses,
        offsets=offsets,
        indices=indices,
        pair_id=np.asarray(pair_id, dtype=np.int32)[order],
        row_a=row_a,
        row_b=row_b,
        n_points_a=counts[row_a],
        n_points_b=counts[row_b],
    )

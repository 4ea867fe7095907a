"""Points in a gripper's closing volume: counts for every pair of a scene, crops for learning.

docs/spec.md §7: a pair's network input is the object points inside **either** gripper's closing
volume
(an axis-aligned box in the TCP frame, ``Gripper.closing_min/max``), in the object frame,
resampled to ``n_points`` (half per gripper, with replacement when fewer); a pair with fewer than
``min_points`` points in either volume is not visible.

Counting. A pair's counts are per grasp, so each grasp used by some pair is counted once. The
candidates of a box are the points within its circumscribed sphere, found by a KD-tree over the
points (built once per cloud, ``CloudIndex``); only those are transformed into the box's TCP
frame and tested: ``|Rᵀ(p − t) − centre| ≤ half`` per axis, inclusive on the faces.
"""

from __future__ import annotations

import numpy as np

from da2_tasks.grasps.gripper import Gripper

KERNEL_VERSION = "crops-1"  # bump when counting or cropping change their output


class CloudIndex:
    """A KD-tree over one cloud, for many point-in-box queries.

    points : (n, 3) float — the cloud, in the frame of the poses it will be queried with [m]
    """

    def __init__(self, points: np.ndarray):
        from scipy.spatial import cKDTree

        self.points = np.asarray(points, dtype=np.float64)
        self.columns = np.ascontiguousarray(self.points.T)  # (3, n): x, y, z gathered separately
        self.tree = cKDTree(self.points, balanced_tree=False, compact_nodes=False)

    def members(
        self, tcp_poses: np.ndarray, box_min: np.ndarray, box_max: np.ndarray, sort: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """(box, point) index pairs of the points inside each box.

        tcp_poses : (g, 4, 4) float64 — T_frame_tcp, the cloud's frame
        box_min, box_max : (3,) — the box in the TCP frame [m]
        sort : order the pairs by (box, point); counting needs no order
        Returns box (c,) int64, point (c,) int64.
        """
        from scipy.spatial import cKDTree

        tcp_poses = np.asarray(tcp_poses, dtype=np.float64)
        if len(tcp_poses) == 0 or len(self.points) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        box_min = np.asarray(box_min, dtype=np.float64)
        box_max = np.asarray(box_max, dtype=np.float64)
        centre_local = (box_min + box_max) / 2.0
        half = (box_max - box_min) / 2.0
        radius = float(np.linalg.norm(half)) * (1.0 + 1e-9)  # circumscribed sphere
        rotations, origins = tcp_poses[:, :3, :3], tcp_poses[:, :3, 3]
        centres = np.einsum("nij,j->ni", rotations, centre_local) + origins  # (g, 3)
        near = cKDTree(centres).sparse_distance_matrix(self.tree, radius, output_type="ndarray")
        box = np.ascontiguousarray(near["i"], dtype=np.int64)
        point = np.ascontiguousarray(near["j"], dtype=np.int64)
        # Box coordinates R_kᵀ p + b_k − centre, per component: gathering nine per-box scalars
        # and three point columns is ~3× faster than an einsum over gathered (c, 3, 3) rotations.
        transposed = np.swapaxes(rotations, 1, 2)  # (g, 3, 3): Rᵀ
        offset = -np.einsum("nij,nj->ni", transposed, origins) - centre_local  # (g, 3)
        x, y, z = (self.columns[axis][point] for axis in range(3))
        inside = np.ones(len(box), dtype=bool)
        for axis in range(3):  # the box's three axes
            local = (
                transposed[:, axis, 0][box] * x
                + transposed[:, axis, 1][box] * y
                + transposed[:, axis, 2][box] * z
                + offset[:, axis][box]
            )
            inside &= np.abs(local) <= half[axis]
        box, point = box[inside], point[inside]
        if sort:
            order = np.lexsort((point, box))
            box, point = box[order], point[order]
        return box, point


def closing_volume_counts(
    points: np.ndarray, tcp_poses: np.ndarray, gripper: Gripper, index: CloudIndex | None = None
) -> np.ndarray:
    """(g,) int64 — how many points lie in each pose's closing volume.

    points : (n, 3) — cloud [m]; tcp_poses : (g, 4, 4) — T_frame_tcp in the cloud's frame
    """
    index = CloudIndex(points) if index is None else index
    box, _ = index.members(tcp_poses, gripper.closing_min, gripper.closing_max, sort=False)
    return np.bincount(box, minlength=len(tcp_poses)).astype(np.int64)


def pair_counts(
    points: np.ndarray,
    tcp_poses: np.ndarray,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    gripper: Gripper,
    gripper_b: Gripper | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closing-volume counts of both grippers of every pair, each used grasp counted once.

    tcp_poses : (g, 4, 4) — every grasp, in the cloud's frame; grasp_a, grasp_b : (m,) indices
    gripper_b : arm B's gripper when it is another (mixed pairs): grasp_b's volumes are its
    Returns n_points_a, n_points_b : (m,) int64.
    """
    if gripper_b is None:
        counts = _used_counts(points, tcp_poses, np.concatenate([grasp_a, grasp_b]), gripper)
        return counts[grasp_a], counts[grasp_b]
    counts_a = _used_counts(points, tcp_poses, grasp_a, gripper)
    counts_b = _used_counts(points, tcp_poses, grasp_b, gripper_b)
    return counts_a[grasp_a], counts_b[grasp_b]


def _used_counts(
    points: np.ndarray, tcp_poses: np.ndarray, used: np.ndarray, gripper: Gripper
) -> np.ndarray:
    """(g,) int64 closing-volume counts of the grasps ``used`` (each once), 0 elsewhere."""
    used = np.unique(used)
    counts = np.zeros(len(tcp_poses), dtype=np.int64)
    counts[used] = closing_volume_counts(points, np.asarray(tcp_poses)[used], gripper)
    return counts


def _resample(members: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n indices from ``members``: drawn without replacement if there are enough; else every
    member once plus n − len draws with replacement (no point of a sparse volume is lost)."""
    if len(members) == 0:
        raise ValueError("a closing volume holds no point; crop only visible pairs")
    if len(members) >= n:
        return rng.choice(members, size=n, replace=False)
    return np.concatenate([members, rng.choice(members, size=n - len(members), replace=True)])


def crop_pairs(
    points: np.ndarray,
    poses_a: np.ndarray,
    poses_b: np.ndarray,
    gripper: Gripper,
    n_points: int,
    rng: np.random.Generator,
    index: CloudIndex | None = None,
) -> np.ndarray:
    """Network inputs of a batch of pairs (docs/spec.md §7).

    points : (n, 3) — the object cloud in the object frame [m] (stored clouds are in the world:
        ``p_object = T_object_world · p_world``)
    poses_a, poses_b : (m, 4, 4) float64 — T_object_tcp of the two grippers
    n_points : points per pair (even); the first half from gripper a's closing volume, the
        second from b's (a volume with fewer points gives each once, the rest drawn again)
    index : a CloudIndex of ``points``, to reuse across batches of the same cloud
    Returns (m, n_points, 3) float32, object frame [m]. Raises ValueError for an empty volume.
    """
    if n_points % 2:
        raise ValueError(f"n_points must be even (half per gripper), got {n_points}")
    index = CloudIndex(points) if index is None else index
    poses_a, poses_b = np.asarray(poses_a), np.asarray(poses_b)
    m = len(poses_a)
    box, point = index.members(
        np.concatenate([poses_a, poses_b]), gripper.closing_min, gripper.closing_max
    )
    bounds = np.searchsorted(
        box, np.arange(2 * m + 1)
    )  # members of box k: point[bounds[k]:bounds[k+1]]
    half = n_points // 2
    chosen = np.empty((m, n_points), dtype=np.int64)
    for k in range(m):  # the loader's batch (tens of pairs); the cloud is searched once above
        chosen[k, :half] = _resample(point[bounds[k] : bounds[k + 1]], half, rng)
        chosen[k, half:] = _resample(point[bounds[m + k] : bounds[m + k + 1]], half, rng)
    return index.points[chosen].astype(np.float32)


def crop_pair(
    points: np.ndarray,
    pose_a: np.ndarray,
    pose_b: np.ndarray,
    gripper: Gripper,
    n_points: int,
    rng: np.random.Generator,
    index: CloudIndex | None = None,
) -> np.ndarray:
    """One pair's network input: (n_points, 3) float32, object frame [m] (see ``crop_pairs``)."""
    return crop_pairs(points, pose_a[None], pose_b[None], gripper, n_points, rng, index)[0]

"""Geometry of best-pair selection on a raw camera cloud (docs/spec.md §8), numpy/scipy only.

Pipeline (``prepare_cloud`` → ``cloud_grasps`` → ``candidate_pairs`` → ``analytic_pair_scores``):

1. **Support plane**: sequential RANSAC with a 5 mm inlier band (``scenes.canonical``), fitted on
   one point per ``plane_fit_voxel_m`` cell; inliers re-selected on the full cloud.
2. **Object points**: those more than ``min_height_m`` above the plane, then the largest
   26-connected component of a ``component_cell_m`` grid and the components within
   ``component_gap_m`` of it (clutter farther away and stray points drop out).
3. **Canonical frame** (docs/spec.md §7): z = the plane normal (towards the camera), origin = the
mean of
   the object points, x = ``[n_z2, −n_z1, 0]`` normalised (``canonical_from_plane``).
4. **Voxels**: the object points in the canonical frame on the 3 mm grid of training
   (``features.voxelise``: the mean of each voxel's points).
5. **Normals**: PCA over the k = 30 nearest voxels (eigenvector of the smallest eigenvalue of
   the neighbourhood covariance), oriented towards the camera: on a camera's cloud, every seen
   surface faces the camera, so these are outward normals.
6. **Single grasps on the cloud**: each seed voxel p1 casts a ray into the material along a
   direction drawn in the friction cone about −n1 (half-angle atan γ); the first voxel within
   ``hit_radius_m`` of a ray sample is p2. The pair is antipodal when both cone tests pass with
   signs (the chord enters the material at p1 and leaves it at p2, docs/spec.md §4) and ‖p1 − p2‖ ≤
   max width. For each contact pair, ``n_approach`` approaches perpendicular to the closing axis
   are tried; the first whose gripper boxes, each swept back along −z by the approach distance,
   hold no voxel and stay above the plane (``table_clearance_m``) becomes a grasp, kept if its
   closing volume holds ≥ ``min_points`` voxels. Collisions are tested first against a coarse
   subset of the voxels (a hit there is a real hit), then the survivors against all.
7. **Pairs**: every unordered pair of grasps at ≥ ``min_pair_distance_m`` whose grippers
   (incl. approach) do not overlap (``grasps.collision.grippers_collide``).
8. **Scores**: ``analytic_pair_scores`` (the "analytic-from-cloud" reference) or a model's
   P(good) (``learning.select``).

Single-view caveat: a camera sees one side of the object, so antipodal contacts exist only where
both sides of a part are seen (thin walls seen over their rim, rods and edges seen at grazing
angles). "No feasible pair" is then a legitimate answer, raised as ``NoFeasiblePair``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from da2_tasks.config import PairConfig, PhysicsConfig, SceneConfig, ScoreConfig, SelectConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import grippers_collide
from da2_tasks.grasps.gripper import Gripper, approach_directions, tcp_poses
from da2_tasks.learning import freespace
from da2_tasks.learning.freespace import DepthView
from da2_tasks.scenes.cameras import Intrinsics
from da2_tasks.scenes.canonical import (
    NoSupportPlane,
    canonical_from_plane,
    fit_support_plane,
    invert_rigid,
)
from da2_tasks.scenes.crops import CloudIndex
from schemas.records import pair_contacts

KERNEL_VERSION = "select-cloud-2"  # bump when selection geometry changes what it returns


class CloudError(ValueError):
    """A cloud that selection cannot use; the message is the one-line reason."""


class NoFeasiblePair(CloudError):
    """The cloud holds no collision-free, antipodal pair of grasps."""


# ---------------------------------------------------------------------------------------------
# 1–5: plane, object, canonical frame, voxels, normals
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraView:
    """One depth camera's cloud, as the sensor gives it.

    points : (n, 3) float — every valid pixel's point (object and table), this camera's frame
        (OpenCV) [m]
    pose_reference_camera : (4, 4) float64 — T_ref_camera, the camera in the *first* camera's
        frame (identity for the first; on a real rig, the extrinsic calibration)
    intrinsics : its pinhole model (``scenes.cameras.Intrinsics``), or None when unknown (the
        free-space test then cannot use this camera)
    """

    points: np.ndarray
    pose_reference_camera: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    intrinsics: Intrinsics | None = None


@dataclass(frozen=True)
class PreparedCloud:
    """Camera clouds reduced to their object, fused in the canonical frame.

    points : (m, 3) float64 — object voxels, canonical frame [m]
    normals : LazyNormals — ``normals[idx]`` (k, 3) outward unit normals (each voxel's towards
        its own camera), canonical frame, computed on demand; tree : cKDTree of ``points``
    pose_camera_canonical : (4, 4) float64 — T_cam_canonical (canonical → the first camera)
    table_z : height of the support plane in the canonical frame [m] (< 0: below the origin)
    camera : (3,) float64 — the first camera's centre in the canonical frame [m]
    cameras : (c, 3) float64 — every fused camera's centre in the canonical frame [m]
    view : (m,) int64 — the camera most of each voxel's points came from (rows of ``cameras``)
    depth_views : the fused cameras' conservative depth images posed in the canonical frame
        (``freespace.DepthView``; empty when the free-space test is off)
    counts : how many points each step kept (input, plane inliers, above, component, voxels)
    timings : seconds per step (plane, object, voxels, index)
    """

    points: np.ndarray
    normals: LazyNormals
    tree: object
    pose_camera_canonical: np.ndarray
    table_z: float
    camera: np.ndarray
    counts: dict[str, int]
    timings: dict[str, float]
    cameras: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    view: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    depth_views: tuple[DepthView, ...] = ()


class _Clock:
    """Seconds between laps (stage timings for the benchmark and the JSON answer)."""

    def __init__(self):
        import time

        self._time = time.perf_counter
        self._last = self._time()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = self._time()
        self.laps[name] = now - self._last
        self._last = now


def validate_cloud(points, min_points: int, name: str = "cloud") -> np.ndarray:
    """(n, 3) float64 of a finite cloud with ≥ ``min_points`` points; else CloudError."""
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise CloudError(f"{name}: expected an N×3 array of points, got shape {array.shape}")
    if not np.issubdtype(array.dtype, np.number):
        raise CloudError(f"{name}: points must be numbers, got dtype {array.dtype}")
    array = array.astype(np.float64)
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        raise CloudError(f"{name}: {int(bad.sum())} points are NaN or infinite")
    if len(array) < min_points:
        raise CloudError(f"{name}: {len(array)} points, fewer than the {min_points} needed")
    return array


def cell_keys(points: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer cells of a ``cell_m`` grid as one int64 key per point (row-major, 1-D: sorting
    int64 keys is ~10× faster than ``np.unique(axis=0)`` on rows).

    Returns keys (n,) int64, cells (n, 3) int64 (shifted so the minimum is 1), dims (3,) with
    a free cell of margin on every side (neighbour offsets of ±1 never wrap).
    """
    cells = np.floor(points / cell_m).astype(np.int64)
    cells -= cells.min(axis=0) - 1
    dims = cells.max(axis=0) + 2
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    return keys, cells, dims


def first_per_cell(points: np.ndarray, cell_m: float) -> np.ndarray:
    """Indices (sorted) of the first point in each occupied cell of a ``cell_m`` grid."""
    keys, _, _ = cell_keys(points, cell_m)
    _, first = np.unique(keys, return_index=True)
    return np.sort(first)


def largest_component(points: np.ndarray, cell_m: float, gap_m: float = 0.0) -> np.ndarray:
    """(n,) bool — the points of the largest 26-connected component of occupied grid cells,
    and of every other component with a point within ``gap_m`` of it (occlusion splits one
    object into parts — legs seen below a wide seat that hides where they join it)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    point_keys, _, dims = cell_keys(points, cell_m)
    keys, inverse = np.unique(point_keys, return_inverse=True)  # (k,) ascending
    inverse = inverse.reshape(-1)
    k = len(keys)
    if k == 1:
        return np.ones(len(points), dtype=bool)
    # Neighbours: look up the 13 "forward" offsets of each cell among the sorted cell keys.
    offsets = np.array(
        [(i, j, h) for i in (-1, 0, 1) for j in (-1, 0, 1) for h in (-1, 0, 1)], dtype=np.int64
    )
    offsets = offsets[(offsets[:, 0] * 9 + offsets[:, 1] * 3 + offsets[:, 2]) > 0]  # (13, 3)
    shifts = (offsets[:, 0] * dims[1] + offsets[:, 1]) * dims[2] + offsets[:, 2]  # (13,)
    target = keys[:, None] + shifts[None, :]  # (k, 13)
    position = np.searchsorted(keys, target)
    position = np.minimum(position, k - 1)
    found = keys[position] == target
    rows = np.broadcast_to(np.arange(k)[:, None], target.shape)[found]
    graph = coo_matrix((np.ones(len(rows)), (rows, position[found])), shape=(k, k))
    _, labels = connected_components(graph, directed=False)
    point_labels = labels[inverse]
    sizes = np.bincount(point_labels)  # points per component
    main = point_labels == int(np.argmax(sizes))
    if gap_m <= 0.0 or main.all():
        return main
    from scipy.spatial import cKDTree

    others = np.flatnonzero(~main)
    distance, _ = cKDTree(points[main]).query(points[others], k=1, distance_upper_bound=gap_m)
    near = np.unique(point_labels[others[np.isfinite(distance)]])  # components within the gap
    return main | np.isin(point_labels, near)


def pca_normals(
    points: np.ndarray,
    k: int,
    viewpoint: np.ndarray,
    workers: int = -1,
    at: np.ndarray | None = None,
    tree=None,
) -> np.ndarray:
    """Unit normals: smallest-eigenvalue eigenvector of the k-neighbourhood covariance,
    flipped to point towards ``viewpoint`` (3,).

    at : indices of the points whose normals are wanted (default: all); tree : a cKDTree of
    ``points`` to reuse. Returns (len(at), 3) float64.
    """
    from scipy.spatial import cKDTree

    at = np.arange(len(points)) if at is None else np.asarray(at, dtype=np.int64)
    tree = cKDTree(points) if tree is None else tree
    k = min(k, len(points))
    _, neighbours = tree.query(points[at], k=k, workers=workers)  # (a, k)
    local = points[neighbours.reshape(len(at), k)]  # (a, k, 3)
    total = local.sum(axis=1)  # (a, 3)
    covariance = np.einsum("aki,akj->aij", local, local) - total[:, :, None] * total[:, None, :] / k
    _, vectors = np.linalg.eigh(covariance)
    normals = vectors[:, :, 0]  # (a, 3): eigenvector of the smallest eigenvalue
    flip = np.einsum("ai,ai->a", normals, viewpoint[None, :] - points[at]) < 0.0
    normals[flip] *= -1.0
    return normals


class LazyNormals:
    """PCA normals of a cloud, computed on first use per point and cached.

    Selection needs normals only at seeds, ray hits and contacts (a few thousand of tens of
    thousands of voxels), so ``normals[indices]`` computes just those. ``full()`` gives all.

    A fused cloud (``view`` given): a voxel's neighbourhood is taken among the voxels of its own
    camera only, and its normal oriented towards that camera (``viewpoint[view]``). Both faces of
    a wall a few mm to cm thick are then never mixed in one neighbourhood, and each seen surface
    gets the outward normal its camera saw.
    """

    def __init__(
        self,
        points: np.ndarray,
        k: int,
        viewpoint: np.ndarray,
        tree,
        workers: int,
        view: np.ndarray | None = None,
    ):
        self.points, self.k, self.tree, self.workers = points, k, tree, workers
        self.viewpoint = np.asarray(viewpoint, dtype=np.float64).reshape(-1, 3)  # (c, 3)
        self.view = np.zeros(len(points), dtype=np.int64) if view is None else np.asarray(view)
        self._cache = np.zeros((len(points), 3))
        self._known = np.zeros(len(points), dtype=bool)
        self._subsets: dict[int, tuple[np.ndarray, np.ndarray, object]] = {}

    def __len__(self) -> int:
        return len(self.points)

    def _subset(self, camera: int) -> tuple[np.ndarray, np.ndarray, object]:
        """(members (p,), position of every voxel in members (n,), cKDTree) of one camera."""
        if camera not in self._subsets:
            from scipy.spatial import cKDTree

            members = np.flatnonzero(self.view == camera)
            if len(members) == len(self.points):
                tree = self.tree
            else:
                tree = cKDTree(self.points[members])
            position = np.full(len(self.points), -1, dtype=np.int64)
            position[members] = np.arange(len(members))
            self._subsets[camera] = (members, position, tree)
        return self._subsets[camera]

    def __getitem__(self, indices) -> np.ndarray:
        indices = np.asarray(indices, dtype=np.int64)
        missing = np.unique(indices[~self._known[indices]])
        for camera in np.unique(self.view[missing]):  # the rig's cameras (one or two)
            wanted = missing[self.view[missing] == camera]
            members, position, tree = self._subset(int(camera))
            self._cache[wanted] = pca_normals(
                self.points[members],
                self.k,
                self.viewpoint[int(camera)],
                self.workers,
                position[wanted],
                tree,
            )
        self._known[missing] = True
        return self._cache[indices]

    def full(self) -> np.ndarray:
        return self[np.arange(len(self.points))]


def _plane_config(config: SelectConfig) -> SceneConfig:
    """SceneConfig's RANSAC settings taken from selection's own fields."""
    return dataclasses.replace(
        SceneConfig(),
        canonical_inlier_m=config.plane_inlier_m,
        canonical_min_height_m=config.min_height_m,
        canonical_sample_points=config.plane_sample_points,
        canonical_ransac_iterations=config.plane_iterations,
    )


def _validate_views(views, config: SelectConfig) -> list[CameraView]:
    """The views selection uses (all, or the first with ``cameras = 'first'``), validated."""
    views = list(views)
    if not views:
        raise CloudError("selection needs at least one camera cloud, got none")
    if config.cameras == "first":
        views = views[:1]
    checked = []
    for number, view in enumerate(views, start=1):
        pose = np.asarray(view.pose_reference_camera, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise CloudError(f"camera {number}: its pose must be a finite 4×4 transform")
        points = validate_cloud(view.points, config.min_cloud_points, f"camera {number}'s cloud")
        if config.unseen_space == "reject" and view.intrinsics is None:
            raise CloudError(
                f"camera {number}: the free-space test (select.unseen_space = 'reject') needs "
                "its intrinsics"
            )
        checked.append(CameraView(points, pose, view.intrinsics))
    return checked


def voxel_views(points: np.ndarray, view: np.ndarray, voxel_m: float) -> np.ndarray:
    """(m,) int64 — for each voxel of ``features.voxelise(points, voxel_m)``, the view most of its
    points came from (ties: the lower view).

    Both grids are ``floor(points / voxel_m)`` ordered row-major by cell, so the sorted cell
    keys of ``cell_keys`` enumerate voxelise's voxels in its order.
    """
    keys, _, _ = cell_keys(points, voxel_m)
    _, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_views = int(view.max()) + 1 if len(view) else 1
    votes = np.zeros((int(inverse.max()) + 1 if len(inverse) else 0, n_views), dtype=np.int64)
    np.add.at(votes, (inverse, view), 1)
    return np.argmax(votes, axis=1).astype(np.int64)


def prepare_cloud(
    points_camera: np.ndarray, config: SelectConfig, rng: np.random.Generator
) -> PreparedCloud:
    """Steps 1–5 on one camera-frame cloud (OpenCV, camera at the origin) [m], no free-space
    test (no intrinsics): ``prepare_views`` of that one view with ``unseen_space = 'ignore'``."""
    return prepare_views(
        [CameraView(points_camera)], dataclasses.replace(config, unseen_space="ignore"), rng
    )


def prepare_views(
    views: list[CameraView], config: SelectConfig, rng: np.random.Generator
) -> PreparedCloud:
    """Steps 1–5 on the clouds of one or more cameras, fused in the first camera's frame.

    views : the cameras' clouds (``CameraView``); ``config.cameras = 'first'`` uses only the first.
    The fused cloud is treated as one: one support plane, one object component, one voxel grid;
    each voxel remembers the camera most of its points came from, which orients its normal
    (``LazyNormals``). With ``config.unseen_space = 'reject'`` each camera's own cloud also gives
    its depth image for the free-space test (``freespace``).
    Raises CloudError (bad input) or NoSupportPlane (a CloudError too, see below).
    """
    from da2_tasks.learning.features import voxelise

    clock = _Clock()
    views = _validate_views(views, config)
    reference = [
        view.points @ view.pose_reference_camera[:3, :3].T + view.pose_reference_camera[:3, 3]
        for view in views
    ]  # each cloud in the first camera's frame
    points = np.concatenate(reference)
    labels = np.concatenate([np.full(len(p), k, dtype=np.int64) for k, p in enumerate(reference)])
    sample = points[first_per_cell(points, config.plane_fit_voxel_m)]
    if len(sample) < 3:
        raise CloudError("cloud: all points lie within one cell; no support plane")
    try:
        normal, offset, _ = fit_support_plane(sample, _plane_config(config), rng)
    except NoSupportPlane as error:
        raise CloudError(f"cloud: {error}") from error
    clock.lap("plane")
    height = points @ normal + offset  # (n,) above the plane, towards the first camera
    inliers = int((np.abs(height) <= config.plane_inlier_m).sum())
    above = height > config.min_height_m
    if above.sum() < config.min_points:
        raise CloudError(
            f"cloud: only {int(above.sum())} points stand on the support plane (need an object)"
        )
    candidates, candidate_labels = points[above], labels[above]
    component = largest_component(candidates, config.component_cell_m, config.component_gap_m)
    object_points, object_labels = candidates[component], candidate_labels[component]
    if len(object_points) < config.min_points:
        raise CloudError(f"cloud: the largest object component has {len(object_points)} points")
    clock.lap("object")
    centroid = object_points.mean(axis=0)
    pose_canonical_camera = canonical_from_plane(normal, centroid)
    pose_camera_canonical = invert_rigid(pose_canonical_camera)
    canonical = object_points @ pose_canonical_camera[:3, :3].T + pose_canonical_camera[:3, 3]
    voxels = voxelise(canonical, config.voxel_size_m).astype(np.float64)
    voxel_view = voxel_views(canonical, object_labels, config.voxel_size_m)
    clock.lap("voxels")
    cameras = (
        np.stack([pose_canonical_camera[:3, :3] @ v.pose_reference_camera[:3, 3] for v in views])
        + pose_canonical_camera[:3, 3]
    )  # (c, 3) camera centres in the canonical frame
    from scipy.spatial import cKDTree

    tree = cKDTree(voxels)
    normals = LazyNormals(
        voxels, config.normal_neighbours, cameras, tree, config.workers, voxel_view
    )
    clock.lap("index")
    depth_views: tuple[DepthView, ...] = ()
    if config.unseen_space == "reject":
        depth_views = tuple(
            DepthView(
                depth=freespace.conservative_depth(
                    freespace.depth_image(view.points, view.intrinsics),
                    config.freespace_window_px,
                    config.no_return_free,
                ),
                pose_camera_frame=invert_rigid(view.pose_reference_camera) @ pose_camera_canonical,
                intrinsics=view.intrinsics,
            )
            for view in views
            if view.intrinsics is not None
        )
        clock.lap("depth")
    table_z = float(-(normal @ centroid + offset))
    return PreparedCloud(
        points=voxels,
        normals=normals,
        tree=tree,
        pose_camera_canonical=pose_camera_canonical,
        table_z=table_z,
        camera=cameras[0].copy(),
        counts={
            "input": len(points),
            "plane_inliers": inliers,
            "above_plane": int(above.sum()),
            "component": len(object_points),
            "voxels": len(voxels),
            **{f"voxels_camera{k + 1}": int((voxel_view == k).sum()) for k in range(len(views))},
        },
        timings=clock.laps,
        cameras=cameras,
        view=voxel_view,
        depth_views=depth_views,
    )


# ---------------------------------------------------------------------------------------------
# 6: single grasps on the cloud
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CloudGrasps:
    """Single grasps found on a cloud, canonical frame.

    poses : (g, 4, 4) float64 — T_canonical_tcp; contact1, contact2 : (g, 3) [m] (voxels);
    normal1, normal2 : (g, 3) outward; n_closing : (g,) int64 voxels in the closing volume;
    counts : how many candidates each filter kept
    """

    poses: np.ndarray
    contact1: np.ndarray
    contact2: np.ndarray
    normal1: np.ndarray
    normal2: np.ndarray
    n_closing: np.ndarray
    occluded: np.ndarray
    counts: dict[str, int]

    def __len__(self) -> int:
        return len(self.poses)


def cone_directions(axis: np.ndarray, cone_tan: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) unit directions uniform in solid angle within the cone atan(γ) about each axis."""
    n = len(axis)
    cos_max = 1.0 / math.sqrt(1.0 + cone_tan**2)
    cos_theta = 1.0 - rng.random(n) * (1.0 - cos_max)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    phi = rng.random(n) * 2.0 * np.pi
    reference = np.where(np.abs(axis[:, 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    u = np.cross(axis, reference)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    return (
        cos_theta[:, None] * axis
        + (sin_theta * np.cos(phi))[:, None] * u
        + (sin_theta * np.sin(phi))[:, None] * v
    )


def draw_seeds(
    points: np.ndarray, n_seeds: int, cell_m: float, rng: np.random.Generator
) -> np.ndarray:
    """(s,) int64 — the voxels the antipodal search starts from, s = min(n_seeds, m).

    cell_m > 0: one random voxel of every occupied cell of a ``cell_m`` grid first (a random
    subset of them when there are more cells than seeds), the rest drawn among the other voxels:
    seeds spread over the object's extent rather than its seen area, so thin legs and rims get
    seeds beside a large seen face. cell_m = 0: uniform over the voxels.
    """
    m = len(points)
    count = min(n_seeds, m)
    if cell_m <= 0.0:
        return rng.choice(m, size=count, replace=False)
    order = rng.permutation(m)
    keys, _, _ = cell_keys(points[order], cell_m)
    _, first = np.unique(keys, return_index=True)
    per_cell = order[first]  # a random voxel of each occupied cell
    if len(per_cell) >= count:
        return rng.choice(per_cell, size=count, replace=False)
    rest = np.setdiff1d(np.arange(m), per_cell)
    return np.concatenate([per_cell, rng.choice(rest, size=count - len(per_cell), replace=False)])


def antipodal_contacts(
    cloud: PreparedCloud, tree, max_width: float, config: SelectConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seed voxels, their partners and the closing rays.

    Each seed casts one ray in the cone about −n1; the first voxel within ``hit_radius_m`` of a
    ray sample is the exit p2, kept when the docs/spec.md §4 cone tests pass with signs. A ray that
    meets no voxel within the max width has an **occluded** exit (index2 = −1), kept when
    ``config.occluded_far_contact``.
    Returns index1 (c,), index2 (c,) (−1: occluded), direction (c, 3) unit, p1 → p2.
    """
    seeds = draw_seeds(cloud.points, config.n_seeds, config.seed_cell_m, rng)
    p1, n1 = cloud.points[seeds], cloud.normals[seeds]
    direction = cone_directions(-n1, config.cone_tan, rng)  # (s, 3)
    steps = np.arange(config.ray_start_m, max_width + 1e-12, config.ray_step_m)  # (t,)
    samples = p1[:, None, :] + steps[None, :, None] * direction[:, None, :]  # (s, t, 3)
    distance, nearest = tree.query(
        samples.reshape(-1, 3),
        k=1,
        distance_upper_bound=config.hit_radius_m,
        workers=config.workers,
    )
    hit = np.isfinite(distance).reshape(len(seeds), len(steps))  # (s, t)
    has_hit = hit.any(axis=1)
    first = np.argmax(hit, axis=1)  # the first sample with a hit: where the ray leaves
    partner = np.where(
        has_hit, nearest.reshape(len(seeds), len(steps))[np.arange(len(seeds)), first], -1
    )
    seen = np.flatnonzero(has_hit)
    chord = cloud.points[partner[seen]] - p1[seen]
    width = np.linalg.norm(chord, axis=1)
    unit = chord / np.maximum(width, 1e-12)[:, None]
    cos_max = 1.0 / math.sqrt(1.0 + config.cone_tan**2)
    antipodal = (
        (width <= max_width)
        & (width >= config.ray_start_m)
        & (np.einsum("ij,ij->i", -n1[seen], unit) >= cos_max)  # enters at p1
        & (np.einsum("ij,ij->i", cloud.normals[partner[seen]], unit) >= cos_max)  # leaves at p2
    )
    keep = np.zeros(len(seeds), dtype=bool)
    keep[seen[antipodal]] = True
    direction[seen[antipodal]] = unit[antipodal]
    if config.occluded_far_contact:
        keep |= ~has_hit
    rows = np.flatnonzero(keep)
    return seeds[rows], partner[rows], direction[rows]


def boxes_hit_points(
    index: CloudIndex, poses: np.ndarray, gripper: Gripper, approach_distance_m: float
) -> np.ndarray:
    """(n,) bool — does any indexed point lie inside any gripper box (swept) at each pose?"""
    hit = np.zeros(len(poses), dtype=bool)
    for box_min, box_max in zip(
        gripper.box_min, gripper.box_max, strict=True
    ):  # the gripper's few boxes
        todo = np.flatnonzero(~hit)
        if len(todo) == 0:
            break
        swept_min = box_min.copy()
        swept_min[2] -= approach_distance_m
        box, _ = index.members(poses[todo], swept_min, box_max, sort=False)
        hit[todo[np.unique(box)]] = True
    return hit


def below_plane(
    poses: np.ndarray, gripper: Gripper, approach_distance_m: float, floor_z: float
) -> np.ndarray:
    """(n,) bool — does any corner of any swept gripper box lie below z = floor_z?"""
    box_min = gripper.box_min.copy()
    box_min[:, 2] -= approach_distance_m
    corners = np.stack(
        [
            np.where(np.array([i, j, h], dtype=bool), gripper.box_max, box_min)
            for i in (0, 1)
            for j in (0, 1)
            for h in (0, 1)
        ],
        axis=1,
    ).reshape(-1, 3)  # (k·8, 3) TCP frame
    z = np.einsum("nj,cj->nc", poses[:, 2, :3], corners) + poses[:, 2, 3][:, None]  # (n, k·8)
    return (z < floor_z).any(axis=1)


def cloud_grasps(
    cloud: PreparedCloud, gripper: Gripper, config: SelectConfig, rng: np.random.Generator
) -> CloudGrasps:
    """Step 6: collision-free antipodal single grasps on the prepared cloud."""
    tree = cloud.tree
    index1, index2, direction = antipodal_contacts(cloud, tree, gripper.max_width_m, config, rng)
    occluded = index2 < 0
    counts = {
        "seeds": min(config.n_seeds, len(cloud.points)),
        "antipodal_seen": int((~occluded).sum()),
        "occluded_exit": int(occluded.sum()),
    }
    if len(index1) > config.max_contact_pairs:  # bound the collision checks
        subset = np.sort(rng.choice(len(index1), size=config.max_contact_pairs, replace=False))
        index1, index2, direction, occluded = (
            index1[subset],
            index2[subset],
            direction[subset],
            occluded[subset],
        )
    p1 = cloud.points[index1]
    n1 = cloud.normals[index1]
    # An occluded exit: the TCP sits occluded_depth_m behind p1 along the ray (p2 mirrored).
    half = gripper.max_width_m / 2.0 - config.finger_clearance_m
    p2 = np.where(
        occluded[:, None], p1 + 2.0 * half * direction, cloud.points[np.maximum(index2, 0)]
    )
    n2 = np.where(
        occluded[:, None],
        n1 - 2.0 * np.einsum("ij,ij->i", n1, direction)[:, None] * direction,
        cloud.normals[np.maximum(index2, 0)],
    )
    c = len(p1)
    empty = CloudGrasps(
        np.zeros((0, 4, 4)),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=bool),
        {**counts, "collision_free": 0, "grasps": 0},
    )
    if c == 0:
        return empty
    axis = (p1 - p2) / np.linalg.norm(p1 - p2, axis=1, keepdims=True)
    approach = approach_directions(axis, config.n_approach, rng.random(c) * 2.0 * np.pi)
    k = config.n_approach
    poses = tcp_poses(
        np.repeat(p1, k, axis=0), np.repeat(p2, k, axis=0), approach.reshape(-1, 3)
    )  # (c·k, 4, 4): contact pair i's approaches at rows i·k … i·k + k − 1
    free = ~below_plane(
        poses, gripper, config.approach_distance_m, cloud.table_z + config.table_clearance_m
    )
    coarse = CloudIndex(cloud.points[first_per_cell(cloud.points, config.coarse_voxel_m)])
    todo = np.flatnonzero(free)
    free[todo] = ~boxes_hit_points(coarse, poses[todo], gripper, config.approach_distance_m)
    todo = np.flatnonzero(free)
    fine = CloudIndex(cloud.points)
    free[todo] = ~boxes_hit_points(fine, poses[todo], gripper, config.approach_distance_m)
    counts["poses_cloud_free"] = int(free.sum())
    counts["freespace_cameras"] = len(cloud.depth_views)
    if cloud.depth_views:  # unseen_space 'reject': nothing of the gripper where no camera saw free
        todo = np.flatnonzero(free)
        samples = freespace.box_samples(
            gripper, config.approach_distance_m, config.freespace_spacing_m
        )
        free[todo] = freespace.boxes_known_free(
            poses[todo], samples, list(cloud.depth_views), config.freespace_margin_m
        )
    counts["poses_known_free"] = int(free.sum())
    free = free.reshape(c, k)
    has_free = free.any(axis=1)
    counts["collision_free"] = int(has_free.sum())
    pair_rows = np.flatnonzero(has_free)
    chosen = pair_rows * k + np.argmax(free[pair_rows], axis=1)  # first free approach
    poses = poses[chosen]
    box, _ = fine.members(poses, gripper.closing_min, gripper.closing_max, sort=False)
    n_closing = np.bincount(box, minlength=len(poses)).astype(np.int64)
    visible = n_closing >= config.min_points
    keep = pair_rows[visible]
    poses, n_closing = poses[visible], n_closing[visible]
    if len(keep) > config.max_grasps:
        subset = np.sort(rng.choice(len(keep), size=config.max_grasps, replace=False))
        keep, poses, n_closing = keep[subset], poses[subset], n_closing[subset]
    counts["grasps"] = len(keep)
    return CloudGrasps(
        poses=poses,
        contact1=p1[keep],
        contact2=p2[keep],
        normal1=n1[keep],
        normal2=n2[keep],
        n_closing=n_closing,
        occluded=occluded[keep],
        counts=counts,
    )


# ---------------------------------------------------------------------------------------------
# 7: pairs
# ---------------------------------------------------------------------------------------------


def candidate_pairs(
    poses: np.ndarray, gripper: Gripper, config: SelectConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Step 7: all unordered pairs (a < b) at ≥ min_pair_distance_m whose grippers (incl.
    approach) do not overlap. poses : (g, 4, 4). Returns index_a, index_b (m,) int64."""
    index_a, index_b = np.triu_indices(len(poses), k=1)
    centres = poses[:, :3, 3]
    far = np.linalg.norm(centres[index_a] - centres[index_b], axis=1) >= config.min_pair_distance_m
    index_a, index_b = index_a[far], index_b[far]
    # Bounding spheres of the swept grippers: pairs farther apart than two radii cannot touch,
    # so the 15-axis box test runs only on the near ones (exact either way).
    box_min = gripper.box_min.min(axis=0) - np.array([0.0, 0.0, config.approach_distance_m])
    box_max = gripper.box_max.max(axis=0)
    local_centre = (box_min + box_max) / 2.0
    radius = float(np.linalg.norm((box_max - box_min) / 2.0))
    spheres = np.einsum("nij,j->ni", poses[:, :3, :3], local_centre) + centres  # (g, 3)
    near = np.linalg.norm(spheres[index_a] - spheres[index_b], axis=1) <= 2.0 * radius
    collide = np.zeros(len(index_a), dtype=bool)
    collide[near] = grippers_collide(
        gripper, poses[index_a[near]], poses[index_b[near]], config.approach_distance_m
    )
    return index_a[~collide].astype(np.int64), index_b[~collide].astype(np.int64)


# ---------------------------------------------------------------------------------------------
# 8: analytic-from-cloud scores
# ---------------------------------------------------------------------------------------------


def cloud_contacts(
    points: np.ndarray,
    normals: np.ndarray | LazyNormals,
    tcp_poses_: np.ndarray,
    max_width: float,
    contact_radius_m: float,
    index: CloudIndex | None = None,
    mirror_unseen: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each grasp's two contacts as a closing gripper would find them on the cloud.

    The finger on +x moves from x = +w/2 towards the centre; its contact is the point of the
    cloud within ``contact_radius_m`` of the closing line (|y|, |z| ≤ r) with the largest
    x > 0, projected onto the line (so a flat face gives the exact line–face intersection);
    likewise the −x finger with the smallest x < 0. Normals are those of the chosen points.
    With ``mirror_unseen``, a side with no point (one camera sees one side of a part) takes the
    mirror image of the other side's contact and normal about the TCP's y–z plane.

    points : (n, 3) — canonical frame cloud; normals : (n, 3) outward unit normals, or any
        object indexed by point indices (``LazyNormals``)
    tcp_poses_ : (g, 4, 4) — T_canonical_tcp
    Returns contact1, contact2 (g, 3) [m], normal1, normal2 (g, 3), found (g,) bool (both
    contacts known; NaN rows where not), mirrored (g,) bool (one contact is a mirror image).
    """
    g = len(tcp_poses_)
    contact = np.full((2, g, 3), np.nan)
    normal = np.full((2, g, 3), np.nan)
    found = np.zeros((2, g), dtype=bool)
    if g == 0 or len(points) == 0:
        return contact[0], contact[1], normal[0], normal[1], np.asarray(found.all(axis=0)), found[0]
    index = CloudIndex(points) if index is None else index
    half = max_width / 2.0
    box, point = index.members(
        tcp_poses_,
        np.array([-half, -contact_radius_m, -contact_radius_m]),
        np.array([half, contact_radius_m, contact_radius_m]),
        sort=False,
    )
    axis = tcp_poses_[:, :3, 0]  # (g, 3) closing axes
    origin = tcp_poses_[:, :3, 3]
    x = np.einsum("ci,ci->c", points[point] - origin[box], axis[box])  # (c,) along the axis
    for side, sign in ((0, 1.0), (1, -1.0)):
        on_side = sign * x > 0.0
        b, p, key = box[on_side], point[on_side], sign * x[on_side]
        order = np.lexsort((key, b))  # by box, then outermost last
        b, p, key = b[order], p[order], key[order]
        last = np.flatnonzero(np.r_[b[1:] != b[:-1], True]) if len(b) else np.zeros(0, int)
        rows = b[last]
        found[side, rows] = True
        contact[side, rows] = origin[rows] + (sign * key[last])[:, None] * axis[rows]
        normal[side, rows] = normals[p[last]]
    mirrored = np.zeros(g, dtype=bool)
    if mirror_unseen:
        for seen, unseen in ((0, 1), (1, 0)):
            rows = np.flatnonzero(found[seen] & ~found[unseen])
            x_seen = np.einsum("ri,ri->r", contact[seen, rows] - origin[rows], axis[rows])
            contact[unseen, rows] = origin[rows] - x_seen[:, None] * axis[rows]
            n = normal[seen, rows]
            normal[unseen, rows] = (
                n - 2.0 * np.einsum("ri,ri->r", n, axis[rows])[:, None] * axis[rows]
            )
            mirrored[rows] = True
            found[unseen, rows] = True
    return contact[0], contact[1], normal[0], normal[1], np.asarray(found.all(axis=0)), mirrored


def analytic_pair_scores(
    points: np.ndarray,
    normals: np.ndarray | LazyNormals,
    tcp_poses_: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    msv_max: float,
    max_width: float = 0.085,
    score: ScoreConfig = ScoreConfig(),
    contact_radius_m: float = SelectConfig.contact_radius_m,
    omega_max: float = SelectConfig.omega_max,
    lambda_eps_m2: float = SelectConfig.lambda_eps_m2,
    mirror_unseen: bool = True,
) -> dict[str, np.ndarray]:
    """The docs/spec.md §5 measures of pairs from the cloud alone ("analytic-from-cloud",
    docs/spec.md §8).

    points : (n, 3) float — the object cloud in the canonical frame [m] (origin = mean of the
        visible object points, z = table normal: ω, σ_m depend on the origin, cos θ_G on z)
    normals : (n, 3) float — outward unit normals of those points (``pca_normals``; on a cloud
        merged from several cameras, orient each point towards its own camera), or an object
        indexed by point indices returning their normals (``LazyNormals``: computed on demand)
    tcp_poses_ : (g, 4, 4) float64 — T_canonical_tcp of the grasps (any source: cloud grasps or
        the dataset's grasps mapped into this frame)
    index_a, index_b : (m,) int — the pairs, rows of tcp_poses_
    msv_max : σ_m normaliser [m] (the training split's max σ_m: checkpoint or pair_scores)
    Contacts: ``cloud_contacts`` (the outermost point within ``contact_radius_m`` of each
    closing half-line, projected onto it); with ``mirror_unseen`` a contact on a side with no
    point is the mirror image of the other (single views; the ``mirrored`` output flags them).

    Returns a dict of (m,) arrays: omega, lambda_min [m²], msv [m], cos_theta_g, q_for, q_dex,
    q_tor, score (α Q_for + β Q_dex + γ_w Q_tor), force_closure (ω < omega_max and λ_min ≥ ε)
    found (both grasps have both contacts) and mirrored; measures are NaN and force_closure False
    where not found.
    """
    points = np.asarray(points, dtype=np.float64)
    tcp_poses_ = np.asarray(tcp_poses_, dtype=np.float64).reshape(-1, 4, 4)
    index_a = np.asarray(index_a, dtype=np.int64)
    index_b = np.asarray(index_b, dtype=np.int64)
    c1, c2, n1, n2, found_grasp, mirrored = cloud_contacts(
        points,
        normals if isinstance(normals, LazyNormals) else np.asarray(normals, dtype=np.float64),
        tcp_poses_,
        max_width,
        contact_radius_m,
        mirror_unseen=mirror_unseen,
    )
    found = found_grasp[index_a] & found_grasp[index_b]
    m = len(index_a)
    out = {
        name: np.full(m, np.nan)
        for name in ("omega", "lambda_min", "msv", "cos_theta_g", "q_for", "q_dex", "q_tor")
    }
    out["score"] = np.full(m, np.nan)
    out["force_closure"] = np.zeros(m, dtype=bool)
    out["found"] = found
    out["mirrored"] = found & (mirrored[index_a] | mirrored[index_b])
    rows = np.flatnonzero(found)
    if len(rows):
        ok = found_grasp
        safe = lambda a: np.where(ok[:, None], a, 0.0)  # noqa: E731 — NaN-free per-grasp input
        wrench = measures.grasp_wrench(safe(c1), safe(c2), safe(n1), safe(n2))  # (g, 6)
        gram = measures.grasp_gram(safe(c1), safe(c2))  # (g, 6, 6)
        a, b = index_a[rows], index_b[rows]
        omega = measures.omega(wrench[a], wrench[b])
        lam, cos = measures.pair_eigen_measures(gram, a, b, PairConfig.eigen_tol)
        msv = measures.msv(lam)
        out["omega"][rows], out["lambda_min"][rows] = omega, lam
        out["msv"][rows], out["cos_theta_g"][rows] = msv, cos
        out["q_for"][rows] = 1.0 - omega
        out["q_dex"][rows] = msv / msv_max
        out["q_tor"][rows] = cos
        out["score"][rows] = (
            score.alpha * (1.0 - omega) + score.beta * msv / msv_max + score.gamma_w * cos
        )
        out["force_closure"][rows] = (omega < omega_max) & (lam >= lambda_eps_m2)
    return out


def centre_of_mass(points: np.ndarray, estimate: str) -> np.ndarray:
    """(3,) The object's centre of mass estimated from its cloud (canonical frame, z = the table's
    normal) [m], by ``SelectConfig.cloud_lift_com`` (the lift check's) or ``payload_com``
    (analytic_payload's): 'points_mean' the origin (the points' mean), 'hull_xy' the convex
    hull's volume centroid in x, y and the points' mean height — the origin where the hull is
    degenerate (flat or too few points)."""
    centre = np.zeros(3)
    if estimate == "hull_xy":
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(points, qhull_options="Qt Pp")  # Pp: no precision notes on stderr
        except (QhullError, ValueError):
            return centre
        apex = points[hull.vertices].mean(axis=0)  # tetrahedra from an interior point
        tri = points[hull.simplices]  # (f, 3, 3)
        volume = np.abs(
            np.einsum("ij,ij->i", tri[:, 0] - apex, np.cross(tri[:, 1] - apex, tri[:, 2] - apex))
        )
        if volume.sum() > 0:
            centroids = (tri.sum(axis=1) + apex) / 4.0
            centre[:2] = (volume @ centroids)[:2] / volume.sum()
        centre[2] = points[:, 2].mean()
    return centre


def analytic_pair_payload(
    points: np.ndarray,
    normals: np.ndarray | LazyNormals,
    tcp_poses_: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    eligible: np.ndarray,
    physics: PhysicsConfig,
    n_exact: int,
    max_width: float = 0.085,
    contact_radius_m: float = SelectConfig.contact_radius_m,
    centre: np.ndarray | None = None,
) -> np.ndarray:
    """Force-optimised payload of pairs from the cloud alone ("analytic payload from cloud").

    The contacts and normals of ``cloud_contacts`` (mirrored where one side is unseen), about
    ``centre`` (3,), the cloud's estimate of the centre of mass (``centre_of_mass``; None: the
    canonical origin, the centroid of the visible points), with gravity along −z (the table
    normal). Among the ``eligible`` pairs (m,) bool
    (e.g. force closure on the cloud), the ``n_exact`` of lowest certified lower bound on the
    peak force (``physics.payload.screen_lower``, vectorised) are solved exactly
    (``solve_payload``). Returns (m,) max payload [kg], NaN for the pairs not solved.
    """
    from da2_tasks.physics import payload

    index_a = np.asarray(index_a, dtype=np.int64)
    index_b = np.asarray(index_b, dtype=np.int64)
    out = np.full(len(index_a), np.nan)
    c1, c2, n1, n2, found, _ = cloud_contacts(
        np.asarray(points, dtype=np.float64), normals, tcp_poses_, max_width, contact_radius_m
    )
    rows = np.flatnonzero(eligible & found[index_a] & found[index_b])
    if len(rows) == 0:
        return out
    contacts, contact_normals = pair_contacts(c1, c2, n1, n2, index_a[rows], index_b[rows])
    if centre is not None:
        contacts = contacts - np.asarray(centre, dtype=np.float64)
    lower = payload.screen_lower(contacts, contact_normals, physics)  # (r,) N/kg
    best = np.argsort(lower, kind="stable")[:n_exact]
    exact = payload.solve_payload(contacts[best], contact_normals[best], physics)
    out[rows[best]] = exact.max_payload_kg
    return out

"""Collision queries: gripper–object (rays, containment, FCL) and gripper–gripper (boxes).

An oriented box is a centre (3,), a rotation (3, 3) whose columns are the box axes in the
common frame, and half extents (3,) along those axes [m]. The gripper's boxes at a pose share
the pose's rotation (``Gripper.boxes_at``).

Gripper–object collision (``MeshCollider``) is a cascade, because it dominates sampling (most
antipodal pairs collide at every approach): (1) rays along segments inside each swept gripper
box — any surface hit proves a collision; (2) containment of one point per box (FCL misses a
box wholly inside a closed mesh); (3) exact FCL box–mesh tests for the few poses left.
"""

from __future__ import annotations

import threading
import warnings
from typing import Any

import numpy as np
import trimesh

from da2_tasks.grasps.gripper import Gripper

KERNEL_VERSION = "geometry-1"  # bump when box overlap or gripper collisions change their answers


class SlowRayEngineWarning(RuntimeWarning):
    """trimesh fell back to its pure-numpy ray engine (embreex missing): ~100× slower."""


PARALLEL_EPS = 1e-9  # added to |R_ij|: keeps near-parallel edge axes (a×b ≈ 0) from separating
_NEXT = np.array([1, 2, 0])  # (i + 1) mod 3
_PREV = np.array([2, 0, 1])  # (i + 2) mod 3


def obb_overlap(
    centres_a: np.ndarray,
    rot_a: np.ndarray,
    half_a: np.ndarray,
    centres_b: np.ndarray,
    rot_b: np.ndarray,
    half_b: np.ndarray,
    eps: float = PARALLEL_EPS,
) -> np.ndarray:
    """Separating-axis test (15 axes) between batches of oriented boxes, with broadcasting.

    centres_a, centres_b : (..., 3) float64 — box centres [m]
    rot_a, rot_b : (..., 3, 3) float64 — rotations, columns = box axes
    half_a, half_b : (..., 3) float64 — half extents [m]
    eps : slack added to |R_ij| (Gottschalk et al.'s guard for near-parallel edges)
    Returns (...) bool — True where the boxes intersect (touching counts as intersecting).

    Leading dimensions broadcast, so a rotation of shape (n, 1, 1, 3, 3) against centres of
    shape (n, k, k, 3) computes each pose pair's relative rotation once.
    """
    rotation = np.matmul(np.swapaxes(rot_a, -1, -2), rot_b)  # (..., 3, 3): R_ij = a_i · b_j
    abs_rotation = np.abs(rotation) + eps
    offset = np.matmul(np.swapaxes(rot_a, -1, -2), (centres_b - centres_a)[..., None])[..., 0]
    half_a = np.asarray(half_a)
    half_b = np.asarray(half_b)

    # Axes of A: |t_i| > a_i + Σ_j b_j |R_ij|.
    radius_b_on_a = np.matmul(abs_rotation, half_b[..., None])[..., 0]
    separated = np.any(np.abs(offset) > half_a + radius_b_on_a, axis=-1)
    # Axes of B: |(Rᵀ t)_j| > Σ_i a_i |R_ij| + b_j.
    offset_on_b = np.matmul(np.swapaxes(rotation, -1, -2), offset[..., None])[..., 0]
    radius_a_on_b = np.matmul(np.swapaxes(abs_rotation, -1, -2), half_a[..., None])[..., 0]
    separated |= np.any(np.abs(offset_on_b) > radius_a_on_b + half_b, axis=-1)
    # Edge–edge axes a_i × b_j, (i, j) on the last two dimensions of shape (3, 3).
    centre_gap = np.abs(
        offset[..., _PREV, None] * rotation[..., _NEXT, :]
        - offset[..., _NEXT, None] * rotation[..., _PREV, :]
    )
    radius = (
        half_a[..., _NEXT, None] * abs_rotation[..., _PREV, :]
        + half_a[..., _PREV, None] * abs_rotation[..., _NEXT, :]
        + half_b[..., None, _NEXT] * abs_rotation[..., :, _PREV]
        + half_b[..., None, _PREV] * abs_rotation[..., :, _NEXT]
    )
    separated |= np.any(centre_gap > radius, axis=(-2, -1))
    return ~separated


def grippers_collide(
    gripper: Gripper,
    poses_a: np.ndarray,
    poses_b: np.ndarray,
    approach_distance_m: float,
    gripper_b: Gripper | None = None,
) -> np.ndarray:
    """Do two grippers (all boxes, each swept along its approach) intersect each other?

    gripper : arm A's gripper (at poses_a), and arm B's unless ``gripper_b`` is given
    poses_a, poses_b : (n, 4, 4) float64 — T_object_tcp of the two arms
    approach_distance_m : back-off along −z swept by every box [m]
    gripper_b : arm B's gripper at poses_b when it is another (mixed pairs)
    Returns (n,) bool — True where any box of a overlaps any box of b.
    """
    poses_a = np.asarray(poses_a, dtype=np.float64)
    poses_b = np.asarray(poses_b, dtype=np.float64)
    if len(poses_a) == 0:
        return np.zeros(0, dtype=bool)
    other = gripper if gripper_b is None else gripper_b
    centres_a, rot_a, half_a = gripper.boxes_at(poses_a, approach_distance_m)  # (n, k, 3)
    centres_b, rot_b, half_b = other.boxes_at(poses_b, approach_distance_m)  # (n, l, 3)
    overlap = obb_overlap(
        centres_a[:, :, None],  # (n, k, 1, 3): box of a on axis 1
        rot_a[:, None, None],  # (n, 1, 1, 3, 3)
        half_a[:, None],  # (k, 1, 3)
        centres_b[:, None, :],  # (n, 1, l, 3): box of b on axis 2
        rot_b[:, None, None],
        half_b[None, :],  # (1, l, 3)
    )  # (n, k, l)
    return np.asarray(overlap.any(axis=(1, 2)))


# --------------------------------------------------------------------------- ray engine


def ray_engine(mesh: trimesh.Trimesh) -> Any:
    """The mesh's ray intersector, asserting it is embree (warns loudly when it is not)."""
    engine = mesh.ray
    if "embree" not in type(engine).__module__:
        warnings.warn(
            f"trimesh ray engine is {type(engine).__module__}, not embree: install embreex "
            "(pinned in requirements.lock); sampling will be ~100x slower",
            SlowRayEngineWarning,
            stacklevel=2,
        )
    return engine


TRIMESH_VERSION = "5.2.4"  # the trimesh whose private embree scene ``embree_scene`` reads


def embree_scene(engine: Any) -> Any:
    """trimesh's scaled embree scene behind a ray engine: the one reach into trimesh's privates.

    ``engine._scene`` (trimesh.ray.ray_pyembree.RayMeshIntersector) answers hit distances and
    occlusion directly; trimesh's public ``intersects_id`` recomputes every location by
    plane–line intersection, which costs more than the rays themselves. trimesh is pinned
    (``TRIMESH_VERSION``); tests/test_collision.py fails on an upgrade until this is re-checked
    against the public API.
    """
    return engine._scene


def first_hits(
    engine: Any, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray: (face index (n,) int64, −1 for a miss; location (n, 3)).

    Hit distances come straight from embree (``embree_scene``), in the scene's scaled units.
    """
    if len(origins) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    scene = embree_scene(engine)
    result = scene.run(origins, directions.astype(np.float32), output=1)
    faces = result["primID"].astype(np.int64)
    distance = result["tfar"].astype(np.float64) / scene.scale
    locations = origins + directions * np.where(faces >= 0, distance, np.nan)[:, None]
    return faces, locations


def segments_hit(
    engine: Any, starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """Does each segment (start, unit direction, length) cross the mesh surface? (n,) bool.

    One embree occlusion query per segment (any hit within the length; no location needed).
    """
    scene = embree_scene(engine)
    occluded = scene.run(
        starts,
        directions.astype(np.float32),
        dists=(lengths * scene.scale).astype(np.float32),
        query="OCCLUDED",
    )
    return np.asarray(occluded) == 0


# --------------------------------------------------------------------------- mesh collider


class MeshCollider:
    """Exact gripper–object collision queries for one mesh.

    The FCL BVH is built once per mesh per process (building it from Python is slow, and FCL
    objects cannot be pickled, so workers build their own); box objects are made per query.
    """

    def __init__(self, mesh: trimesh.Trimesh, gripper: Gripper, approach_distance_m: float):
        import fcl

        self.mesh = mesh
        self.engine = ray_engine(mesh)
        self.gripper = gripper
        self.approach_distance_m = approach_distance_m
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces))
        bvh.endModel()
        self._mesh_object = fcl.CollisionObject(bvh, fcl.Transform())
        self._lock = threading.Lock()
        centres, half = gripper.boxes(approach_distance_m)
        self._stages = _segment_stages(centres, half)
        self.n_fcl_queries = 0

    def collides(self, poses: np.ndarray) -> np.ndarray:
        """Does the gripper at each pose, swept back along −z, touch the object? (n,) bool."""
        n = len(poses)
        colliding = np.zeros(n, dtype=bool)
        if n == 0:
            return colliding
        rotations = poses[:, :3, :3]
        translations = poses[:, :3, 3]
        # (1) ray pre-filter, cheapest segments first, only on poses not yet proven colliding
        for starts_local, directions_local, lengths in self._stages:
            todo = np.flatnonzero(~colliding)
            if len(todo) == 0:
                return colliding
            rot_t = rotations[todo].transpose(0, 2, 1)
            starts = np.matmul(starts_local, rot_t) + translations[todo, None]  # (n, s, 3)
            directions = np.matmul(directions_local, rot_t)  # (n, s, 3), unit
            hit = segments_hit(
                self.engine,
                starts.reshape(-1, 3),
                directions.reshape(-1, 3),
                np.tile(lengths, len(todo)),
            )
            colliding[todo] = hit.reshape(len(todo), -1).any(axis=1)
        # (2) containment: a box with no surface crossing is wholly inside or wholly outside
        todo = np.flatnonzero(~colliding)
        if len(todo) == 0:
            return colliding
        centres, _, _ = self.gripper.boxes_at(poses[todo], self.approach_distance_m)
        inside = self.mesh.ray.contains_points(centres.reshape(-1, 3)).reshape(len(todo), -1)
        colliding[todo] = inside.any(axis=1)
        # (3) exact FCL on what is left
        todo = todo[~colliding[todo]]
        colliding[todo] = self.exact_collides(poses[todo])
        return colliding

    def exact_collides(self, poses: np.ndarray) -> np.ndarray:
        """FCL box–mesh tests alone (the cascade's last stage; also the baseline of tests and
        benchmarks). Misses a box wholly inside a closed mesh: ``collides`` checks that first.
        (n,) bool."""
        import fcl

        centres, rotations, half = self.gripper.boxes_at(poses, self.approach_distance_m)
        boxes = [fcl.CollisionObject(fcl.Box(*(2 * h))) for h in half]
        request = fcl.CollisionRequest()
        result = np.zeros(len(poses), dtype=bool)
        with self._lock:
            self.n_fcl_queries += len(poses)
            # FCL's API is one query per object pair: this loop runs only over the few poses
            # the ray pre-filter could not decide.
            for i in range(len(poses)):
                for k, box in enumerate(boxes):
                    box.setTransform(fcl.Transform(rotations[i], centres[i, k]))
                    if fcl.collide(box, self._mesh_object, request, fcl.CollisionResult()):
                        result[i] = True
                        break
        return result


Segments = tuple[np.ndarray, np.ndarray, np.ndarray]  # starts (s, 3), unit directions, lengths


def _segment_stages(centres: np.ndarray, half: np.ndarray) -> list[Segments]:
    """Segments inside each box (TCP frame), in stages of increasing cost.

    Stage 1: the largest box's (the palm's) z axis (along the approach) and x axis (across the
    closing direction: it crosses a wall or slab the palm would sit in); stage 2: the other
    boxes' z axes; stage 3: the 4 body diagonals of every box; stage 4: the remaining x and y
    axes. Measured: most colliding poses are decided by stage 1.
    Returns [(starts (s, 3), unit directions (s, 3), lengths (s,))].
    """

    def segments(starts: np.ndarray, ends: np.ndarray) -> Segments:
        vector = ends - starts
        length = np.linalg.norm(vector, axis=1)
        return starts, vector / length[:, None], length

    unit = np.eye(3)
    largest = int(np.argmax(np.prod(half, axis=1)))
    others = np.arange(len(centres)) != largest
    big = slice(largest, largest + 1)
    stage1 = [
        (centres[big] - half[big] * unit[2], centres[big] + half[big] * unit[2]),
        (centres[big] - half[big] * unit[0], centres[big] + half[big] * unit[0]),
    ]
    stage2 = [(centres[others] - half[others] * unit[2], centres[others] + half[others] * unit[2])]
    signs = np.array([[1, 1, 1], [1, -1, 1], [-1, 1, 1], [-1, -1, 1]], dtype=np.float64)
    stage3 = [
        (
            (centres[:, None] - half[:, None] * signs).reshape(-1, 3),
            (centres[:, None] + half[:, None] * signs).reshape(-1, 3),
        )
    ]
    stage4 = [
        (centres[others] - half[others] * unit[0], centres[others] + half[others] * unit[0]),
        (centres - half * unit[1], centres + half * unit[1]),
    ]
    stages = []
    for parts in (stage1, stage2, stage3, stage4):
        starts = np.concatenate([p[0] for p in parts])
        ends = np.concatenate([p[1] for p in parts])
        stages.append(segments(starts, ends))
    return stages


# Meshes whose FCL model a process keeps (oldest dropped first): bounds a long-lived worker's
# memory (one BVH of a 10⁵-face mesh is tens of MB) while a task's object stays cached.
COLLIDER_CACHE_SIZE = 8
_COLLIDERS: dict[tuple[str, str, str, float], MeshCollider] = {}
_COLLIDERS_LOCK = threading.Lock()


def collider_for(
    key: str, mesh: trimesh.Trimesh, gripper: Gripper, approach_distance_m: float
) -> MeshCollider:
    """The process's MeshCollider for a mesh (keyed by its content hash) and gripper (by its
    file's content hash: two files may share a name), built on first use."""
    cache_key = (key, gripper.name, gripper.sha256, approach_distance_m)
    with _COLLIDERS_LOCK:
        collider = _COLLIDERS.get(cache_key)
        if collider is None:
            if len(_COLLIDERS) >= COLLIDER_CACHE_SIZE:
                _COLLIDERS.pop(next(iter(_COLLIDERS)))
            collider = _COLLIDERS[cache_key] = MeshCollider(mesh, gripper, approach_distance_m)
    return collider

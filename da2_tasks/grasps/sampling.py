"""Block antipodal sampling of collision-free single grasps (SPEC §4, paper §III-B).

Per round, all blocks are sampled together in one vectorised batch: first contacts are drawn
area-uniformly over the surface and binned into the i×i×i blocks of the bounding box; blocks
whose quota is met drop their points. Each first contact p1 casts a ray inside its friction cone;
the first exit hit is p2. Antipodal contact pairs get ``n_approach`` approach directions, and the
first pose whose gripper is free of the object at the pose and along the approach becomes a grasp.

Collision checking dominates (most antipodal pairs collide at every approach), so it is a
cascade: (1) rays along segments inside each swept gripper box — any surface hit proves a
collision; (2) containment of one point per box (FCL misses a box wholly inside a closed mesh);
(3) exact FCL box–mesh tests for the few poses left.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from da2_tasks.config import SamplingConfig
from da2_tasks.grasps.gripper import Gripper, approach_directions, tcp_poses

log = logging.getLogger(__name__)

KERNEL_VERSION = "sampling-3"  # bump when sampled grasps change


class SlowRayEngineWarning(RuntimeWarning):
    """trimesh fell back to its pure-numpy ray engine (embreex missing): ~100× slower."""


@dataclass(frozen=True)
class GraspSamples:
    """Collision-free single grasps of one object (object frame).

    poses : (g, 4, 4) float64 — T_object_tcp
    contact1, contact2, normal1, normal2 : (g, 3) float64 — contacts [m], outward unit normals
    block_id : (g,) int16 — block of contact1; approach_index : (g,) int8
    stats : counters of the sampler (GRASP_STATS columns)
    """

    poses: np.ndarray
    contact1: np.ndarray
    contact2: np.ndarray
    normal1: np.ndarray
    normal2: np.ndarray
    block_id: np.ndarray
    approach_index: np.ndarray
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def width_m(self) -> np.ndarray:
        return np.linalg.norm(self.contact1 - self.contact2, axis=1)


# --------------------------------------------------------------------------- ray engine


def ray_engine(mesh):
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


def first_hits(engine, origins: np.ndarray, directions: np.ndarray):
    """First hit of each ray: (face index (n,) int64, −1 for a miss; location (n, 3)).

    Calls embree through trimesh's scaled scene (``engine._scene``, trimesh pinned) for the hit
    distance directly: trimesh's own ``intersects_id`` recomputes locations by plane–line
    intersection, which cost more than the rays themselves.
    """
    if len(origins) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    scene = engine._scene
    result = scene.run(origins, directions.astype(np.float32), output=1)
    faces = result["primID"].astype(np.int64)
    distance = result["tfar"].astype(np.float64) / scene.scale
    locations = origins + directions * np.where(faces >= 0, distance, np.nan)[:, None]
    return faces, locations


def segments_hit(
    engine, starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """Does each segment (start, unit direction, length) cross the mesh surface? (n,) bool.

    One embree occlusion query per segment (any hit within the length; no location needed).
    """
    scene = engine._scene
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

    def __init__(self, mesh, gripper: Gripper, approach_distance_m: float):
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
        centres, _, half = self.gripper.boxes_at(poses[todo], self.approach_distance_m)
        inside = self.mesh.ray.contains_points(centres.reshape(-1, 3)).reshape(len(todo), -1)
        colliding[todo] = inside.any(axis=1)
        # (3) exact FCL on what is left
        todo = todo[~colliding[todo]]
        colliding[todo] = self._fcl_collides(poses[todo])
        return colliding

    def _fcl_collides(self, poses: np.ndarray) -> np.ndarray:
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


def _segment_stages(centres: np.ndarray, half: np.ndarray):
    """Segments inside each box (TCP frame), in stages of increasing cost.

    Stage 1: the largest box's (the palm's) z axis (along the approach) and x axis (across the
    closing direction: it crosses a wall or slab the palm would sit in); stage 2: the other
    boxes' z axes; stage 3: the 4 body diagonals of every box; stage 4: the remaining x and y
    axes. Measured: most colliding poses are decided by stage 1.
    Returns [(starts (s, 3), unit directions (s, 3), lengths (s,))].
    """

    def segments(starts, ends):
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


_COLLIDERS: dict[tuple, MeshCollider] = {}
_COLLIDERS_LOCK = threading.Lock()


def collider_for(key: str, mesh, gripper: Gripper, approach_distance_m: float) -> MeshCollider:
    """The process's MeshCollider for a mesh (keyed by its content hash), built on first use."""
    cache_key = (key, gripper.name, approach_distance_m)
    with _COLLIDERS_LOCK:
        collider = _COLLIDERS.get(cache_key)
        if collider is None:
            if len(_COLLIDERS) >= 8:  # bound memory in long-lived workers
                _COLLIDERS.pop(next(iter(_COLLIDERS)))
            collider = _COLLIDERS[cache_key] = MeshCollider(mesh, gripper, approach_distance_m)
    return collider


# --------------------------------------------------------------------------- sampling kernels


def sample_surface(mesh, count: int, rng: np.random.Generator):
    """Area-uniform surface points: (points (n, 3), face index (n,))."""
    areas = mesh.area_faces
    cumulative = np.cumsum(areas)
    faces = np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right")
    faces = np.minimum(faces, len(areas) - 1)
    triangles = mesh.triangles[faces]  # (n, 3, 3)
    r1 = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    weights = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)  # (n, 3)
    return np.einsum("nk,nki->ni", weights, triangles), faces


class BlockSurface:
    """Area-uniform sampling of the surface inside each block.

    Faces whose bounding box meets a block are that block's candidates; points are drawn on
    them area-uniformly and those outside the block rejected, which is exactly area-uniform
    on the part of the surface inside the block, and costs work only where points are needed.
    """

    def __init__(self, mesh, bounds: np.ndarray, blocks_per_axis: int):
        self.mesh = mesh
        self.bounds = bounds
        self.blocks_per_axis = blocks_per_axis
        triangles = mesh.triangles
        lo, hi = triangles.min(axis=1), triangles.max(axis=1)  # (f, 3)
        size = (bounds[1] - bounds[0]) / blocks_per_axis
        grid = np.stack(np.meshgrid(*[np.arange(blocks_per_axis)] * 3, indexing="ij"), -1).reshape(
            -1, 3
        )
        block_lo = bounds[0] + grid * size  # (b, 3), x-major like block_index
        block_hi = block_lo + size
        overlap = np.all(lo[None] <= block_hi[:, None] + 1e-12, axis=2) & np.all(
            hi[None] >= block_lo[:, None] - 1e-12, axis=2
        )  # (b, f)
        areas = mesh.area_faces
        self.faces = [np.flatnonzero(row) for row in overlap]
        self.cumulative = [np.cumsum(areas[f]) for f in self.faces]
        self.acceptance = np.ones(len(self.faces))  # running estimate of in-block fraction

    def sample(self, needed: np.ndarray, rng: np.random.Generator, max_tries: int = 4):
        """Up to ``needed[b]`` points in each block b: (points (n, 3), faces (n,), blocks (n,))."""
        points, faces, blocks = [], [], []
        triangles = self.mesh.triangles
        for block in np.flatnonzero(needed > 0):  # a loop over blocks (i³), not over points
            candidates, cumulative = self.faces[block], self.cumulative[block]
            if len(candidates) == 0:
                continue
            got = 0
            for _ in range(max_tries):
                want = int(needed[block]) - got
                if want <= 0:
                    break
                draw = int(np.ceil(want / max(self.acceptance[block], 0.02) * 1.1)) + 8
                pick = np.searchsorted(cumulative, rng.random(draw) * cumulative[-1], side="right")
                face = candidates[np.minimum(pick, len(candidates) - 1)]
                r1, r2 = np.sqrt(rng.random(draw)), rng.random(draw)
                weights = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)
                point = np.einsum("nk,nki->ni", weights, triangles[face])
                inside = block_index(point, self.bounds, self.blocks_per_axis) == block
                self.acceptance[block] = max(inside.mean(), 1e-3)
                point, face = point[inside][:want], face[inside][:want]
                points.append(point)
                faces.append(face)
                blocks.append(np.full(len(point), block, dtype=np.int64))
                got += len(point)
        if not points:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(points), np.concatenate(faces), np.concatenate(blocks)


def block_index(points: np.ndarray, bounds: np.ndarray, blocks_per_axis: int) -> np.ndarray:
    """Block of each point in the i×i×i grid over ``bounds`` (x-major ids), (n,) int64."""
    size = (bounds[1] - bounds[0]) / blocks_per_axis
    cell = np.floor((points - bounds[0]) / np.where(size > 0, size, 1.0)).astype(np.int64)
    cell = np.clip(cell, 0, blocks_per_axis - 1)
    return (cell[:, 0] * blocks_per_axis + cell[:, 1]) * blocks_per_axis + cell[:, 2]


def cone_directions(axis: np.ndarray, cone_tan: float, rng: np.random.Generator) -> np.ndarray:
    """Unit directions uniform in solid angle within the cone of half-angle atan(γ) about axis."""
    n = len(axis)
    cos_max = 1.0 / math.sqrt(1.0 + cone_tan**2)
    cos_theta = 1.0 - rng.random(n) * (1.0 - cos_max)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    phi = rng.random(n) * 2 * np.pi
    reference = np.where(np.abs(axis[:, 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    u = np.cross(axis, reference)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    return (
        cos_theta[:, None] * axis
        + (sin_theta * np.cos(phi))[:, None] * u
        + (sin_theta * np.sin(phi))[:, None] * v
    )


def antipodal_contacts(mesh, engine, p1, face1, config: SamplingConfig, max_width: float, rng):
    """Second contacts by friction-cone rays, and the antipodal test with signs.

    Returns (keep index into p1 (m,), p2 (m, 3), n1 (m, 3), n2 (m, 3)).
    """
    normals = mesh.face_normals
    n1 = normals[face1]
    direction = cone_directions(-n1, config.cone_tan, rng)
    origins = p1 + direction * config.ray_offset_m
    face2, p2 = first_hits(engine, origins, direction)
    # Meshes with internal faces: pass through entry faces and cast again, within max_width.
    for _ in range(config.max_internal_passes):
        entry = face2 >= 0
        entry[entry] = np.einsum("ij,ij->i", normals[face2[entry]], direction[entry]) < 0
        entry &= np.linalg.norm(np.where(entry[:, None], p2, p1) - p1, axis=1) <= max_width
        if not entry.any():
            break
        retry = np.flatnonzero(entry)
        f, loc = first_hits(
            engine, p2[retry] + direction[retry] * config.ray_offset_m, direction[retry]
        )
        face2[retry], p2[retry] = f, loc
    hit = np.flatnonzero(face2 >= 0)
    p1, n1, p2, face2 = p1[hit], n1[hit], p2[hit], face2[hit]
    n2 = normals[face2]
    chord = p2 - p1
    width = np.linalg.norm(chord, axis=1)
    unit = chord / np.maximum(width, 1e-12)[:, None]
    cos_max = 1.0 / math.sqrt(1.0 + config.cone_tan**2)
    keep = (
        (width <= max_width)
        & (width > config.ray_offset_m)
        & (np.einsum("ij,ij->i", -n1, unit) >= cos_max)  # the line enters the material at p1
        & (np.einsum("ij,ij->i", n2, unit) >= cos_max)  # ... and leaves it at p2
    )
    return hit[keep], p2[keep], n1[keep], n2[keep]


def first_free_approach(collider: MeshCollider, p1, p2, n_approach: int, rng):
    """For each contact pair, the first collision-free of n_approach evenly spaced approaches.

    Returns (pose (m, 4, 4) with NaN rows where none is free, approach index (m,) with −1).
    """
    m = len(p1)
    axis = (p1 - p2) / np.linalg.norm(p1 - p2, axis=1, keepdims=True)
    approaches = approach_directions(axis, n_approach, rng.random(m) * 2 * np.pi)  # (m, k, 3)
    found = np.full(m, -1, dtype=np.int64)
    poses = np.full((m, 4, 4), np.nan)
    for k in range(n_approach):  # loop over approach index; vectorised over contact pairs
        todo = np.flatnonzero(found < 0)
        if len(todo) == 0:
            break
        candidate = tcp_poses(p1[todo], p2[todo], approaches[todo, k])
        free = ~collider.collides(candidate)
        found[todo[free]] = k
        poses[todo[free]] = candidate[free]
    return poses, found


def _dedup(centres, axes, kept_centres, kept_axes, radius, max_angle):
    """Mask of new grasps that are not near-duplicates of kept ones nor of earlier new ones."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(centres), dtype=bool)
    cos_max = math.cos(max_angle)
    if len(kept_centres):
        tree = cKDTree(kept_centres)
        pairs = tree.query_ball_point(centres, r=radius, return_sorted=False)
        lengths = np.fromiter((len(p) for p in pairs), dtype=np.int64, count=len(pairs))
        if lengths.any():
            rows = np.repeat(np.arange(len(centres)), lengths)
            cols = np.concatenate([np.asarray(p, dtype=np.int64) for p in pairs if len(p)])
            similar = np.abs(np.einsum("ij,ij->i", axes[rows], kept_axes[cols])) >= cos_max
            keep[rows[similar]] = False
    within = cKDTree(centres).query_pairs(r=radius, output_type="ndarray")  # (p, 2), i < j
    if len(within):
        similar = np.abs(np.einsum("ij,ij->i", axes[within[:, 0]], axes[within[:, 1]])) >= cos_max
        # A later grasp yields to an earlier similar one (vectorised; may over-prune chains).
        keep[within[similar, 1]] = False
    return keep


def sample_grasps(
    mesh, config: SamplingConfig, gripper: Gripper, rng: np.random.Generator, mesh_key: str = ""
) -> GraspSamples:
    """Block antipodal sampling of up to ``config.target_grasps`` collision-free grasps.

    mesh : trimesh.Trimesh in the object frame [m]
    mesh_key : content hash used to reuse this process's FCL model of the mesh
    """
    started = time.perf_counter()
    engine = ray_engine(mesh)
    collider = collider_for(mesh_key or str(id(mesh)), mesh, gripper, config.approach_distance_m)
    fcl_before = collider.n_fcl_queries
    n_blocks = config.blocks_per_axis**3
    bounds = np.asarray(mesh.bounds, dtype=np.float64)
    target = config.target_grasps

    # Area share of each block, estimated from a uniform surface sample.
    estimate, _ = sample_surface(mesh, config.area_estimate_points, rng)
    share = np.bincount(block_index(estimate, bounds, config.blocks_per_axis), minlength=n_blocks)
    share = share / share.sum()
    quota = np.ceil(target * share).astype(np.int64)  # (n_blocks,)

    block_surface = BlockSurface(mesh, bounds, config.blocks_per_axis)
    kept: dict[str, list[np.ndarray]] = {
        k: [] for k in ("pose", "p1", "p2", "n1", "n2", "block", "k")
    }
    count = np.zeros(n_blocks, dtype=np.int64)  # grasps kept per block
    tried = np.zeros(n_blocks, dtype=np.int64)  # first contacts processed per block
    found = np.zeros(n_blocks, dtype=np.int64)  # collision-free contact pairs per block
    stats = dict(n_points=0, n_antipodal=0, n_collision_free=0, rounds=0)

    def one_round(active_quota: np.ndarray, pooled: int | None = None) -> None:
        """One sampling round; ``pooled`` (top-up) keeps up to that many new grasps in all,
        in order of discovery, instead of capping each block at its quota."""
        # Points each block needs, from its observed yield (a prior before it has one), so
        # that blocks are not over-sampled: every surplus grasp costs exact FCL checks.
        missing = np.clip(active_quota - count, 0, None)
        yield_rate = np.where(tried > 0, (found + 1) / (tried + 1), config.prior_yield)
        needed = np.ceil(missing / yield_rate * config.oversample).astype(np.int64)
        needed = np.minimum(needed, config.max_points_per_block_round)
        needed[(found == 0) & (tried >= config.barren_points)] = 0  # barren: leave to top-up
        points, faces, blocks = block_surface.sample(needed, rng)
        np.add.at(tried, blocks, 1)
        stats["n_points"] += len(points)
        index, p2, n1, n2 = antipodal_contacts(
            mesh, engine, points, faces, config, gripper.max_width_m, rng
        )
        stats["n_antipodal"] += len(index)
        p1, blocks = points[index], blocks[index]
        poses, approach = first_free_approach(collider, p1, p2, config.n_approach, rng)
        free = approach >= 0
        stats["n_collision_free"] += int(free.sum())
        p1, p2, n1, n2, blocks, poses, approach = (
            a[free] for a in (p1, p2, n1, n2, blocks, poses, approach)
        )
        np.add.at(found, blocks, 1)
        kept_poses = np.concatenate(kept["pose"]) if kept["pose"] else np.zeros((0, 4, 4))
        unique = _dedup(
            poses[:, :3, 3],
            poses[:, :3, 0],
            kept_poses[:, :3, 3],
            kept_poses[:, :3, 0],
            config.dedup_center_m,
            config.dedup_axis_rad,
        )
        order = np.flatnonzero(unique)
        # Fill each block up to its quota, in order of discovery.
        rank = _rank_within(blocks[order])
        if pooled is None:
            order = order[rank < (active_quota - count)[blocks[order]]]
        else:
            order = order[:pooled]
        for name, array in zip(kept, (poses, p1, p2, n1, n2, blocks, approach)):
            kept[name].append(array[order])
        np.add.at(count, blocks[order], 1)

    for _ in range(config.max_rounds):
        barren = (found == 0) & (tried >= config.barren_points)
        if ((count >= quota) | barren).all():
            break
        stats["rounds"] += 1
        one_round(quota)
    # Top-up: the barren blocks' remaining quota goes to the blocks that produced grasps.
    shortfall = target - int(count.sum())
    productive = count > 0
    if shortfall > 0 and productive.any():
        stats["rounds"] += 1
        extra = np.zeros(n_blocks, dtype=np.int64)
        extra[productive] = np.ceil(shortfall * share[productive] / share[productive].sum())
        one_round(count + extra, pooled=shortfall)

    arrays = {name: (np.concatenate(v) if v else None) for name, v in kept.items()}
    n = 0 if arrays["pose"] is None else len(arrays["pose"])
    order = np.arange(min(n, target))
    if n == 0:
        arrays = {
            "pose": np.zeros((0, 4, 4)),
            **{k: np.zeros((0, 3)) for k in ("p1", "p2", "n1", "n2")},
            "block": np.zeros(0, dtype=np.int64),
            "k": np.zeros(0, dtype=np.int64),
        }
    n_grasps = len(order)
    stats.update(
        target=target,
        n_grasps=n_grasps,
        shortfall=target - n_grasps,
        n_fcl_queries=collider.n_fcl_queries - fcl_before,
        seconds=time.perf_counter() - started,
        reason=_shortfall_reason(stats, n_grasps, target),
    )
    return GraspSamples(
        poses=arrays["pose"][order],
        contact1=arrays["p1"][order],
        contact2=arrays["p2"][order],
        normal1=arrays["n1"][order],
        normal2=arrays["n2"][order],
        block_id=arrays["block"][order].astype(np.int16),
        approach_index=arrays["k"][order].astype(np.int8),
        stats=stats,
    )


def _rank_within(groups: np.ndarray) -> np.ndarray:
    """0-based rank of each element within its group, in order of appearance."""
    if len(groups) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(groups, kind="stable")
    sorted_groups = groups[order]
    starts = np.flatnonzero(np.r_[True, sorted_groups[1:] != sorted_groups[:-1]])
    rank_sorted = np.arange(len(groups)) - np.repeat(starts, np.diff(np.r_[starts, len(groups)]))
    rank = np.empty_like(rank_sorted)
    rank[order] = rank_sorted
    return rank


def _shortfall_reason(stats: dict, n_grasps: int, target: int) -> str | None:
    if n_grasps >= target:
        return None
    if stats["n_antipodal"] == 0:
        return (
            f"no antipodal contact pair within the gripper opening among {stats['n_points']} "
            f"sampled points (object too thick for the gripper everywhere?)"
        )
    if stats["n_collision_free"] == 0:
        return f"all {stats['n_antipodal']} antipodal contact pairs collide at every approach"
    return (
        f"{n_grasps} of {target} grasps after {stats['rounds']} rounds "
        f"({stats['n_collision_free']} collision-free of {stats['n_antipodal']} antipodal pairs)"
    )

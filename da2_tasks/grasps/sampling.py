"""Block antipodal sampling of collision-free single grasps (docs/spec.md §4, paper §III-B).

Per round, all blocks are sampled together in one vectorised batch: first contacts are drawn
area-uniformly over the surface and binned into the i×i×i blocks of the bounding box; blocks
whose quota is met drop their points. Each first contact p1 casts a ray inside its friction cone;
the first exit hit is p2. Antipodal contact pairs get ``n_approach`` approach directions, and the
first pose whose gripper is free of the object at the pose and along the approach becomes a grasp
(collision queries: ``grasps.collision``).

``sample_grasps`` reads as the paper's loop: block quotas from an area estimate, rounds until
every block has its quota or is barren, one top-up round that gives the barren blocks' share to
the productive ones; the per-block counters live in one ``_SamplerState``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from da2_tasks.config import SamplingConfig
from da2_tasks.grasps.collision import MeshCollider, collider_for, first_hits, ray_engine
from da2_tasks.grasps.gripper import Gripper, approach_directions, tcp_poses
from da2_tasks.transforms import perpendicular_basis
from schemas.records import GraspSet

log = logging.getLogger(__name__)

KERNEL_VERSION = "sampling-3"  # bump when sampled grasps change

# Rejection sampling inside a block (``BlockSurface.sample``): points drawn per try =
#   ceil(wanted / max(acceptance, MIN_ACCEPTANCE) · DRAW_MARGIN) + DRAW_EXTRA_POINTS.
MIN_ACCEPTANCE = 0.02  # floor of the in-block fraction: bounds a try's draw at 50× what is wanted
DRAW_MARGIN = 1.1  # 10 % more points than the acceptance estimate predicts, so one try suffices
DRAW_EXTRA_POINTS = 8  # points: keeps small requests from falling short on sampling noise
ACCEPTANCE_FLOOR = 1e-3  # the running acceptance estimate never reaches 0 (a miss is not proof)
BLOCK_TRIES = 4  # tries per block per round before its shortfall is left to the next round
BLOCK_SLACK_M = 1e-12  # face bounding boxes touching a block's face count as meeting it [m]


def cone_cos(cone_tan: float) -> float:
    """cos of the friction-cone half-angle atan(γ): 1 / sqrt(1 + γ²)."""
    return 1.0 / math.sqrt(1.0 + cone_tan**2)


def area_weighted_faces(
    cumulative_area: np.ndarray, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` face indices drawn with probability ∝ area (one draw each), (count,) int64.

    cumulative_area : (f,) running sum of the candidate faces' areas
    """
    pick = np.searchsorted(cumulative_area, rng.random(count) * cumulative_area[-1], side="right")
    return np.minimum(pick, len(cumulative_area) - 1)


def surface_points(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform points on the whole surface: (points (n, 3), face index (n,)).

    The same distribution as ``trimesh.sample.sample_surface``, drawn as ``BlockSurface`` draws
    (area-weighted faces, then ``barycentric_points``), so one pair of helpers serves both; the
    draws (and so the grasp tables of ``sampling-3``) differ from trimesh's.
    """
    faces = area_weighted_faces(np.cumsum(mesh.area_faces), count, rng)
    return barycentric_points(mesh.triangles[faces], rng), faces


def barycentric_points(triangles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One area-uniform point in each triangle: (n, 3, 3) → (n, 3) (two draws per point)."""
    count = len(triangles)
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    weights = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)  # (n, 3)
    return np.einsum("nk,nki->ni", weights, triangles)


class BlockSurface:
    """Area-uniform sampling of the surface inside each block.

    Faces whose bounding box meets a block are that block's candidates; points are drawn on
    them area-uniformly and those outside the block rejected, which is exactly area-uniform
    on the part of the surface inside the block, and costs work only where points are needed.
    """

    def __init__(self, mesh: trimesh.Trimesh, bounds: np.ndarray, blocks_per_axis: int):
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
        overlap = np.all(lo[None] <= block_hi[:, None] + BLOCK_SLACK_M, axis=2) & np.all(
            hi[None] >= block_lo[:, None] - BLOCK_SLACK_M, axis=2
        )  # (b, f)
        areas = mesh.area_faces
        self.faces = [np.flatnonzero(row) for row in overlap]
        self.cumulative = [np.cumsum(areas[f]) for f in self.faces]
        self.acceptance = np.ones(len(self.faces))  # running estimate of in-block fraction

    def sample(
        self, needed: np.ndarray, rng: np.random.Generator, max_tries: int = BLOCK_TRIES
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
                acceptance = max(self.acceptance[block], MIN_ACCEPTANCE)
                draw = int(np.ceil(want / acceptance * DRAW_MARGIN)) + DRAW_EXTRA_POINTS
                face = candidates[area_weighted_faces(cumulative, draw, rng)]
                point = barycentric_points(triangles[face], rng)
                inside = block_index(point, self.bounds, self.blocks_per_axis) == block
                self.acceptance[block] = max(inside.mean(), ACCEPTANCE_FLOOR)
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
    cos_max = cone_cos(cone_tan)
    cos_theta = 1.0 - rng.random(n) * (1.0 - cos_max)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    phi = rng.random(n) * 2 * np.pi
    u, v = perpendicular_basis(axis)
    return (
        cos_theta[:, None] * axis
        + (sin_theta * np.cos(phi))[:, None] * u
        + (sin_theta * np.sin(phi))[:, None] * v
    )


def antipodal_contacts(
    mesh: trimesh.Trimesh,
    engine: Any,
    p1: np.ndarray,
    face1: np.ndarray,
    config: SamplingConfig,
    max_width: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
    cos_max = cone_cos(config.cone_tan)
    keep = (
        (width <= max_width)
        & (width > config.ray_offset_m)
        & (np.einsum("ij,ij->i", -n1, unit) >= cos_max)  # the line enters the material at p1
        & (np.einsum("ij,ij->i", n2, unit) >= cos_max)  # ... and leaves it at p2
    )
    return hit[keep], p2[keep], n1[keep], n2[keep]


def first_free_approach(
    collider: MeshCollider,
    p1: np.ndarray,
    p2: np.ndarray,
    n_approach: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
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


def _dedup(
    centres: np.ndarray,
    axes: np.ndarray,
    kept_centres: np.ndarray,
    kept_axes: np.ndarray,
    radius: float,
    max_angle: float,
) -> np.ndarray:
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


@dataclass
class _SamplerState:
    """What the rounds of ``sample_grasps`` accumulate for one object.

    count, tried, found : (n_blocks,) int64 — grasps kept, first contacts processed and
        collision-free contact pairs found, per block
    kept : the kept grasps of each round (concatenated at the end)
    counters : the sampler's counts (n_points, n_antipodal, n_collision_free, rounds)
    """

    count: np.ndarray
    tried: np.ndarray
    found: np.ndarray
    kept: list[GraspSet] = field(default_factory=list)
    counters: dict[str, int] = field(
        default_factory=lambda: dict(n_points=0, n_antipodal=0, n_collision_free=0, rounds=0)
    )

    @classmethod
    def empty(cls, n_blocks: int) -> _SamplerState:
        zeros = lambda: np.zeros(n_blocks, dtype=np.int64)  # noqa: E731
        return cls(count=zeros(), tried=zeros(), found=zeros())

    def barren(self, config: SamplingConfig) -> np.ndarray:
        """(n_blocks,) bool — blocks that gave no grasp after ``barren_points`` first contacts."""
        return (self.found == 0) & (self.tried >= config.barren_points)

    def kept_poses(self) -> np.ndarray:
        return np.concatenate([g.poses for g in self.kept]) if self.kept else np.zeros((0, 4, 4))


@dataclass(frozen=True)
class _Object:
    """The per-object constants of a sampling run (mesh, its ray engine and collider)."""

    mesh: trimesh.Trimesh
    engine: Any
    collider: MeshCollider
    surface: BlockSurface
    config: SamplingConfig
    gripper: Gripper


def _points_needed(state: _SamplerState, quota: np.ndarray, config: SamplingConfig) -> np.ndarray:
    """First contacts to draw per block this round, from its observed yield (a prior before it
    has one), so that blocks are not over-sampled: every surplus grasp costs exact FCL checks."""
    missing = np.clip(quota - state.count, 0, None)
    yield_rate = np.where(
        state.tried > 0, (state.found + 1) / (state.tried + 1), config.prior_yield
    )
    needed = np.ceil(missing / yield_rate * config.oversample).astype(np.int64)
    needed = np.minimum(needed, config.max_points_per_block_round)
    needed[state.barren(config)] = 0  # barren: leave to the top-up
    return needed


def _new_grasps(
    obj: _Object, state: _SamplerState, quota: np.ndarray, rng: np.random.Generator
) -> tuple[GraspSet, np.ndarray]:
    """Sample first contacts, find antipodal pairs and free approaches: (grasps, their blocks).

    Updates the state's per-block ``tried``/``found`` and its counters.
    """
    config = obj.config
    points, faces, blocks = obj.surface.sample(_points_needed(state, quota, config), rng)
    np.add.at(state.tried, blocks, 1)
    state.counters["n_points"] += len(points)
    index, p2, n1, n2 = antipodal_contacts(
        obj.mesh, obj.engine, points, faces, config, obj.gripper.max_width_m, rng
    )
    state.counters["n_antipodal"] += len(index)
    p1, blocks = points[index], blocks[index]
    poses, approach = first_free_approach(obj.collider, p1, p2, config.n_approach, rng)
    free = approach >= 0
    state.counters["n_collision_free"] += int(free.sum())
    np.add.at(state.found, blocks[free], 1)
    grasps = GraspSet(
        poses=poses[free],
        contact1=p1[free],
        contact2=p2[free],
        normal1=n1[free],
        normal2=n2[free],
        block_id=blocks[free],
        approach_index=approach[free],
    )
    return grasps, blocks[free]


def _one_round(
    obj: _Object,
    state: _SamplerState,
    quota: np.ndarray,
    rng: np.random.Generator,
    pooled: int | None = None,
) -> None:
    """One sampling round: keep new, non-duplicate grasps up to each block's quota (in order of
    discovery); ``pooled`` (top-up) keeps up to that many in all instead."""
    grasps, blocks = _new_grasps(obj, state, quota, rng)
    kept_poses = state.kept_poses()
    unique = _dedup(
        grasps.poses[:, :3, 3],
        grasps.poses[:, :3, 0],
        kept_poses[:, :3, 3],
        kept_poses[:, :3, 0],
        obj.config.dedup_center_m,
        obj.config.dedup_axis_rad,
    )
    order = np.flatnonzero(unique)
    if pooled is None:
        rank = _rank_within(blocks[order])
        order = order[rank < (quota - state.count)[blocks[order]]]
    else:
        order = order[:pooled]
    state.kept.append(_take(grasps, order))
    np.add.at(state.count, blocks[order], 1)


def _take(grasps: GraspSet, index: np.ndarray) -> GraspSet:
    assert grasps.block_id is not None and grasps.approach_index is not None
    return GraspSet(
        poses=grasps.poses[index],
        contact1=grasps.contact1[index],
        contact2=grasps.contact2[index],
        normal1=grasps.normal1[index],
        normal2=grasps.normal2[index],
        block_id=grasps.block_id[index],
        approach_index=grasps.approach_index[index],
    )


def _block_quotas(
    mesh: trimesh.Trimesh, bounds: np.ndarray, config: SamplingConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Each block's area share (from a uniform surface sample) and grasp quota, (n_blocks,)."""
    n_blocks = config.blocks_per_axis**3
    estimate, _ = surface_points(mesh, config.area_estimate_points, rng)
    share = np.bincount(block_index(estimate, bounds, config.blocks_per_axis), minlength=n_blocks)
    share = share / share.sum()
    return share, np.ceil(config.target_grasps * share).astype(np.int64)


def _top_up_quota(state: _SamplerState, share: np.ndarray, shortfall: int) -> np.ndarray:
    """The barren blocks' remaining quota, spread over the blocks that produced grasps."""
    productive = state.count > 0
    extra = np.zeros(len(share), dtype=np.int64)
    extra[productive] = np.ceil(shortfall * share[productive] / share[productive].sum())
    return state.count + extra


def _concatenate(parts: list[GraspSet], limit: int, cone_tan: float) -> GraspSet:
    """The kept grasps of all rounds, in order of discovery, at most ``limit``."""
    if not parts or sum(len(p) for p in parts) == 0:
        return GraspSet.empty(cone_tan)

    def join(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts])[:limit]

    return GraspSet(
        poses=join("poses"),
        contact1=join("contact1"),
        contact2=join("contact2"),
        normal1=join("normal1"),
        normal2=join("normal2"),
        block_id=join("block_id").astype(np.int16),
        approach_index=join("approach_index").astype(np.int8),
        cone_tan=cone_tan,
    )


def sample_grasps(
    mesh: trimesh.Trimesh,
    config: SamplingConfig,
    gripper: Gripper,
    rng: np.random.Generator,
    mesh_key: str = "",
) -> GraspSet:
    """Block antipodal sampling of up to ``config.target_grasps`` collision-free grasps.

    mesh : object frame [m]
    mesh_key : content hash used to reuse this process's FCL model of the mesh
    Returns the grasps (``cone_tan`` = config's γ) with the sampler's counters in ``stats``.
    """
    started = time.perf_counter()
    collider = collider_for(mesh_key or str(id(mesh)), mesh, gripper, config.approach_distance_m)
    fcl_before = collider.n_fcl_queries
    bounds = np.asarray(mesh.bounds, dtype=np.float64)
    obj = _Object(
        mesh=mesh,
        engine=ray_engine(mesh),
        collider=collider,
        surface=BlockSurface(mesh, bounds, config.blocks_per_axis),
        config=config,
        gripper=gripper,
    )
    target = config.target_grasps
    share, quota = _block_quotas(mesh, bounds, config, rng)
    state = _SamplerState.empty(len(quota))
    for _ in range(config.max_rounds):
        if ((state.count >= quota) | state.barren(config)).all():
            break
        state.counters["rounds"] += 1
        _one_round(obj, state, quota, rng)
    shortfall = target - int(state.count.sum())
    if shortfall > 0 and (state.count > 0).any():
        state.counters["rounds"] += 1
        _one_round(obj, state, _top_up_quota(state, share, shortfall), rng, pooled=shortfall)

    grasps = _concatenate(state.kept, target, config.cone_tan)
    n_grasps = len(grasps)
    stats: dict[str, Any] = dict(state.counters)
    stats.update(
        target=target,
        n_grasps=n_grasps,
        shortfall=target - n_grasps,
        n_fcl_queries=collider.n_fcl_queries - fcl_before,
        seconds=time.perf_counter() - started,
        reason=_shortfall_reason(stats, n_grasps, target),
    )
    return GraspSet(
        poses=grasps.poses,
        contact1=grasps.contact1,
        contact2=grasps.contact2,
        normal1=grasps.normal1,
        normal2=grasps.normal2,
        block_id=grasps.block_id,
        approach_index=grasps.approach_index,
        cone_tan=config.cone_tan,
        stats=stats,
    )


def sample_run_grasps(
    mesh: trimesh.Trimesh,
    config: SamplingConfig,
    grippers: Sequence[Gripper],
    rngs: Sequence[np.random.Generator],
    mesh_key: str = "",
) -> GraspSet:
    """The grasps of every gripper of a run (``SamplingConfig.grippers``, arm A's first).

    ``sample_grasps`` for each gripper with its own generator (``rngs``, one per gripper), so
    arm A's grasps are those a run with its gripper alone samples. One gripper: exactly
    ``sample_grasps``' result. Two (mixed pairs): arm A's grasps then arm B's, ids 0..n−1 in
    that order (so a pair's grasp_a, arm A's, is below its grasp_b), ``gripper`` 0 or 1; the
    counters are summed over the grippers and ``reason`` names each gripper that fell short.
    """
    parts = [
        sample_grasps(mesh, config, gripper, rng, mesh_key)
        for gripper, rng in zip(grippers, rngs, strict=True)
    ]
    if len(parts) == 1:
        return parts[0]
    stats: dict[str, Any] = {
        name: sum(part.stats[name] for part in parts)
        for name, value in parts[0].stats.items()
        if name != "reason"
    }
    reasons = [
        f"{gripper.name}: {part.stats['reason']}"
        for gripper, part in zip(grippers, parts, strict=True)
        if part.stats["reason"] is not None
    ]
    stats["reason"] = "; ".join(reasons) if reasons else None
    sizes = [len(part) for part in parts]
    return dataclasses.replace(
        _concatenate(parts, sum(sizes), config.cone_tan),
        gripper=np.repeat(np.arange(len(parts), dtype=np.int8), sizes),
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

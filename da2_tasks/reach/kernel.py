"""Dual-arm reachability of a scene's pairs: IK per grasp and arm, then an arm–arm check per pair.

Per arm and grasp (``solve_arm``): every analytic IK solution of the TCP pose (``IK_SOLVERS``:
the UR5e's from ``ur-analytic-ik``, one C++ call per pose, up to 8 solutions; the FR3's from
``franka_ik``, vectorised, up to 8 for each of ``redundant_samples`` values of joint 7), each
joint moved by ±2π to the representative with the largest margin inside the limits; the 5 cm
pre-grasp (TCP backed off along its −z) solved too and matched to the grasp's solution on the
same branch (the same joint-7 value, equal signs of the solver's branch joints — the UR5e's
elbow and wrist —, no joint more than ``pregrasp_max_joint_step_rad`` away; solved only for
grasps with a solution in the limits); the link capsules at both configurations kept
``table_clearance_m`` off the table box and the pedestals, and ``object_clearance_m`` off the
object's cloud. Everything after the IK calls is numpy over all (grasp, solution) rows at once.

Clearances (``_box_clearance``, ``CloudDistance.capsule_clearance``) are sampled along each
capsule's axis and made lower bounds; only a solution's minimum over its capsules, grasp and
pre-grasp is kept, so work that cannot change that minimum is skipped: (capsule, box) pairs
whose bounds keep every sample beyond the horizon, and k-d tree queries of cloud samples whose
distance-grid lower bound exceeds the solution's upper bound. The results are bit for bit those
of evaluating every sample (tests/test_reach_pruned.py).

Per pair (``evaluate_pairs``): both assignments (``ab``: grasp a → left arm, grasp b → right;
``ba``: the swap) × every valid left solution × every valid right solution is one arm–arm
configuration check. A check whose two axis-aligned bounding boxes (capsules included) are more
than ``arm_margin_m`` apart passes at once; the others get the exact minimum over all capsule
pairs of segment distance − radii. A pair is reachable when some check passes; of its passing
checks the one with the largest min(manipulability) is reported (away from singularities).

Mixed pairs (``scene_reach(..., model_b=…)``, docs/grippers.md): the grippers are bolted on, so
the left arm carries arm A's gripper and takes grasp a, the right arm carries arm B's gripper
(its TCP offset, ``model_b.T_flange_tcp``) and takes grasp b — only the ``ab`` assignment; each
arm solves only the grasps it can take.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from da2_tasks.config import ReachConfig
from da2_tasks.reach import franka_ik
from da2_tasks.reach.arms import ArmModel, ArmSetup
from da2_tasks.reach.capsules import (
    point_box_distance,
    sample_count,
    segment_distance,
    segment_samples,
)
from schemas.records import ScenePairReach

KERNEL_VERSION = "1"
MAX_SOLUTIONS = 8  # a 6R arm with a spherical-free UR wrist has at most 8 IK solutions


class IkUnavailable(RuntimeError):
    """The arm model names an IK solver this installation does not have."""


@dataclass(frozen=True)
class IkSolver:
    """An exact IK: ``solve(model, T_base_flange (n, 4, 4), config) → (n, slots, joints)``
    [rad] with NaN rows where fewer; its solutions come in ``blocks(config)`` blocks of equal
    redundant-joint value (a pre-grasp is matched within its grasp's block), and joints whose
    signs name a branch (``branch_joints``)."""

    solve: Callable[[ArmModel, np.ndarray, ReachConfig], np.ndarray]
    blocks: Callable[[ReachConfig], int]
    branch_joints: tuple[int, ...]


def _ik_function(name: str):
    try:
        import ur_analytic_ik
    except ImportError as error:  # pinned in requirements.lock; named for a clear message
        raise IkUnavailable(
            "ur-analytic-ik is not installed (pip install ur-analytic-ik)"
        ) from error
    module = getattr(ur_analytic_ik, name, None)
    if module is None:
        raise IkUnavailable(f"ur-analytic-ik has no arm {name!r}")
    return module.inverse_kinematics


def _ur_ik(model: ArmModel, T_base_flange: np.ndarray, config: ReachConfig) -> np.ndarray:
    """All IK solutions of flange poses: (n, 8, 6) [rad] in (−π, π], NaN rows where fewer.

    One call of the C++ solver per pose (the package has no batch call): ~16–50 µs each.
    """
    solve = _ik_function(model.ik)
    out = np.full((len(T_base_flange), MAX_SOLUTIONS, 6), np.nan)
    poses = np.ascontiguousarray(T_base_flange, dtype=np.float64)
    for i, pose in enumerate(poses):  # one C++ call per pose: the package offers no batch API
        solutions = solve(pose)
        if solutions:
            out[i, : len(solutions)] = solutions
    return out


def redundant_values(model: ArmModel, config: ReachConfig) -> np.ndarray:
    """The values of the last (redundant) joint tried: ``redundant_samples`` evenly spaced
    strictly inside its limits [rad]."""
    lower, upper = model.joint_limits[-1]
    return np.linspace(lower, upper, config.redundant_samples + 2)[1:-1]


def _franka_ik(model: ArmModel, T_base_flange: np.ndarray, config: ReachConfig) -> np.ndarray:
    return franka_ik.solve(model, T_base_flange, redundant_values(model, config))


IK_SOLVERS: dict[str, IkSolver] = {
    "ur5e": IkSolver(solve=_ur_ik, blocks=lambda config: 1, branch_joints=(2, 4)),
    "franka": IkSolver(
        solve=_franka_ik, blocks=lambda config: config.redundant_samples, branch_joints=()
    ),
}


def ik_solver(model: ArmModel) -> IkSolver:
    """The model's IK (``ArmModel.ik``). Raises IkUnavailable for an unknown one."""
    solver = IK_SOLVERS.get(model.ik)
    if solver is None:
        raise IkUnavailable(f"arm {model.name!r}: no IK named {model.ik!r} ({sorted(IK_SOLVERS)})")
    return solver


def analytic_ik(
    model: ArmModel, T_base_flange: np.ndarray, config: ReachConfig | None = None
) -> np.ndarray:
    """All IK solutions of flange poses: (n, slots, joints) [rad], NaN rows where fewer."""
    return ik_solver(model).solve(model, T_base_flange, config or ReachConfig())


def _best_representative(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """Each joint moved by −2π, 0 or +2π to its in-limit value of largest margin (NaN: none)."""
    shifts = np.array([0.0, -2 * np.pi, 2 * np.pi])
    candidates = q[..., None] + shifts  # (..., 6, 3)
    lower = model.joint_limits[:, 0, None]
    upper = model.joint_limits[:, 1, None]
    margin = np.minimum(candidates - lower, upper - candidates)
    margin = np.where(np.isnan(margin), -np.inf, margin)
    pick = np.argmax(margin, axis=-1)  # ties keep the unshifted value
    chosen = np.take_along_axis(candidates, pick[..., None], axis=-1)[..., 0]
    ok = np.take_along_axis(margin, pick[..., None], axis=-1)[..., 0] >= 0
    return np.where(ok, chosen, np.nan)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return angle - 2 * np.pi * np.round(angle / (2 * np.pi))


@dataclass(frozen=True)
class ArmSolutions:
    """Solutions of one arm for n grasps (s slots each: 8 for the UR5e, 8 per joint-7 value for
    the FR3), j joints.

    q : (n, s, j) grasp configuration [rad] (NaN: no solution in the slot)
    q_pre : (n, s, j) pre-grasp configuration on the same branch [rad]
    valid : (n, s) bool — within limits, pre-grasp on the branch, clear of table and object
    manipulability : (n, s) √det(JJᵀ) at the grasp [m³] (NaN where not valid)
    joint_margin : (n, s) smallest distance to a joint limit at grasp and pre-grasp [rad]
    environment_clearance, object_clearance : (n, s) [m] (lower bounds; NaN where not computed)
    p0, p1 : (n, s, c, 3) capsule segments at the grasp, world frame [m]
    p0_pre, p1_pre : (n, s, c, 3) the same at the pre-grasp (zeros where not valid after the
        joint limits and the branch match)
    box_min, box_max : (n, s, 3) bounding box of all capsules at the grasp, world frame [m]
    """

    q: np.ndarray
    q_pre: np.ndarray
    valid: np.ndarray
    manipulability: np.ndarray
    joint_margin: np.ndarray
    environment_clearance: np.ndarray
    object_clearance: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    p0_pre: np.ndarray
    p1_pre: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray

    @property
    def n_ik(self) -> np.ndarray:
        """(n,) IK solutions found per grasp before any check."""
        return np.isfinite(self.q[..., 0]).sum(axis=1)


def _box_clearance(
    segments: list[tuple[np.ndarray, np.ndarray]],
    radius: np.ndarray,
    box_min: np.ndarray,
    box_max: np.ndarray,
    spacing: float,
    horizon: float,
    rounding: float,
) -> np.ndarray:
    """Smallest capsule clearance to boxes over several configurations, a lower bound capped
    at ``horizon`` [m].

    segments : [(p0, p1) (m, e, 3)] one per configuration of the same m solutions [m]
    radius : (e,) [m]; box_min, box_max : (b, 3) [m]; rounding : slack for floating-point
        rounding in the bounds [m]
    A capsule whose midpoint is farther from every box than half its length + radius +
    horizon is skipped (triangle inequality); the others are sampled every ``spacing`` along
    the axis (one count per capsule, set by the longest of those rows), and each sample's
    signed box distance − radius − half a step is the clearance (never more than the true one).
    The minimum over samples, capsules and configurations is returned (m,).

    Each (capsule row, box) whose lower bound — midpoint distance − half the length, or the gap
    between the segment's bounding box and the box — keeps every sample's term beyond the
    horizon (by more than ``rounding``) is not evaluated: it could only give the horizon.
    """
    box_min, box_max = np.reshape(box_min, (-1, 3)), np.reshape(box_max, (-1, 3))
    m = len(segments[0][0])
    result = np.full(m, horizon)
    for p0, p1 in segments:
        half = np.sqrt(((p1 - p0) ** 2).sum(axis=-1)) / 2.0  # (m, e)
        mid = (p0 + p1) / 2.0
        each = np.stack(
            [
                point_box_distance(mid, lo[None], hi[None])
                for lo, hi in zip(box_min, box_max, strict=True)
            ]
        )  # (b, m, e) signed distance of each midpoint to each box
        near = each.min(axis=0) - half - radius <= horizon
        seg_lo = [np.minimum(p0[..., i], p1[..., i]) for i in range(3)]
        seg_hi = [np.maximum(p0[..., i], p1[..., i]) for i in range(3)]
        gap = np.stack(
            [
                np.sqrt(
                    sum(
                        np.maximum(np.maximum(lo[i] - seg_hi[i], seg_lo[i] - hi[i]), 0.0) ** 2
                        for i in range(3)
                    )
                )
                for lo, hi in zip(box_min, box_max, strict=True)
            ]
        )  # (b, m, e): > 0 only where the segment's bounding box is clear of the box
        floor = np.where(gap > 0.0, np.maximum(each - half, gap), each - half)
        needed = near & (floor - radius - spacing / 2.0 <= horizon + rounding)  # (b, m, e)
        # per capsule (a handful), so each is sampled by its own length
        for c in range(p0.shape[1]):
            rows = np.nonzero(near[:, c])[0]
            if not len(rows):
                continue
            k = sample_count(p0[rows, c], p1[rows, c], spacing)
            rows = rows[needed[:, rows, c].any(axis=0)]
            if not len(rows):
                continue
            samples = segment_samples(p0[rows, c], p1[rows, c], spacing, k)  # (r, k, 3)
            distance = np.full((len(rows), k), np.inf)
            for b in range(len(box_min)):  # a handful of boxes (table, pedestals)
                use = np.nonzero(needed[b, rows, c])[0]
                if len(use):
                    distance[use] = np.minimum(
                        distance[use],
                        point_box_distance(samples[use], box_min[b : b + 1], box_max[b : b + 1]),
                    )
            step = 2.0 * half[rows, c] / (k - 1)
            term = np.minimum(distance.min(axis=1) - radius[c] - step / 2.0, horizon)
            result[rows] = np.minimum(result[rows], term)
    return result


class _DistanceGrid:
    """Lower bounds of the distance to a cloud from a voxel grid, capped at ``bound``.

    The Euclidean distance transform of the occupied voxels (edge ``voxel_m``) minus √3·voxel
    (a point and its cloud neighbour each lie within half a voxel diagonal of their centres)
    never exceeds the true distance. Points off the grid are farther than ``bound``.

    Only the feature transform (each voxel's nearest occupied voxel) is computed, and only over
    the part of the grid that is asked for: the box of the occupied voxels and of the cells
    ``reserve`` names (or the first query asks for; a later query outside it computes the
    transform again over the union). scipy's transform (Maurer et al.'s, one axis after the
    other) of a grid cropped to a box that holds every occupied voxel gives each voxel of the
    box the same feature as the whole grid's: the cut-off voxels hold no feature point, so every
    line through the box sees the same feature points in the same order (tested against the
    whole grid's on random clouds and crops). A distance is evaluated when a point asks for it,
    with scipy's own arithmetic (per axis (offset·voxel)², summed in axis order, square root),
    so every value is bit for bit ``ndimage.distance_transform_edt(free, sampling=voxel_m) −
    √3·voxel`` of the whole grid, at a fraction of its cost.
    """

    def __init__(self, points: np.ndarray, bound: float, voxel_m: float):
        self.bound = bound
        self.voxel = voxel_m
        self.slack = np.sqrt(3.0) * voxel_m
        pad = bound + 2 * self.slack
        self.origin = points.min(axis=0) - pad
        shape = np.ceil((points.max(axis=0) + pad - self.origin) / voxel_m).astype(np.int64) + 1
        self.shape = tuple(int(n) for n in shape)
        self._occupied = np.floor((points - self.origin) / voxel_m).astype(np.int64)  # (n, 3)
        self._wanted = (self._occupied.min(axis=0), self._occupied.max(axis=0))  # cells, incl.
        self._box: tuple[np.ndarray, np.ndarray] | None = None  # where features are computed
        self._features = np.zeros((3, 0), dtype=np.int32)  # (3, box voxels), grid indices
        reach = max(self.shape)
        steps = np.arange(-reach, reach + 1).astype(np.float64) * voxel_m
        self.squares = steps * steps  # (offset·voxel)² by offset + reach, as scipy computes it
        self.reach = reach

    def reserve(self, points: np.ndarray) -> None:
        """Widen the part the transform will be computed over by the cells of ``points`` (N,
        3) on the grid, so that one transform serves queries made later."""
        cells, _ = self._cells(points)
        if len(cells[0]):
            low, high = self._wanted
            self._wanted = (
                np.minimum(low, [c.min() for c in cells]),
                np.maximum(high, [c.max() for c in cells]),
            )

    def _transform(self, cells: list[np.ndarray]) -> None:
        """The feature transform over a box holding the reserved cells and ``cells``."""
        from scipy import ndimage

        low, high = self._wanted
        if len(cells[0]):
            low = np.minimum(low, [c.min() for c in cells])
            high = np.maximum(high, [c.max() for c in cells])
        if self._box is not None and np.all(self._box[0] <= low) and np.all(high <= self._box[1]):
            return
        self._wanted = (low, high)
        free = np.ones(tuple(int(n) for n in high - low + 1), dtype=bool)
        free[tuple((self._occupied - low).T)] = False
        features = ndimage.distance_transform_edt(
            free, sampling=self.voxel, return_distances=False, return_indices=True
        )
        self._features = (features + low.astype(np.int32)[:, None, None, None]).reshape(3, -1)
        self._box = (low, high)

    def _cells(self, points: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Voxel indices (x, y, z arrays) of the points on the grid, and which those are."""
        cells = [
            np.floor((points[:, i] - self.origin[i]) / self.voxel).astype(np.int64)
            for i in range(3)
        ]
        inside = (cells[0] >= 0) & (cells[0] < self.shape[0])
        for i in (1, 2):
            inside &= (cells[i] >= 0) & (cells[i] < self.shape[i])
        return [c[inside] for c in cells], inside

    def _values(self, cells: list[np.ndarray]) -> np.ndarray:
        """Transform value − √3·voxel at cells (x, y, z index arrays) on the grid [m]."""
        self._transform(cells)
        assert self._box is not None
        low, high = self._box
        size = high - low + 1
        flat = ((cells[0] - low[0]) * size[1] + cells[1] - low[1]) * size[2] + cells[2] - low[2]
        squares = [self.squares[self._features[i, flat] - cells[i] + self.reach] for i in range(3)]
        total = squares[0] + squares[1]
        total += squares[2]
        return np.sqrt(total) - self.slack

    def __call__(self, points: np.ndarray) -> np.ndarray:
        cells, inside = self._cells(points)
        out = np.full(len(points), self.bound)
        out[inside] = np.minimum(self._values(cells), self.bound)
        return out

    def bounds(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) → the bound of ``__call__`` and tighter lower and upper bounds, all capped at
        ``bound`` [m] (N,) each.

        With the point's own offset ``o`` from its voxel centre instead of the half diagonal:
        the transform value ± (o + √3/2·voxel) (only the cloud point's offset is unknown).
        """
        cells, inside = self._cells(points)
        lower = np.full(len(points), self.bound)
        tight_lower, tight_upper = lower.copy(), lower.copy()
        value = self._values(cells)
        gaps = [
            (cells[i] + 0.5) * self.voxel + self.origin[i] - points[inside, i] for i in range(3)
        ]
        offset = np.sqrt(gaps[0] * gaps[0] + gaps[1] * gaps[1] + gaps[2] * gaps[2])
        half = self.slack / 2.0
        lower[inside] = np.minimum(value, self.bound)
        tight_lower[inside] = np.minimum(value + half - offset, self.bound)
        tight_upper[inside] = np.minimum(value + 3.0 * half + offset, self.bound)
        return lower, tight_lower, tight_upper


class CloudDistance:
    """Capsule clearances to a cloud: distance grids bound them, a k-d tree makes them exact.

    ``lower(points)``: a lower bound from a coarse grid (``cull_voxel_m``), up to
    ``cull_bound`` — culls whole capsules by their midpoints. ``fine``: a lower bound from a
    fine grid (``voxel_m``), up to ``bound``, which ``capsule_clearance`` replaces by the exact
    k-d tree distance wherever it falls below ``clearance_m`` + the capsule's margin (where the
    clearance decision is made), so decisions are exact.
    """

    def __init__(
        self,
        points: np.ndarray,
        bound: float,
        cull_bound: float,
        clearance_m: float,
        voxel_m: float,
        cull_voxel_m: float,
    ):
        from scipy.spatial import cKDTree

        self.bound = bound
        self.clearance = clearance_m
        self.tree = cKDTree(points)
        self.fine = _DistanceGrid(points, bound, voxel_m)
        self.coarse = _DistanceGrid(points, max(cull_bound, bound), cull_voxel_m)

    def lower(self, points: np.ndarray) -> np.ndarray:
        return self.coarse(points)

    def capsule_clearance(
        self,
        segments: list[tuple[np.ndarray, np.ndarray]],
        radius: np.ndarray,
        spacing: float,
        horizon: float,
        rounding: float,
    ) -> np.ndarray:
        """Smallest capsule clearance to the cloud over several configurations, a lower bound
        capped at ``horizon`` [m].

        segments : [(p0, p1) (m, e, 3)] one per configuration of the same m solutions [m]
        radius : (e,) [m]; rounding : slack for floating-point rounding in the bounds [m]

        The rule: a capsule whose midpoint is farther (coarse grid) than half its length +
        radius + horizon is skipped (triangle inequality); the others are sampled every
        ``spacing`` along the axis (one count per capsule and configuration, set by the longest
        of those rows). A sample's distance is its fine-grid bound, or the exact k-d tree
        distance (capped at ``bound``) where that bound is below ``clearance_m`` + radius + half
        the largest step; its term is distance − radius − half its row's step (never more than
        the true clearance), capped at the horizon. The result is the minimum over samples,
        capsules and configurations (m,).

        Only samples that may be that minimum reach the tree. Each sample's term is bounded
        from below and, where it would be exact, from above by the grid (``bounds``); a
        solution's result is at most its smallest upper bound, tightened by the exact term of
        the sample with the smallest lower bound; a sample whose lower bound exceeds that (by
        more than ``rounding``) cannot be the minimum and is not queried. The result is bit
        for bit that of the rule (tests/test_reach_pruned.py computes the rule directly).
        """
        return self.capsule_clearances([(segments, radius)], spacing, horizon, rounding)[0]

    def capsule_clearances(
        self,
        requests: list[tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]],
        spacing: float,
        horizon: float,
        rounding: float,
    ) -> list[np.ndarray]:
        """``capsule_clearance`` of several (segments, radius) requests (both arms of a scene),
        each result bit for bit its own call's: the grids' transforms are computed once, over
        the cells all requests ask for (``_DistanceGrid.reserve``), not once per request."""
        mids = [[(p0 + p1) / 2.0 for p0, p1 in segments] for segments, _ in requests]
        self.coarse.reserve(np.concatenate([m.reshape(-1, 3) for ms in mids for m in ms]))
        plans = [
            self._sample(segments, radius, ms, spacing, horizon)
            for (segments, radius), ms in zip(requests, mids, strict=True)
        ]
        samples = [batch[2].reshape(-1, 3) for _, batches in plans for batch in batches]
        if samples:
            self.fine.reserve(np.concatenate(samples))
        return [
            self._clearance(len(segments[0][0]), radius, batches, horizon, rounding)
            for (segments, radius), (_, batches) in zip(requests, plans, strict=True)
        ]

    def _sample(self, segments, radius, mids, spacing: float, horizon: float):
        """The capsules near enough to matter (coarse grid at their midpoints) and their
        samples: (m, [(rows, capsule, samples (r, k, 3), step (r,))])."""
        m = len(segments[0][0])
        batches = []
        for (p0, p1), mid in zip(segments, mids, strict=True):
            e = p0.shape[1]
            half = np.sqrt(((p1 - p0) ** 2).sum(axis=-1)) / 2.0  # (m, e)
            d_mid = self.lower(mid.reshape(-1, 3)).reshape(m, e)
            near = d_mid - half - radius <= horizon
            for c in range(e):  # per capsule (a handful), so each is sampled by its own length
                rows = np.nonzero(near[:, c])[0]
                if not len(rows):
                    continue
                samples = segment_samples(p0[rows, c], p1[rows, c], spacing)  # (r, k, 3)
                k = samples.shape[1]
                batches.append((rows, c, samples, 2.0 * half[rows, c] / (k - 1)))
        return m, batches

    def _clearance(self, m: int, radius, sampled, horizon: float, rounding: float) -> np.ndarray:
        """``capsule_clearance``'s result from ``_sample``'s batches (see its rule)."""
        upper = np.full(m, horizon)  # skipped capsules contribute the horizon
        batches = []
        for rows, c, samples, step in sampled:
            k = samples.shape[1]
            decide = self.clearance + (radius[c] + float(step.max()) / 2.0)
            low, tight_low, tight_high = (
                b.reshape(-1, k) for b in self.fine.bounds(samples.reshape(-1, 3))
            )
            close = low < decide  # these take the exact distance; the others keep low
            low_term = np.minimum(tight_low - radius[c] - step[:, None] / 2.0, horizon)
            high = np.where(close, tight_high, low)
            high_term = np.minimum(high.min(axis=1) - radius[c] - step / 2.0, horizon)
            upper[rows] = np.minimum(upper[rows], high_term)
            batches.append((rows, c, samples, step, low, close, low_term))
        # tighten each solution's bound with the exact term of its most promising sample
        best = np.full(m, np.inf)
        best_point = np.zeros((m, 3))
        best_offset = np.zeros(m)
        for rows, c, samples, step, _low, close, low_term in batches:
            masked = np.where(close, low_term, np.inf)
            pick = masked.argmin(axis=1)
            value = masked[np.arange(len(rows)), pick]
            better = value < best[rows]
            chosen = rows[better]
            best[chosen] = value[better]
            best_point[chosen] = samples[np.nonzero(better)[0], pick[better]]
            best_offset[chosen] = radius[c] + step[better] / 2.0
        probe = np.nonzero(np.isfinite(best))[0]
        if len(probe):
            found, _ = self.tree.query(best_point[probe], distance_upper_bound=self.bound)
            exact_term = np.minimum(np.minimum(found, self.bound) - best_offset[probe], horizon)
            upper[probe] = np.minimum(upper[probe], exact_term)
        result = np.full(m, horizon)
        for rows, c, samples, step, low, close, low_term in batches:
            query = close & (low_term <= upper[rows, None] + rounding)
            distance = np.where(close, np.inf, low)  # a skipped close sample is not the minimum
            where = np.nonzero(query)
            if len(where[0]):
                found, _ = self.tree.query(samples[where], distance_upper_bound=self.bound)
                distance[where] = np.minimum(found, self.bound)
            term = np.minimum(distance.min(axis=1) - radius[c] - step / 2.0, horizon)
            result[rows] = np.minimum(result[rows], term)
        return result


def solve_arm(
    model: ArmModel,
    T_world_base: np.ndarray,
    T_world_tcp: np.ndarray,
    obstacles: tuple[np.ndarray, np.ndarray],
    cloud_tree,
    config: ReachConfig,
) -> ArmSolutions:
    """IK and single-arm checks for n TCP poses (world frame) of one arm.

    obstacles : (box_min (k, 3), box_max (k, 3)) in the world frame — the table and pedestals
    cloud_tree : a ``CloudDistance`` of the object's cloud (world frame, bounds from
        ``cloud_bounds``), or None to skip the check
    """
    n = len(T_world_tcp)
    solver = ik_solver(model)
    T_base_world = np.linalg.inv(T_world_base)
    T_tcp_flange = np.linalg.inv(model.T_flange_tcp)
    back_off = np.eye(4)
    back_off[2, 3] = -config.pregrasp_distance_m
    T_base_tcp = T_base_world @ T_world_tcp
    q_raw = solver.solve(model, T_base_tcp @ T_tcp_flange, config)
    slots, joints = q_raw.shape[1], q_raw.shape[2]
    q = _best_representative(model, q_raw)  # (n, s, j)
    # the pre-grasp only where some joint of some solution is in its limits: elsewhere q is
    # all NaN, and so is every q_pre derived from it (NaN, and pre_ok False)
    solved = np.nonzero(np.isfinite(q).any(axis=(1, 2)))[0]
    q_pre_raw = solver.solve(model, (T_base_tcp @ back_off @ T_tcp_flange)[solved], config)

    # the pre-grasp on the same branch, matched within the grasp's block (same redundant
    # joint value): same signs of the branch joints, every joint close
    blocks = solver.blocks(config)
    size = slots // blocks
    q_solved = q_raw[solved].reshape(len(solved), blocks, size, joints)
    q_pre_blocks = q_pre_raw.reshape(len(solved), blocks, size, joints)
    delta = _wrap(q_pre_blocks[:, :, None, :, :] - q_solved[:, :, :, None, :])  # (n', b, s, s', j)
    step = np.abs(delta).max(axis=-1)
    same_flags = np.ones(step.shape, dtype=bool)
    for joint in solver.branch_joints:
        same_flags &= np.sign(q_pre_blocks[:, :, None, :, joint]) == np.sign(
            q_solved[:, :, :, None, joint]
        )
    step = np.where(same_flags & np.isfinite(step), step, np.inf)
    match = np.argmin(step, axis=-1)  # (n', b, s)
    matched_step = np.take_along_axis(step, match[..., None], axis=-1)[..., 0]
    matched_delta = np.take_along_axis(delta, match[..., None, None], axis=3)[:, :, :, 0]
    pre_ok = np.zeros((n, slots), dtype=bool)
    pre_ok[solved] = (matched_step <= config.pregrasp_max_joint_step_rad).reshape(-1, slots)
    q_pre = np.full_like(q, np.nan)
    q_pre[solved] = np.where(
        pre_ok[solved][..., None], q[solved] + matched_delta.reshape(-1, slots, joints), np.nan
    )

    margin = np.minimum(model.joint_margin(q), model.joint_margin(q_pre))
    valid = np.isfinite(q).all(axis=-1) & pre_ok & (margin >= 0)

    # frames, capsules and manipulability of the valid rows only (zeros elsewhere)
    c = model.n_capsules
    p0 = np.zeros((n, slots, c, 3))
    p1 = np.zeros((n, slots, c, 3))
    manipulability = np.full((n, slots), np.nan)
    first = np.nonzero(valid)
    if len(first[0]):
        frames_base = model.frames(q[first])  # (r, j + 1, 4, 4) base frame
        p0[first], p1[first] = model.capsules(T_world_base @ frames_base)
        manipulability[first] = model.manipulability(frames_base)

    # table, pedestals and object: only the rows still valid, at the grasp and the pre-grasp
    environment = np.full((n, slots), np.nan)
    object_clearance = np.full((n, slots), np.nan)
    rows = np.nonzero(valid)
    env = model.capsule_environment
    radius = model.capsule_radius[env]
    spacing, horizon = config.sample_spacing_m, config.clearance_horizon_m
    p0_pre = np.zeros((n, slots, c, 3))
    p1_pre = np.zeros((n, slots, c, 3))
    if len(rows[0]):
        p0_pre[rows], p1_pre[rows] = model.capsules(T_world_base @ model.frames(q_pre[rows]))
        environment[rows] = _box_clearance(
            [(p0[rows][:, env], p1[rows][:, env]), (p0_pre[rows][:, env], p1_pre[rows][:, env])],
            radius,
            *obstacles,
            spacing,
            horizon,
            config.bound_rounding_m,
        )
        valid[rows] &= environment[rows] > config.table_clearance_m

    # bounding boxes of the capsules (rows without capsules: those of zero segments)
    radius = model.capsule_radius[:, None]
    box_min = np.broadcast_to((np.zeros((c, 3)) - radius).min(axis=-2), (n, slots, 3))
    box_max = np.broadcast_to((np.zeros((c, 3)) + radius).max(axis=-2), (n, slots, 3))
    box_min, box_max = box_min.copy(), box_max.copy()
    if len(first[0]):
        box_min[first] = (np.minimum(p0[first], p1[first]) - radius).min(axis=-2)
        box_max[first] = (np.maximum(p0[first], p1[first]) + radius).max(axis=-2)
    solutions = ArmSolutions(
        q=np.where(np.isfinite(q), q, np.nan),
        q_pre=q_pre,
        valid=valid,
        manipulability=np.where(valid, manipulability, np.nan),
        joint_margin=margin,
        environment_clearance=environment,
        object_clearance=object_clearance,
        p0=p0,
        p1=p1,
        p0_pre=p0_pre,
        p1_pre=p1_pre,
        box_min=box_min,
        box_max=box_max,
    )
    if cloud_tree is None:
        return solutions
    return check_object(model, solutions, np.ones(n, dtype=bool), cloud_tree, config)


def check_object(
    model: ArmModel,
    solutions: ArmSolutions,
    needed: np.ndarray,
    cloud_tree,
    config: ReachConfig,
) -> ArmSolutions:
    """The arm–object check of the valid solutions of the ``needed`` grasps (n,) bool, at grasp
    and pre-grasp; the other rows keep NaN object clearances and their validity."""
    return check_objects(model, [solutions], [needed], cloud_tree, config)[0]


def check_objects(
    model: ArmModel,
    arms: list[ArmSolutions],
    needed: list[np.ndarray],
    cloud_tree,
    config: ReachConfig,
) -> list[ArmSolutions]:
    """``check_object`` of several arms' solutions against one cloud, in one batch (each result
    its own call's, bit for bit): the cloud's distance grids are computed once for them all."""
    import dataclasses

    env = model.capsule_environment
    radius = model.capsule_radius[env]
    rows = [np.nonzero(s.valid & n[:, None]) for s, n in zip(arms, needed, strict=True)]
    todo = [k for k, r in enumerate(rows) if len(r[0])]
    clearances = (
        cloud_tree.capsule_clearances(
            [
                (
                    [
                        (arms[k].p0[rows[k]][:, env], arms[k].p1[rows[k]][:, env]),
                        (arms[k].p0_pre[rows[k]][:, env], arms[k].p1_pre[rows[k]][:, env]),
                    ],
                    radius,
                )
                for k in todo
            ],
            config.sample_spacing_m,
            config.clearance_horizon_m,
            config.bound_rounding_m,
        )
        if todo
        else []
    )
    out = list(arms)
    for k, clearance in zip(todo, clearances, strict=True):
        solutions = arms[k]
        valid = solutions.valid.copy()
        object_clearance = solutions.object_clearance.copy()
        object_clearance[rows[k]] = clearance
        valid[rows[k]] &= clearance > config.object_clearance_m
        out[k] = dataclasses.replace(
            solutions,
            valid=valid,
            object_clearance=object_clearance,
            manipulability=np.where(valid, solutions.manipulability, np.nan),
        )
    return out


def arm_arm_clearance(
    p0_left: np.ndarray,
    p1_left: np.ndarray,
    p0_right: np.ndarray,
    p1_right: np.ndarray,
    radius: np.ndarray,
    exact_below: float | None = None,
) -> np.ndarray:
    """Clearance of two arms' capsules: min over capsule pairs of distance − radii.

    p0_left, p1_left, p0_right, p1_right : (m, c, 3) [m]; radius : (c,) (one arm model).
    exact_below : None — exact for every check. A value — capsule pairs whose bounding spheres
        (midpoint, half length + radius) are at least this far apart are not computed: the
        result is exact where it is below ``exact_below`` and a lower bound ≥ it elsewhere,
        so a comparison with ``exact_below`` is exact. Returns (m,) [m].
    """
    if exact_below is None:
        distance = segment_distance(
            p0_left[:, :, None, :], p1_left[:, :, None, :], p0_right[:, None], p1_right[:, None]
        )  # (m, c, c)
        return (distance - radius[:, None] - radius[None, :]).min(axis=(1, 2))
    mid_left, mid_right = (p0_left + p1_left) / 2.0, (p0_right + p1_right) / 2.0
    reach_left = np.sqrt(((p1_left - p0_left) ** 2).sum(axis=-1)) / 2.0 + radius  # (m, c)
    reach_right = np.sqrt(((p1_right - p0_right) ** 2).sum(axis=-1)) / 2.0 + radius
    gap = mid_left[:, :, None, :] - mid_right[:, None, :, :]
    bound = (
        np.sqrt((gap**2).sum(axis=-1)) - reach_left[:, :, None] - reach_right[:, None, :]
    )  # (m, c, c): a lower bound of each capsule pair's clearance
    check, i, j = np.nonzero(bound < exact_below)
    exact = segment_distance(
        p0_left[check, i], p1_left[check, i], p0_right[check, j], p1_right[check, j]
    ) - (radius[i] + radius[j])
    bound[check, i, j] = exact
    return bound.min(axis=(1, 2))


@dataclass(frozen=True)
class PairReach:
    """Per pair (m pairs) results of ``evaluate_pairs``.

    reachable : (m,) bool; assignment : (m,) int8 — 0 'ab', 1 'ba', −1 none
    arm_arm_clearance : (m,) exact arm–arm clearance of the reported check [m] (NaN: none)
    environment_clearance : (m,) both arms' table/pedestal/object clearance, capped [m]
    joint_limit_margin : (m,) [rad]; manipulability_a, manipulability_b : (m,) [m³]
    n_solutions : (m,) passing checks over both assignments
    n_checks : (m,) checks (both arms valid) over both assignments
    q_left, q_right : (m, j) the reported configurations [rad] (NaN: none)
    n_exact : checks that needed the exact capsule distances (the others passed on boxes)
    """

    reachable: np.ndarray
    assignment: np.ndarray
    arm_arm_clearance: np.ndarray
    environment_clearance: np.ndarray
    joint_limit_margin: np.ndarray
    manipulability_a: np.ndarray
    manipulability_b: np.ndarray
    n_solutions: np.ndarray
    n_checks: np.ndarray
    q_left: np.ndarray
    q_right: np.ndarray
    n_exact: int

    @property
    def reason(self) -> list[str | None]:
        """None when reachable; 'no_ik' when no assignment has valid solutions on both arms;
        'arm_collision' when every check came closer than the margin."""
        return [
            None if r else ("no_ik" if c == 0 else "arm_collision")
            for r, c in zip(self.reachable.tolist(), self.n_checks.tolist(), strict=True)
        ]


def evaluate_pairs(
    left: ArmSolutions,
    right: ArmSolutions,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    radius: np.ndarray,
    config: ReachConfig,
    swap: bool = True,
) -> PairReach:
    """Reachability of m pairs given per-grasp solutions of both arms.

    grasp_a, grasp_b : (m,) row indices into ``left`` / ``right`` (with ``swap`` both solved for
        the same grasps; without it grasp a's rows of ``left``, grasp b's of ``right``)
    radius : (c,) capsule radii of the arm model
    swap : try both assignments (``ab`` and ``ba``); False: ``ab`` only (mixed pairs)
    """
    m = len(grasp_a)
    # checks: (pair, assignment, left slot, right slot) with valid solutions on both arms
    if swap:
        left_grasp = np.stack([grasp_a, grasp_b], axis=1)  # (m, 2): the grasp the left arm takes
        right_grasp = np.stack([grasp_b, grasp_a], axis=1)
    else:  # (m, 1): the left arm takes grasp a, the right arm grasp b
        left_grasp, right_grasp = grasp_a[:, None], grasp_b[:, None]
    mask = left.valid[left_grasp][:, :, :, None] & right.valid[right_grasp][:, :, None, :]
    pair, assignment, slot_left, slot_right = np.nonzero(mask)  # row-major: deterministic order
    gl = left_grasp[pair, assignment]
    gr = right_grasp[pair, assignment]

    gap = np.maximum(
        left.box_min[gl, slot_left] - right.box_max[gr, slot_right],
        right.box_min[gr, slot_right] - left.box_max[gl, slot_left],
    ).max(axis=-1)
    clearance = np.full(len(pair), np.nan)
    near = np.nonzero(gap <= config.arm_margin_m)[0]
    for start in range(0, len(near), config.batch_checks):  # batches bound memory only
        rows = near[start : start + config.batch_checks]
        clearance[rows] = arm_arm_clearance(
            left.p0[gl[rows], slot_left[rows]],
            left.p1[gl[rows], slot_left[rows]],
            right.p0[gr[rows], slot_right[rows]],
            right.p1[gr[rows], slot_right[rows]],
            radius,
            exact_below=config.arm_margin_m,
        )
    passing = (gap > config.arm_margin_m) | (clearance > config.arm_margin_m)

    manip_left = left.manipulability[gl, slot_left]
    manip_right = right.manipulability[gr, slot_right]
    # report per pair: a passing check with the largest min(manipulability); else the closest miss
    preference = np.where(passing, np.minimum(manip_left, manip_right), clearance)
    order = np.lexsort((np.arange(len(pair)), -preference, ~passing, pair))
    first = order[np.unique(pair[order], return_index=True)[1]]  # one check per pair with checks
    chosen_pair = pair[first]

    # exact clearance of the reported checks that passed on boxes alone
    unknown = first[~(clearance[first] < config.arm_margin_m)]  # NaN or a bound: recompute
    if len(unknown):
        clearance[unknown] = arm_arm_clearance(
            left.p0[gl[unknown], slot_left[unknown]],
            left.p1[gl[unknown], slot_left[unknown]],
            right.p0[gr[unknown], slot_right[unknown]],
            right.p1[gr[unknown], slot_right[unknown]],
            radius,
        )

    def per_pair(values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        out = np.full((m, *values.shape[1:]), fill)
        out[chosen_pair] = values[first]
        return out

    ab = assignment == 0
    manip_a = np.where(ab, manip_left, manip_right)
    manip_b = np.where(ab, manip_right, manip_left)
    margin = np.minimum(left.joint_margin[gl, slot_left], right.joint_margin[gr, slot_right])
    single = np.minimum.reduce(
        [
            left.environment_clearance[gl, slot_left],
            right.environment_clearance[gr, slot_right],
            np.fmin(left.object_clearance[gl, slot_left], np.inf),
            np.fmin(right.object_clearance[gr, slot_right], np.inf),
        ]
    )
    reachable = np.zeros(m, dtype=bool)
    reachable[chosen_pair] = passing[first]
    chosen_assignment = np.full(m, -1, dtype=np.int8)
    chosen_assignment[chosen_pair[passing[first]]] = assignment[first][passing[first]]
    return PairReach(
        reachable=reachable,
        assignment=chosen_assignment,
        arm_arm_clearance=per_pair(clearance),
        environment_clearance=per_pair(single),
        joint_limit_margin=per_pair(margin),
        manipulability_a=per_pair(manip_a),
        manipulability_b=per_pair(manip_b),
        n_solutions=np.bincount(pair[passing], minlength=m).astype(np.int32),
        n_checks=np.bincount(pair, minlength=m).astype(np.int32),
        q_left=per_pair(left.q[gl, slot_left]),
        q_right=per_pair(right.q[gr, slot_right]),
        n_exact=len(near),
    )


def cloud_bounds(model: ArmModel, config: ReachConfig) -> tuple[float, float]:
    """Distances the cloud check needs [m]: exact up to radius + horizon + a sample step (a
    capsule sample), lower bounds up to half the longest capsule beyond that (its midpoint)."""
    longest = float(np.linalg.norm(model.capsule_p1 - model.capsule_p0, axis=1).max())
    exact = config.clearance_horizon_m + float(model.capsule_radius.max()) + config.sample_spacing_m
    return exact, exact + longest / 2.0


def table_box(table_size_m: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The table (docs/spec.md §6) as a box whose top is z = 0, centred on the origin: (min, max)
    [m]."""
    sx, sy, sz = table_size_m
    return np.array([-sx / 2, -sy / 2, -sz]), np.array([sx / 2, sy / 2, 0.0])


@dataclass(frozen=True)
class SceneReach:
    """Everything ``scene_reach`` stores for one scene, plus each arm's solutions.

    The object check runs only for grasps whose partner the other arm reaches: ``valid`` rows
    of the other grasps (NaN ``object_clearance``) passed the limits and the table only.
    """

    pairs: PairReach
    left: ArmSolutions
    right: ArmSolutions
    grasp_ids: np.ndarray  # (n,) grasp id of each solved row of ``left``
    right_grasp_ids: np.ndarray  # (n',) of ``right``: ``grasp_ids`` unless the pairs are mixed


def scene_reach(
    setup: ArmSetup,
    T_world_object: np.ndarray,
    grasp_poses: dict[int, np.ndarray] | np.ndarray,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    cloud: np.ndarray | None,
    table_size_m: tuple[float, float, float],
    config: ReachConfig,
    model_b: ArmModel | None = None,
) -> SceneReach:
    """Reachability of a scene's pairs.

    T_world_object : (4, 4) the object's placement (``scenes.T_world_object``)
    grasp_poses : (g, 4, 4) ``T_object_tcp`` indexed by grasp id
    grasp_a, grasp_b : (m,) grasp ids of each pair
    cloud : (p, 3) the object's points in the world frame [m], or None to skip the object check
    model_b : mixed pairs: the right arm's model, carrying arm B's gripper
        (``setup.with_gripper(gripper_b).model``); the left arm then carries ``setup.model``'s
        gripper and takes grasp a, the right arm grasp b (``ab`` only). None: both arms carry
        ``setup.model``'s gripper and either may take either grasp.
    """
    mixed = model_b is not None
    if mixed:
        grasp_ids, rows_a = np.unique(grasp_a, return_inverse=True)
        right_ids, rows_b = np.unique(grasp_b, return_inverse=True)
    else:
        grasp_ids, inverse = np.unique(np.concatenate([grasp_a, grasp_b]), return_inverse=True)
        rows_a, rows_b = inverse[: len(grasp_a)], inverse[len(grasp_a) :]
        right_ids = grasp_ids
    poses = np.asarray(grasp_poses)
    table_min, table_max = table_box(table_size_m)
    obstacles = (
        np.vstack([table_min, setup.obstacle_min]),
        np.vstack([table_max, setup.obstacle_max]),
    )
    arms = ((setup.model, grasp_ids), (model_b or setup.model, right_ids))
    left, right = (
        solve_arm(model, base, T_world_object @ poses[ids], obstacles, None, config)
        for base, (model, ids) in zip(setup.T_world_base, arms, strict=True)
    )
    if cloud is not None and len(cloud):
        # the object check (the costliest) only for grasps whose pair partner the other arm
        # reaches in some assignment: the other grasps' pairs are decided without it
        has_left = np.asarray(left.valid.any(axis=1))
        has_right = np.asarray(right.valid.any(axis=1))
        need_left = np.zeros(len(grasp_ids), dtype=bool)
        need_right = np.zeros(len(right_ids), dtype=bool)
        assignments = ((rows_a, rows_b),) if mixed else ((rows_a, rows_b), (rows_b, rows_a))
        for on_left, on_right in assignments:
            both = has_left[on_left] & has_right[on_right]
            need_left[on_left[both]] = True
            need_right[on_right[both]] = True
        exact, cull = cloud_bounds(setup.model, config)
        tree = (
            CloudDistance(  # built only now: a scene that needs no object check skips it
                np.asarray(cloud, dtype=np.float64),
                exact,
                cull,
                config.object_clearance_m,
                config.cloud_voxel_m,
                config.cull_voxel_m,
            )
            if need_left.any() or need_right.any()
            else None
        )
        left, right = check_objects(
            setup.model, [left, right], [need_left, need_right], tree, config
        )
    radius = setup.model.capsule_radius  # the arm's capsules: the same whichever gripper
    pairs = evaluate_pairs(left, right, rows_a, rows_b, radius, config, swap=not mixed)
    return SceneReach(
        pairs=pairs, left=left, right=right, grasp_ids=grasp_ids, right_grasp_ids=right_ids
    )


def reach_record(pair_id: np.ndarray, setup_name: str, pairs: PairReach | None) -> ScenePairReach:
    """The ``scene_reach`` record of one scene (``schemas.records.ScenePairReach``).

    pairs None: a scene without a placement (status 'skipped'): zero rows.
    """
    if pairs is None:
        return ScenePairReach.empty(setup_name)
    return ScenePairReach(
        pair_id=np.asarray(pair_id, dtype=np.int32),
        setup=setup_name,
        reachable=pairs.reachable,
        assignment=pairs.assignment,
        reason=pairs.reason,
        min_clearance_m=pairs.arm_arm_clearance,
        environment_clearance_m=pairs.environment_clearance,
        joint_limit_margin_rad=pairs.joint_limit_margin,
        manipulability_a=pairs.manipulability_a,
        manipulability_b=pairs.manipulability_b,
        n_solutions=pairs.n_solutions,
        n_checks=pairs.n_checks,
        q_left=pairs.q_left,
        q_right=pairs.q_right,
    )

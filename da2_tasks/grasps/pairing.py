"""From an object's single grasps to its labelled, pruned grasp pairs (docs/spec.md §5, paper
§III-C).

Pipeline of ``label_pairs``:

1. candidates: all unordered combinations ``i < j`` of the object's grasps — with mixed pairs
   (arm B carries another gripper, ``gripper_b``) every grasp of arm A's gripper with every
   grasp of arm B's (``GraspSet.gripper`` 0 and 1), grasp_a always arm A's; those whose TCP
   centres are closer than ``min_pair_distance_m`` are dropped;
2. ω for every remaining combination, in batches of ``batch_pairs`` (per-grasp wrenches are
   added, nothing 6×12 is built); λ_min(GGᵀ) only for the ω-survivors;
3. force closure: ``ω < omega_max`` and ``λ_min ≥ lambda_eps_m2``;
4. the force-closure pairs are sorted by ω (stable), split into three equal ω-terciles
   (``np.array_split``); each tercile is ranked by the ``prune_rank`` strategy and its first
   ``per_tercile`` pairs are selected;
5. gripper–gripper collisions (incl. approach sweeps; arm A's boxes against arm B's, each
   grasp with its own gripper's) are checked on the selected pairs only; a
   colliding pair is replaced by the next pair in its tercile's ranking, i.e. each tercile keeps
   the first ``per_tercile`` collision-free pairs of its ranking (checked in vectorised chunks);
6. σ_m and cos θ_G for the kept pairs.

Output order: by (tercile, ω), ties in (grasp_a, grasp_b) order — the order of ``pair_id``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from da2_tasks.config import PairConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import grippers_collide
from da2_tasks.grasps.gripper import Gripper
from schemas.records import GraspSet, PairSet  # the grasps and pairs tables' records

KERNEL_VERSION = "pairing-1"  # bump when label_pairs or the measures change their output

N_TERCILES = 3  # paper §III-C: the force-closure pairs are split into three ω-parts
_MIN_CHECK = 64  # smallest gripper-collision chunk (one vectorised call per chunk)


# ---------------------------------------------------------------------------------------------
# Pruning strategies: rank one tercile's force-closure pairs, best first
# ---------------------------------------------------------------------------------------------

RankFn = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _rank_random(msv: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random order (the authors' code; keeps the variety of dexterity)."""
    return rng.permutation(len(msv))


def _rank_msv(msv: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Largest σ_m first (stable: ties keep ω order)."""
    return np.argsort(-msv, kind="stable")


PRUNE_RANKS: dict[str, RankFn] = {"random": _rank_random, "msv": _rank_msv}


# ---------------------------------------------------------------------------------------------
# The kernel
# ---------------------------------------------------------------------------------------------


def label_pairs(
    grasps: GraspSet,
    config: PairConfig,
    gripper: Gripper,
    approach_distance_m: float,
    rng: np.random.Generator,
    gripper_b: Gripper | None = None,
) -> PairSet:
    """Label and prune an object's grasp pairs (docs/spec.md §5).

    λ_min ≥ ε of the ω-survivors is decided by ``measures.lambda_min_certified`` (a 3×3 Schur
    complement test) and by ``eigvalsh`` only for the pairs it cannot certify; λ_min's value
    is computed by ``eigvalsh`` for the kept pairs (all force-closure pairs when ranking by
    σ_m). The table equals ``_label_pairs(..., certify=False)`` (every ω-survivor through
    ``eigvalsh``) bit for bit (tests/test_measures.py).

    grasps : the object's single grasps (object frame)
    config : thresholds, pruning sizes and strategy, batch size
    gripper, approach_distance_m : collision model and its approach sweep [m]
    rng : the object's pruning generator; the result is a function of its state
    gripper_b : arm B's gripper when it is another (mixed pairs): each pair is one grasp of
        ``gripper`` (``grasps.gripper`` 0, grasp_a) and one of ``gripper_b`` (1, grasp_b)

    stats (all int, plus ``reason`` when no pair is kept):
    n_candidates (C(g, 2); mixed: g_A · g_B), n_too_close, n_omega_fail, n_lambda_fail (pairs ε
    removed), n_force_closure,
    n_gripper_collisions_replaced (selected pairs found colliding, each replaced by the next of
    its tercile when one is left), n_kept. n_candidates = n_too_close + n_omega_fail +
    n_lambda_fail + n_force_closure.
    """
    return _label_pairs(grasps, config, gripper, approach_distance_m, rng, True, gripper_b)


def _label_pairs(
    grasps: GraspSet,
    config: PairConfig,
    gripper: Gripper,
    approach_distance_m: float,
    rng: np.random.Generator,
    certify: bool,
    gripper_b: Gripper | None = None,
) -> PairSet:
    """``label_pairs``; ``certify=False``: λ_min of every ω-survivor by ``eigvalsh`` (the
    reference the certified path is compared with)."""
    if config.prune_rank not in PRUNE_RANKS:
        raise ValueError(
            f"unknown prune_rank {config.prune_rank!r}; choose one of {sorted(PRUNE_RANKS)}"
        )
    n_grasps = len(grasps)
    if gripper_b is None:
        n_candidates = n_grasps * (n_grasps - 1) // 2
        batches = _combination_batches(n_grasps, config.batch_pairs)
    else:
        assert grasps.gripper is not None
        rows_a, rows_b = np.flatnonzero(grasps.gripper == 0), np.flatnonzero(grasps.gripper == 1)
        n_candidates = len(rows_a) * len(rows_b)
        batches = _cross_batches(rows_a, rows_b, config.batch_pairs)
    stats: dict[str, Any] = {
        "n_candidates": n_candidates,
        "n_too_close": 0,
        "n_omega_fail": 0,
        "n_lambda_fail": 0,
        "n_force_closure": 0,
        "n_gripper_collisions_replaced": 0,
        "n_kept": 0,
    }
    if gripper_b is None and n_grasps < 2:
        return _empty(stats, f"fewer than 2 grasps ({n_grasps})")
    if gripper_b is not None and n_candidates == 0:
        return _empty(
            stats,
            f"no grasp of one gripper ({len(rows_a)} of {gripper.name}, "
            f"{len(rows_b)} of {gripper_b.name})",
        )

    closure = _force_closure_pairs(grasps, config, stats, batches, certify)
    if closure is None:
        return _empty(stats, "no force-closure pair")
    index_a, index_b, omega, lambda_min = closure
    gram = measures.grasp_gram(grasps.contact1, grasps.contact2)

    def fill_lambda(rows: np.ndarray) -> None:
        """λ_min by ``eigvalsh`` where the certificate left it unknown (NaN)."""
        rows = rows[np.isnan(lambda_min[rows])]
        if len(rows):
            lambda_min[rows] = measures.pair_lambda_min(
                gram, index_a[rows], index_b[rows], _threads(config)
            )

    order = stable_argsort(omega)  # ω ascending, ties in (i, j) order
    terciles = np.array_split(order, N_TERCILES)
    # Up to per_tercile from each part, and max_pairs in all (split as evenly as possible).
    shares = np.array_split(np.arange(config.max_pairs), N_TERCILES)
    quotas = [min(config.per_tercile, len(share)) for share in shares]
    rank = PRUNE_RANKS[config.prune_rank]
    if config.prune_rank != "random":  # "random" needs only the count of each tercile
        fill_lambda(np.arange(len(lambda_min)))
    msv_all = measures.msv(lambda_min)
    kept_parts, tercile_parts = [], []
    for tercile_id, (members, quota) in enumerate(zip(terciles, quotas, strict=True)):
        ranked = members[rank(msv_all[members], rng)]  # this tercile, best first
        kept = _first_collision_free(
            ranked,
            quota,
            index_a,
            index_b,
            grasps.poses,
            (gripper, gripper_b),
            approach_distance_m,
            stats,
        )
        kept_parts.append(kept)
        tercile_parts.append(np.full(len(kept), tercile_id, dtype=np.int8))
    position = np.empty(len(order), dtype=np.int64)
    position[order] = np.arange(len(order))  # rank of each force-closure pair in ω order
    kept = np.concatenate(kept_parts)
    tercile = np.concatenate(tercile_parts)
    output_order = np.argsort(position[kept], kind="stable")  # (tercile, ω): terciles are ω-ordered
    kept, tercile = kept[output_order], tercile[output_order]

    stats["n_kept"] = len(kept)
    if len(kept) == 0:
        return _empty(stats, "the grippers of every force-closure pair collide")
    fill_lambda(kept)  # the same eigvalsh numbers the filter would have computed
    msv_all[kept] = measures.msv(lambda_min[kept])
    # λ_min comes from the filter stage, so the kept pairs satisfy λ_min ≥ ε exactly as tested.
    _, cos = measures.pair_eigen_measures(
        gram, index_a[kept], index_b[kept], config.eigen_tol, _threads(config)
    )
    return PairSet(
        grasp_a=index_a[kept],
        grasp_b=index_b[kept],
        omega=omega[kept],
        msv=msv_all[kept],
        lambda_min=lambda_min[kept],
        cos_theta_g=cos,
        tercile=tercile,
        stats=stats,
    )


def _force_closure_pairs(
    grasps: GraspSet,
    config: PairConfig,
    stats: dict[str, Any],
    batches: Iterator[tuple[np.ndarray, np.ndarray]],
    certify: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Index pairs, ω and λ_min of all force-closure pairs among the candidate ``batches``
    (``_combination_batches`` or, mixed, ``_cross_batches``).

    certify : decide λ_min ≥ ε by ``measures.lambda_min_certified`` where it can; those pairs'
        λ_min is NaN (not computed) in the result. Otherwise ``eigvalsh`` for every ω-survivor.
    """
    centres = grasps.poses[:, :3, 3]
    wrench = measures.grasp_wrench(grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2)
    gram = measures.grasp_gram(grasps.contact1, grasps.contact2)  # (g, 6, 6)
    min_distance_sq = config.min_pair_distance_m**2
    found: list[tuple[np.ndarray, ...]] = []
    for index_a, index_b in batches:
        gap = centres[index_a] - centres[index_b]
        far = np.einsum("ni,ni->n", gap, gap) >= min_distance_sq
        stats["n_too_close"] += int(np.count_nonzero(~far))
        index_a, index_b = index_a[far], index_b[far]
        omega = measures.omega(wrench[index_a], wrench[index_b])
        stable = omega < config.omega_max
        stats["n_omega_fail"] += int(np.count_nonzero(~stable))
        index_a, index_b, omega = index_a[stable], index_b[stable], omega[stable]
        certified = (
            measures.lambda_min_certified(gram, index_a, index_b, config.lambda_eps_m2)
            if certify
            else None
        )
        if certified is None:
            lambda_min = measures.pair_lambda_min(gram, index_a, index_b, _threads(config))
            closure = lambda_min >= config.lambda_eps_m2
        else:
            lambda_min = np.full(len(index_a), np.nan)
            rest = np.flatnonzero(~certified)
            if len(rest):
                lambda_min[rest] = measures.pair_lambda_min(
                    gram, index_a[rest], index_b[rest], _threads(config)
                )
            closure = certified | (lambda_min >= config.lambda_eps_m2)
        stats["n_lambda_fail"] += int(np.count_nonzero(~closure))
        found.append((index_a[closure], index_b[closure], omega[closure], lambda_min[closure]))
    index_a, index_b, omega, lambda_min = (
        np.concatenate(column) for column in zip(*found, strict=True)
    )
    stats["n_force_closure"] = len(omega)
    if len(omega) == 0:
        return None
    return index_a.astype(np.int64), index_b.astype(np.int64), omega, lambda_min


def _combination_batches(n: int, batch_pairs: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield all index pairs i < j of n items, row-major, in batches of about batch_pairs.

    A batch holds whole rows i (at least one), so memory stays O(batch_pairs + n).
    Yields (index_a, index_b), each (k,) int64.
    """
    per_row = np.arange(n - 1, -1, -1, dtype=np.int64)  # row i pairs with j = i+1 .. n-1
    ends = np.cumsum(per_row)
    row = 0
    while row < n - 1:
        done = ends[row - 1] if row > 0 else 0
        last = max(row + 1, int(np.searchsorted(ends, done + batch_pairs, side="right")))
        last = min(last, n - 1)
        rows = np.arange(row, last, dtype=np.int64)
        counts = per_row[row:last]
        index_a = np.repeat(rows, counts)
        first_of_row = np.repeat(np.cumsum(counts) - counts, counts)
        index_b = index_a + 1 + (np.arange(len(index_a), dtype=np.int64) - first_of_row)
        yield index_a, index_b
        row = last


def _first_collision_free(
    ranked: np.ndarray,
    quota: int,
    index_a: np.ndarray,
    index_b: np.ndarray,
    poses: np.ndarray,
    grippers: tuple[Gripper, Gripper | None],
    approach_distance_m: float,
    stats: dict[str, Any],
) -> np.ndarray:
    """The first ``quota`` entries of ``ranked`` whose grippers (arm A's, arm B's or None: the
    same) do not collide.

    Equivalent to selecting the first ``quota`` and replacing each colliding one by the next
    unchecked entry. Checked in vectorised chunks of at least ``_MIN_CHECK`` pairs (fewer rounds
    when collisions are frequent); pairs checked past the last one needed are not counted.
    """
    kept: list[np.ndarray] = []
    n_kept, cursor = 0, 0
    while n_kept < quota and cursor < len(ranked):
        need = quota - n_kept
        chunk = ranked[cursor : cursor + max(need, _MIN_CHECK)]
        collide = grippers_collide(
            grippers[0],
            poses[index_a[chunk]],
            poses[index_b[chunk]],
            approach_distance_m,
            grippers[1],
        )
        free = np.flatnonzero(~collide)
        used = len(chunk) if len(free) < need else free[need - 1] + 1  # entries consumed
        stats["n_gripper_collisions_replaced"] += int(np.count_nonzero(collide[:used]))
        kept.append(chunk[free[:need]])
        n_kept += len(kept[-1])
        cursor += used
    return np.concatenate(kept) if kept else np.zeros(0, dtype=np.int64)


def _cross_batches(
    rows_a: np.ndarray, rows_b: np.ndarray, batch_pairs: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield every pair (a, b) of a row of ``rows_a`` and one of ``rows_b`` (mixed pairs),
    ordered by a then b, in batches of whole a-rows (at least one, about batch_pairs pairs).
    Yields (index_a, index_b), each (k,) int64."""
    per_batch = max(1, batch_pairs // max(len(rows_b), 1))
    rows_b = rows_b.astype(np.int64)
    for start in range(0, len(rows_a) if len(rows_b) else 0, per_batch):
        rows = rows_a[start : start + per_batch].astype(np.int64)
        yield np.repeat(rows, len(rows_b)), np.tile(rows_b, len(rows))


def stable_argsort(values: np.ndarray) -> np.ndarray:
    """``np.argsort(values, kind="stable")`` of a 1-d float array without NaN, ~5× faster.

    numpy's stable sort of floats is a merge sort; its default sort is SIMD-vectorised but
    leaves equal values in any order. So: the default sort, then each run of equal values
    (rare: ω is a continuous measure) put back in index order — the stable order exactly.
    """
    order = np.argsort(values)
    ordered = values[order]
    tied = ordered[1:] == ordered[:-1]  # position k + 1 equals position k
    if not tied.any():
        return order
    in_run = np.zeros(len(order), dtype=bool)
    in_run[1:] |= tied
    in_run[:-1] |= tied
    run = np.cumsum(np.concatenate([[True], ~tied]))  # one id per run of equal values
    where = np.flatnonzero(in_run)
    order[where] = order[where][np.lexsort((order[where], run[where]))]
    return order


def _threads(config: PairConfig) -> int | None:
    return config.threads or None  # 0: every core this process may use


def _empty(stats: dict[str, Any], reason: str) -> PairSet:
    stats["n_kept"] = 0
    stats["reason"] = reason
    empty_float = np.zeros(0, dtype=np.float64)
    return PairSet(
        grasp_a=np.zeros(0, dtype=np.int64),
        grasp_b=np.zeros(0, dtype=np.int64),
        omega=empty_float,
        msv=empty_float.copy(),
        lambda_min=empty_float.copy(),
        cos_theta_g=empty_float.copy(),
        tercile=np.zeros(0, dtype=np.int8),
        stats=stats,
    )

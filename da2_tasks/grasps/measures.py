"""Dexterity measures of a dual-arm grasp pair (docs/spec.md §5, paper §III-C).

A pair's four contacts are ``p = [a.p1, a.p2, b.p1, b.p2]`` (object frame) with friction-cone
axes ``c_i = −n_i`` (``n`` outward unit normals). ``G_i = [I₃; [p_i]×]`` and
``G = [G_1 … G_4]`` (6×12). Everything here is additive over the two grasps of a pair:

- ``G c = w_a + w_b`` with the per-grasp wrench ``w = [c1 + c2; p1×c1 + p2×c2]`` (6,);
- ``G Gᵀ = M_a + M_b`` with the per-grasp Gram matrix ``M = Σ_i G_i G_iᵀ`` (6×6), where
  ``G_i G_iᵀ = [[I, −[p]×], [[p]×, |p|² I − p pᵀ]]``.

So the kernels take per-grasp arrays computed once per object (``grasp_wrench``,
``grasp_gram``) and per-pair sums of them; the 6×12 G is never built. Eigenvalue problems are
symmetric 6×6 (``np.linalg.eigvalsh``; the major eigenvector of cos θ_G from a 3×3 null
vector in the generic case, batched ``eigh`` otherwise), split over a few threads (LAPACK
releases the GIL; each matrix is solved independently, so results do not depend on the split).

All measures are invariant under swapping the arms and under the order of the contacts
(addition is commutative). ω and λ_min depend on the object-frame origin (torques do), as in
the paper; they are invariant under rotations of the object frame, and cos θ_G under rotations
about the gravity axis z.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from da2_tasks.config import PairConfig

GRAVITY_WRENCH = np.array(
    [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]
)  # ĝ₆: gravity, a unit force (docs/spec.md §5)
GRAVITY = GRAVITY_WRENCH[:3]  # (0, 0, −1): the object frame is z-up
VF_MIN_NORM = 1e-9  # docs/spec.md §5: cos θ_G = 0 when the major axis has (almost) no force part
_PROJECTION_MIN_NORM = 1e-12  # ‖P_E ĝ₆‖ below this is rounding: ĝ₆ ⟂ E, take E's top eigenvector
_RANK_TWO_MIN = 1e-8  # A(λ_max) is rank 2 when σ₁σ₂ ≥ this·‖A‖²_F (else eigh decides)
_CHUNK_PAIRS = 4096  # pairs per LAPACK batch: a chunk's 6×6 stack (1.2 MB) stays in cache


def default_threads() -> int:
    """CPU cores this process may use (the default thread count of the eigen kernels)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


# ---------------------------------------------------------------------------------------------
# Per-grasp quantities (computed once per object)
# ---------------------------------------------------------------------------------------------


def grasp_wrench(
    contact1: np.ndarray, contact2: np.ndarray, normal1: np.ndarray, normal2: np.ndarray
) -> np.ndarray:
    """Resultant wrench of one grasp's unit cone-axis forces, ``[c1 + c2; p1×c1 + p2×c2]``.

    contact1, contact2 : (g, 3) float64 — contacts in the object frame [m]
    normal1, normal2 : (g, 3) float64 — outward unit surface normals (c = −n)
    Returns (g, 6) float64 — force [1] and torque [m] about the object-frame origin.
    """
    axis1 = -np.asarray(normal1, dtype=np.float64)
    axis2 = -np.asarray(normal2, dtype=np.float64)
    force = axis1 + axis2  # (g, 3)
    torque = np.cross(contact1, axis1) + np.cross(contact2, axis2)  # (g, 3)
    return np.concatenate([force, torque], axis=1)


def grasp_gram(contact1: np.ndarray, contact2: np.ndarray) -> np.ndarray:
    """One grasp's share of ``G Gᵀ``: ``M = G_1 G_1ᵀ + G_2 G_2ᵀ``.

    contact1, contact2 : (g, 3) float64 — contacts in the object frame [m]
    Returns (g, 6, 6) float64, symmetric: ``[[2 I, −[s]×], [[s]×, Q]]`` with ``s = p1 + p2``
    [m] and ``Q = Σ (|p|² I − p pᵀ)`` [m²].
    """
    p1 = np.asarray(contact1, dtype=np.float64)
    p2 = np.asarray(contact2, dtype=np.float64)
    g = len(p1)
    s = p1 + p2  # (g, 3)
    skew = np.zeros((g, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -s[:, 2], s[:, 1], -s[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = s[:, 2], -s[:, 1], s[:, 0]
    outer = p1[:, :, None] * p1[:, None, :] + p2[:, :, None] * p2[:, None, :]  # (g, 3, 3)
    squared = np.einsum("gi,gi->g", p1, p1) + np.einsum("gi,gi->g", p2, p2)  # (g,)
    gram = np.zeros((g, 6, 6))
    gram[:, :3, :3] = 2.0 * np.eye(3)
    gram[:, :3, 3:] = -skew
    gram[:, 3:, :3] = skew
    gram[:, 3:, 3:] = squared[:, None, None] * np.eye(3) - outer
    return gram


# ---------------------------------------------------------------------------------------------
# Pair measures
# ---------------------------------------------------------------------------------------------


def omega(wrench_a: np.ndarray, wrench_b: np.ndarray) -> np.ndarray:
    """Grasp stability ``ω = ‖G c‖₂ = ‖w_a + w_b‖₂`` (the 2-norm, not squared).

    wrench_a, wrench_b : (n, 6) float64 — per-grasp wrenches (``grasp_wrench``) of the arms
    Returns (n,) float64 — lower is better; force-closure relaxation keeps ω < 1.
    """
    total = wrench_a + wrench_b  # (n, 6)
    return np.sqrt(np.einsum("ni,ni->n", total, total))


def msv(lambda_min: np.ndarray) -> np.ndarray:
    """Minimum singular value ``σ_m = sqrt(max(λ_min, 0))`` [m] of G from λ_min(GGᵀ) [m²]."""
    return np.sqrt(np.maximum(lambda_min, 0.0))


def lambda_min(gram: np.ndarray, threads: int | None = None) -> np.ndarray:
    """Smallest eigenvalue of the pairs' ``G Gᵀ`` (symmetric ``eigvalsh``, never an SVD).

    gram : (n, 6, 6) float64 — ``M_a + M_b`` per pair
    threads : worker threads (default: the usable cores)
    Returns (n,) float64 [m²].
    """

    def kernel(lo: int, hi: int) -> tuple[np.ndarray]:
        return (np.linalg.eigvalsh(gram[lo:hi])[:, 0],)

    return _map_ranges(kernel, len(gram), threads)[0]


def pair_lambda_min(
    grasp_grams: np.ndarray, index_a: np.ndarray, index_b: np.ndarray, threads: int | None = None
) -> np.ndarray:
    """``lambda_min`` of the pairs (index_a, index_b), adding the per-grasp Gram matrices chunk
    by chunk (no (n, 6, 6) array is built: memory stays O(chunk)).

    grasp_grams : (g, 6, 6) float64 — ``grasp_gram`` of the object's grasps
    index_a, index_b : (n,) int — the pairs' grasp indices
    Returns (n,) float64 [m²].
    """

    def kernel(lo: int, hi: int) -> tuple[np.ndarray]:
        gram = grasp_grams[index_a[lo:hi]] + grasp_grams[index_b[lo:hi]]  # (chunk, 6, 6)
        return (np.linalg.eigvalsh(gram)[:, 0],)

    return _map_ranges(kernel, len(index_a), threads)[0]


def lambda_min_certified(
    grasp_grams: np.ndarray, index_a: np.ndarray, index_b: np.ndarray, epsilon: float
) -> np.ndarray | None:
    """Pairs whose ``λ_min(M_a + M_b) ≥ epsilon`` is certified without an eigenvalue problem.

    A pair's matrix is ``[[4 I, B], [Bᵀ, Q]]`` (each grasp's force block is exactly 2 I), so
    for t < 4: ``λ_min ≥ t`` ⟺ the 3×3 Schur complement ``S = Q − t I − BᵀB / (4 − t)`` is
    positive semi-definite, with ``BᵀB = |s|² I − s sᵀ`` (``B = −[s]×``). The test is three
    LDLᵀ pivots of S > 0 at ``t = epsilon + δ``, ``δ = 1e-9·(4 + max trace Q_g)``: a margin
    ~10⁴ times the rounding of both this test and ``eigvalsh`` on these matrices, so every
    certified pair also has ``eigvalsh``'s λ_min ≥ epsilon. Pairs not certified (near the
    threshold or below it) must go through ``pair_lambda_min``: the decision is then exactly
    the eigenvalue one. About 40 flops per pair instead of a 6×6 ``eigvalsh``.

    grasp_grams : (g, 6, 6) ``grasp_gram``; index_a, index_b : (n,) the pairs' grasp indices
    Returns (n,) bool, or None when the grams are not of the pair form (no certificate).
    """
    force = grasp_grams[:, :3, :3]
    if not np.array_equal(force, np.broadcast_to(2.0 * np.eye(3), force.shape)):
        return None
    torque = grasp_grams[:, 3:, 3:]
    delta = 1e-9 * (4.0 + float(np.trace(torque, axis1=1, axis2=2).max(initial=0.0)))
    t = float(epsilon) + delta
    if not t < 4.0:
        return None
    # s of B = −[s]×: the lower-left block is [s]× (rows 3..5, columns 0..2)
    s_grasp = np.stack(
        [grasp_grams[:, 5, 1], grasp_grams[:, 3, 2], grasp_grams[:, 4, 0]], axis=1
    )  # (g, 3)
    q_grasp = torque.reshape(-1, 9)[:, [0, 1, 2, 4, 5, 8]]  # (g, 6): Q00 Q01 Q02 Q11 Q12 Q22
    s = s_grasp[index_a] + s_grasp[index_b]  # (n, 3)
    q = q_grasp[index_a] + q_grasp[index_b]  # (n, 6)
    inv = 1.0 / (4.0 - t)
    s0, s1, s2 = s[:, 0], s[:, 1], s[:, 2]
    sq0, sq1, sq2 = s0 * s0, s1 * s1, s2 * s2
    a00 = q[:, 0] - t - (sq1 + sq2) * inv
    a11 = q[:, 3] - t - (sq0 + sq2) * inv
    a22 = q[:, 5] - t - (sq0 + sq1) * inv
    a01 = q[:, 1] + s0 * s1 * inv
    a02 = q[:, 2] + s0 * s2 * inv
    a12 = q[:, 4] + s1 * s2 * inv
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d1 = a00
        d2 = a11 - a01 * a01 / d1
        m = a12 - a02 * a01 / d1
        d3 = a22 - a02 * a02 / d1 - m * m / d2
        return (d1 > 0.0) & (d2 > 0.0) & (d3 > 0.0)


def cos_theta_g(
    gram: np.ndarray, eigen_tol: float = PairConfig.eigen_tol, threads: int | None = None
) -> np.ndarray:
    """``cos θ_G`` between gravity and the force ellipsoid's major axis (docs/spec.md §5).

    gram : (n, 6, 6) float64 — ``G Gᵀ`` per pair
    eigen_tol : eigenvalues within ``eigen_tol·λ_max`` of λ_max span the major eigenspace E
    Returns (n,) float64 in [0, 1] — higher is better.
    """
    return eigen_measures(gram, eigen_tol, threads)[1]


def eigen_measures(
    gram: np.ndarray, eigen_tol: float = PairConfig.eigen_tol, threads: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """λ_min and cos θ_G of symmetric 6×6 matrices (``eigvalsh`` plus the major eigenspace).

    gram : (n, 6, 6) float64 — ``G Gᵀ`` per pair (any symmetric matrices are accepted)
    Returns lambda_min (n,) [m²], cos_theta_g (n,) in [0, 1].
    """
    lambda_min, cos = _map_ranges(
        lambda lo, hi: _eigen_chunk(gram[lo:hi], eigen_tol), len(gram), threads
    )
    return lambda_min, cos


def pair_eigen_measures(
    grasp_grams: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    eigen_tol: float = PairConfig.eigen_tol,
    threads: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``eigen_measures`` of the pairs (index_a, index_b), gathering chunk by chunk.

    grasp_grams : (g, 6, 6) float64 — ``grasp_gram`` of the object's grasps
    index_a, index_b : (n,) int — the pairs' grasp indices
    Returns lambda_min (n,) [m²], cos_theta_g (n,) in [0, 1].
    """

    def kernel(lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
        gram = grasp_grams[index_a[lo:hi]] + grasp_grams[index_b[lo:hi]]  # (chunk, 6, 6)
        return _eigen_chunk(gram, eigen_tol)

    lambda_min, cos = _map_ranges(kernel, len(index_a), threads)
    return lambda_min, cos


def pair_measures(
    contacts: np.ndarray, normals: np.ndarray, eigen_tol: float = PairConfig.eigen_tol
) -> dict[str, np.ndarray]:
    """All measures of pairs given their four contacts (a convenience for small batches).

    contacts : (n, 4, 3) float64 — ``[a.p1, a.p2, b.p1, b.p2]`` in the object frame [m]
    normals : (n, 4, 3) float64 — outward unit normals at those contacts
    Returns a dict of (n,) float64 arrays: omega, lambda_min, msv, cos_theta_g.
    """
    wrench_a = grasp_wrench(contacts[:, 0], contacts[:, 1], normals[:, 0], normals[:, 1])
    wrench_b = grasp_wrench(contacts[:, 2], contacts[:, 3], normals[:, 2], normals[:, 3])
    gram = grasp_gram(contacts[:, 0], contacts[:, 1]) + grasp_gram(contacts[:, 2], contacts[:, 3])
    lam, cos = eigen_measures(gram, eigen_tol)
    return {
        "omega": omega(wrench_a, wrench_b),
        "lambda_min": lam,
        "msv": msv(lam),
        "cos_theta_g": cos,
    }


# ---------------------------------------------------------------------------------------------
# Internals
# ---------------------------------------------------------------------------------------------


def _eigen_chunk(gram: np.ndarray, eigen_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """λ_min and cos θ_G of a stack of symmetric 6×6 matrices (one thread's share).

    Eigenvalues come from ``eigvalsh``. Eigenvectors are needed only for the major eigenspace
    E, and in the generic case — E one-dimensional, the matrix of the pair form
    ``[[c I, B], [Bᵀ, Q]]`` (c = 4 for a pair: the force block is exactly 4·I) — the major
    eigenvector follows from a 3×3 null vector: with ``K (x; y) = λ (x; y)``,
    ``x = B y / (λ − c)`` and ``A(λ) y = 0`` for ``A(λ) = (λ − c)(Q − λ I) + BᵀB``,
    whose null vector is the largest cross product of two of its rows. Every other matrix (E of
    dimension ≥ 2, a numerically rank-deficient A, or not of that form) goes through
    ``_eigen_chunk_eigh``. Both give the same numbers to rounding (tests compare them).
    """
    eigenvalues = np.linalg.eigvalsh(gram)  # (n, 6) ascending
    lambda_max = eigenvalues[:, -1]  # (n,)
    tolerance = eigen_tol * np.abs(lambda_max)
    simple = eigenvalues[:, -2] < lambda_max - tolerance  # E is one-dimensional
    block = gram[:, 0, 0]  # c: the force block's diagonal
    simple &= np.all(gram[:, :3, :3] == block[:, None, None] * np.eye(3), axis=(1, 2))
    # Of that form, λ_max > c unless B = 0 (then c is triple): a 1-D E implies λ_max − c > tol.
    coupling = gram[:, :3, 3:]  # B (n, 3, 3)
    shift = lambda_max - block  # λ − c (n,)
    reduced = shift[:, None, None] * (gram[:, 3:, 3:] - lambda_max[:, None, None] * np.eye(3)) + (
        np.matmul(np.swapaxes(coupling, 1, 2), coupling)
    )  # A(λ_max) (n, 3, 3)
    rows = (reduced[:, 0], reduced[:, 1], reduced[:, 2])
    crosses = np.stack(
        [np.cross(rows[0], rows[1]), np.cross(rows[0], rows[2]), np.cross(rows[1], rows[2])], axis=1
    )  # (n, 3, 3): candidate null vectors
    cross_sq = np.einsum("nki,nki->nk", crosses, crosses)  # (n, 3)
    best = np.argmax(cross_sq, axis=1)
    scale_sq = np.einsum("nij,nij->n", reduced, reduced)  # ‖A‖_F²
    simple &= cross_sq[np.arange(len(best)), best] > (_RANK_TWO_MIN * scale_sq) ** 2
    torque = crosses[np.arange(len(best)), best]  # y, unnormalised (n, 3)
    force = np.einsum("nij,nj->ni", coupling, torque) / np.where(shift == 0.0, 1.0, shift)[:, None]
    force_sq = np.einsum("ni,ni->n", force, force)
    total_sq = force_sq + np.einsum("ni,ni->n", torque, torque)
    # ‖v_f‖ ≥ 1e-9 for the unit v = (x, y)/‖(x, y)‖ (a zero (x, y) means a rank-deficient A)
    has_force = (force_sq >= VF_MIN_NORM**2 * total_sq) & (force_sq > 0.0)
    cos = np.abs(force @ GRAVITY) / np.sqrt(np.where(has_force, force_sq, 1.0))
    cos = np.where(has_force, np.minimum(cos, 1.0), 0.0)
    hard = ~simple
    if np.any(hard):
        _, cos[hard] = _eigen_chunk_eigh(gram[hard], eigen_tol)
    return eigenvalues[:, 0], cos


def _eigen_chunk_eigh(gram: np.ndarray, eigen_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """λ_min and cos θ_G of any stack of symmetric 6×6 matrices, by ``eigh`` (the reference)."""
    eigenvalues, eigenvectors = np.linalg.eigh(gram)  # (n, 6) ascending, (n, 6, 6) columns
    lambda_max = eigenvalues[:, -1:]  # (n, 1)
    in_major = eigenvalues >= lambda_max - eigen_tol * np.abs(lambda_max)  # (n, 6): E's members
    # Project ĝ₆ onto E: coefficients ĝ₆·u_k for the eigenvectors u_k in E, 0 outside.
    coefficients = np.where(in_major, np.einsum("nik,i->nk", eigenvectors, GRAVITY_WRENCH), 0.0)
    projection = np.einsum("nik,nk->ni", eigenvectors, coefficients)  # (n, 6)
    norm = np.sqrt(np.einsum("ni,ni->n", projection, projection))  # (n,)
    vanished = norm < _PROJECTION_MIN_NORM
    # ĝ₆ ⟂ E: any unit vector of E will do; the top eigenvector is one (sign-free below).
    major = np.where(vanished[:, None], eigenvectors[:, :, -1], projection)  # (n, 6)
    major_force = major[:, :3]  # v_f: the force part; ‖v‖ cancels in the ratio below
    force_norm = np.sqrt(np.einsum("ni,ni->n", major_force, major_force))
    unit_norm = np.where(vanished, 1.0, norm)  # the normalised v has ‖v_f‖ = force_norm/unit_norm
    has_force = force_norm / unit_norm >= VF_MIN_NORM
    cos = np.abs(major_force @ GRAVITY) / np.where(has_force, force_norm, 1.0)
    cos = np.where(has_force, np.minimum(cos, 1.0), 0.0)
    return eigenvalues[:, 0], cos


def _map_ranges(
    kernel: Callable[[int, int], tuple[np.ndarray, ...]], n: int, threads: int | None
) -> tuple[np.ndarray, ...]:
    """Run ``kernel(lo, hi)`` over consecutive ranges of [0, n) on a few threads and
    concatenate its outputs.

    Each item is processed independently, so the result is the same for any split.
    """
    threads = default_threads() if threads is None else max(1, int(threads))
    n_chunks = max(1, -(-n // _CHUNK_PAIRS))
    bounds = np.linspace(0, n, n_chunks + 1).astype(np.int64).tolist()
    if threads == 1 or n_chunks == 1:
        parts = [kernel(lo, hi) for lo, hi in itertools.pairwise(bounds)]
    else:
        with ThreadPoolExecutor(max_workers=min(threads, n_chunks)) as pool:
            parts = list(pool.map(kernel, bounds[:-1], bounds[1:]))
    if len(parts) == 1:
        return parts[0]
    return tuple(np.concatenate(arrays) for arrays in zip(*parts, strict=True))

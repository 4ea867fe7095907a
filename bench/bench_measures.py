"""Benchmark of the pair measures and of ``label_pairs`` against a naive per-pair baseline.

Run: ``.venv/bin/python bench/bench_measures.py [--grasps 1000] [--eigen-pairs 200000]``.

- ω on all C(g, 2) combinations of g grasps (per-grasp wrenches, then one gather-add-norm);
- λ_min + cos θ_G on a sample of pairs (per-grasp 6×6 Gram matrices added, batched
  ``eigvalsh`` + the major eigenvector from a 3×3 null vector, ``eigh`` where E is not 1-D),
  on the default threads and on one; and the same with every matrix through batched ``eigh``;
- λ_min alone (``eigvalsh``, the force-closure filter);
- ``label_pairs`` end to end on g grasps with the default PairConfig.

The baseline is a Python loop per pair building the explicit 6×12 G: ``‖G c‖`` for ω, and
``np.linalg.svd(G)`` (σ_min², U[:, 0]) for the eigen-measures; it is timed on a subset and
extrapolated. Prints a Markdown table (the numbers go to bench/RESULTS.md by hand).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import trimesh

from da2_tasks.config import PairConfig, SamplingConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import GraspSet, label_pairs
from da2_tasks.grasps.sampling import sample_grasps


def ring_grasps(rng: np.random.Generator, n: int, cone_tan: float = 0.4) -> GraspSet:
    """n collision-free grasps on a hoop (torus 0.66 m across, tube Ø 6 cm), by the real sampler."""
    hoop = trimesh.creation.torus(
        major_radius=0.3, minor_radius=0.03, major_sections=64, minor_sections=24
    )
    config = SamplingConfig(target_grasps=n, cone_tan=cone_tan)
    grasps = sample_grasps(hoop, config, load_gripper(), rng, mesh_key="hoop")
    assert len(grasps) == n, grasps.stats
    return GraspSet(grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2)


def skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def explicit_g(points: np.ndarray) -> np.ndarray:
    return np.hstack([np.vstack([np.eye(3), skew(p)]) for p in points])  # (6, 12)


def naive_omega(contacts: np.ndarray, normals: np.ndarray) -> np.ndarray:
    return np.array(
        [
            np.linalg.norm(explicit_g(p) @ -n.reshape(12))
            for p, n in zip(contacts, normals, strict=True)
        ]
    )


def naive_eigen(contacts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lam, cos = [], []
    for points in contacts:
        u, sigma, _ = np.linalg.svd(explicit_g(points))
        lam.append(sigma[-1] ** 2)
        cos.append(abs(u[2, 0]) / np.linalg.norm(u[:3, 0]))
    return np.array(lam), np.array(cos)


def best_of(repeats: int, func) -> tuple[float, object]:
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = func()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--grasps", type=int, default=1000, help="grasps per object (C(g, 2) pairs)"
    )
    parser.add_argument(
        "--eigen-pairs", type=int, default=200_000, help="pairs for the eigen-measures"
    )
    parser.add_argument(
        "--naive-pairs", type=int, default=2000, help="pairs the naive loop is timed on"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    sampling = SamplingConfig()
    config = PairConfig()

    grasps = ring_grasps(rng, args.grasps)
    g = len(grasps)
    index_a, index_b = np.triu_indices(g, k=1)
    n_pairs = len(index_a)
    sample = rng.choice(n_pairs, size=min(args.eigen_pairs, n_pairs), replace=False)
    naive_sample = sample[: args.naive_pairs]
    # Only the naive baseline needs explicit contacts, and only for its sample.
    contacts, normals = grasps.pair_contacts(index_a[naive_sample], index_b[naive_sample])

    def fast_omega():
        wrench = measures.grasp_wrench(
            grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
        )
        return measures.omega(wrench[index_a], wrench[index_b])

    sample_a, sample_b = index_a[sample], index_b[sample]

    def fast_eigen(threads=None):
        gram = measures.grasp_gram(grasps.contact1, grasps.contact2)
        return measures.pair_eigen_measures(gram, sample_a, sample_b, threads=threads)

    def eigh_reference(threads=None):  # every matrix through batched eigh + masked projection
        gram = measures.grasp_gram(grasps.contact1, grasps.contact2)

        def kernel(lo, hi):
            return measures._eigen_chunk_eigh(
                gram[sample_a[lo:hi]] + gram[sample_b[lo:hi]], config.eigen_tol
            )

        return measures._map_ranges(kernel, len(sample_a), threads)

    def fast_lambda(threads=None):
        gram = measures.grasp_gram(grasps.contact1, grasps.contact2)
        return measures.pair_lambda_min(gram, sample_a, sample_b, threads=threads)

    t_omega, omega = best_of(args.repeats, fast_omega)
    t_eigen, (lam, cos) = best_of(args.repeats, fast_eigen)
    t_eigen_1, _ = best_of(args.repeats, lambda: fast_eigen(threads=1))
    t_eigh, (_, eigh_cos) = best_of(args.repeats, eigh_reference)
    t_eigh_1, _ = best_of(args.repeats, lambda: eigh_reference(threads=1))
    t_lambda, lam_only = best_of(args.repeats, fast_lambda)
    t_lambda_1, _ = best_of(args.repeats, lambda: fast_lambda(threads=1))
    t_naive_omega, naive_w = best_of(1, lambda: naive_omega(contacts, normals))
    t_naive_eigen, (naive_lam, _naive_cos) = best_of(1, lambda: naive_eigen(contacts))
    # The fast and naive results agree (a benchmark of wrong numbers is worthless).
    np.testing.assert_allclose(omega[naive_sample], naive_w, rtol=1e-10)
    np.testing.assert_allclose(lam[: len(naive_sample)], naive_lam, rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(lam_only, lam, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(cos, eigh_cos, atol=1e-8)

    gripper = load_gripper(sampling.gripper)
    t_label, pairs = best_of(
        args.repeats,
        lambda: label_pairs(
            grasps, config, gripper, sampling.approach_distance_m, np.random.default_rng(args.seed)
        ),
    )

    n_eigen, n_naive = len(sample), len(naive_sample)
    naive_omega_rate = n_naive / t_naive_omega
    naive_eigen_rate = n_naive / t_naive_eigen
    rows = [
        ("ω, all C(g,2) candidates", n_pairs, t_omega, n_pairs / t_omega, naive_omega_rate),
        (
            "λ_min + cos θ_G (default threads)",
            n_eigen,
            t_eigen,
            n_eigen / t_eigen,
            naive_eigen_rate,
        ),
        ("λ_min + cos θ_G (1 thread)", n_eigen, t_eigen_1, n_eigen / t_eigen_1, naive_eigen_rate),
        (
            "λ_min + cos θ_G, all by eigh (default threads)",
            n_eigen,
            t_eigh,
            n_eigen / t_eigh,
            naive_eigen_rate,
        ),
        (
            "λ_min + cos θ_G, all by eigh (1 thread)",
            n_eigen,
            t_eigh_1,
            n_eigen / t_eigh_1,
            naive_eigen_rate,
        ),
        (
            "λ_min only (eigvalsh, default threads)",
            n_eigen,
            t_lambda,
            n_eigen / t_lambda,
            naive_eigen_rate,
        ),
        (
            "λ_min only (eigvalsh, 1 thread)",
            n_eigen,
            t_lambda_1,
            n_eigen / t_lambda_1,
            naive_eigen_rate,
        ),
    ]
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, threads used: "
        f"{measures.default_threads()}, "
        f"numpy {np.__version__}; g = {g} grasps on a hoop; best of {args.repeats}; "
        f"naive timed on {n_naive} pairs and extrapolated\n"
    )
    print("| stage | pairs | fast [s] | fast [pairs/s] | naive [pairs/s] | speed-up |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, count, seconds, rate, naive_rate in rows:
        print(
            f"| {name} | {count:,} | {seconds:.3f} | {rate:,.0f} | {naive_rate:,.0f} | "
            f"{rate / naive_rate:,.0f}× |"
        )
    # Naive labelling: ω for every combination, an SVD for every ω-survivor.
    survivors = n_pairs - pairs.stats["n_too_close"] - pairs.stats["n_omega_fail"]
    naive_label = n_pairs / naive_omega_rate + survivors / naive_eigen_rate
    print(
        f"| label_pairs end to end (g = {g}) | {n_pairs:,} | {t_label:.3f} | "
        f"{n_pairs / t_label:,.0f} | "
        f"{n_pairs / naive_label:,.0f} | {naive_label / t_label:,.0f}× |"
    )
    print()
    print(f"label_pairs stats: {pairs.stats}")
    print(
        f"kept ω range [{pairs.omega.min():.3f}, {pairs.omega.max():.3f}], "
        f"σ_m median {np.median(pairs.msv):.4f} m, cos θ_G median "
        f"{np.median(pairs.cos_theta_g):.3f}"
    )


if __name__ == "__main__":
    main()

"""Benchmark of the payload stage's kernel against a cvxpy problem per pair (DG16M's way).

Run: ``.venv/bin/python bench/bench_payload.py [--grasps 400] [--baseline-pairs 150]``.

Pairs come from the real sampler and ``label_pairs`` (≤ 2,001 per object, as in the dataset) on
a board (0.7 × 0.45 × 0.06 m: the 2F-85 opens 8.5 cm) and a hoop (torus 0.66 m across); their
object frames' origins are the volume centroids. Timed, in one process:

- exact: ``solve_payload`` — one Clarabel problem (native API) updated in place per pair;
- screened: ``decide_payload_ok`` at 6 kg — certified numpy bounds decide most pairs, the exact
  solver the rest (the label is the same; the exact s* needs the exact path);
- baseline: a new cvxpy problem per pair (variables, SOC constraints, ``problem.solve`` with
  Clarabel), timed on a subset and extrapolated; its s* is compared with ours.

Prints a Markdown table (the numbers go to bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import trimesh

from da2_tasks.config import PairConfig, PhysicsConfig, SamplingConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import GraspSet, label_pairs
from da2_tasks.grasps.sampling import sample_grasps
from da2_tasks.physics import payload


def object_pairs(mesh: trimesh.Trimesh, n_grasps: int, rng: np.random.Generator, key: str):
    mesh = mesh.copy()
    mesh.apply_translation(-mesh.center_mass)
    config = SamplingConfig(target_grasps=n_grasps)
    gripper = load_gripper()
    grasps = sample_grasps(mesh, config, gripper, rng, mesh_key=key)
    grasp_set = GraspSet(
        grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
    )
    pairs = label_pairs(grasp_set, PairConfig(), gripper, config.approach_distance_m, rng)
    return grasp_set.contacts_of(pairs.grasp_a, pairs.grasp_b)


def cvxpy_per_pair(points: np.ndarray, normals: np.ndarray, config: PhysicsConfig) -> np.ndarray:
    """A new cvxpy problem per pair, cones about the inward normals, gravity at the origin."""
    import cvxpy as cp

    out = np.full(len(points), np.nan)
    target = np.array([0.0, 0.0, config.gravity])
    for k, (p, n) in enumerate(zip(points, normals, strict=True)):
        f = cp.Variable((4, 3))
        s = cp.Variable()
        axis = -n
        moment = sum(cp.hstack(_cross(p[i], f[i])) for i in range(4))
        constraints = [cp.sum(f, axis=0) == target, moment == 0]
        for i in range(4):
            along = axis[i] @ f[i]
            constraints += [cp.SOC(config.mu * along, f[i] - along * axis[i]), cp.SOC(s, f[i])]
        problem = cp.Problem(cp.Minimize(s), constraints)
        problem.solve(solver=cp.CLARABEL)
        if problem.status == "optimal":
            out[k] = s.value
    return out


def _cross(p, f):
    return [p[1] * f[2] - p[2] * f[1], p[2] * f[0] - p[0] * f[2], p[0] * f[1] - p[1] * f[0]]


def best_of(repeats: int, fn):
    """(best CPU seconds of this process, best wall seconds, the last value).

    CPU time is the figure of merit on a shared machine (other processes' load inflates the
    wall clock, not this process's CPU time); both are printed."""
    best_cpu, best_wall, value = np.inf, np.inf, None
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        value = fn()
        best_cpu = min(best_cpu, time.process_time() - cpu)
        best_wall = min(best_wall, time.perf_counter() - wall)
    return best_cpu, best_wall, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=400, help="single grasps per object")
    parser.add_argument("--baseline-pairs", type=int, default=150, help="pairs timed for cvxpy")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    box = trimesh.creation.box(extents=(0.7, 0.45, 0.06))  # a board: the jaws open 8.5 cm
    hoop = trimesh.creation.torus(
        major_radius=0.3, minor_radius=0.03, major_sections=64, minor_sections=24
    )
    sets = [
        object_pairs(box, args.grasps, rng, "box"),
        object_pairs(hoop, args.grasps, rng, "hoop"),
    ]
    points = np.concatenate([s[0] for s in sets])
    normals = np.concatenate([s[1] for s in sets])
    m = len(points)
    config = PhysicsConfig()

    exact_s, exact_w, exact = best_of(
        args.repeats, lambda: payload.solve_payload(points, normals, config)
    )
    screen_s, screen_w, (ok, decided) = best_of(
        args.repeats, lambda: payload.decide_payload_ok(points, normals, config, config.payload_kg)
    )
    assert np.array_equal(ok, exact.payload_ok(config.payload_kg))
    subset = rng.choice(m, size=min(args.baseline_pairs, m), replace=False)
    base_s, _, base = best_of(1, lambda: cvxpy_per_pair(points[subset], normals[subset], config))
    ours = np.where(exact.feasible[subset], exact.peak_force_per_kg[subset], np.nan)
    both = np.isfinite(ours) & np.isfinite(base)
    worst = float(np.max(np.abs(ours[both] - base[both]) / base[both])) if both.any() else 0.0
    agree = np.array_equal(np.isfinite(ours), np.isfinite(base))
    base_rate = len(subset) / base_s

    print(
        f"machine: {platform.machine()}, one process; {m} pairs (board {len(sets[0][0])} + "
        f"hoop {len(sets[1][0])}, real sampler, ≤ 2,001 per object); "
        f"payload_ok at {config.payload_kg:g} kg: "
        f"{exact.payload_ok(config.payload_kg).mean():.1%}, feasible {exact.feasible.mean():.1%}, "
        f"mean {exact.iterations.mean():.1f} interior-point iterations\n"
    )
    print("| path | pairs | CPU [s] | pairs/s (CPU) | pairs/s (wall) | vs cvxpy per pair |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| exact (Clarabel, fixed pattern) | {m} | {exact_s:.3f} | {m / exact_s:,.0f} | "
        f"{m / exact_w:,.0f} | "
        f"{m / exact_s / base_rate:.0f}× |"
    )
    print(
        f"| screened (bounds, exact for {1 - decided.mean():.1%}) | {m} | {screen_s:.3f} | "
        f"{m / screen_s:,.0f} | {m / screen_w:,.0f} | {m / screen_s / base_rate:.0f}× |"
    )
    print(
        f"| cvxpy problem per pair (baseline) | {len(subset)} | {base_s:.3f} | "
        f"{base_rate:,.0f} | 1× |"
    )
    print(
        f"\nAgreement with the baseline on {len(subset)} pairs: feasibility "
        f"{'identical' if agree else 'DIFFERS'}, max relative |Δs*| = {worst:.1e}."
    )


if __name__ == "__main__":
    main()

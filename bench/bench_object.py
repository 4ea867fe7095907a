"""One object end to end: normalise → 1,000 single grasps → ≤ 2,001 labelled pairs.

Target (issue 3): ≤ 5 s per object on this 2-core machine. The baseline, measured in the same
run on subsets and extrapolated to the same work, is the straightforward implementation: each
grasp candidate checked alone with FCL in a Python loop (bench_sampling's naive loop) and each
candidate pair labelled alone with an explicit 6×12 G and ``np.linalg.svd``
(bench_measures' naive loop). A second baseline, also in the same run: the previous labelling
kernel (``pairing._label_pairs(certify=False)``: λ_min of every ω-survivor by a 6×6
``eigvalsh``, where ours certifies λ_min ≥ ε by a 3×3 Schur complement); the two tables must be
equal bit for bit (checked).

Run: .venv/bin/python bench/bench_object.py
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_measures import naive_eigen, naive_omega
from bench_sampling import naive_grasps_per_second

from da2_tasks.config import IngestConfig, PairConfig, SamplingConfig
from da2_tasks.grasps import pairing
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import GraspSet, label_pairs
from da2_tasks.grasps.sampling import sample_grasps
from da2_tasks.objects.ingest import normalise
from da2_tasks.objects.procedural import builtin_objects

OBJECTS = ("stool4_00", "chair_00", "tripod_00", "bucket_00", "keyboard_00")
NAIVE_PAIRS = 2000


def naive_pairs_per_second(grasps, rng) -> float:
    a = rng.integers(0, len(grasps), NAIVE_PAIRS)
    b = (a + 1 + rng.integers(0, len(grasps) - 1, NAIVE_PAIRS)) % len(grasps)
    contacts, normals = grasps.pair_contacts(a, b)
    started = time.perf_counter()
    naive_omega(contacts, normals)
    naive_eigen(contacts)
    return NAIVE_PAIRS / (time.perf_counter() - started)


def main() -> str:
    gripper = load_gripper()
    sampling, pairs = SamplingConfig(), PairConfig()
    objects = {o.name: o for o in builtin_objects(2)}
    rows = []
    for name in OBJECTS:
        rng = np.random.default_rng(0)
        started = time.perf_counter()
        mesh = normalise(objects[name].mesh, (0, 0, 1), IngestConfig(), rng).mesh
        grasps = sample_grasps(mesh, sampling, gripper, rng, mesh_key=name)
        sampled = time.perf_counter()
        grasp_set = GraspSet(
            grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
        )
        rng_before = copy.deepcopy(rng)
        labelled = label_pairs(grasp_set, pairs, gripper, sampling.approach_distance_m, rng)
        finished = time.perf_counter()
        previous = pairing._label_pairs(
            grasp_set, pairs, gripper, sampling.approach_distance_m, rng_before, certify=False
        )
        previous_s = time.perf_counter() - finished
        for column in ("grasp_a", "grasp_b", "omega", "msv", "lambda_min", "cos_theta_g"):
            if not np.array_equal(getattr(previous, column), getattr(labelled, column)):
                sys.exit(f"bench_object: {name}: {column} differs from the previous kernel's")
        n_candidates = labelled.stats["n_candidates"]
        naive = len(grasps) / naive_grasps_per_second(
            mesh, sampling, gripper, np.random.default_rng(1)
        ) + n_candidates / naive_pairs_per_second(grasp_set, np.random.default_rng(2))
        total = finished - started
        rows.append(
            f"| {name} | {len(mesh.faces)} | {len(grasps)} | {n_candidates:,} | "
            f"{len(labelled.grasp_a)} | "
            f"{sampled - started:.2f} | {finished - sampled:.2f} | {previous_s:.2f} "
            f"({previous_s / (finished - sampled):.1f}×) | **{total:.2f}** | {naive:,.0f} | "
            f"{naive / total:,.0f}× |"
        )
    return "\n".join(
        [
            "| object | faces | grasps | candidate pairs | kept pairs | sampling [s] | labelling "
            "[s] | labelling, previous kernel [s] (ours faster by) | total [s] | "
            "naive, extrapolated [s] | speed-up |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )


if __name__ == "__main__":
    print(main())

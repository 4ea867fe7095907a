"""Each library gripper on the same procedural objects: sampling throughput, pairs kept and
the share of good pairs, the Robotiq 2F-85 (the default) as the baseline of the same run.

Per gripper and object: ``sample_grasps`` at the default config (1,000 grasps, timed after a
warm-up), then ``label_pairs`` at the default pair config (≤ 2,001 kept pairs). A pair's class
uses the combined score Q = α (1 − ω) + β σ_m / max σ_m + γ cos θ_G with ScoreConfig's weights
and the paper's fixed thresholds (Q ≥ 0.92: good): the balanced thresholds are terciles of Q,
one third good by construction, so they could not differ between grippers. One σ_m normaliser,
the largest σ_m over every gripper and object of the run, keeps the shares comparable.

Run: .venv/bin/python bench/bench_grippers.py
"""

from __future__ import annotations

import time

import numpy as np

from da2_tasks.config import IngestConfig, PairConfig, SamplingConfig, ScoreConfig
from da2_tasks.grasps.gripper import library_grippers, load_gripper
from da2_tasks.grasps.pairing import GraspSet, label_pairs
from da2_tasks.grasps.sampling import sample_grasps
from da2_tasks.objects.ingest import normalise
from da2_tasks.objects.procedural import builtin_objects

OBJECTS = ("bucket_00", "stool3_00", "chair_00", "keyboard_00")
BASELINE = "robotiq_2f85"


def run_gripper(name: str, meshes: dict) -> dict:
    """Timings and pairs of one gripper over every object."""
    gripper, sampling, pairs_config = load_gripper(name), SamplingConfig(), PairConfig()
    grasps_total, seconds, per_object = 0, 0.0, []
    for obj, mesh in meshes.items():
        sample_grasps(mesh, sampling, gripper, np.random.default_rng(1), mesh_key=obj)  # warm-up
        started = time.perf_counter()
        grasps = sample_grasps(mesh, sampling, gripper, np.random.default_rng(2), mesh_key=obj)
        seconds += time.perf_counter() - started
        grasps_total += len(grasps)
        grasp_set = GraspSet(
            grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
        )
        pairs = label_pairs(
            grasp_set, pairs_config, gripper, sampling.approach_distance_m, np.random.default_rng(3)
        )
        per_object.append((obj, len(grasps), pairs))
    return {"grasps": grasps_total, "seconds": seconds, "objects": per_object}


def good_share(pairs, msv_max: float, score: ScoreConfig) -> float:
    """Share of ``pairs`` whose Q reaches the paper's 'good' threshold."""
    if not len(pairs):
        return 0.0
    q = (
        score.alpha * (1.0 - pairs.omega)
        + score.beta * pairs.msv / msv_max
        + score.gamma_w * pairs.cos_theta_g
    )
    return float(np.mean(q >= score.paper_threshold_good))


def main() -> str:
    objects = {o.name: o for o in builtin_objects(2)}
    meshes = {
        name: normalise(
            objects[name].mesh, (0, 0, 1), IngestConfig(), np.random.default_rng(0)
        ).mesh
        for name in OBJECTS
    }
    names = [BASELINE] + [n for n in library_grippers() if n != BASELINE]
    results = {name: run_gripper(name, meshes) for name in names}
    msv_max = max(
        float(pairs.msv.max())
        for r in results.values()
        for _, _, pairs in r["objects"]
        if len(pairs)
    )
    score = ScoreConfig()
    base_rate = results[BASELINE]["grasps"] / results[BASELINE]["seconds"]
    rows = []
    for name in names:
        r = results[name]
        gripper = load_gripper(name)
        rate = r["grasps"] / r["seconds"]
        kept = sum(len(pairs) for _, _, pairs in r["objects"])
        pooled = [p for _, _, p in r["objects"] if len(p)]
        good = sum(good_share(p, msv_max, score) * len(p) for p in pooled) / kept if kept else 0.0
        per_object = ", ".join(f"{len(p)}" for _, _, p in r["objects"])
        rows.append(
            f"| {name} | {gripper.max_width_m * 1000:.0f} | {r['grasps']} | {r['seconds']:.2f} | "
            f"{rate:,.0f} | {rate / base_rate:.2f}× | {kept} ({per_object}) | {good:.1%} |"
        )
    header = [
        f"Objects: {', '.join(OBJECTS)} (default config: 1,000 grasps, ≤ 2,001 pairs each); "
        f"good: Q ≥ {score.paper_threshold_good} with σ_m / {msv_max:.4f} m (one normaliser).",
        "",
        "| gripper | opening [mm] | grasps | sampling s | grasps/s | vs 2F-85 | pairs kept "
        "(per object) | good pairs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(header + rows)


if __name__ == "__main__":
    print(main())

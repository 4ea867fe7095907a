"""Each library gripper on the same procedural objects: sampling throughput, pairs kept and
the share of good pairs, the Robotiq 2F-85 (the default) as the baseline of the same run.

Per gripper and object: ``sample_grasps`` at the default config (1,000 grasps; the best of
``REPEATS`` timed runs after a warm-up: the machine is shared), then ``label_pairs`` at the
default pair config (≤ 2,001 kept pairs). A pair's class uses the combined score
Q = α (1 − ω) + β σ_m / max σ_m + γ cos θ_G with ScoreConfig's weights, and the 2F-85's own
balanced 'good' threshold (the upper tercile of its pairs' Q): a dataset's balanced thresholds
are terciles, one third good by construction, so each gripper is judged by the baseline's
(the baseline's share is 1/3 by definition); the paper's fixed 0.92 is tuned to the authors'
formulas, and no pair of ours reaches it. One σ_m normaliser, the largest σ_m over every
gripper and object of the run, keeps the scores comparable.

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
REPEATS = 3  # timed sampling runs per object, the fastest kept


def run_gripper(name: str, meshes: dict) -> dict:
    """Timings and pairs of one gripper over every object."""
    gripper, sampling, pairs_config = load_gripper(name), SamplingConfig(), PairConfig()
    grasps_total, seconds, per_object = 0, 0.0, []
    for obj, mesh in meshes.items():
        sample_grasps(mesh, sampling, gripper, np.random.default_rng(1), mesh_key=obj)  # warm-up
        best = np.inf
        for _ in range(REPEATS):
            started = time.perf_counter()
            grasps = sample_grasps(mesh, sampling, gripper, np.random.default_rng(2), obj)
            best = min(best, time.perf_counter() - started)
        seconds += best
        grasps_total += len(grasps)
        grasp_set = GraspSet(
            grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
        )
        pairs = label_pairs(
            grasp_set, pairs_config, gripper, sampling.approach_distance_m, np.random.default_rng(3)
        )
        per_object.append((obj, len(grasps), pairs))
    return {"grasps": grasps_total, "seconds": seconds, "objects": per_object}


def combined_score(pairs, msv_max: float, score: ScoreConfig) -> np.ndarray:
    """Q of each pair (docs/spec.md §5) with one σ_m normaliser."""
    return (
        score.alpha * (1.0 - pairs.omega)
        + score.beta * pairs.msv / msv_max
        + score.gamma_w * pairs.cos_theta_g
    )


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
    q = {
        name: np.concatenate([combined_score(p, msv_max, score) for _, _, p in r["objects"]])
        for name, r in results.items()
    }
    good_q = float(np.quantile(q[BASELINE], 2.0 / 3.0))  # the 2F-85's balanced 'good' cut
    base_rate = results[BASELINE]["grasps"] / results[BASELINE]["seconds"]
    rows = []
    for name in names:
        r = results[name]
        gripper = load_gripper(name)
        rate = r["grasps"] / r["seconds"]
        kept = sum(len(pairs) for _, _, pairs in r["objects"])
        good = float(np.mean(q[name] >= good_q)) if kept else 0.0
        per_object = ", ".join(f"{len(p)}" for _, _, p in r["objects"])
        closure = sum(int(p.stats["n_force_closure"]) for _, _, p in r["objects"])
        rows.append(
            f"| {name} | {gripper.max_width_m * 1000:.0f} | {r['grasps']} | {r['seconds']:.2f} | "
            f"{rate:,.0f} | {rate / base_rate:.2f}× | {closure:,} | {kept} ({per_object}) | "
            f"{good:.1%} |"
        )
    header = [
        f"Objects: {', '.join(OBJECTS)} (default config: 1,000 grasps, ≤ 2,001 pairs each); "
        f"good: Q ≥ {good_q:.4f}, the 2F-85's upper tercile, with σ_m / {msv_max:.4f} m "
        f"(one normaliser); sampling: the best of {REPEATS} runs.",
        "",
        "| gripper | opening [mm] | grasps | sampling s | grasps/s | vs 2F-85 | force-closure "
        "pairs | pairs kept (per object) | good pairs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(header + rows)


if __name__ == "__main__":
    print(main())

"""The cloud lift check's settings, judged on one split's scenes (issue 20; docs/learning.md,
"Closed loop in simulation"): how the defaults of ``select.cloud_lift_*`` were chosen.

Run (after ``make learn-results``, on its warehouse; by hand, not by ``make bench``)::

    .venv/bin/python bench/bench_lift_check.py --warehouse warehouse-learn \\
        --checkpoint warehouse-learn/models/<model_id>/best.pt [--split val] [--max-scenes N]

Each scene's candidates are found and labelled on the mesh once (``closed_loop.label_candidates``,
the closed loop's own candidate set); then every variant below ranks them (``select.rank`` with
its settings), and its pick is judged as ``da2 closed-loop`` judges: collision-free ∧ force
closure on the mesh ∧ lifted (``closed_loop.lift_rows``, the true mesh and centre of mass, at
``physics.payload_kg``). The defaults were chosen on splits 'train' and 'val' (bench/RESULTS.md,
phases 3 and 4 here, the later ones on ``bench/bench_lift_records.py``'s records); the test
split's figures are ``da2 closed-loop``'s. Prints Markdown: success
[95 % bootstrap interval over objects] and the failures by first cause.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import os
import platform
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from da2_tasks.config import load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import closed_loop, select
from da2_tasks.learning.candidates import ScoreReference
from da2_tasks.learning.cloud import CloudError
from da2_tasks.learning.evaluate import bootstrap_mean
from da2_tasks.physics.payload import gripper_limited
from da2_tasks.store.warehouse import Warehouse
from flows.select import judged_scene

# variant → (method, SelectConfig overrides): the base rankings, then the lift check's settings
PHASE_3 = {"cloud_lift_mass_factor": 1.3, "cloud_lift_relaxed_factor": 10.0}  # one pass
PHASE_4 = {"cloud_lift_mass_factor": 1.3, "cloud_lift_relaxed_factor": 1.0}  # 1.3 ×, then 1.0 ×
FIRST = {"cloud_lift_choice": "first"}
# phases 3–6: the fallback's first held try, its payload about the points' mean (phase 7 changed
# both defaults)
BEFORE_7 = {"cloud_lift_fallback_choice": "first", "payload_com": "points_mean"}
VARIANTS: dict[str, tuple[str, dict]] = {
    "model": ("model", {}),
    "model_lift, first held at 1.0×, no fallback": (
        "model_lift",
        {**FIRST, **BEFORE_7, "cloud_lift_fallback": "none"},
    ),
    "model_lift, first held at 1.0×": ("model_lift", {**FIRST, **BEFORE_7}),
    "model_lift, first held at 1.3× (phase 3)": ("model_lift", {**FIRST, **PHASE_3, **BEFORE_7}),
    "model_lift, first held at 1.3× then 1.0× (phase 4)": (
        "model_lift",
        {**FIRST, **PHASE_4, **BEFORE_7},
    ),
    "model_lift, least sag at 1.3× then 1.0×": ("model_lift", {**PHASE_4, **BEFORE_7}),
    "model_lift, least sag, no fallback": ("model_lift", {"cloud_lift_fallback": "none"}),
    "model_lift, least sag, centre of mass at the points' mean": (
        "model_lift",
        {"cloud_lift_com": "points_mean", **BEFORE_7},
    ),
    "model_lift, least sag, the hull's centre (phase 6)": ("model_lift", BEFORE_7),
    "model_lift (defaults: least sag at 1.0×, the hull's centre, the fallback's least ω)": (
        "model_lift",
        {},
    ),
    "analytic_payload, about the points' mean": ("analytic_payload", BEFORE_7),
    "analytic_payload (defaults: about the hull's centre)": ("analytic_payload", {}),
    "analytic_lift, first held at 1.3× then 1.0× (phase 4)": (
        "analytic_lift",
        {**FIRST, **PHASE_4, **BEFORE_7},
    ),
    "analytic_lift (defaults: least sag at 1.0×, the hull's centre)": ("analytic_lift", {}),
}
FAILURES = ("collision", "no_closure", "slip", "no_pick")


def judge_variants(wh: Warehouse, scorer, reference, split: str, max_scenes: int | None):
    """{variant: [(object_id, success, failure)]} over the split's scenes."""
    config = load_config("learn")
    gripper = load_gripper(config.sampling.gripper)
    scenes = (
        wh.connect()
        .execute(
            "select s.scene_id, s.object_id from scenes s join splits using (object_id) "
            "where split = ? and s.status = 'ok' order by s.scene_id",
            [split],
        )
        .fetchall()[:max_scenes]
    )
    results: dict[str, list] = {name: [] for name in VARIANTS}
    for scene_id, object_id in scenes:  # one labelled candidate set per scene
        scene = judged_scene(wh, scene_id, config, gripper)
        try:
            judged = closed_loop.label_candidates(
                scene.views, scene.truth, gripper, config, reference
            )
        except CloudError:
            for rows in results.values():
                rows.append((object_id, False, "no_pick"))
            continue
        labels = judged.labels
        physics = gripper_limited(config.physics, gripper.force_limit_n)  # as the judge's
        for name, (method, overrides) in VARIANTS.items():
            settings = dataclasses.replace(config.select, **overrides)
            rng, _ = closed_loop.method_stream(config.select.seed, method, len(labels["score"]))
            order, _, _ = select.rank(method, judged.found, rng, scorer, physics, settings)
            row = int(order[0])
            lifted = None
            if labels["true_pair"][row]:
                lifted = closed_loop.lift_rows(
                    scene.truth.mesh,
                    judged.grasp_labels,
                    judged.found,
                    judged.poses,
                    np.array([row]),
                    physics,
                    gripper,
                )[row]
            failure = closed_loop.failure_of(labels, row, lifted)
            failure = "no_closure" if failure == "no_contact" else failure  # as the report's SQL
            results[name].append((object_id, failure is None, failure))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warehouse", type=Path, required=True)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--max-scenes", type=int, default=None)
    args = parser.parse_args()
    wh = Warehouse(args.warehouse)
    config = load_config("learn")
    scorer = select.ModelScorer(
        args.checkpoint, load_gripper(config.sampling.gripper), config.select
    )
    meta = scorer.meta
    reference = ScoreReference(meta.msv_max, meta.threshold_medium, meta.threshold_good)
    results = judge_variants(wh, scorer, reference, args.split, args.max_scenes)
    n = len(next(iter(results.values())))
    print(f"## The cloud lift check's settings on split '{args.split}' — {dt.date.today()}\n")
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores. "
        f"Warehouse `{args.warehouse}`, model {meta.model_id}, {n} scenes "
        "(`bench/bench_lift_check.py`). Success [95 % bootstrap over objects, 2000 draws, "
        "seed 0].\n"
    )
    print("| variant | success | " + " | ".join(FAILURES) + " |")
    print("|---|---|" + "---|" * len(FAILURES))
    for name, rows in results.items():
        objects = np.array([r[0] for r in rows])
        success = np.array([r[1] for r in rows], dtype=np.float64)
        interval = bootstrap_mean(success, objects, np.random.default_rng(0))
        counts = [sum(1 for r in rows if r[2] == f) for f in FAILURES]
        cells = " | ".join(str(c) for c in counts)
        print(
            f"| {name} | {interval.mean:.2f} [{interval.low:.2f}, {interval.high:.2f}] | {cells} |"
        )


if __name__ == "__main__":
    main()

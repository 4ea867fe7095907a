"""The cloud lift check, pair by pair, against the mesh (issue 20; docs/learning.md, "Closed loop
in simulation"): the records behind ``select.cloud_lift_*``'s defaults.

Run (after ``make learn-results``, on its warehouse; by hand, not by ``make bench``)::

    .venv/bin/python bench/bench_lift_records.py --warehouse warehouse-learn \\
        --checkpoint warehouse-learn/models/<model_id>/best.pt [--split train,val] \\
        [--max-scenes N] [--records FILE.json]

For each scene of the splits, the closed loop's candidate set is labelled on the mesh once
(``closed_loop.label_candidates``). ``model_lift``'s two orders — the model's and its fallback's
(``select.cloud_lift_fallback``), drawn from ``model_lift``'s random stream as the judge draws
them (``closed_loop.method_stream``) — give their first ``--tries`` pairs that
close on the cloud (``cloud_lift.first_closing``, the fallback's without the model's). Every such
pair is lifted on the cloud at each of ``--factors`` × the payload (``cloud_lift.cloud_lifts``:
held, and the rise of the object's centre of mass) and, where it is collision-free with force
closure on the mesh, on the mesh through the true pose (``closed_loop.lift_rows``), as the judge
lifts a pick. Prints Markdown:

1. success on the mesh given a lift held on the cloud, by source and factor;
2. the model's pairs that held at the payload, by quarter of their rise on the cloud;
3. policies of the check replayed on the records — the pair each would put first in every
   scene — with the defaults' replay compared with ``select.rank('model_lift')`` itself.

The defaults were chosen on splits 'train' and 'val' (bench/RESULTS.md); the test split's
figures are ``da2 closed-loop``'s.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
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
from da2_tasks.learning.cloud_lift import cloud_lifts, first_closing
from da2_tasks.physics.payload import gripper_limited
from da2_tasks.store.warehouse import Warehouse
from flows.select import judged_scene

# policy → (tries, passes of (source, factor × payload, choice)): what
# ``cloud_lift.lift_checked`` does with those settings (``cloud_lift_tries`` = tries); the first
# pass with a held pair gives the pick, none: the model's first pair
PHASE_4 = (("model", 1.3, "first"), ("model", 1.0, "first"), ("fallback", 1.3, "first"))
LEAST_SAG = (("model", 1.0, "least_sag"), ("fallback", 1.3, "first"))
POLICIES: dict[str, tuple[int, tuple[tuple[str, float, str], ...]]] = {
    "first held at 1.3× (phase 3)": (20, (("model", 1.3, "first"), ("fallback", 1.3, "first"))),
    "first held at 1.3× then 1.0× (phase 4)": (20, PHASE_4),
    "first held at 1.0×": (20, (("model", 1.0, "first"), ("fallback", 1.3, "first"))),
    "least sag at 1.3× then 1.0×": (
        20,
        (("model", 1.3, "least_sag"), ("model", 1.0, "least_sag"), ("fallback", 1.3, "first")),
    ),
    "least sag at 1.0×, fallback's least sag too": (
        20,
        (("model", 1.0, "least_sag"), ("fallback", 1.3, "least_sag")),
    ),
    "least sag at 1.0×, no fallback": (20, (("model", 1.0, "least_sag"),)),
    "least sag at 1.0× (defaults)": (20, LEAST_SAG),
    "first held at 1.3× then 1.0×, 30 tries": (30, PHASE_4),
    "least sag at 1.0×, 30 tries": (30, LEAST_SAG),
    "least sag at 1.0×, 30 tries, no fallback": (30, (("model", 1.0, "least_sag"),)),
}
DEFAULT_POLICY = "least sag at 1.0× (defaults)"


def scene_records(wh: Warehouse, scene_id: str, config, gripper, scorer, reference, factors, tries):
    """One scene's records: {'rows', 'model<N>', 'fallback<N>' for N of ``tries``, 'held',
    'rise', 'success', 'first', 'ranked'} (indices and arrays over the tried pairs; None: no
    candidate on the cloud)."""
    scene = judged_scene(wh, scene_id, config, gripper)
    try:
        judged = closed_loop.label_candidates(scene.views, scene.truth, gripper, config, reference)
    except CloudError:
        return None
    found, labels = judged.found, judged.labels
    settings = config.select
    physics = gripper_limited(config.physics, gripper.force_limit_n)
    rng, _ = closed_loop.method_stream(settings.seed, "model_lift", len(labels["score"]))
    model, _, _ = select.rank(
        "model", found, rng, scorer, physics, settings
    )  # as rank('model_lift')
    fallback, _, _ = select.rank(settings.cloud_lift_fallback, found, rng, None, physics, settings)
    lists = {}  # tries → (the model's tries, the fallback's not among them), as lift_checked
    for count in tries:
        at_count = dataclasses.replace(settings, cloud_lift_tries=count)
        model_tries = first_closing(found, model, at_count)
        lists[count] = (model_tries, first_closing(found, fallback, at_count, model_tries))
    rows = np.unique(np.concatenate([model[:1], *(np.concatenate(v) for v in lists.values())]))
    at = {int(r): i for i, r in enumerate(rows)}
    held, rise = {}, {}
    for factor in factors:
        held[factor], rise[factor] = cloud_lifts(found, rows, physics, settings, factor)
    success = np.zeros(len(rows), dtype=bool)
    closes = labels["true_pair"][rows]  # collision-free with force closure on the mesh
    if closes.any():
        lifted = closed_loop.lift_rows(
            scene.truth.mesh,
            judged.grasp_labels,
            found,
            judged.poses,
            rows[closes],
            physics,
            gripper,
        )
        success[closes] = [bool(lifted[int(r)][0]) for r in rows[closes]]
    rng, _ = closed_loop.method_stream(settings.seed, "model_lift", len(labels["score"]))
    ranked, _, _ = select.rank("model_lift", found, rng, scorer, physics, settings)
    return {
        "rows": rows,
        **{
            f"{source}{count}": np.array([at[int(r)] for r in pairs], dtype=np.int64)
            for count, both in lists.items()
            for source, pairs in zip(("model", "fallback"), both, strict=True)
        },
        "held": held,
        "rise": rise,
        "success": success,
        "first": at[int(model[0])],
        "ranked": int(ranked[0]),
    }


def replay(record: dict, policy) -> tuple[int, str]:
    """The record index a policy puts first, and the pass's source ('none': nothing held)."""
    count, passes = policy
    for source, factor, choice in passes:
        tries = record[f"{source}{count}"]
        held = record["held"][factor][tries]
        if held.any():
            if choice == "first":
                return int(tries[np.flatnonzero(held)[0]]), source
            rise = np.where(held, record["rise"][factor][tries], -np.inf)
            return int(tries[int(np.argmax(rise))]), source
    return record["first"], "none"


def report(records: dict[str, list[dict]], factors, tries: int) -> None:
    """The three tables; the first two over the first ``tries`` pairs (the defaults')."""
    splits = list(records)
    print("Success on the mesh given a lift held on the cloud (pairs in parentheses):\n")
    print("| pairs that held on the cloud | " + " | ".join(splits) + " |")
    print("|---|" + "---|" * len(splits))
    lighter = min(factors)
    for source in ("model", "fallback"):
        for factor in factors:
            cells = _held_cells(records, f"{source}{tries}", lambda h, t, f=factor: h[f][t])
            print(f"| the {source}'s, at {factor:.1f} × | " + " | ".join(cells) + " |")
        for factor in [f for f in factors if f > lighter]:
            cells = _held_cells(
                records,
                f"{source}{tries}",
                lambda h, t, f=factor: h[lighter][t] and not h[f][t],
            )
            print(
                f"| the {source}'s, at {lighter:.1f} × but not {factor:.1f} × | "
                + " | ".join(cells)
                + " |"
            )
    print(
        f"\nThe model's pairs that held at {lighter:.1f} ×, by quarter of their rise on the cloud"
    )
    print("(success on the mesh; the rises' range in mm):\n")
    print("| split | lowest quarter | second | third | highest quarter |")
    print("|---|---|---|---|---|")
    for split in splits:
        pairs = [
            (r["rise"][lighter][t], r["success"][t])
            for r in records[split]
            for t in r[f"model{tries}"]
            if r["held"][lighter][t]
        ]
        if len(pairs) < 4:
            continue
        rise, success = (np.array(v, dtype=np.float64) for v in zip(*pairs, strict=True))
        quarter = np.array_split(np.argsort(rise, kind="stable"), 4)
        cells = [
            f"{success[q].mean():.2f} ({rise[q].min() * 1e3:.0f}–{rise[q].max() * 1e3:.0f})"
            for q in quarter
        ]
        print(f"| {split} ({len(rise)}) | " + " | ".join(cells) + " |")
    available = {
        int(k[len("model") :]) for r in records[splits[0]][:1] for k in r if k.startswith("model")
    }
    print("\nThe check's policies replayed on the records (scenes whose pick lifts on the mesh;")
    print("after the slash: of the scenes where the model's tries held / the fallback's did):\n")
    print("| policy | " + " | ".join(splits) + " |")
    print("|---|" + "---|" * len(splits))
    for name, policy in POLICIES.items():
        count, passes = policy
        if count not in available or any(factor not in factors for _, factor, _ in passes):
            continue
        cells = []
        for split in splits:
            picks = [(r, *replay(r, policy)) for r in records[split]]
            ok = sum(bool(r["success"][k]) for r, k, _ in picks)
            by = {
                s: (
                    sum(bool(r["success"][k]) for r, k, src in picks if src == s),
                    sum(src == s for _, _, src in picks),
                )
                for s in ("model", "fallback")
            }
            cells.append(
                f"{ok} of {len(picks)} ({by['model'][0]}/{by['model'][1]} model, "
                f"{by['fallback'][0]}/{by['fallback'][1]} fallback)"
            )
        print(f"| {name} | " + " | ".join(cells) + " |")
    if all(f in factors for _, f, _ in POLICIES[DEFAULT_POLICY][1]):
        agree = [
            int(r["rows"][replay(r, POLICIES[DEFAULT_POLICY])[0]]) == r["ranked"]
            for split in splits
            for r in records[split]
        ]
        print(
            f"\nThe defaults' replay puts first the pair `select.rank('model_lift')` does in "
            f"{sum(agree)} of {len(agree)} scenes."
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warehouse", type=Path, required=True)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--split", default="train,val", help="comma-separated splits")
    parser.add_argument("--max-scenes", type=int, default=None, help="per split")
    parser.add_argument("--factors", default="1.0,1.3", help="payload multiples lifted")
    parser.add_argument(
        "--tries", default="20,30", help="cloud_lift_tries values recorded (the first: tables 1-2)"
    )
    parser.add_argument("--records", type=Path, default=None, help="write the records (JSON)")
    args = parser.parse_args()
    wh = Warehouse(args.warehouse)
    config = load_config("learn")
    gripper = load_gripper(config.sampling.gripper)
    scorer = select.ModelScorer(args.checkpoint, gripper, config.select)
    meta = scorer.meta
    reference = ScoreReference(meta.msv_max, meta.threshold_medium, meta.threshold_good)
    factors = tuple(float(f) for f in args.factors.split(","))
    tries = tuple(int(t) for t in args.tries.split(","))
    records: dict[str, list[dict]] = {}
    for split in args.split.split(","):
        scenes = (
            wh.connect()
            .execute(
                "select s.scene_id from scenes s join splits using (object_id) "
                "where split = ? and s.status = 'ok' order by s.scene_id",
                [split],
            )
            .fetchall()[: args.max_scenes]
        )
        found = [
            scene_records(wh, scene_id, config, gripper, scorer, reference, factors, tries)
            for (scene_id,) in scenes
        ]
        records[split] = [r for r in found if r is not None]
    n = {split: len(r) for split, r in records.items()}
    print(f"## The cloud lift check, pair by pair — {dt.date.today()}\n")
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores. "
        f"Warehouse `{args.warehouse}`, model {meta.model_id}, scenes with candidates {n} "
        f"(`bench/bench_lift_records.py`), the first {tries[0]} closing pairs of the model's "
        "and of the fallback's orders in the first two tables.\n"
    )
    report(records, factors, tries[0])
    if args.records is not None:
        args.records.write_text(
            json.dumps(
                {split: [_plain(r) for r in rs] for split, rs in records.items()},
                sort_keys=True,
            )
        )


def _held_cells(records: dict[str, list[dict]], tries_key: str, kept) -> list[str]:
    """Per split: success on the mesh of the tries ``kept(held, t)`` selects, and how many."""
    cells = []
    for rows in records.values():
        hits = [r["success"][t] for r in rows for t in r[tries_key] if kept(r["held"], t)]
        cells.append(f"{np.mean(hits):.2f} ({len(hits)})" if hits else "– (0)")
    return cells


def _plain(record: dict) -> dict:
    def value(v):
        if isinstance(v, dict):
            return {str(k): value(x) for k, x in v.items()}
        return v.tolist() if isinstance(v, np.ndarray) else v

    return {k: value(v) for k, v in record.items()}


if __name__ == "__main__":
    main()

"""The cloud lift check, pair by pair, against the mesh (issue 20; docs/learning.md, "Closed loop
in simulation"): the records behind ``select.cloud_lift_*``'s defaults.

Run (after ``make learn-results``, on its warehouse; by hand, not by ``make bench``)::

    .venv/bin/python bench/bench_lift_records.py --warehouse warehouse-learn \\
        --checkpoint warehouse-learn/models/<model_id>/best.pt [--split train,val] \\
        [--max-scenes N] [--records FILE.json] [--shifted-lifts]
    .venv/bin/python bench/bench_lift_records.py ... --relift FILE.json \\
        --set cloud_lift_com=hull_xy [--records OTHER.json]
    .venv/bin/python bench/bench_lift_records.py ... --tables FILE.json
    .venv/bin/python bench/bench_lift_records.py ... --fallback-scenes FILE.json \\
        --set payload_com=hull_xy [--records OTHER.json]

For each scene of the splits, the closed loop's candidate set is labelled on the mesh once
(``closed_loop.label_candidates``). ``model_lift``'s two orders — the model's and its fallback's
(``select.cloud_lift_fallback``), drawn from ``model_lift``'s random stream as the judge draws
them (``closed_loop.method_stream``) — give their first ``--tries`` pairs that
close on the cloud (``cloud_lift.first_closing``, the fallback's without the model's). Every such
pair is lifted on the cloud at each of ``--factors`` × the payload (``cloud_lift.cloud_lifts``:
held, and the rise of the object's centre of mass) and, where it is collision-free with force
closure on the mesh, on the mesh through the true pose (``closed_loop.lift_rows``), as the judge
lifts a pick. Each pair also gets what selection knows of it on the cloud (its analytic
measures, mirrored contacts, the model's probabilities, whether it still closes with the pads
moved 5 or 10 mm) and, with ``--shifted-lifts``, its lifts with the pads moved 5 mm each way.
``--relift`` reads saved records instead and lifts their pairs on the cloud again under
``--set``'s ``select`` fields (the mesh's outcomes are the records'): a cloud lift setting is
judged on the same pairs without labelling the mesh again. ``--fallback-scenes`` records only
the scenes of saved records where the defaults fell back to their fallback's order: a setting
that changes only that order (``payload_com``, with ``--set``) is judged on them alone.
Prints Markdown:

1. success on the mesh given a lift held on the cloud, by source and factor;
2. the model's pairs that held at the payload, by quarter of their rise on the cloud;
3. policies of the check replayed on the records — the pair each would put first in every
   scene — with the defaults' replay compared with ``select.rank('model_lift')`` itself (not
   after ``--relift``);
4. the defaults' least sag with the held tries first narrowed by each of those features.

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
from da2_tasks.learning.cloud_lift import choose, cloud_lifts, first_closing
from da2_tasks.physics.payload import gripper_limited
from da2_tasks.store.warehouse import Warehouse
from flows.select import judged_scene

# policy → (tries, passes of (source, factor × payload, choice)): what
# ``cloud_lift.lift_checked`` does with those settings (``cloud_lift_tries`` = tries); the first
# pass with a held pair gives the pick, none: the model's first pair
PHASE_4 = (("model", 1.3, "first"), ("model", 1.0, "first"), ("fallback", 1.3, "first"))
LEAST_SAG = (("model", 1.0, "least_sag"), ("fallback", 1.3, "first"))
FIRMEST = (("model", 1.0, "least_sag"), ("fallback", 1.3, "least_omega"))  # phase 7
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
    "least sag at 1.0× (phase 5's first look)": (20, LEAST_SAG),
    "first held at 1.3× then 1.0×, 30 tries": (30, PHASE_4),
    "least sag at 1.0×, 30 tries (phase 6)": (30, LEAST_SAG),
    "least sag at 1.0×, 30 tries, the fallback's least ω (defaults)": (30, FIRMEST),
    "least sag at 1.0×, 30 tries, no fallback": (30, (("model", 1.0, "least_sag"),)),
    "least sag at 1.0×, 45 tries": (45, LEAST_SAG),
    "least sag at 1.0×, 60 tries": (60, LEAST_SAG),
}
DEFAULT_POLICY = "least sag at 1.0×, 30 tries, the fallback's least ω (defaults)"
# the pads' shifts of ``shifted_closure`` [m]
SHIFTS_M = (0.005, 0.01)
# (axis of the TCP frame, offset [m]): the pads moved along their width (y) and approach (z)
POSE_SHIFTS = ((1, 0.005), (1, -0.005), (2, 0.005), (2, -0.005))
# the cloud's analytic measures recorded per pair (``cloud.analytic_pair_scores``)
FEATURES = ("mirrored", "omega", "lambda_min", "msv", "cos_theta_g", "score")


def scene_records(
    wh: Warehouse, scene_id: str, config, gripper, scorer, reference, factors, tries, shifts=()
):
    """One scene's records: {'scene_id', 'rows', 'model<N>', 'fallback<N>' for N of ``tries``,
    'held', 'rise', 'success', 'failure', 'features', 'first', 'ranked'} and, with ``shifts``
    (``POSE_SHIFTS``), 'shifted_held' and 'shifted_rise' (indices and arrays over the tried
    pairs; None: no candidate on the cloud)."""
    scene = judged_scene(wh, scene_id, config, gripper)
    try:
        judged = closed_loop.label_candidates(scene.views, scene.truth, gripper, config, reference)
    except CloudError:
        return None
    found, labels = judged.found, judged.labels
    settings = config.select
    physics = gripper_limited(config.physics, gripper.force_limit_n)
    rng, _ = closed_loop.method_stream(settings.seed, "model_lift", len(labels["score"]))
    model, _, extra = select.rank(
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
    shifted_held, shifted_rise = {}, {}  # the pairs that held at the lightest factor, shifted
    lightest = min(factors)
    held_rows = rows[held[lightest]]
    for shift in shifts:
        name = "{}{:+d}".format("yz"[shift[0] - 1], round(shift[1] * 1e3))
        h, z = np.zeros(len(rows), dtype=bool), np.full(len(rows), np.nan)
        h[held[lightest]], z[held[lightest]] = cloud_lifts(
            shifted(found, shift), held_rows, physics, settings, lightest
        )
        shifted_held[name], shifted_rise[name] = h, z
    success = np.zeros(len(rows), dtype=bool)
    closes = labels["true_pair"][rows]  # collision-free with force closure on the mesh
    lifted: dict = {}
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
    failure = [closed_loop.failure_of(labels, int(r), lifted.get(int(r))) or "" for r in rows]
    rng, _ = closed_loop.method_stream(settings.seed, "model_lift", len(labels["score"]))
    ranked, _, _ = select.rank("model_lift", found, rng, scorer, physics, settings)
    return {
        "scene_id": scene_id,
        "rows": rows,
        **{
            f"{source}{count}": np.array([at[int(r)] for r in pairs], dtype=np.int64)
            for count, both in lists.items()
            for source, pairs in zip(("model", "fallback"), both, strict=True)
        },
        "held": held,
        "rise": rise,
        "success": success,
        **({"shifted_held": shifted_held, "shifted_rise": shifted_rise} if shifts else {}),
        "failure": failure,  # on the mesh ('': none; closed_loop.FAILURES)
        "features": {  # what selection knows of each pair on the cloud
            **{name: found.analytic[name][rows] for name in FEATURES},
            **{name: extra[name][rows] for name in ("p_good", "p_success") if name in extra},
            **{
                f"fc_shift{round(d * 1e3)}": shifted_closure(found, rows, config, reference, d)
                for d in SHIFTS_M
            },
        },
        "first": at[int(model[0])],
        "ranked": int(ranked[0]),
    }


def shifted(found, shift):
    """``found`` with every grasp moved by ``shift`` = (axis, offset [m]) of its TCP frame."""
    poses = moved_along(found.grasps.poses, *shift)
    return dataclasses.replace(found, grasps=dataclasses.replace(found.grasps, poses=poses))


def moved_along(poses: np.ndarray, axis: int, offset_m: float) -> np.ndarray:
    """(g, 4, 4) T_canonical_tcp moved by ``offset_m`` along each one's own ``axis``."""
    moved = poses.copy()
    moved[:, :3, 3] += offset_m * poses[:, :3, axis]
    return moved


def shifted_closure(found, rows, config, reference, offset_m: float) -> np.ndarray:
    """(len(rows),) bool: each pair closes on the cloud (analytic force closure) with both
    grippers shifted by ``offset_m`` along +y, −y, +z and −z of their TCP frames, each shift
    alone: closure that does not hang on the contact points exactly where the pads' centres
    meet the cloud."""
    from da2_tasks.learning import cloud as cloud_ops

    a, b = found.index_a[rows], found.index_b[rows]
    grasps = np.unique(np.concatenate([a, b]))
    poses = found.grasps.poses[grasps]
    at_a, at_b = np.searchsorted(grasps, a), np.searchsorted(grasps, b)
    closes = np.ones(len(rows), dtype=bool)
    for axis, sign in ((1, 1), (1, -1), (2, 1), (2, -1)):
        measures = cloud_ops.analytic_pair_scores(
            found.cloud.points,
            found.cloud.normals,
            moved_along(poses, axis, sign * offset_m),
            at_a,
            at_b,
            reference.msv_max,
            found.max_width_m,
            config.score,
            config.select.contact_radius_m,
            config.select.omega_max,
            config.select.lambda_eps_m2,
        )
        closes &= measures["force_closure"]
    return closes


def candidates_of(wh: Warehouse, scene_id: str, config, gripper, reference):
    """The scene's candidate pairs as the closed loop finds them, without the mesh (None: a bad
    cloud or no pair, a scene the records skipped)."""
    scene = judged_scene(wh, scene_id, config, gripper)
    try:
        return closed_loop.scene_candidates(scene.views, gripper, config, reference.msv_max)
    except CloudError:
        return None


def relift(found, record: dict, config, gripper) -> dict:
    """``record`` with its pairs lifted on the ``found`` cloud again under ``config``, at each of
    its factors (the mesh's outcomes kept; the pads' shifted lifts and rank's pick dropped: not
    rerun). Raises ValueError when the candidates are not the recorded ones."""
    rows = np.asarray(record["rows"], dtype=np.int64)
    if rows.max() >= len(found.index_a):
        raise ValueError("the candidates differ from the records'")
    physics = gripper_limited(config.physics, gripper.force_limit_n)
    lifted = {f: cloud_lifts(found, rows, physics, config.select, f) for f in record["held"]}
    kept = {k: v for k, v in record.items() if not k.startswith("shifted_")}
    return {
        **kept,
        "held": {f: held for f, (held, _) in lifted.items()},
        "rise": {f: rise for f, (_, rise) in lifted.items()},
        "ranked": None,
    }


def replay(record: dict, policy, keep: np.ndarray | None = None) -> tuple[int, str]:
    """The record index a policy puts first, and the pass's source ('none': nothing held);
    ``keep`` (bool over the record's pairs) narrows the model's held tries when it keeps any."""
    count, passes = policy
    for source, factor, choice in passes:
        tries = record[f"{source}{count}"]
        held = record["held"][factor][tries]
        if keep is not None and source == "model" and (held & keep[tries]).any():
            held = held & keep[tries]
        omega = (  # records of phase 5 have no features: their policies never ask for ω
            record["features"]["omega"][tries]
            if choice == "least_omega"
            else np.full(len(tries), np.nan)
        )
        at = choose(choice, held, record["rise"][factor][tries], omega)
        if at is not None:
            return int(tries[at]), source
    return record["first"], "none"


def fallback_scenes(saved: list[dict]) -> set[str] | None:
    """The scene ids of saved records where the defaults' replay takes no try of the model's
    (None: records the defaults cannot be replayed on — without scene ids, recorded before they
    had them, or without the defaults' tries and lifts)."""
    count, passes = POLICIES[DEFAULT_POLICY]
    records = [_arrays(r) for r in saved]
    replayable = all(
        "scene_id" in r
        and all(f"{source}{count}" in r and factor in r["held"] for source, factor, _ in passes)
        for r in records
    )
    if not replayable:
        return None
    return {r["scene_id"] for r in records if replay(r, (count, passes))[1] != "model"}


# features a robot has before it moves, each tried as a narrowing of the defaults' least sag:
# of the model's tries that held, those the feature keeps when it keeps any (records' keys)
SHIFTED_LIFTS = "holds with the pads moved 5 mm, every way"
NARROWINGS = {
    "closes with the pads moved 5 mm (±y, ±z)": lambda r: r["features"]["fc_shift5"],
    "closes with the pads moved 10 mm": lambda r: r["features"]["fc_shift10"],
    "all four contacts seen": lambda r: ~r["features"]["mirrored"].astype(bool),
    "ω < 0.5 on the cloud": lambda r: r["features"]["omega"] < 0.5,
    SHIFTED_LIFTS: lambda r: np.all(list(r["shifted_held"].values()), axis=0),
}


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
    most = max(available)
    shifted = all("shifted_held" in r for rs in records.values() for r in rs)
    if all("features" in r for rs in records.values() for r in rs):
        print(f"\nLeast sag at 1.0 × ({most} tries) among the model's held tries that a feature")
        print("keeps, when it keeps any (scenes whose pick lifts on the mesh):\n")
        print("| held tries narrowed to | " + " | ".join(splits) + " |")
        print("|---|" + "---|" * len(splits))
        for name, keep in {"(none: the defaults)": None, **NARROWINGS}.items():
            if name == SHIFTED_LIFTS and not shifted:
                continue  # records relifted, or recorded before the pads' shifted lifts
            cells = []
            for split in splits:
                picks = [
                    replay(
                        r, (most, POLICIES[DEFAULT_POLICY][1]), None if keep is None else keep(r)
                    )[0]
                    for r in records[split]
                ]
                ok = sum(bool(r["success"][k]) for r, k in zip(records[split], picks, strict=True))
                cells.append(f"{ok} of {len(picks)}")
            print(f"| {name} | " + " | ".join(cells) + " |")
        lightest = min(factors)
        for split in splits:
            held = [
                r["success"][r[f"model{most}"]][r["held"][lightest][r[f"model{most}"]]]
                for r in records[split]
            ]
            held = [h for h in held if len(h)]
            print(
                f"\n{split}: of the {len(held)} scenes where some of the model's {most} tries "
                f"held {lightest:.1f} × on the cloud, {sum(h.any() for h in held)} have one that "
                "lifts on the mesh."
            )
    ranked = all(r.get("ranked") is not None for rs in records.values() for r in rs)
    if ranked and all(f in factors for _, f, _ in POLICIES[DEFAULT_POLICY][1]):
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
    parser.add_argument(
        "--relift",
        type=Path,
        default=None,
        help="records (JSON) to lift again on the cloud under --set, instead of recording",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a select field, e.g. cloud_lift_com=hull_xy (with --relift: the lifts' settings)",
    )
    parser.add_argument(
        "--tables",
        type=Path,
        default=None,
        help="print the tables of saved records (JSON) without lifting anything",
    )
    parser.add_argument(
        "--fallback-scenes",
        type=Path,
        default=None,
        help="record only the scenes of these saved records (JSON) where the defaults' replay "
        "found no held try of the model's (the fallback's scenes)",
    )
    parser.add_argument(
        "--shifted-lifts",
        action="store_true",
        help="also lift the held tries with the pads moved 5 mm each way (4 × their lifts)",
    )
    args = parser.parse_args()
    if args.fallback_scenes is not None and (args.relift is not None or args.tables is not None):
        parser.error("--fallback-scenes records scenes: not with --relift or --tables")
    shifts = POSE_SHIFTS if args.shifted_lifts else ()
    wh = Warehouse(args.warehouse)
    config = load_config("learn", select=_values(args.set))  # validated, --set's fields too
    gripper = load_gripper(config.sampling.gripper)
    scorer = select.ModelScorer(args.checkpoint, gripper, config.select)
    meta = scorer.meta
    reference = ScoreReference(meta.msv_max, meta.threshold_medium, meta.threshold_good)
    factors = tuple(float(f) for f in args.factors.split(","))
    tries = tuple(int(t) for t in args.tries.split(","))
    records: dict[str, list[dict]] = {}
    saved = json.loads(args.relift.read_text()) if args.relift is not None else None
    for split in args.split.split(","):
        if args.tables is not None:  # saved records, as they are
            records[split] = [_arrays(r) for r in json.loads(args.tables.read_text())[split]]
            continue
        scenes = (
            wh.connect()
            .execute(
                "select s.scene_id from scenes s join splits using (object_id) "
                "where split = ? and s.status = 'ok' order by s.scene_id",
                [split],
            )
            .fetchall()[: args.max_scenes]
        )
        if args.fallback_scenes is not None:
            fell = fallback_scenes(json.loads(args.fallback_scenes.read_text()).get(split, []))
            if fell is None:
                parser.error(
                    f"{args.fallback_scenes}: records without scene ids or the defaults' "
                    "tries and lifts (record them again)"
                )
            scenes = [s for s in scenes if s[0] in fell]
        if saved is not None:  # the records in scene order, of the scenes with candidates
            kept = iter(saved[split])
            records[split] = []
            for (scene_id,) in scenes:
                found = candidates_of(wh, scene_id, config, gripper, reference)
                if found is not None:
                    record = _arrays(next(kept))
                    if record.get("scene_id", scene_id) != scene_id:
                        parser.error(f"{args.relift}: {record['scene_id']} where {scene_id} was")
                    records[split].append(relift(found, record, config, gripper))
            continue
        found = [
            scene_records(wh, scene_id, config, gripper, scorer, reference, factors, tries, shifts)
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


def _values(items: list[str]) -> dict:
    """``--set FIELD=VALUE`` items as a dict: each value read as JSON (numbers, booleans), else
    as the text itself; ``load_config`` validates them."""
    out = {}
    for item in items:
        name, _, text = item.partition("=")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def _arrays(record: dict) -> dict:
    """A record read from JSON as ``scene_records`` returns it (arrays, factors as floats)."""
    out = {}
    for key, value in record.items():
        if key in ("held", "rise"):
            out[key] = {
                float(f): np.array(v, dtype=float if key == "rise" else bool)
                for f, v in value.items()
            }
        elif key in ("features", "shifted_held", "shifted_rise"):
            out[key] = {k: np.array(v) for k, v in value.items()}
        elif key == "rows" or key.startswith(("model", "fallback")):  # indices
            out[key] = np.array(value, dtype=np.int64)
        elif isinstance(value, list):
            out[key] = np.array(value)
        else:
            out[key] = value
    return out


def _plain(record: dict) -> dict:
    def value(v):
        if isinstance(v, dict):
            return {str(k): value(x) for k, x in v.items()}
        return v.tolist() if isinstance(v, np.ndarray) else v

    return {k: value(v) for k, v in record.items()}


if __name__ == "__main__":
    main()

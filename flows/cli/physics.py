"""``da2 physics``: the force-optimised payload of every pair (table ``pair_physics``).

da2 physics [--warehouse DIR] [--preset …] [--config FILE]   (μ, f_max, payload: [physics])
            [--payload-kg KG] [--mu MU] [--report [--bootstrap N]] [--workers N] [--repair]
da2 lift [--pairs-per-object N] [--payload-kg KG] [--workers N] [--repair]   simulated lifts
    (MuJoCo), pair_lifts
"""

from __future__ import annotations

import time

from da2_tasks.config import PhysicsConfig, PosInt
from flows.cli import common


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "physics",
        "force-optimised payload of every pair (cached per object; table pair_physics)",
        formatter_class,
        cmd_physics,
        config=True,
        flags=("seed",),
    )
    p.add_argument(
        "--payload-kg",
        type=common.flag(PhysicsConfig, "payload_kg"),
        default=None,
        help="payload payload_ok is decided at [kg] (None: the config's, 6)",
    )
    p.add_argument(
        "--mu",
        type=common.flag(PhysicsConfig, "mu"),
        default=None,
        help="friction coefficient (None: the config's, 0.4)",
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="then print each measure's ROC AUC for payload_ok (bootstrap over objects) and "
        "write <warehouse>/reports/payload_auc.png",
    )
    p.add_argument(
        "--bootstrap",
        type=common.flag(PosInt),
        default=1000,
        help="bootstrap replicates, ≥ 1 (seeded by --seed)",
    )
    common.workers_arg(p, "objects solved")
    common.repair_arg(p)

    p = common.command(
        subparsers,
        "lift",
        "simulate dual-gripper lifts of a stratified sample of pairs (MuJoCo; pair_lifts)",
        formatter_class,
        cmd_lift,
        config=True,
        flags=("seed",),
    )
    p.add_argument(
        "--pairs-per-object",
        type=common.flag(PhysicsConfig, "lift_pairs_per_object"),
        default=None,
        help="pairs simulated per object (None: the config's lift_pairs_per_object, 20)",
    )
    p.add_argument(
        "--payload-kg",
        type=common.flag(PhysicsConfig, "payload_kg"),
        default=None,
        help="simulated mass [kg] (None: the config's, 6)",
    )
    common.workers_arg(p, "objects lifted")
    common.repair_arg(p)


def _config(args, **physics):
    """The command's RunConfig with its flags as [physics] overrides (validated with the rest:
    one line and exit 2), or None after a one-line error."""
    if not common.require_warehouse(args.warehouse):
        return None
    return common.load_config(args, physics=physics)


def cmd_lift(args) -> int:
    # --payload-kg is the simulated mass only (checked by its field's rule, as the config's):
    # pair_physics keeps the config's payload
    config = _config(args, lift_pairs_per_object=args.pairs_per_object)
    if config is None:
        return 2
    from flows.physics import run_lifts

    started, since = time.perf_counter(), common.stage_start()
    summary = run_lifts(
        args.warehouse,
        config,
        common.thread_runner(args),
        payload_kg=args.payload_kg,
        repair=args.repair,
    )
    mass = config.physics.payload_kg if args.payload_kg is None else args.payload_kg
    common.finish_stage("lift", args.warehouse, since, config)
    common.print_failures(summary["failures"])
    elapsed = time.perf_counter() - started
    share = summary["n_success"] / summary["n_lifts"] if summary["n_lifts"] else 0.0
    print(
        f"da2 lift: {summary['n_objects']} objects, {summary['n_lifts']} lifts, "
        f"{summary['n_success']} held {mass:g} kg ({share:.1%}); "
        f"{summary['n_executed']} executed, {summary['n_cached']} cached in {elapsed:.1f} s "
        f"-> {args.warehouse}"
    )
    return 1 if summary["failures"] else 0


def cmd_physics(args) -> int:
    config = _config(args, payload_kg=args.payload_kg, mu=args.mu)
    if config is None:
        return 2
    from flows.physics import run_physics

    started, since = time.perf_counter(), common.stage_start()
    summary = run_physics(args.warehouse, config, common.thread_runner(args), repair=args.repair)
    common.finish_stage("physics", args.warehouse, since, config)
    common.print_failures(summary["failures"])
    elapsed = time.perf_counter() - started
    share = summary["n_payload_ok"] / summary["n_pairs"] if summary["n_pairs"] else 0.0
    print(
        f"da2 physics: {summary['n_objects']} objects, {summary['n_pairs']} pairs: "
        f"{summary['n_feasible']} feasible, {summary['n_payload_ok']} hold "
        f"{config.physics.payload_kg:g} kg ({share:.1%}); {summary['n_executed']} executed, "
        f"{summary['n_cached']} cached in {elapsed:.1f} s -> {args.warehouse}"
    )
    if args.report and summary["n_pairs"]:
        print_report(args.warehouse, config, args.bootstrap)
    return 1 if summary["failures"] else 0


def print_report(warehouse, config, n_boot: int) -> None:
    import numpy as np

    from da2_tasks.reports import physics

    auc = physics.payload_auc(warehouse, n_boot=n_boot, seed=config.seed)
    print(
        f"ROC AUC for payload_ok at {config.physics.payload_kg:g} kg (95 % bootstrap over objects):"
    )
    for row in auc:
        print(
            f"  {physics.MEASURE_LABELS[row.measure]:<14} {row.auc:.3f}  "
            f"[{row.lo:.3f}, {row.hi:.3f}]"
        )
    path = physics.figure_payload_auc(
        auc, warehouse / "reports" / "payload_auc.png", config.physics.payload_kg
    )
    print(f"  figure: {path}")
    lifts = physics.lift_auc(warehouse, n_boot=n_boot, seed=config.seed)
    if lifts and np.isfinite(lifts[0].auc):
        print(
            f"ROC AUC for simulated lift success ({lifts[0].n_pos} of "
            f"{lifts[0].n_pos + lifts[0].n_neg} lifts held; 95 % bootstrap over objects):"
        )
        for row in lifts:
            print(
                f"  {physics.MEASURE_LABELS[row.measure]:<14} {row.auc:.3f}  "
                f"[{row.lo:.3f}, {row.hi:.3f}]"
            )
        path = physics.figure_payload_auc(
            lifts,
            warehouse / "reports" / "lift_auc.png",
            config.physics.payload_kg,
            what="lifting",
        )
        print(f"  figure: {path}")

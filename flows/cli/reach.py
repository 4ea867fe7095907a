"""``da2 reach`` and ``da2 show arms``.

    da2 reach [--warehouse DIR] [--preset ...] [--config FILE] [--arms NAME] [--workers N]
              [--repair]
    da2 show arms SCENE_ID --pair PAIR_ID [--out arms.png] [--warehouse DIR]

``reach`` labels every scene's pairs of a built warehouse with the dual-arm reachability of
the configured arm setup (``reach.setup``, cached per scene); ``show arms`` draws the two arms
(capsules) at the configurations ``scene_reach`` reports for one pair, with the grippers' TCP
frames and the scene's cloud.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from da2_tasks.config import NonNegInt, PosInt
from flows.cli import common


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "reach",
        "label each scene's pairs reachable by the dual-arm setup (cached per scene)",
        formatter_class,
        cmd_reach,
        config=True,
        flags=(),
    )
    common.workers_arg(p, "scenes labelled")
    p.add_argument(
        "--arms",
        metavar="NAME",
        default=None,
        help="arm setup (da2_tasks/reach/arms/NAME.json: ur5e_pair, fr3_pair); overrides the "
        "config's reach.setup",
    )
    common.repair_arg(p)

    s = common.command(
        show,
        "arms",
        "the two arms (capsules) executing one pair of a scene, or why they cannot",
        formatter_class,
        cmd_show_arms,
    )
    s.add_argument("scene_id", help="scenes.scene_id")
    s.add_argument(
        "--pair",
        type=common.flag(NonNegInt),
        required=True,
        help="pairs.pair_id of the scene's object",
    )
    s.add_argument("--out", type=Path, default=Path("arms.png"), help="PNG file to write")
    s.add_argument(
        "--max-points", type=common.flag(PosInt), default=20000, help="cloud points drawn at most"
    )


def cmd_reach(args) -> int:
    from flows.reach import run_reach

    if not common.require_warehouse(args.warehouse, "reach"):
        return common.EXIT_BAD_INPUT
    overrides = {} if args.arms is None else {"reach": {"setup": args.arms}}
    config = common.load_config(args, **overrides)  # reach.setup: one of the shipped setup files
    started, since = time.perf_counter(), common.stage_start()
    summary = run_reach(args.warehouse, config, common.thread_runner(args), args.repair)
    common.finish_stage("reach", args.warehouse, since, config)
    common.print_failures(summary["failures"])
    share = summary["n_reachable"] / summary["n_pairs"] if summary["n_pairs"] else 0.0
    print(
        f"da2 reach: {summary['n_scenes']} scenes ({summary['n_executed']} executed), "
        f"{summary['n_reachable']}/{summary['n_pairs']} pairs reachable ({share:.1%}) by "
        f"{config.reach.setup} in {time.perf_counter() - started:.1f} s -> {args.warehouse}"
    )
    return 1 if summary["failures"] else 0


def reach_status(reachable: bool, assignment, reason, clearance, margin_m: float) -> str:
    """The line ``show arms`` puts under its title: how the pair is executed, or why not."""
    if reachable:
        left = "a" if assignment == "ab" else "b"
        return (
            f"reachable: grasp {left} by the left arm; arm–arm clearance {clearance:.3f} m "
            f"(margin {margin_m:g} m)"
        )
    if reason == "arm_collision":
        closest = f"; closest miss {clearance:.3f} m, drawn" if clearance is not None else ""
        return (
            "unreachable: every pair of arm solutions brings the arms closer than the margin "
            f"({margin_m:g} m){closest}"
        )
    return (
        f"unreachable ({reason}): neither assignment of the grasps to the arms has arm solutions "
        "for both\n(IK within the joint limits, clear of table, pedestals and cloud); no arm drawn"
    )


def cmd_show_arms(args) -> int:
    import numpy as np

    from da2_tasks.config import ReachConfig, SamplingConfig, SceneConfig
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.reach.arms import load_setup
    from da2_tasks.reach.pictures import draw_arms
    from da2_tasks.reports.collect import latest_run_config
    from da2_tasks.scenes.placement import scene_label
    from da2_tasks.store.warehouse import Warehouse
    from flows.scenes import load_cloud
    from schemas.records import GraspSet

    con = common.connect(args.warehouse)
    scene = con.execute(
        "select s.object_id, s.status, s.points_path, s.T_world_object, s.scene_index, "
        "o.source_name from scenes s join objects o using (object_id) where s.scene_id = ?",
        [args.scene_id],
    ).fetchall()
    if not scene:
        print(f"da2 show: error: no scene {args.scene_id!r} in {args.warehouse}", file=sys.stderr)
        return 2
    object_id, status, points_path, world_object, scene_index, name = scene[0]
    if status != "ok":
        print(f"da2 show: error: scene {args.scene_id} was skipped", file=sys.stderr)
        return 2
    rows = con.execute(
        "select r.setup, r.reachable, r.assignment, r.reason, r.min_clearance_m, r.q_left, "
        "r.q_right, p.grasp_a, p.grasp_b "
        "from scene_reach r join pairs p using (object_id, pair_id) "
        "where r.scene_id = ? and r.pair_id = ?",
        [args.scene_id, args.pair],
    ).fetchall()
    if not rows:
        print(
            f"da2 show: error: no scene_reach row for scene {args.scene_id} pair {args.pair} "
            "(run `da2 reach` first, or pick a pair_id of this scene's object)",
            file=sys.stderr,
        )
        return 2
    setup_name, reachable, assignment, reason, clearance, q_left, q_right, ga, gb = rows[0]
    run = latest_run_config(con)  # the run's table, gripper and margin, not the defaults
    table_size_m = run.get("scenes", {}).get("table_size_m", SceneConfig().table_size_m)
    try:
        gripper = load_gripper(run.get("sampling", {}).get("gripper", SamplingConfig().gripper))
        setup = load_setup(setup_name, gripper)  # the TCP of the run's gripper
    except (FileNotFoundError, ValueError) as error:  # GripperFileError is a ValueError
        print(f"da2 show: error: {error}", file=sys.stderr)
        return 2
    margin_m = run.get("reach", {}).get("arm_margin_m", ReachConfig().arm_margin_m)
    wh = Warehouse(args.warehouse)
    points, _view = load_cloud(wh, points_path)
    grasps = GraspSet.from_table(wh.read("grasps", object_id))
    pose_a, pose_b = grasps.pair_poses(np.array([ga]), np.array([gb]))[0]  # ids, not rows
    tcp = [np.array(world_object).reshape(4, 4) @ pose for pose in (pose_a, pose_b)]
    draw_arms(
        setup,
        [np.array(q_left, dtype=float), np.array(q_right, dtype=float)],
        tuple(table_size_m),
        args.out,
        title=f"{scene_label(name, scene_index, args.scene_id)}, pair {args.pair}, {setup_name}",
        points=points,
        tcp_poses=tcp,
        max_points=args.max_points,
        gripper=gripper,
        note=reach_status(bool(reachable), assignment, reason, clearance, margin_m),
    )
    print(f"da2 show: wrote {args.out}")
    return 0

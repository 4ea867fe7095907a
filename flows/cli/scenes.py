"""``da2 render`` and ``da2 show scene``.

    da2 render [--scenes-per-object K] [--warehouse DIR] [--preset ...] [--config FILE]
    da2 show scene SCENE_ID [--out scene.png | --html scene.html [--top-k K]] [--warehouse DIR]

``render`` runs the dataset flow through its render stage; ingest, sampling and labelling are
cache hits when the same preset/config built the warehouse. ``show scene`` draws the scene's
cloud with its best and worst usable pair (by ``pair_scores.score`` when that view exists, else
by ω, lower is better).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from da2_tasks.config import PosInt, SceneConfig
from flows.cli import common
from flows.cli.publish import html_arg


def register(subparsers, show, formatter_class) -> None:
    p = common.one_line_errors(
        subparsers.add_parser(
            "render",
            help="render scenes (cached per scene); runs earlier stages as needed",
            formatter_class=formatter_class,
        )
    )
    p.add_argument(
        "--scenes-per-object",
        type=common.flag(SceneConfig, "scenes_per_object"),
        default=None,
        help="scenes per object (None: the preset's scenes.scenes_per_object)",
    )
    p.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help="folder of meshes, as for `da2 dataset` (default: the embedded set)",
    )
    common.warehouse_arg(p)
    common.add_config_args(p)
    common.workers_arg(p, "objects rendered")
    p.set_defaults(func=cmd_render)

    s = common.one_line_errors(
        show.add_parser(
            "scene",
            help="a scene's cloud with its best and worst usable pair",
            formatter_class=formatter_class,
        )
    )
    s.add_argument(
        "scene_id", help='scenes.scene_id, e.g. from `da2 sql "select scene_id from scenes"`'
    )
    s.add_argument("--out", type=Path, default=Path("scene.png"), help="PNG file to write")
    s.add_argument(
        "--max-points", type=common.flag(PosInt), default=30000, help="cloud points drawn at most"
    )
    html_arg(s)
    s.add_argument(
        "--top-k",
        type=common.flag(PosInt),
        default=10,
        help="--html: the best usable pairs drawn (by score)",
    )
    common.warehouse_arg(s)
    s.set_defaults(func=cmd_show_scene)


def cmd_render(args) -> int:
    from flows.pipeline import run_dataset

    if args.meshes is not None and not args.meshes.is_dir():
        common.fail(f"meshes folder not found: {args.meshes}")
    config = common.load_config(args, scenes={"scenes_per_object": args.scenes_per_object})
    started = time.perf_counter()
    summary = run_dataset(
        args.warehouse,
        config,
        args.meshes,
        args.preset,
        common.thread_runner(args),
    )
    for line in summary["rejected"]:
        print(f"  skipped {line}")
    common.print_failures(summary["failures"])
    print(
        f"da2 render: {common.summary_line(summary)} in {time.perf_counter() - started:.1f} s "
        f"-> {args.warehouse}"
    )
    return 1 if summary["n_failed"] else 0


def _ranked_pairs(con, scene_id: str):
    """(pair_id, grasp_a, grasp_b, score) of the scene's usable pairs, best first."""
    import duckdb

    query = """
        select p.pair_id, p.grasp_a, p.grasp_b, {score} as score
        from scene_pairs sp join {table} p using (object_id, pair_id)
        where sp.scene_id = ? and sp.usable
        order by score desc, p.pair_id
    """
    try:
        return con.execute(
            query.format(score="p.score", table="pair_scores"), [scene_id]
        ).fetchall(), "score"
    except duckdb.Error:  # no pair_scores view in this warehouse: rank by ω (Q_for = 1 − ω)
        return con.execute(
            query.format(score="1 - p.omega", table="pairs"), [scene_id]
        ).fetchall(), "1 − ω"


def cmd_show_scene(args) -> int:
    import numpy as np

    from da2_tasks.config import SamplingConfig, SceneConfig
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.reports.collect import latest_run_config
    from da2_tasks.reports.scene_view import draw_scene
    from da2_tasks.scenes.placement import scene_label
    from da2_tasks.store.warehouse import Warehouse
    from flows.scenes import load_cloud
    from schemas.records import GraspSet

    con = common.connect(args.warehouse)
    rows = con.execute(
        "select s.object_id, s.status, s.reason, s.points_path, s.T_world_object, s.n_pairs, "
        "s.n_visible, s.n_usable, s.scene_index, o.source_name "
        "from scenes s join objects o using (object_id) where s.scene_id = ?",
        [args.scene_id],
    ).fetchall()
    if not rows:
        print(f"da2 show: error: no scene {args.scene_id!r} in {args.warehouse}", file=sys.stderr)
        return 2
    object_id, status, reason, points_path, world_object, n_pairs, n_visible, n_usable = rows[0][:8]
    scene_index, name = rows[0][8:]
    if status != "ok":
        print(f"da2 show: error: scene {args.scene_id} was skipped: {reason}", file=sys.stderr)
        return 2
    wh = Warehouse(args.warehouse)
    try:
        points, _view = load_cloud(wh, points_path)
    except (OSError, ValueError, KeyError) as error:  # gone, or not the cloud a render wrote
        why = "missing" if isinstance(error, FileNotFoundError) else "unreadable"
        print(
            f"da2 show: error: scene {args.scene_id}: its cloud {points_path} is {why} "
            f"(`da2 verify --warehouse {args.warehouse}` says how to repair it)",
            file=sys.stderr,
        )
        return 2
    grasp_poses = GraspSet.from_table(wh.read("grasps", object_id)).poses_by_id()
    ranked, score_name = _ranked_pairs(con, args.scene_id)
    world_object = np.array(world_object).reshape(4, 4)
    chosen = []
    if ranked:
        chosen.append(("best", ranked[0], "tab:green"))
        if len(ranked) > 1:
            chosen.append(("worst", ranked[-1], "tab:red"))
    drawn = []
    for label, (pair_id, grasp_a, grasp_b, score), colour in chosen:
        poses = world_object @ grasp_poses[[grasp_a, grasp_b]]  # (2, 4, 4) T_world_tcp
        drawn.append((f"{label}: pair {pair_id}, {score_name} = {score:.3f}", poses, colour))
    title = (
        f"{scene_label(name, scene_index, args.scene_id)}: {len(points):,} points, "
        f"{n_usable:,} of {n_pairs:,} pairs usable ({n_visible:,} visible)"
    )
    run = latest_run_config(con)  # the run's gripper and table, not the defaults
    gripper = load_gripper(run.get("sampling", {}).get("gripper", SamplingConfig().gripper))
    table_size_m = run.get("scenes", {}).get("table_size_m", SceneConfig().table_size_m)
    if args.html is not None:
        from da2_tasks.reports.scene_view import cloud_subset
        from da2_tasks.reports.viewer import scene_viewer
        from da2_tasks.store.files import write_public

        best = [
            (pair_id, world_object @ grasp_poses[[a, b]], score)
            for pair_id, a, b, score in ranked[: max(args.top_k, 0)]
        ]
        cloud = cloud_subset(points, args.max_points)
        page = scene_viewer(cloud, best, gripper, tuple(table_size_m), title, score_name)
        write_public(page.encode(), args.html)
        print(f"da2 show: wrote {args.html}" + ("" if ranked else " (no usable pair to draw)"))
        return 0
    draw_scene(points, drawn, title, args.out, args.max_points, gripper, table_size_m)
    print(f"da2 show: wrote {args.out}" + ("" if ranked else " (no usable pair to draw)"))
    return 0

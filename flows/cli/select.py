"""``da2 select``, ``da2 export-cloud``, ``da2 closed-loop`` and ``da2 cloud-pairs``.

    da2 select --cloud FILE [--checkpoint CKPT] [--method model_lift|model|analytic|...] [--top-k K]
               --out best.json [--png best.png] [--warehouse DIR]
    da2 export-cloud SCENE_ID --out cloud.npy [--warehouse DIR]
    da2 closed-loop [--checkpoint CKPT ...] [--split test] [--workers N] [--warehouse DIR]
                    [--repair]
    da2 cloud-pairs [--split train,val,test] [--max-scenes N] [--workers N] [--warehouse DIR]
                    [--repair]

``select`` takes a raw cloud in a camera frame (.npy, .npz with one N×3 array or ``points``,
.ply; metres, OpenCV axes) and writes the top-k pairs as two ``T_cam_tcp`` each (JSON) and a
picture. Bad input (unreadable file, wrong shape, NaN, too few points, no support plane, a
checkpoint that does not fit) and "no feasible pair" are one-line errors with exit 2, and
nothing is written. ``export-cloud`` re-renders a stored scene's camera 1 with the table: what a
depth camera gives. ``closed-loop`` judges each method's pick on both cameras' clouds by the mesh
and a simulated lift (table ``selection_checks``); ``cloud-pairs`` labels every candidate
selection proposes (table ``cloud_pairs``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from da2_tasks.config import PosFloat, PosInt, SelectConfig
from da2_tasks.extras import install_hint, installed
from flows.cli import common
from flows.cli.publish import checkpoint_path


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "select",
        "best grasp pairs on a raw camera cloud (top-k T_cam_tcp + picture)",
        formatter_class,
        cmd_select,
        config=True,
        flags=(),
    )
    p.add_argument("--cloud", type=Path, required=True, help="N×3 cloud: .npy, .npz or .ply [m]")
    p.add_argument(
        "--checkpoint",
        type=checkpoint_path,
        default=None,
        help="trained model: a checkpoint file or a `da2 export model` folder",
    )
    p.add_argument(
        "--method",
        choices=("model", "analytic", "random", "analytic_payload", "analytic_lift", "model_lift"),
        default=None,
        help="ranking (default with --checkpoint: model_lift, or model without MuJoCo; else "
        "analytic); analytic_payload: the "
        "payload of the cloud's contacts; analytic_lift / model_lift: analytic_payload's / the "
        "model's order with the pair whose simulated lift on the cloud sagged least first",
    )
    p.add_argument(
        "--top-k",
        type=common.flag(SelectConfig, "top_k"),
        default=None,
        help="pairs returned, ≥ 1 (default: the config's select.top_k)",
    )
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    p.add_argument("--png", type=Path, default=None, help="picture of the cloud and the pairs")
    p.add_argument(
        "--msv-max",
        type=common.flag(PosFloat),
        default=None,
        help="σ_m normaliser [m] for analytic scores (default: checkpoint, else the "
        "warehouse's pairs, else the built-in reference)",
    )

    e = common.command(
        subparsers,
        "export-cloud",
        "a scene's camera-1 depth cloud (object + table), camera frame",
        formatter_class,
        cmd_export_cloud,
        config=True,
        flags=(),
    )
    e.add_argument("scene_id", help="scenes.scene_id")
    e.add_argument("--out", type=Path, required=True, help=".npy file to write (N×3, m)")

    c = common.command(
        subparsers,
        "closed-loop",
        "pick on each test scene's two camera clouds, check on the mesh, lift in MuJoCo",
        formatter_class,
        cmd_closed_loop,
        config=True,
        flags=(),
    )
    c.add_argument(
        "--checkpoint",
        type=checkpoint_path,
        action="append",
        default=None,
        help="a model to judge (a checkpoint file or a `da2 export model` folder); repeat for "
        "several: a run's checks replace those of the scenes it judges, so models to compare "
        "go in one run (default: the warehouse's latest trained model, if any)",
    )
    c.add_argument(
        "--split", default="test", help="splits.split whose scenes are checked ('all': every scene)"
    )
    common.workers_arg(c, "scenes judged")
    common.repair_arg(c)

    q = common.command(
        subparsers,
        "cloud-pairs",
        "label selection's own candidates of every scene on the mesh, lift a sample (cloud_pairs)",
        formatter_class,
        cmd_cloud_pairs,
        config=True,
        flags=(),
    )
    q.add_argument(
        "--split",
        default="train,val,test",
        help="the splits whose scenes are labelled, comma-separated ('all': every scene)",
    )
    q.add_argument(
        "--max-scenes",
        type=common.flag(PosInt),
        default=None,
        help="label only the first N scenes (by scene id): a smoke run (None: all)",
    )
    common.workers_arg(q, "scenes labelled")
    common.repair_arg(q)


FALLBACK_MSV_MAX = 0.048  # σ_m normaliser [m] when neither checkpoint nor warehouse gives one:
#   the max σ_m of the tiny preset's pairs (measured 0.0479 m); Q_dex only rescales ranking


def _error(command: str, message: str) -> int:
    print(f"da2 {command}: error: {message}", file=sys.stderr)
    return 2


def load_cloud_file(path: Path):
    """(n, 3) array from .npy / .npz / .ply; CloudError naming the file and the problem."""
    import numpy as np

    from da2_tasks.learning.cloud import CloudError

    if not path.is_file():
        raise CloudError(f"{path}: no such file")
    suffix = path.suffix.lower()
    refused = (
        f"{path}: holds Python objects, not a number array (not loaded: loading them can run code)"
    )
    try:
        if suffix == ".npy":
            return np.load(path, allow_pickle=False)
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                names = list(data.keys())
                name = "points" if "points" in names else names[0] if len(names) == 1 else None
                if name is None:
                    raise CloudError(f"{path}: .npz holds {names}; name the cloud 'points'")
                return data[name]
        if suffix == ".ply":
            import trimesh

            loaded = trimesh.load(path, process=False)
            return np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))))
    except CloudError:
        raise
    except ValueError as error:
        if "allow_pickle" in str(error):  # numpy's advice to load it unsafely is not passed on
            raise CloudError(refused) from None
        raise CloudError(f"{path}: unreadable (ValueError: {error})") from None
    except Exception as error:  # numpy and trimesh raise many types on damaged files
        raise CloudError(f"{path}: unreadable ({type(error).__name__}: {error})") from None
    raise CloudError(f"{path}: unknown cloud format {suffix!r} (use .npy, .npz or .ply)")


def _output_problem(args) -> str | None:
    """Why ``--out`` / ``--png`` cannot be written (one line), or None: a folder, the input
    cloud itself (it would be overwritten), or one file named twice."""
    outputs = [("--out", args.out)] + ([("--png", args.png)] if args.png is not None else [])
    for flag, path in outputs:
        if path.is_dir():
            return f"{flag} {path} is a folder: name the file to write"
        if path.exists() and args.cloud.exists() and path.samefile(args.cloud):
            return f"{flag} {path} is the --cloud file: it would be overwritten; write elsewhere"
    if args.png is not None and args.png.absolute() == args.out.absolute():
        return f"--out and --png are both {args.out}: give two files"
    return None


def _msv_max(args, scorer) -> float:
    if args.msv_max is not None:
        return float(args.msv_max)
    if scorer is not None:
        return float(scorer.meta.msv_max)
    if (args.warehouse / "tables").is_dir():
        from da2_tasks.store.warehouse import Warehouse
        from flows.select import SceneUnavailable, score_reference

        try:
            return score_reference(Warehouse(args.warehouse))[0]
        except SceneUnavailable:
            pass
    return FALLBACK_MSV_MAX


def default_method(with_model: bool) -> str:
    """The closed loop's best picker that can run here: a model's order checked by a simulated
    lift on the cloud (``model_lift``, MuJoCo), else the model alone; without a model the
    analytic Q (docs/learning.md, "Closed loop in simulation")."""
    if not with_model:
        return "analytic"
    return "model_lift" if installed("sim") else "model"


def cmd_select(args) -> int:
    import numpy as np

    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.cloud import CloudError
    from da2_tasks.store.files import atomic_write_bytes

    started = time.perf_counter()
    config = common.load_config(args)
    method = args.method or default_method(args.checkpoint is not None)
    if method in ("model", "model_lift") and args.checkpoint is None:
        return _error("select", f"--method {method} needs --checkpoint")
    if method in ("analytic_lift", "model_lift") and not installed("sim"):
        return _error(
            "select", f"--method {method} lifts in MuJoCo: it needs {install_hint(['sim'])}"
        )
    problem = _output_problem(args)
    if problem is not None:
        return _error("select", problem)
    gripper = load_gripper(config.sampling.gripper)
    try:
        points = load_cloud_file(args.cloud)
    except CloudError as error:
        return _error("select", str(error))
    scorer = None
    if args.checkpoint is not None and method in ("model", "model_lift"):
        from da2_tasks.learning.checkpoint import CheckpointError
        from da2_tasks.learning.select import ModelScorer

        try:
            scorer = ModelScorer(args.checkpoint, gripper, config.select)
        except CheckpointError as error:
            return _error("select", str(error))
    from da2_tasks.learning.select import select_pairs

    msv_max = _msv_max(args, scorer)
    try:
        candidates, selections = select_pairs(
            points,
            gripper,
            config.select,
            msv_max,
            (method,),
            args.top_k,
            scorer,
            config.score,
            config.physics,
        )
    except CloudError as error:
        return _error("select", f"{args.cloud}: {error}")
    selection = selections[method]
    result = {
        "cloud": str(args.cloud),
        "method": method,
        "model_id": scorer.model_id if scorer else None,
        "frame": "camera (OpenCV: x right, y down, z forward), metres; poses row-major 4x4",
        "T_cam_canonical": selection.pose_camera_canonical.tolist(),
        "msv_max": msv_max,
        "counts": {k: int(v) for k, v in candidates.counts.items()},
        "timings_s": {k: round(v, 4) for k, v in candidates.timings.items()},
        "pairs": [],
    }
    for rank in range(len(selection.grasp_a)):
        entry = {
            "rank": rank + 1,
            "grasp_a": int(selection.grasp_a[rank]),
            "grasp_b": int(selection.grasp_b[rank]),
            "score": _json_float(selection.ranking_score[rank]),
            "T_cam_tcp_a": selection.poses_a[rank].tolist(),
            "T_cam_tcp_b": selection.poses_b[rank].tolist(),
        }
        for name, values in selection.scores.items():
            value = values[rank]
            entry[name] = bool(value) if values.dtype == bool else _json_float(value)
        result["pairs"].append(entry)
    atomic_write_bytes(json.dumps(result, indent=1).encode(), args.out)
    if args.png is not None:
        draw_selection(np.asarray(points, dtype=np.float64), selection, gripper, args)
    best = selection.ranking_score[0]
    print(
        f"da2 select: {len(selection.grasp_a)} pair(s) of {candidates.counts['pairs']} candidates "
        f"({candidates.counts['grasps']} grasps); best {method} score {best:.3f} in "
        f"{time.perf_counter() - started:.2f} s -> {args.out}"
        + (f", {args.png}" if args.png else "")
    )
    return 0


def _json_float(value):
    value = float(value)
    return value if value == value and abs(value) != float("inf") else None


def cmd_export_cloud(args) -> int:
    import io

    import numpy as np

    from da2_tasks.store.files import atomic_write_bytes
    from da2_tasks.store.warehouse import Warehouse
    from flows.select import SceneUnavailable, export_scene_cloud

    if not common.require_warehouse(args.warehouse, "export-cloud"):
        return common.EXIT_BAD_INPUT
    if args.out.suffix.lower() != ".npy":
        return _error("export-cloud", f"{args.out}: write a .npy file")
    config = common.load_config(args)
    try:
        points, _ = export_scene_cloud(Warehouse(args.warehouse), args.scene_id, config)
    except SceneUnavailable as error:
        return _error("export-cloud", str(error))
    buffer = io.BytesIO()
    np.save(buffer, points)
    atomic_write_bytes(buffer.getvalue(), args.out)
    print(
        f"da2 export-cloud: {len(points):,} points of scene {args.scene_id} (camera 1, object "
        f"and table, camera frame [m]) -> {args.out}"
    )
    return 0


def cmd_closed_loop(args) -> int:
    from da2_tasks.store.queries import run_query
    from da2_tasks.store.warehouse import Warehouse
    from flows.select import SceneUnavailable, run_closed_loop, test_scenes

    if not common.require_warehouse(args.warehouse, "closed-loop"):
        return common.EXIT_BAD_INPUT
    config = common.load_config(args)
    wh = Warehouse(args.warehouse).init()
    scene_ids, note = test_scenes(wh, args.split)
    if not scene_ids:
        return _error("closed-loop", f"no rendered scene in {note}")
    problem = _check_models(args.checkpoint, wh, config)
    if problem is not None:
        return _error("closed-loop", problem)
    started, since = time.perf_counter(), common.stage_start()
    try:
        summary = run_closed_loop(
            args.warehouse,
            config,
            args.checkpoint,
            args.split,
            args.repair,
            common.thread_runner(args),
        )
    except SceneUnavailable as error:
        return _error("closed-loop", str(error))
    finally:
        common.finish_stage("closed-loop", args.warehouse, since, config)
    report = run_query(
        wh.connect(), "closed_loop_success", scene_ids=summary["scenes"], n_boot=2000, seed=0
    )
    print(common.format_table(report))
    print(
        f"da2 closed-loop: {len(summary['scenes'])} scenes ({summary['note']}; models: "
        f"{summary['models']}) in {time.perf_counter() - started:.1f} s -> table "
        "selection_checks (success = collision-free ∧ force closure ∧ lifted; 95 % bootstrap "
        "interval over objects)"
    )
    return 0


def _check_models(checkpoints, wh, config) -> str | None:
    """Why the closed loop cannot judge its models (a checkpoint that does not fit; the latest
    model without torch), or None."""
    from da2_tasks.extras import install_hint, installed
    from flows.learning import latest_model

    if checkpoints is None:
        if latest_model(wh.root) is None or installed("learn"):
            return None
        return f"the warehouse's latest model needs {install_hint(['learn'])}"
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.checkpoint import CheckpointError
    from da2_tasks.learning.select import ModelScorer

    for path in checkpoints:
        try:
            ModelScorer(path, load_gripper(config.sampling.gripper), config.select)
        except CheckpointError as error:
            return str(error)
    return None


def cmd_cloud_pairs(args) -> int:
    from da2_tasks.store.warehouse import Warehouse
    from flows.cloud_pairs import run_cloud_pairs
    from flows.select import SceneUnavailable, test_scenes

    if not common.require_warehouse(args.warehouse, "cloud-pairs"):
        return common.EXIT_BAD_INPUT
    config = common.load_config(args)
    splits = tuple(s for s in args.split.split(",") if s)
    wh = Warehouse(args.warehouse).init()
    if not any(test_scenes(wh, split)[0] for split in splits):
        return _error("cloud-pairs", f"no rendered scene in split(s) {args.split!r}")
    started, cpu, since = time.perf_counter(), time.process_time(), common.stage_start()
    try:
        summary = run_cloud_pairs(
            args.warehouse, config, splits, args.max_scenes, common.thread_runner(args), args.repair
        )
    except SceneUnavailable as error:
        return _error("cloud-pairs", str(error))
    finally:
        common.finish_stage("cloud-pairs", args.warehouse, since, config)
    for line in summary["skipped"]:
        print(f"  skipped {line}")
    print(
        f"da2 cloud-pairs: {len(summary['scenes'])} scenes, {summary['n_pairs']} candidate "
        f"pairs, {summary['n_success']}/{summary['n_lifts']} simulated lifts held, "
        f"{len(summary['skipped'])} scenes skipped; tasks {summary['task_cpu_s']:.0f} CPU s, "
        f"this process {time.process_time() - cpu:.0f} CPU s, "
        f"{time.perf_counter() - started:.1f} s wall -> table cloud_pairs"
    )
    return 0


SELECTION_COLOURS = ("tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink")
SELECTION_SIZE_PX = (1560, 820)  # the PNG of `da2 select --png`, width × height [px]
SELECTION_DPI = 120


def draw_selection(points, selection, gripper, args, max_points: int = 30000) -> None:
    """The cloud and the chosen grippers in the camera frame of the JSON (OpenCV: x right,
    y down, z forward; the poses ``T_cam_tcp_a/b`` as written): a perspective view (drawn with
    −y up and z away from the viewer, as the camera sees) and the camera's own view (x right,
    y down), the top pairs (at most 5) in distinct colours, the two grippers of a pair joined
    by a dashed line; the legend's patches are the boxes' colours.

    points : (n, 3) camera frame [m]
    """
    import numpy as np

    from da2_tasks import plotting
    from da2_tasks.reports.scene_view import draw_grippers, draw_grippers_2d, pair_handles

    if len(points) > max_points:  # a random subset: a stride would draw the image's scanlines
        keep = np.random.default_rng(0).choice(len(points), max_points, replace=False)
        points = points[np.sort(keep)]
    pairs = []
    for rank in range(min(len(selection.grasp_a), len(SELECTION_COLOURS))):
        score = _json_float(selection.ranking_score[rank])
        label = f"#{rank + 1}" + (f" ({selection.method} {score:.3f})" if score is not None else "")
        poses = (selection.poses_a[rank], selection.poses_b[rank])  # T_cam_tcp, as in the JSON
        pairs.append((label, poses, SELECTION_COLOURS[rank]))
    # The 3-D view shows (x, z, −y) of the camera frame: a rotation, so boxes stay boxes.
    display = np.eye(4)
    display[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    shown = points @ display[:3, :3].T
    shown_pairs = [(label, tuple(display @ p for p in poses), c) for label, poses, c in pairs]
    centre = (shown.min(axis=0) + shown.max(axis=0)) / 2.0 if len(shown) else np.zeros(3)
    span = max(float(np.ptp(shown, axis=0).max()) if len(shown) else 1.0, 0.3) * 0.6
    plt = plotting.pyplot()
    width, height = SELECTION_SIZE_PX
    with plotting.style():
        figure = plt.figure(
            figsize=(width / SELECTION_DPI, height / SELECTION_DPI), dpi=SELECTION_DPI
        )
        axes = figure.add_subplot(1, 2, 1, projection="3d")
        axes.scatter(*shown.T, c=points[:, 2], cmap="viridis_r", s=0.3, alpha=0.5, linewidths=0)
        draw_grippers(axes, gripper, shown_pairs)
        for _label, poses, colour in shown_pairs:
            ends = np.array([poses[0][:3, 3], poses[1][:3, 3]])
            axes.plot(*ends.T, linestyle=(0, (3, 2)), color=colour, lw=1.0)
        for axis, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre, strict=True):
            axis(c - span, c + span)
        axes.set_box_aspect((1, 1, 1))
        axes.view_init(elev=20, azim=-70)
        plotting.sparse_ticks_3d(axes, labelpad=16)
        axes.set_xlabel("x (right) [m]")
        axes.set_ylabel("z (forward) [m]")
        axes.set_zlabel("−y (up) [m]")
        axes.set_title("perspective (camera frame)", pad=18)
        view = figure.add_subplot(1, 2, 2)
        plane = plotting.PLANES["top"]  # (x, y): the image plane
        view.scatter(points[:, 0], points[:, 1], c=points[:, 2], cmap="viridis_r", s=0.3,
                     linewidths=0)  # fmt: skip
        draw_grippers_2d(view, gripper, pairs, plane)
        for _label, poses, colour in pairs:
            ends = np.array([poses[0][:3, 3], poses[1][:3, 3]])
            view.plot(ends[:, 0], ends[:, 1], linestyle=(0, (3, 2)), color=colour, lw=1.0)
        middle = (points.min(axis=0) + points.max(axis=0)) / 2.0 if len(points) else np.zeros(3)
        view.set_xlim(middle[0] - span, middle[0] + span)
        view.set_ylim(middle[1] + span, middle[1] - span)  # y down, as in the image
        plotting.label_plane(view, plane)
        view.set_xlabel("x (right) [m]")
        view.set_ylabel("y (down) [m]")
        view.set_title("the camera's view (x right, y down); colour: depth z")
        view.grid(alpha=0.3)
        if pairs:
            figure.legend(handles=pair_handles(pairs), loc="lower center", ncol=len(pairs),
                          frameon=False)  # fmt: skip
        figure.suptitle(
            f"{args.cloud.name}: {len(points):,} points drawn; the top pairs by "
            f"{selection.method} in the frame of {args.out.name} (OpenCV camera frame), dashed: "
            "the two grippers of a pair"
        )
        figure.tight_layout(rect=(0.0, 0.07, 1.0, 0.97))
    args.png.parent.mkdir(parents=True, exist_ok=True)
    args.png.write_bytes(plotting.png_bytes(figure))

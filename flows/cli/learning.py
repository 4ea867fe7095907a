"""``da2 train`` and ``da2 evaluate`` (docs/spec.md §8): Dual-PointNetGPD on the warehouse's scenes.

da2 train [--preset tiny|learn|paper] [--model siamese|paper|posed]
          [--train-on scene_pairs|cloud_pairs|both] [--[no-]lifts-every-epoch] [--epochs N]
          [--workers N] [--warehouse DIR] [--repair]
da2 evaluate [--checkpoint FILE|DIR] [--workers N] [--warehouse DIR] [--repair]

``--repair`` (every stage command): every file the manifest records is hashed first, so what
this command wrote that was damaged in place is written again (``flows.stage.Run.check_files``;
what ``da2 verify`` suggests for its tables).

Bad input (no warehouse, no usable scene pairs, an empty split, a checkpoint whose weights do
not fit its model config) is one line on stderr and exit status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from da2_tasks.config import TRAIN_PRESETS, TrainConfig
from flows.cli import common
from flows.cli.publish import checkpoint_path


def register(subparsers, show, formatter_class) -> None:
    p = common.command(
        subparsers,
        "train",
        "train Dual-PointNetGPD on the rendered scenes (cached; resumes when killed)",
        formatter_class,
        cmd_train,
    )
    p.add_argument(
        "--preset",
        default="tiny",
        choices=tuple(TRAIN_PRESETS),
        help="training preset: tiny (CPU, minutes), learn (tiny's schedule for the posed model "
        "on scene and cloud pairs) or paper (docs/spec.md §8 schedule, GPU)",
    )
    p.add_argument(
        "--model",
        default=None,
        choices=common.flag_choices(TrainConfig, "model"),
        help="siamese (shared encoder per gripper), paper (union cloud) or posed (TCP-frame "
        "crops, pose tokens, P(success)); default siamese",
    )
    p.add_argument(
        "--train-on",
        default=None,
        choices=common.flag_choices(TrainConfig, "train_on"),
        help="scene_pairs (the dataset's mesh-sampled pairs), cloud_pairs (selection's own "
        "candidates, labelled exactly and lifted) or both; default scene_pairs",
    )
    p.add_argument(
        "--lifts-every-epoch",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="every training pair a simulated lift decided in every epoch, the rest a draw "
        "(TrainConfig.lifts_every_epoch; docs/learning.md); default: the preset's (on for "
        "learn, off otherwise)",
    )
    p.add_argument(
        "--epochs",
        type=common.flag(TrainConfig, "epochs"),
        default=None,
        help="override the preset's epochs, ≥ 1",
    )
    p.add_argument(
        "--seed",
        type=common.flag(TrainConfig, "seed"),
        default=None,
        help="training seed ≥ 0 (default 0)",
    )
    p.add_argument(
        "--device",
        default=None,
        choices=common.flag_choices(TrainConfig, "device"),
        help="default: auto (cuda needs a CUDA build of torch and a GPU)",
    )
    p.add_argument(
        "--evaluate", action="store_true", help="run `da2 evaluate` on the model afterwards"
    )
    common.workers_arg(p, "scenes cropped")
    common.repair_arg(p)

    p = common.command(
        subparsers,
        "evaluate",
        "predictions on the val/test scenes and every docs/spec.md §8 metric, with references",
        formatter_class,
        cmd_evaluate,
    )
    p.add_argument(
        "--checkpoint",
        type=checkpoint_path,
        default=None,
        help="a checkpoint file or a `da2 export model` folder (default: the warehouse's latest "
        "trained model)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs in reports/")
    common.workers_arg(p, "scenes cropped")
    common.repair_arg(p)


def _fail(command: str, message: str) -> int:
    print(f"da2 {command}: error: {message}", file=sys.stderr)
    return 2


def precheck_training(warehouse: Path, split_config, train_config) -> str | None:
    """The reason training cannot start (before anything is written), or None."""
    from da2_tasks.learning.splits import SplitError, make_split
    from da2_tasks.store.warehouse import Warehouse

    problem = common.missing_warehouse(warehouse)
    if problem:
        return problem
    con = Warehouse(warehouse).connect()
    try:
        objects = con.sql(
            "select object_id, category from objects where status = 'ok' order by object_id"
        ).fetchall()
        if not objects:
            return f"{warehouse}: no 'ok' objects (run `da2 dataset`)"
        from flows.learning import holdout_eligible

        ids = [o for o, _ in objects]
        try:
            split = make_split(
                ids, [c for _, c in objects], split_config, holdout_eligible(con, ids)
            )
        except SplitError as error:
            return f"{warehouse}: {error}"
        usable = dict(
            con.sql(
                "select object_id, sum(n_usable) from scenes where status = 'ok' group by 1"
            ).fetchall()
        )
        candidates = dict(
            con.sql("select object_id, count(*) from cloud_pairs group by 1").fetchall()
        )
    finally:
        con.close()
    for name in ("train", "val"):
        members = split.members(name)
        if not members:
            return f"{warehouse}: the {name} split is empty ({len(objects)} objects)"
        if train_config.train_on != "cloud_pairs" and not sum(
            int(usable.get(o) or 0) for o in members
        ):
            return (
                f"{warehouse}: no usable scene pairs in the {name} split (render scenes with "
                "`da2 dataset`; a pair is usable when visible and free of the table)"
            )
        if train_config.train_on != "scene_pairs" and not sum(
            int(candidates.get(o) or 0) for o in members
        ):
            return (
                f"{warehouse}: --train-on {train_config.train_on} needs selection's candidates "
                f"(cloud_pairs) of the {name} split's scenes; the warehouse has none"
            )
    return None


def cmd_train(args) -> int:
    from da2_tasks.config import ConfigError, load_train_config

    try:
        train_config = load_train_config(
            args.preset,
            model=args.model,
            train_on=args.train_on,
            lifts_every_epoch=args.lifts_every_epoch,
            epochs=args.epochs,
            seed=args.seed,
            device=args.device,
        )
    except ConfigError as error:
        return _fail("train", str(error))
    from da2_tasks.learning.train import device_problem

    problem = device_problem(train_config.device)
    if problem:
        return _fail("train", f"--device {train_config.device}: {problem}")
    if not common.require_warehouse(args.warehouse, "train"):
        return common.EXIT_BAD_INPUT
    from flows.learning import split_config_of

    split_config = split_config_of(args.warehouse)
    problem = precheck_training(args.warehouse, split_config, train_config)
    if problem:
        return _fail("train", problem)
    from da2_tasks.learning.checkpoint import CheckpointError
    from flows.learning import LearningInputError, run_training
    from flows.stage import RunSummary, StageFailed

    started, since = time.perf_counter(), common.stage_start()
    try:
        result = run_training(
            args.warehouse, train_config, split_config, args.repair, common.thread_runner(args)
        )
    except (LearningInputError, CheckpointError, StageFailed) as error:
        return _fail("train", str(error))
    finally:
        common.finish_stage("train", args.warehouse, since)
    elapsed = time.perf_counter() - started
    print(
        f"da2 train: model {result['model_id']} ({result['kind']}, {result['widths']}) "
        f"{result['epochs']} epochs on {result['n_train_pairs']} train pairs, "
        f"{result['device']}; {RunSummary.from_dict(result).tasks_line()} in {elapsed:.1f} s "
        f"-> {result['checkpoint']}"
    )
    if args.evaluate:
        args.checkpoint = Path(result["checkpoint"])
        args.no_figures = False
        return cmd_evaluate(args)
    return 0


def cmd_evaluate(args) -> int:
    if not common.require_warehouse(args.warehouse, "evaluate"):
        return common.EXIT_BAD_INPUT
    from da2_tasks.config import load_train_config
    from da2_tasks.learning.checkpoint import CheckpointError, load_checkpoint

    if args.checkpoint is not None:
        try:
            load_checkpoint(args.checkpoint)  # a bad file fails here, before anything is written
        except CheckpointError as error:
            return _fail("evaluate", str(error))
    from da2_tasks.reports.learning import evaluation_report, learning_figures
    from flows.learning import LearningInputError, latest_model, run_evaluation
    from flows.stage import RunSummary, StageFailed

    if args.checkpoint is None and latest_model(args.warehouse) is None:
        return _fail("evaluate", f"{args.warehouse}: no trained model (run `da2 train` first)")
    started, since = time.perf_counter(), common.stage_start()
    try:
        train_config = load_train_config("tiny")
        result = run_evaluation(
            args.warehouse, args.checkpoint, train_config, args.repair, common.thread_runner(args)
        )
    except (LearningInputError, CheckpointError, StageFailed) as error:
        return _fail("evaluate", str(error))
    finally:
        common.finish_stage("evaluate", args.warehouse, since)
    report = evaluation_report(args.warehouse, result["model_id"])
    print(report["text"])
    if not args.no_figures:
        for path in learning_figures(args.warehouse, result["model_id"], report):
            print(f"  figure {path}")
    elapsed = time.perf_counter() - started
    tasks = RunSummary.from_dict(result).tasks_line()
    print(f"da2 evaluate: {result['n_predictions']} predictions; {tasks} in {elapsed:.1f} s")
    return 0

"""``da2 stats``, ``da2 show object`` and ``da2 card`` (``da2 export`` / ``import``: ``interop``).

    da2 stats [--warehouse DIR] [--out DIR] [--no-sweep] [--no-picture] [--version RUN_ID]
    da2 stats gamma-sweep [--warehouse DIR] [--gammas 0.2 0.3 0.4] [--sweep-limit N] [--preset ...]
    da2 show object OBJECT_ID [--out object.png | --html object.html] [--top-k K] [--style ...]
    da2 card [--warehouse DIR] [--out DIR]

``stats`` writes the figures (the paper's Fig. 3a/3b, measure distributions, class balance, per
category, a Fig. 1-style picture), ``report.md`` / ``report.html``, ``DATASET_CARD.md`` and
``manifest.json`` into ``<warehouse>/reports/``; every number comes from
``da2_tasks/store/sql/queries/*.sql``. ``stats gamma-sweep`` samples the first ``--sweep-limit``
objects once per γ into ``<warehouse>/sweeps/gamma-<γ>/`` (cached per object like ``da2 dataset``)
and compares their Q_for distributions (Fig. 3a); plain ``stats`` runs it before the report unless
``--no-sweep`` (the sweep reuses the warehouse's latest run configuration, so a ``tiny`` warehouse
gets a ``tiny`` sweep). ``stats --version RUN_ID`` (or ``latest``) reports the dataset as of that
run: every number, figure, the card and the manifest from one connection whose views show that
version's objects (``common.connect``, as ``da2 sql --version``); no sweep is run or drawn (the
sweep samples the current meshes), Fig. 3a shows the version's own pairs.

``show object`` is registered on the ``show`` parser that ``flows.cli.build_parser`` creates.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from da2_tasks.config import PictureConfig, RunConfig, SamplingConfig, StatsConfig
from flows.cli import common
from flows.cli.publish import html_arg

STATS_MODES = ("report", "gamma-sweep")


def register(subparsers, show, formatter_class) -> None:
    defaults = StatsConfig()
    p = common.command(
        subparsers,
        "stats",
        "statistics report (Fig. 3a/3b, Table I, distributions, class balance) from committed SQL",
        formatter_class,
        cmd_stats,
    )
    p.add_argument(
        "mode",
        nargs="?",
        default="report",
        choices=STATS_MODES,
        help="report: figures + report + card + manifest; gamma-sweep: sample the first "
        "objects once per γ into <warehouse>/sweeps/ and compare them (Fig. 3a)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: <warehouse>/reports)"
    )
    p.add_argument(
        "--no-sweep",
        action="store_true",
        help="report without running the γ-sweep (by default it runs first; cached per object, "
        "a re-run costs seconds)",
    )
    p.add_argument(
        "--no-picture",
        action="store_true",
        help="skip the Fig. 1-style picture (needs offscreen GL)",
    )
    p.add_argument(
        "--version",
        dest="dataset_version",
        default=None,
        metavar="RUN_ID",
        help="report the dataset as of a run (its objects only; `da2 versions` lists the run "
        "ids; latest: the current dataset; no γ-sweep); default: every object the warehouse "
        "holds",
    )
    p.add_argument(
        "--gammas",
        type=common.flag(SamplingConfig, "cone_tan"),
        nargs="+",
        default=list(defaults.sweep_gammas),
        help="cone γ = tan(α/2) values of the sweep, each > 0",
    )
    p.add_argument(
        "--sweep-limit",
        type=common.flag(StatsConfig, "sweep_limit"),
        default=defaults.sweep_limit,
        help="objects (the first N sources) sampled per γ, ≥ 1",
    )
    p.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help="meshes folder for the sweep "
        "(default: the warehouse's latest run's, or the embedded set)",
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=common.PRESET_NAMES,
        help="configuration of the sweep runs (default: the warehouse's latest run's)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML/JSON file overriding config fields of the sweep",
    )
    p.add_argument(
        "--seed",
        type=common.flag(RunConfig, "seed"),
        default=None,
        help="global seed ≥ 0 of the sweep (default: the configuration's)",
    )
    common.workers_arg(p, "objects of the sweep")

    s = common.command(
        show,
        "object",
        "an object with its best pairs as grippers coloured by score (the paper's Fig. 1)",
        formatter_class,
        cmd_show_object,
    )
    s.add_argument(
        "object_id",
        help='objects.object_id, e.g. from `da2 sql "select object_id, source_name from objects"`',
    )
    s.add_argument("--out", type=Path, default=Path("object.png"), help="PNG file to write")
    html_arg(s)
    s.add_argument(
        "--top-k",
        type=common.flag(PictureConfig, "top_k"),
        default=defaults.picture_top_k,
        help="best pairs (by score) drawn, ≥ 1",
    )
    s.add_argument(
        "--style",
        default="sticks",
        choices=common.flag_choices(PictureConfig, "gripper_style"),
        help="grippers as the authors' stick figure, or as our collision boxes",
    )

    p = common.command(
        subparsers,
        "card",
        "write the dataset card and manifest (counts, config, seeds, sources, shard hashes)",
        formatter_class,
        cmd_card,
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: <warehouse>/reports)"
    )


def _stats_config(args):
    from da2_tasks.config import load_section

    return load_section(
        StatsConfig, {"sweep_gammas": tuple(args.gammas), "sweep_limit": args.sweep_limit}
    )


def cmd_stats(args) -> int:
    if not common.require_warehouse(args.warehouse):
        return common.EXIT_BAD_INPUT
    version = args.dataset_version
    if version is not None and args.mode == "gamma-sweep":
        common.fail("--version reports an earlier dataset; gamma-sweep samples the current meshes")
    con = common.connect(args.warehouse, version=version)  # an unknown version: exit 2 here
    sweep_code = 0
    if version is None and (args.mode == "gamma-sweep" or not args.no_sweep):
        sweep_code = run_gamma_sweep(args)
        if args.mode == "gamma-sweep":
            return sweep_code
    from da2_tasks.reports import card, report

    config = _stats_config(args)
    started = time.perf_counter()
    files = report.write_report(
        args.warehouse, args.out, config, not args.no_picture, con=con, version=version
    )
    card_path, manifest = card.write_card(
        args.warehouse, args.out, config, con=con, version=version
    )
    con.close()
    print(
        f"da2 stats: wrote {files.report_md} and {files.report_html}, {len(files.figures)} figures"
        + (f", {files.picture.name}" if files.picture else "")
        + f", {card_path.name}, {manifest.name} "
        f"in {time.perf_counter() - started:.1f} s"
    )
    if files.picture_error:
        print(f"  picture skipped: {files.picture_error}")
    return sweep_code


def _sweep_base_config(args):
    """The configuration each γ run starts from: flags if given, else the warehouse's latest run
    (a bad value of either: one line, exit 2)."""
    import json

    from da2_tasks.config import ConfigError, load_config, load_config_dict
    from da2_tasks.store.queries import connect, rows

    try:
        if args.preset is not None or args.config is not None:
            preset = args.preset or "default"
            return load_config(preset, args.config, seed=args.seed), preset
        runs = rows(connect(args.warehouse), "runs_summary")
        if runs:
            data, dropped = known_fields(json.loads(runs[0]["config_json"]), RunConfig)
            if dropped:
                print(
                    "  the latest run's configuration has fields this code lacks, ignored: "
                    f"{', '.join(dropped)}"
                )
            return load_config_dict(data), runs[0]["preset"]
        return load_config("default", None, seed=args.seed), "default"
    except ConfigError as error:
        common.fail(str(error))


def known_fields(data: dict, cls: Any, prefix: str = "") -> tuple[dict, list[str]]:
    """``data`` (a ``RunConfig.to_dict()`` of some code version) restricted to the fields of the
    dataclass ``cls`` now; returns it and the dotted names of the fields dropped."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kept, dropped = {}, []
    for key, value in data.items():
        if key not in fields:
            dropped.append(prefix + key)
            continue
        is_class = isinstance(cls, type) and dataclasses.is_dataclass(cls)
        default = getattr(cls(), key) if is_class else None
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value, more = known_fields(value, type(default), f"{prefix}{key}.")
            dropped += more
        kept[key] = value
    return kept, dropped


def _reset_if_other_config(target: Path, config_hash: str) -> None:
    """Delete a sweep warehouse built with another configuration (its shards would mix with the
    new run's: shards are per object, and another limit or seed leaves other objects behind)."""
    import shutil

    from da2_tasks.store.queries import connect, rows

    if not (target / "tables").is_dir():
        return
    runs = rows(connect(target), "runs_summary")
    if runs and runs[0]["config_hash"] != config_hash:
        print(
            f"  {target}: built with config {runs[0]['config_hash']}, now {config_hash}: rebuilding"
        )
        shutil.rmtree(target)


def run_gamma_sweep(args) -> int:
    """Sample the first objects once per γ into <warehouse>/sweeps/gamma-<γ>/; print Fig. 3a's
    table."""
    from da2_tasks.reports import collect, figures, report
    from da2_tasks.store import queries
    from flows.labels import labelled
    from flows.pipeline import run_dataset

    base, preset = _sweep_base_config(args)
    if args.seed is not None:
        base = dataclasses.replace(base, seed=args.seed)
    meshes = args.meshes
    if meshes is not None and not meshes.is_dir():
        common.fail(f"meshes folder not found: {meshes}")
    if meshes is None:
        runs = queries.rows(queries.connect(args.warehouse), "runs_summary")
        if runs and runs[0]["meshes"] != "builtin":
            meshes = Path(runs[0]["meshes"])
    failed = 0
    started = time.perf_counter()
    for gamma in args.gammas:
        config = dataclasses.replace(
            base,
            limit=args.sweep_limit,
            sampling=dataclasses.replace(base.sampling, cone_tan=gamma),
        )
        target = collect.sweep_warehouse(args.warehouse, gamma)
        _reset_if_other_config(target, config.config_hash)
        # a run of its own, named after the warehouse it serves, its lines in its log only
        with labelled(
            command="stats gamma-sweep", gamma=gamma, warehouse=args.warehouse.resolve().name
        ):
            summary = run_dataset(
                target,
                config,
                meshes,
                preset,
                common.thread_runner(args),
                stages=("ingest", "sample", "label"),
                echo=False,
            )
        failed += summary["n_failed"]
        print(f"  γ = {gamma:g}: {common.summary_line(summary)} -> {target}")
        for line in summary["failures"]:
            print(f"    FAILED {line}")
    config = _stats_config(args)
    curves = collect.sweep_curves(args.warehouse, config.bins_q_for)
    out = (args.out or args.warehouse / report.REPORT_DIR) / "fig3a_gamma_sweep.png"
    figures.figure_pairs_by_q_for(curves, out, config, from_sweep=True)
    print(f"{'curve':<24} {'objects':>7} {'pairs':>7} {'mean Q_for':>10} {'median Q_for':>12}")
    for curve in curves:  # q_for_by_gamma.sql of each sweep warehouse
        row = curve.summary
        print(
            f"{figures.gamma_label(curve.cone_tan):<24} {row['n_objects']:>7} {row['n_pairs']:>7} "
            f"{row['mean_q_for']:>10.4f} {row['median_q_for']:>12.4f}"
        )
    print(
        f"da2 stats gamma-sweep: {len(args.gammas)} runs in {time.perf_counter() - started:.1f} s "
        f"-> {out}"
    )
    return 1 if failed else 0


def cmd_show_object(args) -> int:
    from da2_tasks.config import load_section
    from da2_tasks.reports import pictures

    if not common.require_warehouse(args.warehouse):
        return common.EXIT_BAD_INPUT
    config = load_section(PictureConfig, {"top_k": args.top_k, "gripper_style": args.style})
    try:
        if args.html is not None:
            from da2_tasks.reports.viewer import write_object_viewer

            out = write_object_viewer(args.warehouse, args.object_id, args.html, config)
        else:
            out = pictures.write_object_picture(args.warehouse, args.object_id, args.out, config)
    except pictures.PictureError as error:
        print(f"da2 show: error: {error}", file=sys.stderr)
        return 2
    print(f"da2 show: wrote {out}")
    return 0


def cmd_card(args) -> int:
    from da2_tasks.reports import card

    if not common.require_warehouse(args.warehouse):
        return common.EXIT_BAD_INPUT
    card_path, manifest = card.write_card(args.warehouse, args.out)
    print(f"da2 card: wrote {card_path} and {manifest}")
    return 0

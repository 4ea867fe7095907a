"""The picker's ablation (issue 20 item 4): each (model, train_on) variant trained on one
warehouse, evaluated, and judged in one closed loop; a Markdown table from the committed SQL.

Run (after ``make cloud-pairs``; the warehouse needs its ``cloud_pairs`` for any variant that
trains on them)::

    .venv/bin/python bench/bench_picker_ablation.py --warehouse warehouse-learn \\
        [--variants siamese:scene_pairs,paper:scene_pairs,posed:scene_pairs,posed:both] \\
        [--preset learn] [--train-preset tiny] [--epochs N] [--out FILE]

Every variant is ``da2 train --preset <train-preset> --model M --train-on T`` (cached: an
unchanged re-run trains nothing) and ``da2 evaluate`` of its model; then one ``da2 closed-loop``
with every variant's checkpoint ranks the same candidates of each test scene (the references
and oracles once). Per variant: training wall time (``learning_models``), test ranking of the
scene pairs (``learning_ranking``: top-k precision and AP of good, beside analytic-from-cloud),
of selection's own candidates (``learning_cloud_ranking``: AP of success, beside
analytic-from-cloud), each a mean over scenes with a 95 % bootstrap interval over objects; then
``learn_results``' closed-loop table (``closed_loop_success``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learn_results import learn_results

from da2_tasks.config import ConfigError, load_config, load_train_config
from da2_tasks.reports.learning import evaluation_report
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.queries import connect, rows

VARIANTS = "siamese:scene_pairs,paper:scene_pairs,posed:scene_pairs,posed:both"
K = 10  # docs/spec.md §8: top-10 precision


def train_variants(root: Path, variants: list[tuple[str, str]], preset: str, epochs: int | None):
    """Train and evaluate each variant; returns [(model, train_on, model_id, checkpoint)]."""
    from flows.learning import run_evaluation, run_training, split_config_of

    split_config = split_config_of(root)  # the warehouse's own split, as `da2 train` uses
    trained = []
    for model, train_on in variants:  # a few variants; each trains for minutes
        config = load_train_config(preset, model=model, train_on=train_on, epochs=epochs)
        result = run_training(root, config, split_config)
        run_evaluation(root, root / result["checkpoint_path"], config)
        trained.append((model, train_on, result["model_id"], root / result["checkpoint_path"]))
        print(f"ablation: {model}/{train_on} -> {result['model_id']}", file=sys.stderr)
    return trained


def cell(entry: dict | None, metric: str) -> str:
    return "–" if entry is None else entry[metric].text()


def ablation_table(root: Path, trained: list[tuple[str, str, str, Path]]) -> str:
    """One row per variant: its numbers on the test split, analytic-from-cloud's beside them."""
    con = connect(root)
    seconds = {r["model_id"]: r["seconds"] for r in rows(con, "learning_models")}
    header = [
        "model",
        "train_on",
        "train wall [min]",
        f"top-{K} precision of good",
        f"(analytic) top-{K}",
        "AP of good",
        "(analytic) AP of good",
        "AP of success (candidates)",
        "(analytic) AP of success",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for model, train_on, model_id, _ in trained:
        report = evaluation_report(root, model_id, k=K)
        pairs = report["ranking"]["test"]
        cloud = report["cloud_ranking"].get("test", {})
        values = [
            model,
            train_on,
            f"{seconds.get(model_id, float('nan')) / 60:.1f}",
            cell(pairs.get("model"), "top_k_precision"),
            cell(pairs.get("analytic-cloud"), "top_k_precision"),
            cell(pairs.get("model"), "average_precision"),
            cell(pairs.get("analytic-cloud"), "average_precision"),
            cell(cloud.get("model"), "average_precision"),
            cell(cloud.get("analytic"), "average_precision"),
        ]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("--warehouse", type=Path, default=Path("warehouse-learn"))
    parser.add_argument("--variants", default=VARIANTS, help="model:train_on, comma-separated")
    parser.add_argument("--preset", default="learn", help="the warehouse's dataset preset")
    parser.add_argument("--train-preset", default="tiny", help="training preset of every variant")
    parser.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    parser.add_argument("--out", type=Path, default=None, help="Markdown file (default: stdout)")
    args = parser.parse_args(argv)
    if not (args.warehouse / "tables").is_dir():
        print(f"bench_picker_ablation: {args.warehouse} is not a warehouse")
        return 2
    variants = [tuple(v.split(":", 1)) for v in args.variants.split(",") if v]
    if not variants or any(len(v) != 2 for v in variants):
        print(f"bench_picker_ablation: --variants {args.variants!r}: give model:train_on, ...")
        return 2
    from flows.select import run_closed_loop

    root = args.warehouse.resolve()
    try:
        trained = train_variants(root, variants, args.train_preset, args.epochs)
    except ConfigError as error:  # an unknown model, train_on or preset: one line
        print(f"bench_picker_ablation: {error}")
        return 2
    run_closed_loop(root, load_config(args.preset), [c for *_, c in trained], "test")
    text = (
        "### Picker ablation (test split)\n\n"
        + ablation_table(root, trained)
        + "\n\nMeans over test scenes [95 % bootstrap interval over objects]; AP of success: "
        "selection's own candidates whose success is known (`learning_cloud_ranking`).\n\n"
        + learn_results(root)
    )
    if args.out is not None:
        atomic_write_bytes(text.encode(), args.out)
    sys.stdout.write(text if args.out is None else f"bench_picker_ablation: -> {args.out}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

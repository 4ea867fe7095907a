"""The learned model in the report: every number ``da2 evaluate`` prints, from the same committed
SQL, and the report's three learning figures.

The model shown is the latest trained one (``learning_models.sql``, latest first) that has
predictions. Its classification metrics per split are ``learning_classification``, its confusion
matrices ``learning_confusion``; the ranking metrics are the per-scene rows of
``learning_ranking`` turned into means over scenes with a seeded 95 % bootstrap interval over
objects (``learning.evaluate.ranking_summary``, the function ``da2 evaluate`` uses); the learning
curve is ``learning_epochs``; the objects per split ``split_counts``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from da2_tasks import plotting
from da2_tasks.config import StatsConfig
from da2_tasks.formats import counted, format_number
from da2_tasks.learning.evaluate import METHOD_COLOURS, RANKING_METRICS, ranking_summary
from da2_tasks.learning.samples import EVAL_SPLITS
from da2_tasks.store.queries import rows

if TYPE_CHECKING:
    import duckdb
    from matplotlib.figure import Figure

RANKING_K = 10  # docs/spec.md §8: precision of "good" among a scene's 10 best-ranked pairs
BOOTSTRAP_SEED = 0  # the bootstrap's seed, as `da2 evaluate`'s (fixed: intervals reproducible)
CLASS_NAMES = ("bad", "medium", "good")
SPLIT_NAMES = {"train": "training", "val": "validation", "test": "test"}
METRIC_NAMES = {
    "top1_good": "top-1 good",
    "top_k_precision": f"top-{RANKING_K} precision",
    "regret_at_1": "regret@1",
    "spearman": "Spearman ρ",
    "average_precision": "AP of good",
}


@dataclass(frozen=True)
class LearningResults:
    """What the report shows of one model.

    model : its ``learning_models`` row; classification : {split: ``learning_classification``
    row}; confusion : {split: ``learning_confusion`` rows}; ranking : {split: {method: {metric:
    Interval, "n_scenes": int}}}; epochs : ``learning_epochs`` rows; splits : {split: objects}
    """

    model: dict[str, Any]
    classification: dict[str, dict[str, Any]]
    confusion: dict[str, list[dict[str, Any]]]
    ranking: dict[str, dict[str, dict[str, Any]]]
    epochs: list[dict[str, Any]]
    splits: dict[str, int]
    k: int = RANKING_K


def closed_loop(con: duckdb.DuckDBPyConnection) -> list[dict[str, Any]]:
    """``selection_report`` over every scene ``da2 closed-loop`` checked (the table it prints);
    [] when it has not run."""
    scenes = [r[0] for r in con.sql("select distinct scene_id from selection_checks").fetchall()]
    return rows(con, "selection_report", scene_ids=sorted(scenes)) if scenes else []


CLOSED_LOOP_HEADER = [
    "method",
    "scenes",
    "selected",
    "collision-free",
    "force closure",
    "good",
    "free and in closure",
    "mean true Q",
    "mean time [s]",
]


def closed_loop_table(report: list[dict[str, Any]]) -> list[list[Any]]:
    """Rows under ``CLOSED_LOOP_HEADER`` (the query's percentages as shares)."""
    from da2_tasks.reports.document import Share

    def share(percent: Any) -> Share:
        return Share(None if percent is None else float(percent) / 100.0)

    return [
        [
            r["method"],
            r["scenes"],
            r["selected"],
            share(r["pct_collision_free"]),
            share(r["pct_force_closure"]),
            share(r["pct_good"]),
            share(r["pct_free_and_closure"]),
            r["mean_true_q"],
            r["mean_seconds"],
        ]
        for r in report
    ]


def collect_learning(
    con: duckdb.DuckDBPyConnection, k: int = RANKING_K, seed: int = BOOTSTRAP_SEED
) -> LearningResults | None:
    """The latest evaluated model's numbers, or None when no model has predictions."""
    models = [
        m
        for m in rows(con, "learning_models")
        if m["n_val_predictions"] + m["n_test_predictions"] > 0
    ]
    return model_results(con, models[0], k, seed) if models else None


def model_row(con: duckdb.DuckDBPyConnection, model_id: str) -> dict[str, Any]:
    """``model_id``'s ``learning_models`` row; ``{"model_id": model_id}`` alone for predictions
    filed under an id that is no trained model's (``da2 evaluate --checkpoint`` of another
    checkpoint: ``<model_id>-<8 hex of its sha256>``), which has no learning curve."""
    found = [m for m in rows(con, "learning_models") if m["model_id"] == model_id]
    return found[0] if found else {"model_id": model_id}


def model_results(
    con: duckdb.DuckDBPyConnection,
    model: dict[str, Any],
    k: int = RANKING_K,
    seed: int = BOOTSTRAP_SEED,
) -> LearningResults:
    """The numbers of the predictions filed under ``model["model_id"]`` (``model``: its
    ``learning_models`` row, ``model_row``): what ``da2 evaluate`` prints and the report shows."""
    model_id = model["model_id"]
    classification, confusion, ranking = {}, {}, {}
    for split in EVAL_SPLITS:
        classification[split] = rows(
            con, "learning_classification", model_id=model_id, split=split
        )[0]
        confusion[split] = rows(con, "learning_confusion", model_id=model_id, split=split)
        per_scene = rows(con, "learning_ranking", model_id=model_id, split=split, k=k)
        ranking[split] = ranking_summary(per_scene, seed)
    splits = {r["split"]: int(r["n_objects"]) for r in rows(con, "split_counts")}
    epochs = rows(con, "learning_epochs", model_id=model_id)
    return LearningResults(model, classification, confusion, ranking, epochs, splits, k)


def model_sentence(results: LearningResults) -> str:
    """One sentence naming the model, its training and the epoch kept."""
    m, s = results.model, results.splits
    objects = ", ".join(f"{s[name]} {name}" for name in ("train", "val", "test") if name in s)
    n_objects = sum(s.values())
    return (
        f"Model `{m['model_id']}` ({m['kind']}, {m['widths']} widths, {m['n_parameters']:,} "
        f"parameters), trained {m['epochs']} epochs on {m['n_train_pairs']:,} training samples "
        f"and validated on {m['n_val_pairs']:,} (usable scene pairs; split `{m['split_hash']}`: "
        f"{objects} of {counted(n_objects, 'object')}), on {m['device']}; the epoch kept is "
        f"{m['best_epoch']} (the best validation "
        f"{'success AP' if _learns_success(m) else 'balanced accuracy'})."
    )


def _learns_success(model: dict) -> bool:
    """Whether model selection kept the epoch by success AP: a posed model that saw lifts."""
    return model.get("kind") == "posed" and model.get("train_on", "scene_pairs") != "scene_pairs"


CLASSIFICATION_HEADER = [
    "split",
    "pairs",
    "accuracy",
    "balanced accuracy",
    "majority-class accuracy",
    "dangerous rate",
    "precision bad / medium / good",
    "recall bad / medium / good",
]


def classification_table(results: LearningResults) -> list[list[Any]]:
    """Rows under ``CLASSIFICATION_HEADER``: the numbers of ``da2 evaluate``'s first table."""

    def triple(row: dict, prefix: str) -> str:
        return " / ".join(
            format_number(row[f"{prefix}_{c}"]) if row[f"{prefix}_{c}"] is not None else "–"
            for c in CLASS_NAMES
        )

    return [
        [
            SPLIT_NAMES[split],
            row["n_pairs"],
            row["accuracy"],
            row["balanced_accuracy"],
            row["majority_accuracy"],
            row["dangerous_rate"],
            triple(row, "precision"),
            triple(row, "recall"),
        ]
        for split, row in results.classification.items()
    ]


def interval_text(interval: Any) -> str:
    """mean [low, high] in the report's number format; n/a when undefined."""
    if not np.isfinite(interval.mean):
        return "n/a"
    return (
        f"{format_number(interval.mean)} "
        f"[{format_number(interval.low)}, {format_number(interval.high)}]"
    )


def ranking_header(k: int) -> list[str]:
    return ["method", "scenes", *(METRIC_NAMES[m].replace("10", str(k)) for m in RANKING_METRICS)]


def ranking_table(results: LearningResults, split: str) -> list[list[Any]]:
    """Rows under ``ranking_header``: ``da2 evaluate``'s ranking table of one split."""
    return [
        [method, entry["n_scenes"], *(interval_text(entry[m]) for m in RANKING_METRICS)]
        for method, entry in results.ranking[split].items()
    ]


# --- figures ---------------------------------------------------------------------------------


def draw_learning_curve(results: LearningResults, config: StatsConfig = StatsConfig()) -> Figure:
    """Loss and balanced accuracy per epoch (training and validation), the epoch kept marked."""
    best = results.model["best_epoch"]
    with plotting.style():
        figure, axes = plotting.new_figure(config.figure_size_px, config.figure_dpi, ncols=2)
        loss_axes, accuracy_axes = axes[0]
        for split, style in (("train", "-o"), ("val", "--s")):
            mine = [r for r in results.epochs if r["split"] == split]
            epochs = [r["epoch"] for r in mine]
            label = SPLIT_NAMES[split]
            loss_axes.plot(epochs, [r["loss"] for r in mine], style, markersize=3, label=label)
            accuracy_axes.plot(
                epochs, [r["balanced_accuracy"] for r in mine], style, markersize=3, label=label
            )
        accuracy_axes.axhline(1 / 3, color="0.5", linewidth=0.8, linestyle=":", label="chance")
        for axes_ in (loss_axes, accuracy_axes):
            axes_.axvline(best, color="tab:red", linewidth=0.8, label=f"epoch kept ({best})")
            axes_.set_xlabel("epoch")
            axes_.grid(alpha=0.3)
            axes_.xaxis.get_major_locator().set_params(integer=True)
        loss_axes.set_ylabel("class-weighted loss (NLL)")
        accuracy_axes.set_ylabel("balanced accuracy")
        accuracy_axes.set_ylim(0.0, 1.0)
        handles, labels = accuracy_axes.get_legend_handles_labels()
        figure.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False)
        figure.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    return figure


def draw_confusion(results: LearningResults, config: StatsConfig = StatsConfig()) -> Figure:
    """Row-normalised confusion matrices of the validation and test splits, counts beside."""
    with plotting.style():
        figure, axes = plotting.new_figure(
            config.figure_size_px, config.figure_dpi, ncols=len(EVAL_SPLITS)
        )
        image = None
        for axes_, split in zip(axes[0], EVAL_SPLITS, strict=True):
            matrix = np.zeros((3, 3))
            for cell in results.confusion[split]:
                matrix[cell["truth"], cell["predicted"]] = cell["n_pairs"]
            share = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1.0)
            image = axes_.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
            axes_.set_xticks(range(3), CLASS_NAMES)
            axes_.set_yticks(range(3), CLASS_NAMES)
            axes_.set_xlabel("predicted class")
            axes_.set_ylabel("true class")
            axes_.set_title(f"{SPLIT_NAMES[split]}: {int(matrix.sum()):,} pairs")
            for i in range(3):
                for j in range(3):
                    axes_.text(
                        j,
                        i,
                        f"{format_number(share[i, j])}\n({int(matrix[i, j]):,})",
                        ha="center",
                        va="center",
                        color="white" if share[i, j] > 0.5 else "black",
                        fontsize=plotting.ANNOTATION_PT,
                    )
        figure.tight_layout(rect=(0.0, 0.0, 0.86, 1.0))
        if image is not None:
            bar_axes = figure.add_axes((0.87, 0.2, 0.02, 0.6))
            figure.colorbar(image, cax=bar_axes, label="share of the true class")
    return figure


def draw_ranking(
    results: LearningResults, split: str = "test", config: StatsConfig = StatsConfig()
) -> Figure:
    """Per ranking method, the mean over scenes of each metric with its 95 % interval over
    objects: one panel per metric, one horizontal bar per method (named on the left), each
    bar labelled with its mean."""
    summary = results.ranking[split]
    methods = list(summary)
    y = np.arange(len(methods))[::-1]  # the first method on top
    with plotting.style():
        figure, axes = plotting.new_figure(
            config.figure_size_px, config.figure_dpi, ncols=len(RANKING_METRICS), sharey=True
        )
        for axes_, metric in zip(axes[0], RANKING_METRICS, strict=True):
            means = np.array([summary[m][metric].mean for m in methods])
            low = np.array([summary[m][metric].low for m in methods])
            high = np.array([summary[m][metric].high for m in methods])
            axes_.barh(
                y,
                np.nan_to_num(means),
                xerr=np.nan_to_num(np.stack([means - low, high - means])),
                capsize=3,
                color=[METHOD_COLOURS.get(m, "C3") for m in methods],
            )
            for position, value, top in zip(y, means, high, strict=True):
                end = max(float(np.nan_to_num(top)), float(np.nan_to_num(value)), 0.0)
                axes_.annotate(
                    "n/a" if not np.isfinite(value) else format_number(value),
                    (end, position),
                    xytext=(3, 0),
                    textcoords="offset points",
                    ha="left",
                    va="center",
                    fontsize=plotting.ANNOTATION_PT,
                )
            axes_.set_title(METRIC_NAMES[metric].replace("10", str(results.k)))
            axes_.set_xlim(-1.0 if metric == "spearman" else 0.0, 1.45)
            axes_.set_xticks([-1.0, 0.0, 1.0] if metric == "spearman" else [0.0, 0.5, 1.0])
            axes_.axvline(0.0, color="0.3", linewidth=0.6)
            axes_.grid(axis="x", alpha=0.3)
        axes[0, 0].set_yticks(y, methods)
        n_scenes = max((summary[m]["n_scenes"] for m in methods), default=0)
        figure.supxlabel(
            f"mean over the {SPLIT_NAMES[split]} split's {counted(n_scenes, 'scene')} "
            "[95 % interval over objects]"
        )
        figure.tight_layout()
    return figure

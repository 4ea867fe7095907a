"""Evaluation summaries (docs/spec.md §8): bootstrap intervals over objects, a compact table,
figures.

The metrics themselves are committed SQL over ``predictions`` joined with ``pair_scores``
(``store/sql/queries/learning_*.sql``). This module turns the per-scene ranking rows into means
over scenes with a seeded bootstrap 95 % interval over **objects** (an object's scenes are not
independent: resampling scenes would understate the spread), and draws the figures. numpy and
matplotlib only (lazily); no torch.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

RANKING_METRICS = ("top1_good", "top_k_precision", "regret_at_1", "spearman")
METHOD_ORDER = ("model", "analytic-cloud", "random", "oracle")
METHOD_COLOURS = {"model": "C0", "analytic-cloud": "C2", "random": "C7", "oracle": "C1"}


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float

    def text(self, digits: int = 3) -> str:
        if not math.isfinite(self.mean):
            return "n/a"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def bootstrap_mean(
    values: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n_boot: int = 2000
) -> Interval:
    """Mean of per-scene ``values`` and its 95 % percentile interval, resampling ``groups``
    (objects) with replacement; NaN values are left out.

    values : (s,) float; groups : (s,) hashable — each scene's object
    """
    values = np.asarray(values, dtype=np.float64)
    groups = np.asarray(groups)
    ok = np.isfinite(values)
    values, groups = values[ok], groups[ok]
    if len(values) == 0:
        return Interval(float("nan"), float("nan"), float("nan"))
    _, group_index = np.unique(groups, return_inverse=True)
    sums = np.bincount(group_index, weights=values)  # (u,)
    counts = np.bincount(group_index).astype(np.float64)  # (u,)
    draws = rng.integers(0, len(sums), size=(n_boot, len(sums)))  # (n_boot, u)
    means = sums[draws].sum(axis=1) / counts[draws].sum(axis=1)  # (n_boot,)
    low, high = np.percentile(means, [2.5, 97.5])
    return Interval(float(values.mean()), float(low), float(high))


def ranking_summary(rows: list[dict], seed: int, n_boot: int = 2000) -> dict[str, dict]:
    """{method: {metric: Interval, "n_scenes": int}} from ``learning_ranking.sql`` rows."""
    summary: dict[str, dict] = {}
    methods = sorted({r["method"] for r in rows}, key=_method_rank)
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        groups = np.asarray([r["object_id"] for r in mine], dtype=object)
        entry: dict = {"n_scenes": len(mine)}
        for k, metric in enumerate(RANKING_METRICS):
            values = np.asarray(
                [np.nan if r[metric] is None else r[metric] for r in mine], dtype=np.float64
            )
            rng = np.random.default_rng(np.random.SeedSequence([seed, k]))  # same draws per method
            entry[metric] = bootstrap_mean(values, groups, rng, n_boot)
        summary[method] = entry
    return summary


def _method_rank(method: str) -> int:
    return METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER)


def format_ranking(summary: dict[str, dict], k: int) -> str:
    header = ["method", "scenes", "top-1 good", f"top-{k} precision", "regret@1", "Spearman ρ"]
    body = [
        [method, str(entry["n_scenes"])] + [entry[m].text() for m in RANKING_METRICS]
        for method, entry in summary.items()
    ]
    return _text_table(header, body)


def format_classification(rows: dict[str, dict]) -> str:
    """rows : {split: learning_classification row}."""
    header = ["split", "pairs", "accuracy", "balanced acc.", "majority acc.", "dangerous"]
    header += ["P bad/med/good", "R bad/med/good"]
    body = []
    for split, r in rows.items():
        body.append(
            [
                split,
                str(r["n_pairs"]),
                _f(r["accuracy"]),
                _f(r["balanced_accuracy"]),
                _f(r["majority_accuracy"]),
                _f(r["dangerous_rate"]),
                "/".join(_f(r[f"precision_{c}"], 2) for c in ("bad", "medium", "good")),
                "/".join(_f(r[f"recall_{c}"], 2) for c in ("bad", "medium", "good")),
            ]
        )
    return _text_table(header, body)


def _f(value, digits: int = 3) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _text_table(header: list[str], body: list[list[str]]) -> str:
    widths = [
        max(len(h), *(len(row[i]) for row in body)) if body else len(h)
        for i, h in enumerate(header)
    ]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in body]
    return "\n".join(lines)


# --- figures (matplotlib, Agg) ---------------------------------------------------------------


def _figure(ncols: int = 1, width: float = 6.4, height: float = 4.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(1, ncols, figsize=(width, height))


def _png(figure) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.tight_layout()
    figure.savefig(buffer, format="png", dpi=120)
    plt.close(figure)
    return buffer.getvalue()


def learning_curve_png(epoch_rows: list[dict]) -> bytes:
    """Loss and balanced accuracy per epoch, train and val (``train_epochs`` rows)."""
    figure, (left, right) = _figure(2, 9.0, 3.6)
    for split, style in (("train", "-o"), ("val", "--s")):
        mine = sorted((r for r in epoch_rows if r["split"] == split), key=lambda r: r["epoch"])
        epochs = [r["epoch"] for r in mine]
        left.plot(epochs, [r["loss"] for r in mine], style, label=split, markersize=3)
        right.plot(epochs, [r["balanced_accuracy"] for r in mine], style, label=split, markersize=3)
    right.axhline(1 / 3, color="grey", linewidth=0.8, linestyle=":", label="majority class")
    left.set(xlabel="epoch", ylabel="class-weighted NLL", title="loss")
    right.set(xlabel="epoch", ylabel="balanced accuracy", title="balanced accuracy", ylim=(0, 1))
    left.legend()
    right.legend()
    return _png(figure)


def confusion_png(cells: list[dict], title: str) -> bytes:
    """A 3×3 confusion matrix (``learning_confusion.sql`` rows), rows = truth, row-normalised."""
    matrix = np.zeros((3, 3))
    for cell in cells:
        matrix[cell["truth"], cell["predicted"]] = cell["n_pairs"]
    share = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    figure, axis = _figure(1, 4.4, 3.8)
    axis.imshow(share, cmap="Blues", vmin=0, vmax=1)
    names = ["bad", "medium", "good"]
    axis.set_xticks(range(3), names)
    axis.set_yticks(range(3), names)
    axis.set(xlabel="predicted", ylabel="truth", title=title)
    for i in range(3):
        for j in range(3):
            colour = "white" if share[i, j] > 0.5 else "black"
            axis.text(
                j,
                i,
                f"{share[i, j]:.2f}\n({int(matrix[i, j])})",
                ha="center",
                va="center",
                color=colour,
                fontsize=8,
            )
    return _png(figure)


def ranking_png(summary: dict[str, dict], k: int) -> bytes:
    """Per-method means with 95 % intervals over objects: top-1 good, top-k precision, ρ."""
    metrics = (
        ("top1_good", "top-1 good"),
        ("top_k_precision", f"top-{k} precision"),
        ("spearman", "Spearman ρ"),
    )
    figure, axes = _figure(len(metrics), 10.0, 3.4)
    methods = list(summary)
    for axis, (metric, label) in zip(axes, metrics, strict=True):
        means = [summary[m][metric].mean for m in methods]
        errors = np.array(
            [
                [summary[m][metric].mean - summary[m][metric].low for m in methods],
                [summary[m][metric].high - summary[m][metric].mean for m in methods],
            ]
        )
        axis.bar(
            range(len(methods)),
            means,
            yerr=np.nan_to_num(errors),
            capsize=3,
            color=[METHOD_COLOURS.get(m, "C3") for m in methods],
        )
        axis.set_xticks(range(len(methods)), methods, rotation=20)
        axis.set(title=label, ylim=(-0.1 if metric == "spearman" else 0, 1.05))
    return _png(figure)

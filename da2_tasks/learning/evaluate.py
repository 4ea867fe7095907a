"""Evaluation summaries (docs/spec.md §8): bootstrap intervals over objects, compact tables.

The metrics themselves are committed SQL over ``predictions`` joined with ``pair_scores``
(``store/sql/queries/learning_*.sql``). This module turns the per-scene ranking rows into means
over scenes with a seeded bootstrap 95 % interval over **objects** (an object's scenes are not
independent: resampling scenes would understate the spread), and lays them out as text tables.
The figures are the report's (``da2_tasks.reports.learned_model``). numpy only; no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RANKING_METRICS = ("top1_good", "top_k_precision", "regret_at_1", "spearman", "average_precision")
# learning_cloud_ranking's per-scene metrics: selection's candidates judged by success
CLOUD_RANKING_METRICS = ("top1_success", "top_k_precision", "average_precision")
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


def ranking_summary(
    rows: list[dict], seed: int, n_boot: int = 2000, metrics: tuple[str, ...] = RANKING_METRICS
) -> dict[str, dict]:
    """{method: {metric: Interval, "n_scenes": int}} from ``learning_ranking.sql`` rows (or
    ``learning_cloud_ranking.sql``'s, with ``CLOUD_RANKING_METRICS``)."""
    summary: dict[str, dict] = {}
    methods = sorted({r["method"] for r in rows}, key=_method_rank)
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        groups = np.asarray([r["object_id"] for r in mine], dtype=object)
        entry: dict = {"n_scenes": len(mine)}
        for k, metric in enumerate(metrics):
            values = np.asarray(
                [np.nan if r[metric] is None else r[metric] for r in mine], dtype=np.float64
            )
            rng = np.random.default_rng(np.random.SeedSequence([seed, k]))  # same draws per method
            entry[metric] = bootstrap_mean(values, groups, rng, n_boot)
        summary[method] = entry
    return summary


def _method_rank(method: str) -> int:
    return METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER)


def format_ranking(summary: dict[str, dict], k: int, cloud: bool = False) -> str:
    """The table of a ``ranking_summary``: of scene pairs by P(good), or (``cloud``) of
    selection's candidates by success."""
    if cloud:
        names = ["top-1 success", f"top-{k} precision", "AP of success"]
    else:
        names = ["top-1 good", f"top-{k} precision", "regret@1", "Spearman ρ", "AP of good"]
    metrics = CLOUD_RANKING_METRICS if cloud else RANKING_METRICS
    body = [
        [method, str(entry["n_scenes"])] + [entry[m].text() for m in metrics]
        for method, entry in summary.items()
    ]
    return _text_table(["method", "scenes", *names], body)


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

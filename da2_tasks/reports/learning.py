"""What ``da2 evaluate`` prints and draws of a trained model (docs/spec.md §8): every metric
from the committed SQL, with bootstrap intervals over objects, as text, and the report's three
learning figures as PNGs in ``<warehouse>/reports/``.

The numbers and the figures are the report's own (``reports.learned_model``: ``model_results``,
``draw_learning_curve``, ``draw_confusion``, ``draw_ranking``), so ``da2 evaluate`` and
``da2 report`` show the same numbers in the same figures; the text tables are
``da2_tasks.learning.evaluate``'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from da2_tasks import plotting
from da2_tasks.learning import evaluate
from da2_tasks.learning.samples import EVAL_SPLITS
from da2_tasks.reports.learned_model import (
    BOOTSTRAP_SEED,
    RANKING_K,
    LearningResults,
    draw_confusion,
    draw_learning_curve,
    draw_ranking,
    model_results,
    model_row,
)
from da2_tasks.reports.report import REPORT_FIGURES
from da2_tasks.store.files import write_public
from da2_tasks.store.queries import rows
from da2_tasks.store.warehouse import Warehouse

REPORTS_DIR = "reports"


def evaluation_report(
    warehouse: str | Path, model_id: str, k: int = RANKING_K, seed: int = BOOTSTRAP_SEED
) -> dict[str, Any]:
    """Every docs/spec.md §8 metric of the predictions filed under ``model_id``, with intervals
    over objects.

    Returns {"classification": {split: row}, "confusion": {split: cells},
    "ranking": {split: {method: {metric: Interval}}}, "cloud_ranking": the same of selection's
    candidates (``learning_cloud_ranking``; empty without cloud_predictions), "text": a
    printable summary,
    "results": the ``LearningResults`` (what ``learning_figures`` draws)}.
    """
    with Warehouse(Path(warehouse)).connect() as con:
        results = model_results(con, model_row(con, model_id), k, seed)
        cloud = {
            split: evaluate.ranking_summary(
                rows(con, "learning_cloud_ranking", model_id=model_id, split=split, k=k),
                seed,
                metrics=evaluate.CLOUD_RANKING_METRICS,
            )
            for split in EVAL_SPLITS
        }
    text = [f"model {model_id}: classification (val and test objects)"]
    text.append(evaluate.format_classification(results.classification))
    for split, ranking in results.ranking.items():
        if ranking:
            text.append(
                f"\nranking on {split} scenes by P(good), mean over scenes [95 % bootstrap "
                f"interval over objects]; references on the same pairs"
            )
            text.append(evaluate.format_ranking(ranking, k))
    for split, ranking in cloud.items():
        if ranking:
            text.append(
                f"\nselection's own candidates of {split} scenes whose success is known "
                "(cloud_pairs), ranked by the model's score (P(success), else P(good)), by "
                "analytic-from-cloud and at random; judged by success (collision-free, force "
                "closure, lifted)"
            )
            text.append(evaluate.format_ranking(ranking, k, cloud=True))
    return {
        "classification": results.classification,
        "confusion": results.confusion,
        "ranking": results.ranking,
        "cloud_ranking": cloud,
        "text": "\n".join(text),
        "results": results,
    }


def learning_figures(
    warehouse: str | Path, model_id: str, report: dict[str, Any] | None = None
) -> list[Path]:
    """The report's learning curve (a trained model's), confusion matrices and test ranking
    vs the references as PNGs in ``<warehouse>/reports/`` (the report's file names); returns
    their paths."""
    report = report or evaluation_report(warehouse, model_id)
    results: LearningResults = report["results"]
    figures = {}
    if results.epochs and "best_epoch" in results.model:
        figures["learning_curve"] = draw_learning_curve(results)
    figures["learning_confusion"] = draw_confusion(results)
    if results.ranking["test"]:
        figures["learning_ranking"] = draw_ranking(results, "test")
    folder = Path(warehouse) / REPORTS_DIR
    return [
        write_public(plotting.png_bytes(figure), folder / REPORT_FIGURES[key][0])
        for key, figure in figures.items()
    ]

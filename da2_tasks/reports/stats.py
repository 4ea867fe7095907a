"""The statistics API in one import (kept for callers of the former single module).

The topics live in their own modules:

- ``reports.collect`` — every number, each from a committed query (``collect``, ``Statistics``,
  the γ-sweep folders);
- ``reports.figures`` — the figures (matplotlib, fixed pixel size);
- ``reports.document`` — the Markdown/HTML document model;
- ``reports.report`` — the one-page report (``write_report``);
- ``reports.card`` — the dataset card, the manifest and licences (``write_card``).

``StatsConfig`` is in ``da2_tasks.config``; the query API (``connect``, ``rows``) in
``da2_tasks.store.queries``.
"""

from __future__ import annotations

from da2_tasks.config import StatsConfig
from da2_tasks.reports.card import (
    build_card,
    build_manifest,
    licence_of,
    sha256_file,
    shard_entries,
    write_card,
)
from da2_tasks.reports.collect import (
    SWEEP_DIR,
    Statistics,
    SweepCurve,
    collect,
    paper_thresholds,
    q_for_curves,
    sweep_curves,
    sweep_warehouse,
    sweep_warehouses,
)
from da2_tasks.reports.document import Document
from da2_tasks.reports.figures import (
    figure_class_balance,
    figure_measures,
    figure_pairs_by_q_for,
    figure_pairs_by_score,
    figure_per_category,
)
from da2_tasks.reports.report import REPORT_DIR, ReportFiles, table1_row, write_report
from da2_tasks.store.queries import connect, rows

__all__ = [
    "REPORT_DIR",
    "SWEEP_DIR",
    "Document",
    "ReportFiles",
    "Statistics",
    "StatsConfig",
    "SweepCurve",
    "build_card",
    "build_manifest",
    "collect",
    "connect",
    "figure_class_balance",
    "figure_measures",
    "figure_pairs_by_q_for",
    "figure_pairs_by_score",
    "figure_per_category",
    "licence_of",
    "paper_thresholds",
    "q_for_curves",
    "rows",
    "sha256_file",
    "shard_entries",
    "sweep_curves",
    "sweep_warehouse",
    "sweep_warehouses",
    "table1_row",
    "write_card",
    "write_report",
]

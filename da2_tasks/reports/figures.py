"""The report's figures (matplotlib, Agg backend: no display), each at a fixed pixel size.

``StatsConfig.figure_size_px`` is a contract the tests check. Each figure function takes the
collected rows (``reports.collect``) and a path, and returns the path it wrote.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from da2_tasks.config import StatsConfig
from da2_tasks.reports.collect import SweepCurve

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _figure(config: StatsConfig, ncols: int = 1, nrows: int = 1) -> tuple[Figure, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = config.figure_size_px
    figure, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(width / config.figure_dpi, height / config.figure_dpi),
        dpi=config.figure_dpi,
        squeeze=False,
    )
    return figure, axes


def _save(figure: Figure, path: Path, config: StatsConfig) -> Path:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=config.figure_dpi)  # no tight bbox: the pixel size is the config's
    plt.close(figure)
    return path


def gamma_label(cone_tan: float) -> str:
    return "γ unknown (imported)" if np.isnan(cone_tan) else f"γ = {cone_tan:g}"


def figure_pairs_by_q_for(
    curves: list[SweepCurve],
    path: Path,
    config: StatsConfig = StatsConfig(),
    from_sweep: bool = False,
) -> Path:
    """Fig. 3a: number of pairs against Q_for, one curve per γ."""
    figure, axes = _figure(config)
    ax = axes[0, 0]
    for curve in curves:
        centres = (curve.q_for_lo + curve.q_for_hi) / 2.0
        ax.plot(
            centres,
            curve.n_pairs,
            marker="o",
            markersize=3,
            label=f"{gamma_label(curve.cone_tan)} ({curve.summary['n_objects']} objects)",
        )
    ax.set_xlabel("grasp stability $Q_{for} = 1 - \\omega$")
    ax.set_ylabel("number of grasp pairs (symmetric log scale)")
    ax.set_yscale(
        "symlog", linthresh=1.0
    )  # most pairs have Q_for near 1; the tail is what γ changes
    ax.set_xlim(0.0, 1.0)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend()
    where = (
        "γ-sweep warehouses"
        if from_sweep
        else "this warehouse (run `da2 stats gamma-sweep` to compare γ)"
    )
    ax.set_title(f"Fig. 3a — pairs vs. grasp stability under different γ ({where})", fontsize=9)
    figure.tight_layout()
    return _save(figure, path, config)


def _thresholds(class_balance: list[dict]) -> list[tuple[str, bool, float, float]]:
    seen = {}
    for row in class_balance:
        seen[row["preset"]] = (
            row["preset"],
            bool(row["active"]),
            row["threshold_medium"],
            row["threshold_good"],
        )
    return list(seen.values())


def figure_pairs_by_score(
    histogram: list[dict],
    class_balance: list[dict],
    path: Path,
    config: StatsConfig = StatsConfig(),
) -> Path:
    """Fig. 3b: number of pairs against the combined score, class thresholds of both presets."""
    figure, axes = _figure(config)
    ax = axes[0, 0]
    lo = np.array([r["score_lo"] for r in histogram])
    hi = np.array([r["score_hi"] for r in histogram])
    counts = np.array([r["n_pairs"] for r in histogram])
    ax.bar(lo, counts, width=hi - lo, align="edge", color="0.55", edgecolor="0.3", linewidth=0.4)
    colours = {"balanced": "tab:blue", "paper": "tab:red"}
    for preset, active, medium, good in _thresholds(class_balance):
        if medium is None or good is None:
            continue
        style = "-" if active else "--"
        name = f"{preset}{' (active)' if active else ''}: {medium:.3f}, {good:.3f}"
        ax.axvline(medium, color=colours.get(preset, "k"), linestyle=style, label=name)
        ax.axvline(good, color=colours.get(preset, "k"), linestyle=style)
    ax.set_xlabel("combined score $Q = \\alpha Q_{for} + \\beta Q_{dex} + \\gamma Q_{tor}$")
    ax.set_ylabel("number of grasp pairs")
    ax.set_xlim(0.0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(title="class thresholds (medium, good)", fontsize=8)
    ax.set_title("Fig. 3b — pairs vs. combined score", fontsize=9)
    figure.tight_layout()
    return _save(figure, path, config)


MEASURE_TITLES = {
    "omega": "ω = ‖Gc‖₂ (lower is better)",
    "msv": "σ_m = σ_min(G) [m]",
    "log10_lambda_min": "log10 λ_min(GGᵀ) [log10 m²]",
    "cos_theta_g": "cos θ_G",
}


def figure_measures(
    histograms: list[dict],
    path: Path,
    config: StatsConfig = StatsConfig(),
    lambda_eps_m2: float | None = None,
) -> Path:
    """The distributions of ω, σ_m, λ_min (log10, with the ε guard) and cos θ_G, 2 × 2."""
    figure, axes = _figure(config, ncols=2, nrows=2)
    for ax, measure in zip(axes.ravel(), MEASURE_TITLES, strict=False):
        part = [r for r in histograms if r["measure"] == measure]
        if part:
            lo = np.array([r["bin_lo"] for r in part])
            hi = np.array([r["bin_hi"] for r in part])
            width = np.where(hi > lo, hi - lo, 1e-3)
            ax.bar(
                lo,
                [r["n_pairs"] for r in part],
                width=width,
                align="edge",
                color="tab:blue",
                alpha=0.75,
            )
        if measure == "log10_lambda_min" and lambda_eps_m2:
            ax.axvline(
                np.log10(lambda_eps_m2),
                color="tab:red",
                linestyle="--",
                label=f"ε = {lambda_eps_m2:g} m²",
            )
            ax.legend(fontsize=7)
        ax.set_title(MEASURE_TITLES[measure], fontsize=9)
        ax.set_ylabel("pairs", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    figure.tight_layout()
    return _save(figure, path, config)


def figure_class_balance(
    class_balance: list[dict], path: Path, config: StatsConfig = StatsConfig()
) -> Path:
    """Pairs per class (bad / medium / good) under both threshold presets."""
    figure, axes = _figure(config)
    ax = axes[0, 0]
    presets = list(dict.fromkeys(r["preset"] for r in class_balance))
    names = ["bad", "medium", "good"]
    width = 0.8 / max(len(presets), 1)
    for i, preset in enumerate(presets):
        part = {r["label"]: r for r in class_balance if r["preset"] == preset}
        counts = [part[label]["n_pairs"] if label in part else 0 for label in range(3)]
        active = any(r["active"] for r in part.values())
        bars = ax.bar(
            np.arange(3) + i * width,
            counts,
            width=width,
            label=f"{preset}{' (active)' if active else ''}",
        )
        for bar, label in zip(bars, range(3), strict=False):
            fraction = part[label]["fraction"] if label in part else None
            if fraction is not None:
                ax.annotate(
                    f"{100 * fraction:.0f} %",
                    (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                    ha="center",
                    va="bottom",
                    fontsize=7,
                )
    ax.set_xticks(np.arange(3) + width * (len(presets) - 1) / 2, names)
    ax.set_ylabel("number of grasp pairs")
    ax.legend(title="threshold preset")
    ax.set_title("Class balance under both threshold presets", fontsize=9)
    figure.tight_layout()
    return _save(figure, path, config)


def figure_per_category(
    per_category: list[dict], path: Path, config: StatsConfig = StatsConfig()
) -> Path:
    """Kept pairs per category, split by class (stacked bars)."""
    figure, axes = _figure(config)
    ax = axes[0, 0]
    categories = [r["category"] for r in per_category]
    bottom = np.zeros(len(categories))
    for key, colour in (("n_bad", "tab:red"), ("n_medium", "tab:orange"), ("n_good", "tab:green")):
        values = np.array([r[key] for r in per_category], dtype=float)
        ax.bar(categories, values, bottom=bottom, color=colour, label=key[2:])
        bottom += values
    ax.set_ylabel("number of grasp pairs")
    ax.tick_params(axis="x", labelrotation=45, labelsize=7)
    ax.legend()
    ax.set_title("Pairs per category (pair_scores.label)", fontsize=9)
    figure.tight_layout()
    return _save(figure, path, config)

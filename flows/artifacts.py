"""A Prefect artifact per dataset run: the run's counts and top-level figures in the UI.

The flow-run page then shows what a run produced, not only the states of its tasks. Called at
the end of the ``dataset`` flow with its summary (``RunSummary.as_dict()``).
"""

from __future__ import annotations

from typing import Any

ARTIFACT_KEY = "da2-run-summary"  # Prefect artifact keys: lowercase letters, digits, dashes

# (summary field, what it counts), in the order the artifact shows them: every count of the
# line ``da2 dataset`` ends with (``RunSummary.line``), and the splits' progress line
FIGURES: tuple[tuple[str, str], ...] = (
    ("n_found", "source meshes found"),
    ("n_objects", "objects of the run"),
    ("n_ok", "objects ingested"),
    ("n_rejected", "objects rejected"),
    ("n_duplicates", "duplicate source files"),
    ("n_grasps", "single grasps"),
    ("n_pairs", "grasp pairs"),
    ("n_payload_ok", "pairs holding the payload"),
    ("n_scenes", "scenes rendered"),
    ("n_scenes_skipped", "scenes skipped"),
    ("n_visible", "scene pairs visible"),
    ("n_usable", "scene pairs usable"),
    ("n_reachable", "scene pairs reachable"),
    ("n_train", "training objects"),
    ("n_val", "validation objects"),
    ("n_test", "test objects"),
    ("n_tasks", "task runs"),
    ("n_executed", "tasks executed"),
    ("n_repaired", "tasks repaired"),
    ("n_cached", "tasks cached"),
    ("n_failed", "tasks failed"),
)
MAX_LISTED = 20  # failures / rejections listed in the artifact at most (the log has them all)


def run_markdown(summary: dict[str, Any]) -> str:
    """The artifact's markdown: the preset, limit and wall time, a table of the figures, then
    failures and rejections."""
    limit = summary.get("limit")
    lines = [
        f"# DA² dataset run `{summary.get('run_id', '?')}`",
        "",
        f"Preset `{summary.get('preset') or '?'}`"
        + (f", limit {limit}" if limit is not None else "")
        + f"; {summary.get('wall_s', 0.0):.1f} s wall time.",
        "",
        "| figure | value |",
        "|---|---:|",
    ]
    lines += [f"| {label} | {summary.get(key, 0):,} |" for key, label in FIGURES]
    for title, key in (("Failures", "failures"), ("Rejected", "rejected")):
        items = list(summary.get(key) or [])
        if not items:
            continue
        lines += ["", f"## {title} ({len(items)})", ""]
        lines += [f"- {_escape(item)}" for item in items[:MAX_LISTED]]
        if len(items) > MAX_LISTED:
            lines.append(f"- … {len(items) - MAX_LISTED} more (see the run's log)")
    return "\n".join(lines) + "\n"


def _escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def publish_run_artifact(summary: dict[str, Any]):
    """Create the run's markdown artifact (key ``da2-run-summary``); returns its id.

    Must run inside the flow run (the artifact is attached to the current flow run).
    """
    from prefect.artifacts import create_markdown_artifact

    return create_markdown_artifact(
        markdown=run_markdown(summary),
        key=ARTIFACT_KEY,
        description=f"DA² dataset run ({summary.get('preset') or '?'}): "
        f"{summary.get('n_pairs', 0):,} pairs, {summary.get('n_reachable', 0):,} reachable "
        f"scene pairs, {summary.get('n_failed', 0)} failed",
    )

"""The learn warehouse's figures for bench/RESULTS.md (issue 20; docs/learning.md, "The learn
preset" and "cloud_pairs"), read from the committed SQL only.

Run (``make learn-results`` runs it after the dataset, cloud_pairs, training, evaluation and the
closed loop)::

    .venv/bin/python bench/learn_results.py --warehouse warehouse-learn [--out FILE]

Three tables, each one committed query over the warehouse's views (``da2 sql --query NAME``
prints the same rows): the objects per split (``split_counts``), selection's own candidates
labelled on the mesh and lifted (``cloud_pairs_summary``), and closed-loop success per method on
the test scenes with its 95 % bootstrap interval over objects (``closed_loop_success``, 2,000
draws, seed 0, as ``da2 closed-loop`` prints it). Writes Markdown (stdout, or ``--out``), headed
by the machine, the date and the commit, as ``bench/run_all.py`` heads RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

from run_all import commit, machine

from da2_tasks.reports.document import Share, Table, format_cell
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.queries import connect, rows
from da2_tasks.store.warehouse import Warehouse
from flows.select import test_scenes

N_BOOT, SEED = 2000, 0  # as `da2 closed-loop` reports them

CLOUD_PAIRS = {  # column: (header, a share?)
    "split": ("split", False),
    "scenes": ("scenes", False),
    "scenes_with_candidates": ("with candidates", False),
    "objects": ("objects", False),
    "candidates": ("candidates", False),
    "candidates_median": ("median per scene", False),
    "true_share": ("true pairs", True),
    "good_share": ("good true pairs", True),
    "lifts": ("lifts", False),
    "lifted_share_random": ("lifted (random)", True),
    "lifted_share_payload": ("lifted (payload)", True),
    "success_known_share": ("success known", True),
}
CLOSED_LOOP = {
    "method": ("method", False),
    "model_id": ("model", False),
    "scenes": ("scenes", False),
    "objects": ("objects", False),
    "collision_free": ("collision-free", True),
    "force_closure": ("force closure", True),
    "n_collision": ("collision", False),
    "n_no_closure": ("no closure", False),
    "n_slip": ("slip", False),
    "n_no_pick": ("no pick", False),
}


def table(found: list[dict], columns: dict[str, tuple[str, bool]]) -> str:
    body = [
        [format_cell(Share(row[c]) if share else row[c]) for c, (_, share) in columns.items()]
        for row in found
    ]
    return Table([header for header, _ in columns.values()], body).markdown(Path("."))


def success_column(found: list[dict]) -> list[dict]:
    """closed_loop_success's rows with the success and its interval as one cell."""
    out = []
    for row in found:
        cell = format_cell(Share(row["success"]))
        if row["success_low"] is not None:
            low, high = (
                format_cell(Share(row["success_low"])),
                format_cell(Share(row["success_high"])),
            )
            cell += f" [{low}, {high}]"
        out.append({**row, "success_cell": f"**{cell}**"})
    return out


def learn_results(root: Path) -> str:
    con = connect(root)
    splits = rows(con, "split_counts")
    cloud = rows(con, "cloud_pairs_summary")
    scene_ids, note = test_scenes(Warehouse(root), "test")
    closed = success_column(
        rows(con, "closed_loop_success", scene_ids=scene_ids, n_boot=N_BOOT, seed=SEED)
    )
    lines = [
        f"## Learning and closed loop (learn preset) — {dt.date.today().isoformat()}",
        "",
        f"Machine: {machine()}. Commit {commit()}. Warehouse: `{root}`.",
        "",
        "Objects per split: "
        + ", ".join(f"{r['split']} {r['n_objects']}" for r in splits)
        + " (`split_counts`).",
        "",
        "Selection's own candidates on each scene's fused two-camera cloud, labelled exactly on "
        "the mesh; a seeded sample of the true pairs lifted (`cloud_pairs_summary`; random: a "
        "uniform draw, payload: lowest certified peak force):",
        "",
        table(cloud, CLOUD_PAIRS),
        "",
        f"Closed loop on the {len(scene_ids)} scenes of {note}: success = collision-free ∧ force "
        f"closure ∧ lifted, [95 % bootstrap interval over objects, {N_BOOT} draws]; failures "
        "counted by their first cause (`closed_loop_success`):",
        "",
    ]
    if closed:
        header = {"method": CLOSED_LOOP["method"], "model_id": CLOSED_LOOP["model_id"]}
        columns = {**header, "success_cell": ("success", False)}
        columns |= {k: v for k, v in CLOSED_LOOP.items() if k not in header}
        lines.append(table(closed, columns))
    else:
        lines.append("(no selection_checks rows: run `da2 closed-loop` first)")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("--warehouse", type=Path, default=Path("warehouse-learn"))
    parser.add_argument("--out", type=Path, default=None, help="Markdown file (default: stdout)")
    args = parser.parse_args(argv)
    if not (args.warehouse / "tables").is_dir():
        print(f"learn_results: {args.warehouse} is not a warehouse (run make learn-dataset)")
        return 2
    text = learn_results(args.warehouse)
    if args.out is None:
        sys.stdout.write(text)
    else:
        atomic_write_bytes(text.encode(), args.out)
        print(f"learn_results: -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

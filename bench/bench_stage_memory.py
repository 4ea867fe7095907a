"""Peak memory of a per-scene stage with the bounded task pool, against every scene in flight
(what Prefect's own thread pool did: it is unbounded) — bench/RESULTS.md, "Budgets and memory
of the learn preset".

Run (by hand, not by ``make bench``; ~5 min and up to ~6 GB on 2 cores)::

    .venv/bin/python bench/bench_stage_memory.py [--scenes 24] [--scratch DIR]

Builds the learn preset's dataset once into a scratch folder (``da2 dataset --preset learn``),
copies it, and runs ``da2 cloud-pairs --preset learn --split train --max-scenes N`` on each copy:
once with ``--workers`` = ``config.DEFAULT_WORKERS`` (the default) and once with ``--workers N``
(every scene's task in flight at once). Each command runs alone in a child process; its peak
resident memory is the child's own (``os.wait4``'s ``ru_maxrss``: the command's process, whose
threads run the tasks; the temporary Prefect server it starts is another process and not
counted). Both runs must write the same ``cloud_pairs`` rows. Prints Markdown.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import duckdb

from da2_tasks.config import DEFAULT_WORKERS

DA2 = str(Path(sys.executable).with_name("da2"))


def run(args: list[str]) -> tuple[float, float]:
    """Run ``da2 args`` in a child process: (wall s, peak RSS GB); a failure stops the bench."""
    started = time.perf_counter()
    child = subprocess.Popen([DA2, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    stderr = child.stderr.read().decode() if child.stderr else ""
    if child.returncode != 0:
        raise SystemExit(f"da2 {' '.join(args)}: exit {child.returncode}: {stderr.strip()}")
    return time.perf_counter() - started, usage.ru_maxrss / 2**20  # KiB → GiB


VOLATILE = {"run_id", "started_at", "finished_at", "created_at", "written_at", "wall_s", "seconds"}


def rows(warehouse: Path) -> list[tuple]:
    """The cloud_pairs rows, sorted, without the columns that name a run or its time."""
    con = duckdb.connect()
    glob = str(warehouse / "tables" / "cloud_pairs" / "**" / "*.parquet").replace("'", "''")
    con.execute(f"create view t as select * from read_parquet('{glob}', union_by_name = true)")
    keep = [c for (c, *_) in con.execute("describe t").fetchall() if c not in VOLATILE]
    table = con.execute("select " + ", ".join(f'"{c}"' for c in keep) + " from t").fetchall()
    return sorted(table, key=repr)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=24, help="training scenes labelled")
    parser.add_argument("--scratch", type=Path, default=None, help="default: a temporary folder")
    args = parser.parse_args()
    scratch = Path(args.scratch or tempfile.mkdtemp(prefix="bench-memory-"))
    base = scratch / "learn"
    if not (base / "da2.duckdb").exists():
        build_s, build_gb = run(["dataset", "--preset", "learn", "--warehouse", str(base)])
        print(f"(built the learn dataset in {build_s:.0f} s, {build_gb:.1f} GB peak)")
    results = {}
    for workers in (DEFAULT_WORKERS, args.scenes):
        copy = scratch / f"workers-{workers}"
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(base, copy, symlinks=True)
        wall, peak = run(
            [
                "cloud-pairs",
                "--preset",
                "learn",
                "--split",
                "train",
                "--max-scenes",
                str(args.scenes),
                "--workers",
                str(workers),
                "--warehouse",
                str(copy),
            ]
        )
        results[workers] = (wall, peak, rows(copy))
    same = results[DEFAULT_WORKERS][2] == results[args.scenes][2]
    print(f"## Peak memory of `da2 cloud-pairs` by tasks in flight — {dt.date.today()}\n")
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores. "
        f"{args.scenes} training scenes of the learn preset (`bench/bench_stage_memory.py`); "
        f"the same cloud_pairs rows both ways: {'yes' if same else 'NO'}.\n"
    )
    print("| --workers | wall [s] | s a scene | peak RSS [GB] | rows |")
    print("|---|---|---|---|---|")
    for workers, (wall, peak, table) in results.items():
        label = f"{workers} (the default)" if workers == DEFAULT_WORKERS else f"{workers} (all)"
        print(f"| {label} | {wall:.0f} | {wall / args.scenes:.1f} | {peak:.2f} | {len(table)} |")
    if args.scratch is None:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Run the benchmarks named in TARGETS and write their figures to bench/RESULTS.md.

The long ones (``bench_scale.py``: synthetic warehouses of 1 k–10 k objects;
``bench_flow_scale.py``: 500 objects through the real flow) are run by hand; their latest
figures are kept in ``bench/results/*.md`` and copied into RESULTS.md by every run.

Each benchmark prints a Markdown table comparing the pipeline against a simple baseline
measured in the same run. This script adds the machine and the date, so RESULTS.md always
says where and when its numbers were taken. Run: ``make bench``.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
TARGETS = {
    "bench_sampling": (
        "≥ 1,000 collision-free single grasps/s in one process on a ~1,000-face object of 0.6–1.0 m"
    ),
    "bench_measures": (
        "≥ 1,000,000 candidate pairs/s for ω; ≥ 200,000 pairs/s for the eigen-measures"
    ),
    "bench_object": "one object end to end (1,000 singles → ≤ 2,001 labelled pairs) in ≤ 5 s",
    "bench_scenes": "≤ 0.25 s per scene (2 views at 1280×720, clouds, crops for all pairs)",
    "bench_payload": "≥ 3,000 pairs/s/process exact; ≥ 20,000 pairs/s with the screen (payload_ok)",
    "bench_loader": "≥ 5,000 pair samples/s at 128 points per gripper (2 cores)",
    "bench_select": "selection on a 300k-point cloud in < 2 s on 2 cores, stage by stage",
    "bench_reach": (
        "≥ 20,000 arm–arm configuration checks/s; one scene (≤ 1,000 grasps, 2,001 pairs) in ≤ 2 s"
    ),
    "bench_grippers": (
        "every library gripper samples ≥ 1,000 grasps/s (bench_sampling's target), the 2F-85 as "
        "the same run's baseline; pairs kept and good pairs beside it"
    ),
}


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    memory = ""
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():
        kib = int(meminfo.read_text().split()[1])
        memory = f", {kib / 2**20:.0f} GiB"
    return f"{cpu}, {cores} cores{memory}, Python {platform.python_version()}, {platform.system()}"


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=BENCH_DIR,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> int:
    sections = []
    failed = []
    for script in (BENCH_DIR / f"{name}.py" for name in TARGETS):
        print(f"running {script.name} …", flush=True)
        result = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, cwd=BENCH_DIR.parent
        )
        if result.returncode != 0:
            failed.append(script.name)
            body = f"FAILED (exit {result.returncode}):\n\n```\n{result.stderr[-2000:]}\n```"
        else:
            body = result.stdout.strip()
        target = TARGETS.get(script.stem, "")
        sections.append(
            f"## {script.stem}\n\n" + (f"Target: {target}.\n\n" if target else "") + body
        )
        print(body)
    header = (
        "# Benchmark results\n\n"
        f"Machine: {machine()}. Date: {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC. "
        f"Commit: {commit()}.\n\n"
        "Each table compares against a simple baseline measured in the same run "
        "(`make bench` regenerates this file).\n"
    )
    # Long benchmarks (bench_scale, bench_flow_scale, training) are not run by `make bench`: their
    # latest figures, each with its own machine and date, live in bench/results/*.md.
    for recorded in sorted((BENCH_DIR / "results").glob("*.md")):
        sections.append(recorded.read_text().strip())
    (BENCH_DIR / "RESULTS.md").write_text(header + "\n" + "\n\n".join(sections) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

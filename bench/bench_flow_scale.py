"""The dataset flow at scale: Prefect's cost per object, the flow's memory, the server's database.

Runs ≥ 500 procedural objects (the embedded set with ``builtin_per_category`` raised) at a small
preset (50 grasps, 100 pairs, no scenes) through the real flow (``flows.pipeline.run_dataset``,
its own temporary Prefect server in a fresh PREFECT_HOME), sampling the flow process's RSS
every 0.25 s. The baseline, in the same run: the same tasks' functions (``task.fn``) called
directly on a sample of the objects, two at a time (as the flow's two workers), without
Prefect. Prefect's overhead per object = flow wall time per object − baseline wall per object.

Then a projection for DA² scale (6,327 objects × 2 scenes at the default preset) from the
per-object costs of bench/RESULTS.md (bench_object: ~1.6 s per object for 1,000 grasps and
2,001 pairs; bench_scenes: ~0.17 s per scene) plus the measured overhead per task.

Usage: python bench/bench_flow_scale.py [--per-category 36] [--work /tmp/da2-bench-flow]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DA2_OBJECTS = 6327  # the authors' object count (paper §IV)
DA2_SCENES_PER_OBJECT = 2
OBJECT_S = 1.6  # bench/RESULTS.md bench_object: 1,000 grasps → 2,001 labelled pairs, 2 cores
SCENE_S = 0.17  # bench/RESULTS.md bench_scenes: mean s/scene, renderer reused
TASKS_PER_OBJECT_DEFAULT = 3 + DA2_SCENES_PER_OBJECT  # ingest, sample, label, render × 2
TARGET_H = 3.0


class RssSampler(threading.Thread):
    """RSS of this process (and, separately, its children: the temporary server)."""

    def __init__(self, period_s: float = 0.25):
        super().__init__(daemon=True)
        import psutil

        self.process = psutil.Process()
        self.period_s = period_s
        self.samples: list[tuple[float, int, int]] = []  # (t, own rss, children rss) bytes
        self.stop_event = threading.Event()

    def run(self) -> None:
        import psutil

        start = time.perf_counter()
        while not self.stop_event.is_set():
            children = 0
            for child in self.process.children(recursive=True):
                with contextlib.suppress(psutil.Error):
                    children += child.memory_info().rss
            rss = self.process.memory_info().rss
            self.samples.append((time.perf_counter() - start, rss, children))
            self.stop_event.wait(self.period_s)


def small_config(per_category: int, grasps: int, pairs: int, scenes: int):
    from da2_tasks.config import load_config_dict

    return load_config_dict(
        {
            "builtin_per_category": per_category,
            "sampling": {"target_grasps": grasps, "area_estimate_points": 5000},
            "pairs": {"max_pairs": pairs, "per_tercile": pairs // 3},
            "scenes": {"scenes_per_object": scenes, "intrinsics": "realsense"},
        }
    )


def baseline(config, work: Path, n_sample: int, workers: int) -> dict:
    """The flow's three tasks' functions on a sample of objects, without Prefect."""
    from da2_tasks.objects import ingest
    from da2_tasks.store.warehouse import Warehouse
    from flows import grasps, objects
    from flows.pipeline import BUILTIN_SET, materialise_builtin

    wh = Warehouse(work / "baseline-wh").init()
    folder = materialise_builtin(wh.root, config.builtin_per_category, config.builtin_seed)
    sources = ingest.discover_sources(folder, config.ingest.default_up, BUILTIN_SET)
    step = max(1, len(sources) // n_sample)
    sample = [ingest.hashed(s) for s in sources[::step][:n_sample]]

    def one(source):
        result = objects.ingest_object.fn(source, str(wh.root), config)
        if result["status"] != "ok":
            return 0
        sampled = grasps.sample_object.fn(result, str(wh.root), config)
        labelled = grasps.label_object.fn(sampled, str(wh.root), config)
        return labelled["n_pairs"]

    started = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        n_pairs = sum(pool.map(one, sample))
    wall = time.perf_counter() - started
    return {"n": len(sample), "wall_s": wall, "per_object_s": wall / len(sample), "pairs": n_pairs}


def db_size(home: Path) -> int:
    return sum(p.stat().st_size for p in home.glob("prefect.db*") if p.is_file())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-category", type=int, default=36, help="14 categories × this")
    parser.add_argument("--grasps", type=int, default=50)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--scenes", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline-sample", type=int, default=60)
    parser.add_argument("--work", type=Path, default=Path("/tmp/da2-bench-flow"))
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    home = args.work / "prefect-home"
    os.environ["PREFECT_HOME"] = str(home)
    os.environ.pop("PREFECT_API_URL", None)  # its own temporary server, measured below
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from prefect import flow
    from prefect.task_runners import ThreadPoolTaskRunner

    import flows  # noqa: F401  (Prefect's environment defaults)
    from flows.pipeline import run_dataset

    @flow(name="bench-warm-up")
    def warm_up() -> int:
        return 1

    started = time.perf_counter()
    warm_up()  # starts the temporary server (kept for the process): a fixed cost, timed apart
    server_start_s = time.perf_counter() - started
    db_empty = db_size(home)
    config = small_config(args.per_category, args.grasps, args.pairs, args.scenes)
    load_before = os.getloadavg()[0]
    sampler = RssSampler()
    sampler.start()
    started = time.perf_counter()
    summary = run_dataset(
        args.work / "wh",
        config,
        None,
        "bench-flow-scale",
        ThreadPoolTaskRunner(max_workers=args.workers),
        stages=("ingest", "sample", "label") + (("render",) if args.scenes else ()),
    )
    flow_s = time.perf_counter() - started
    sampler.stop_event.set()
    sampler.join()
    load_during = os.getloadavg()[0]
    n = summary["n_objects"]
    base = baseline(config, args.work, args.baseline_sample, args.workers)

    own = [s[1] for s in sampler.samples]
    children = [s[2] for s in sampler.samples]
    quarter = max(1, len(own) // 4)
    rss_q = [max(own[i * quarter : (i + 1) * quarter] or own[-1:]) for i in range(4)]
    flow_per_object = flow_s / n
    overhead_per_object = flow_per_object - base["per_object_s"]
    tasks_per_object = summary["n_tasks"] / n
    overhead_per_task = overhead_per_object / tasks_per_object
    kernel_da2_s = DA2_OBJECTS * (OBJECT_S + DA2_SCENES_PER_OBJECT * SCENE_S)
    prefect_da2_s = DA2_OBJECTS * TASKS_PER_OBJECT_DEFAULT * overhead_per_task
    projection_h = (kernel_da2_s + prefect_da2_s) / 3600
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_before": load_before,
        "load_after": load_during,
        "n_objects": n,
        "n_tasks": summary["n_tasks"],
        "n_failed": summary["n_failed"],
        "n_pairs": summary["n_pairs"],
        "flow_s": flow_s,
        "flow_per_object_s": flow_per_object,
        "baseline": base,
        "overhead_per_object_s": overhead_per_object,
        "overhead_per_task_s": overhead_per_task,
        "rss_peak_mb": max(own) / 1e6,
        "rss_quarters_peak_mb": [r / 1e6 for r in rss_q],
        "server_rss_peak_mb": max(children) / 1e6,
        "prefect_db_mb": db_size(home) / 1e6,
        "prefect_db_kb_per_task": (db_size(home) - db_empty) / 1e3 / max(1, summary["n_tasks"]),
        "server_start_s": server_start_s,
        "projection_da2_h": projection_h,
        "projection_kernel_h": kernel_da2_s / 3600,
        "projection_prefect_h": prefect_da2_s / 3600,
    }
    print_results(results)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0 if summary["n_failed"] == 0 else 1


def print_results(r: dict) -> None:
    b = r["baseline"]
    print(
        f"\nmachine: {r['machine']}; {r['date']}; "
        f"load {r['load_before']:.1f} → {r['load_after']:.1f}"
    )
    print(
        f"{r['n_objects']} objects, {r['n_tasks']} tasks ({r['n_failed']} failed), "
        f"{r['n_pairs']:,} pairs\n"
    )
    print("| figure | value |\n|---|---:|")
    print(
        f"| temporary server start (before the flow, not counted) | {r['server_start_s']:.0f} s |"
    )
    print(f"| flow wall time | {r['flow_s']:.0f} s |")
    print(f"| flow, per object | {r['flow_per_object_s']:.3f} s |")
    print(
        f"| baseline (task functions, no Prefect, {b['n']} objects), per object | "
        f"{b['per_object_s']:.3f} s |"
    )
    print(f"| **Prefect overhead per object** | **{r['overhead_per_object_s']:.3f} s** |")
    print(f"| Prefect overhead per task | {r['overhead_per_task_s']:.3f} s |")
    q = ", ".join(f"{v:.0f}" for v in r["rss_quarters_peak_mb"])
    print(f"| flow process RSS peak | {r['rss_peak_mb']:.0f} MB (per quarter of the run: {q}) |")
    print(f"| temporary server RSS peak | {r['server_rss_peak_mb']:.0f} MB |")
    print(
        f"| server database | {r['prefect_db_mb']:.1f} MB "
        f"({r['prefect_db_kb_per_task']:.1f} kB/task) |"
    )
    print(
        f"| projection: {DA2_OBJECTS:,} objects × {DA2_SCENES_PER_OBJECT} scenes, default preset, "
        f"2 cores | **{r['projection_da2_h']:.2f} h** (kernels {r['projection_kernel_h']:.2f} h + "
        f"Prefect {r['projection_prefect_h']:.2f} h; target ≤ {TARGET_H:.0f} h) |"
    )


if __name__ == "__main__":
    sys.exit(main())

"""The dataset flow at scale: Prefect's cost per object, the flow's memory, the server's database,
and a projection for DA² scale from measured kernel times.

Four measurements, each against a baseline in the same run or on the same machine:

1. **The flow** (``--phase flow``, run in a fresh subprocess so its RSS is its own): ≥ 500
   procedural objects (the embedded set with ``builtin_per_category`` raised) at a small preset
   (50 grasps, 100 pairs, no scenes) through the real flow (``flows.pipeline.run_dataset``), its
   own temporary Prefect server in a fresh PREFECT_HOME. Every 0.5 s: the flow process's RSS,
   the server's RSS, and how many objects are done (shards on disk: (objects + grasps + pairs
   shards) / 3). Reported: RSS at 100, 200, … objects and its slope over the second half of the
   run [kB/object] (flat = only a small per-object record is kept); CPU seconds of the flow
   process and of the server; the server's database size. ``--before-tree DIR`` runs the same
   phase first with another checkout's code (e.g. ``git worktree add /tmp/da2-before <commit>``)
   — the before/after memory figures then come from the same run.
2. **The baseline**: the same tasks' functions (``task.fn``) called directly on a sample of the
   objects, two at a time (as the flow's two workers), without Prefect. Prefect's overhead per
   object = flow − baseline, in wall seconds and in CPU seconds (flow process + server): CPU is
   what the 2 cores must also run, and it is robust to other jobs on the machine.
3. **The kernels at the default preset** (``--profile-objects``, one object per category): every
   stage's task function (ingest, sample, label, payload, then per scene render and reach) in
   one process, one object after another, CPU seconds (``time.process_time``, all threads) per
   object or scene.
4. **End to end** (``--phase end-to-end``): ``da2 dataset`` as a user runs it, at the default
   preset, for two sizes of the embedded set (``--e2e-per-category 2 6``: 28 and 84 objects)
   and each runner and task grain (``--e2e-runners thread process``, ``--e2e-tasks stage
   object``: a task per stage and object, or one per object). The slope between the two sizes
   is the marginal wall time per object (fixed costs — server start, imports, the last tasks of each
   stage, splits, compaction — excluded), and fixed + 6,327 × slope the projection in wall
   time, on this machine as it is.

Projection for 6,327 objects × 2 scenes at the default preset, on 2 cores:

    T = N · [c_ingest + c_sample + c_label + c_payload + S · (c_render + c_reach)
             + k · c_prefect] / (2 · e)

N = 6,327 objects, S = 2 scenes per object, k = 4 + 2·S = 8 tasks per object, c_* the measured
CPU seconds (3.), c_prefect the measured Prefect CPU per task (1. − 2.), e the 2-core
efficiency: 1 if the two workers keep both cores busy (tasks are independent, so a process or
thread pool of 2 can), and also reported with e measured in the flow run (total CPU / (2 ×
wall): other jobs on the machine lower it).

Run under the bench lock: ``flock /tmp/da2-bench.lock python bench/bench_flow_scale.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE = Path(os.environ.get("DA2_BENCH_CODE", ROOT))  # whose flows/da2_tasks the phases import
sys.path.insert(0, str(CODE))

DA2_OBJECTS = 6327  # the authors' object count (paper §IV)
DA2_SCENES_PER_OBJECT = 2
TARGET_H = 3.0
CORES = 2


def tasks_per_object(scenes: int) -> int:
    return 4 + 2 * scenes  # ingest, sample, label, payload; render and reach per scene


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


def cpu_seconds(process) -> tuple[float, float]:
    """(this process, its children) user + system CPU seconds."""
    import psutil

    times = process.cpu_times()
    children = 0.0
    for child in process.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            c = child.cpu_times()
            children += c.user + c.system
    return times.user + times.system, children


class Sampler(threading.Thread):
    """RSS of this process and of its children (the temporary server), and objects done."""

    def __init__(self, warehouse: Path, period_s: float = 0.5):
        super().__init__(daemon=True)
        import psutil

        self.process = psutil.Process()
        self.warehouse = warehouse
        self.period_s = period_s
        self.samples: list[tuple] = []  # (t, own, children, objects done, per table done...)
        self.stop_event = threading.Event()

    def shards_done(self) -> list[int]:
        """Shards on disk of objects, grasps, pairs: the ingest, sample, label tasks done."""
        done = []
        for table in ("objects", "grasps", "pairs"):
            try:
                done.append(len(os.listdir(self.warehouse / "tables" / table)))
            except OSError:
                done.append(0)
        return done

    def run(self) -> None:
        import psutil

        start = time.perf_counter()
        while not self.stop_event.is_set():
            children = 0
            for child in self.process.children(recursive=True):
                with contextlib.suppress(psutil.Error):
                    children += child.memory_info().rss
            rss = self.process.memory_info().rss
            shards = self.shards_done()
            now = time.perf_counter() - start
            self.samples.append((now, rss, children, sum(shards) / 3.0, *shards))
            self.stop_event.wait(self.period_s)


def db_size(home: Path) -> int:
    return sum(p.stat().st_size for p in home.glob("prefect.db*") if p.is_file())


def flow_phase(args) -> dict:
    """The real flow on ≥ 500 objects in this (fresh) process: wall, CPU, RSS curve, DB size."""
    import numpy as np
    import psutil

    home = args.work / "prefect-home"
    os.environ["PREFECT_HOME"] = str(home)
    os.environ.pop("PREFECT_API_URL", None)  # its own temporary server, measured below
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from prefect.task_runners import ThreadPoolTaskRunner

    import flows  # noqa: F401  (Prefect's environment defaults)
    from flows.pipeline import run_dataset
    from flows.server import prefect_api

    me = psutil.Process()
    config = small_config(args.per_category, args.grasps, args.pairs, args.scenes)
    started = time.perf_counter()
    with prefect_api():  # the run below reports here (run_dataset reuses PREFECT_API_URL)
        server_start_s = time.perf_counter() - started
        db_empty = db_size(home)
        rss_start = me.memory_info().rss
        sampler = Sampler(args.work / "wh")
        sampler.start()
        cpu_before = cpu_seconds(me)
        load_before = os.getloadavg()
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
        cpu_after = cpu_seconds(me)
        load_after = os.getloadavg()
        sampler.stop_event.set()
        sampler.join()
        db_bytes = db_size(home)
    columns = np.array(sampler.samples, dtype=float)  # (samples, 4): t, own, children, done
    own, children, done = columns[:, 1], columns[:, 2], columns[:, 3]
    n = summary["n_objects"]
    checkpoints = {}
    for k in range(100, n + 1, 100):
        at = np.nonzero(done >= k)[0]
        if len(at):
            checkpoints[k] = own[at[0]] / 1e6
    half = (done >= n / 2) & (done <= n)  # the second half of the run: past the warm-up
    slope_kb = float(np.polyfit(done[half], own[half], 1)[0] / 1e3) if half.sum() > 3 else None
    # per stage (the stages run one after another): RSS against that stage's objects done,
    # over the stage's second half — growth that scales with the object count, not warm-up
    stage_slopes = {}
    for column, stage in ((4, "ingest"), (5, "sample"), (6, "label")):
        count = columns[:, column]
        inside = (count >= n / 2) & (count < count.max())
        if inside.sum() > 3 and np.ptp(count[inside]) > 0:
            stage_slopes[stage] = float(np.polyfit(count[inside], own[inside], 1)[0] / 1e3)
    return {
        "code": str(CODE),
        "n_objects": n,
        "n_tasks": summary["n_tasks"],
        "n_failed": summary["n_failed"],
        "n_pairs": summary["n_pairs"],
        "flow_s": flow_s,
        "flow_cpu_s": cpu_after[0] - cpu_before[0],
        "server_cpu_s": cpu_after[1] - cpu_before[1],
        "load_before": load_before,
        "load_after": load_after,
        "rss_start_mb": rss_start / 1e6,
        "rss_peak_mb": float(own.max()) / 1e6,
        "rss_at_objects_mb": checkpoints,
        "rss_slope_kb_per_object": slope_kb,
        "rss_stage_slope_kb_per_object": stage_slopes,
        "samples": columns[:: max(1, len(columns) // 400)].tolist(),
        "server_rss_peak_mb": float(children.max()) / 1e6,
        "prefect_db_mb": db_bytes / 1e6,
        "prefect_db_kb_per_task": (db_bytes - db_empty) / 1e3 / max(1, summary["n_tasks"]),
        "server_start_s": server_start_s,
    }


def run_flow_subprocess(args, code: Path, work: Path) -> dict:
    """``flow_phase`` in a fresh interpreter importing ``code``'s packages."""
    out = work / "flow.json"
    command = [sys.executable, str(Path(__file__).resolve()), "--phase", "flow"]
    command += ["--per-category", str(args.per_category), "--grasps", str(args.grasps)]
    command += ["--pairs", str(args.pairs), "--scenes", str(args.scenes)]
    command += ["--workers", str(args.workers), "--work", str(work), "--json", str(out)]
    env = {**os.environ, "DA2_BENCH_CODE": str(code), "PYTHONPATH": str(code)}
    subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def baseline(config, work: Path, n_sample: int, workers: int) -> dict:
    """The flow's three tasks' functions on a sample of objects, without Prefect."""
    import psutil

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
        if result.status != "ok":
            return 0
        sampled = grasps.sample_object.fn(result, str(wh.root), config)
        labelled = grasps.label_object.fn(sampled, str(wh.root), config)
        return labelled.n_pairs

    me = psutil.Process()
    cpu_before = cpu_seconds(me)[0]
    started = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        n_pairs = sum(pool.map(one, sample))
    wall = time.perf_counter() - started
    cpu = cpu_seconds(me)[0] - cpu_before
    return {
        "n": len(sample),
        "wall_s": wall,
        "per_object_s": wall / len(sample),
        "cpu_per_object_s": cpu / len(sample),
        "pairs": n_pairs,
    }


STAGES = ("ingest", "sample", "label", "payload", "render", "reach")


def kernel_profile(work: Path, n_objects: int) -> dict:
    """CPU seconds of every stage's task function at the default preset, per object or scene."""
    import numpy as np

    from da2_tasks.config import load_config
    from da2_tasks.objects import ingest
    from da2_tasks.store.warehouse import Warehouse
    from flows import grasps, objects, physics, reach, scenes
    from flows.pipeline import BUILTIN_SET, materialise_builtin

    config = load_config("default")
    wh = Warehouse(work / "profile-wh").init()
    root = str(wh.root)
    folder = materialise_builtin(wh.root, 1, config.builtin_seed)
    sources = ingest.discover_sources(folder, config.ingest.default_up, BUILTIN_SET)
    sources = [ingest.hashed(s) for s in sources[:n_objects]]
    cpu: dict[str, list[float]] = {stage: [] for stage in STAGES}

    def timed(stage, function, *arguments):
        started = time.process_time()
        result = function(*arguments)
        cpu[stage].append(time.process_time() - started)
        return result

    grasps.label_object.fn(  # warm-up: imports, first calls (not counted)
        grasps.sample_object.fn(objects.ingest_object.fn(sources[0], root, config), root, config),
        root,
        config,
    )
    for source in sources:
        ref = timed("ingest", objects.ingest_object.fn, source, root, config)
        if ref.status != "ok":
            continue
        sampled = timed("sample", grasps.sample_object.fn, ref, root, config)
        labelled = timed("label", grasps.label_object.fn, sampled, root, config)
        if not labelled.n_pairs:
            continue
        timed("payload", physics.payload_object.fn, physics.object_ref(ref), root, config)
        for index in range(DA2_SCENES_PER_OBJECT):
            scene = timed("render", scenes.render_scene.fn, labelled, index, root, config)
            if scene.status == "ok":
                timed("reach", reach.reach_scene.fn, {"scene_id": scene.scene_id}, root, config)
    return {
        "n_objects": len(cpu["ingest"]),
        "mean_cpu_s": {stage: float(np.mean(v)) if v else 0.0 for stage, v in cpu.items()},
        "median_cpu_s": {stage: float(np.median(v)) if v else 0.0 for stage, v in cpu.items()},
        "n": {stage: len(v) for stage, v in cpu.items()},
    }


def _object_end_to_end(job: tuple[str, object, object]) -> int:
    """Every stage's task function for one object at the default preset (a pool worker's job)."""
    from flows import grasps, objects, physics, reach, scenes

    root, source, config = job
    ref = objects.ingest_object.fn(source, root, config)
    if ref.status != "ok":
        return 0
    labelled = grasps.label_object.fn(grasps.sample_object.fn(ref, root, config), root, config)
    if not labelled.n_pairs:
        return 0
    physics.payload_object.fn(physics.object_ref(ref), root, config)
    for index in range(DA2_SCENES_PER_OBJECT):
        scene = scenes.render_scene.fn(labelled, index, root, config)
        if scene.status == "ok":
            reach.reach_scene.fn({"scene_id": scene.scene_id}, root, config)
    return 1


def _warm(_: int) -> int:
    import flows.pipeline  # noqa: F401  (imports, outside the timed part)

    return os.getpid()


def pool_efficiency(work: Path, n_objects: int) -> dict:
    """2-core efficiency at the default preset, no Prefect: the objects of the profile run end
    to end by a pool of 2 threads (as the flow's default runner) and of 2 processes (``--runner
    process``; spawned, warmed up before timing); e = CPU seconds / (2 × wall)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import psutil

    from da2_tasks.config import load_config
    from da2_tasks.objects import ingest
    from da2_tasks.store.warehouse import Warehouse
    from flows.pipeline import BUILTIN_SET, materialise_builtin

    config = load_config("default")
    out = {}
    for kind in ("threads", "processes"):
        wh = Warehouse(work / f"efficiency-{kind}-wh").init()
        folder = materialise_builtin(wh.root, 1, config.builtin_seed)
        sources = ingest.discover_sources(folder, config.ingest.default_up, BUILTIN_SET)
        jobs = [(str(wh.root), ingest.hashed(s), config) for s in sources[:n_objects]]
        if kind == "threads":
            pool = ThreadPoolExecutor(max_workers=CORES)
            processes = [psutil.Process()]
        else:
            spawn = multiprocessing.get_context("spawn")  # no GL context inherited by fork
            pool = ProcessPoolExecutor(max_workers=CORES, mp_context=spawn)
            list(pool.map(_warm, range(4 * CORES)))
            processes = [psutil.Process(pid) for pid in pool._processes]  # the workers
        before = sum(sum(p.cpu_times()[:2]) for p in processes)
        started = time.perf_counter()
        done = sum(pool.map(_object_end_to_end, jobs))
        wall = time.perf_counter() - started
        cpu = sum(sum(p.cpu_times()[:2]) for p in processes) - before
        pool.shutdown()
        out[kind] = {"objects": done, "wall_s": wall, "cpu_s": cpu, "e": cpu / (CORES * wall)}
    return out


def projection(profile: dict, prefect_cpu_per_task: float, efficiency: float) -> dict:
    c = profile["mean_cpu_s"]
    per_object = c["ingest"] + c["sample"] + c["label"] + c["payload"]
    per_object += DA2_SCENES_PER_OBJECT * (c["render"] + c["reach"])
    prefect = tasks_per_object(DA2_SCENES_PER_OBJECT) * prefect_cpu_per_task
    hours = DA2_OBJECTS * (per_object + prefect) / (CORES * efficiency) / 3600
    return {
        "kernel_cpu_per_object_s": per_object,
        "prefect_cpu_per_object_s": prefect,
        "efficiency": efficiency,
        "kernel_h": DA2_OBJECTS * per_object / (CORES * efficiency) / 3600,
        "prefect_h": DA2_OBJECTS * prefect / (CORES * efficiency) / 3600,
        "total_h": hours,
    }


PROBE = ROOT / "bench" / "cpu_probe"  # sitecustomize.py: the stage functions' CPU in every process
CATEGORY_COUNT = 14  # categories of the embedded set (da2_tasks.objects.procedural.CATEGORIES)


class ProcessTree(threading.Thread):
    """Polls a command's processes (4 Hz): each one's CPU seconds and RSS as last seen, by kind —
    ``flow`` (the command's own process), ``server`` (the temporary Prefect server: uvicorn) and
    ``workers`` (every other descendant: process-pool or Dask workers) — and, with a
    ``done_fn``, the flow process's RSS against how many objects are done."""

    def __init__(self, pid: int, done_fn=None, period_s: float = 0.25):
        super().__init__(daemon=True)
        import psutil

        self.root = psutil.Process(pid)
        self.done_fn = done_fn
        self.period_s = period_s
        self.seen: dict[int, tuple[str, float]] = {}  # pid → (kind, CPU s)
        self.rss: list[tuple[float, float, float]] = []  # (t, objects done, flow RSS [B])
        self.stop_event = threading.Event()

    def run(self) -> None:
        import psutil

        started = time.perf_counter()
        while not self.stop_event.is_set():
            try:
                processes = [self.root, *self.root.children(recursive=True)]
            except psutil.Error:
                break
            for process in processes:
                with contextlib.suppress(psutil.Error):
                    times = process.cpu_times()
                    if process.pid == self.root.pid:
                        kind = "flow"
                        if self.done_fn is not None:
                            rss = process.memory_info().rss
                            now = time.perf_counter() - started
                            self.rss.append((now, self.done_fn(), rss))
                    elif "uvicorn" in " ".join(process.cmdline()):
                        kind = "server"
                    else:
                        kind = "workers"
                    self.seen[process.pid] = (kind, times.user + times.system)
            self.stop_event.wait(self.period_s)

    def cpu(self) -> dict[str, float]:
        out = {"flow": 0.0, "server": 0.0, "workers": 0.0}
        for kind, cpu in self.seen.values():
            out[kind] += cpu
        return out


def read_probe(log: Path) -> dict:
    """The CPU probe's log → kernel CPU seconds per stage, per process kind is left to the
    caller: {"stages": {stage: s}, "calls": {stage: n}, "by_pid": {pid: s}}."""
    stages: dict[str, float] = {}
    calls: dict[str, int] = {}
    by_pid: dict[int, float] = {}
    rendering: dict[int, float] = {}
    if log.exists():
        for line in log.read_text().splitlines():
            pid_text, stage, seconds_text = line.split()
            pid, seconds = int(pid_text), float(seconds_text)
            if stage == "render-threads-total":
                rendering[pid] = max(rendering.get(pid, 0.0), seconds)
                continue
            stages[stage] = stages.get(stage, 0.0) + seconds
            calls[stage] = calls.get(stage, 0) + 1
            by_pid[pid] = by_pid.get(pid, 0.0) + seconds
    for pid, seconds in rendering.items():  # the GL and llvmpipe threads a render waits for
        stages["render"] = stages.get("render", 0.0) + seconds
        by_pid[pid] = by_pid.get(pid, 0.0) + seconds
    return {"stages": stages, "calls": calls, "by_pid": by_pid}


def dataset_command(n_objects: int, variant: str, work: Path, preset: str) -> list[str]:
    """``da2 dataset`` over the first ``n_objects`` of the embedded set; ``variant`` "default"
    (the command as a user types it) or "RUNNER/TASKS[/WORKERS]" (those flags)."""
    per_category = -(-n_objects // CATEGORY_COUNT)
    (work / "config.toml").write_text(f"builtin_per_category = {per_category}\n")
    command = [str(Path(sys.executable).parent / "da2"), "dataset", "--warehouse"]
    command += [str(work / "wh"), "--config", str(work / "config.toml"), "--preset", preset]
    if per_category * CATEGORY_COUNT != n_objects:
        command += ["--limit", str(n_objects)]
    if variant != "default":
        runner, tasks, *workers = variant.split("/")
        command += ["--runner", runner, "--tasks", tasks]
        command += ["--workers", workers[0]] if workers else []
    return command


def objects_done(warehouse: Path) -> float:
    """Objects whose last stage is on disk: reach shards (2 scenes each at the default preset,
    counted by their object id prefix), else pairs shards (runs without scenes)."""
    reach = warehouse / "tables" / "scene_reach"
    with contextlib.suppress(OSError):
        scenes = [n for n in os.listdir(reach) if n.startswith("shard=") and "_empty" not in n]
        if scenes:
            return float(len({n.split("=", 1)[1].rsplit("-", 1)[0] for n in scenes}))
    with contextlib.suppress(OSError):
        shards = os.listdir(warehouse / "tables" / "pairs")
        return float(sum(1 for n in shards if "_empty" not in n))
    return 0.0


def run_dataset_measured(command: list[str], work: Path, sample_rss: bool = False) -> dict:
    """One ``da2 dataset`` in a fresh process with its own temporary Prefect server (a fresh
    PREFECT_HOME) and a fresh warehouse: wall time, every process's CPU (exact total from the
    kernel's accounting of the finished process tree, split by kind from the polls), the kernels'
    CPU (the probe), the first and last output lines."""
    log = work / "stage-cpu.log"
    env = {**os.environ, "PREFECT_HOME": str(work / "prefect-home"), "DA2_STAGE_CPU_LOG": str(log)}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PROBE), env.get("PYTHONPATH")]))
    env.pop("PREFECT_API_URL", None)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    load = os.getloadavg()[0]
    started = time.perf_counter()
    output = (work / "output.txt").open("w")
    process = subprocess.Popen(command, env=env, stdout=output, stderr=subprocess.STDOUT)
    warehouse = Path(command[command.index("--warehouse") + 1])
    tree = ProcessTree(process.pid, (lambda: objects_done(warehouse)) if sample_rss else None)
    tree.start()
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    tree.stop_event.set()
    tree.join()
    output.close()
    lines = (work / "output.txt").read_text().strip().splitlines()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n" + "\n".join(lines[-20:]))
    summary = lines[-1]
    polled = tree.cpu()
    probe = read_probe(log)
    pid_kind = {pid: kind for pid, (kind, _) in tree.seen.items()}
    kernels = {"flow": 0.0, "workers": 0.0}
    for pid, seconds in probe["by_pid"].items():
        kernels["flow" if pid_kind.get(pid) == "flow" else "workers"] += seconds
    # resource usage of the flow process and every descendant it waited for (server, workers)
    total = usage.ru_utime + usage.ru_stime
    return {
        "n_objects": int(summary.split("da2 dataset: ", 1)[1].split(" objects", 1)[0]),
        "wall_s": wall,
        "cpu_s": total,
        "cpu_polled_s": polled,
        "kernels_s": probe["stages"],
        "kernel_calls": probe["calls"],
        "kernels_in_s": kernels,
        "load_before": load,
        "load_after": os.getloadavg()[0],
        "first_line": next((line for line in lines if line.startswith("da2 dataset: ")), ""),
        "summary": summary,
        "rss": tree.rss,
    }


def fit(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Least-squares (intercept, slope) of y = a + b x."""
    import numpy as np

    slope, intercept = np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)
    return float(intercept), float(slope)


def split_of(run: dict) -> dict[str, float]:
    """CPU seconds of a run by where they went: kernels (the stage functions), the flow process
    without its kernels (Prefect's flow engine and the run's own work: submitting, accounting,
    the manifest, splits, compaction), the server, the workers without their kernels (Prefect's
    task engine in each worker, its imports). The polls miss the CPU of processes that ended
    between two polls, so the total is the exact one and the rest the polled split."""
    polled = run["cpu_polled_s"]
    kernels = sum(run["kernels_s"].values())
    return {
        "kernels": kernels,
        "flow": polled["flow"] - run["kernels_in_s"]["flow"],
        "server": polled["server"],
        "workers": polled["workers"] - run["kernels_in_s"]["workers"],
        "total": run["cpu_s"],
    }


def end_to_end(args) -> dict:
    """``da2 dataset`` as a user runs it (the CLI in a fresh process, its own temporary Prefect
    server in a fresh PREFECT_HOME, a fresh warehouse, the default preset) at several sizes of
    the embedded set (28, 168, 500 objects), per variant ("default": the command's own choice of
    runner and grain). T(N) = fixed + N · per_object, fitted by least squares, so the fixed part
    (server start, imports, the last tasks, splits, compaction, the stored answers) is not
    charged to every object of a large run. Projection for DA² scale: fixed + 6,327 · per_object;
    the CPU split per object is each part's slope."""
    sizes = sorted(args.e2e_objects)
    out: dict = {"sizes": sizes, "runs": []}
    for repeat in range(args.e2e_repeat):
        for variant in args.e2e_variants:
            for n_objects in sizes:
                work = args.work / f"e2e-{variant.replace('/', '-')}-{n_objects}-{repeat}"
                shutil.rmtree(work, ignore_errors=True)
                work.mkdir(parents=True)
                command = dataset_command(n_objects, variant, work, args.e2e_preset)
                run = {"variant": variant, "repeat": repeat}
                run.update(run_dataset_measured(command, work))
                run.pop("rss")
                run["split"] = split_of(run)
                print(json.dumps(run), flush=True)
                out["runs"].append(run)
    for variant in args.e2e_variants:
        for repeat in range(args.e2e_repeat):
            runs = [r for r in out["runs"] if (r["variant"], r["repeat"]) == (variant, repeat)]
            if len({r["n_objects"] for r in runs}) < 2:
                continue
            n = [r["n_objects"] for r in runs]
            fixed, per_object = fit(n, [r["wall_s"] for r in runs])
            cpu = {part: fit(n, [r["split"][part] for r in runs])[1] for part in runs[0]["split"]}
            out[f"{variant}#{repeat}"] = {
                "per_object_s": per_object,
                "fixed_s": fixed,
                "projection_h": (fixed + DA2_OBJECTS * per_object) / 3600,
                "cpu_per_object_s": cpu,
                "cpu_projection_h": DA2_OBJECTS * cpu["total"] / CORES / 3600,
            }
    return out


def print_end_to_end(result: dict) -> None:
    print(f"\nmachine: {result['machine']}; {result['date']}")
    print(f"uptime at start: {result['uptime_start'].strip()}")
    print(f"uptime at end:   {result['uptime_end'].strip()}\n")
    print(
        "| variant, repeat | objects | wall | CPU (all processes) | kernels | flow | server "
        "| workers | load | first line |\n|---|---:|---:|---:|---:|---:|---:|---:|---|---|"
    )
    for r in result["runs"]:
        s = r["split"]
        print(
            f"| {r['variant']} #{r['repeat']} | {r['n_objects']} | {r['wall_s']:.1f} s "
            f"| {s['total']:.1f} s | {s['kernels']:.1f} s | {s['flow']:.1f} s "
            f"| {s['server']:.1f} s | {s['workers']:.1f} s "
            f"| {r['load_before']:.1f} → {r['load_after']:.1f} | {r['first_line'][:90]} |"
        )
    print(
        "\n| variant, repeat | per object (slope) | fixed | **DA² projection** | CPU per object: "
        "total / kernels / flow / server / workers | CPU projection (2 cores, e = 1) |"
        "\n|---|---:|---:|---:|---|---:|"
    )
    for key, fitted in result.items():
        if "#" not in key:
            continue
        c = fitted["cpu_per_object_s"]
        print(
            f"| {key} | {fitted['per_object_s']:.3f} s | {fitted['fixed_s']:.0f} s "
            f"| **{fitted['projection_h']:.2f} h** | {c['total']:.3f} / {c['kernels']:.3f} / "
            f"{c['flow']:.3f} / {c['server']:.3f} / {c['workers']:.3f} s "
            f"| {fitted['cpu_projection_h']:.2f} h |"
        )


def memory(args) -> dict:
    """The flow process's RSS against objects done, over one ``da2 dataset`` of
    ``--memory-objects`` objects (the default command: its own runner and grain), polled at
    4 Hz; RSS growth from the first object done to the last, and the slope over the second half
    (past every warm-up: modules, caches, allocator arenas)."""
    import numpy as np

    work = args.work / f"memory-{args.memory_objects}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    command = dataset_command(args.memory_objects, args.memory_variant, work, args.e2e_preset)
    run = run_dataset_measured(command, work, sample_rss=True)
    samples = np.array(run.pop("rss"), dtype=float)  # (t, done, rss)
    done, rss = samples[:, 1], samples[:, 2] / 1e6
    n = run["n_objects"]
    started = np.nonzero(done >= 1)[0]
    first = float(rss[started[0]]) if len(started) else float("nan")
    last = float(rss[np.nonzero(done >= done.max())[0][0]])
    half = (done >= n / 2) & (done < done.max())
    slope = float(np.polyfit(done[half], rss[half], 1)[0] * 1e3) if half.sum() > 3 else None
    checkpoints = {}
    for k in range(100, n + 1, 100):
        at = np.nonzero(done >= k)[0]
        if len(at):
            checkpoints[k] = float(rss[at[0]])
    run.update(
        {
            "variant": args.memory_variant,
            "rss_first_object_mb": first,
            "rss_last_object_mb": last,
            "rss_growth_mb": last - first,
            "rss_peak_mb": float(rss.max()),
            "rss_slope_kb_per_object": slope,
            "rss_at_objects_mb": checkpoints,
            "samples": samples[:: max(1, len(samples) // 2000)].tolist(),
        }
    )
    if args.memory_plot:
        plot_memory(samples, run, args.memory_plot)
    return run


def plot_memory(samples, run: dict, path: Path) -> None:
    """Left: the flow process's RSS against objects done while objects run; right: RSS against
    time over the whole run, the run's end (splits, compaction, stored answers) included."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done, rss = samples[:, 1], samples[:, 2] / 1e6
    last = int(np.nonzero(done >= done.max())[0][0])  # the sample the last object was seen
    running = (done >= 1) & (np.arange(len(done)) <= last)
    figure, (left, right) = plt.subplots(1, 2, figsize=(9.6, 3.6), dpi=120)
    left.plot(done[running], rss[running], lw=1.0, color="C0")
    left.set_xlabel("objects done (every stage written)")
    left.set_ylabel("flow process RSS [MB]")
    left.set_title(
        f"{run['n_objects']} objects: +{run['rss_growth_mb']:.0f} MB from the first to the last",
        fontsize=9,
    )
    right.plot(samples[:, 0] / 60.0, rss, lw=1.0, color="C1")
    right.set_xlabel("minutes since the command started")
    right.set_title(f"whole run: peak {run['rss_peak_mb']:.0f} MB at the run's end", fontsize=9)
    for axis in (left, right):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--phase", choices=("all", "flow", "kernels", "end-to-end", "memory"), default="all"
    )
    parser.add_argument(
        "--e2e-objects",
        type=int,
        nargs="+",
        default=[28, 168, 500],
        help="end-to-end phase: the sizes (objects of the embedded set, first N by name)",
    )
    parser.add_argument("--e2e-preset", default="default", help="end-to-end and memory: preset")
    parser.add_argument(
        "--e2e-variants",
        nargs="+",
        default=["default"],
        help='end-to-end phase: "default" (da2 dataset as typed) and/or RUNNER/TASKS[/WORKERS]',
    )
    parser.add_argument("--e2e-repeat", type=int, default=1, help="end-to-end phase: repeats")
    parser.add_argument("--memory-objects", type=int, default=1000, help="memory phase: objects")
    parser.add_argument("--memory-variant", default="default", help="memory: as --e2e-variants")
    parser.add_argument("--memory-plot", type=Path, default=None, help="memory phase: PNG to write")
    parser.add_argument("--per-category", type=int, default=36, help="14 categories × this")
    parser.add_argument("--grasps", type=int, default=50)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--scenes", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline-sample", type=int, default=60)
    parser.add_argument("--profile-objects", type=int, default=14, help="0: skip the profile")
    parser.add_argument("--before-tree", type=Path, default=None, help="another checkout's code")
    parser.add_argument("--work", type=Path, default=Path("/tmp/da2-bench-flow"))
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    if args.phase == "flow":
        args.work.mkdir(parents=True, exist_ok=True)
        result = flow_phase(args)
        args.json.write_text(json.dumps(result, indent=2))
        return 0 if result["n_failed"] == 0 else 1

    if args.phase in ("end-to-end", "memory"):  # `da2 dataset` as typed, measured from outside
        args.work.mkdir(parents=True, exist_ok=True)
        uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout
        measured = end_to_end(args) if args.phase == "end-to-end" else memory(args)
        result = {
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {_cpu_name()}",
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "uptime_start": uptime,
            **measured,
            "uptime_end": subprocess.run(["uptime"], capture_output=True, text=True).stdout,
        }
        if args.phase == "end-to-end":
            print_end_to_end(result)
        else:
            shown = {k: v for k, v in result.items() if k != "samples"}
            print(json.dumps(shown, indent=2))
        if args.json:
            args.json.write_text(json.dumps(result, indent=2))
        return 0

    if args.phase == "kernels":  # the default-preset profile and pool efficiency only
        shutil.rmtree(args.work, ignore_errors=True)
        args.work.mkdir(parents=True)
        os.environ["PREFECT_HOME"] = str(args.work / "prefect-home-kernels")
        import flows

        result = {
            "uptime_start": subprocess.run(["uptime"], capture_output=True, text=True).stdout,
            "profile": kernel_profile(args.work, args.profile_objects),
            "efficiency": pool_efficiency(args.work, args.profile_objects),
            "uptime_end": subprocess.run(["uptime"], capture_output=True, text=True).stdout,
        }
        print(json.dumps(result, indent=2))
        if args.json:
            args.json.write_text(json.dumps(result, indent=2))
        return 0

    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    started_at = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    before = None
    if args.before_tree is not None:
        before = run_flow_subprocess(args, args.before_tree.resolve(), args.work / "before")
    after = run_flow_subprocess(args, CODE, args.work / "after")
    os.environ["PREFECT_HOME"] = str(args.work / "prefect-home-baseline")
    import flows  # noqa: F401

    config = small_config(args.per_category, args.grasps, args.pairs, args.scenes)
    base = baseline(config, args.work, args.baseline_sample, args.workers)
    profile = kernel_profile(args.work, args.profile_objects) if args.profile_objects else None
    pools = pool_efficiency(args.work, args.profile_objects) if args.profile_objects else None
    uptime_end = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()

    n = after["n_objects"]
    overhead_wall = after["flow_s"] / n - base["per_object_s"]
    flow_cpu = (after["flow_cpu_s"] + after["server_cpu_s"]) / n
    overhead_cpu = flow_cpu - base["cpu_per_object_s"]
    per_task = after["n_tasks"] / n
    efficiency = (after["flow_cpu_s"] + after["server_cpu_s"]) / (CORES * after["flow_s"])
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {_cpu_name()}",
        "date": started_at,
        "uptime_start": uptime,
        "uptime_end": uptime_end,
        "before": before,
        "after": after,
        "baseline": base,
        "overhead_wall_per_object_s": overhead_wall,
        "overhead_cpu_per_object_s": overhead_cpu,
        "overhead_cpu_per_task_s": overhead_cpu / per_task,
        "measured_efficiency": efficiency,
        "profile": profile,
        "efficiency": pools,
    }
    if profile and pools:
        results["projection_ideal"] = projection(profile, overhead_cpu / per_task, 1.0)
        results["projection_measured_e"] = projection(
            profile, overhead_cpu / per_task, min(1.0, efficiency)
        )
        for kind in ("threads", "processes"):
            results[f"projection_{kind}"] = projection(
                profile, overhead_cpu / per_task, min(1.0, pools[kind]["e"])
            )
    print_results(results)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0 if after["n_failed"] == 0 else 1


def _cpu_name() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor()


def print_results(r: dict) -> None:
    a, b = r["after"], r["baseline"]
    print(f"\nmachine: {r['machine']}; {r['date']}")
    print(f"uptime at start: {r['uptime_start']}\nuptime at end:   {r['uptime_end']}")
    print(
        f"{a['n_objects']} objects, {a['n_tasks']} tasks ({a['n_failed']} failed), "
        f"{a['n_pairs']:,} pairs; load during the flow "
        f"{a['load_before'][0]:.1f} → {a['load_after'][0]:.1f}\n"
    )
    runs = [("before", r["before"]), ("after", a)] if r["before"] else [("this code", a)]
    print("| flow process | " + " | ".join(name for name, _ in runs) + " |")
    print("|---|" + "---:|" * len(runs))

    def row(label, f):
        print(f"| {label} | " + " | ".join(f(x) for _, x in runs) + " |")

    row(
        "flow wall time",
        lambda x: f"{x['flow_s']:.0f} s ({x['flow_s'] / x['n_objects']:.3f} s/obj)",
    )
    row(
        "flow process CPU / server CPU",
        lambda x: f"{x['flow_cpu_s']:.0f} s / {x['server_cpu_s']:.0f} s",
    )
    row("RSS at start of the flow", lambda x: f"{x['rss_start_mb']:.0f} MB")
    checkpoints = sorted({int(k) for _, x in runs for k in x["rss_at_objects_mb"]})
    for k in checkpoints:
        row(
            f"RSS at {k} objects",
            lambda x, k=k: _mb(x["rss_at_objects_mb"].get(str(k), x["rss_at_objects_mb"].get(k))),
        )
    row("RSS peak", lambda x: f"{x['rss_peak_mb']:.0f} MB")
    row(
        "**RSS slope, second half of the run**",
        lambda x: (
            f"**{x['rss_slope_kb_per_object']:.0f} kB/object**"
            if x["rss_slope_kb_per_object"] is not None
            else "–"
        ),
    )
    for stage in ("ingest", "sample", "label"):
        row(
            f"RSS slope within the {stage} stage (its second half)",
            lambda x, stage=stage: (
                f"{x['rss_stage_slope_kb_per_object'][stage]:.0f} kB/object"
                if stage in x.get("rss_stage_slope_kb_per_object", {})
                else "–"
            ),
        )
    row("server RSS peak", lambda x: f"{x['server_rss_peak_mb']:.0f} MB")
    row(
        "server database",
        lambda x: f"{x['prefect_db_mb']:.1f} MB ({x['prefect_db_kb_per_task']:.1f} kB/task)",
    )
    print(
        f"\nbaseline (task functions, no Prefect, {b['n']} objects, {b['n'] and 2} threads): "
        f"{b['per_object_s']:.3f} s/object wall, {b['cpu_per_object_s']:.3f} s/object CPU"
    )
    print(
        f"Prefect overhead: {r['overhead_wall_per_object_s']:.3f} s/object wall, "
        f"{r['overhead_cpu_per_object_s']:.3f} s/object CPU (flow process + server) = "
        f"{r['overhead_cpu_per_task_s'] * 1000:.1f} ms CPU per task; 2-core efficiency of the "
        f"flow run (CPU / (2 × wall)) {r['measured_efficiency']:.2f}"
    )
    p = r.get("profile")
    if not p:
        return
    print(f"\nkernels at the default preset ({p['n_objects']} objects, one per category), CPU s:\n")
    print("| stage | per | mean | median | n |\n|---|---|---:|---:|---:|")
    for stage in STAGES:
        per = "scene" if stage in ("render", "reach") else "object"
        print(
            f"| {stage} | {per} | {p['mean_cpu_s'][stage]:.3f} | {p['median_cpu_s'][stage]:.3f} "
            f"| {p['n'][stage]} |"
        )
    for kind, q in r["efficiency"].items():
        print(
            f"\n2-core efficiency at the default preset, {q['objects']} objects end to end by 2 "
            f"{kind} (no Prefect): wall {q['wall_s']:.1f} s, CPU {q['cpu_s']:.1f} s, "
            f"e = {q['e']:.2f}"
        )
    for key, label in (
        ("projection_ideal", "e = 1"),
        ("projection_threads", "e of 2 threads at the default preset"),
        ("projection_processes", "e of 2 processes at the default preset"),
        ("projection_measured_e", "e of the small-preset flow run"),
    ):
        q = r[key]
        print(
            f"\nprojection, {DA2_OBJECTS:,} objects × {DA2_SCENES_PER_OBJECT} scenes, default "
            f"preset, {CORES} cores, {label} ({q['efficiency']:.2f}): **{q['total_h']:.2f} h** = "
            f"kernels {q['kernel_h']:.2f} h ({q['kernel_cpu_per_object_s']:.2f} CPU s/object) + "
            f"Prefect {q['prefect_h']:.2f} h ({q['prefect_cpu_per_object_s']:.3f} CPU s/object); "
            f"target ≤ {TARGET_H:.0f} h"
        )


def _mb(value) -> str:
    return "–" if value is None else f"{value:.0f} MB"


if __name__ == "__main__":
    sys.exit(main())

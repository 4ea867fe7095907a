"""The bench's CPU probe: the CPU seconds of every stage task function, in every process of a run.

``bench_flow_scale.py --phase end-to-end`` runs ``da2 dataset`` with this folder on
``PYTHONPATH`` and ``DA2_STAGE_CPU_LOG`` naming a file: Python imports ``sitecustomize`` at
start-up in every process of the run (the flow, its temporary server, process-pool workers), and
this one then wraps the stage tasks' functions (``ingest_object``, ``sample_object``,
``label_object``, ``payload_object``, ``render_scene``, ``reach_scene``) as their modules are
imported, whichever grain or runner calls them. Each call appends one line to the log: the
process id, the stage and the CPU seconds of the calling thread (``time.thread_time``: other
tasks on other threads are not counted), plus the cumulative CPU of the process's rendering
threads (the renderer's GL thread and Mesa's llvmpipe threads, which a render call waits for).
What the kernels cost is then the sum of the stages' lines and of each process's last rendering
total; everything else a process spent is Prefect's, the flow's and the server's.

Without ``DA2_STAGE_CPU_LOG`` it does nothing. Never used by the package itself.
"""

from __future__ import annotations

import os

LOG = os.environ.get("DA2_STAGE_CPU_LOG")
STAGE_TASKS = {
    "flows.objects": {"ingest_object": "ingest"},
    "flows.grasps": {"sample_object": "sample", "label_object": "label"},
    "flows.physics": {"payload_object": "payload"},
    "flows.scenes": {"render_scene": "render"},
    "flows.reach": {"reach_scene": "reach"},
}
RENDER_THREADS = ("da2-gl", "llvmpipe")  # thread names (/proc/self/task/*/comm) of rendering


def _render_threads_cpu() -> float:
    """CPU seconds so far of this process's rendering threads."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as comm:
                name = comm.read().strip()
            if not name.startswith(RENDER_THREADS):
                continue
            with open(f"/proc/self/task/{tid}/stat") as stat:
                fields = stat.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    return total


def _install() -> None:
    import functools
    import importlib.abc
    import importlib.machinery
    import sys
    import time

    def wrap(stage: str, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            started = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                line = f"{os.getpid()} {stage} {time.thread_time() - started:.6f}"
                if stage == "render":
                    line += f"\n{os.getpid()} render-threads-total {_render_threads_cpu():.3f}"
                with open(LOG, "a") as log:  # O_APPEND: whole lines from every process
                    log.write(line + "\n")

        return timed

    class StageFinder(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name not in STAGE_TASKS:
                return None
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is None or spec.loader is None:
                return spec
            execute = spec.loader.exec_module

            def exec_module(module):
                execute(module)
                for attribute, stage in STAGE_TASKS[name].items():
                    task = getattr(module, attribute)
                    task.fn = wrap(stage, task.fn)

            spec.loader.exec_module = exec_module  # type: ignore[method-assign]
            return spec

    sys.meta_path.insert(0, StageFinder())


if LOG:
    _install()

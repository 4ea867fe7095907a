"""The dataset flow keeps a small record per task, not Prefect's futures and state copies."""

from __future__ import annotations

from dataclasses import dataclass

from prefect import flow, task
from prefect.context import FlowRunContext
from prefect.task_runners import ThreadPoolTaskRunner

from flows.stage import Run, completed, drop_cancel_event


@dataclass(frozen=True)
class Result:
    name: str
    n: int
    shards: tuple[str, ...]


@task
def make(i: int) -> Result:
    return Result(f"object-{i}", 1000 + i, (f"tables/x/shard={i}/data.parquet",))


@task
def use(result: Result) -> int:
    return result.n


def test_completed_forgets_each_future_and_release_drops_prefects_records(prefect_harness):
    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def probe() -> dict:
        context = FlowRunContext.get()
        futures = {make.submit(i): i for i in range(6)}
        sizes, values, results = [], [], []
        for future, value in completed(futures):
            sizes.append(len(futures))
            values.append(value)
            results.append(future.result())
            drop_cancel_event(future)
        tracked_before = sum(id(r) in context.run_results for r in results)
        downstream = [use.submit(r) for r in results]  # dependency tracking still sees them
        inputs = [d.result() for d in downstream]
        run = Run.__new__(Run)  # release() needs no warehouse
        run.release(*results)
        return {
            "sizes": sizes,
            "values": sorted(values),
            "tracked_before": tracked_before,
            "tracked_after": sum(id(r) in context.run_results for r in results)
            + sum(id(r.shards) in context.run_results for r in results),
            "inputs": inputs,
            "cancel_events": len(context.task_runner._cancel_events),
        }

    out = probe()
    assert out["sizes"] == [5, 4, 3, 2, 1, 0]  # each future leaves the dict as it is yielded
    assert out["values"] == list(range(6))
    assert out["tracked_before"] == 6 and out["tracked_after"] == 0
    assert sorted(out["inputs"]) == [1000 + i for i in range(6)]
    assert out["cancel_events"] == 6  # only the 6 downstream tasks' events are left

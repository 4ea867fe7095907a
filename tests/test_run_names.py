"""What a run says and what it is called: a cached stage is one console line, a scene has one
human name (progress lines, Prefect task runs), every flow run is named and tagged after its
command, preset and warehouse (a γ-sweep run after its γ), and the run-summary artifact holds
every count of the line ``da2 dataset`` ends with. Real Prefect (the session's harness), real
runs of the tiny preset, read back from the Prefect API."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import time
import uuid

import duckdb
import pytest

from da2_tasks.scenes.placement import scene_name
from flows.artifacts import ARTIFACT_KEY, FIGURES
from flows.stage import RunSummary

STAGES = ("ingest", "sample", "label", "payload", "render")  # all cache hits in the re-run


def _until(read, expected: int) -> list:
    """``read()`` once it returns ``expected`` items or more, or after 30 s (the API records
    runs asynchronously)."""
    deadline = time.monotonic() + 30
    while True:
        found = read()
        if len(found) >= expected or time.monotonic() > deadline:
            return found
        time.sleep(0.5)


def _flow_runs(tag: str, expected: int) -> list:
    """The flow runs tagged ``tag``."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterTags

    with get_client(sync_client=True) as client:
        tagged = FlowRunFilter(tags=FlowRunFilterTags(all_=[tag]))
        return _until(lambda: client.read_flow_runs(flow_run_filter=tagged), expected)


def _task_run_names(flow_run_id, expected: int) -> list[str]:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    with get_client(sync_client=True) as client:
        of_run = FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id]))
        return [
            r.name for r in _until(lambda: client.read_task_runs(flow_run_filter=of_run), expected)
        ]


def _artifact(flow_run_id) -> str:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        ArtifactFilter,
        ArtifactFilterFlowRunId,
        ArtifactFilterKey,
    )

    with get_client(sync_client=True) as client:
        artifacts = client.read_artifacts(
            artifact_filter=ArtifactFilter(
                flow_run_id=ArtifactFilterFlowRunId(any_=[flow_run_id]),
                key=ArtifactFilterKey(any_=[ARTIFACT_KEY]),
            )
        )
    assert len(artifacts) == 1, artifacts
    data = artifacts[0].data
    return data if isinstance(data, str) else json.dumps(data)


def _cli(argv: list[str]) -> list[str]:
    """``da2 ARGV`` in this process (its flow runs report to the harness): its stdout lines."""
    from flows.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    lines = out.getvalue().splitlines()
    assert code == 0, lines[-20:]
    return lines


@pytest.fixture(scope="module")
def rerun(tiny_warehouse, tmp_path_factory, prefect_harness):
    """A copy of the tiny warehouse (in a folder no other test names) whose first scene lost
    its ``scene_reach`` shard, re-run by ``da2 dataset``, then ``da2 reach``: (root, the first
    scene's name, every scene's (scene_id, object name, index), the dataset run's lines, the
    reach run's lines)."""
    root = tmp_path_factory.mktemp("names") / f"names-{uuid.uuid4().hex[:8]}"
    shutil.copytree(tiny_warehouse, root)
    with duckdb.connect() as con:
        scenes = con.execute(
            "select s.scene_id, o.source_name, s.scene_index from read_parquet(?) s "
            "join read_parquet(?) o using (object_id) order by s.scene_id",
            [
                str(root / "tables" / "scenes" / "*" / "*.parquet"),
                str(root / "tables" / "objects" / "*" / "*.parquet"),
            ],
        ).fetchall()
    assert len(scenes) == 6, scenes
    scene_id, name, index = scenes[0]
    shutil.rmtree(root / "tables" / "scene_reach" / f"shard={scene_id}")
    dataset = _cli(["dataset", "--preset", "tiny", "--warehouse", str(root)])
    reach = _cli(["reach", "--preset", "tiny", "--warehouse", str(root)])
    return root, scene_name(name, index), scenes, dataset, reach


def test_a_cached_rerun_prints_one_line_per_cached_stage(rerun):
    _, name, _, dataset, reach = rerun
    for stage in STAGES:
        assert dataset.count(f"{stage}: 6 cached") == 1, (stage, dataset)
        assert not [line for line in dataset if line.startswith(f"  {stage} ")], stage
    # the one reach task that ran (its shard was gone) has its line, the scene by its name
    ran = [line for line in dataset if line.startswith("  reach ")]
    assert len(ran) == 1 and re.match(
        rf"  reach +\d/6 +{re.escape(name)} +\d+ of \d+ pairs", ran[0]
    )
    assert dataset.count("reach: 5 cached") == 1
    assert reach[:-1] == ["reach: 6 cached"], reach  # then its summary line


def test_flow_runs_are_named_and_tagged_after_command_preset_and_warehouse(rerun):
    root, _, _, _, _ = rerun
    runs = _flow_runs(f"warehouse:{root.name}", 2)
    named = {run.name: set(run.tags) for run in runs if "gamma-sweep" not in run.name}
    assert named == {
        f"dataset {root.name} (tiny)": {
            "da2",
            "command:dataset",
            f"warehouse:{root.name}",
            "preset:tiny",
        },
        f"reach {root.name} (tiny)": {
            "da2",
            "command:reach",
            f"warehouse:{root.name}",
            "preset:tiny",
        },
    }


def test_scene_task_runs_carry_the_scenes_names(rerun):
    root, _, scenes, _, _ = rerun
    (dataset,) = [
        r for r in _flow_runs(f"warehouse:{root.name}", 2) if r.name.startswith("dataset")
    ]
    names = _task_run_names(dataset.id, 36)
    expected = {scene_name(name, index) for _, name, index in scenes}
    for stage in ("render", "reach"):
        shown = {n.removeprefix(f"{stage}-") for n in names if n.startswith(f"{stage}-")}
        assert shown == expected, (stage, names)


def test_the_run_summary_artifact_holds_every_count_of_the_final_line(rerun):
    root, _, _, dataset, _ = rerun
    (run,) = [r for r in _flow_runs(f"warehouse:{root.name}", 2) if r.name.startswith("dataset")]
    text = _artifact(run.id)
    values = dict(re.findall(r"^\| (.+?) \| ([\d,]+) \|$", text, re.M))
    labels = dict(FIGURES)
    assert set(values) == set(labels.values()), text
    counts = {field: int(values[label].replace(",", "")) for field, label in FIGURES}
    header = re.search(r"^Preset `(\w+)`, limit (\d+); ([\d.]+) s wall time\.$", text, re.M)
    assert header is not None, text
    preset, limit, wall_s = header.group(1), int(header.group(2)), float(header.group(3))
    # the CLI's last line, rebuilt from the artifact alone, is the line the run printed
    line = RunSummary(**counts, limit=limit).line()
    assert dataset[-1].startswith(f"da2 dataset: {line} in "), (line, dataset[-1])
    elapsed = float(re.search(r" in ([\d.]+) s -> ", dataset[-1]).group(1))
    assert preset == "tiny" and 0 < wall_s <= elapsed
    splits = f"splits: {counts['n_train']} train / {counts['n_val']} val / {counts['n_test']} test"
    assert any(line.startswith(splits) for line in dataset), dataset
    assert counts["n_train"] + counts["n_val"] + counts["n_test"] == counts["n_ok"] == 6


def test_the_gamma_sweep_prints_one_line_per_run_and_names_its_runs(rerun):
    root, _, _, _, _ = rerun
    lines = _cli(
        ["stats", "gamma-sweep", "--warehouse", str(root), "--gammas", "0.3", "--sweep-limit", "1"]
    )
    sweep = [line for line in lines if "γ = 0.3:" in line]
    assert len(sweep) == 1 and sweep[0].startswith("  γ = 0.3: 1 objects"), lines
    hidden = ("ingest", "sample", "label", "  ingest", "  sample", "  label")
    assert not [line for line in lines if line.startswith(hidden)], lines
    runs = _flow_runs("gamma:0.3", 1)
    mine = [r for r in runs if f"warehouse:{root.name}" in r.tags]
    assert [r.name for r in mine] == [f"stats gamma-sweep γ=0.3 {root.name} (tiny)"]
    assert {"da2", "command:stats gamma-sweep", "flow:dataset", "preset:tiny"} <= set(mine[0].tags)


def test_the_learning_scene_tasks_take_the_scenes_names(tiny_warehouse, tmp_path):
    """`da2 closed-loop` and `da2 cloud-pairs` name each scene as render and reach do (their
    progress lines, accounts and task runs); a scene without its rows keeps its id."""
    from da2_tasks.store.warehouse import Warehouse
    from flows.select import scene_names, scene_run_name

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    wh = Warehouse(root)
    with wh.connect() as con:
        rows = con.execute(
            "select s.scene_id, o.source_name, s.scene_index "
            "from scenes s join objects o using (object_id) order by 1"
        ).fetchall()
    ids = [scene_id for scene_id, _, _ in rows] + ["missing-000"]
    names = scene_names(wh, ids)
    assert names == {**{s: f"{n} scene {i}" for s, n, i in rows}, "missing-000": "missing-000"}
    first = {"scene_id": ids[0], "name": names[ids[0]]}
    assert scene_run_name("closed-loop")(first) == f"closed-loop-{names[ids[0]]}"
    assert scene_run_name("cloud-pairs")({"scene_id": ids[0]}) == f"cloud-pairs-{ids[0]}"

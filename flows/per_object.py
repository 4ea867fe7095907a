"""One Prefect task per object (``da2 dataset --tasks object``): its stages in order, each
cached under the key its own task would use.

Every task run costs Prefect CPU whatever its kernel does (the flow's submit, the worker's run
context, client and result handling, the server's records): at eight stage tasks per object
(ingest, sample, label, payload, two renders, two reaches) the seven saved here are ~0.7 CPU s
per object with the process runner, a third of the kernels' ~2 CPU s (bench/RESULTS.md). The
task per object runs each stage's own function (the stage task's ``.fn``) and decides its
cache hit the way the stage task does (docs/spec.md §9):

- the key is the stage task's key (``flows.keys``, ``*_key``);
- a hit needs the shards on disk written by that key and undamaged (``outputs_intact``, as the
  stage flow checks before it submits) *and* Prefect's cache record under the key;
- a hit returns the record's result; a miss runs the stage and writes the record, in Prefect's
  result store as the stage task would (``ResultStore.update_for_task``).

So the records are the stage tasks' own: a warehouse built one way is all cache hits the other
way, and both give the same tables (tested). What changes is the UI: one task run per object
(``object-<mesh>``) instead of one per stage; its log names each stage and whether it ran, was
cached or repaired, and its table artifact lists every stage with its state.

A stage that raises is recorded as failed with the object's name and the reason (one line),
the object's later stages are not run, and the task itself completes: the flow accounts every
stage as it would have accounted the stage's task (``RunSummary.task_states``).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from prefect import get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.results import ResultStore, get_result_store

from da2_tasks.config import RunConfig
from da2_tasks.objects import ingest
from da2_tasks.scenes import placement
from da2_tasks.store.refs import LabelResult, ObjectRef, SceneResult
from da2_tasks.store.warehouse import Warehouse
from flows import grasps as grasp_tasks
from flows import keys
from flows import objects as object_tasks
from flows import physics as physics_tasks
from flows import reach as reach_tasks
from flows import scenes as scene_tasks
from flows.keys import outputs_intact, outputs_lost


@dataclass(frozen=True)
class ObjectPlan:
    """What the flow decided for one object before submitting it.

    stages : the stages to run (``flows.pipeline.DEFAULT_STAGES`` or a prefix of them)
    render : whether this machine renders (checked once by the flow) and scenes are asked for
    damaged : the object's paths the run's check of the manifest found damaged
    recorded : the object's paths the manifest records (a recorded file that is gone was lost)
    """

    stages: tuple[str, ...]
    render: bool
    damaged: frozenset[str] = frozenset()
    recorded: frozenset[str] = frozenset()


@dataclass(frozen=True)
class StageRun:
    """One stage of one object, as the stage flow accounts a task run.

    stage : "ingest", "sample", "label", "payload", "render" or "reach"
    what : the name the accounts give the stage's task ("sample stool (ab12…)", "render stool
        scene 0 (ab12…-000)")
    state : "Completed", "Cached" or "Failed"
    message : why it failed ("ValueError: …"), else None
    repaired : it ran because its outputs were damaged or lost (not just another config's)
    result : the stage task's result (None when failed)
    """

    stage: str
    what: str
    state: str
    message: str | None = None
    repaired: bool = False
    result: Any = None


@dataclass
class ObjectRun:
    """Every stage the object's task ran or found cached, in order."""

    source: ingest.SourceMesh
    stages: list[StageRun] = field(default_factory=list)

    def result(self, stage: str) -> Any:
        """The result of the first stage whose name starts with ``stage`` (None: not run)."""
        for run in self.stages:
            if run.stage == stage and run.state != "Failed":
                return run.result
        return None


class _StageFailed(Exception):
    """A stage raised: recorded, and the object's later stages are not run."""


class _Stages:
    """Runs one object's stages, each cached under its own task's key."""

    def __init__(self, wh: Warehouse, plan: ObjectPlan, out: ObjectRun):
        self.wh, self.plan, self.out = wh, plan, out
        self.store = get_result_store()
        self.logger = get_run_logger()

    def run(
        self,
        stage_task,
        what: str,
        key: str,
        call: Callable[[], Any],
        shards: list[tuple[str, str]],
        files: list[str] | None = None,
    ) -> Any:
        """The stage's result: from its cache record when that is a hit, else by ``call()``.

        shards/files : the outputs to check as ``outputs_intact`` does
        """
        stage = what.split(" ", 1)[0]  # every name starts with its stage's ("sample stool (…)")
        store = cast(ResultStore, self.store.update_for_task(stage_task))  # the sync form
        intact = outputs_intact(self.wh, key, shards, files or [], self.plan.damaged)
        if intact:
            try:
                result = store.read(key).result
            except Exception:  # no record, or one cut short: a miss, as for Prefect
                pass
            else:
                self.out.stages.append(StageRun(stage, what, "Cached", result=result))
                self.logger.info("%s: cached", what)
                return result
        plan = self.plan
        repaired = not intact and outputs_lost(
            self.wh, shards, files or [], plan.damaged, plan.recorded
        )
        try:
            result = call()
        except Exception as error:
            message = f"{type(error).__name__}: {error}".splitlines()[0]
            self.out.stages.append(StageRun(stage, what, "Failed", message, repaired))
            self.logger.error("%s: %s", what, message)
            raise _StageFailed from error
        store.write(result, key=key)
        self.out.stages.append(StageRun(stage, what, "Completed", None, repaired, result))
        self.logger.info("%s: %s", what, "repaired" if repaired else "done")
        return result


@task(name="object", cache_policy=NO_CACHE, task_run_name="object-{source.name}")
def build_object(
    source: ingest.SourceMesh, warehouse: str, config: RunConfig, plan: ObjectPlan
) -> ObjectRun:
    """Ingest → sample → label → payload → render k → reach k for one source mesh."""
    out = ObjectRun(source)
    stages = _Stages(Warehouse(Path(warehouse)), plan, out)
    with contextlib.suppress(_StageFailed):  # recorded in ``out``; later stages skipped
        _run_stages(stages, source, warehouse, config, plan)
    _stage_artifact(out)
    return out


def _stage_artifact(out: ObjectRun) -> None:
    """The object's stages as a table on its task run in the UI: one row per stage task the
    stage grain would have run (its name, state, and why it failed)."""
    from prefect.artifacts import create_table_artifact

    rows = [{"stage": s.what, "state": s.state, "failure": s.message or ""} for s in out.stages]
    create_table_artifact(table=rows, description=f"stages of {out.source.rel_path}")


def _run_stages(
    s: _Stages, source: ingest.SourceMesh, warehouse: str, config: RunConfig, plan: ObjectPlan
) -> None:
    wh = s.wh
    object_id = object_tasks.ingest_object_id(source, config)
    mesh = wh.relative(wh.mesh_path(object_id))
    ref: ObjectRef = s.run(
        object_tasks.ingest_object,
        f"ingest {source.rel_path}",
        keys.ingest_key(source, config),
        lambda: object_tasks.ingest_object.fn(source, warehouse, config),
        [("objects", object_id)],
        [mesh] if mesh in plan.recorded else [],
    )
    if ref.status != "ok" or "sample" not in plan.stages:
        return
    name = f"{ref.name} ({ref.object_id})"
    sample = s.run(
        grasp_tasks.sample_object,
        f"sample {name}",
        keys.sample_key(ref, config),
        lambda: grasp_tasks.sample_object.fn(ref, warehouse, config),
        [(t, object_id) for t in grasp_tasks.SAMPLE_TABLES],
    )
    if "label" not in plan.stages:
        return
    label: LabelResult = s.run(
        grasp_tasks.label_object,
        f"label {name}",
        keys.label_key(ref, config),
        lambda: grasp_tasks.label_object.fn(sample, warehouse, config),
        [(t, object_id) for t in grasp_tasks.LABEL_TABLES],
    )
    if not label.n_pairs:
        return
    if "physics" in plan.stages:
        obj = physics_tasks.object_ref(ref)
        s.run(
            physics_tasks.payload_object,
            f"payload {name}",
            keys.payload_key(object_id, warehouse, config),
            lambda: physics_tasks.payload_object.fn(obj, warehouse, config),
            [(physics_tasks.PAYLOAD_TABLE, object_id)],
        )
    if not plan.render:
        return
    scenes: list[SceneResult] = []
    for index in range(config.scenes.scenes_per_object):
        scene_id = placement.scene_id_for(object_id, index)
        cloud = scene_tasks.cloud_relative(scene_id)
        scenes.append(
            s.run(
                scene_tasks.render_scene,
                scene_tasks.scene_what("render", ref, index),
                keys.render_key(ref, index, config),
                functools.partial(scene_tasks.render_scene.fn, label, index, warehouse, config),
                [(t, scene_id) for t in scene_tasks.SCENE_TABLES],
                [cloud] if cloud in plan.recorded else [],
            )
        )
    if "reach" not in plan.stages:
        return
    for scene in scenes:
        if scene.status != "ok":
            continue
        reach_input = {
            "scene_id": scene.scene_id,
            "name": placement.scene_name(ref.name, scene.scene_index),
        }
        s.run(
            reach_tasks.reach_scene,
            scene_tasks.scene_what("reach", ref, scene.scene_index),
            keys.reach_key(scene.scene_id, warehouse, config),
            functools.partial(reach_tasks.reach_scene.fn, reach_input, warehouse, config),
            [("scene_reach", scene.scene_id)],
        )


def object_paths(wh: Warehouse, source: ingest.SourceMesh, config: RunConfig) -> list[str]:
    """Every path the object's stages write (relative): the flow's filter of the manifest and
    the damage it found, so each task gets only its own object's entries."""
    object_id = object_tasks.ingest_object_id(source, config)
    tables = ("objects", *grasp_tasks.SAMPLE_TABLES, *grasp_tasks.LABEL_TABLES, "pair_physics")
    paths = [wh.relative(wh.mesh_path(object_id))]
    paths += [wh.relative(wh.shard_path(t, object_id)) for t in tables]
    scene_tables = (*scene_tasks.SCENE_TABLES, "scene_reach")
    for index in range(config.scenes.scenes_per_object):
        scene_id = placement.scene_id_for(object_id, index)
        paths.append(scene_tasks.cloud_relative(scene_id))
        paths += [wh.relative(wh.shard_path(t, scene_id)) for t in scene_tables]
    return paths

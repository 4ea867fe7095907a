"""The ``dataset`` flow: ingest → sample grasps → label pairs → render scenes, per object.

Reads like the paper's pipeline: each stage is one cached task per object, submitted to a
concurrent task runner (threads by default; processes or a Dask cluster on request). A failure
in one object's task is recorded with the object's name and the run goes on.

    run = _start(...)                      lock held; the damage check of the manifest
    _per_stage(run, sources, stages)       --tasks stage (default):
        refs = _ingest(run, sources)           one ObjectRef per source (ok or rejected)
        labelled = _sample_and_label(run, ok)  grasps, then pairs, per object as each finishes
        _physics, _render, _reach              payload; scenes of the objects with pairs; reach
    _per_object(run, sources, stages)      --tasks object: one task per source, every stage
                                           in it, each cached under its own key (per_object.py)
    _record_run(run, ...)                  supersede old versions, the runs row, the manifest

Memory: the flow process keeps a small record per task (its name and final state in
``RunSummary.task_states``) and the small result records the later stages need (ObjectRef,
LabelResult, SceneResult: ids, counts, shard paths). A future is dropped once its task is
accounted (``flows.stage.completed``), and so are Prefect's own per-task records in this
process: the state copy ``FlowRunContext.run_results`` keeps per result (dependency tracking;
released once the result has been passed to its last downstream task) and the thread runner's
cancel event.

Repair: before each task is submitted, ``flows.keys.outputs_intact`` checks the files it would
write against the manifest and their fingerprints; a task whose outputs are damaged or missing
runs again (``refresh_cache``), every time, and only that task.

The render stage first checks once that this machine can render offscreen. If it cannot, that
is a machine problem, not an object problem: the stage is skipped with one error naming
``PYOPENGL_PLATFORM`` and what to install, counted as one failure (so ``da2 dataset`` exits
non-zero), while the ingest, sample and label results and the ``runs`` row are still written.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger
from prefect.runtime import flow_run

from da2_tasks import __version__
from da2_tasks.config import RunConfig
from da2_tasks.objects import ingest
from da2_tasks.scenes import placement
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.refs import Artefact, LabelResult, ObjectRef, SceneResult
from da2_tasks.store.warehouse import Warehouse, warehouse_lock
from flows import grasps as grasp_tasks
from flows import keys
from flows import objects as object_tasks
from flows import physics as physics_tasks
from flows import reach as reach_tasks
from flows import scenes as scene_tasks
from flows.finish import finish_run
from flows.stage import (
    Run,
    RunSummary,
    completed,
    drop_cancel_event,
    run_in_warehouse,
    storage_of_this_run,
    tag_flow_run,
)

__all__ = ["RunSummary", "dataset_flow", "run_dataset"]

BUILTIN_SET = "builtin"
DEFAULT_STAGES = ("ingest", "sample", "label", "physics", "render", "reach")
TASK_GRAINS = ("stage", "object")  # a Prefect task per (stage, object), or per object


def materialise_builtin(root: Path, per_category: int, seed: int) -> Path:
    """Write the embedded procedural set as PLY files + a ShapeNetSem-style metadata.csv.

    Files are rewritten only when their bytes change, so their hashes (the cache keys) are
    stable across runs.
    """
    from da2_tasks.objects.procedural import builtin_objects, export_bytes

    folder = root / "sources" / BUILTIN_SET
    folder.mkdir(parents=True, exist_ok=True)
    rows = io.StringIO()
    writer = csv.writer(rows, lineterminator="\n")
    writer.writerow(["fullId", "category", "up", "front", "unit"])
    for obj in builtin_objects(per_category, seed):
        data = export_bytes(obj.mesh)
        path = folder / f"{obj.name}.ply"
        if not path.exists() or path.read_bytes() != data:
            atomic_write_bytes(data, path)
        writer.writerow([obj.name, obj.category, "0\\,0\\,1", "0\\,-1\\,0", "1"])
    metadata = rows.getvalue().encode()
    meta_path = folder / ingest.METADATA_FILE
    if not meta_path.exists() or meta_path.read_bytes() != metadata:
        atomic_write_bytes(metadata, meta_path)
    return folder


def code_version() -> str:
    """Package version, every stage's KERNEL_VERSION, and the git commit when known."""
    import subprocess

    from da2_tasks.versions import kernel_versions

    kernels = " ".join(f"{module}={version}" for module, version in kernel_versions().items())
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{__version__} {kernels}" + (f" git={commit}" if commit else "")


@dataclass
class _Run(Run):
    """What the stages of one dataset run share: the accounts, the config, and the files its
    tasks wrote (recorded in the manifest as each stage ends)."""

    config: RunConfig = field(default_factory=RunConfig)
    written: list[Artefact] = field(default_factory=list)
    started: dt.datetime = field(default_factory=lambda: dt.datetime.now(dt.UTC))

    def submit(self, task, key: str, shards, files, *args, **kwargs):
        """Submit a stage task of this run (its warehouse and config), fresh (``Run.fresh``)."""
        kwargs.setdefault("config", self.config)
        return super().submit(task, key, shards, files, *args, **kwargs)

    def record(self, what: str, state: str, failure: str | None, result=None) -> None:
        """``Run.record``, and the files a successful task's result names go to the manifest."""
        super().record(what, state, failure, result)
        if failure is None:
            shards = result["shards"] if isinstance(result, dict) else result.shards
            self.written.extend(
                s if isinstance(s, Artefact) else self.wh.artefact(s) for s in shards
            )

    def save_manifest(self, removed=()) -> None:
        self.manifest = self.wh.update_manifest(self.written, removed)
        self.written = []


def _in_manifest(run: _Run, path: str) -> list[str]:
    return [path] if path in run.manifest else []


def _start(warehouse: str, config: RunConfig, repair: bool = False) -> _Run:
    """Open the warehouse and check the files the manifest records (``check_manifest``: present,
    right size, readable footer, and the content of those changed since; with ``repair``, of
    all): what it finds damaged is repaired by re-running its task."""
    wh = Warehouse(Path(warehouse)).init()
    if storage_of_this_run() != wh.cache_dir.resolve():
        raise RuntimeError(
            "run the dataset flow through flows.pipeline.run_dataset (it points "
            "Prefect's result storage at the warehouse's cache)"
        )
    tag_flow_run()
    run = _Run(
        wh=wh,
        config=config,
        summary=RunSummary(run_id=str(flow_run.id or "local"), stage="dataset", limit=config.limit),
        logger=get_run_logger(),
    )
    problems = run.check_files(repair)
    if problems:
        first = next(iter(sorted(problems.items())))
        run.progress(
            f"verify: {len(problems)} damaged or missing files (e.g. {first[0]}: {first[1]}); "
            "their tasks run again"
        )
    return run


def _discover(run: _Run, meshes: str | None) -> tuple[list[ingest.SourceMesh], list]:
    """(sources to ingest, paths that become rejected rows), --limit applied to the sources."""
    config = run.config
    if meshes is None:
        folder = materialise_builtin(run.wh.root, config.builtin_per_category, config.builtin_seed)
        found = ingest.discover(folder, config.ingest.default_up, BUILTIN_SET)
    else:
        found = ingest.discover(Path(meshes), config.ingest.default_up)
    sources = found.sources
    run.summary.n_found = len(sources)
    if config.limit is not None:
        sources = sources[: config.limit]
    sources, unreadable = ingest.hash_sources(sources)
    sources, duplicates = ingest.unique_sources(sources)
    run.summary.n_duplicates = len(duplicates)
    limited = (
        f" (of {run.summary.n_found}; limit {config.limit})"
        if config.limit is not None and run.summary.n_found > config.limit
        else ""
    )
    run.progress(f"ingest: {len(sources)} source meshes{limited}")
    return sources, [*found.problems, *unreadable, *duplicates]


def _record_problems(run: _Run, problems) -> list[dict]:
    """A rejected ``objects`` row per path that could not be ingested (no task: no kernel)."""
    current = []
    for problem in problems:
        row = ingest.problem_row(problem, run.config.seed)
        path = run.wh.write("objects", row["object_id"], {k: [v] for k, v in row.items()})
        run.written.append(run.wh.artefact(path))
        run.summary.rejected.append(f"{problem.rel_path}: {problem.reason}")
        current.append(row)
    return current


def _ingest(run: _Run, sources: list[ingest.SourceMesh]) -> tuple[list[ObjectRef], list[dict]]:
    """One ingest task per source; the ok ObjectRefs and (source_set, path, id) of each row."""
    task, config, wh = object_tasks.ingest_object, run.config, run.wh
    futures = {}
    for source in sources:
        object_id = object_tasks.ingest_object_id(source, config)
        shards = [("objects", object_id)]
        files = _in_manifest(run, wh.relative(wh.mesh_path(object_id)))
        fingerprint = keys.ingest_key(source, config)
        futures[run.submit(task, fingerprint, shards, files, source)] = source
    ok, current = [], []
    for count, source, ref in run.finished(futures, lambda s: f"ingest {s.rel_path}"):
        current.append(
            {
                "source_set": source.source_set,
                "source_path": source.rel_path,
                "object_id": ref.object_id,
            }
        )
        _note_ingest(run, count, source, ref)
        if ref.status == "ok":
            ok.append(ref)  # released once its sample task is submitted
        else:
            run.release(ref)
    ok.sort(key=lambda r: r.name)
    return ok, current


def _sample_and_label(run: _Run, ok: list[ObjectRef], stages) -> list[LabelResult]:
    """Sample each object's grasps, then label its pairs as soon as its sampling is done."""
    if "sample" not in stages:
        return []
    config = run.config
    sample, label = grasp_tasks.sample_object, grasp_tasks.label_object
    samples = {}
    for ref in ok:
        shards = [(t, ref.object_id) for t in grasp_tasks.SAMPLE_TABLES]
        fingerprint = keys.sample_key(ref, config)
        samples[run.submit(sample, fingerprint, shards, [], ref)] = ref
        run.release(ref)
    labels = {}
    for count, ref, result in run.finished(samples, lambda r: f"sample {r.name} ({r.object_id})"):
        _note_sample(run, count, result)
        if "label" in stages:
            shards = [(t, ref.object_id) for t in grasp_tasks.LABEL_TABLES]
            fingerprint = keys.label_key(ref, config)
            labels[run.submit(label, fingerprint, shards, [], result)] = ref
        run.release(result)
    labelled = []
    for count, _, result in run.finished(labels, lambda r: f"label {r.name} ({r.object_id})"):
        _note_label(run, count, result)
        labelled.append(result)
        if "render" not in stages:  # the render tasks are its last users
            run.release(result)
    return labelled


def _per_stage(run: _Run, sources: list[ingest.SourceMesh], stages) -> tuple[list[dict], int]:
    """``--tasks stage``: each stage's tasks, one per object (or scene), stage after stage.
    Returns the (source_set, path, id) rows of the sources ingested and how many are 'ok'."""
    ok, ingested = _ingest(run, sources)
    run.save_manifest()
    labelled = _sample_and_label(run, ok, stages)
    if "physics" in stages:
        _physics(run, labelled)
    run.save_manifest()
    if "render" in stages:
        scenes = _render(run, labelled)
        if "reach" in stages:
            _reach(run, scenes)
    return ingested, len(ok)


def _per_object(run: _Run, sources: list[ingest.SourceMesh], stages) -> tuple[list[dict], int]:
    """``--tasks object``: one task per source running all its stages (``flows.per_object``);
    each stage is accounted as its own task would be. Returns the (source_set, path, id) rows
    of the sources ingested and how many are 'ok'."""
    from flows.per_object import ObjectPlan, build_object, object_paths

    config, wh = run.config, run.wh
    render = "render" in stages and config.scenes.scenes_per_object > 0 and _render_available(run)
    futures = {}
    for source in sources:
        paths = object_paths(wh, source, config)
        plan = ObjectPlan(
            stages=tuple(stages),
            render=render,
            damaged=frozenset(p for p in paths if p in run.damaged),
            recorded=frozenset(p for p in paths if p in run.manifest),
        )
        future = build_object.submit(source, str(wh.root), config, plan)
        futures[future] = source
    current, total, n_ok = [], len(futures), 0
    for done, (future, source) in enumerate(completed(futures), 1):
        future.wait()
        state = future.state
        if state.is_failed() or state.is_crashed():  # the worker died: every stage is lost
            run.record(f"object {source.rel_path}", state.name, state.message or state.name)
            continue
        out = future.result()
        drop_cancel_event(future)
        ref = _account_stages(run, out, f"{done:>3}/{total}")
        if ref is not None:
            n_ok += ref.status == "ok"
            current.append(
                {
                    "source_set": source.source_set,
                    "source_path": source.rel_path,
                    "object_id": ref.object_id,
                }
            )
        run.release(out)
    run.say_cached()  # each stage's cache hits: one line
    return current, n_ok


def _account_stages(run: _Run, out, count: str) -> ObjectRef | None:
    """Account each stage of one object's task as the stage flow accounts a task run; returns
    the object's ObjectRef (None: its ingest failed)."""
    for stage in out.stages:
        run.summary.n_repaired += stage.repaired
        run.record(stage.what, stage.state, stage.message, stage.result)
        if stage.state == "Failed":
            continue
        if stage.stage == "ingest":
            _note_ingest(run, count, out.source, stage.result)
        else:
            _NOTES[stage.stage](run, count, stage.result)
    return out.result("ingest")


# The summary counts and the progress line of each stage's result, whichever grain ran it.


def _note_ingest(run: _Run, count: str, source: ingest.SourceMesh, ref: ObjectRef) -> None:
    verdict = "ok" if ref.status == "ok" else f"rejected: {ref.reason}"
    run.progress(f"  ingest {count}  {source.rel_path:<28} {verdict}", "ingest")
    if ref.status != "ok":
        run.summary.rejected.append(f"{source.rel_path}: {ref.reason}")


def _note_sample(run: _Run, count: str, result) -> None:
    run.summary.n_grasps += result.n_grasps
    run.progress(f"  sample {count}  {result.obj.name:<28} {result.n_grasps:>5} grasps", "sample")


def _note_label(run: _Run, count: str, result: LabelResult) -> None:
    run.summary.n_pairs += result.n_pairs
    why = f"  ({result.pair_reason or result.grasp_reason})" if result.n_pairs == 0 else ""
    run.progress(
        f"  label  {count}  {result.obj.name:<28} {result.n_grasps:>5} grasps "
        f"{result.n_pairs:>5} pairs{why}",
        "label",
    )


def _note_payload(run: _Run, count: str, out: dict) -> None:
    run.summary.n_payload_ok += out["n_payload_ok"]
    run.progress(
        f"  payload {count} {out['name']:<28} {out['n_payload_ok']:>5} of "
        f"{out['n_pairs']} pairs hold {run.config.physics.payload_kg:g} kg",
        "payload",
    )


def _note_render(run: _Run, count: str, scene: SceneResult) -> None:
    summary = run.summary
    if scene.status != "ok":
        summary.n_scenes_skipped += 1
        summary.rejected.append(f"scene {scene.scene_id}: {scene.reason}")
        return
    summary.n_scenes += 1
    summary.n_visible += scene.n_visible
    summary.n_usable += scene.n_usable
    name = placement.scene_name(scene.obj.name, scene.scene_index)
    run.progress(
        f"  render {count}  {name:<28} {scene.n_points:>7} points, "
        f"{scene.n_visible:>4}/{scene.n_pairs} pairs visible, {scene.n_usable} usable",
        "render",
    )


def _note_reach(run: _Run, count: str, out: dict) -> None:
    run.summary.n_reachable += out["n_reachable"]
    run.progress(
        f"  reach  {count}  {reach_tasks.scene_of(out):<28} {out['n_reachable']:>5} of "
        f"{out['n_pairs']} pairs reachable ({run.config.reach.setup})",
        "reach",
    )


_NOTES: dict[str, Callable[[_Run, str, Any], None]] = {
    "sample": _note_sample,
    "label": _note_label,
    "payload": _note_payload,
    "render": _note_render,
    "reach": _note_reach,
}


def _physics(run: _Run, labelled: list[LabelResult]) -> None:
    """The force-optimised payload of every labelled object's pairs (``pair_physics``)."""
    futures = {}
    for result in labelled:
        if result.n_pairs:
            futures[physics_tasks.submit_payload(run, result.obj, run.config)] = result.obj
    for count, _, out in run.finished(futures, lambda r: f"payload {r.name} ({r.object_id})"):
        run.release(out)
        _note_payload(run, count, out)


def _reach(run: _Run, scenes: list[SceneResult]) -> None:
    """Dual-arm reachability of every pair of every rendered scene (``scene_reach``)."""
    futures = {}
    for scene in scenes:
        name = placement.scene_name(scene.obj.name, scene.scene_index)
        futures[reach_tasks.submit_reach(run, scene.scene_id, run.config, name)] = scene
        run.release(scene)
    for count, _, out in run.finished(
        futures, lambda s: scene_tasks.scene_what("reach", s.obj, s.scene_index)
    ):
        run.release(out)
        _note_reach(run, count, out)


def _render(run: _Run, labelled: list[LabelResult]) -> list[SceneResult]:
    """``scenes_per_object`` render tasks per object with pairs (if this machine can render);
    returns the scenes rendered (status 'ok')."""
    config = run.config
    rendered: list[SceneResult] = []
    if config.scenes.scenes_per_object <= 0 or not _render_available(run):
        run.release(*labelled)
        return rendered
    futures = {}
    for result in sorted(labelled, key=lambda r: r.obj.name):
        if result.n_pairs == 0:
            run.release(result)
            continue
        for index in range(config.scenes.scenes_per_object):
            scene_id = placement.scene_id_for(result.obj.object_id, index)
            shards = [(t, scene_id) for t in scene_tasks.SCENE_TABLES]
            files = _in_manifest(run, scene_tasks.cloud_relative(scene_id))
            fingerprint = keys.render_key(result.obj, index, config)
            task = scene_tasks.render_scene
            futures[run.submit(task, fingerprint, shards, files, result, index)] = (
                result.obj,
                index,
            )
        run.release(result)
    for count, _, scene in run.finished(
        futures, lambda key: scene_tasks.scene_what("render", *key)
    ):
        _note_render(run, count, scene)
        if scene.status == "ok":
            rendered.append(scene)
        else:
            run.release(scene)
    return rendered


def _splits(run: _Run) -> None:
    """The seeded by-object train/val/test split of the 'ok' objects (``splits``): from then on
    ``pair_scores`` takes its σ_m normaliser and class thresholds from the training split."""
    from flows.learning import SPLIT_SET, LearningInputError, update_splits

    try:
        result = update_splits(run.wh.root, run.config.splits)
    except LearningInputError as error:
        run.progress(f"splits: none written ({error})")
        return
    if result["written"]:
        run.written.append(run.wh.artefact(run.wh.shard_path("splits", SPLIT_SET)))
    counts = result["counts"]
    summary = run.summary
    summary.n_train, summary.n_val, summary.n_test = (counts[s] for s in ("train", "val", "test"))
    run.progress(
        f"splits: {counts['train']} train / {counts['val']} val / {counts['test']} test objects"
    )


def _render_available(run: _Run) -> bool:
    """Can this machine render? If not: one error, one failure, and the stage is skipped."""
    from da2_tasks.scenes.render import RenderUnavailable, check_gl

    try:
        check_gl(run.config.scenes.platform)
    except RenderUnavailable as error:
        run.fail(f"render stage skipped: {error}")
        return False
    return True


def _supersede_older_versions(run: _Run, current: list[dict]) -> list[str]:
    """Objects of an earlier run made from the same source file (same source set and path)
    under other parameters — another seed, ingest config or normalisation code — are
    superseded by this run's version: their shards move out of the views' sight. Returns the
    relative paths (folders or files) that moved."""
    if not current:
        return []
    import pyarrow as pa

    wh = run.wh
    table = pa.table(
        {k: [r[k] for r in current] for k in ("source_set", "source_path", "object_id")}
    )
    with wh.connect() as con:
        con.register("current_sources", table)
        rows = con.sql(
            "select distinct o.object_id from objects o join current_sources c "
            "using (source_set, source_path) where o.object_id not in "
            "(select object_id from current_sources)"
        ).fetchall()
    stale = {row[0] for row in rows}
    label = run.summary.run_id
    moved = wh.supersede(stale, label)
    if stale:
        run.logger.info("%d older object versions moved to superseded/%s", len(stale), label)
    base = wh.root / "superseded" / label
    return [target.relative_to(base).as_posix() for target in moved]


def _record_run(run: _Run, current: list[dict], preset: str, meshes: str | None) -> None:
    """Supersede older versions, write the ``runs`` row and the manifest."""
    summary, wh = run.summary, run.wh
    moved = _supersede_older_versions(run, current)
    removed = [
        path for path in run.manifest if any(path == m or path.startswith(m + "/") for m in moved)
    ]
    finished = dt.datetime.now(dt.UTC)
    row = {
        "run_id": [summary.run_id],
        "config_hash": [run.config.config_hash],
        "code_version": [code_version()],
        "seed": [run.config.seed],
        "preset": [preset],
        "meshes": [meshes or BUILTIN_SET],
        "started_at": [run.started],
        "finished_at": [finished],
        "n_objects": [summary.n_objects],
        "n_ok": [summary.n_ok],
        "n_rejected": [summary.n_rejected],
        "n_tasks": [summary.n_tasks],
        "n_executed": [summary.n_executed],
        "n_failed": [summary.n_failed],
        "config_json": [json.dumps(run.config.to_dict(), sort_keys=True)],
    }
    run.written.append(wh.artefact(wh.write("runs", summary.run_id, row)))
    run.save_manifest(removed)  # then finish_run: dataset version, compaction, da2.duckdb


@flow(name="dataset")
def dataset_flow(
    warehouse: str,
    config: dict,
    meshes: str | None = None,
    preset: str = "default",
    stages: tuple[str, ...] = DEFAULT_STAGES,
    tasks: str = "stage",
    repair: bool = False,
) -> dict:
    """Build (or refresh) the warehouse from a meshes folder, or the embedded set.

    warehouse : warehouse folder
    config : RunConfig as a dict (``RunConfig.to_dict()``); its hash goes into every cache key
    meshes : folder of OBJ/STL/PLY/OFF/GLB files (ShapeNetSem layout honoured); None = builtin
    tasks : "stage" — a task per stage and object; "object" — a task per object running its
        stages, each cached under its stage task's key (``flows.per_object``): same tables,
        same cache records, an eighth of the task runs
    repair : hash every recorded file first (``check_manifest(full=True)``), not only the
        files changed since the manifest was written
    """
    if tasks not in TASK_GRAINS:
        raise ValueError(f"tasks must be one of {', '.join(TASK_GRAINS)}, not {tasks!r}")
    from da2_tasks.config import load_config_dict

    run = _start(warehouse, load_config_dict(config), repair)  # run_dataset holds the lock
    sources, problems = _discover(run, meshes)
    current = _record_problems(run, problems)
    by_grain = _per_object if tasks == "object" else _per_stage
    ingested, run.summary.n_ok = by_grain(run, sources, stages)
    current += ingested
    run.summary.n_objects = len(current)
    run.summary.n_rejected = run.summary.n_objects - run.summary.n_ok
    if run.summary.n_ok:
        _splits(run)
    _record_run(run, current, preset, meshes)
    run.summary.preset = preset
    run.summary.wall_s = round((dt.datetime.now(dt.UTC) - run.started).total_seconds(), 1)
    run.logger.info("%s", run.summary.line())
    ids = [r["object_id"] for r in current]  # the dataset as of this run (dataset_versions)
    summary = run.summary.as_dict()
    finish_run(run.wh, summary, ids, run.config, run.logger)  # + the UI artifact
    return summary


def run_dataset(
    warehouse: Path,
    config: RunConfig,
    meshes: Path | None = None,
    preset: str = "default",
    task_runner=None,
    stages: tuple[str, ...] = DEFAULT_STAGES,
    wait_s: float | None = None,
    notify: Callable[[str], None] | None = None,
    tasks: str = "stage",
    repair: bool = False,
    echo: bool = True,
) -> dict:
    """Run the dataset flow with Prefect's result storage (the cache) inside the warehouse.

    Task results live in ``<warehouse>/cache``: deleting the warehouse deletes its cache, and
    two warehouses never share cache records. The run holds the warehouse lock
    (``warehouse_lock``): a second run on the same warehouse waits for it, at most ``wait_s``
    seconds (None: as long as it takes), then raises ``WarehouseLocked``. Without a Prefect API
    (``PREFECT_API_URL``) a temporary server is started for the run and dies with this process
    (``flows.server``); runs of this warehouse left 'Running' by a killed process are marked
    crashed first. ``notify`` gets one-line messages (waiting for the lock, starting the
    server, runs marked crashed). ``tasks``: "stage" or "object", the task grain;
    ``repair``: hash every recorded file first (``dataset_flow``); ``echo``: print the
    progress lines (False: the run's log only).
    """
    root = Path(warehouse).resolve()

    def mark_crashed(wh: Warehouse) -> None:
        from flows.server import mark_crashed_runs

        crashed = mark_crashed_runs(str(wh.root))
        if crashed and notify is not None:
            runs = "1 earlier run" if len(crashed) == 1 else f"{len(crashed)} earlier runs"
            notify(f"{runs} of this warehouse had been killed: marked crashed in Prefect")

    with warehouse_lock(root, wait_s, notify):
        return run_in_warehouse(
            dataset_flow,
            root,
            task_runner,
            notify,
            on_api=mark_crashed,
            record=False,  # the flow records its own files under the lock held here
            echo=echo,
            config=config.to_dict(),
            meshes=str(Path(meshes).resolve()) if meshes else None,
            preset=preset,
            stages=stages,
            tasks=tasks,
            repair=repair,
        )

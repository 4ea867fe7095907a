"""The ``dataset`` flow: ingest → sample grasps → label pairs → render scenes, per object.

Reads like the paper's pipeline: each stage is one cached task per object, submitted to a
concurrent task runner (threads by default; processes or a Dask cluster on request). A failure
in one object's task is recorded with the object's name and the run goes on.

The render stage (one task per scene, ``scenes_per_object`` per object with pairs) first checks
once that this machine can render offscreen. If it cannot, that is a machine problem, not an
object problem: the stage is skipped with one error naming ``PYOPENGL_PLATFORM`` and what to
install, counted as one failure (so ``da2 dataset`` exits non-zero), while the ingest, sample
and label results and the ``runs`` row are still written.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from prefect import flow, get_run_logger
from prefect.futures import as_completed
from prefect.runtime import flow_run
from prefect.settings import PREFECT_LOCAL_STORAGE_PATH, temporary_settings

from da2_tasks import __version__
from da2_tasks.config import RunConfig
from da2_tasks.objects import ingest
from da2_tasks.store.warehouse import Warehouse, atomic_write_bytes, remove_abandoned_temp_files
from flows import grasps as grasp_tasks
from flows import objects as object_tasks
from flows import scenes as scene_tasks

BUILTIN_SET = "builtin"
DEFAULT_STAGES = ("ingest", "sample", "label", "render")


@dataclass
class RunSummary:
    run_id: str
    n_objects: int = 0
    n_ok: int = 0
    n_rejected: int = 0
    n_tasks: int = 0
    n_executed: int = 0
    n_failed: int = 0
    n_grasps: int = 0
    n_pairs: int = 0
    n_scenes: int = 0  # scenes rendered (status 'ok')
    n_scenes_skipped: int = 0  # scenes of objects without a usable stable pose
    n_visible: int = 0  # (scene, pair) rows visible in both closing volumes
    n_usable: int = 0  # ... and free of the table
    failures: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    task_states: list[tuple[str, str]] = field(default_factory=list)  # (task run name, state)

    def line(self) -> str:
        cached = self.n_tasks - self.n_executed
        return (
            f"{self.n_objects} objects: {self.n_ok} ok, {self.n_rejected} rejected; "
            f"{self.n_grasps} grasps, {self.n_pairs} pairs; "
            f"{self.n_scenes} scenes ({self.n_scenes_skipped} skipped), "
            f"{self.n_visible} visible / {self.n_usable} usable scene pairs; "
            f"{self.n_tasks} tasks ({self.n_executed} executed, {cached} cached, "
            f"{self.n_failed} failed)"
        )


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


def _unique_sources(sources: list[ingest.SourceMesh]):
    """Sources with distinct content: two files of equal bytes and up-vector are one object
    (SPEC §3: identity is content, never the name), ingested once under the first path."""
    first: dict[tuple, ingest.SourceMesh] = {}
    unique, duplicates = [], []
    for source in map(ingest.hashed, sources):  # each file read once here
        identity = (source.sha256, source.up)
        if identity in first:
            duplicates.append(
                f"{source.rel_path}: same content as {first[identity].rel_path}, ingested once"
            )
            continue
        first[identity] = source
        unique.append(source)
    return unique, duplicates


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


def _supersede_older_versions(wh: Warehouse, ingested: list[dict], run_id: str) -> set[str]:
    """Objects of an earlier run made from the same source file (same source set and path)
    under other parameters — another seed, ingest config or normalisation code — are
    superseded by this run's version: their shards move out of the views' sight."""
    if not ingested:
        return set()
    import pyarrow as pa

    current = pa.table(
        {
            "source_set": [r["source_set"] for r in ingested],
            "source_path": [r["source_path"] for r in ingested],
            "object_id": [r["object_id"] for r in ingested],
        }
    )
    con = wh.connect()
    con.register("current_sources", current)
    rows = con.sql(
        "select distinct o.object_id from objects o join current_sources c "
        "using (source_set, source_path) where o.object_id not in "
        "(select object_id from current_sources)"
    ).fetchall()
    con.close()
    stale = {row[0] for row in rows}
    wh.supersede(stale, run_id)
    return stale


def _progress(logger, line: str) -> None:
    """A progress line on the console (the CLI's) and in the run's log (the UI's)."""
    print(line, flush=True)
    logger.info("%s", line.strip())


@flow(name="dataset")
def dataset_flow(
    warehouse: str,
    config: dict,
    meshes: str | None = None,
    preset: str = "default",
    stages: tuple[str, ...] = DEFAULT_STAGES,
) -> dict:
    """Build (or refresh) the warehouse from a meshes folder, or the embedded set.

    warehouse : warehouse folder
    config : RunConfig as a dict (``RunConfig.to_dict()``); its hash goes into every cache key
    meshes : folder of OBJ/STL/PLY/OFF/GLB files (ShapeNetSem layout honoured); None = builtin
    """
    from da2_tasks.config import load_config_dict

    logger = get_run_logger()
    run_config: RunConfig = load_config_dict(config)
    started = dt.datetime.now(dt.UTC)
    wh = Warehouse(Path(warehouse)).init()
    summary = RunSummary(run_id=str(flow_run.id or "local"))

    if meshes is None:
        folder = materialise_builtin(
            wh.root, run_config.builtin_per_category, run_config.builtin_seed
        )
        sources = ingest.discover_sources(folder, run_config.ingest.default_up, BUILTIN_SET)
    else:
        sources = ingest.discover_sources(Path(meshes), run_config.ingest.default_up)
    if run_config.limit is not None:
        sources = sources[: run_config.limit]
    summary.n_objects = len(sources)
    sources, duplicates = _unique_sources(sources)
    summary.rejected.extend(duplicates)
    logger.info("%d source meshes", len(sources))

    def account(future, what: str):
        """Record a finished task's state; return its result or None if it failed."""
        future.wait()  # as_completed can yield before the future's state is final
        state = future.state
        summary.n_tasks += 1
        summary.task_states.append((what, state.name))
        if state.is_failed() or state.is_crashed():
            summary.n_failed += 1
            message = f"{what}: {state.message or state.name}"
            summary.failures.append(message)
            logger.error("%s", message)
            return None
        if state.name != "Cached":
            summary.n_executed += 1
        result = future.result()
        missing = [p for p in result.get("shards", []) if not Path(p).exists()]
        if missing:  # a mesh or cloud deleted by hand (Parquet shards are guarded by the key)
            summary.n_failed += 1
            message = (
                f"{what}: cached result names files that no longer exist ({missing[0]}); "
                "run again with PREFECT_TASKS_REFRESH_CACHE=true"
            )
            summary.failures.append(message)
            logger.error("%s", message)
            return None
        return result

    if Path(PREFECT_LOCAL_STORAGE_PATH.value()).resolve() != wh.cache_dir.resolve():
        raise RuntimeError(
            "run the dataset flow through flows.pipeline.run_dataset (it points "
            "Prefect's result storage at the warehouse's cache)"
        )
    ingest_task = object_tasks.ingest_object
    sample_task, label_task = grasp_tasks.sample_object, grasp_tasks.label_object
    render_task = scene_tasks.render_scene
    ingest_futures = [ingest_task.submit(s, warehouse, run_config) for s in sources]
    ok, ingested = [], []
    for source, future in zip(sources, ingest_futures):
        future.wait()
        result = account(future, f"ingest {source.rel_path}")
        if result is None:
            continue
        ingested.append(
            {
                "source_set": source.source_set,
                "source_path": source.rel_path,
                "object_id": result["object_id"],
            }
        )
        if result["status"] == "ok":
            ok.append(result)
        else:
            summary.rejected.append(f"{source.rel_path}: {result['reason']}")
    summary.n_ok = len(ok)
    summary.n_rejected = summary.n_objects - summary.n_ok - summary.n_failed

    if "sample" in stages:
        sample_futures = {sample_task.submit(o, warehouse, run_config): o for o in ok}
        label_futures = {}
        for future in as_completed(list(sample_futures)):
            obj = sample_futures[future]
            result = account(future, f"sample {obj['name']} ({obj['object_id']})")
            if result is None:
                continue
            summary.n_grasps += result["n_grasps"]
            if "label" in stages:
                label_futures[label_task.submit(result, warehouse, run_config)] = obj
        render_ok = (
            "render" in stages
            and run_config.scenes.scenes_per_object > 0
            and _render_available(run_config, summary, logger)
        )
        render_futures = {}
        for future in as_completed(list(label_futures)):
            obj = label_futures[future]
            result = account(future, f"label {obj['name']} ({obj['object_id']})")
            if result is not None:
                summary.n_pairs += result["n_pairs"]
                _progress(
                    logger,
                    f"  {obj['name']:<24} {result['n_grasps']:>5} grasps "
                    f"{result['n_pairs']:>5} pairs"
                    + (
                        f"  ({result['pair_reason'] or result['grasp_reason']})"
                        if result["n_pairs"] == 0
                        else ""
                    ),
                )
                if render_ok and result["n_pairs"] > 0:
                    for index in range(run_config.scenes.scenes_per_object):
                        render_futures[render_task.submit(result, index, warehouse, run_config)] = (
                            obj,
                            index,
                        )
        for future in as_completed(list(render_futures)):
            obj, index = render_futures[future]
            result = account(future, f"render {obj['name']} #{index} ({obj['object_id']})")
            if result is None:
                continue
            if result["status"] == "ok":
                summary.n_scenes += 1
                summary.n_visible += result["n_visible"]
                summary.n_usable += result["n_usable"]
                _progress(
                    logger,
                    f"  {obj['name']:<24} scene {index}: {result['n_points']:>7} points, "
                    f"{result['n_visible']:>4}/{result['n_pairs']} pairs visible, "
                    f"{result['n_usable']} usable",
                )
            else:
                summary.n_scenes_skipped += 1
                summary.rejected.append(f"scene {result['scene_id']}: {result['reason']}")

    superseded = _supersede_older_versions(wh, ingested, summary.run_id)
    if superseded:
        logger.info(
            "%d older object versions moved to superseded/%s", len(superseded), summary.run_id
        )

    finished = dt.datetime.now(dt.UTC)
    wh.write(
        "runs",
        summary.run_id,
        {
            "run_id": [summary.run_id],
            "config_hash": [run_config.config_hash],
            "code_version": [code_version()],
            "seed": [run_config.seed],
            "preset": [preset],
            "meshes": [meshes or BUILTIN_SET],
            "started_at": [started],
            "finished_at": [finished],
            "n_objects": [summary.n_objects],
            "n_ok": [summary.n_ok],
            "n_rejected": [summary.n_rejected],
            "n_tasks": [summary.n_tasks],
            "n_executed": [summary.n_executed],
            "n_failed": [summary.n_failed],
            "config_json": [json.dumps(run_config.to_dict(), sort_keys=True)],
        },
    )
    wh.write_duckdb_file()
    logger.info("%s", summary.line())
    return summary.__dict__


def _render_available(run_config: RunConfig, summary: RunSummary, logger) -> bool:
    """Can this machine render? If not: one error, one failure, and the stage is skipped."""
    from da2_tasks.scenes.render import RenderUnavailable, check_gl

    try:
        check_gl(run_config.scenes.platform)
    except RenderUnavailable as error:
        message = f"render stage skipped: {error}"
        summary.n_failed += 1
        summary.failures.append(message)
        logger.error("%s", message)
        return False
    return True


def run_dataset(
    warehouse: Path,
    config: RunConfig,
    meshes: Path | None = None,
    preset: str = "default",
    task_runner=None,
    stages: tuple[str, ...] = DEFAULT_STAGES,
) -> dict:
    """Run the dataset flow with Prefect's result storage (the cache) inside the warehouse.

    Task results live in ``<warehouse>/cache``: deleting the warehouse deletes its cache, and
    two warehouses never share cache records.
    """
    import os

    wh = Warehouse(Path(warehouse).resolve()).init()
    remove_abandoned_temp_files(wh.root)  # left by a run killed mid-write
    os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(wh.cache_dir)  # for process/Dask workers
    flow_fn = (
        dataset_flow if task_runner is None else dataset_flow.with_options(task_runner=task_runner)
    )
    with temporary_settings(updates={PREFECT_LOCAL_STORAGE_PATH: str(wh.cache_dir)}):
        return flow_fn(
            warehouse=str(wh.root),
            config=config.to_dict(),
            meshes=str(Path(meshes).resolve()) if meshes else None,
            preset=preset,
            stages=stages,
        )

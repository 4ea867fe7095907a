"""Selection on rendered scenes: export a scene's camera cloud, and the closed-loop check.

``export_scene_cloud`` re-renders a stored scene's camera-1 depth (object + table) from the
warehouse (the ``scenes`` row's poses and intrinsics, the normalised mesh) and back-projects it
into that camera's frame: what a depth camera would give. The stored ``clouds/<scene_id>.npz``
hold only object points in the world frame.

``closed_loop`` (a Prefect flow, one task per scene) runs selection on each test scene's
exported cloud alone — the model (when a checkpoint is given), analytic-from-cloud and a random
feasible pair — maps the chosen pairs through the true pose into the object frame, tests them
on the mesh with the grasp stage's exact checks and writes one ``selection_checks`` shard per
scene (key ``scene_id``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from prefect import flow, task

from da2_tasks.config import RunConfig, SelectConfig
from da2_tasks.scenes.cameras import Intrinsics
from da2_tasks.store.warehouse import Warehouse
from flows import keys


class SceneUnavailable(ValueError):
    """A scene that cannot be exported (unknown, skipped); the message is one line."""


@dataclass(frozen=True)
class SceneRow:
    """A rendered scene's ``scenes`` row: poses (4, 4) [m], intrinsics, depth noise [m];
    ``pose_world_camera2`` None when the row has no second camera."""

    scene_id: str
    object_id: str
    pose_world_object: np.ndarray
    pose_world_camera1: np.ndarray
    intrinsics: Intrinsics
    depth_noise_m: float
    pose_world_camera2: np.ndarray | None = None


def read_scene(wh: Warehouse, scene_id: str) -> SceneRow:
    """The ``scenes`` row of a rendered scene. Raises SceneUnavailable."""
    with wh.connect() as con:
        rows = con.execute(
            "select object_id, status, reason, T_world_object, T_world_camera1, intrinsics, "
            "depth_noise_m, T_world_camera2 from scenes where scene_id = ?",
            [scene_id],
        ).fetchall()
    if not rows:
        raise SceneUnavailable(f"no scene {scene_id!r} in {wh.root}")
    object_id, status, reason, world_object, world_camera, intrinsics, noise, camera2 = rows[0]
    if status != "ok":
        raise SceneUnavailable(f"scene {scene_id} was skipped: {reason}")
    fx, fy, cx, cy, width, height = intrinsics
    return SceneRow(
        scene_id=scene_id,
        object_id=object_id,
        pose_world_object=np.array(world_object, dtype=np.float64).reshape(4, 4),
        pose_world_camera1=np.array(world_camera, dtype=np.float64).reshape(4, 4),
        intrinsics=Intrinsics(fx, fy, cx, cy, int(width), int(height)),
        depth_noise_m=float(noise),
        pose_world_camera2=(
            None if camera2 is None else np.array(camera2, dtype=np.float64).reshape(4, 4)
        ),
    )


@dataclass(frozen=True)
class JudgedScene:
    """What judging selection on a stored scene needs: the cameras' views (selection's input),
    the truth (``closed_loop.SceneTruth``) and the scene's row."""

    views: list
    truth: Any  # closed_loop.SceneTruth (imported lazily: it needs the render extra)
    row: SceneRow


def camera_rng(scene_id: str, config: SelectConfig, camera: int) -> np.random.Generator:
    """Camera ``camera``'s (0-based) depth-noise generator of a re-rendered scene: camera 1's is
    ``export_rng`` (the cloud ``da2 export-cloud`` writes), camera k's (export_seed, scene, k)."""
    if camera == 0:
        return export_rng(scene_id, config)
    digest = int(hashlib.sha256(scene_id.encode()).hexdigest()[:16], 16)
    return np.random.default_rng(np.random.SeedSequence([config.export_seed, digest, camera]))


def judged_scene(wh: Warehouse, scene_id: str, config: RunConfig, gripper) -> JudgedScene:
    """Both cameras of a stored scene re-rendered with the table (``closed_loop.camera_views``:
    what the rig gives selection) and its truth. Raises SceneUnavailable (an unknown or skipped
    scene) or ``cloud.CloudError`` (a scene without a second camera)."""
    import dataclasses

    from da2_tasks.grasps.collision import collider_for
    from da2_tasks.learning import closed_loop
    from da2_tasks.objects import ingest
    from da2_tasks.scenes import render
    from da2_tasks.transforms import invert_rigid

    row = read_scene(wh, scene_id)
    mesh = ingest.load_normalised(wh.mesh_path(row.object_id))
    scene_config = dataclasses.replace(config.scenes, depth_noise_m=row.depth_noise_m)
    cameras = [row.pose_world_camera1, row.pose_world_camera2]
    views = closed_loop.camera_views(
        render.get_renderer(scene_config.platform),
        mesh,
        row.object_id,
        row.pose_world_object,
        cameras,
        row.intrinsics,
        scene_config,
        [camera_rng(scene_id, config.select, k) for k in range(len(cameras))],
    )
    truth = closed_loop.SceneTruth(
        mesh=mesh,
        collider=collider_for(row.object_id, mesh, gripper, config.sampling.approach_distance_m),
        pose_object_reference=invert_rigid(row.pose_world_object) @ row.pose_world_camera1,
        pose_world_object=row.pose_world_object,
    )
    return JudgedScene(views, truth, row)


def export_rng(scene_id: str, config: SelectConfig) -> np.random.Generator:
    """The export's depth-noise generator: (export_seed, scene id) — the same cloud every time."""
    digest = int(hashlib.sha256(scene_id.encode()).hexdigest()[:16], 16)
    return np.random.default_rng(np.random.SeedSequence([config.export_seed, digest]))


def export_scene_cloud(
    wh: Warehouse, scene_id: str, config: RunConfig
) -> tuple[np.ndarray, SceneRow]:
    """Camera 1's full cloud of a stored scene, camera frame (n, 3) float32 [m], and its row."""
    import dataclasses

    from da2_tasks.learning.closed_loop import camera_cloud
    from da2_tasks.objects import ingest
    from da2_tasks.scenes import render

    row = read_scene(wh, scene_id)
    mesh = ingest.load_normalised(wh.mesh_path(row.object_id))
    scene_config = dataclasses.replace(config.scenes, depth_noise_m=row.depth_noise_m)
    renderer = render.get_renderer(scene_config.platform)
    points = camera_cloud(
        renderer,
        mesh,
        row.object_id,
        row.pose_world_object,
        row.pose_world_camera1,
        row.intrinsics,
        scene_config,
        export_rng(scene_id, config.select),
    )
    return points, row


def score_reference(wh: Warehouse) -> tuple[float, float, float]:
    """(msv_max, threshold_medium, threshold_good) of the warehouse's ``pair_scores``: the σ_m
    normaliser and class thresholds of its reference (training) objects."""
    with wh.connect() as con:
        msv_max = con.execute(
            "select max(msv) from pairs semi join score_reference_objects using (object_id)"
        ).fetchall()[0][0]
        thresholds = con.execute(
            "select any_value(threshold_medium), any_value(threshold_good) from pair_scores"
        ).fetchall()[0]
    if msv_max is None or thresholds[0] is None:
        raise SceneUnavailable(f"no scored pairs in {wh.root}: run `da2 dataset` first")
    return float(msv_max), float(thresholds[0]), float(thresholds[1])


def test_scenes(wh: Warehouse, split: str) -> tuple[list[str], str]:
    """Scene ids of the split's objects, and a note saying which scenes they are.

    ``split = 'all'``, or no ``splits`` table (or an empty one: a warehouse built before
    training): every rendered scene, and the note says so; a split with no scene gives an empty
    list.
    """
    import duckdb

    with wh.connect() as con:
        try:
            n_split_rows = con.execute("select count(*) from splits").fetchall()[0][0]
        except duckdb.Error:
            n_split_rows = 0
        if n_split_rows == 0 or split == "all":
            rows = con.execute(
                "select scene_id from scenes where status = 'ok' order by scene_id"
            ).fetchall()
            note = (
                "all scenes" if split == "all" else "all scenes (no splits table in this warehouse)"
            )
            return [r[0] for r in rows], note
        rows = con.execute(
            "select distinct s.scene_id from scenes s join splits p using (object_id) "
            "where s.status = 'ok' and p.split = ? order by s.scene_id",
            [split],
        ).fetchall()
    return [r[0] for r in rows], f"split {split!r}"


def scene_names(wh: Warehouse, scene_ids: list[str] | None = None) -> dict[str, str]:
    """Each scene's human name (``placement.scene_name``: ``chair_00 scene 0``), by one query —
    the name render, reach, closed-loop and cloud-pairs give it. ``scene_ids`` None: every
    scene of the ``scenes`` table, in scene-id order; a given id without its rows keeps its id
    as its name."""
    from da2_tasks.scenes.placement import scene_name

    with wh.connect() as con:
        rows = con.execute(
            "select s.scene_id, coalesce(o.source_name, s.object_id), s.scene_index "
            "from scenes s left join objects o using (object_id) order by s.scene_id"
        ).fetchall()
    names = {scene_id: scene_name(name, int(index)) for scene_id, name, index in rows}
    if scene_ids is None:
        return names
    return {scene_id: names.get(scene_id, scene_id) for scene_id in scene_ids}


def scene_run_name(stage: str):
    """A scene task's run name in the UI from its parameters: ``<stage>-chair_00 scene 0``
    (its ``name``; its id when none was given)."""

    def run_name(parameters: dict[str, Any]) -> str:
        return f"{stage}-{parameters.get('name') or parameters['scene_id']}"

    return run_name


@task(
    name="closed-loop-scene",
    cache_key_fn=keys.closed_loop_cache_key,
    persist_result=True,
    task_run_name=cast(Any, scene_run_name("closed-loop")),  # called with ``parameters=``
)
def closed_loop_scene(
    warehouse: str,
    scene_id: str,
    config: RunConfig,
    checkpoints: list[str],
    reference: tuple[float, float, float],
    name: str = "",
) -> dict:
    """Every method's pick on one scene's two camera clouds, checked on its mesh and lifted;
    writes the scene's shard (``name``: the scene's human name, for the UI; not in the key)."""
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.cloud import CloudError
    from da2_tasks.learning.select import ModelScorer
    from da2_tasks.learning.selection_checks import closed_loop_checks

    wh = Warehouse(Path(warehouse))
    gripper = load_gripper(config.sampling.gripper)
    scorers = [ModelScorer(path, gripper, config.select) for path in checkpoints]
    row = read_scene(wh, scene_id)
    try:
        scene = judged_scene(wh, scene_id, config, gripper)
        record = closed_loop_checks(scene.views, scene.truth, gripper, config, scorers, reference)
    except CloudError as error:  # no second camera: every method's row says so
        reason = str(error).splitlines()[0]
        record = closed_loop_checks(
            None, None, gripper, config, scorers, reference, unusable=reason
        )
    fingerprint = keys.closed_loop_key(scene_id, warehouse, config, checkpoints, reference)
    wh.write("selection_checks", scene_id, record.to_table(scene_id, row.object_id), fingerprint)
    picks = {
        f"{p['method']}" + (f":{p['model_id']}" if p["model_id"] else ""): p["failure"] or "ok"
        for p in record.picks
    }
    return {"scene_id": scene_id, "n_rows": len(record), "picks": picks}


def model_checkpoints(wh: Warehouse, checkpoints: list[str] | None) -> tuple[list[str], str]:
    """The checkpoints the closed loop judges, and a line saying which: those given, else the
    warehouse's latest trained model (as ``da2 evaluate``), else none (the references only)."""
    if checkpoints is not None:
        return list(checkpoints), f"{len(checkpoints)} model(s) given"
    from flows.learning import latest_model

    model = latest_model(wh.root)
    if model is None:
        return [], "no trained model in the warehouse: the references and oracles only"
    path = str(wh.root / model["checkpoint_path"])
    return [path], f"the warehouse's latest model {model['model_id']}"


def replaced_models(wh: Warehouse, scene_ids: list[str], model_ids: list[str]) -> dict[str, int]:
    """The models whose closed-loop checks a run judging ``model_ids`` on ``scene_ids`` will
    replace (each scene's ``selection_checks`` shard is written whole by the run that judges
    it): model id → how many of those scenes hold its rows. Empty before any closed loop."""
    import duckdb

    with wh.connect() as con:
        try:
            rows = con.execute(
                "select model_id, count(distinct scene_id) from selection_checks "
                "where model_id is not null and list_contains(?, scene_id) "
                "and not list_contains(?, model_id) group by 1 order by 1",
                [list(scene_ids), list(model_ids)],
            ).fetchall()
        except duckdb.Error:  # no selection_checks table yet
            return {}
    return {model_id: int(n) for model_id, n in rows}


@flow(name="closed-loop", log_prints=True)
def closed_loop(
    warehouse: str,
    config: RunConfig,
    checkpoints: list[str] | None = None,
    split: str = "test",
    repair: bool = False,
) -> dict:
    """Every scene of the split: each model and reference picks on its two camera clouds
    alone, the picks checked on the mesh and lifted. ``checkpoints`` None: the warehouse's
    latest model (none trained: the references only, and the summary says so); ``repair``:
    every recorded file hashed first (``flows.stage.Run.check_files``)."""
    from prefect import get_run_logger

    from flows.stage import start_run

    run = start_run(warehouse, "closed-loop", get_run_logger(), repair)
    scene_ids, note = test_scenes(run.wh, split)
    reference = score_reference(run.wh)
    checkpoints, models = model_checkpoints(run.wh, checkpoints)
    model_ids = []
    if checkpoints:
        from da2_tasks.learning.checkpoint import load_checkpoint

        metas = [load_checkpoint(c)[1] for c in checkpoints]
        meta = metas[0]  # the models' labels: the first model's
        reference = (meta.msv_max, meta.threshold_medium, meta.threshold_good)
        model_ids = [m.model_id for m in metas]
    run.progress(f"  closed loop on {len(scene_ids)} scenes ({note}); models: {models}")
    replaced = replaced_models(run.wh, scene_ids, model_ids)
    if replaced:  # say so before the rows go: comparing models means judging them together
        listed = ", ".join(f"{m} on {n} scenes" for m, n in replaced.items())
        run.progress(
            f"  replaces the checks of {listed}: a run writes each scene's selection_checks "
            "whole; to compare, pass every model's --checkpoint in one run"
        )
    run.summary.n_scenes = len(scene_ids)
    names = scene_names(run.wh, scene_ids)
    futures = {}
    for scene_id in scene_ids:
        key = keys.closed_loop_key(scene_id, warehouse, config, checkpoints, reference)
        shards = [("selection_checks", scene_id)]
        future = run.submit(
            closed_loop_scene, key, shards, [], scene_id=scene_id, config=config,
            checkpoints=checkpoints, reference=reference, name=names[scene_id],
        )  # fmt: skip
        futures[future] = scene_id
    for done, scene_id, result in run.finished(futures, lambda s: f"closed-loop {names[s]} ({s})"):
        picks = " ".join(f"{k}={v}" for k, v in result["picks"].items())
        run.progress(f"  {done} {names[scene_id]}: {picks}", "closed-loop")
    run.summary.outputs = {
        "scenes": scene_ids,
        "note": note,
        "reference": reference,
        "models": models,
        "checkpoints": checkpoints,
        "replaced": replaced,
    }
    return run.summary.as_dict()


def run_closed_loop(
    warehouse: Path,
    config: RunConfig,
    checkpoints: list[Path] | None = None,
    split: str = "test",
    repair: bool = False,
    task_runner=None,
) -> dict:
    """``closed_loop`` over a warehouse (``flows.stage.run_in_warehouse``, on ``task_runner``:
    None, its default threads); ``checkpoints`` None: the warehouse's latest model."""
    from flows.stage import run_in_warehouse

    return run_in_warehouse(
        closed_loop,
        warehouse,
        task_runner,
        config=config,
        checkpoints=None if checkpoints is None else [str(Path(c).resolve()) for c in checkpoints],
        split=split,
        repair=repair,
    )

"""The learning stage's flows (docs/spec.md §7–§8): splits, per-scene crops, training, evaluation.

- ``update_splits`` (a plain function: cheap, it compares and rewrites only on change): the
  by-object ``splits`` table from ``objects`` (status 'ok'). The dataset flow calls it at its
  end; ``da2 train`` calls it too (a warehouse without splits gets one).
- ``scene_crops`` (cached task, one per scene): the scene's cloud voxelised in its canonical
  frame and the crop index of every grasp of a usable pair, ``crops/<scene_id>-<key>.npz``
  (content-keyed, written atomically; ``da2_tasks.learning.features``). The crops of selection's
  candidates need no task: the ``cloud_pairs`` stage wrote them in each scene's cloud file.
  ``TrainConfig.train_on`` picks which the model trains on.
- ``train_model`` (cached task): keyed by the split, the crops' keys, the samples and the
  training config (``flows.keys.train_key``) — an unchanged re-run trains nothing; a killed run
  resumes from ``models/<model_id>/last.pt`` (``da2_tasks.learning.train.train_and_select``).
  Writes ``train_epochs`` (per epoch) and ``models``.
- ``predict_model`` (cached task): ``predictions`` of a checkpoint on every usable pair of the
  val and test scenes, filed under that checkpoint's model id (``checkpoint_model_id``);
  ``analytic_reference`` (cached task): the analytic-from-cloud reference on the same pairs,
  with the warehouse's score weights and gripper (``da2_tasks.learning.reference``);
  ``predict_cloud`` (cached task): ``cloud_predictions`` of the checkpoint on the val/test
  candidates of ``cloud_pairs`` whose success is known. The metrics are committed SQL
  (``learning_*.sql``), reported by ``da2_tasks.reports.learning``.

Each task reads its inputs, calls a kernel and writes a shard. ``run_training`` and
``run_evaluation`` run the flows over a warehouse (``flows.stage.run_in_warehouse``). No key
and no task result names the warehouse's path: a moved warehouse stays cached.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import io
import json
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from prefect import flow, get_run_logger, task

from da2_tasks.config import RunConfig, SplitConfig, TrainConfig
from da2_tasks.learning import samples as learning
from da2_tasks.learning.features import SceneCrops
from da2_tasks.learning.reference import ANALYTIC_MODEL_ID
from da2_tasks.learning.samples import EVAL_SPLITS, Samples
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.queries import rows as query_rows
from da2_tasks.store.queries import run_query
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from flows.stage import Run, run_in_warehouse, start_run
from schemas.records import GraspSet

CROPS_DIR = "crops"
MODELS_DIR = "models"
SPLIT_SET = "default"
DEFAULT_GRIPPER = "robotiq_2f85"  # the gripper of a warehouse without a dataset run


class LearningInputError(ValueError):
    """A warehouse that cannot be trained or evaluated on (no split, no usable pairs, ...)."""


def _progress(logger, line: str) -> None:
    print(line, flush=True)
    if logger is not None:
        logger.info("%s", line.strip())


# --- splits -------------------------------------------------------------------------------


def update_splits(warehouse: str | Path, config: SplitConfig) -> dict:
    """Write the ``splits`` table from the 'ok' objects unless it already holds this split.

    Returns {"split_hash", "written", "counts": {split: n}}. Raises LearningInputError when the
    objects cannot be split (too few).
    """
    from da2_tasks.learning.splits import SplitError, make_split

    wh = Warehouse(Path(warehouse)).init()
    with wh.connect() as con:
        objects = con.sql(
            "select object_id, category from objects where status = 'ok' order by object_id"
        ).fetchall()
        current = con.sql(
            "select distinct split_hash from splits where split_set = ?", params=[SPLIT_SET]
        ).fetchall()
        eligible = holdout_eligible(con, [o for o, _ in objects])
    if not objects:
        raise LearningInputError(f"{wh.root}: no 'ok' objects to split (run `da2 dataset`)")
    try:
        split = make_split([o for o, _ in objects], [c for _, c in objects], config, eligible)
    except SplitError as error:
        raise LearningInputError(f"{wh.root}: {error}") from None
    counts = {name: len(split.members(name)) for name in ("train", "val", "test")}
    written = [row[0] for row in current] != [split.split_hash]
    if written:
        n = len(split.object_ids)
        wh.write(
            "splits",
            SPLIT_SET,
            {
                "split_set": [SPLIT_SET] * n,
                "object_id": list(split.object_ids),
                "category": list(split.categories),
                "split": list(split.splits),
                "seed": [config.seed] * n,
                "val_fraction": [config.val_fraction] * n,
                "test_fraction": [config.test_fraction] * n,
                "split_hash": [split.split_hash] * n,
            },
        )
    return {"split_hash": split.split_hash, "written": written, "counts": counts}


def holdout_eligible(con, object_ids: list[str]) -> np.ndarray:
    """(n,) bool: objects with a usable scene pair (they can be evaluated); every object when
    no scene has any (scenes not rendered yet)."""
    usable = dict(
        con.sql(
            "select object_id, sum(n_usable) from scenes where status = 'ok' group by 1"
        ).fetchall()
    )
    eligible = np.array([int(usable.get(o) or 0) > 0 for o in object_ids], dtype=bool)
    return eligible if eligible.any() else np.ones(len(object_ids), dtype=bool)


def latest_run_setting(warehouse: str | Path, json_path: str) -> str | None:
    """A setting of the warehouse's latest dataset run: its ``runs.config_json`` at
    ``json_path`` (e.g. ``$.splits``), as text; None when no run or no such field."""
    with Warehouse(Path(warehouse)).connect() as con:
        found = con.execute(
            "select json_extract_string(config_json, ?) from runs "
            "order by finished_at desc limit 1",
            [json_path],
        ).fetchall()
    return found[0][0] if found and found[0][0] else None


def split_config_of(warehouse: str | Path) -> SplitConfig:
    """The SplitConfig of the warehouse's latest dataset run (``runs.config_json``), else the
    default: ``da2 train`` then keeps the split the dataset run wrote."""
    text = latest_run_setting(warehouse, "$.splits")
    if text is None:
        return SplitConfig()
    data = json.loads(text)
    known = {f.name for f in dataclasses.fields(SplitConfig)}
    return SplitConfig(**{k: v for k, v in data.items() if k in known})


def run_config_of(warehouse: str | Path) -> RunConfig:
    """The RunConfig of the warehouse's latest dataset run (``runs.config_json``): what the
    evaluation's analytic reference scores with (score weights, selection constants). The
    default config for a warehouse without a run, or with one this version cannot read."""
    from da2_tasks.config import ConfigError, load_config_dict

    text = latest_run_setting(warehouse, "$")
    if text is None:
        return RunConfig()
    try:
        return load_config_dict(json.loads(text))
    except (ConfigError, ValueError, TypeError):
        return RunConfig()


def _gripper_of(warehouse: str | Path) -> str:
    """The gripper of the warehouse's latest dataset run (its RunConfig.sampling.gripper)."""
    return latest_run_setting(warehouse, "$.sampling.gripper") or DEFAULT_GRIPPER


# --- per-scene crops ----------------------------------------------------------------------


def crops_relative(scene_id: str, key: str) -> str:
    """The crops file of a scene, relative to the warehouse (its name holds the task's key)."""
    return f"{CROPS_DIR}/{scene_id}-{key[:16]}.npz"


@task(
    name="scene-crops",
    cache_key_fn=keys.crops_cache_key,
    persist_result=True,
    task_run_name="crops-{scene[scene_id]}",
)
def scene_crops(scene: dict, warehouse: str, voxel_size_m: float, gripper: str) -> dict:
    """Voxelise one scene in its canonical frame and index the crops of its usable pairs.

    scene : {"scene_id", "object_id", "points_path", "T_world_object" (16)}
    Returns {"scene_id", "path" (relative), "key", "n_points", "n_pairs"}.
    """
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.features import build_scene_crops

    key = keys.crops_key(scene, warehouse, voxel_size_m, gripper)
    wh = Warehouse(Path(warehouse))
    with np.load(wh.root / scene["points_path"]) as data:
        points_world = data["points"]
    poses = GraspSet.from_table(wh.read("grasps", scene["object_id"])).poses_by_id()
    with wh.connect() as con:
        usable = con.sql(
            "select sp.pair_id, p.grasp_a, p.grasp_b from scene_pairs sp join pairs p "
            "using (object_id, pair_id) where sp.scene_id = ? and sp.usable order by sp.pair_id",
            params=[scene["scene_id"]],
        ).fetchnumpy()
    crops = build_scene_crops(
        points_world,
        np.asarray(scene["T_world_object"], dtype=np.float64).reshape(4, 4),
        poses,
        usable["pair_id"].astype(np.int32),
        usable["grasp_a"].astype(np.int64),
        usable["grasp_b"].astype(np.int64),
        load_gripper(gripper),
        voxel_size_m,
    )
    buffer = io.BytesIO()
    arrays: dict[str, Any] = crops.arrays()
    np.savez(buffer, **arrays)
    path = crops_relative(scene["scene_id"], key)
    atomic_write_bytes(buffer.getvalue(), wh.root / path)
    return {
        "scene_id": scene["scene_id"],
        "path": path,  # relative: the cached result stays valid when the warehouse moves
        "key": key,
        "n_points": len(crops.points),
        "n_pairs": len(crops.pair_id),
    }


class CropsOnDisk(Mapping[str, SceneCrops]):
    """scene_id → its crops, read from the files the crops tasks wrote (``results``: their
    results by scene). ``keep``: each file is read once and kept (a task building datasets);
    else read at each look-up and dropped (the flow, which only counts samples)."""

    def __init__(self, wh: Warehouse, results: Mapping[str, dict], keep: bool = False):
        self.wh, self.results, self.keep = wh, results, keep
        self._loaded: dict[str, SceneCrops] = {}

    def __getitem__(self, scene_id: str) -> SceneCrops:
        if scene_id in self._loaded:
            return self._loaded[scene_id]
        with np.load(self.wh.root / self.results[scene_id]["path"]) as data:
            crops = SceneCrops.from_arrays(data)
        if self.keep:
            self._loaded[scene_id] = crops
        return crops

    def __iter__(self) -> Iterator[str]:
        return iter(self.results)

    def __len__(self) -> int:
        return len(self.results)


def read_samples(
    wh: Warehouse,
    crops: Mapping[str, SceneCrops],
    min_points: int,
    unlabelled_per_scene: int = 0,
    seed: int = 0,
) -> Samples:
    """The learning samples of the crops given: scene pairs (the committed ``learning_samples``)
    for scene-id keys, selection's candidates (``learning_cloud_samples``) for
    ``learning.crops_key(…, 'cloud_pairs')`` keys — of those, the ones whose success is known
    and, in training, ``unlabelled_per_scene`` others per scene
    (``learning.cloud_training_rows``)."""
    keyed = list(crops)
    cloud = [k for k in keyed if k.startswith(learning.CLOUD_PREFIX)]
    parts = []
    with wh.connect() as con:
        if len(cloud) < len(keyed):
            table = run_query(con, "learning_samples")
            parts.append(learning.learning_samples(table, crops, min_points))
        if cloud:
            table = run_query(con, "learning_cloud_samples")
            found = learning.learning_samples(table, crops, min_points, "cloud_pairs")
            parts.append(
                found.take(learning.cloud_training_rows(found, unlabelled_per_scene, seed))
            )
    if not parts:
        with wh.connect() as con:
            return learning.learning_samples(run_query(con, "learning_samples"), {}, min_points)
    samples = parts[0]
    for part in parts[1:]:
        samples = learning.combine(samples, part)
    return samples


def label_settings(wh: Warehouse) -> dict:
    with wh.connect() as con:
        return query_rows(con, "learning_label_settings")[0]


def _scene_rows(warehouse: str | Path, splits: tuple[str, ...] | None = None) -> list[dict]:
    with Warehouse(Path(warehouse)).connect() as con:
        table = con.sql(
            "select sc.scene_id, sc.object_id, sc.points_path, sc.T_world_object, s.split "
            "from scenes sc join splits s on s.object_id = sc.object_id and s.split_set = ? "
            "where sc.status = 'ok' and sc.n_usable > 0 order by sc.scene_id",
            params=[SPLIT_SET],
        ).to_arrow_table()
    rows = table.to_pylist()
    return [r for r in rows if splits is None or r["split"] in splits]


def _cloud_scene_rows(warehouse: str | Path, splits: tuple[str, ...]) -> list[dict]:
    """The scenes with ``cloud_pairs`` rows whose object is in one of ``splits``."""
    with Warehouse(Path(warehouse)).connect() as con:
        table = con.sql(
            "select cp.scene_id, any_value(cp.object_id) as object_id, "
            "any_value(cp.cloud_path) as cloud_path, any_value(s.split) as split "
            "from cloud_pairs cp join splits s on s.object_id = cp.object_id "
            "and s.split_set = ? group by cp.scene_id order by cp.scene_id",
            params=[SPLIT_SET],
        ).to_arrow_table()
    return [r for r in table.to_pylist() if r["split"] in splits]


def prepare_cloud_crops(run: Run, scenes: list[dict]) -> dict:
    """The crops of selection's candidates of each scene: its ``cloud_pairs`` cloud file, which
    the cloud_pairs stage wrote with the crops of every candidate grasp (nothing to compute);
    {crops key (``learning.crops_key``): {"scene_id", "path", "key"}}."""
    return {
        learning.crops_key(s["scene_id"], "cloud_pairs"): {
            "scene_id": s["scene_id"],
            "path": s["cloud_path"],
            "key": keys.cloud_crops_key(s["scene_id"], run.wh.root, s["cloud_path"]),
        }
        for s in scenes
    }


def training_crops(run: Run, config: TrainConfig, gripper: str, splits: tuple[str, ...]) -> dict:
    """The crops ``config.train_on`` trains (and validates) on: of the scene pairs, of
    selection's candidates (``cloud_pairs``), or both; {crops key: crops task result}."""
    crops: dict = {}
    if config.train_on in ("scene_pairs", "both"):
        crops.update(prepare_crops(run, _scene_rows(run.wh.root, splits), config, gripper))
    if config.train_on in ("cloud_pairs", "both"):
        scenes = _cloud_scene_rows(run.wh.root, splits)
        if not scenes:
            raise LearningInputError(
                f"{run.wh.root}: train_on = {config.train_on!r} needs cloud_pairs rows of "
                f"{'/'.join(splits)} scenes; the warehouse has none"
            )
        crops.update(prepare_cloud_crops(run, scenes))
    return crops


def prepare_crops(run: Run, scenes: list[dict], config: TrainConfig, gripper: str) -> dict:
    """One crops task per scene; {scene_id: crops task result} (``StageFailed`` if one failed)."""
    futures = {}
    for s in scenes:
        scene = {k: s[k] for k in ("scene_id", "object_id", "points_path", "T_world_object")}
        key = keys.crops_key(scene, run.wh.root, config.voxel_size_m, gripper)
        files = [crops_relative(scene["scene_id"], key)]
        future = run.submit(
            scene_crops, key, [], files, scene, voxel_size_m=config.voxel_size_m, gripper=gripper
        )
        futures[future] = scene["scene_id"]
    return run.needed(futures, lambda scene_id: f"crops {scene_id}")


def _inputs(
    run: Run, crops: dict, min_points: int, unlabelled_per_scene: int = 0, seed: int = 0
) -> tuple[dict, Samples]:
    """What the training and prediction tasks get (and their keys hash): the crops, their
    keys, the samples' digest; and the samples."""
    samples = read_samples(
        run.wh, CropsOnDisk(run.wh, crops), min_points, unlabelled_per_scene, seed
    )
    inputs = {
        "crop_keys": [crops[s]["key"] for s in sorted(crops)],
        "crops": crops,
        "samples_digest": samples.digest(),
        "min_points": min_points,
        "unlabelled_per_scene": unlabelled_per_scene,
        "seed": seed,
    }
    return inputs, samples


# --- training -----------------------------------------------------------------------------


def model_outputs(model_id: str) -> tuple[list[tuple[str, str]], list[str]]:
    """The shards and files a training task writes (its fingerprint check's outputs)."""
    shards = [("models", model_id), ("train_epochs", model_id)]
    return shards, [f"{MODELS_DIR}/{model_id}/model.pt"]


@task(
    name="train-model",
    cache_key_fn=keys.train_cache_key,
    persist_result=True,
    task_run_name="train-{config[model]}-{config[widths]}",
)
def train_model(warehouse: str, config: dict, inputs: dict) -> dict:
    """Train one model; resumes from its folder's last checkpoint. Returns the models row."""
    from da2_tasks.learning import train as kernel
    from da2_tasks.learning.checkpoint import CheckpointMeta

    logger = get_run_logger()
    train_config = TrainConfig(**config)
    key = keys.train_key(train_config, inputs)
    model_id = key[:16]
    wh = Warehouse(Path(warehouse))
    folder = wh.root / MODELS_DIR / model_id
    folder.mkdir(parents=True, exist_ok=True)
    crops = CropsOnDisk(wh, inputs["crops"], keep=True)
    samples = read_samples(
        wh, crops, train_config.min_points, inputs["unlabelled_per_scene"], inputs["seed"]
    )
    datasets = learning.datasets(samples, crops, train_config)
    settings = label_settings(wh)
    meta = CheckpointMeta(
        model_id=model_id,
        model_config=kernel.model_config_for(train_config),
        threshold_medium=float(settings["threshold_medium"]),
        threshold_good=float(settings["threshold_good"]),
        msv_max=float(settings["msv_max"]),
        scale_m=train_config.scale_m,
        voxel_size_m=train_config.voxel_size_m,
        points_per_gripper=train_config.points_per_gripper,
        gripper=inputs["gripper"],
        split_hash=inputs["split_hash"],
    )
    rows: list[dict] = []
    if (folder / kernel.LAST_CHECKPOINT).exists():  # resuming: keep the rows written
        try:
            rows = wh.read("train_epochs", model_id).to_pylist()
        except OSError:
            rows = []

    def write_rows(rows: list[dict]) -> None:
        columns = {name: [r[name] for r in rows] for name in rows[0]}
        wh.write("train_epochs", model_id, columns, key)

    started = time.perf_counter()
    trained = kernel.train_and_select(
        datasets, train_config, meta, folder, rows, write_rows, lambda s: _progress(logger, s)
    )
    row = {
        "model_id": model_id,
        "kind": meta.model_config.kind,
        "widths": train_config.widths,
        "n_parameters": trained.n_parameters,
        "split_hash": inputs["split_hash"],
        "checkpoint_path": f"{MODELS_DIR}/{model_id}/{kernel.FINAL_CHECKPOINT}",
        "epochs": train_config.epochs,
        "best_epoch": trained.best_epoch,
        "n_train_pairs": trained.n_train,
        "n_val_pairs": trained.n_val,
        "device": trained.device,
        "seconds": time.perf_counter() - started,
        "train_config_json": json.dumps(dataclasses.asdict(train_config), sort_keys=True),
        "finished_at": dt.datetime.now(dt.UTC),
    }
    wh.write("models", model_id, {k: [v] for k, v in row.items()}, key)
    return {**row, "finished_at": row["finished_at"].isoformat()}


@flow(name="train")
def train_flow(
    warehouse: str, train_config: dict, split_config: dict, repair: bool = False
) -> dict:
    """Splits (if missing or stale) → crops per scene → train (cached) → the models row
    (``repair``: every recorded file hashed first, ``flows.stage.Run.check_files``)."""
    logger = get_run_logger()
    run = start_run(warehouse, "train", logger, repair)
    config = TrainConfig(**train_config)
    split = update_splits(warehouse, SplitConfig(**split_config))
    _progress(
        logger,
        f"  splits {split['split_hash']}: {split['counts']['train']} train, "
        f"{split['counts']['val']} val, {split['counts']['test']} test objects"
        + (" (written)" if split["written"] else ""),
    )
    for name, count in split["counts"].items():
        if count == 0 and name != "test":
            raise LearningInputError(f"{warehouse}: the {name} split is empty")
    gripper = _gripper_of(warehouse)
    if config.train_on != "cloud_pairs" and not _scene_rows(warehouse, ("train", "val")):
        raise LearningInputError(
            f"{warehouse}: no rendered scene with usable pairs in the train/val splits "
            "(run `da2 dataset` with the render stage)"
        )
    crops = training_crops(run, config, gripper, ("train", "val"))
    inputs, samples = _inputs(
        run, crops, config.min_points, config.cloud_unlabelled_per_scene, config.seed
    )
    for name in ("train", "val"):
        if not (samples.split == name).sum():
            raise LearningInputError(
                f"{warehouse}: the {name} split has no usable pair ({config.train_on}) with ≥ "
                f"{config.min_points} voxel points per gripper"
            )
    n_train = int((samples.split == "train").sum())
    if n_train < config.batch_size:
        raise LearningInputError(
            f"{warehouse}: {n_train} training pairs, fewer than one batch of {config.batch_size}"
        )
    inputs.update(split_hash=split["split_hash"], gripper=gripper)
    key = keys.train_key(config, inputs)
    shards, files = model_outputs(key[:16])
    what = f"train {config.model} ({config.widths})"
    result = run.call(train_model, what, key, shards, files, warehouse, train_config, inputs)
    checkpoint = str(run.wh.root / result["checkpoint_path"])
    run.summary.outputs = {**result, "checkpoint": checkpoint, "split": split}
    return run.summary.as_dict()


def run_training(
    warehouse: Path,
    train_config: TrainConfig,
    split_config: SplitConfig,
    repair: bool = False,
    task_runner: Any = None,
) -> dict:
    """``train_flow`` over a warehouse (``flows.stage.run_in_warehouse``; ``task_runner`` runs
    its per-scene crops tasks, None: ``config.DEFAULT_WORKERS`` threads)."""
    return run_in_warehouse(
        train_flow,
        warehouse,
        task_runner,
        train_config=dataclasses.asdict(train_config),
        split_config=dataclasses.asdict(split_config),
        repair=repair,
    )


# --- evaluation ---------------------------------------------------------------------------


def latest_model(warehouse: str | Path) -> dict | None:
    with Warehouse(Path(warehouse)).connect() as con:
        found = con.sql("select * from models order by finished_at desc limit 1").to_arrow_table()
    rows = found.to_pylist()
    return rows[0] if rows else None


def checkpoint_model_id(wh: Warehouse, checkpoint: str | Path, model_id: str) -> str:
    """The model id a checkpoint's predictions are filed under: ``model_id`` (its meta's) for
    the final model of a training of this warehouse (``models/<id>/model.pt``, or a file of the
    same bytes) and for a model this warehouse did not train (no ``models/<id>/``: nothing of
    that id to replace — a model from elsewhere, given as its file or its ``da2 export model``
    folder); for any other checkpoint of a training of this warehouse (``last.pt``, ``best.pt``
    of another epoch, a portable export of it) ``<model_id>-<first 8 hex of its sha256>``, so
    that its predictions never replace the model's."""
    from da2_tasks.learning.train import FINAL_CHECKPOINT

    final = wh.root / MODELS_DIR / model_id / FINAL_CHECKPOINT
    if not final.is_file():
        return model_id
    digest = keys.file_hash(checkpoint)
    return model_id if keys.file_hash(final) == digest else f"{model_id}-{digest[:8]}"


def _evaluation_probabilities(warehouse: str, checkpoint: str, inputs: dict, config: dict):
    """A checkpoint's (s, 4) P(bad, medium, good, success) of the val and test samples of
    ``inputs``' crops: (warehouse, samples, {split: probabilities}, checkpoint meta, config)."""
    from da2_tasks.learning.checkpoint import load_checkpoint
    from da2_tasks.learning.data import make_loader
    from da2_tasks.learning.train import predict_probabilities, resolve_device, setup_torch

    train_config = TrainConfig(**config)
    device = resolve_device(train_config.device)
    setup_torch(train_config.threads, train_config.seed)
    model, meta = load_checkpoint(checkpoint, device)
    wh = Warehouse(Path(warehouse))
    crops = CropsOnDisk(wh, inputs["crops"], keep=True)
    samples = read_samples(wh, crops, train_config.min_points)
    datasets = learning.datasets(samples, crops, train_config)
    probabilities = {
        split: predict_probabilities(
            model,
            make_loader(
                datasets[split], train_config.eval_batch_size, 0, shuffle=False, drop_last=False
            ),
            device,
        )
        for split in EVAL_SPLITS
    }
    return wh, samples, probabilities, meta, train_config


@task(name="predict", cache_key_fn=keys.predict_cache_key, persist_result=True)
def predict_model(
    warehouse: str, model_id: str, checkpoint: str, inputs: dict, config: dict
) -> dict:
    """Predictions of one checkpoint on every usable pair of the val and test scenes, filed
    under ``model_id`` (``checkpoint_model_id``)."""
    wh, samples, probabilities, meta, train_config = _evaluation_probabilities(
        warehouse, checkpoint, inputs, config
    )
    record = learning.model_predictions(samples, probabilities, train_config.seed)
    fingerprint = keys.predict_key(model_id, checkpoint, inputs)
    path = wh.write("predictions", model_id, record.to_table(model_id), fingerprint)
    return {
        "model_id": model_id,
        "n_predictions": len(record),
        "shard": wh.relative(path),
        "meta": meta.to_dict(),
    }


@task(name="predict-cloud", cache_key_fn=keys.predict_cloud_cache_key, persist_result=True)
def predict_cloud(
    warehouse: str, model_id: str, checkpoint: str, inputs: dict, config: dict
) -> dict:
    """``cloud_predictions`` of one checkpoint: its scores of the val/test candidates of
    ``cloud_pairs`` whose success is known, filed under ``model_id``."""
    wh, samples, probabilities, _, train_config = _evaluation_probabilities(
        warehouse, checkpoint, inputs, config
    )
    record = learning.cloud_predictions(samples, probabilities, train_config.seed)
    fingerprint = keys.predict_cloud_key(model_id, checkpoint, inputs)
    path = wh.write("cloud_predictions", model_id, record.to_table(model_id), fingerprint)
    return {"model_id": model_id, "n_predictions": len(record), "shard": wh.relative(path)}


@task(name="analytic-reference", cache_key_fn=keys.analytic_cache_key, persist_result=True)
def analytic_reference(
    warehouse: str, inputs: dict, msv_max: float, gripper: str, config: RunConfig
) -> dict:
    """The analytic-from-cloud Q of every evaluated sample (model id 'analytic-cloud'), with
    the run's score weights and selection constants and the crops' gripper."""
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.reference import analytic_predictions, analytic_scene_q, evaluated_rows

    wh = Warehouse(Path(warehouse))
    crops = CropsOnDisk(wh, inputs["crops"])
    samples = read_samples(wh, crops, inputs["min_points"])
    with wh.connect() as con:
        scenes = {
            r["scene_id"]: r
            for r in con.sql("select scene_id, T_world_camera1, T_world_object from scenes")
            .to_arrow_table()
            .to_pylist()
        }
    max_width = load_gripper(gripper).max_width_m
    q_by_scene = {}
    for k, scene_id in enumerate(samples.scene_ids):  # per scene (tens)
        rows = evaluated_rows(samples, k)
        if not len(rows):
            continue
        scene = scenes[scene_id]
        grasps = GraspSet.from_table(wh.read("grasps", samples.object_id[rows[0]]))
        q_by_scene[scene_id] = analytic_scene_q(
            crops[scene_id],
            np.asarray(scene["T_world_camera1"]).reshape(4, 4)[:3, 3],
            np.asarray(scene["T_world_object"]).reshape(4, 4),
            grasps.poses_by_id(),
            samples.pair_row[rows],
            msv_max,
            max_width,
            config.select,
            config.score,
        )
    record = analytic_predictions(samples, q_by_scene)
    fingerprint = keys.analytic_key(inputs, msv_max, gripper, config)
    path = wh.write(
        "predictions", ANALYTIC_MODEL_ID, record.to_table(ANALYTIC_MODEL_ID), fingerprint
    )
    return {"n_predictions": len(record), "shard": wh.relative(path)}


@flow(name="evaluate")
def evaluate_flow(
    warehouse: str, checkpoint: str | None, train_config: dict, repair: bool = False
) -> dict:
    """Predictions of a checkpoint (default: the latest model) and of the analytic-from-cloud
    reference on the val and test scenes (``repair``: every recorded file hashed first,
    ``flows.stage.Run.check_files``)."""
    from da2_tasks.learning.checkpoint import read_checkpoint

    logger = get_run_logger()
    run = start_run(warehouse, "evaluate", logger, repair)
    config = TrainConfig(**train_config)
    if checkpoint is None:
        model = latest_model(warehouse)
        if model is None:
            raise LearningInputError(f"{warehouse}: no trained model (run `da2 train` first)")
        checkpoint = str(run.wh.root / model["checkpoint_path"])
    meta = read_checkpoint(checkpoint)["meta"]
    model_id = checkpoint_model_id(run.wh, checkpoint, meta["model_id"])
    config = dataclasses.replace(
        config,
        points_per_gripper=int(meta["points_per_gripper"]),
        voxel_size_m=float(meta["voxel_size_m"]),
        scale_m=float(meta["scale_m"]),
    )
    scenes = _scene_rows(warehouse, EVAL_SPLITS)
    if not scenes:
        raise LearningInputError(f"{warehouse}: no val/test scene with usable pairs")
    crops = prepare_crops(run, scenes, config, meta["gripper"])
    inputs, _ = _inputs(run, crops, config.min_points)
    key = keys.predict_key(model_id, checkpoint, inputs)
    shards = [("predictions", model_id)]
    predict = (warehouse, model_id, checkpoint, inputs, dataclasses.asdict(config))
    result = run.call(predict_model, f"predict {model_id}", key, shards, [], *predict)
    dataset_config, msv_max = run_config_of(warehouse), float(meta["msv_max"])
    key = keys.analytic_key(inputs, msv_max, meta["gripper"], dataset_config)
    shards = [("predictions", ANALYTIC_MODEL_ID)]
    reference = (warehouse, inputs, msv_max, meta["gripper"], dataset_config)
    analytic = run.call(analytic_reference, ANALYTIC_MODEL_ID, key, shards, [], *reference)
    _progress(
        logger,
        f"  predictions of {model_id}: {result['n_predictions']} pairs on {len(scenes)} "
        f"val/test scenes; analytic-from-cloud: {analytic['n_predictions']} pairs",
    )
    cloud = None
    cloud_scenes = _cloud_scene_rows(warehouse, EVAL_SPLITS)
    if cloud_scenes:  # selection's own candidates: what the picker ranks
        cloud_inputs, _ = _inputs(run, prepare_cloud_crops(run, cloud_scenes), config.min_points)
        key = keys.predict_cloud_key(model_id, checkpoint, cloud_inputs)
        shards = [("cloud_predictions", model_id)]
        predict = (warehouse, model_id, checkpoint, cloud_inputs, dataclasses.asdict(config))
        cloud = run.call(predict_cloud, f"predict-cloud {model_id}", key, shards, [], *predict)
        _progress(
            logger,
            f"  on selection's candidates: {cloud['n_predictions']} pairs of "
            f"{len(cloud_scenes)} val/test scenes (cloud_predictions)",
        )
    run.summary.n_predictions = result["n_predictions"]
    run.summary.outputs = {
        **result,
        "analytic": analytic,
        "cloud": cloud,
        "checkpoint": checkpoint,
    }
    return run.summary.as_dict()


def run_evaluation(
    warehouse: Path,
    checkpoint: Path | None,
    train_config: TrainConfig,
    repair: bool = False,
    task_runner: Any = None,
) -> dict:
    """``evaluate_flow`` over a warehouse (``flows.stage.run_in_warehouse``; ``task_runner`` as
    ``run_training``'s)."""
    return run_in_warehouse(
        evaluate_flow,
        warehouse,
        task_runner,
        checkpoint=str(Path(checkpoint).resolve()) if checkpoint else None,
        train_config=dataclasses.asdict(train_config),
        repair=repair,
    )

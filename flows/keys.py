"""Cache keys of every task of every stage (docs/spec.md §9), and the check that decides a hit.

One builder, ``stage_key``: the hash of the key format, the stage's name, the KERNEL_VERSION of
every kernel the stage's output goes through (``da2_tasks.versions``), then the stage's inputs —
content hashes of its input files or the fingerprints of its input shards, the hash of the
config sections it depends on (``RunConfig.stage_hash``), the gripper or arm setup file's hash.
Never a path: the cache records live inside the warehouse (``<warehouse>/cache``) and name files
relative to it, so a moved or copied warehouse stays cached. Each stage's key is one function
below (``*_key``, typed arguments) and its task's ``cache_key_fn`` (``*_cache_key``, the task's
parameters).

Tasks write their key into each Parquet shard's metadata (the shard's *fingerprint*). A cached
result is reused only when every output of its task is on disk as exactly this key wrote it
(``outputs_intact``: each shard's fingerprint is the key, every file present, nothing the run's
check of the manifest found damaged — ``flows.stage.Run.check_files``, every file hashed with
``--repair``); otherwise the task runs again with ``refresh_cache`` and overwrites
its record (``flows.stage.Run.fresh``, before a task is submitted; ``flows.per_object`` for its
stages). So a configuration switched back and forth, a shard rewritten by another command, a
file deleted by hand or a task killed between two writes never gives a stale hit: the tables
are those a fresh run of the current configuration writes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

from da2_tasks.config import (
    KEY_NEUTRAL_FIELDS,
    PhysicsConfig,
    RunConfig,
    TrainConfig,
    train_config_hash,
)
from da2_tasks.grasps.gripper import gripper_sha256
from da2_tasks.objects import ingest
from da2_tasks.store.refs import ObjectRef
from da2_tasks.store.warehouse import Warehouse
from da2_tasks.versions import stage_versions

KEY_FORMAT = "keys-2"  # bump when what a key hashes, or what a task returns, changes

# The name each stage's keys start with (they were first written so; kept: renaming one would
# change every key of that stage) and the STAGE_KERNELS entry whose versions they hold.
_STAGES: dict[str, tuple[str, str]] = {
    "ingest": ("ingest", "ingest"),
    "sample": ("sample", "sample"),
    "label": ("label", "label"),
    "render": ("render", "render"),
    "payload": ("physics", "physics"),
    "lift": ("lift", "lift"),
    "reach": ("reach", "reach"),
    "crops": ("scene-crops", "crops_learning"),
    "cloud-crops": ("cloud-crops", "crops_learning"),
    "predict-cloud": ("predict-cloud", "train"),
    "train": ("train", "train"),
    "predict": ("predict", "train"),
    "analytic": ("analytic-cloud", "analytic"),
    "closed-loop": ("closed-loop", "closed_loop"),
    "cloud-pairs": ("cloud-pairs", "cloud_pairs"),
}

# [physics] fields only the simulated lifts read (``da2 lift``): left out of the payload key, so
# that changing them never re-runs (or rewrites) the payload stage.
LIFT_ONLY_FIELDS = (
    "lift_pairs_per_object",
    "grip_force_n",
    "lift_height_m",
    "success_rise_m",
    "max_slip_m",
    "max_slip_deg",
    "lift_timestep_s",
    "lift_close_s",
    "lift_settle_s",
    "lift_raise_s",
    "lift_hold_s",
    "lift_jaw_kp",
    "lift_jaw_damping",
    "lift_gripper_mass_kg",
    "lift_weld_solref",
    "patch_margin_m",
)
# Lift-only fields whose default changed after payload keys were written: the payload key holds
# the value they were written with (lift_gripper_mass_kg: 0.9 before the gripper file's mass).
PAYLOAD_KEY_VALUES: dict[str, Any] = {"lift_gripper_mass_kg": 0.9}
ABSENT = "no-fingerprint"  # an input shard that is missing (or damaged) in a key


def hash_key(*parts: str) -> str:
    """sha256 of the parts joined by "|" (with the key format, so old records never match)."""
    return hashlib.sha256("|".join((KEY_FORMAT, *parts)).encode()).hexdigest()


def stage_key(stage: str, *inputs: str) -> str:
    """The key of one task of ``stage``: its name, its kernels' versions, its ``inputs``."""
    name, kernels = _STAGES[stage]
    return hash_key(name, *stage_versions(kernels), *inputs)


def gripper_hash(spec: str) -> str:
    """Content hash of the gripper file a ``NAME|FILE`` value names (``gripper_sha256``; a
    library name's is that of its file, as it always was): editing its boxes changes every
    grasp, moving the file changes nothing. Read at every call (a few hundred bytes), so an
    edited file is never hashed stale."""
    return gripper_sha256(spec)


def file_hash(path: str | Path | None) -> str:
    """sha256 of a file's bytes ('none' for no file): a checkpoint's identity in keys."""
    if path is None:
        return "none"
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _fingerprint(warehouse: str | Path, table: str, key: str) -> str:
    return Warehouse(Path(warehouse)).shard_fingerprint(table, key) or ABSENT


# --------------------------------------------------------------------------- the dataset stages


def ingest_key(source: ingest.SourceMesh, config: RunConfig) -> str:
    """The file's content, where it sits in its set, the ingest config."""
    return stage_key(
        "ingest",
        ingest.hashed(source).sha256,
        source.rel_path,
        source.category,
        repr(source.up),
        source.source_set,
        config.stage_hash("ingest"),
    )


def grippers_hash(config: RunConfig) -> tuple[str, ...]:
    """``gripper_hash`` of each of the run's grippers (``SamplingConfig.grippers``): one part,
    as before mixed pairs, when both arms carry the same gripper."""
    return tuple(gripper_hash(spec) for spec in config.sampling.grippers)


def gripper_b_hash(config: RunConfig) -> tuple[str, ...]:
    """``gripper_hash`` of arm B's own gripper (mixed pairs; none with one gripper): the part a
    key adds for a stage that reads arm B's gripper file (its force limit, pads, TCP), so that
    one-gripper keys stay as they were. Arm A's reaches those keys through their input shards'
    fingerprints (the label and render keys hold ``grippers_hash``)."""
    return grippers_hash(config)[1:]


def sample_key(obj: ObjectRef, config: RunConfig) -> str:
    return stage_key(
        "sample",
        obj.object_id,
        config.stage_hash("sampling"),
        *grippers_hash(config),
    )


def label_key(obj: ObjectRef, config: RunConfig) -> str:
    return stage_key(
        "label",
        obj.object_id,
        config.stage_hash("sampling", "pairs"),
        *grippers_hash(config),
    )


def scene_stage_hash(config: RunConfig) -> str:
    """Hash of the config sections a scene depends on, without ``scenes_per_object``: scene k
    does not depend on how many scenes there are, so raising K renders only the new ones."""
    unscaled = dataclasses.replace(
        config, scenes=dataclasses.replace(config.scenes, scenes_per_object=0)
    )
    return unscaled.stage_hash("sampling", "pairs", "scenes")


def render_key(obj: ObjectRef, scene_index: int, config: RunConfig) -> str:
    return stage_key(
        "render",
        obj.object_id,
        str(scene_index),
        scene_stage_hash(config),
        *grippers_hash(config),
    )


def payload_config(config: RunConfig) -> RunConfig:
    """``config`` with the lift-only [physics] fields at their defaults (the payload's inputs;
    ``PAYLOAD_KEY_VALUES`` where a default changed)."""
    defaults = PhysicsConfig()
    fixed = {
        name: PAYLOAD_KEY_VALUES.get(name, getattr(defaults, name)) for name in LIFT_ONLY_FIELDS
    }
    physics = dataclasses.replace(config.physics, **fixed)
    return dataclasses.replace(config, physics=physics)


def payload_key(object_id: str, warehouse: str | Path, config: RunConfig) -> str:
    """The pairs shard's fingerprint (the label task's key: it changes whenever the pairs do),
    the sampling, pairs and payload config: changing μ or the payload re-runs this stage only;
    arm B's gripper (mixed pairs: its force limit bounds grasp_b's contacts)."""
    return stage_key(
        "payload",
        object_id,
        _fingerprint(warehouse, "pairs", object_id),
        payload_config(config).stage_hash("sampling", "pairs", "physics"),
        *gripper_b_hash(config),
    )


def lift_key(obj: dict, warehouse: str | Path, config: RunConfig) -> str:
    """The pair_physics shard's fingerprint (the lifts sample pairs by its payloads), the
    source, the sampling, pairs and physics config (the simulated mass included), arm B's
    gripper (mixed pairs: arm 1's pads, opening, mass and force limit)."""
    return stage_key(
        "lift",
        obj["object_id"],
        obj["source_sha256"],
        _fingerprint(warehouse, "pair_physics", obj["object_id"]),
        config.stage_hash("sampling", "pairs", "physics"),
        *gripper_b_hash(config),
    )


def reach_key(scene_id: str, warehouse: str | Path, config: RunConfig) -> str:
    """The scene's ``scenes`` shard fingerprint (the render task's key, which holds every
    upstream input), the reach config, the table the arms must clear, the arm setup file and
    the grippers whose mounting offsets place the TCPs (``sampling.gripper``, and
    ``gripper_b``'s for the right arm with mixed pairs)."""
    from da2_tasks.reach.arms import setup_hash

    return stage_key(
        "reach",
        scene_id,
        Warehouse(Path(warehouse)).shard_fingerprint("scenes", scene_id) or "absent",
        config.stage_hash("reach"),
        json.dumps(list(config.scenes.table_size_m)),
        setup_hash(config.reach.setup),
        *grippers_hash(config),
    )


# --------------------------------------------------------------------------- learning, selection


def crops_key(scene: dict, warehouse: str | Path, voxel_size_m: float, gripper: str) -> str:
    """The fingerprints of the scene's and its object's shards, the voxel, the gripper."""
    scene_id, object_id = scene["scene_id"], scene["object_id"]
    return stage_key(
        "crops",
        scene_id,
        _fingerprint(warehouse, "scenes", scene_id),
        _fingerprint(warehouse, "scene_pairs", scene_id),
        _fingerprint(warehouse, "pairs", object_id),
        _fingerprint(warehouse, "grasps", object_id),
        repr(float(voxel_size_m)),
        gripper_hash(gripper),
    )


def cloud_crops_key(scene_id: str, warehouse: str | Path, cloud_path: str) -> str:
    """The key of a scene's candidate crops: its ``cloud_pairs`` shard's fingerprint (the
    cloud_pairs task's key: every input of the cloud file) and the cloud file's path."""
    return stage_key(
        "cloud-crops", scene_id, _fingerprint(warehouse, "cloud_pairs", scene_id), cloud_path
    )


def train_key(config: TrainConfig, inputs: dict) -> str:
    """The split, the crops (their keys), the samples and the training config."""
    return stage_key(
        "train",
        inputs["split_hash"],
        *inputs["crop_keys"],
        inputs["samples_digest"],
        train_config_hash(config),
    )


def predict_key(model_id: str, checkpoint: str | Path, inputs: dict) -> str:
    """The checkpoint file's content, the model id its predictions are filed under, the
    crops and samples evaluated."""
    return stage_key(
        "predict",
        model_id,
        file_hash(checkpoint)[:16],
        *inputs["crop_keys"],
        inputs["samples_digest"],
    )


def predict_cloud_key(model_id: str, checkpoint: str | Path, inputs: dict) -> str:
    """``predict_key`` of a checkpoint's predictions on selection's candidates."""
    return stage_key(
        "predict-cloud",
        model_id,
        file_hash(checkpoint)[:16],
        *inputs["crop_keys"],
        inputs["samples_digest"],
    )


def analytic_key(inputs: dict, msv_max: float, gripper: str, config: RunConfig) -> str:
    """The analytic-from-cloud reference on the evaluated pairs: crops, samples, the σ_m
    normaliser, the score weights and selection constants (not the ranking methods' own:
    ``unranked``), the gripper."""
    return stage_key(
        "analytic",
        *inputs["crop_keys"],
        inputs["samples_digest"],
        repr(float(msv_max)),
        unranked(config).stage_hash("score", "select"),
        gripper_hash(gripper),
    )


def closed_loop_key(
    scene_id: str,
    warehouse: str | Path,
    config: RunConfig,
    checkpoints: Sequence[str],
    reference: Sequence[float],
) -> str:
    """The scene's ``scenes`` shard fingerprint, the judged config (rendering, score,
    selection, payload and lift), the gripper, each checkpoint's content, the score reference."""
    return stage_key(
        "closed-loop",
        scene_id,
        _fingerprint(warehouse, "scenes", scene_id),
        judged_config_hash(config),
        gripper_hash(config.sampling.gripper),
        *(file_hash(path) for path in checkpoints),
        repr(tuple(float(v) for v in reference)),
    )


def judged_config_hash(config: RunConfig) -> str:
    """The config a judged scene depends on: how its scene was rendered (without the number of
    scenes, as ``scene_stage_hash``), Q's weights, selection, the payload and the lift."""
    return hash_key(scene_stage_hash(config), config.stage_hash("score", "select", "physics"))


# The ranking methods' own settings — the lift check's and analytic_payload's centre of mass —
# at their key-neutral values: what the keys of cloud_pairs and of the analytic reference hash
# whatever they are (``unranked``: no candidate, label, lift or measure of theirs reads them).
RANKING_NEUTRAL = {
    name: value
    for name, value in KEY_NEUTRAL_FIELDS["select"].items()
    if name.startswith("cloud_lift_") or name == "payload_com"
}


def unranked(config: RunConfig) -> RunConfig:
    """``config`` with the ranking methods' own settings at their key-neutral values: what the
    keys of stages that rank nothing (cloud_pairs, the evaluated pairs' analytic reference) hash,
    so that tuning them re-runs the closed loop only."""
    return dataclasses.replace(config, select=dataclasses.replace(config.select, **RANKING_NEUTRAL))


def cloud_pairs_key(
    scene_id: str, warehouse: str | Path, config: RunConfig, reference: Sequence[float]
) -> str:
    """The scene's ``scenes`` shard fingerprint (its render key: every upstream input), the
    judged config but the ranking methods' own settings (cloud_pairs ranks nothing: tuning the
    lift check or the payload's centre re-runs the closed loop, not this stage), the gripper,
    the score reference (σ_m normaliser, class thresholds)."""
    return stage_key(
        "cloud-pairs",
        scene_id,
        _fingerprint(warehouse, "scenes", scene_id),
        judged_config_hash(unranked(config)),
        gripper_hash(config.sampling.gripper),
        repr(tuple(float(v) for v in reference)),
    )


# --------------------------------------------------------------------------- cache_key_fn of tasks
# Prefect calls these with the task's parameters (by name); each is its stage's key above.


def ingest_cache_key(context: Any, p: dict[str, Any]) -> str:
    return ingest_key(p["source"], p["config"])


def sample_cache_key(context: Any, p: dict[str, Any]) -> str:
    return sample_key(p["obj"], p["config"])


def label_cache_key(context: Any, p: dict[str, Any]) -> str:
    return label_key(p["obj"].obj, p["config"])  # obj: the sample task's SampleResult


def render_cache_key(context: Any, p: dict[str, Any]) -> str:
    return render_key(p["obj"].obj, p["scene_index"], p["config"])  # obj: a LabelResult


def payload_cache_key(context: Any, p: dict[str, Any]) -> str:
    return payload_key(p["obj"]["object_id"], p["warehouse"], p["config"])


def lift_cache_key(context: Any, p: dict[str, Any]) -> str:
    return lift_key(p["obj"], p["warehouse"], p["config"])


def reach_cache_key(context: Any, p: dict[str, Any]) -> str:
    return reach_key(p["scene"]["scene_id"], p["warehouse"], p["config"])


def crops_cache_key(context: Any, p: dict[str, Any]) -> str:
    return crops_key(p["scene"], p["warehouse"], p["voxel_size_m"], p["gripper"])


def predict_cloud_cache_key(context: Any, p: dict[str, Any]) -> str:
    return predict_cloud_key(p["model_id"], p["checkpoint"], p["inputs"])


def train_cache_key(context: Any, p: dict[str, Any]) -> str:
    return train_key(TrainConfig(**p["config"]), p["inputs"])


def predict_cache_key(context: Any, p: dict[str, Any]) -> str:
    return predict_key(p["model_id"], p["checkpoint"], p["inputs"])


def analytic_cache_key(context: Any, p: dict[str, Any]) -> str:
    return analytic_key(p["inputs"], p["msv_max"], p["gripper"], p["config"])


def closed_loop_cache_key(context: Any, p: dict[str, Any]) -> str:
    return closed_loop_key(
        p["scene_id"], p["warehouse"], p["config"], p["checkpoints"], p["reference"]
    )


def cloud_pairs_cache_key(context: Any, p: dict[str, Any]) -> str:
    return cloud_pairs_key(p["scene_id"], p["warehouse"], p["config"], p["reference"])


# --------------------------------------------------------------------------- the hit check


def outputs_intact(
    wh: Warehouse,
    fingerprint: str,
    shards: list[tuple[str, str]],
    files: list[str],
    damaged: Collection[str] = frozenset(),
) -> bool:
    """Whether a task's outputs on disk are the ones its key ``fingerprint`` wrote, undamaged.

    shards : [(table, shard key)] — every Parquet shard the task writes
    files : other files it writes (relative paths: meshes/<id>.ply, clouds/<id>.npz)
    damaged : relative paths the run's check of the manifest (``Run.check_files``) found damaged
    A task that never ran here has no outputs: not intact, and running it is what happens
    anyway.
    """
    for table, key in shards:
        path = wh.shard_path(table, key)
        if wh.relative(path) in damaged or wh.shard_fingerprint(table, key) != fingerprint:
            return False
    return all(path not in damaged and (wh.root / path).is_file() for path in files)


def outputs_lost(
    wh: Warehouse,
    shards: list[tuple[str, str]],
    files: list[str],
    damaged: Collection[str],
    recorded: Collection[str],
) -> bool:
    """Whether a task's outputs that are not intact were damaged or lost — a repair — rather
    than rewritten by another configuration: one of them is ``damaged`` (the run's check), or
    ``recorded`` in the manifest and gone from disk."""
    paths = [wh.relative(wh.shard_path(t, k)) for t, k in shards] + files
    return any(p in damaged or (p in recorded and not (wh.root / p).exists()) for p in paths)

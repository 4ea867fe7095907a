"""The learning samples (docs/spec.md §7): which (scene, pair) the model trains and is evaluated
on, the datasets built from them, and the predictions rows of a model's scores.

Pure functions of arrays and records: the flows read the committed ``learning_samples`` query
and the scenes' crops, and write what these return. numpy only; torch is imported by
``datasets`` alone (it builds the torch ``PairDataset``s).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from da2_tasks.config import TrainConfig
from da2_tasks.learning.features import SceneCrops
from schemas.records import CloudPredictions, Predictions

SPLITS = ("train", "val", "test")
EVAL_SPLITS = ("val", "test")
EVAL_SEED_OFFSET = 1_000_003  # the val/test datasets' crop draws: another stream than training's
CLOUD_PREFIX = "cloud:"  # crops keys of selection's candidates (cloud_pairs) of a scene
TRAIN_SOURCES = ("scene_pairs", "cloud_pairs", "both")  # TrainConfig.train_on


def crops_key(scene_id: str, source: str) -> str:
    """The key of a scene's crops of one source ('scene_pairs' or 'cloud_pairs')."""
    return CLOUD_PREFIX + scene_id if source == "cloud_pairs" else scene_id


def scene_of_key(key: str) -> str:
    """The scene id of a crops key (``crops_key``'s inverse)."""
    return key[len(CLOUD_PREFIX) :] if key.startswith(CLOUD_PREFIX) else key


SAMPLE_ARRAYS = (
    "pair_row",
    "pair_id",
    "object_id",
    "split",
    "label",
    "score",
    "success",
    "simulated",
)


@dataclass(frozen=True)
class Samples:
    """The learning samples of some scenes: aligned (s,) arrays; ``scene`` indexes ``scene_ids``
    (the crops keys: a scene id for its scene pairs, ``crops_key(id, 'cloud_pairs')`` for its
    candidates).

    pair_row : the pair's row in its scene's crops (``SceneCrops.pair_id``)
    success : 1 / 0 where known (a simulated lift, or a failed exact check), NaN elsewhere
    simulated : bool, where a simulated lift decided the success (a cloud_pairs row of the lift
        sample; scene pairs: False)
    """

    scene_ids: tuple[str, ...]
    scene: np.ndarray
    pair_row: np.ndarray
    pair_id: np.ndarray
    object_id: np.ndarray
    split: np.ndarray
    label: np.ndarray
    score: np.ndarray
    success: np.ndarray
    simulated: np.ndarray

    def digest(self) -> str:
        """Hash of what the samples are (scene, pair, split, label, and the success labels
        where any is known): part of the model's key."""
        h = hashlib.sha256()
        h.update(json.dumps(self.scene_ids).encode())
        for array in (self.scene, self.pair_id, self.label):
            h.update(np.ascontiguousarray(array, dtype=np.int64).tobytes())
        h.update("|".join(self.split.tolist()).encode())
        if np.isfinite(self.success).any():  # scene pairs alone: the digest of before
            h.update(np.ascontiguousarray(np.nan_to_num(self.success, nan=-1.0)).tobytes())
        return h.hexdigest()[:16]

    def take(self, rows: np.ndarray) -> Samples:
        """The samples at ``rows`` (same scene list)."""
        rows = np.asarray(rows, dtype=np.int64)
        return dataclasses.replace(
            self,
            **{name: getattr(self, name)[rows] for name in ("scene", *SAMPLE_ARRAYS)},
        )


def combine(first: Samples, second: Samples) -> Samples:
    """The samples of both (their scene lists concatenated; keys must differ)."""
    if set(first.scene_ids) & set(second.scene_ids):
        raise ValueError("samples to combine share crops keys")
    offset = len(first.scene_ids)
    return Samples(
        scene_ids=first.scene_ids + second.scene_ids,
        scene=np.concatenate([first.scene, second.scene + offset]),
        **{
            name: np.concatenate([getattr(first, name), getattr(second, name)])
            for name in SAMPLE_ARRAYS
        },
    )


def learning_samples(
    table: pa.Table, crops: Mapping[str, SceneCrops], min_points: int, source: str = "scene_pairs"
) -> Samples:
    """The (scene, pair) samples with splits and labels, restricted to scenes with crops and to
    pairs whose voxel crops both hold ≥ ``min_points`` points.

    table : the committed ``learning_samples`` query's answer (scene_id, object_id, pair_id,
        split, label, score), or ``learning_cloud_samples``' (the same and success)
    crops : crops key (``crops_key(scene_id, source)``) → its crops (read once each)
    """
    scene_col = np.asarray(
        [crops_key(s, source) for s in table.column("scene_id").to_pylist()], dtype=object
    )
    pair_col = table.column("pair_id").to_numpy().astype(np.int64)
    scene_ids = tuple(sorted(s for s in set(scene_col.tolist()) if s in crops))
    keep = np.zeros(len(scene_col), dtype=bool)
    scene_index = np.full(len(scene_col), -1, dtype=np.int64)
    pair_row = np.full(len(scene_col), -1, dtype=np.int64)
    for k, scene_id in enumerate(scene_ids):  # per scene (tens), vectorised over its pairs
        rows = np.flatnonzero(scene_col == scene_id)
        scene_crop = crops[scene_id]
        position = np.searchsorted(scene_crop.pair_id, pair_col[rows])
        position = np.minimum(position, max(len(scene_crop.pair_id) - 1, 0))
        found = (
            scene_crop.pair_id[position] == pair_col[rows]
            if len(scene_crop.pair_id)
            else np.zeros(len(rows), dtype=bool)
        )
        dense = found.copy()
        dense[found] = (scene_crop.n_points_a[position[found]] >= min_points) & (
            scene_crop.n_points_b[position[found]] >= min_points
        )
        keep[rows] = dense
        scene_index[rows] = k
        pair_row[rows] = position
    return Samples(
        scene_ids=scene_ids,
        scene=scene_index[keep],
        pair_row=pair_row[keep],
        pair_id=pair_col[keep],
        object_id=np.asarray(table.column("object_id").to_pylist(), dtype=object)[keep],
        split=np.asarray(table.column("split").to_pylist(), dtype=object)[keep],
        label=table.column("label").to_numpy().astype(np.int64)[keep],
        score=_floats(table, "score")[keep],
        success=_floats(table, "success")[keep],
        simulated=_bools(table, "simulated")[keep],
    )


def _floats(table: pa.Table, name: str) -> np.ndarray:
    """A column as float64 with NaN for NULL; all NaN when the table has no such column."""
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    column = table.column(name).cast(pa.float64())
    return column.to_numpy(zero_copy_only=False).astype(np.float64)


def _bools(table: pa.Table, name: str) -> np.ndarray:
    """A column as bool with False for NULL; all False when the table has no such column."""
    if name not in table.column_names:
        return np.zeros(table.num_rows, dtype=bool)
    column = table.column(name).fill_null(False).cast(pa.bool_())
    return column.to_numpy(zero_copy_only=False).astype(bool)


def cloud_training_rows(samples: Samples, unlabelled_per_scene: int, seed: int) -> np.ndarray:
    """Which samples of selection's candidates (crops keys with ``CLOUD_PREFIX``) train and
    evaluate: every one whose success is known, plus — in the training split only —
    ``unlabelled_per_scene`` others per scene, a seeded draw (they teach the class head only).
    Scene pairs are all kept. Returns the rows, ascending.

    A scene has ~10⁴ candidates (on the learn preset ~8,300: ~1,300 that fail an exact check,
    success 0, and ~7,000 true pairs of which ~36 are lifted): without the draw, most samples
    would be true pairs of unknown success and an epoch would hold few lifts."""
    keys = np.asarray(samples.scene_ids, dtype=object)[samples.scene]
    cloud = np.array([k.startswith(CLOUD_PREFIX) for k in keys], dtype=bool)
    keep = ~cloud | np.isfinite(samples.success)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 17]))
    rest = np.flatnonzero(cloud & ~keep & (samples.split == "train"))
    order = rest[np.lexsort((rng.random(len(rest)), samples.scene[rest]))]  # shuffled per scene
    scene = samples.scene[order]  # ascending
    rank = np.arange(len(order)) - np.searchsorted(scene, scene, side="left")  # within its scene
    keep[order[rank < unlabelled_per_scene]] = True
    return np.flatnonzero(keep)


def datasets(
    samples: Samples, crops: Mapping[str, SceneCrops], config: TrainConfig
) -> dict[str, Any]:
    """{'train', 'val', 'test'}: a ``PairDataset`` per split (yaw augmentation in training only)."""
    from da2_tasks.learning.data import PairDataset, SampleSet

    scenes = [crops[s] for s in samples.scene_ids]
    out = {}
    for name in SPLITS:
        mask = samples.split == name
        out[name] = PairDataset(
            scenes,
            SampleSet(
                samples.scene[mask],
                samples.pair_row[mask],
                samples.label[mask],
                samples.success[mask],
                samples.simulated[mask],
            ),
            config.points_per_gripper,
            config.scale_m,
            augment_yaw=config.augment_yaw and name == "train",
            seed=config.seed if name == "train" else config.seed + EVAL_SEED_OFFSET,
        )
    return out


def tie_break_keys(seed: int, scene_ids: np.ndarray, pair_id: np.ndarray) -> np.ndarray:
    """(s,) float64 U[0, 1) keys, a seeded function of (seed, scene, pair): rankings break ties
    with these, never with pair_id (docs/spec.md §8 trap)."""
    out = np.empty(len(pair_id))
    for scene in np.unique(scene_ids):  # per scene (tens)
        rows = np.flatnonzero(scene_ids == scene)
        digest = int(hashlib.sha256(f"{seed}|{scene}".encode()).hexdigest()[:16], 16)
        rng = np.random.default_rng(np.random.SeedSequence([digest]))
        keys = rng.random(int(pair_id[rows].max()) + 1)
        out[rows] = keys[pair_id[rows]]
    return out


def model_predictions(
    samples: Samples, probabilities: Mapping[str, np.ndarray], seed: int
) -> Predictions:
    """The predictions record of a model's class probabilities on the evaluation splits.

    probabilities : split → (s_split, 3 or 4) float P(bad, medium, good) (and P(success),
        unused here) of that split's samples, in sample order
    seed : the tie-break keys' seed (the training seed)
    """
    columns, p, keys = evaluated(samples, probabilities)
    return Predictions(
        **columns,
        probabilities=p[:, :3],
        tie_break=tie_break_keys(seed, keys, columns["pair_id"].astype(np.int64)),
    )


def evaluated(
    samples: Samples, probabilities: Mapping[str, np.ndarray]
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """The evaluation splits' samples (val, then test, each in sample order): their record
    columns (scene_id — the scene, not its crops key —, object_id, pair_id, split), their
    probabilities (s, k) (``probabilities``: split → (s_split, k)) and their crops keys (s,)."""
    picked = [np.flatnonzero(samples.split == split) for split in EVAL_SPLITS]
    p = [
        np.asarray(probabilities[split], dtype=np.float64).reshape(len(r), -1)
        for split, r in zip(EVAL_SPLITS, picked, strict=True)
    ]
    rows = np.concatenate(picked).astype(np.int64)
    keys = np.asarray(samples.scene_ids, dtype=object)[samples.scene[rows]]
    columns = {
        "scene_id": [scene_of_key(k) for k in keys],
        "object_id": samples.object_id[rows].tolist(),
        "pair_id": samples.pair_id[rows].astype(np.int32),
        "split": samples.split[rows].tolist(),
    }
    return columns, np.concatenate(p), keys


def cloud_predictions(
    samples: Samples, probabilities: Mapping[str, np.ndarray], seed: int
) -> CloudPredictions:
    """The cloud_predictions record of a model's scores of selection's candidates on the
    evaluation splits.

    probabilities : split → (s_split, 4) float P(bad, medium, good, success) (NaN success: the
        model has no such output), in sample order
    seed : the tie-break keys' seed (the training seed)
    """
    columns, p, keys = evaluated(samples, probabilities)
    return CloudPredictions(
        **columns,
        p_good=p[:, 2],
        p_success=p[:, 3],
        tie_break=tie_break_keys(seed, keys, columns["pair_id"].astype(np.int64)),
    )

"""Scoring selection's candidate pairs with a trained model: the one function the closed loop,
``da2 select`` and the benchmarks rank by (docs/learning.md, "Selection on a raw cloud").

- ``grasp_crops``: each grasp's crop on the cloud (``features.crop_index``, CSR), drawn once
  (``points_per_gripper`` points, ``features.sample_crops``) and scaled to the network frame:
  every pair a grasp takes part in sees the same crop, as in training each sample draws one.
- ``pair_outputs``: the model's P(bad, medium, good) and P(success) (NaN without that output)
  of candidate pairs: siamese and posed encode each grasp once and run the head over the pairs
  (N encoder passes for N grasps); paper runs per pair.
- ``score_candidates``: what a pair is ranked by — P(success) for a model that predicts it
  (posed), P(good) otherwise.

torch is imported at this module's top: only learning code paths import it.
"""

from __future__ import annotations

import numpy as np
import torch

from da2_tasks.grasps.gripper import Gripper
from da2_tasks.learning import features


def grasp_crops(
    points: np.ndarray,
    poses: np.ndarray,
    gripper: Gripper,
    points_per_gripper: int,
    scale_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Each grasp's crop in the network frame, drawn once.

    points : (n, 3) — the voxel cloud selection ran on, canonical frame [m]
    poses : (g, 4, 4) — T_canonical_tcp of the grasps
    Returns crops (g, points_per_gripper, 3) float32 (zeros for an empty crop) and counts (g,)
    int64 (the voxels in each closing volume).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    offsets, indices = features.crop_index(points, poses, gripper)
    counts = np.diff(offsets)
    crops = np.zeros((len(poses), points_per_gripper, 3), dtype=np.float32)
    rows = np.flatnonzero(counts > 0)
    if len(rows):
        chosen = features.sample_crops(offsets, indices, rows, points_per_gripper, rng)
        crops[rows] = features.network_points(np.asarray(points)[chosen], scale_m)
    return crops, counts


def pair_outputs(
    model,
    crops: np.ndarray,
    poses: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    batch: int = 4096,
    counts: np.ndarray | None = None,
) -> np.ndarray:
    """(m, 4) float64 P(bad, medium, good, success) of the pairs (index_a[i], index_b[i]) of
    grasps; P(success) NaN for a model without that output, every column NaN for a pair with an
    empty crop (``counts`` 0).

    model : a loaded model in eval mode (``checkpoint.load_checkpoint``)
    crops : (g, n, 3) network-frame crops (``grasp_crops``); poses : (g, 4, 4) T_canonical_tcp
    """
    index_a = np.asarray(index_a, dtype=np.int64)
    index_b = np.asarray(index_b, dtype=np.int64)
    m = len(index_a)
    out = np.full((m, 4), np.nan)
    points = torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32))
    pose = torch.from_numpy(np.asarray(poses, dtype=np.float32).reshape(-1, 4, 4))
    with torch.no_grad():
        encoded = None
        if hasattr(model, "encode") and len(points):  # siamese, posed: one pass per grasp
            encoded = torch.cat(
                [
                    model.encode(points[i : i + batch], pose[i : i + batch])
                    for i in range(0, len(points), batch)
                ]
            )
        for i in range(0, m, batch):
            a = torch.from_numpy(index_a[i : i + batch])
            b = torch.from_numpy(index_b[i : i + batch])
            if encoded is None:  # paper: the union of both crops, per pair
                log_probs, success = model.outputs(points[a], points[b], pose[a], pose[b])
            else:
                log_probs, success = model.head_outputs(encoded[a], encoded[b], pose[a], pose[b])
            out[i : i + batch, :3] = log_probs.exp().numpy()
            if success is not None:
                out[i : i + batch, 3] = torch.sigmoid(success).numpy()
    if counts is not None:
        empty = (np.asarray(counts)[index_a] == 0) | (np.asarray(counts)[index_b] == 0)
        out[empty] = np.nan
    return out


def ranking_column(outputs: np.ndarray) -> np.ndarray:
    """(m,) what a pair is ranked by, from ``pair_outputs``: P(success) where the model gives
    it, else P(good)."""
    outputs = np.asarray(outputs, dtype=np.float64).reshape(-1, 4)
    if np.isfinite(outputs[:, 3]).any():
        return outputs[:, 3]
    return outputs[:, 2]


def score_candidates(model, *pairs, **options) -> np.ndarray:
    """(m,) float64 — P(success) (posed) or P(good) (siamese, paper) of each candidate pair,
    NaN for a pair with an empty crop: what the closed loop and ``da2 select`` rank by.
    Arguments as ``pair_outputs`` (crops, poses, index_a, index_b; batch, counts), whose
    outputs ``ranking_column`` reduces."""
    return ranking_column(pair_outputs(model, *pairs, **options))

"""Vectorised geometry: oriented-box overlap and gripper–gripper collision.

An oriented box is a centre (3,), a rotation (3, 3) whose columns are the box axes in the
common frame, and half extents (3,) along those axes [m]. The gripper's boxes at a pose share
the pose's rotation (``Gripper.boxes_at``).
"""

from __future__ import annotations

import numpy as np

KERNEL_VERSION = "geometry-1"  # bump when box overlap or gripper collisions change their answers

from da2_tasks.grasps.gripper import Gripper

PARALLEL_EPS = 1e-9  # added to |R_ij|: keeps near-parallel edge axes (a×b ≈ 0) from separating
_NEXT = np.array([1, 2, 0])  # (i + 1) mod 3
_PREV = np.array([2, 0, 1])  # (i + 2) mod 3


def obb_overlap(
    centres_a: np.ndarray,
    rot_a: np.ndarray,
    half_a: np.ndarray,
    centres_b: np.ndarray,
    rot_b: np.ndarray,
    half_b: np.ndarray,
    eps: float = PARALLEL_EPS,
) -> np.ndarray:
    """Separating-axis test (15 axes) between batches of oriented boxes, with broadcasting.

    centres_a, centres_b : (..., 3) float64 — box centres [m]
    rot_a, rot_b : (..., 3, 3) float64 — rotations, columns = box axes
    half_a, half_b : (..., 3) float64 — half extents [m]
    eps : slack added to |R_ij| (Gottschalk et al.'s guard for near-parallel edges)
    Returns (...) bool — True where the boxes intersect (touching counts as intersecting).

    Leading dimensions broadcast, so a rotation of shape (n, 1, 1, 3, 3) against centres of
    shape (n, k, k, 3) computes each pose pair's relative rotation once.
    """
    rotation = np.matmul(np.swapaxes(rot_a, -1, -2), rot_b)  # (..., 3, 3): R_ij = a_i · b_j
    abs_rotation = np.abs(rotation) + eps
    offset = np.matmul(np.swapaxes(rot_a, -1, -2), (centres_b - centres_a)[..., None])[..., 0]
    half_a = np.asarray(half_a)
    half_b = np.asarray(half_b)

    # Axes of A: |t_i| > a_i + Σ_j b_j |R_ij|.
    radius_b_on_a = np.matmul(abs_rotation, half_b[..., None])[..., 0]
    separated = np.any(np.abs(offset) > half_a + radius_b_on_a, axis=-1)
    # Axes of B: |(Rᵀ t)_j| > Σ_i a_i |R_ij| + b_j.
    offset_on_b = np.matmul(np.swapaxes(rotation, -1, -2), offset[..., None])[..., 0]
    radius_a_on_b = np.matmul(np.swapaxes(abs_rotation, -1, -2), half_a[..., None])[..., 0]
    separated |= np.any(np.abs(offset_on_b) > radius_a_on_b + half_b, axis=-1)
    # Edge–edge axes a_i × b_j, (i, j) on the last two dimensions of shape (3, 3).
    centre_gap = np.abs(
        offset[..., _PREV, None] * rotation[..., _NEXT, :]
        - offset[..., _NEXT, None] * rotation[..., _PREV, :]
    )
    radius = (
        half_a[..., _NEXT, None] * abs_rotation[..., _PREV, :]
        + half_a[..., _PREV, None] * abs_rotation[..., _NEXT, :]
        + half_b[..., None, _NEXT] * abs_rotation[..., :, _PREV]
        + half_b[..., None, _PREV] * abs_rotation[..., :, _NEXT]
    )
    separated |= np.any(centre_gap > radius, axis=(-2, -1))
    return ~separated


def grippers_collide(
    gripper: Gripper, poses_a: np.ndarray, poses_b: np.ndarray, approach_distance_m: float
) -> np.ndarray:
    """Do two grippers (all boxes, each swept along its approach) intersect each other?

    poses_a, poses_b : (n, 4, 4) float64 — T_object_tcp of the two arms
    approach_distance_m : back-off along −z swept by every box [m]
    Returns (n,) bool — True where any box of a overlaps any box of b.
    """
    poses_a = np.asarray(poses_a, dtype=np.float64)
    poses_b = np.asarray(poses_b, dtype=np.float64)
    if len(poses_a) == 0:
        return np.zeros(0, dtype=bool)
    centres_a, rot_a, half = gripper.boxes_at(poses_a, approach_distance_m)  # (n, k, 3), (n, 3, 3)
    centres_b, rot_b, _ = gripper.boxes_at(poses_b, approach_distance_m)
    overlap = obb_overlap(
        centres_a[:, :, None],  # (n, k, 1, 3): box of a on axis 1
        rot_a[:, None, None],  # (n, 1, 1, 3, 3)
        half[:, None],  # (k, 1, 3)
        centres_b[:, None, :],  # (n, 1, k, 3): box of b on axis 2
        rot_b[:, None, None],
        half[None, :],  # (1, k, 3)
    )  # (n, k, k)
    return overlap.any(axis=(1, 2))

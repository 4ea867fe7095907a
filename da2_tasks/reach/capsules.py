"""Capsule distances in numpy: segment–segment (exact), segment–box and segment–cloud (sampled).

A capsule is a segment swept by a sphere; the distance between two capsules is the distance of
their segments minus both radii (negative: they overlap).
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Exact closest distance between segments p0–p1 and q0–q1, broadcast over leading axes.

    The closest-point parameters of the two infinite lines, clamped to [0, 1] in the order of
    Ericson (Real-Time Collision Detection, §5.1.9), which handles parallel and point-like
    segments. Coordinates are split into x, y, z arrays (3× faster than dot products over a
    last axis of 3). Arrays (..., 3) [m]; returns (...,) [m].
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    d1x, d1y, d1z = d1[..., 0], d1[..., 1], d1[..., 2]
    d2x, d2y, d2z = d2[..., 0], d2[..., 1], d2[..., 2]
    rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    a_safe = np.maximum(a, _EPS)
    e_safe = np.maximum(e, _EPS)
    denom = a * e - b * b
    s = np.where(denom > _EPS * a_safe * e_safe, (b * f - c * e) / np.maximum(denom, _EPS), 0.0)
    np.clip(s, 0.0, 1.0, out=s)
    t = (b * s + f) / e_safe
    tc = np.clip(t, 0.0, 1.0)
    s = np.where(t != tc, np.clip((b * tc - c) / a_safe, 0.0, 1.0), s)
    t = tc
    point_a = a <= _EPS
    point_e = e <= _EPS
    s = np.where(point_a, 0.0, s)
    t = np.where(point_a & ~point_e, np.clip(f / e_safe, 0.0, 1.0), t)
    s = np.where(point_e & ~point_a, np.clip(-c / a_safe, 0.0, 1.0), s)
    t = np.where(point_e, 0.0, t)
    x = rx + s * d1x - t * d2x
    y = ry + s * d1y - t * d2y
    z = rz + s * d1z - t * d2z
    return np.sqrt(x * x + y * y + z * z)


def sample_count(p0: np.ndarray, p1: np.ndarray, spacing_m: float) -> int:
    """Samples per segment that keep the batch's longest segment at most ``spacing_m`` apart."""
    length = np.linalg.norm(p1 - p0, axis=-1)
    return max(2, int(np.ceil(length.max(initial=0.0) / spacing_m)) + 1)


def segment_samples(
    p0: np.ndarray, p1: np.ndarray, spacing_m: float, count: int | None = None
) -> np.ndarray:
    """Points along each segment, at most ``spacing_m`` apart, ends included.

    p0, p1 : (..., 3). One count for the batch, set by its longest segment (or ``count``, that
    of a larger batch these rows belong to), so the result is rectangular: (..., k, 3).
    """
    k = sample_count(p0, p1, spacing_m) if count is None else count
    t = np.linspace(0.0, 1.0, k)
    return p0[..., None, :] + t[:, None] * (p1 - p0)[..., None, :]


def point_box_distance(points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Signed distance of points (..., 3) to the nearest of axis-aligned boxes (k, 3) → (...,) [m].

    Outside: the Euclidean distance; inside: minus the depth (distance to the nearest face).
    """
    best = np.full(points.shape[:-1], np.inf)
    coords = [np.ascontiguousarray(points[..., i]) for i in range(3)]  # x, y, z: 3× faster
    for lo, hi in zip(box_min, box_max, strict=True):  # a handful of boxes (table, pedestals)
        centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
        ox, oy, oz = (np.abs(coords[i] - centre[i]) - half[i] for i in range(3))
        mx, my, mz = np.maximum(ox, 0.0), np.maximum(oy, 0.0), np.maximum(oz, 0.0)
        outside = np.sqrt(mx * mx + my * my + mz * mz)
        inside = np.minimum(np.maximum(np.maximum(ox, oy), oz), 0.0)
        np.minimum(best, outside + inside, out=best)
    return best

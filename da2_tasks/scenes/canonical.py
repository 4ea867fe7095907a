"""The canonical transform of a cloud (docs/spec.md §7, paper §IV-B, eq. for T_obj←cam).

Simulation knows the poses: ``T_obj←cam = T_obj←table · T_table←cam`` (``scenes`` stores
``T_object_world`` and ``T_world_camera1/2``). A real cloud does not, so the frame is estimated:
the support plane's unit normal n_z (RANSAC on the table, oriented towards the camera) and the
mean t of the object points (those above the plane) give

    n_x = [n_z2, −n_z1, 0] / sqrt(n_z1² + n_z2²),  n_y = n_z × n_x,  R = [n_x, n_y, n_z],
    T_obj←cam = [R, t; 0, 1]⁻¹.

This frame shares z (up) with the object frame of a standing object, but its origin is the
centroid of the *visible* points and its x axis depends on the camera, so it is compared with
``canonical_from_plane`` applied to the true table normal and the true object points (the
"ground truth of the same definition"), not with T_object_world.

RANSAC, sequentially: the plane with most inliers (three-point hypotheses on a subsample,
refitted by least squares) is found and its inliers removed, up to ``canonical_max_planes``
times; the support plane is the one covering the largest **area** (occupied cells of a
``canonical_cell_m`` grid in the plane). Point counts alone would pick an object's face seen
head-on at a low elevation, where the table is foreshortened; the table is larger than the
object's faces. (A "nothing below the plane" test fails on the table's own visible side faces.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from da2_tasks.config import SceneConfig
from da2_tasks.transforms import invert_rigid  # re-exported: scenes.T_object_world is its output

KERNEL_VERSION = "canonical-1"
DEGENERATE_NORMAL = 1e-12  # |cross| below this: the three points are collinear
N_X_EPS = 1e-9  # sqrt(n_z1² + n_z2²) below this: the camera looks along n_z; n_x := camera x


class NoSupportPlane(ValueError):
    """No plane with the cloud on one side was found, or nothing stands on it."""


@dataclass(frozen=True)
class CanonicalFrame:
    """pose_object_camera : (4, 4) T_obj←cam; normal : (3,) n_z, camera frame, towards the camera;
    offset : plane n·p + offset = 0 [m]; centroid : (3,) t [m]; object_mask : (n,) bool — the
    points taken as object; n_inliers : table points."""

    pose_object_camera: np.ndarray
    normal: np.ndarray
    offset: float
    centroid: np.ndarray
    object_mask: np.ndarray
    n_inliers: int


def canonical_from_plane(normal: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """T_obj←cam (4, 4) from the support normal n_z (camera frame, unit) and the centroid t."""
    n_z = np.asarray(normal, dtype=np.float64)
    n_z = n_z / np.linalg.norm(n_z)
    norm_xy = np.hypot(n_z[0], n_z[1])
    if norm_xy < N_X_EPS:
        n_x = np.array([1.0, 0.0, 0.0])
    else:
        n_x = np.array([n_z[1], -n_z[0], 0.0]) / norm_xy
    n_y = np.cross(n_z, n_x)
    pose_camera_object = np.eye(4)
    pose_camera_object[:3, :3] = np.stack([n_x, n_y, n_z], axis=1)
    pose_camera_object[:3, 3] = centroid
    return invert_rigid(pose_camera_object)


def ground_truth_canonical(
    pose_world_camera: np.ndarray, object_points_camera: np.ndarray
) -> np.ndarray:
    """The same definition from known poses: n_z = world +z in the camera frame, t = the mean of
    the (segmented) object points.

    pose_world_camera : (4, 4) OpenCV; object_points_camera : (n, 3) camera frame [m]
    """
    normal = pose_world_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return canonical_from_plane(
        normal, np.asarray(object_points_camera, dtype=np.float64).mean(axis=0)
    )


def fit_support_plane(
    points: np.ndarray, config: SceneConfig, rng: np.random.Generator
) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC support plane of a camera-frame cloud (the camera at the origin).

    points : (n, 3) float — table and object points, camera frame [m]
    Returns normal (3,) unit, oriented towards the camera; offset [m] with n·p + offset = 0 on
    the plane (offset > 0: the camera is on the positive side); inliers (n,) bool.
    Raises NoSupportPlane.
    """
    points = np.asarray(points, dtype=np.float64)
    remaining = points
    best = None  # (area, normal, offset)
    for _ in range(config.canonical_max_planes):  # sequential RANSAC: peel off plane after plane
        if len(remaining) < 3:
            break
        plane = _ransac_plane(remaining, config, rng)
        if plane is None:
            break
        normal, offset = plane
        inliers = np.abs(remaining @ normal + offset) <= config.canonical_inlier_m
        area = _plane_area(remaining[inliers], normal, config.canonical_cell_m)
        if best is None or area > best[0]:
            best = (area, normal, offset)
        remaining = remaining[~inliers]
    if best is None or best[0] < config.canonical_min_area_m2:
        area = 0.0 if best is None else best[0]
        raise NoSupportPlane(
            f"no support plane: the largest plane covers {area:.3f} m² "
            f"(< {config.canonical_min_area_m2} m²)"
        )
    _, normal, offset = best
    return normal, offset, np.abs(points @ normal + offset) <= config.canonical_inlier_m


def _ransac_plane(
    points: np.ndarray, config: SceneConfig, rng: np.random.Generator
) -> tuple[np.ndarray, float] | None:
    """The plane with most inliers among random three-point hypotheses, refitted by least
    squares; (normal towards the origin, offset), or None when every hypothesis is degenerate."""
    n_sample = min(config.canonical_sample_points, len(points))
    sample = points[rng.choice(len(points), size=n_sample, replace=False)]  # (s, 3)
    triples = sample[
        rng.integers(0, n_sample, size=(config.canonical_ransac_iterations, 3))
    ]  # (h, 3, 3)
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])  # (h, 3)
    norms = np.linalg.norm(normals, axis=1)
    keep = norms > DEGENERATE_NORMAL
    if not keep.any():
        return None
    normals, triples = normals[keep] / norms[keep, None], triples[keep]
    offsets = -np.einsum("hi,hi->h", normals, triples[:, 0])
    inliers = (np.abs(sample @ normals.T + offsets) <= config.canonical_inlier_m).sum(
        axis=0
    )  # (h,)
    best = int(np.argmax(inliers))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(3):  # least-squares refit on the inliers, re-selected
        mask = np.abs(points @ normal + offset) <= config.canonical_inlier_m
        if mask.sum() < 3:
            break
        centre = points[mask].mean(axis=0)
        _, _, vt = np.linalg.svd(points[mask] - centre, full_matrices=False)
        normal, offset = vt[2], -float(vt[2] @ centre)
    if offset < 0.0:  # orient towards the camera at the origin
        normal, offset = -normal, -offset
    return normal, offset


def _plane_area(points: np.ndarray, normal: np.ndarray, cell_m: float) -> float:
    """Area covered by in-plane points: occupied cells of a cell_m grid in the plane [m²]."""
    if len(points) == 0:
        return 0.0
    basis = np.linalg.svd(normal[None])[2][1:]  # (2, 3): two in-plane axes
    cells = np.floor(points @ basis.T / cell_m).astype(np.int64)  # (n, 2)
    return len(np.unique(cells, axis=0)) * cell_m**2


def estimate_canonical_frame(
    points: np.ndarray, config: SceneConfig, rng: np.random.Generator
) -> CanonicalFrame:
    """T_obj←cam of a real cloud: RANSAC support plane + centroid of the points above it.

    points : (n, 3) float — the object on its support surface, camera frame (OpenCV) [m],
        cropped to the work area (nothing below the support surface)
    Object points are those more than ``canonical_min_height_m`` above the plane.
    """
    points = np.asarray(points, dtype=np.float64)
    normal, offset, inliers = fit_support_plane(points, config, rng)
    height = points @ normal + offset
    object_mask = height > config.canonical_min_height_m
    if not object_mask.any():
        raise NoSupportPlane("no point stands on the support plane")
    centroid = points[object_mask].mean(axis=0)
    return CanonicalFrame(
        pose_object_camera=canonical_from_plane(normal, centroid),
        normal=normal,
        offset=offset,
        centroid=centroid,
        object_mask=object_mask,
        n_inliers=int(inliers.sum()),
    )

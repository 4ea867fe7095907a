"""Cameras (docs/spec.md §6): intrinsics presets, OpenCV ↔ OpenGL conventions, look-at poses, and
the
two antipodal cameras of a scene.

Poses are ``T_world_camera`` in the **OpenCV** convention (x right, y down, z forward). pyrender
uses OpenGL (y up, z backward): ``T_cv = T_gl · diag(1, −1, −1, 1)`` (its own inverse).
Pure numpy; the renderer (``da2_tasks.scenes.render``) and the pictures both use these helpers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from da2_tasks.config import SceneConfig

CV_FROM_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # flips y and z: OpenGL camera axes ↔ OpenCV axes
LOOK_AT_UP = np.array([0.0, 0.0, 1.0])  # world up used to level the cameras (no roll)


# ----------------------------------------------------------------------------------------------
# Intrinsics
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera in the OpenCV convention: pixel (u, v) has its centre at (u, v).

    fx, fy : focal lengths [px]; cx, cy : principal point [px]; width, height : image size [px]
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        """(3, 3) float64 — K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_list(self) -> list[float]:
        """[fx, fy, cx, cy, width, height], the ``scenes.intrinsics`` column."""
        return [self.fx, self.fy, self.cx, self.cy, float(self.width), float(self.height)]


INTRINSICS: dict[str, Intrinsics] = {
    # Azure Kinect, 720p colour-aligned depth, as the paper's real setup (docs/spec.md §6).
    "kinect_azure": Intrinsics(631.55, 631.21, 638.44, 366.50, 1280, 720),
    # Intel RealSense D435 at 640×480: a quarter of the pixels, for quick runs.
    "realsense": Intrinsics(616.37, 616.20, 310.26, 236.60, 640, 480),
}


def intrinsics_preset(name: str) -> Intrinsics:
    """The named intrinsics preset. Raises ValueError naming the known presets."""
    if name not in INTRINSICS:
        raise ValueError(f"unknown intrinsics preset {name!r}; choose one of {sorted(INTRINSICS)}")
    return INTRINSICS[name]


# ----------------------------------------------------------------------------------------------
# Cameras
# ----------------------------------------------------------------------------------------------


def cv_from_gl(pose_gl: np.ndarray) -> np.ndarray:
    """Camera pose(s) (..., 4, 4): OpenGL convention (y up, z back) → OpenCV (y down, z forward)."""
    return pose_gl @ CV_FROM_GL


def gl_from_cv(pose_cv: np.ndarray) -> np.ndarray:
    """Camera pose(s) (..., 4, 4): OpenCV → OpenGL (the flip is its own inverse)."""
    return pose_cv @ CV_FROM_GL


def look_at_cv(eye: np.ndarray, target: np.ndarray, up: np.ndarray = LOOK_AT_UP) -> np.ndarray:
    """T_world_camera (OpenCV) of a camera at ``eye`` whose optical axis (+z) points at ``target``.

    +x (image right) = z × up, +y (image down) = z × x: the image is level (no roll).
    eye, target : (3,) [m]. Raises ValueError when the axis is parallel to ``up``.
    """
    z_axis = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z_axis /= np.linalg.norm(z_axis)
    x_axis = np.cross(z_axis, up)
    norm = np.linalg.norm(x_axis)
    if norm < 1e-9:
        raise ValueError("camera looks straight along the up vector; its roll is undefined")
    x_axis /= norm
    y_axis = np.cross(z_axis, x_axis)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x_axis, y_axis, z_axis, eye
    return pose


def spherical_to_position(
    target: np.ndarray, radius: np.ndarray, elevation: np.ndarray, azimuth: np.ndarray
) -> np.ndarray:
    """(k, 3) camera positions on the sphere around ``target`` [m]; angles [rad]."""
    direction = np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=-1,
    )
    return np.asarray(target)[None, :] + np.asarray(radius)[:, None] * direction


@dataclass(frozen=True)
class CameraRig:
    """The two cameras of a scene.

    poses : (2, 4, 4) float64 — T_world_camera, OpenCV convention
    radius : (2,) [m], elevation : (2,) [rad] above the table plane, azimuth : (2,) [rad], all
    about ``target`` (the look-at point, (3,) world [m])
    """

    poses: np.ndarray
    radius: np.ndarray
    elevation: np.ndarray
    azimuth: np.ndarray
    target: np.ndarray


def sample_cameras(target: np.ndarray, config: SceneConfig, rng: np.random.Generator) -> CameraRig:
    """Camera 1 uniform on the hemisphere shell, camera 2 antipodal with a perturbation
    (docs/spec.md §6).

    radius ~ U[radius_min, radius_max], elevation ~ U[elevation_min, elevation_max],
    azimuth ~ U[0, 2π); camera 2: azimuth + π + U[±jitter], elevation + U[±jitter] clipped to
    the elevation range, radius + U[±jitter] (not clipped: the spec's "± 0.05").
    """
    el_min, el_max = np.radians(config.elevation_min_deg), np.radians(config.elevation_max_deg)
    radius1 = rng.uniform(config.radius_min_m, config.radius_max_m)
    elevation1 = rng.uniform(el_min, el_max)
    azimuth1 = rng.uniform(0.0, 2.0 * np.pi)
    azimuth_jitter = np.radians(config.second_azimuth_jitter_deg)
    elevation_jitter = np.radians(config.second_elevation_jitter_deg)
    azimuth2 = azimuth1 + np.pi + rng.uniform(-azimuth_jitter, azimuth_jitter)
    elevation2 = np.clip(
        elevation1 + rng.uniform(-elevation_jitter, elevation_jitter), el_min, el_max
    )
    radius2 = radius1 + rng.uniform(-config.second_radius_jitter_m, config.second_radius_jitter_m)
    radius = np.array([radius1, radius2])
    elevation = np.array([elevation1, elevation2])
    azimuth = np.mod(np.array([azimuth1, azimuth2]), 2.0 * np.pi)
    target = np.asarray(target, dtype=np.float64)
    positions = spherical_to_position(target, radius, elevation, azimuth)
    poses = np.stack([look_at_cv(p, target) for p in positions])  # two cameras: not a hot loop
    return CameraRig(
        poses=poses, radius=radius, elevation=elevation, azimuth=azimuth, target=target
    )

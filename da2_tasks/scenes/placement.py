"""Scenes (docs/spec.md §6, paper §IV-A): an object standing on a table, seen by two antipodal
cameras.

Frames
- Object frame: as in ``grasps`` and ``pairs`` (z-up, origin at the centre of mass, docs/spec.md
§1).
- World / table frame: the table top is the plane z = 0, +z up, the table centred on the origin.
  ``T_world_object`` places the object: its "standing" stable pose, a uniform yaw, resting on
  z = 0 with its bounding box centred on the table.
- Cameras: ``T_world_camera`` in the **OpenCV** convention (x right, y down, z forward).
  pyrender uses OpenGL (y up, z backward): ``T_cv = T_gl · diag(1, −1, −1, 1)`` (its own inverse).

Randomness: every scene has its own generator (``scene_rng``), spawned from the object's stream
3, so scene k is the same whether 2 or 8 scenes are rendered and whatever the scheduling order.
Draw order within a scene: yaw, camera 1 (radius, elevation, azimuth), camera 2's perturbation
(azimuth, elevation, radius), then the depth noise of view 1 and view 2 (``render``).

Pure numpy: placement and table collisions here, cameras in ``cameras``, the render →
cloud → counts composition in ``compose``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from da2_tasks.config import SceneConfig
from da2_tasks.grasps.collision import obb_overlap
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.rng import RngStream, object_rng
from da2_tasks.scenes.cameras import CameraRig, Intrinsics, intrinsics_preset, sample_cameras

if TYPE_CHECKING:
    import trimesh

KERNEL_VERSION = "scenes-1"  # bump when placement, cameras or the per-scene composition change
STANDING_TOLERANCE = 1e-6  # stable poses whose z-alignment is within this of the best are ties


class NoStablePose(ValueError):
    """A mesh without a usable stable pose; the message is the one-line reason."""


# ----------------------------------------------------------------------------------------------
# Randomness and identity
# ----------------------------------------------------------------------------------------------


def scene_rng(seed: int, source_sha256: str, scene_index: int) -> np.random.Generator:
    """Scene ``scene_index``'s generator: child ``scene_index`` of the object's stream 3.

    Equal to ``object_rng(seed, sha, 3).bit_generator.seed_seq.spawn(n)[scene_index]`` for any
    n > scene_index, so it does not depend on how many scenes are rendered.
    """
    root = object_rng(seed, source_sha256, RngStream.SCENES).bit_generator.seed_seq
    assert isinstance(root, np.random.SeedSequence)  # default_rng(SeedSequence) keeps it
    child = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, scene_index))
    return np.random.default_rng(child)


def scene_id_for(object_id: str, scene_index: int) -> str:
    """``<object_id>-<index, 3 digits>``: readable, and stable across runs of the same object."""
    return f"{object_id}-{scene_index:03d}"


def scene_name(object_name: str, scene_index: int) -> str:
    """A scene's human name, ``<object name> scene <k>`` (``chair_00 scene 0``): what every
    progress line, Prefect task run and picture title calls it."""
    return f"{object_name} scene {scene_index}"


def scene_label(object_name: str, scene_index: int, scene_id: str) -> str:
    """The scene's name with its id beside it (``chair_00 scene 0 (4f…-000)``), where the id
    is what a user types next (``da2 show scene``) or what tells two runs' scenes apart."""
    return f"{scene_name(object_name, scene_index)} ({scene_id})"


# ----------------------------------------------------------------------------------------------
# Placement
# ----------------------------------------------------------------------------------------------


def standing_rotation(mesh: trimesh.Trimesh) -> np.ndarray:
    """Rotation of the "standing" stable pose (paper §IV-A).

    Among trimesh's stable poses (computed about the object origin, which is the centre of mass
    by docs/spec.md §1, also for non-watertight meshes), the one whose object +z axis is most
    aligned
    with world +z; ties (within ``STANDING_TOLERANCE``) go to the most probable pose.

    mesh : trimesh.Trimesh — the normalised mesh, object frame
    Returns (3, 3) float64 — R_world_object of the pose (yaw and translation are added later).
    Raises NoStablePose when trimesh finds none (degenerate hull, too few vertices).
    """
    try:
        with np.errstate(invalid="ignore", divide="ignore"):  # a flat hull's mass properties
            hull = mesh.convex_hull
            volume = hull.volume
        # trimesh loops forever unless the centre of mass is strictly inside every hull face.
        inside = np.einsum("ij,ij->i", -hull.triangles_center, hull.face_normals) < 0.0
        if not (volume > 0.0 and inside.all()):
            raise NoStablePose(
                "no stable pose: the convex hull is flat or does not contain the "
                "centre of mass (degenerate mesh)"
            )
        transforms, probabilities = mesh.compute_stable_poses(center_mass=np.zeros(3))
    except NoStablePose:
        raise
    except Exception as error:  # qhull and trimesh raise several types on degenerate hulls
        raise NoStablePose(f"stable poses failed: {type(error).__name__}: {error}") from error
    transforms = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    probabilities = np.asarray(probabilities, dtype=np.float64).reshape(-1)
    finite = np.isfinite(transforms).all(axis=(1, 2)) & np.isfinite(probabilities)
    rotations = transforms[finite, :3, :3]
    probabilities = probabilities[finite]
    if len(rotations) == 0:
        raise NoStablePose("no stable pose (the convex hull has no face to stand on)")
    alignment = rotations[:, 2, 2]  # world z component of the object's +z axis
    ties = np.flatnonzero(alignment >= alignment.max() - STANDING_TOLERANCE)
    best = ties[np.argmax(probabilities[ties])]
    rotation = rotations[best]
    if abs(np.linalg.det(rotation) - 1.0) > 1e-6:
        raise NoStablePose("the standing stable pose is not a proper rotation")
    return rotation


def yaw_rotation(yaw: float) -> np.ndarray:
    """(3, 3) rotation about world +z by ``yaw`` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def place_object(vertices: np.ndarray, rotation: np.ndarray, yaw: float) -> np.ndarray:
    """T_world_object: rotate (stable pose, then yaw), rest on z = 0, centre on the table.

    vertices : (n, 3) float64 — mesh vertices, object frame [m]
    rotation : (3, 3) — the standing rotation; yaw : [rad] about world +z
    Returns (4, 4) float64: the lowest vertex at z = 0, the bounding box centred at x = y = 0.
    """
    world_rotation = yaw_rotation(yaw) @ rotation
    rotated = vertices @ world_rotation.T  # (n, 3)
    low, high = rotated.min(axis=0), rotated.max(axis=0)
    pose = np.eye(4)
    pose[:3, :3] = world_rotation
    pose[:3, 3] = [-(low[0] + high[0]) / 2.0, -(low[1] + high[1]) / 2.0, -low[2]]
    return pose


def bounding_box_centre(vertices: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(3,) centre of the world-axis-aligned bounding box of the posed vertices [m]."""
    world = vertices @ pose[:3, :3].T + pose[:3, 3]
    return (world.min(axis=0) + world.max(axis=0)) / 2.0


# ----------------------------------------------------------------------------------------------
# Pairs in the world, table collisions
# ----------------------------------------------------------------------------------------------


def table_box(table_size_m: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The table as a box: centre (3,) and half extents (3,) [m]; its top face is z = 0."""
    size = np.asarray(table_size_m, dtype=np.float64)
    return np.array([0.0, 0.0, -size[2] / 2.0]), size / 2.0


def poses_in_world(pose_world_object: np.ndarray, poses_object: np.ndarray) -> np.ndarray:
    """(n, 4, 4) T_world_tcp = T_world_object · T_object_tcp."""
    return np.einsum("ij,njk->nik", pose_world_object, poses_object)


def table_collisions(
    gripper: Gripper,
    poses_world: np.ndarray,
    approach_distance_m: float,
    table_size_m: tuple[float, float, float],
) -> np.ndarray:
    """Does the gripper (every box swept along its approach) intersect the table box?

    poses_world : (n, 4, 4) float64 — T_world_tcp
    approach_distance_m : back-off along the TCP's −z swept by every box [m]
    Returns (n,) bool.
    """
    if len(poses_world) == 0:
        return np.zeros(0, dtype=bool)
    centres, rotations, half = gripper.boxes_at(poses_world, approach_distance_m)  # (n, k, 3)
    table_centre, table_half = table_box(table_size_m)
    overlap = obb_overlap(
        centres, rotations[:, None], half, table_centre, np.eye(3), table_half
    )  # (n, k)
    return np.asarray(overlap.any(axis=1))


# ----------------------------------------------------------------------------------------------
# One scene
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenePlan:
    """Where everything is, before rendering.

    pose_world_object : (4, 4) T_world_object; yaw : [rad]; cameras : CameraRig;
    intrinsics : Intrinsics
    """

    pose_world_object: np.ndarray
    yaw: float
    cameras: CameraRig
    intrinsics: Intrinsics


def plan_scene(
    vertices: np.ndarray, rotation: np.ndarray, config: SceneConfig, rng: np.random.Generator
) -> ScenePlan:
    """Placement (uniform yaw) and the two cameras, looking at the placed bounding box's centre."""
    yaw = float(rng.uniform(0.0, 2.0 * np.pi))
    pose = place_object(vertices, rotation, yaw)
    cameras = sample_cameras(bounding_box_centre(vertices, pose), config, rng)
    return ScenePlan(pose, yaw, cameras, intrinsics_preset(config.intrinsics))

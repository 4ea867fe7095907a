"""Scenes (SPEC §6, paper §IV-A): an object standing on a table, seen by two antipodal cameras.

Frames
- Object frame: as in ``grasps`` and ``pairs`` (z-up, origin at the centre of mass, SPEC §1).
- World / table frame: the table top is the plane z = 0, +z up, the table centred on the origin.
  ``T_world_object`` places the object: its "standing" stable pose, a uniform yaw, resting on
  z = 0 with its bounding box centred on the table.
- Cameras: ``T_world_camera`` in the **OpenCV** convention (x right, y down, z forward).
  pyrender uses OpenGL (y up, z backward): ``T_cv = T_gl · diag(1, −1, −1, 1)`` (its own inverse).

Randomness: every scene has its own generator (``scene_rng``), spawned from the object's stream
3, so scene k is the same whether 2 or 8 scenes are rendered and whatever the scheduling order.
Draw order within a scene: yaw, camera 1 (radius, elevation, azimuth), camera 2's perturbation
(azimuth, elevation, radius), then the depth noise of view 1 and view 2 (``render``).

Everything here is pure numpy except ``build_scene``, which takes a renderer object (see
``da2_tasks.render.DepthRenderer``) so that this module never imports OpenGL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from da2_tasks.config import SceneConfig, object_rng
from da2_tasks.geometry import obb_overlap
from da2_tasks.gripper import Gripper

KERNEL_VERSION = "scenes-1"  # bump when placement, cameras or the per-scene composition change
RNG_STREAM_SCENES = 3  # object_rng stream of the scenes (0 ingest, 1 sampling, 2 pruning)
CV_FROM_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # flips y and z: OpenGL camera axes ↔ OpenCV axes
STANDING_TOLERANCE = 1e-6  # stable poses whose z-alignment is within this of the best are ties
LOOK_AT_UP = np.array([0.0, 0.0, 1.0])  # world up used to level the cameras (no roll)


class NoStablePose(ValueError):
    """A mesh without a usable stable pose; the message is the one-line reason."""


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
    # Azure Kinect, 720p colour-aligned depth, as the paper's real setup (SPEC §6).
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
# Randomness and identity
# ----------------------------------------------------------------------------------------------


def scene_rng(seed: int, source_sha256: str, scene_index: int) -> np.random.Generator:
    """Scene ``scene_index``'s generator: child ``scene_index`` of the object's stream 3.

    Equal to ``object_rng(seed, sha, 3).bit_generator.seed_seq.spawn(n)[scene_index]`` for any
    n > scene_index, so it does not depend on how many scenes are rendered.
    """
    root = object_rng(seed, source_sha256, RNG_STREAM_SCENES).bit_generator.seed_seq
    child = np.random.SeedSequence(root.entropy, spawn_key=tuple(root.spawn_key) + (scene_index,))
    return np.random.default_rng(child)


def scene_id_for(object_id: str, scene_index: int) -> str:
    """``<object_id>-<index, 3 digits>``: readable, and stable across runs of the same object."""
    return f"{object_id}-{scene_index:03d}"


# ----------------------------------------------------------------------------------------------
# Placement
# ----------------------------------------------------------------------------------------------


def standing_rotation(mesh) -> np.ndarray:
    """Rotation of the "standing" stable pose (paper §IV-A).

    Among trimesh's stable poses (computed about the object origin, which is the centre of mass
    by SPEC §1, also for non-watertight meshes), the one whose object +z axis is most aligned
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
            raise NoStablePose("no stable pose: the convex hull is flat or does not contain the "
                               "centre of mass (degenerate mesh)")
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
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)],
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
    """Camera 1 uniform on the hemisphere shell, camera 2 antipodal with a perturbation (SPEC §6).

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
    elevation2 = np.clip(elevation1 + rng.uniform(-elevation_jitter, elevation_jitter), el_min, el_max)
    radius2 = radius1 + rng.uniform(-config.second_radius_jitter_m, config.second_radius_jitter_m)
    radius = np.array([radius1, radius2])
    elevation = np.array([elevation1, elevation2])
    azimuth = np.mod(np.array([azimuth1, azimuth2]), 2.0 * np.pi)
    target = np.asarray(target, dtype=np.float64)
    positions = spherical_to_position(target, radius, elevation, azimuth)
    poses = np.stack([look_at_cv(p, target) for p in positions])  # two cameras: not a hot loop
    return CameraRig(poses=poses, radius=radius, elevation=elevation, azimuth=azimuth, target=target)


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
    return overlap.any(axis=1)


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


@dataclass(frozen=True)
class SceneResult:
    """A rendered scene and its pairs.

    points : (n, 3) float32 — object points from both views, world frame [m]
    view : (n,) uint8 — 0 camera 1, 1 camera 2
    n_points_view : (2,) int64 — points per view (before any voxel downsampling)
    n_points_a, n_points_b : (m,) int32 — stored points in each gripper's closing volume
    visible : (m,) bool — both counts ≥ min_points (SPEC §7)
    table_collision : (m,) bool — either gripper or its approach intersects the table
    """

    plan: ScenePlan
    points: np.ndarray
    view: np.ndarray
    n_points_view: np.ndarray
    n_points_a: np.ndarray
    n_points_b: np.ndarray
    visible: np.ndarray
    table_collision: np.ndarray


def build_scene(
    renderer,
    mesh,
    mesh_key: str,
    rotation: np.ndarray,
    grasp_poses: np.ndarray,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    config: SceneConfig,
    gripper: Gripper,
    approach_distance_m: float,
    rng: np.random.Generator,
) -> SceneResult:
    """Place, render both views, build the object cloud, count every pair's points.

    renderer : da2_tasks.render.DepthRenderer (reused across scenes)
    mesh : trimesh.Trimesh, object frame; mesh_key : its identity (the object id), so the
    renderer uploads it once for all of the object's scenes
    rotation : (3, 3) the standing rotation (``standing_rotation``)
    grasp_poses : (g, 4, 4) T_object_tcp; grasp_a, grasp_b : (m,) indices into grasp_poses
    """
    from da2_tasks import crops, render

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    plan = plan_scene(vertices, rotation, config, rng)
    points, view, n_points_view = render.render_cloud(
        renderer, mesh, mesh_key, plan.pose_world_object, plan.cameras.poses, plan.intrinsics,
        config, rng,
    )
    poses_world = poses_in_world(plan.pose_world_object, np.asarray(grasp_poses, dtype=np.float64))
    used = np.unique(np.concatenate([grasp_a, grasp_b]))  # grasps that appear in a pair
    counts = np.zeros(len(poses_world), dtype=np.int64)
    counts[used] = crops.closing_volume_counts(points, poses_world[used], gripper)
    hits_table = np.zeros(len(poses_world), dtype=bool)
    hits_table[used] = table_collisions(gripper, poses_world[used], approach_distance_m, config.table_size_m)
    n_points_a, n_points_b = counts[grasp_a], counts[grasp_b]
    return SceneResult(
        plan=plan,
        points=points,
        view=view,
        n_points_view=n_points_view,
        n_points_a=n_points_a.astype(np.int32),
        n_points_b=n_points_b.astype(np.int32),
        visible=(n_points_a >= config.min_points) & (n_points_b >= config.min_points),
        table_collision=hits_table[grasp_a] | hits_table[grasp_b],
    )

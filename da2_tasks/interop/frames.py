"""Frame kernels between our TCP frame and the frames of the DA² authors' and ACRONYM's files.

Our frames (docs/spec.md §1). Object frame: z-up, origin at the volume centroid (area centroid if
the mesh
is not watertight), metres. A grasp is ``T_object_tcp``: origin at the midpoint of the two
contacts, **+z = approach** (palm → fingertips), **+x = closing axis from contact 2 to contact 1**,
+y = z × x.

The DA² authors' frames (dex-net's ``ParallelJawPtGrasp3D``; the fields are described in
``da2_h5``). dex-net's grasp frame has x = approach, y = axis:

- ``center`` = TCP origin; ``grasp_points`` = (contact1, contact2) of each arm.
- ``axis`` = −x_tcp (dex-net's axis runs from contact 1 to contact 2; ours from 2 to 1).
- ``angle``: dex-net builds x0 = normalise((a_y, −a_x, 0)) (x0 = (1, 0, 0) when a ∥ z) and
  z0 = x0 × a, and the approach is cos θ·x0 + sin θ·z0; so θ = atan2(z_tcp·z0, z_tcp·x0).
  Its grasp frame is (x_g, y_g, z_g) = (z_tcp, −x_tcp, −y_tcp).
- ``end_points`` = TCP (±w/2, 0, 0): end point 0 at +x (contact 1's side), end point 1 at −x.
- ``transforms`` = T_object_tcp · T_tcp_mesh with, for the authors' ``robotiq_85`` gripper
  (dex-net ``T_grasp_gripper`` = identity; ``T_mesh_gripper``: rotation ((0,1,0),(1,0,0),(0,0,−1)),
  translation (0, 0.0675, 0))::

      T_tcp_mesh = [[-1, 0, 0,  0 ],
                    [ 0, 0, 1,  0 ],
                    [ 0, 1, 0, -d ],
                    [ 0, 0, 0,  1 ]]      d = InteropConfig.da2_mesh_offset_m = 0.0675 m

  i.e. the mesh frame has x_mesh = −x_tcp (closing axis), **y_mesh = +z_tcp (approach)**,
  z_mesh = +y_tcp, and its **origin at the gripper base, d behind the TCP** along the approach;
  the authors' stick marker (``create_robotiq_marker``) has its fingertips at y_mesh = d, i.e.
  at the TCP. Where their convention may differ from ours: the mesh frame approaches along +y,
  not +z; its origin is not the TCP; dex-net's ``center`` is the midpoint of the contacts it
  found, which may differ by SDF resolution from their stored ``grasp_points``; and dex-net may
  align ``angle`` to a table (``perpendicular_table``) — a pose is always ``transforms`` exact.

ACRONYM's gripper frame (Eppner et al., ICRA 2021; ``acronym_tools``) is the frame of its
Franka panda hand's collision mesh (``data/franka_gripper_collision_mesh.stl``, which its scripts
place at ``grasps/transforms``): **+z = approach**, **±x = the fingers' closing axis**, y = z × x,
origin at the hand's base. That mesh is franka_description's hand collision mesh (``hand.stl``,
in the hand frame ``panda_hand``, whose fingers move along its y) turned +90° about z, with no
offset (vertex for vertex, to 1e-8 m): ACRONYM's x = −(hand y), its y = hand x. Its stick marker
(``create_gripper_marker``) runs from the origin up z to z = 0.066 m, across x = ±0.041 m, its
fingers from z = 0.066 to 0.112 m; Franka's fingertip centre (``hand_tcp``) is 0.1034 m along +z.

Our Franka Hand (``grippers/franka_hand.json``): TCP = ``hand_tcp``, our +x = hand y, our
+y = −(hand x). So in ACRONYM's panda frame our TCP sits at (0, 0, D) turned by π about z
(ACRONYM's x = −our x, y = −our y)::

    T_object_gripper = T_object_tcp · Translation(0, 0, −D) · Rz(π)     (Franka Hand)

For every other gripper ACRONYM has no frame of its own: we export a **panda-style frame for
our gripper**, the same axes as our TCP, D behind it::

    T_object_gripper = T_object_tcp · Translation(0, 0, −D)             (other grippers)

(D = ``acronym_tcp_depth_m``, 0.1034 m): our TCP, the contacts' midpoint, lies at (0, 0, D), the
contacts at (∓w/2, 0, D) (Franka Hand; (±w/2, 0, D) otherwise), between the marker's fingers.
The two differ only by the turn, which a symmetric jaw does not see, but ACRONYM's asymmetric
hand housing (x ∈ [−0.1004, 0.1040] m) does. Every ACRONYM export records its T_tcp_gripper
in its attributes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def translation(offset) -> np.ndarray:
    """(4, 4) pure translation by ``offset`` (3,)."""
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


def rigid_inverse(transforms: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, (..., 4, 4)."""
    inverse = np.zeros_like(transforms)
    rotation_t = np.swapaxes(transforms[..., :3, :3], -1, -2)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, transforms[..., :3, 3])
    inverse[..., 3, 3] = 1.0
    return inverse


# ----------------------------------------------------------------------------------------------
# The DA² authors' mesh frame and dex-net's angle
# ----------------------------------------------------------------------------------------------


def tcp_to_mesh(offset_m: float) -> np.ndarray:
    """(4, 4) T_tcp_mesh of the authors' Robotiq mesh frame (module docstring)."""
    return np.array(
        [
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 1.0, 0.0, -offset_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dexnet_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dex-net's unrotated basis (x0, z0) for grasp axes ``axis`` (n, 3), unit.

    x0 = normalise((a_y, −a_x, 0)), (1, 0, 0) when that is exactly zero; z0 = x0 × a.
    Returns (n, 3), (n, 3).
    """
    x0 = np.stack([axis[:, 1], -axis[:, 0], np.zeros(len(axis))], axis=1)
    norm = np.linalg.norm(x0, axis=1, keepdims=True)
    # Exactly zero, as dex-net tests it: an angle must mean the same to their code as to ours.
    x0 = np.where(norm > 0.0, x0 / np.where(norm > 0.0, norm, 1.0), np.array([1.0, 0.0, 0.0]))
    return x0, np.cross(x0, axis)


def approach_angle(axis: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """dex-net approach angle θ (n,) of approach directions (n, 3) about grasp axes (n, 3)."""
    x0, z0 = dexnet_basis(axis)
    return np.arctan2(np.sum(approach * z0, axis=1), np.sum(approach * x0, axis=1))


def approach_from_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Approach directions (n, 3) from dex-net axes (n, 3) and angles (n,)."""
    x0, z0 = dexnet_basis(axis)
    return np.cos(angle)[:, None] * x0 + np.sin(angle)[:, None] * z0


@dataclass(frozen=True)
class Da2Arms:
    """One arm's fields of the authors' layout, for n grasps (file frame).

    axis (n, 3), angle (n,), center (n, 3), end_points (n, 2, 3), transforms (n, 4, 4)
    """

    axis: np.ndarray
    angle: np.ndarray
    center: np.ndarray
    end_points: np.ndarray
    transforms: np.ndarray


def tcp_to_da2(poses: np.ndarray, max_width_m: float, mesh_offset_m: float) -> Da2Arms:
    """The authors' per-arm fields of TCP poses (n, 4, 4) T_file_tcp."""
    x_axis, z_axis, center = poses[:, :3, 0], poses[:, :3, 2], poses[:, :3, 3]
    axis = -x_axis
    half = (max_width_m / 2.0) * axis  # (n, 3)
    return Da2Arms(
        axis=axis,
        angle=approach_angle(axis, z_axis),
        center=center,
        end_points=np.stack([center - half, center + half], axis=1),
        transforms=poses @ tcp_to_mesh(mesh_offset_m),
    )


def da2_to_tcp(transforms: np.ndarray, mesh_offset_m: float) -> np.ndarray:
    """TCP poses T_file_tcp (..., 4, 4) from the authors' ``transforms`` (..., 4, 4)."""
    return transforms @ rigid_inverse(tcp_to_mesh(mesh_offset_m))


# ----------------------------------------------------------------------------------------------
# ACRONYM's gripper frame
# ----------------------------------------------------------------------------------------------


# Our grippers ACRONYM has a frame of its own for: library name → ACRONYM's gripper/type.
ACRONYM_NATIVE = {"franka_hand": "panda"}


def acronym_offset(tcp_depth_m: float, native: bool) -> np.ndarray:
    """(4, 4) T_tcp_gripper: ACRONYM's gripper frame seen from our TCP, D behind it on −z;
    ``native`` (ACRONYM's own panda frame, for our Franka Hand) turns it by π about z."""
    offset = translation((0.0, 0.0, -tcp_depth_m))
    if native:
        offset[:3, :3] = np.diag([-1.0, -1.0, 1.0])  # Rz(π)
    return offset


def tcp_to_acronym(poses: np.ndarray, tcp_depth_m: float, native: bool = False) -> np.ndarray:
    """ACRONYM ``grasps/transforms`` T_object_gripper (..., 4, 4) of TCP poses (..., 4, 4)."""
    return poses @ acronym_offset(tcp_depth_m, native)


def acronym_to_tcp(transforms: np.ndarray, tcp_depth_m: float, native: bool = False) -> np.ndarray:
    """Our T_object_tcp (..., 4, 4) of ACRONYM transforms T_object_gripper (..., 4, 4)."""
    return transforms @ rigid_inverse(acronym_offset(tcp_depth_m, native))

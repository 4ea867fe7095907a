"""Dual-arm setups as data: two arm models at poses on the table, with capsule link models.

A setup file (``arms/<name>.json``) gives one arm model (DH table, joint limits, the coupling from
the flange to the gripper's mounting face, the gripper it carries by default, capsules of the
links, the name of its exact IK)
and two arm placements (``left``, ``right``) as base poses in the world / table frame
(docs/spec.md §1: the table top is z = 0, +z up, the table centred on the origin), plus fixed
obstacles (pedestals) as boxes. Two setups ship: ``ur5e_pair`` (6 joints, standard DH) and
``fr3_pair`` (Franka FR3, 7 joints, modified DH).

Frames: frame 0 is the arm's DH base (z up, on the mounting face); frame k (k = 1..n) is the
frame after joint k: ``T_{k-1,k} = Rz(q_k) Tz(d_k) Tx(a_k) Rx(α_k)`` in the standard (Denavit–
Hartenberg) convention, joint k turning about z of frame k−1; ``T_{k-1,k} = Rx(α_k) Tx(a_k)
Rz(q_k) Tz(d_k)`` in the modified (Craig) convention, joint k turning about z of frame k (the
table's row k holds a_{k−1}, α_{k−1} and d_k, as Franka publishes it). Frame n is the tool
flange (+z out of the flange): the last joint's frame, moved by ``T_last_flange`` (identity for
the UR5e, 0.107 m along z for the FR3). The TCP frame (docs/spec.md §1: +z approach, +x closing
axis, origin at the contact midpoint) is ``T_flange_tcp = T_flange_mount @ gripper.T_flange_tcp``
beyond the flange: the arm's coupling, then the gripper file's own mounting face → TCP, so
another gripper (``load_setup(name, gripper)``, the run's ``sampling.gripper``) moves the TCP.
A capsule is a segment ``p0``–``p1`` in one of these frames swept by a sphere of ``radius_m``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from da2_tasks.grasps.gripper import Gripper, load_gripper

ARMS_DIR = Path(__file__).parent / "arms"


@dataclass(frozen=True)
class ArmModel:
    """One arm type.

    ik : the exact inverse kinematics of the arm (``kernel.IK_SOLVERS``: 'ur5e', 'franka')
    dh_d, dh_a, dh_alpha : (n,) DH parameters [m, m, rad] of the n joints
    dh_convention : 'standard' or 'modified' (the module's docstring)
    joint_limits : (n, 2) [rad] lower, upper
    T_last_flange : (4, 4) the flange in the last joint's frame
    T_flange_tcp : (4, 4) the gripper's TCP in the flange frame (``T_flange_mount`` composed
        with the gripper's own ``T_flange_tcp``)
    T_flange_mount : (4, 4) the gripper's mounting face in the flange frame (the coupling)
    gripper : the name of the gripper ``T_flange_tcp`` holds
    capsule_frame : (c,) int — frame index (0 base … n flange) of each capsule
    capsule_p0, capsule_p1 : (c, 3) segment ends in that frame [m]
    capsule_radius : (c,) [m]
    capsule_environment : (c,) bool — checked against the table, obstacles and the object
        (the base sits on its mount; the gripper's own boxes are checked by the grasp stages)
    """

    name: str
    ik: str
    dh_d: np.ndarray
    dh_a: np.ndarray
    dh_alpha: np.ndarray
    joint_names: tuple[str, ...]
    joint_limits: np.ndarray
    T_flange_tcp: np.ndarray
    capsule_names: tuple[str, ...]
    capsule_frame: np.ndarray
    capsule_p0: np.ndarray
    capsule_p1: np.ndarray
    capsule_radius: np.ndarray
    capsule_environment: np.ndarray
    dh_convention: str = "standard"
    T_last_flange: np.ndarray = field(default_factory=lambda: np.eye(4))
    ready_rad: np.ndarray | None = None  # (n,) a ready pose for pictures (None: the UR5e's)
    T_flange_mount: np.ndarray = field(default_factory=lambda: np.eye(4))
    gripper: str = ""

    @property
    def n_capsules(self) -> int:
        return len(self.capsule_names)

    @property
    def n_joints(self) -> int:
        return len(self.dh_d)

    def frames(self, q: np.ndarray) -> np.ndarray:
        """Frames 0..n of a batch of configurations in the arm's base frame.

        q : (..., n) [rad]. Returns (..., n + 1, 4, 4) — frame 0 is the identity, frame n the
        flange.
        """
        q = np.asarray(q, dtype=np.float64)
        shape, n = q.shape[:-1], self.n_joints
        ct, st = np.cos(q), np.sin(q)
        ca, sa = np.cos(self.dh_alpha), np.sin(self.dh_alpha)
        link = np.zeros((*shape, n, 4, 4))
        if self.dh_convention == "standard":  # Rz(q) Tz(d) Tx(a) Rx(α)
            link[..., 0, 0], link[..., 0, 1], link[..., 0, 2] = ct, -st * ca, st * sa
            link[..., 1, 0], link[..., 1, 1], link[..., 1, 2] = st, ct * ca, -ct * sa
            link[..., 2, 1], link[..., 2, 2] = sa, ca
            link[..., 0, 3], link[..., 1, 3], link[..., 2, 3] = (
                self.dh_a * ct,
                self.dh_a * st,
                self.dh_d,
            )
        else:  # modified: Rx(α) Tx(a) Rz(q) Tz(d)
            link[..., 0, 0], link[..., 0, 1] = ct, -st
            link[..., 1, 0], link[..., 1, 1], link[..., 1, 2] = st * ca, ct * ca, -sa
            link[..., 2, 0], link[..., 2, 1], link[..., 2, 2] = st * sa, ct * sa, ca
            link[..., 0, 3] = self.dh_a
            link[..., 1, 3], link[..., 2, 3] = -sa * self.dh_d, ca * self.dh_d
        link[..., 3, 3] = 1.0
        frames = np.zeros((*shape, n + 1, 4, 4))
        frames[..., 0, :, :] = np.eye(4)
        for k in range(n):  # n joints: a chain product, vectorised over the batch
            frames[..., k + 1, :, :] = frames[..., k, :, :] @ link[..., k, :, :]
        if self.dh_convention != "standard" or not np.array_equal(self.T_last_flange, np.eye(4)):
            frames[..., n, :, :] = frames[..., n, :, :] @ self.T_last_flange
        return frames

    def flange(self, q: np.ndarray) -> np.ndarray:
        """T_base_flange (..., 4, 4)."""
        return self.frames(q)[..., self.n_joints, :, :]

    def tcp(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp (..., 4, 4)."""
        return self.flange(q) @ self.T_flange_tcp

    def capsules(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Capsule segment ends from frames (..., 7, 4, 4) (any common parent frame).

        Returns p0, p1 : (..., c, 3) [m].
        """
        chosen = frames[..., self.capsule_frame, :, :]  # (..., c, 4, 4)
        rot, trans = chosen[..., :3, :3], chosen[..., :3, 3]

        def apply(points: np.ndarray) -> np.ndarray:  # rot @ point + trans, summed in j order
            # written out: ~5× faster than einsum on these small axes, and the same sums
            return (
                rot[..., 0] * points[:, 0, None]
                + rot[..., 1] * points[:, 1, None]
                + rot[..., 2] * points[:, 2, None]
                + trans
            )

        return apply(self.capsule_p0), apply(self.capsule_p1)

    def manipulability(self, frames: np.ndarray) -> np.ndarray:
        """Yoshikawa's manipulability √det(J Jᵀ) of the 6×n geometric Jacobian (|det J| for
        six joints).

        frames : (..., n + 1, 4, 4) in the base frame. Returns (...,) [m³]. The value does not
        depend on the Jacobian's reference point (the shift has determinant 1), so the flange
        (on the last joint's axis) serves as the end point.
        """
        n = self.n_joints
        axes = slice(0, n) if self.dh_convention == "standard" else slice(1, n + 1)
        z = frames[..., axes, :3, 2]  # the joints' axes
        origin = frames[..., axes, :3, 3]  # a point on each axis
        end = frames[..., n, :3, 3]
        linear = np.cross(z, end[..., None, :] - origin)  # (..., n, 3)
        jacobian = np.concatenate([linear, z], axis=-1)  # (..., n joints, 6) = Jᵀ
        if n == 6:
            return np.abs(np.linalg.det(jacobian))
        gram = np.swapaxes(jacobian, -1, -2) @ jacobian  # (..., 6, 6) = J Jᵀ
        return np.sqrt(np.maximum(np.linalg.det(gram), 0.0))

    def joint_margin(self, q: np.ndarray) -> np.ndarray:
        """Smallest distance of any joint to its limit (..., ) [rad]; negative outside."""
        lower, upper = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return np.minimum(q - lower, upper - q).min(axis=-1)


@dataclass(frozen=True)
class ArmSetup:
    """A named dual-arm setup.

    arm_names : ('left', 'right')
    T_world_base : (2, 4, 4) each arm's base in the world / table frame
    obstacle_min, obstacle_max : (k, 3) fixed boxes (pedestals) in the world frame [m]
    """

    name: str
    model: ArmModel
    arm_names: tuple[str, ...]
    T_world_base: np.ndarray
    obstacle_names: tuple[str, ...]
    obstacle_min: np.ndarray
    obstacle_max: np.ndarray
    sha256: str

    def with_gripper(self, gripper: Gripper) -> ArmSetup:
        """This setup with ``gripper`` on both flanges: the TCP is the coupling composed with
        the gripper's mounting face → TCP (UR5e + 2F-85: 0.0139 + 0.1409 m, exactly the
        0.1548 m the setup file once held)."""
        T_flange_tcp = self.model.T_flange_mount @ gripper.T_flange_tcp
        T_flange_tcp.setflags(write=False)
        model = dataclasses.replace(self.model, T_flange_tcp=T_flange_tcp, gripper=gripper.name)
        return dataclasses.replace(self, model=model)


def _pose(xyz, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = xyz
    return pose


def setup_path(name: str) -> Path:
    """``arms/<name>.json``. Raises FileNotFoundError naming the known setups."""
    path = ARMS_DIR / f"{name}.json"
    if not path.is_file():
        known = sorted(p.stem for p in ARMS_DIR.glob("*.json"))
        raise FileNotFoundError(f"unknown arm setup {name!r}; known setups: {known}")
    return path


@functools.cache
def setup_hash(name: str) -> str:
    """Content hash of a setup file: editing a base pose or a capsule changes every label."""
    return hashlib.sha256(setup_path(name).read_bytes()).hexdigest()[:16]


def parse_setup(data: dict, sha256: str = "", gripper: Gripper | None = None) -> ArmSetup:
    """An ArmSetup from a setup file's parsed JSON (tests build variants this way), carrying
    ``gripper`` (None: the library gripper the file names, ``model.gripper``)."""
    m = data["model"]
    caps = m["capsules"]
    mount = m["flange_to_mount"]
    convention = m.get("dh_convention", "standard")
    if convention not in ("standard", "modified"):
        raise ValueError(
            f"setup {data.get('name')!r}: dh_convention must be 'standard' or 'modified'"
        )
    flange = m.get("last_joint_to_flange", {"xyz_m": [0.0, 0.0, 0.0], "rot_z_rad": 0.0})
    model = ArmModel(
        name=m["name"],
        ik=m["ik"],
        dh_d=np.array(m["dh_d_m"], dtype=np.float64),
        dh_a=np.array(m["dh_a_m"], dtype=np.float64),
        dh_alpha=np.array(m["dh_alpha_rad"], dtype=np.float64),
        joint_names=tuple(m["joint_names"]),
        joint_limits=np.array(m["joint_limits_rad"], dtype=np.float64),
        T_flange_tcp=np.eye(4),  # with_gripper below
        capsule_names=tuple(c["name"] for c in caps),
        capsule_frame=np.array([c["frame"] for c in caps], dtype=np.int64),
        capsule_p0=np.array([c["p0"] for c in caps], dtype=np.float64),
        capsule_p1=np.array([c["p1"] for c in caps], dtype=np.float64),
        capsule_radius=np.array([c["radius_m"] for c in caps], dtype=np.float64),
        capsule_environment=np.array([c["environment"] for c in caps], dtype=bool),
        dh_convention=convention,
        T_last_flange=_pose(flange["xyz_m"], float(flange["rot_z_rad"])),
        ready_rad=np.array(m["ready_rad"], dtype=np.float64) if "ready_rad" in m else None,
        T_flange_mount=_pose(mount["xyz_m"], float(mount["rot_z_rad"])),
    )
    arms = data["arms"]
    if [a["name"] for a in arms] != ["left", "right"]:
        raise ValueError(f"setup {data.get('name')!r}: arms must be exactly ['left', 'right']")
    obstacles = data.get("obstacles", [])
    setup = ArmSetup(
        name=data["name"],
        model=model,
        arm_names=("left", "right"),
        T_world_base=np.stack([_pose(a["base_xyz_m"], float(a["base_yaw_rad"])) for a in arms]),
        obstacle_names=tuple(o["name"] for o in obstacles),
        obstacle_min=np.array([o["min"] for o in obstacles], dtype=np.float64).reshape(-1, 3),
        obstacle_max=np.array([o["max"] for o in obstacles], dtype=np.float64).reshape(-1, 3),
        sha256=sha256,
    )
    for value in (*vars(model).values(), *vars(setup).values()):
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return setup.with_gripper(gripper or load_gripper(m["gripper"]))


def load_setup(name: str = "ur5e_pair", gripper: Gripper | None = None) -> ArmSetup:
    """Load ``arms/<name>.json`` with ``gripper`` on its flanges (None: the gripper the file
    names, its ``model.gripper``)."""
    setup = _load_setup(name)
    return setup if gripper is None else setup.with_gripper(gripper)


@functools.cache
def _load_setup(name: str) -> ArmSetup:
    path = setup_path(name)
    return parse_setup(json.loads(path.read_text()), setup_hash(name))

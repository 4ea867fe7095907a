"""Parallel-jaw grippers as data: oriented boxes in the TCP frame (docs/spec.md §2).

TCP frame: origin at the grasp centre, +z approach (palm → fingertips), +x closing axis,
+y = z × x. A gripper file (``grippers/<name>.json``, or any file a user names: docs/grippers.md)
lists axis-aligned boxes in that frame, the two finger pads among them, the closing volume, the
pad size, mass, force limit and the mounting face → TCP transform; at a pose ``T_object_tcp``
every box becomes an oriented box sharing the pose's rotation. ``load_gripper`` is the one way a
``--gripper NAME|FILE`` value becomes a Gripper, checked by ``gripper_check``.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from da2_tasks.config import GRIPPER_DIR as GRIPPER_DIR  # the library (re-exported)
from da2_tasks.config import GripperSpec
from da2_tasks.transforms import perpendicular_basis

if TYPE_CHECKING:
    import trimesh


class GripperFileError(ValueError):
    """A gripper file that ``gripper_check`` rejects: one line per problem, naming the file."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        super().__init__("\n".join(f"{source}: {problem}" for problem in problems))


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper (the file schema: docs/grippers.md).

    box_min, box_max : (k, 3) float64 — corners of the collision boxes in the TCP frame [m]
    closing_min, closing_max : (3,) float64 — the closing volume (points cropped for learning) [m]
    pad_index : (2,) int — rows of the two finger-pad boxes, the one on +x (contact 1's) first
    pad_width_m, pad_length_m : the pads' contact face across (y) and along (z) the approach [m]
    mass_kg : the gripper's mass [kg]
    force_limit_n : the largest force one jaw can press with [N]
    T_flange_tcp : (4, 4) float64 — the TCP in the frame of the gripper's mounting face
    sha256 : content hash of the file (16 hex digits): equal files, equal grippers
    """

    name: str
    max_width_m: float
    part_names: tuple[str, ...]
    box_min: np.ndarray
    box_max: np.ndarray
    closing_min: np.ndarray
    closing_max: np.ndarray
    pad_index: tuple[int, int]
    pad_width_m: float
    pad_length_m: float
    mass_kg: float
    force_limit_n: float
    T_flange_tcp: np.ndarray
    sha256: str = ""
    sources: tuple[tuple[str, str], ...] = ()

    def boxes(self, approach_distance_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Box centres and half extents in the TCP frame, optionally swept along −z.

        A box moved along its own −z by d sweeps exactly the box with z_min lowered by d,
        so the approach path of each part is one box (docs/spec.md §4).

        Returns centres (k, 3), half_extents (k, 3) [m].
        """
        box_min = self.box_min.copy()
        box_min[:, 2] -= approach_distance_m
        return (box_min + self.box_max) / 2.0, (self.box_max - box_min) / 2.0

    def boxes_at(
        self, poses: np.ndarray, approach_distance_m: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gripper's oriented boxes at a batch of poses.

        poses : (n, 4, 4) float64 — T_object_tcp
        Returns centres (n, k, 3) in the object frame, rotations (n, 3, 3) (shared by all
        boxes of a pose), half_extents (k, 3).
        """
        centres, half = self.boxes(approach_distance_m)
        rotations = poses[:, :3, :3]
        world = np.einsum("nij,kj->nki", rotations, centres) + poses[:, None, :3, 3]  # (n, k, 3)
        return world, rotations, half

    def box_meshes(self, approach_distance_m: float = 0.0) -> list[trimesh.Trimesh]:
        """trimesh boxes in the TCP frame (for pictures and independent checks)."""
        import trimesh

        centres, half = self.boxes(approach_distance_m)
        meshes = []
        for centre, h in zip(centres, half, strict=True):
            transform = np.eye(4)
            transform[:3, 3] = centre
            meshes.append(trimesh.creation.box(extents=2 * h, transform=transform))
        return meshes

    def visual_mesh(self) -> trimesh.Trimesh:
        """One mesh of the gripper at the origin TCP frame, for pictures."""
        import trimesh

        mesh = trimesh.util.concatenate(self.box_meshes())
        assert isinstance(mesh, trimesh.Trimesh)
        return mesh


def is_gripper_path(spec: str) -> bool:
    """Whether a ``--gripper NAME|FILE`` value is a path (it has a directory part or a
    ``.json`` suffix), not a library name."""
    return GripperSpec.is_path(spec)


def gripper_path(spec: str) -> Path:
    """The file a ``--gripper NAME|FILE`` value names: a path to a JSON file
    (``is_gripper_path``), else ``grippers/<NAME>.json`` of the library.

    Raises FileNotFoundError naming the missing file, or the library's grippers.
    """
    return GripperSpec.path(spec)


def library_grippers() -> list[str]:
    """Names of the grippers shipped in ``grippers/``."""
    return list(GripperSpec.library())


def gripper_sha256(spec: str) -> str:
    """Content hash (16 hex digits) of the gripper file a NAME|FILE value names: editing the
    file changes every result that depends on the gripper."""
    return GripperSpec.sha256(spec)


def load_gripper(spec: str = "robotiq_2f85") -> Gripper:
    """The gripper a ``--gripper NAME|FILE`` value names (``gripper_path``), checked.

    Raises FileNotFoundError (no such file or library gripper) or GripperFileError (a file
    ``gripper_check.check_gripper_data`` rejects, or that is not JSON). A file is re-read on
    every call and parsed once per content, so an edited file is never served stale.
    """
    path = gripper_path(spec)
    return _parse_cached(path.read_bytes(), str(path))


@functools.lru_cache(maxsize=32)
def _parse_cached(content: bytes, source: str) -> Gripper:
    from da2_tasks.grasps.gripper_check import check_gripper_data

    try:
        data = json.loads(content)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise GripperFileError(source, [f"not valid JSON: {error}"]) from None
    problems = check_gripper_data(data)
    if problems:
        raise GripperFileError(source, problems)
    return parse_gripper(data, hashlib.sha256(content).hexdigest()[:16])


def parse_gripper(data: dict, sha256: str = "") -> Gripper:
    """A Gripper from a gripper file's parsed JSON, which ``check_gripper_data`` accepted."""
    boxes = data["boxes"]
    names = tuple(b["name"] for b in boxes)
    flange = data["flange_to_tcp"]
    c, s = np.cos(float(flange["rot_z_rad"])), np.sin(float(flange["rot_z_rad"]))
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:2, :2] = [[c, -s], [s, c]]
    T_flange_tcp[:3, 3] = flange["xyz_m"]
    gripper = Gripper(
        name=data["name"],
        max_width_m=float(data["max_width_m"]),
        part_names=names,
        box_min=np.array([b["min"] for b in boxes], dtype=np.float64),
        box_max=np.array([b["max"] for b in boxes], dtype=np.float64),
        closing_min=np.array(data["closing_volume"]["min"], dtype=np.float64),
        closing_max=np.array(data["closing_volume"]["max"], dtype=np.float64),
        pad_index=(names.index(data["pads"][0]), names.index(data["pads"][1])),
        pad_width_m=float(data["pad_width_m"]),
        pad_length_m=float(data["pad_length_m"]),
        mass_kg=float(data["mass_kg"]),
        force_limit_n=float(data["force_limit_n"]),
        T_flange_tcp=T_flange_tcp,
        sha256=sha256,
        sources=tuple(sorted(data.get("sources", {}).items())),
    )
    for array in (
        gripper.box_min,
        gripper.box_max,
        gripper.closing_min,
        gripper.closing_max,
        gripper.T_flange_tcp,
    ):
        array.setflags(write=False)
    return gripper


def tcp_poses(contact1: np.ndarray, contact2: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """TCP poses from contact pairs and approach directions.

    contact1, contact2 : (n, 3) — contacts [m]; the closing axis +x points from contact 2 to 1
    approach : (n, 3) — approach directions, perpendicular to the closing axis (re-orthogonalised)
    Returns (n, 4, 4) float64 proper rigid transforms T_object_tcp.
    """
    x_axis = contact1 - contact2
    x_axis = x_axis / np.linalg.norm(x_axis, axis=1, keepdims=True)
    z_axis = approach - np.sum(approach * x_axis, axis=1, keepdims=True) * x_axis
    z_axis = z_axis / np.linalg.norm(z_axis, axis=1, keepdims=True)
    y_axis = np.cross(z_axis, x_axis)
    poses = np.zeros((len(contact1), 4, 4))
    poses[:, :3, 0] = x_axis
    poses[:, :3, 1] = y_axis
    poses[:, :3, 2] = z_axis
    poses[:, :3, 3] = (contact1 + contact2) / 2.0
    poses[:, 3, 3] = 1.0
    return poses


def approach_directions(
    closing_axis: np.ndarray, n_approach: int, offset: np.ndarray
) -> np.ndarray:
    """Evenly spaced approach directions perpendicular to each closing axis.

    closing_axis : (n, 3) unit vectors
    offset : (n,) radians — random start angle per contact pair
    Returns (n, n_approach, 3) unit vectors.
    """
    u, v = perpendicular_basis(closing_axis)
    angles = offset[:, None] + np.arange(n_approach) * (2 * np.pi / n_approach)  # (n, k)
    return np.cos(angles)[..., None] * u[:, None] + np.sin(angles)[..., None] * v[:, None]

"""Parallel-jaw grippers as data: oriented boxes in the TCP frame (docs/spec.md §2).

TCP frame: origin at the grasp centre, +z approach (palm → fingertips), +x closing axis,
+y = z × x. A gripper file (``grippers/<name>.json``) lists axis-aligned boxes in that frame;
at a pose ``T_object_tcp`` every box becomes an oriented box sharing the pose's rotation.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from da2_tasks.transforms import perpendicular_basis

if TYPE_CHECKING:
    import trimesh

GRIPPER_DIR = Path(__file__).parent / "grippers"


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper.

    box_min, box_max : (k, 3) float64 — corners of the collision boxes in the TCP frame [m]
    closing_min, closing_max : (3,) float64 — the closing volume (points cropped for learning) [m]
    """

    name: str
    max_width_m: float
    part_names: tuple[str, ...]
    box_min: np.ndarray
    box_max: np.ndarray
    closing_min: np.ndarray
    closing_max: np.ndarray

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


@functools.cache
def load_gripper(name: str = "robotiq_2f85") -> Gripper:
    """Load ``grippers/<name>.json``. Raises FileNotFoundError naming the known grippers."""
    path = GRIPPER_DIR / f"{name}.json"
    if not path.exists():
        known = sorted(p.stem for p in GRIPPER_DIR.glob("*.json"))
        raise FileNotFoundError(f"unknown gripper {name!r}; known grippers: {known}")
    data = json.loads(path.read_text())
    boxes = data["boxes"]
    gripper = Gripper(
        name=data["name"],
        max_width_m=float(data["max_width_m"]),
        part_names=tuple(b["name"] for b in boxes),
        box_min=np.array([b["min"] for b in boxes], dtype=np.float64),
        box_max=np.array([b["max"] for b in boxes], dtype=np.float64),
        closing_min=np.array(data["closing_volume"]["min"], dtype=np.float64),
        closing_max=np.array(data["closing_volume"]["max"], dtype=np.float64),
    )
    for array in (gripper.box_min, gripper.box_max, gripper.closing_min, gripper.closing_max):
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

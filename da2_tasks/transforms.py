"""Small frame helpers shared by the stages: rigid inverses and perpendicular bases.

Poses are (..., 4, 4) float64 rigid transforms ``T_a_b`` (frame b → frame a); vectors are
(n, 3). Nothing here depends on a stage, so any stage (and interop) may import it.
"""

from __future__ import annotations

import numpy as np

# A reference axis for perpendicular bases: world +z unless the axis is within ~26° of it
# (|a_z| ≥ 0.9), then +x; either keeps the cross product far from zero.
REFERENCE_SWITCH = 0.9


def invert_rigid(transforms: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms [Rᵀ, −Rᵀt; 0, 1]: (4, 4) or (..., 4, 4) float64."""
    transforms = np.asarray(transforms, dtype=np.float64)
    rotation_t = np.swapaxes(transforms[..., :3, :3], -1, -2)
    inverse = np.zeros_like(transforms)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -np.matmul(rotation_t, transforms[..., :3, 3, None])[..., 0]
    inverse[..., 3, 3] = 1.0
    return inverse


def perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal basis (u, v) of the plane perpendicular to each unit axis.

    axis : (n, 3) unit vectors. Returns u = normalise(axis × reference), v = axis × u, (n, 3).
    """
    reference = np.where(
        np.abs(axis[:, 2:3]) < REFERENCE_SWITCH,
        np.array([0.0, 0.0, 1.0]),
        np.array([1.0, 0.0, 0.0]),
    )
    u = np.cross(axis, reference)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    return u, v

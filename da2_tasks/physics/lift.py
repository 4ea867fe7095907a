"""Simulated dual-gripper lifts in MuJoCo (one scene per pair, built from arrays).

The scene, in the object frame (z up, origin at the centre of mass):

- the object: a free body of mass ``payload_kg`` with the mesh's inertia about its centre of
  mass (scaled to that mass; a box of the mesh's extents when the mesh is not watertight).
  Collision: for each grasp, the convex hull of the mesh's vertices within ``patch_margin_m``
  of the grasp's contact segment — a local convex decomposition of exactly the part the pads
  touch (MuJoCo collides convex hulls of mesh geoms). It is no full decomposition: the rest of
  the object is not there to collide with; the pairs were checked against it when sampled.
- two floating grippers of the run's gripper files (docs/grippers.md): arm 0 (grasp a) carries
  ``gripper``, arm 1 (grasp b) ``gripper_b`` (mixed pairs; None: the same). Each is a free base
  welded (a soft weld: the wrist compliance) to a mocap target at its grasp's TCP pose, with two
  prismatic jaws along the closing axis carrying its file's two finger-pad boxes, opening to its
  ``max_width_m``. The base has its gripper's mass (``mass_kg``, or ``lift_gripper_mass_kg``
  when set) spread over its other boxes as solids (their centroid and inertia): no other box
  collides (the pairs were checked against them when sampled). Each jaw is driven by its own
  position actuator whose force is limited to min(``grip_force_n``, its gripper's
  ``force_limit_n``) (``arm_grip_forces``; ``payload.gripper_limited`` bounds a one-gripper
  config the same way): once the pads touch, each presses with that force. Elliptic friction
  cones, μ as the payload stage.

Protocol: close with gravity off (the object floats, as if held at rest by the table we do not
model), gravity on and settle, lift the mocap targets by ``lift_height_m``, hold. Success: the
object rose ≥ ``success_rise_m``, moved ≤ ``max_slip_m`` and turned ≤ ``max_slip_deg``
relative to each gripper base between the closed grip and the end, and all four pads still
touch it (the rise alone passes an object resting on open jaws).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from da2_tasks.config import PhysicsConfig
from da2_tasks.grasps.gripper import Gripper, load_gripper

# lift-3: the gripper's own pads, opening, mass, centroid and inertia (lift-2: 2F-85 constants,
# 0.9 kg at 9 cm behind the TCP, 0.002 kg m² about every axis)
KERNEL_VERSION = "lift-3"  # bump when the scene or the protocol changes its output

DEFAULT_GRIPPER = "robotiq_2f85"  # the library gripper of a caller that names none
PAD_MASS_KG = 0.05  # each jaw with its pad [kg]: light beside the base, as a finger is
PATCH_MIN_THICKNESS = 5e-4  # a flat patch is thickened to ±this [m] (convex hulls need volume)
JAW_OVERTRAVEL = 0.02  # the jaw servos aim this far past closed [m]: they push, never settle


@dataclass(frozen=True)
class LiftResult:
    """One simulated lift per pair (arrays of shape (m,))."""

    success: np.ndarray  # bool
    rise_m: np.ndarray  # the object's centre of mass rise from closed grip to the end [m]
    slip_m: np.ndarray  # (m, 2): object displacement relative to each gripper base [m]
    slip_deg: np.ndarray  # (m, 2): object rotation relative to each gripper base [deg]
    pads_touching: np.ndarray  # int: pads (of 4) touching the object at the end


def inertia_at_mass(mesh, mass: float) -> np.ndarray:
    """3×3 inertia [kg m²] about the centre of mass (the origin) of the mesh scaled to ``mass``."""
    if mesh.is_watertight and mesh.volume > 0:
        return np.asarray(mesh.moment_inertia) * (mass / mesh.mass)
    return box_inertia(mesh.extents, mass)


def box_inertia(extents: np.ndarray, mass: float) -> np.ndarray:
    """3×3 inertia [kg m²] of a solid box of ``extents`` (3,) [m] and ``mass`` about its centre."""
    extents = np.asarray(extents, dtype=np.float64)
    return np.diag(mass / 12.0 * (np.sum(extents**2) - extents**2))


def grasp_patch(
    vertices: np.ndarray, p1: np.ndarray, p2: np.ndarray, margin: float, tree=None
) -> np.ndarray:
    """The mesh vertices within ``margin`` of the segment p1–p2 (a grasp's local convex part).

    tree : a ``scipy.spatial.cKDTree`` of ``vertices`` (speed only: the segment's bounding
        ball picks the candidates, in index order, so the patch is the same)
    """
    if tree is not None:
        centre, half = (p1 + p2) / 2.0, float(np.linalg.norm(p2 - p1)) / 2.0
        near_ball = np.sort(np.asarray(tree.query_ball_point(centre, half + margin), np.int64))
        vertices = vertices[near_ball]
    axis = p2 - p1
    length2 = max(float(axis @ axis), 1e-18)
    t = np.clip((vertices - p1) @ axis / length2, 0.0, 1.0)
    closest = p1 + t[:, None] * axis
    near = np.linalg.norm(vertices - closest, axis=1) <= margin
    patch = np.concatenate([vertices[near], p1[None], p2[None]])
    centred = patch - patch.mean(axis=0)
    _, sigma, vt = np.linalg.svd(centred, full_matrices=False)
    if len(patch) < 4 or sigma[-1] < PATCH_MIN_THICKNESS * np.sqrt(len(patch)):
        # (nearly) flat: thicken it by ±PATCH_MIN_THICKNESS so the hull has a volume
        offset = PATCH_MIN_THICKNESS * vt[-1]
        patch = np.concatenate([patch + offset, patch - offset])
    return patch


def fine_vertices(mesh, margin: float) -> np.ndarray:
    """The mesh's vertices after subdividing every edge longer than margin / 2, so that every
    patch of radius ``margin`` holds vertices (a coarse mesh has few, far apart)."""
    import trimesh

    vertices, _ = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=margin / 2.0, max_iter=12
    )
    return np.asarray(vertices)


def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" for v in np.ravel(values))


def _quat(rotation: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def base_inertia(gripper: Gripper, mass_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) [m, TCP frame] and inertia (3, 3) [kg m²] about it of a gripper's
    base: ``mass_kg`` spread over its boxes other than the pads as uniform solids, in
    proportion to their volumes (overlaps counted twice: a few per cent at most)."""
    rows = [k for k in range(len(gripper.box_min)) if k not in gripper.pad_index]
    lo, hi = gripper.box_min[rows], gripper.box_max[rows]
    extents = hi - lo  # (k, 3)
    volume = np.prod(extents, axis=1)
    masses = mass_kg * volume / volume.sum()
    centres = (lo + hi) / 2.0
    com = masses @ centres / mass_kg
    offset = centres - com
    own = masses[:, None] / 12.0 * (np.sum(extents**2, axis=1, keepdims=True) - extents**2)
    inertia = np.diag(own.sum(axis=0)) + np.einsum(
        "k,kij->ij",
        masses,
        np.sum(offset**2, axis=1)[:, None, None] * np.eye(3) - offset[:, :, None] * offset[:, None],
    )
    return com, inertia


def arm_grippers(
    gripper: Gripper | None, gripper_b: Gripper | None = None
) -> tuple[Gripper, Gripper]:
    """The grippers of arm 0 (grasp a) and arm 1 (grasp b): ``gripper`` (None: the library's
    2F-85) and ``gripper_b`` (None: the same; another one: mixed pairs)."""
    first = gripper or load_gripper(DEFAULT_GRIPPER)
    return first, gripper_b or first


def arm_grip_forces(
    config: PhysicsConfig, grippers: tuple[Gripper, Gripper]
) -> tuple[float, float]:
    """Each arm's jaw force [N]: min(``grip_force_n``, its gripper's ``force_limit_n``)."""
    first, second = (min(config.grip_force_n, float(g.force_limit_n)) for g in grippers)
    return first, second


def scene_xml(
    patches: list[np.ndarray],
    inertia: np.ndarray,
    poses: np.ndarray,
    config: PhysicsConfig,
    gripper: Gripper | None = None,
    gripper_b: Gripper | None = None,
) -> str:
    """MJCF of one lift: the object (convex patches), two grippers at ``poses`` (2, 4, 4).

    gripper : arm 0's boxes, opening, mass and force limit (None: the library's 2F-85)
    gripper_b : arm 1's (None: ``gripper``'s; mixed pairs: arm B's gripper)
    """
    arms = arm_grippers(gripper, gripper_b)
    grip = arm_grip_forces(config, arms)
    mass = config.payload_kg
    override = config.lift_gripper_mass_kg  # None: the gripper file's own mass
    meshes = "\n".join(f'<mesh name="patch{k}" vertex="{_fmt(p)}"/>' for k, p in enumerate(patches))
    object_geoms = "\n".join(
        f'<geom name="object{k}" type="mesh" mesh="patch{k}" group="1"/>'
        for k in range(len(patches))
    )
    i = inertia
    full_inertia = _fmt([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])
    grippers = []
    for arm, (pose, gripper) in enumerate(zip(poses, arms, strict=True)):
        half_opening = gripper.max_width_m / 2.0
        gripper_mass = gripper.mass_kg if override is None else override
        com, base = base_inertia(gripper, gripper_mass)
        base_inertial = _fmt(
            [base[0, 0], base[1, 1], base[2, 2], base[0, 1], base[0, 2], base[1, 2]]
        )
        pos, quat = _fmt(pose[:3, 3]), _fmt(_quat(pose[:3, :3]))
        fingers = []
        for side, sign, row in zip(("p", "n"), (1.0, -1.0), gripper.pad_index, strict=True):
            pad_lo, pad_hi = gripper.box_min[row], gripper.box_max[row]
            fingers.append(
                f'<body name="jaw{arm}{side}" pos="0 0 0">'
                f'<joint name="slide{arm}{side}" type="slide" axis="{-sign} 0 0" '
                f'range="0 {half_opening}" damping="{config.lift_jaw_damping}"/>'
                f'<geom name="pad{arm}{side}" type="box" size="{_fmt((pad_hi - pad_lo) / 2)}" '
                f'pos="{_fmt((pad_hi + pad_lo) / 2)}" mass="{PAD_MASS_KG}" group="2"/></body>'
            )
        grippers.append(
            f'<body name="mocap{arm}" mocap="true" pos="{pos}" quat="{quat}"/>'
            f'<body name="base{arm}" pos="{pos}" quat="{quat}"><freejoint/>'
            f'<inertial pos="{_fmt(com)}" mass="{gripper_mass}" '
            f'fullinertia="{base_inertial}"/>' + "".join(fingers) + "</body>"
        )
    welds = "".join(
        f'<weld body1="mocap{arm}" body2="base{arm}" solref="{_fmt(config.lift_weld_solref)}"/>'
        for arm in range(2)
    )
    actuators = "".join(
        f'<position joint="slide{arm}{side}" kp="{config.lift_jaw_kp}" '
        f'forcerange="{-grip[arm]} {grip[arm]}" forcelimited="true" '
        f'ctrlrange="0 {arms[arm].max_width_m / 2.0 + JAW_OVERTRAVEL}"/>'
        for arm in range(2)
        for side in ("p", "n")
    )
    excludes = "".join(
        f'<exclude body1="base{arm}" body2="jaw{arm}{side}"/>'
        for arm in range(2)
        for side in ("p", "n")
    )
    jaw_excludes = "".join(f'<exclude body1="jaw{arm}p" body2="jaw{arm}n"/>' for arm in range(2))
    return f"""<mujoco model="lift">
<option timestep="{config.lift_timestep_s}" cone="elliptic" impratio="10" gravity="0 0 0"/>
<default><geom condim="3" friction="{config.mu} 0.005 0.0001" solref="0.004 1"/></default>
<asset>{meshes}</asset>
<worldbody>
<body name="object" pos="0 0 0"><freejoint/>
<inertial pos="0 0 0" mass="{mass}" fullinertia="{full_inertia}"/>
{object_geoms}
</body>
{"".join(grippers)}
</worldbody>
<equality>{welds}</equality>
<contact>{excludes}{jaw_excludes}</contact>
<actuator>{actuators}</actuator>
</mujoco>"""


def _relative(model_data, object_id: int, base_id: int) -> np.ndarray:
    data = model_data
    rel = np.eye(4)
    r_base = data.xmat[base_id].reshape(3, 3)
    r_obj = data.xmat[object_id].reshape(3, 3)
    rel[:3, :3] = r_base.T @ r_obj
    rel[:3, 3] = r_base.T @ (data.xpos[object_id] - data.xpos[base_id])
    return rel


def simulate_lift(
    patches: list[np.ndarray],
    inertia: np.ndarray,
    poses: np.ndarray,
    config: PhysicsConfig,
    gripper: Gripper | None = None,
    gripper_b: Gripper | None = None,
) -> tuple[bool, float, np.ndarray, np.ndarray, int]:
    """Run the protocol for one pair; (success, rise, slip_m (2,), slip_deg (2,), pads).

    gripper, gripper_b : as ``scene_xml`` (None: the library's 2F-85; arm 1: arm 0's)"""
    import mujoco

    arms = arm_grippers(gripper, gripper_b)
    model = mujoco.MjModel.from_xml_string(scene_xml(patches, inertia, poses, config, *arms))
    data = mujoco.MjData(model)
    dt = model.opt.timestep
    object_id = model.body("object").id
    base_ids = [model.body(f"base{arm}").id for arm in range(2)]
    pad_geoms = {model.geom(f"pad{arm}{side}").id for arm in range(2) for side in ("p", "n")}
    object_geoms = {model.geom(f"object{k}").id for k in range(len(patches))}
    mocap_start = data.mocap_pos.copy()

    def run(seconds: float, lift_from: float = 0.0, lift_to: float = 0.0) -> None:
        steps = max(1, round(seconds / dt))
        for step in range(steps):
            frac = (step + 1) / steps
            height = lift_from + (lift_to - lift_from) * (3 * frac**2 - 2 * frac**3)
            data.mocap_pos[:] = mocap_start + np.array([0.0, 0.0, height])
            mujoco.mj_step(model, data)

    # close every jaw (force-limited: they stop on the object); actuators: arm 0's two, arm 1's
    data.ctrl[:] = np.repeat([g.max_width_m / 2.0 + JAW_OVERTRAVEL for g in arms], 2)
    run(config.lift_close_s)
    model.opt.gravity[:] = (0.0, 0.0, -config.gravity)
    run(config.lift_settle_s)
    start_z = float(data.xpos[object_id][2])
    start_rel = [_relative(data, object_id, b) for b in base_ids]
    run(config.lift_raise_s, 0.0, config.lift_height_m)
    run(config.lift_hold_s, config.lift_height_m, config.lift_height_m)
    rise = float(data.xpos[object_id][2]) - start_z
    slip_m, slip_deg = np.zeros(2), np.zeros(2)
    for arm, base in enumerate(base_ids):
        end_rel = _relative(data, object_id, base)
        slip_m[arm] = np.linalg.norm(end_rel[:3, 3] - start_rel[arm][:3, 3])
        turn = start_rel[arm][:3, :3].T @ end_rel[:3, :3]
        slip_deg[arm] = np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1.0, 1.0)))
    touching = set()
    for contact in data.contact[: data.ncon]:
        pair = {int(contact.geom1), int(contact.geom2)}
        if pair & object_geoms:
            touching |= pair & pad_geoms
    pads = len(touching)
    ok = bool(
        np.isfinite(rise)
        and rise >= config.success_rise_m
        and np.all(slip_m <= config.max_slip_m)
        and np.all(slip_deg <= config.max_slip_deg)
        and pads == 4
    )
    return ok, rise, slip_m, slip_deg, pads


def simulate_pairs(
    mesh,
    contacts: np.ndarray,
    poses: np.ndarray,
    config: PhysicsConfig,
    gripper: Gripper | None = None,
    gripper_b: Gripper | None = None,
) -> LiftResult:
    """Lifts of m pairs of one object.

    mesh : trimesh.Trimesh in the object frame; contacts : (m, 4, 3) [a.p1, a.p2, b.p1, b.p2];
    poses : (m, 2, 4, 4) T_object_tcp of grasps a and b; gripper : grasp a's gripper, and grasp
    b's unless ``gripper_b`` names another (mixed pairs) (None: the library's 2F-85). Each
    arm's jaws press with min(``config.grip_force_n``, its gripper's force limit)
    (``arm_grip_forces``).
    """
    vertices = fine_vertices(mesh, config.patch_margin_m)
    inertia = inertia_at_mass(mesh, config.payload_kg)
    return simulate_patches(vertices, inertia, contacts, poses, config, gripper, gripper_b)


def simulate_patches(
    vertices: np.ndarray,
    inertia: np.ndarray,
    contacts: np.ndarray,
    poses: np.ndarray,
    config: PhysicsConfig,
    gripper: Gripper | None = None,
    gripper_b: Gripper | None = None,
) -> LiftResult:
    """Lifts of m pairs of one object given as points: each grasp's collision part is the convex
    hull of the ``vertices`` (n, 3) within ``patch_margin_m`` of its contact segment
    (``grasp_patch``) — a fine mesh's vertices (``simulate_pairs``) or a camera cloud's points
    (selection's own lift check, ``learning.cloud_lift``); inertia (3, 3) [kg m²] about the
    frame's origin, the centre of mass. contacts, poses, gripper, gripper_b : as
    ``simulate_pairs``.
    """
    arms = arm_grippers(gripper, gripper_b)
    from scipy.spatial import cKDTree

    tree = cKDTree(vertices)  # each patch's candidates (a fine mesh has ~10⁵ vertices)
    m = len(contacts)
    success = np.zeros(m, dtype=bool)
    rise = np.zeros(m)
    slip_m, slip_deg = np.zeros((m, 2)), np.zeros((m, 2))
    pads = np.zeros(m, dtype=np.int8)
    for k in range(m):  # one simulation per pair
        patches = [
            grasp_patch(
                vertices, contacts[k, 2 * g], contacts[k, 2 * g + 1], config.patch_margin_m, tree
            )
            for g in range(2)
        ]
        try:
            success[k], rise[k], slip_m[k], slip_deg[k], pads[k] = simulate_lift(
                patches, inertia, poses[k], config, *arms
            )
        except ValueError:  # MuJoCo rejected the scene (a degenerate patch): not a success
            rise[k], slip_m[k], slip_deg[k] = np.nan, np.nan, np.nan
    return LiftResult(success, rise, slip_m, slip_deg, pads)


def sample_pairs(
    tercile: np.ndarray, max_payload_kg: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """A stratified sample of pair indices: n split over the ω-terciles, and within each
    tercile over the halves below / above its median max_payload_kg (drawn without replacement)."""
    chosen = []
    strata = []
    for t in np.unique(tercile):
        members = np.flatnonzero(tercile == t)
        median = np.median(max_payload_kg[members])
        strata += [
            members[max_payload_kg[members] <= median],
            members[max_payload_kg[members] > median],
        ]
    strata = [s for s in strata if len(s)]
    if not strata:
        return np.zeros(0, dtype=np.int64)
    quota = np.full(len(strata), n // len(strata))
    quota[: n % len(strata)] += 1
    for members, q in zip(strata, quota, strict=True):
        take = min(int(q), len(members))
        chosen.append(rng.choice(members, size=take, replace=False))
    return np.sort(np.concatenate(chosen))

"""h5 interoperability: the DA² authors' per-object layout (export and import) and ACRONYM's
single-grasp layout (export).

Our frames (SPEC §1). Object frame: z-up, origin at the volume centroid (area centroid if the mesh
is not watertight), metres. A grasp is ``T_object_tcp``: origin at the midpoint of the two
contacts, **+z = approach** (palm → fingertips), **+x = closing axis from contact 2 to contact 1**,
+y = z × x.

The authors' layout (``da2-h5``, written by their ``generate_dual_dataset*.py`` with dex-net's
``ParallelJawPtGrasp3D``), one file per object, N pairs, arm k ∈ {0, 1}::

    grasps/axis          (N, 2, 3)     dex-net grasp axis a = (p2 − p1)/‖p2 − p1‖, contact 1 → 2
    grasps/angle         (N, 2)        dex-net approach angle θ (below)
    grasps/center        (N, 2, 3)     grasp centre c = (p1 + p2)/2
    grasps/end_points    (N, 2, 2, 3)  jaw positions fully open: (c − w/2·a, c + w/2·a), w = max width
    grasps/grasp_points  (N, 4, 3)     contacts (p1, p2) of arm 0, then (p1, p2) of arm 1
    grasps/transforms    (N, 2, 4, 4)  T_object_mesh: the pose of the gripper's *mesh* frame
    grasps/qualities/Force_closure        (N, 1)
    grasps/qualities/Dexterity            (N, 1)
    grasps/qualities/Torque_optimization  (N, 1)
    object/file          bytes         mesh file, relative to a mesh root
    object/scale         float         factor applied to that file's vertices

How those fields map to our TCP frame (dex-net's grasp frame has x = approach, y = axis):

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

Their qualities are not ours: ``Force_closure`` = 1 − ω (the same as our Q_for), but
``Dexterity`` = 2·σ_min((GGᵀ)⁻¹G) and ``Torque_optimization`` = ½ + ½·v_z/‖v_f‖ of an
eigenvector of GGᵀ's largest eigenvalue (sign-dependent). Files we export store **our** measures
under the same names: Force_closure = 1 − ω, Dexterity = σ_m [m], Torque_optimization = cos θ_G.
Importing maps them back — ``pairs.omega`` = 1 − Force_closure, ``pairs.msv`` = Dexterity,
``pairs.lambda_min`` = Dexterity², ``pairs.cos_theta_g`` = Torque_optimization — and keeps the
values exactly as stored in the table ``imported_qualities``. (An import of the authors' files
therefore puts their Dexterity where σ_m goes; import them into a warehouse of their own, since
Q_dex divides by the warehouse's largest σ_m.)

Object frames of the layout. The authors' loader (``DA2_tools.load_mesh``) loads ``object/file``,
subtracts its area centroid (trimesh ``centroid``), then scales by ``object/scale``: that is the
frame of their poses. Export writes our normalised mesh translated by −(its area centroid)
(``meshes/<object_id>.ply``, scale 1), so their loader's centring is a no-op, and every pose and
point in the file frame: p_file = p_object − centroid. Import loads the mesh the authors' way (if
found under the mesh root) and moves the origin to our object frame's: the one our export
recorded (``da2py/T_file_object``), else the mesh's volume centroid when watertight (SPEC §1),
recording that offset per pair (``imported_qualities.object_origin_in_file``); without the mesh
and the record the file's frame is kept (offset 0). Meshes are stored as float32 PLY, so an
origin recomputed from a mesh is exact to ~1e-8 m. Imported objects keep the file's orientation (no z-up
reorientation).

What the layout cannot hold, and extensions. The layout stores pairs only: single grasps used by
no kept pair, normals, grasp ids, ω-terciles and our pair ids are lost. Export adds them under
``da2py/`` (``grasp_ids`` (N, 2), ``pair_ids`` (N,), ``tercile`` (N,), ``normals`` (N, 4, 3),
``lambda_min`` (N,), ``category``, ``object_id``, ``T_file_object`` (4, 4)), which the authors'
tools ignore and our import uses when present. Without them, import identifies single grasps by
equal (transforms, grasp_points) rows (``dedup_decimals``), takes normals from the mesh's closest
faces (outward; on a non-watertight mesh oriented away from the other contact) or, without a mesh,
from the closing axis (n1 = +x_tcp, n2 = −x_tcp), computes terciles by ω-rank, and orders pairs by
(tercile, ω) as the pipeline does. Imported grasps have ``cone_tan`` NaN, ``block_id`` and
``approach_index`` −1 (the layout does not record them); imported objects carry ``seed`` −1.

ACRONYM (``acronym-h5``, export only): one file per object with ``grasps/transforms`` (M, 4, 4)
= T_object_gripper of every single grasp, where ACRONYM's gripper frame is ours moved back to the
gripper's base: T_object_gripper = T_object_tcp · Translation(0, 0, −b), b =
``acronym_base_offset_m`` (default: the gripper model's depth, palm back face → TCP, 0.1409 m for
the 2F-85), +z approach and x closing as in ACRONYM's Panda frame; ``grasps/qualities/da2/``
``{n_pairs, best_score, width_m}`` per grasp; ``object/{file, scale}`` (our mesh as is, scale 1:
ACRONYM's loader does not re-centre); ``gripper/type``. ACRONYM's ``flex/object_in_gripper``
(a physics-simulation outcome) is not written: we do not simulate.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from da2_tasks.store.warehouse import Warehouse, atomic_write_bytes, write_public

DA2_FORMAT = "da2-h5"
ACRONYM_FORMAT = "acronym-h5"
FORMATS = (DA2_FORMAT, ACRONYM_FORMAT)
EXTENSION_GROUP = "da2py"
QUALITY_NAMES = ("Force_closure", "Dexterity", "Torque_optimization")
N_TERCILES = 3


class InteropError(ValueError):
    """An h5 file that does not follow the layout, or an export that cannot be made."""


@dataclass(frozen=True)
class InteropConfig:
    """Frames and tolerances of the h5 layouts."""

    gripper: str = "robotiq_2f85"  # our gripper model (max width for end_points, ACRONYM base)
    da2_mesh_offset_m: float = 0.0675  # the authors' robotiq_85 T_mesh_gripper: the mesh frame's
    #   origin lies this far behind the TCP along the approach (their marker's finger length)
    acronym_base_offset_m: float | None = None  # ACRONYM frame origin behind the TCP; None: the
    #   gripper model's depth (palm back face, −min box z: 0.1409 m for the 2F-85)
    dedup_decimals: int = 9  # without da2py/grasp_ids, arms equal to this many decimals
    #   (metres, rotation entries) are one single grasp
    import_seed: int = -1  # objects.seed of imported rows: not produced by a seeded run


# ----------------------------------------------------------------------------------------------
# Frame kernels
# ----------------------------------------------------------------------------------------------


def tcp_to_mesh(offset_m: float) -> np.ndarray:
    """(4, 4) T_tcp_mesh of the authors' Robotiq mesh frame (see the module docstring)."""
    return np.array(
        [
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 1.0, 0.0, -offset_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def rigid_inverse(transforms: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, (..., 4, 4)."""
    inverse = np.zeros_like(transforms)
    rotation_t = np.swapaxes(transforms[..., :3, :3], -1, -2)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, transforms[..., :3, 3])
    inverse[..., 3, 3] = 1.0
    return inverse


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


def translation(offset: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


# ----------------------------------------------------------------------------------------------
# Export
# ----------------------------------------------------------------------------------------------


@dataclass
class ExportSummary:
    format: str
    out_dir: Path
    files: list[Path] = field(default_factory=list)
    n_objects: int = 0
    n_rows: int = 0  # pairs (da2-h5) or single grasps (acronym-h5)
    skipped: list[str] = field(default_factory=list)


def _array(rows: list[dict], key: str, width: int) -> np.ndarray:
    return np.array([r[key] for r in rows], dtype=np.float64).reshape(len(rows), width)


def _bytes(text: str) -> np.bytes_:
    return np.bytes_(text.encode("utf-8"))


def _gripper(config: InteropConfig):
    from da2_tasks.grasps.gripper import load_gripper

    return load_gripper(config.gripper)


def export_warehouse(
    root: Path, out_dir: Path, fmt: str, config: InteropConfig = InteropConfig()
) -> ExportSummary:
    """Write one h5 file per 'ok' object with pairs (``fmt``: 'da2-h5' or 'acronym-h5'), with
    the meshes they name under ``out_dir/meshes/``."""
    from da2_tasks.store.queries import connect, rows

    if fmt not in FORMATS:
        raise InteropError(f"unknown format {fmt!r}; choose one of {FORMATS}")
    root, out_dir = Path(root), Path(out_dir)
    con = connect(root)
    summary = ExportSummary(format=fmt, out_dir=out_dir)
    gripper = _gripper(config)
    for obj in rows(con, "export_objects"):
        object_id = obj["object_id"]
        if obj["mesh_path"] is None or not (root / obj["mesh_path"]).is_file():
            summary.skipped.append(f"{object_id}: no normalised mesh in the warehouse")
            continue
        if fmt == DA2_FORMAT:
            arms = rows(con, "export_pair_arms", object_id=object_id)
            path = _export_da2_object(root, out_dir, obj, arms, gripper, config)
            summary.n_rows += len(arms)
        else:
            grasps = rows(con, "export_single_grasps", object_id=object_id)
            path = _export_acronym_object(root, out_dir, obj, grasps, gripper, config)
            summary.n_rows += len(grasps)
        summary.files.append(path)
        summary.n_objects += 1
    return summary


def _write_h5(path: Path, fill) -> Path:
    """Write an h5 file through a temporary file and os.replace (no partial file is left)."""
    import os
    import tempfile

    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".", suffix=".h5.tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as handle:
            fill(handle)
        os.chmod(tmp, 0o644)  # exports are for others to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _export_da2_object(
    root: Path, out_dir: Path, obj: dict, arms: list[dict], gripper, config: InteropConfig
) -> Path:
    from da2_tasks.objects.ingest import load_normalised

    object_id = obj["object_id"]
    mesh = load_normalised(root / obj["mesh_path"])
    centroid = np.asarray(mesh.centroid, dtype=np.float64)  # the authors' loader subtracts this
    file_from_object = translation(-centroid)  # T_file_object
    shifted = mesh.copy()
    shifted.apply_translation(-centroid)
    mesh_rel = f"meshes/{object_id}.ply"
    write_public(shifted.export(file_type="ply"), out_dir / mesh_rel)

    n = len(arms)
    poses = np.stack([_array(arms, "pose_a", 16), _array(arms, "pose_b", 16)], axis=1).reshape(
        n, 2, 4, 4
    )
    poses = file_from_object @ poses  # (n, 2, 4, 4) T_file_tcp
    fields = tcp_to_da2(poses.reshape(-1, 4, 4), gripper.max_width_m, config.da2_mesh_offset_m)
    contacts = (
        np.stack(
            [
                _array(arms, key, 3)
                for key in ("contact1_a", "contact2_a", "contact1_b", "contact2_b")
            ],
            axis=1,
        )
        - centroid
    )  # (n, 4, 3)
    normals = np.stack(
        [_array(arms, key, 3) for key in ("normal1_a", "normal2_a", "normal1_b", "normal2_b")],
        axis=1,
    )
    omega = np.array([r["omega"] for r in arms], dtype=np.float64)
    msv = np.array([r["msv"] for r in arms], dtype=np.float64)
    cos_theta_g = np.array([r["cos_theta_g"] for r in arms], dtype=np.float64)

    def fill(h5):
        group = h5.create_group("grasps")
        group["axis"] = fields.axis.reshape(n, 2, 3)
        group["angle"] = fields.angle.reshape(n, 2)
        group["center"] = fields.center.reshape(n, 2, 3)
        group["end_points"] = fields.end_points.reshape(n, 2, 2, 3)
        group["grasp_points"] = contacts
        group["transforms"] = fields.transforms.reshape(n, 2, 4, 4)
        group["qualities/Force_closure"] = (1.0 - omega).reshape(n, 1)
        group["qualities/Dexterity"] = msv.reshape(n, 1)
        group["qualities/Torque_optimization"] = cos_theta_g.reshape(n, 1)
        obj_group = h5.create_group("object")
        obj_group["file"] = _bytes(mesh_rel)
        obj_group["scale"] = 1.0
        ext = h5.create_group(EXTENSION_GROUP)
        ext.attrs["doc"] = (
            "da2 (Python reimplementation) extensions, ignored by the authors' tools; "
            "frames: da2_tasks/interop.py. Qualities hold our measures: Force_closure = "
            "1 - omega, Dexterity = sigma_m [m], Torque_optimization = cos theta_G."
        )
        ext["object_id"] = _bytes(object_id)
        ext["category"] = _bytes(obj["category"])
        ext["source_name"] = _bytes(obj["source_name"])
        ext["T_file_object"] = file_from_object
        ext["grasp_ids"] = np.array(
            [[r["grasp_a"], r["grasp_b"]] for r in arms], dtype=np.int32
        ).reshape(n, 2)
        ext["pair_ids"] = np.array([r["pair_id"] for r in arms], dtype=np.int32)
        ext["tercile"] = np.array([r["tercile"] for r in arms], dtype=np.int8)
        ext["normals"] = normals
        ext["lambda_min"] = np.array([r["lambda_min"] for r in arms], dtype=np.float64)
        ext["mesh_offset_m"] = config.da2_mesh_offset_m

    return _write_h5(out_dir / f"{object_id}.h5", fill)


def acronym_base_offset(gripper, config: InteropConfig) -> float:
    """Distance [m] from ACRONYM's gripper frame (the base) to our TCP along the approach."""
    if config.acronym_base_offset_m is not None:
        return float(config.acronym_base_offset_m)
    return float(-gripper.box_min[:, 2].min())


def _export_acronym_object(
    root: Path, out_dir: Path, obj: dict, grasps: list[dict], gripper, config: InteropConfig
) -> Path:
    object_id = obj["object_id"]
    mesh_rel = f"meshes/{object_id}.ply"
    write_public((root / obj["mesh_path"]).read_bytes(), out_dir / mesh_rel)
    m = len(grasps)
    base = acronym_base_offset(gripper, config)
    poses = _array(grasps, "pose", 16).reshape(m, 4, 4) @ translation(np.array([0.0, 0.0, -base]))

    def fill(h5):
        group = h5.create_group("grasps")
        group["transforms"] = poses
        quality = group.create_group("qualities/da2")
        quality["n_pairs"] = np.array([g["n_pairs"] for g in grasps], dtype=np.int32)
        quality["best_score"] = np.array(
            [np.nan if g["best_score"] is None else g["best_score"] for g in grasps],
            dtype=np.float64,
        )
        quality["width_m"] = np.array([g["width_m"] for g in grasps], dtype=np.float64)
        quality.attrs["doc"] = (
            "n_pairs: kept dual-arm pairs using the grasp; best_score: their best "
            "combined score (NaN: none); width_m: contact distance. Not simulated."
        )
        obj_group = h5.create_group("object")
        obj_group["file"] = _bytes(mesh_rel)
        obj_group["scale"] = 1.0
        grip = h5.create_group("gripper")
        grip["type"] = _bytes(gripper.name)
        grip["tcp_offset_m"] = base
        h5.attrs["da2py_frames"] = (
            "grasps/transforms = T_object_gripper, gripper frame at the base: "
            f"T_object_tcp @ Translation(0, 0, -{base:g}); +z approach, +x closing axis"
        )
        h5.create_group(EXTENSION_GROUP)["grasp_ids"] = np.array(
            [g["grasp_id"] for g in grasps], dtype=np.int32
        )

    return _write_h5(out_dir / f"{object_id}.h5", fill)


# ----------------------------------------------------------------------------------------------
# Import (da2-h5)
# ----------------------------------------------------------------------------------------------


@dataclass
class Da2File:
    """The arrays of one authors'-layout file (file frame), N pairs."""

    transforms: np.ndarray  # (N, 2, 4, 4)
    grasp_points: np.ndarray | None  # (N, 4, 3)
    end_points: np.ndarray | None  # (N, 2, 2, 3)
    qualities: dict[str, np.ndarray | None]  # name → (N,) as stored (None when absent)
    mesh_file: str | None
    scale: float
    extensions: dict[str, np.ndarray]  # da2py/* datasets, when present


def read_da2_file(path: Path) -> Da2File:
    """Read one file of the authors' layout. Raises InteropError naming what is missing."""
    import h5py

    try:
        handle = h5py.File(path, "r")
    except OSError as error:
        raise InteropError(f"{path}: not an h5 file ({error})") from error
    with handle as h5:
        if "grasps/transforms" not in h5:
            raise InteropError(f"{path}: no grasps/transforms (not the DA² authors' layout)")
        transforms = np.asarray(h5["grasps/transforms"], dtype=np.float64)
        if transforms.size == 0:
            transforms = transforms.reshape(0, 2, 4, 4)
        if transforms.ndim != 4 or transforms.shape[1:] != (2, 4, 4):
            raise InteropError(
                f"{path}: grasps/transforms has shape {transforms.shape}, expected (N, 2, 4, 4)"
            )
        n = len(transforms)

        def optional(name: str, shape: tuple[int, ...]):
            if name not in h5:
                return None
            data = np.asarray(h5[name], dtype=np.float64)
            if data.size == 0 and n == 0:
                return data.reshape((0,) + shape)
            if data.size != n * int(np.prod(shape)):
                raise InteropError(
                    f"{path}: {name} has shape {data.shape}, expected ({n}, {shape})"
                )
            return data.reshape((n,) + shape)

        qualities = {}
        for name in QUALITY_NAMES:
            values = optional(f"grasps/qualities/{name}", (1,))
            qualities[name] = None if values is None else values[:, 0]
        mesh_file = None
        if "object/file" in h5:
            raw = h5["object/file"][()]
            mesh_file = raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)
        scale = float(h5["object/scale"][()]) if "object/scale" in h5 else 1.0
        extensions = {}
        if EXTENSION_GROUP in h5:
            for key, dataset in h5[EXTENSION_GROUP].items():
                value = dataset[()]
                extensions[key] = (
                    value.decode("utf-8") if isinstance(value, bytes) else np.asarray(value)
                )
        return Da2File(
            transforms=transforms,
            grasp_points=optional("grasps/grasp_points", (4, 3)),
            end_points=optional("grasps/end_points", (2, 2, 3)),
            qualities=qualities,
            mesh_file=mesh_file,
            scale=scale,
            extensions=extensions,
        )


def unique_arms(
    transforms: np.ndarray, contacts: np.ndarray, decimals: int
) -> tuple[np.ndarray, np.ndarray]:
    """Single grasps of the pairs' arms: rows equal to ``decimals`` are one grasp.

    transforms : (N, 2, 4, 4); contacts : (N, 2, 2, 3)
    Returns grasp ids (N, 2) int64 numbered in order of first appearance (arm 0 before arm 1 of
    a pair), and the first (pair, arm) index of each grasp (g,) into the flattened 2N arms.
    """
    n = len(transforms)
    keys = np.concatenate([transforms.reshape(2 * n, 16), contacts.reshape(2 * n, 6)], axis=1)
    keys = np.round(keys, decimals) + 0.0  # + 0.0 folds −0.0 into 0.0
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # unique rows by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.reshape(-1)].reshape(n, 2), first[order]


def omega_terciles(omega: np.ndarray) -> np.ndarray:
    """(N,) int8 ω-tercile by rank: sorted by ω (stable), split into three equal parts."""
    tercile = np.zeros(len(omega), dtype=np.int8)
    for index, part in enumerate(np.array_split(np.argsort(omega, kind="stable"), N_TERCILES)):
        tercile[part] = index
    return tercile


@dataclass
class ImportSummary:
    in_dir: Path
    n_files: int = 0
    n_objects: int = 0
    n_pairs: int = 0
    n_grasps: int = 0
    without_mesh: list[str] = field(default_factory=list)
    object_ids: list[str] = field(default_factory=list)


def _mesh_for_import(mesh_path: Path, scale: float):
    """The mesh in the authors' frame: loaded, minus its area centroid, times ``scale``."""
    import trimesh

    mesh = trimesh.load(str(mesh_path), force="mesh", process=False)
    mesh.apply_translation(-np.asarray(mesh.centroid))
    mesh.apply_scale(scale)
    return mesh


def _closest_normals(mesh, points: np.ndarray) -> np.ndarray:
    """Face normals (n, 3) of the closest faces of ``mesh`` to ``points`` (n, 3)."""
    import trimesh

    _, _, faces = trimesh.proximity.closest_point(mesh, points)
    return np.asarray(mesh.face_normals[faces], dtype=np.float64)


def import_da2_folder(
    root: Path,
    in_dir: Path,
    meshes_dir: Path | None = None,
    config: InteropConfig = InteropConfig(),
) -> ImportSummary:
    """Load every ``*.h5`` file of the authors' layout under ``in_dir`` into the warehouse.

    meshes_dir : root the files' ``object/file`` is relative to (default: ``in_dir``)
    Each file becomes one object (id: SHA-256 of the file's bytes) with its grasps, pairs and
    ``imported_qualities`` rows (module docstring: frames and the quality mapping).
    """
    in_dir = Path(in_dir)
    if not in_dir.is_dir():
        raise InteropError(f"import folder not found: {in_dir}")
    meshes_dir = Path(meshes_dir) if meshes_dir is not None else in_dir
    wh = Warehouse(Path(root)).init()
    summary = ImportSummary(in_dir=in_dir)
    for path in sorted(in_dir.rglob("*.h5")):
        summary.n_files += 1
        object_id, n_grasps, n_pairs, has_mesh = import_da2_file(
            wh, path, in_dir, meshes_dir, config
        )
        summary.object_ids.append(object_id)
        summary.n_objects += 1
        summary.n_grasps += n_grasps
        summary.n_pairs += n_pairs
        if not has_mesh:
            summary.without_mesh.append(str(path.relative_to(in_dir)))
    wh.write_duckdb_file()
    return summary


def import_da2_file(
    wh: Warehouse,
    path: Path,
    in_dir: Path,
    meshes_dir: Path,
    config: InteropConfig = InteropConfig(),
) -> tuple[str, int, int, bool]:
    """Import one file; returns (object_id, single grasps, pairs, mesh found)."""
    data = read_da2_file(path)
    raw = path.read_bytes()
    sha = hashlib.sha256(raw).hexdigest()
    object_id = hashlib.sha256(f"{DA2_FORMAT}|{sha}".encode()).hexdigest()[:16]
    n = len(data.transforms)
    ext = data.extensions

    # Object frame: the authors' (mesh − centroid) × scale, origin moved to the volume centroid
    # (or where our own export says our object frame was).
    mesh = None
    if data.mesh_file is not None and (meshes_dir / data.mesh_file).is_file():
        mesh = _mesh_for_import(meshes_dir / data.mesh_file, data.scale)
    watertight = bool(mesh is not None and mesh.is_watertight and mesh.volume > 0)
    if "T_file_object" in ext:
        origin = np.asarray(ext["T_file_object"], dtype=np.float64).reshape(4, 4)[:3, 3]
    elif watertight:
        origin = np.asarray(mesh.center_mass, dtype=np.float64)
    else:
        origin = np.zeros(3)
    if mesh is not None:
        mesh.apply_translation(-origin)
    object_from_file = translation(-origin)

    poses = object_from_file @ da2_to_tcp(data.transforms, config.da2_mesh_offset_m)  # (n, 2, 4, 4)
    if data.grasp_points is not None:
        contacts = data.grasp_points.reshape(n, 2, 2, 3) - origin
    elif data.end_points is not None:
        contacts = data.end_points - origin  # jaw positions, not surface contacts
    else:
        half = _gripper(config).max_width_m / 2.0
        contacts = np.stack(
            [
                poses[..., :3, 3] + half * poses[..., :3, 0],
                poses[..., :3, 3] - half * poses[..., :3, 0],
            ],
            axis=2,
        )

    if "grasp_ids" in ext:
        grasp_ids = np.asarray(ext["grasp_ids"], dtype=np.int64).reshape(n, 2)
        unique_ids, first = np.unique(grasp_ids.reshape(-1), return_index=True)
    else:
        grasp_ids, first = unique_arms(poses, contacts, config.dedup_decimals)
        unique_ids = np.arange(len(first))
    flat_poses = poses.reshape(2 * n, 4, 4)[first]
    flat_contacts = contacts.reshape(2 * n, 2, 3)[first]
    if "normals" in ext:
        flat_normals = np.asarray(ext["normals"], dtype=np.float64).reshape(2 * n, 2, 3)[first]
    elif mesh is not None and len(first):
        flat_normals = _closest_normals(mesh, flat_contacts.reshape(-1, 3)).reshape(-1, 2, 3)
        if not watertight:  # outward = away from the other contact
            away = flat_contacts[:, 0] - flat_contacts[:, 1]
            sign = np.where(np.sum(flat_normals[:, 0] * away, axis=1) < 0, -1.0, 1.0)
            flat_normals[:, 0] *= sign[:, None]
            sign = np.where(np.sum(flat_normals[:, 1] * -away, axis=1) < 0, -1.0, 1.0)
            flat_normals[:, 1] *= sign[:, None]
    else:
        x_axis = flat_poses[:, :3, 0]
        flat_normals = np.stack([x_axis, -x_axis], axis=1)
    g = len(first)

    quality = {
        name: (values if values is not None else np.full(n, np.nan))
        for name, values in data.qualities.items()
    }
    omega = 1.0 - quality["Force_closure"]
    msv = quality["Dexterity"]
    lambda_min = np.asarray(ext["lambda_min"], dtype=np.float64) if "lambda_min" in ext else msv**2
    tercile = (
        np.asarray(ext["tercile"], dtype=np.int8)
        if "tercile" in ext
        else omega_terciles(np.nan_to_num(omega, nan=np.inf))
    )
    if "pair_ids" in ext:
        pair_ids = np.asarray(ext["pair_ids"], dtype=np.int32)
    else:
        order = np.lexsort((np.arange(n), np.nan_to_num(omega, nan=np.inf), tercile))
        pair_ids = np.empty(n, dtype=np.int32)
        pair_ids[order] = np.arange(n, dtype=np.int32)
    swapped = grasp_ids[:, 0] > grasp_ids[:, 1]
    grasp_a = np.where(swapped, grasp_ids[:, 1], grasp_ids[:, 0]).astype(np.int32)
    grasp_b = np.where(swapped, grasp_ids[:, 0], grasp_ids[:, 1]).astype(np.int32)
    by_pair = np.argsort(pair_ids, kind="stable")

    mesh_rel = None
    if mesh is not None:
        mesh_path = wh.mesh_path(object_id)
        atomic_write_bytes(mesh.export(file_type="ply"), mesh_path)
        mesh_rel = str(mesh_path.relative_to(wh.root))
    category = ext.get("category", "unknown")
    wh.write(
        "objects",
        object_id,
        {
            "object_id": [object_id],
            "source_path": [str(path.relative_to(in_dir))],
            "source_sha256": [sha],
            "source_name": [ext.get("source_name") or Path(data.mesh_file or path.name).stem],
            "source_set": [DA2_FORMAT],
            "category": [category if isinstance(category, str) else "unknown"],
            "status": ["ok"],
            "reason": [None],
            "scale": [data.scale],
            "extents_m": [[float(v) for v in mesh.extents] if mesh is not None else None],
            "n_vertices": [len(mesh.vertices) if mesh is not None else 0],
            "n_faces": [len(mesh.faces) if mesh is not None else 0],
            "watertight": [watertight],
            "area_m2": [float(mesh.area) if mesh is not None else None],
            "volume_m3": [float(mesh.volume) if watertight else None],
            "mesh_path": [mesh_rel],
            "seed": [config.import_seed],
        },
    )
    wh.write(
        "grasps",
        object_id,
        {
            "object_id": [object_id] * g,
            "grasp_id": unique_ids.astype(np.int32),
            "pose": list(flat_poses.reshape(g, 16)),
            "contact1": list(flat_contacts[:, 0]),
            "contact2": list(flat_contacts[:, 1]),
            "normal1": list(flat_normals[:, 0]),
            "normal2": list(flat_normals[:, 1]),
            "width_m": np.linalg.norm(flat_contacts[:, 0] - flat_contacts[:, 1], axis=1),
            "block_id": np.full(g, -1, dtype=np.int16),
            "approach_index": np.full(g, -1, dtype=np.int8),
            "cone_tan": np.full(g, np.nan),
        },
    )
    wh.write(
        "pairs",
        object_id,
        {
            "object_id": [object_id] * n,
            "pair_id": pair_ids[by_pair],
            "grasp_a": grasp_a[by_pair],
            "grasp_b": grasp_b[by_pair],
            "omega": omega[by_pair],
            "msv": msv[by_pair],
            "lambda_min": lambda_min[by_pair],
            "cos_theta_g": quality["Torque_optimization"][by_pair],
            "tercile": tercile[by_pair],
        },
    )
    wh.write(
        "imported_qualities",
        object_id,
        {
            "object_id": [object_id] * n,
            "pair_id": pair_ids[by_pair],
            "source_format": [DA2_FORMAT] * n,
            "source_file": [str(path.relative_to(in_dir))] * n,
            "source_index": by_pair.astype(np.int64),
            "arms_swapped": swapped[by_pair],
            "force_closure": _nullable(data.qualities["Force_closure"], by_pair, n),
            "dexterity": _nullable(data.qualities["Dexterity"], by_pair, n),
            "torque_optimization": _nullable(data.qualities["Torque_optimization"], by_pair, n),
            "object_origin_in_file": [list(origin)] * n,
        },
    )
    return object_id, g, n, mesh is not None


def _nullable(values: np.ndarray | None, order: np.ndarray, n: int) -> list:
    return [None] * n if values is None else [float(v) for v in values[order]]

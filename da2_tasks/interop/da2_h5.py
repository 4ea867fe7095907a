"""The DA² authors' per-object h5 layout (``da2-h5``): export, read and import.

The layout (written by their ``generate_dual_dataset*.py`` with dex-net's ``ParallelJawPtGrasp3D``),
one file per object, N pairs, arm k ∈ {0, 1}::

    grasps/axis          (N, 2, 3)     dex-net grasp axis a = (p2 − p1)/‖p2 − p1‖, contact 1 → 2
    grasps/angle         (N, 2)        dex-net approach angle θ (``frames``)
    grasps/center        (N, 2, 3)     grasp centre c = (p1 + p2)/2
    grasps/end_points    (N, 2, 2, 3)  jaws fully open: (c − w/2·a, c + w/2·a), w = max width
    grasps/grasp_points  (N, 4, 3)     contacts (p1, p2) of arm 0, then (p1, p2) of arm 1
    grasps/transforms    (N, 2, 4, 4)  T_object_mesh: the pose of the gripper's *mesh* frame
    grasps/qualities/Force_closure        (N, 1)
    grasps/qualities/Dexterity            (N, 1)
    grasps/qualities/Torque_optimization  (N, 1)
    object/file          bytes         mesh file, relative to a mesh root
    object/scale         float         factor applied to that file's vertices

How those fields map to our TCP frame: ``frames`` (module docstring).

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
point in the file frame: p_file = p_object − centroid. Import loads the mesh the authors' way
(``object/file`` under the mesh root) and moves the origin to our object frame's: the one our
export recorded (``da2py/T_file_object``), else the mesh's volume centroid when watertight
(docs/spec.md §1), else the file's (offset 0), recording that offset per pair
(``imported_qualities.object_origin_in_file``). Meshes are stored as float32 PLY, so an origin
recomputed from a mesh is exact to ~1e-8 m. Imported objects keep the file's orientation (no
z-up reorientation).

What an import refuses (the whole import, naming the file: nothing is written). A file that is
not the layout; NaN or infinite poses, points or scale; an ``object/file`` that is absolute or
goes through ``..`` (never read: the mesh root confines it), names no mesh, or a mesh that is
not there (an 'ok' object without its mesh would be one no later stage can use: give
``--meshes``).

What the layout cannot hold, and extensions. The layout stores pairs only: single grasps used by
no kept pair, normals, grasp ids, ω-terciles and our pair ids are lost. Export adds them under
``da2py/`` (``grasp_ids`` (N, 2), ``pair_ids`` (N,), ``tercile`` (N,), ``normals`` (N, 4, 3),
``lambda_min`` (N,), ``category``, ``object_id``, ``source_sha256``, ``split``, ``T_file_object``
(4, 4), ``gripper`` (2,) — each arm's gripper, the name of the gripper file the run sampled with
(``common.export_gripper``) — and ``pair_lift_success`` (N,) int8 — 1/0 where the physics stage
simulated the pair's lift, −1 where it did not — when a ``pair_lifts`` table exists), which the
authors' tools ignore and our import uses when present. The file's root attributes record the
export's split and label thresholds (``common``) and the gripper (``da2_gripper``,
``da2_gripper_sha256``, ``da2_gripper_max_width_m``: the opening of ``end_points``). The layout
itself names no gripper: its ``transforms`` place the authors' ``robotiq_85`` mesh frame, and
ours are in that frame (``frames``) whichever gripper the run used. Without the extensions,
import identifies single grasps by equal (transforms, grasp_points) rows (``dedup_decimals``),
takes normals from the mesh's closest faces (outward; on a non-watertight mesh oriented away
from the other contact), computes terciles by ω-rank, and orders pairs by (tercile, ω) as the
pipeline does. Imported grasps have ``cone_tan`` NaN, ``block_id`` and ``approach_index`` −1 (the
layout does not record them: the defaults of ``schemas.records.GraspSet``); imported objects
carry ``seed`` −1.

Importing our own export does not double a dataset. A file is skipped, with a message, when its
``da2py/object_id`` is already an object of the warehouse or its ``da2py/source_sha256`` an
object's ``source_sha256`` (exported from a mesh that is here), when its bytes' SHA-256 is an
object's ``source_sha256`` (the same file imported before), or when it holds the same exported
grasps as an object here: as many pairs, with equal sorted ω and σ_m (frame-free measures, to
``match_tol``) — our export with its extensions stripped, say.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from da2_tasks.config import InteropConfig
from da2_tasks.interop.common import (
    ExportMetadata,
    ExportSummary,
    InteropError,
    arm_grippers,
    array,
    confined,
    export_objects,
    gripper_model,
    staged_import,
    write_h5,
    write_text,
)
from da2_tasks.interop.frames import da2_to_tcp, tcp_to_da2, translation
from da2_tasks.store.files import atomic_write_bytes, write_public
from da2_tasks.store.warehouse import Warehouse
from schemas.records import GraspSet, ImportedQualities, PairSet

DA2_FORMAT = "da2-h5"
EXTENSION_GROUP = "da2py"
QUALITY_NAMES = ("Force_closure", "Dexterity", "Torque_optimization")
N_TERCILES = 3


# ----------------------------------------------------------------------------------------------
# Export
# ----------------------------------------------------------------------------------------------


def export_da2(
    con,
    root: Path,
    out_dir: Path,
    metadata: ExportMetadata,
    config: InteropConfig = InteropConfig(),
) -> ExportSummary:
    """Write one authors'-layout file per 'ok' object with pairs (of the split), with the meshes
    they name under ``out_dir/meshes/`` (``con``: the warehouse's views)."""
    root, out_dir = Path(root), Path(out_dir)
    summary = ExportSummary(format=DA2_FORMAT, out_dir=out_dir, split=metadata.split)
    grippers = arm_grippers(con, config)

    def write(obj: dict, arms: list[dict], lifts: list[dict] | None) -> Path:
        return _export_da2_object(root, out_dir, obj, arms, lifts, grippers, metadata, config)

    return export_objects(con, root, metadata, summary, "export_pair_arms", write)


def _export_da2_object(
    root: Path,
    out_dir: Path,
    obj: dict,
    arms: list[dict],
    lifts: list[dict] | None,
    grippers: tuple,
    metadata: ExportMetadata,
    config: InteropConfig,
) -> Path:
    """One object's file; ``grippers``: arm 0's (grasp_a's) and arm 1's gripper models."""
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
    poses = np.stack([array(arms, "pose_a", 16), array(arms, "pose_b", 16)], axis=1).reshape(
        n, 2, 4, 4
    )
    poses = file_from_object @ poses  # (n, 2, 4, 4) T_file_tcp
    per_arm = [
        tcp_to_da2(poses[:, arm], gripper.max_width_m, config.da2_mesh_offset_m)
        for arm, gripper in enumerate(grippers)  # end_points span each arm's own gripper
    ]

    def both(name: str) -> np.ndarray:
        """A field of both arms, (n, 2, ...)."""
        return np.stack([getattr(fields, name) for fields in per_arm], axis=1)

    contacts = (
        np.stack(
            [
                array(arms, key, 3)
                for key in ("contact1_a", "contact2_a", "contact1_b", "contact2_b")
            ],
            axis=1,
        )
        - centroid
    )  # (n, 4, 3)
    normals = np.stack(
        [array(arms, key, 3) for key in ("normal1_a", "normal2_a", "normal1_b", "normal2_b")],
        axis=1,
    )
    omega = np.array([r["omega"] for r in arms], dtype=np.float64)
    msv = np.array([r["msv"] for r in arms], dtype=np.float64)
    cos_theta_g = np.array([r["cos_theta_g"] for r in arms], dtype=np.float64)
    pair_ids = np.array([r["pair_id"] for r in arms], dtype=np.int32)

    def fill(h5):
        group = h5.create_group("grasps")
        group["axis"] = both("axis").reshape(n, 2, 3)
        group["angle"] = both("angle").reshape(n, 2)
        group["center"] = both("center").reshape(n, 2, 3)
        group["end_points"] = both("end_points").reshape(n, 2, 2, 3)
        group["grasp_points"] = contacts
        group["transforms"] = both("transforms").reshape(n, 2, 4, 4)
        group["qualities/Force_closure"] = (1.0 - omega).reshape(n, 1)
        group["qualities/Dexterity"] = msv.reshape(n, 1)
        group["qualities/Torque_optimization"] = cos_theta_g.reshape(n, 1)
        obj_group = h5.create_group("object")
        write_text(obj_group, "file", mesh_rel)
        obj_group["scale"] = 1.0
        for key, value in metadata.attrs().items():
            h5.attrs[key] = value
        ext = h5.create_group(EXTENSION_GROUP)
        ext.attrs["doc"] = (
            "da2 (Python reimplementation) extensions, ignored by the authors' tools; "
            "frames: da2_tasks/interop/frames.py. Qualities hold our measures: Force_closure = "
            "1 - omega, Dexterity = sigma_m [m], Torque_optimization = cos theta_G."
        )
        ext.attrs["gripper_arm0"] = grippers[0].name  # grasp_a's gripper (arm A's)
        ext.attrs["gripper_arm1"] = grippers[1].name  # grasp_b's: another with mixed pairs
        write_text(ext, "object_id", object_id)
        write_text(ext, "category", obj["category"])
        write_text(ext, "source_name", obj["source_name"])
        write_text(ext, "source_sha256", obj["source_sha256"])
        write_text(ext, "split", metadata.object_splits.get(object_id, ""))
        ext["T_file_object"] = file_from_object
        ext["grasp_ids"] = np.array(
            [[r["grasp_a"], r["grasp_b"]] for r in arms], dtype=np.int32
        ).reshape(n, 2)
        ext["pair_ids"] = pair_ids
        ext["tercile"] = np.array([r["tercile"] for r in arms], dtype=np.int8)
        ext["normals"] = normals
        ext["lambda_min"] = np.array([r["lambda_min"] for r in arms], dtype=np.float64)
        ext["mesh_offset_m"] = config.da2_mesh_offset_m
        write_text(ext, "gripper", [g.name for g in grippers])
        ext["gripper"].attrs["doc"] = (
            "arm 0's and arm 1's gripper (da2's gripper file name; da2_gripper_sha256: arm 0's "
            "content hash): each arm's end_points open to +-its max width/2 along the axis "
            "(da2_gripper_max_width_m: arm 0's)"
        )
        h5.attrs["da2_gripper"] = grippers[0].name
        h5.attrs["da2_gripper_sha256"] = grippers[0].sha256
        h5.attrs["da2_gripper_max_width_m"] = grippers[0].max_width_m
        if lifts is not None:
            success = np.full(n, -1, dtype=np.int8)
            if lifts:
                index = np.searchsorted(pair_ids, [r["pair_id"] for r in lifts])
                success[index] = [r["success"] for r in lifts]
            ext["pair_lift_success"] = success
            ext["pair_lift_success"].attrs["doc"] = (
                "simulated dual-arm lift of the pair by the physics stage (pair_lifts): "
                "1 lifted, 0 failed, -1 not simulated"
            )

    return write_h5(out_dir / f"{object_id}.h5", fill)


# ----------------------------------------------------------------------------------------------
# Read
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
    extensions: dict[str, np.ndarray | str]  # da2py/* datasets, when present


def _value(raw):
    return raw.decode("utf-8") if isinstance(raw, bytes) else raw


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
                return data.reshape((0, *shape))
            if data.size != n * int(np.prod(shape)):
                raise InteropError(
                    f"{path}: {name} has shape {data.shape}, expected ({n}, {shape})"
                )
            return data.reshape((n, *shape))

        qualities = {}
        for name in QUALITY_NAMES:
            values = optional(f"grasps/qualities/{name}", (1,))
            qualities[name] = None if values is None else values[:, 0]
        mesh_file = _value(h5["object/file"][()]) if "object/file" in h5 else None
        scale = float(h5["object/scale"][()]) if "object/scale" in h5 else 1.0
        extensions = {}
        if EXTENSION_GROUP in h5:
            for key, dataset in h5[EXTENSION_GROUP].items():
                value = _value(dataset[()])
                extensions[key] = value if isinstance(value, str) else np.asarray(value)
        data = Da2File(
            transforms=transforms,
            grasp_points=optional("grasps/grasp_points", (4, 3)),
            end_points=optional("grasps/end_points", (2, 2, 3)),
            qualities=qualities,
            mesh_file=str(mesh_file) if mesh_file is not None else None,
            scale=scale,
            extensions=extensions,
        )
    _check_finite(path, data)
    return data


def _check_finite(path: Path, data: Da2File) -> None:
    """InteropError when a pose, point or the scale is NaN or infinite (a quality may be: it is
    kept as stored)."""
    named = {
        "grasps/transforms": data.transforms,
        "grasps/grasp_points": data.grasp_points,
        "grasps/end_points": data.end_points,
        "object/scale": np.array([data.scale]),
    }
    named |= {
        f"{EXTENSION_GROUP}/{k}": data.extensions.get(k) for k in ("T_file_object", "normals")
    }
    for name, values in named.items():
        if values is None or isinstance(values, str):
            continue
        bad = ~np.isfinite(np.asarray(values, dtype=np.float64))
        if bad.any():
            raise InteropError(f"{path}: {name} holds {int(bad.sum())} NaN or infinite values")
    if not data.scale > 0:
        raise InteropError(f"{path}: object/scale is {data.scale}, expected > 0")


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


# ----------------------------------------------------------------------------------------------
# Import: a kernel that returns the records, a thin writer, a folder loop
# ----------------------------------------------------------------------------------------------


@dataclass
class Da2Import:
    """One imported file as warehouse records (object frame), before anything is written."""

    object_id: str
    source_sha256: str  # of the file's bytes
    exported_object_id: str | None  # da2py/object_id: the object our export came from
    exported_source_sha256: str | None  # da2py/source_sha256: that object's source mesh
    mesh_ply: bytes  # the mesh in our object frame, PLY
    objects: dict  # the objects row, without mesh_path (``write_da2_import`` fills it in)
    grasps: GraspSet
    pairs: PairSet
    qualities: ImportedQualities

    @property
    def n_grasps(self) -> int:
        return len(self.grasps)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)


def _mesh_for_import(mesh_path: Path, scale: float):
    """The mesh in the authors' frame: loaded, minus its area centroid, times ``scale``."""
    import trimesh

    try:
        mesh = trimesh.load(str(mesh_path), force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for unparsable input
        raise InteropError(f"{mesh_path}: not a readable mesh ({error})") from error
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InteropError(f"{mesh_path}: holds no triangles")
    mesh.apply_translation(-np.asarray(mesh.centroid))
    mesh.apply_scale(scale)
    return mesh


def _mesh_path(path: Path, data: Da2File, meshes_dir: Path) -> Path:
    """The mesh file ``object/file`` names, inside ``meshes_dir``; InteropError when it names
    none, a path outside the folder, or a file that is not there (an import without its mesh
    would be an 'ok' object no later stage can use)."""
    if data.mesh_file is None:
        raise InteropError(f"{path}: no object/file (the layout names its mesh there)")
    mesh = confined(meshes_dir, data.mesh_file, f"{path}: object/file")
    if not mesh.is_file():
        raise InteropError(
            f"{path}: its mesh {data.mesh_file!r} is not in {meshes_dir} (give --meshes ROOT, "
            "the folder object/file is relative to)"
        )
    return mesh


def _closest_normals(mesh, points: np.ndarray) -> np.ndarray:
    """Face normals (n, 3) of the closest faces of ``mesh`` to ``points`` (n, 3)."""
    import trimesh

    _, _, faces = trimesh.proximity.closest_point(mesh, points)
    return np.asarray(mesh.face_normals[faces], dtype=np.float64)


def _contacts(data: Da2File, poses: np.ndarray, origin: np.ndarray, config) -> np.ndarray:
    """(n, 2, 2, 3) contacts per pair and arm, object frame: the file's grasp points, else its
    jaw end points (not surface contacts), else the jaws fully open around each TCP."""
    n = len(poses)
    if data.grasp_points is not None:
        return data.grasp_points.reshape(n, 2, 2, 3) - origin
    if data.end_points is not None:
        return data.end_points - origin
    half = gripper_model(config).max_width_m / 2.0
    tcp, closing = poses[..., :3, 3], poses[..., :3, 0]
    return np.stack([tcp + half * closing, tcp - half * closing], axis=2)


def _normals(ext: dict, mesh, watertight: bool, contacts: np.ndarray, first) -> np.ndarray:
    """(g, 2, 3) outward normals at each single grasp's contacts: the file's own (our export),
    else the mesh's closest faces (on a non-watertight mesh oriented away from the other
    contact)."""
    if "normals" in ext:
        return np.asarray(ext["normals"], dtype=np.float64).reshape(-1, 2, 3)[first]
    if not len(contacts):
        return np.zeros((0, 2, 3))
    normals = _closest_normals(mesh, contacts.reshape(-1, 3)).reshape(-1, 2, 3)
    if not watertight:  # outward = away from the other contact
        away = contacts[:, 0] - contacts[:, 1]
        for arm, direction in ((0, away), (1, -away)):
            sign = np.where(np.sum(normals[:, arm] * direction, axis=1) < 0, -1.0, 1.0)
            normals[:, arm] *= sign[:, None]
    return normals


def _pairs(data: Da2File, grasp_ids: np.ndarray, origin, source_file: str):
    """The file's pairs as our ``PairSet`` (ω, σ_m, ... from its qualities; terciles and ids
    from the extensions or recomputed) and its ``ImportedQualities``."""
    n, ext = len(grasp_ids), data.extensions
    quality = {k: v if v is not None else np.full(n, np.nan) for k, v in data.qualities.items()}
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
    else:  # ordered by (tercile, ω) as the pipeline orders its pairs
        order = np.lexsort((np.arange(n), np.nan_to_num(omega, nan=np.inf), tercile))
        pair_ids = np.empty(n, dtype=np.int32)
        pair_ids[order] = np.arange(n, dtype=np.int32)
    swapped = grasp_ids[:, 0] > grasp_ids[:, 1]
    by_pair = np.argsort(pair_ids, kind="stable")
    pairs = PairSet(
        grasp_a=np.where(swapped, grasp_ids[:, 1], grasp_ids[:, 0])[by_pair],
        grasp_b=np.where(swapped, grasp_ids[:, 0], grasp_ids[:, 1])[by_pair],
        omega=omega[by_pair],
        msv=msv[by_pair],
        lambda_min=lambda_min[by_pair],
        cos_theta_g=quality["Torque_optimization"][by_pair],
        tercile=tercile[by_pair],
        pair_id=pair_ids[by_pair],
    )
    stored = {k: None if v is None else v[by_pair] for k, v in data.qualities.items()}
    qualities = ImportedQualities(
        pair_id=pair_ids[by_pair],
        source_index=by_pair.astype(np.int64),
        arms_swapped=swapped[by_pair],
        force_closure=stored["Force_closure"],
        dexterity=stored["Dexterity"],
        torque_optimization=stored["Torque_optimization"],
        origin_in_file=np.asarray(origin, dtype=np.float64),
        source_format=DA2_FORMAT,
        source_file=source_file,
    )
    return pairs, qualities


def import_da2_file(
    path: Path,
    in_dir: Path,
    meshes_dir: Path,
    config: InteropConfig = InteropConfig(),
) -> Da2Import:
    """One file of the authors' layout as warehouse records (module docstring: frames,
    qualities). Writes nothing; InteropError when the file or its mesh cannot be imported
    (``read_da2_file``, ``_mesh_path``).

    The object id is derived from the SHA-256 of the file's bytes.
    """
    from da2_tasks.objects.ingest import ok_columns, rejected_row

    data = read_da2_file(path)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    object_id = hashlib.sha256(f"{DA2_FORMAT}|{sha}".encode()).hexdigest()[:16]
    ext = data.extensions

    # Object frame: the authors' (mesh − centroid) × scale, origin moved to the volume centroid
    # (or where our own export says our object frame was).
    mesh = _mesh_for_import(_mesh_path(path, data, meshes_dir), data.scale)
    watertight = bool(mesh.is_watertight and mesh.volume > 0)
    if "T_file_object" in ext:
        origin = np.asarray(ext["T_file_object"], dtype=np.float64).reshape(4, 4)[:3, 3]
    elif watertight:
        origin = np.asarray(mesh.center_mass, dtype=np.float64)
    else:
        origin = np.zeros(3)
    mesh.apply_translation(-origin)
    poses = translation(-origin) @ da2_to_tcp(data.transforms, config.da2_mesh_offset_m)
    contacts = _contacts(data, poses, origin, config)  # (n, 2, 2, 3)

    n = len(poses)
    if "grasp_ids" in ext:
        grasp_ids = np.asarray(ext["grasp_ids"], dtype=np.int64).reshape(n, 2)
        unique_ids, first = np.unique(grasp_ids.reshape(-1), return_index=True)
    else:
        grasp_ids, first = unique_arms(poses, contacts, config.dedup_decimals)
        unique_ids = np.arange(len(first))
    flat_contacts = contacts.reshape(2 * n, 2, 3)[first]
    normals = _normals(ext, mesh, watertight, flat_contacts, first)
    grasps = GraspSet(
        poses=poses.reshape(2 * n, 4, 4)[first],
        contact1=flat_contacts[:, 0],
        contact2=flat_contacts[:, 1],
        normal1=normals[:, 0],
        normal2=normals[:, 1],
        grasp_id=unique_ids.astype(np.int32),
    )  # block_id, approach_index −1 and cone_tan NaN: the layout does not record them
    source_file = str(path.relative_to(in_dir))
    pairs, qualities = _pairs(data, grasp_ids, origin, source_file)

    category = ext.get("category")
    row = rejected_row(
        object_id=object_id,
        source_path=source_file,
        source_sha256=sha,
        source_name=str(ext.get("source_name") or Path(data.mesh_file or path.name).stem),
        source_set=DA2_FORMAT,
        category=category if isinstance(category, str) and category else "unknown",
        reason=None,
        seed=config.import_seed,
    )
    row.update(ok_columns(mesh, data.scale, watertight))
    exported, exported_sha = ext.get("object_id"), ext.get("source_sha256")
    return Da2Import(
        object_id=object_id,
        source_sha256=sha,
        exported_object_id=exported if isinstance(exported, str) else None,
        exported_source_sha256=exported_sha if isinstance(exported_sha, str) else None,
        mesh_ply=mesh.export(file_type="ply"),
        objects=row,
        grasps=grasps,
        pairs=pairs,
        qualities=qualities,
    )


def write_da2_import(wh: Warehouse, imported: Da2Import) -> None:
    """Write one imported file's mesh and rows into the warehouse (one shard per table)."""
    object_id = imported.object_id
    mesh_path = wh.mesh_path(object_id)
    atomic_write_bytes(imported.mesh_ply, mesh_path)
    row = {**imported.objects, "mesh_path": str(mesh_path.relative_to(wh.root))}
    wh.write("objects", object_id, {k: [v] for k, v in row.items()})
    wh.write("grasps", object_id, imported.grasps.to_table(object_id))
    wh.write("pairs", object_id, imported.pairs.to_table(object_id))
    wh.write("imported_qualities", object_id, imported.qualities.to_table(object_id))


@dataclass
class ImportSummary:
    in_dir: Path
    n_files: int = 0
    n_objects: int = 0
    n_pairs: int = 0
    n_grasps: int = 0
    object_ids: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # one line per file or object not imported
    n_rows: dict[str, int] = field(default_factory=dict)  # table → rows written (parquet)


def present_objects(wh: Warehouse) -> tuple[set[str], set[str]]:
    """(object ids, source SHA-256s) of the warehouse's objects."""
    with wh.connect() as con:
        found = con.sql("SELECT object_id, source_sha256 FROM objects").fetchall()
    return {row[0] for row in found}, {row[1] for row in found}


def same_pairs_object(con, omega: np.ndarray, msv: np.ndarray, tol: float) -> str | None:
    """An object of the warehouse whose pairs have the measures ``omega`` and ``msv`` (in any
    order: the same count, equal sorted ω and σ_m within ``tol``), or None."""
    from da2_tasks.store.queries import rows

    n = len(omega)
    if n == 0:
        return None
    omega = np.sort(np.asarray(omega, dtype=np.float64))
    msv = np.sort(np.asarray(msv, dtype=np.float64))
    ends = {  # the candidates: objects whose sorted lists' ends are within tol of these
        "omega_min": float(omega[0]),
        "omega_max": float(omega[-1]),
        "msv_min": float(msv[0]),
        "msv_max": float(msv[-1]),
    }
    for row in rows(con, "objects_with_pair_count", n=n, tol=float(tol), **ends):
        if np.allclose(row["omega"], omega, rtol=0.0, atol=tol, equal_nan=True) and np.allclose(
            row["msv"], msv, rtol=0.0, atol=tol, equal_nan=True
        ):
            return row["object_id"]
    return None


def already_present(
    warehouses: list[Warehouse], imported: Da2Import, ids: set[str], shas: set[str], tol: float
) -> str | None:
    """Why ``imported`` is already in the warehouse or the import (one line), or None (module
    docstring); ``warehouses``: the target and the import's staging warehouse."""
    if imported.exported_object_id in ids:
        return f"exported from object {imported.exported_object_id}, already here"
    if imported.exported_source_sha256 in shas:
        return f"exported from source mesh {imported.exported_source_sha256[:16]}…, already here"
    if imported.source_sha256 in shas or imported.object_id in ids:
        return "imported before (same file SHA-256)"
    for wh in warehouses:
        with wh.connect() as con:
            same = same_pairs_object(con, imported.pairs.omega, imported.pairs.msv, tol)
        if same is not None:
            return f"the same pairs (ω, σ_m) as object {same}, already here"
    return None


def import_da2_folder(
    root: Path,
    in_dir: Path,
    meshes_dir: Path | None = None,
    config: InteropConfig = InteropConfig(),
) -> ImportSummary:
    """Load every ``*.h5`` file of the authors' layout under ``in_dir`` into the warehouse.

    meshes_dir : root the files' ``object/file`` is relative to (default: ``in_dir``)
    Each file becomes one object (id: from the SHA-256 of the file's bytes) with its grasps,
    pairs and ``imported_qualities`` rows; files already present are skipped (module docstring).
    Whole or nothing (``common.staged_import``): one file that cannot be imported (not the
    layout, NaN poses, its mesh missing) is an InteropError naming it, and nothing is written.
    """
    in_dir = Path(in_dir)
    if not in_dir.is_dir():
        raise InteropError(f"import folder not found: {in_dir}")
    meshes_dir = Path(meshes_dir) if meshes_dir is not None else in_dir
    wh = Warehouse(Path(root)).init()
    ids, shas = present_objects(wh)
    summary = ImportSummary(in_dir=in_dir)
    with staged_import(wh.root) as staging:
        for path in sorted(in_dir.rglob("*.h5")):
            summary.n_files += 1
            name = str(path.relative_to(in_dir))
            imported = import_da2_file(path, in_dir, meshes_dir, config)
            reason = already_present([wh, staging], imported, ids, shas, config.match_tol)
            if reason is not None:
                summary.skipped.append(f"{name}: {reason}")
                continue
            write_da2_import(staging, imported)
            ids.add(imported.object_id)
            shas.add(imported.source_sha256)
            if imported.exported_source_sha256:
                shas.add(imported.exported_source_sha256)
            summary.object_ids.append(imported.object_id)
            summary.n_objects += 1
            summary.n_grasps += imported.n_grasps
            summary.n_pairs += imported.n_pairs
    # manifest, compaction and da2.duckdb: the command's end (flows/finish.py finish_stage)
    return summary

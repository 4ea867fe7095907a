"""ACRONYM's per-object grasp h5 (``acronym-h5``, export only), readable by ``acronym_tools``.

ACRONYM (Eppner, Mousavian, Fox, ICRA 2021) stores one file per object; its loader
(``acronym_tools.load_grasps``, ``load_mesh``) and example scripts read, and its published
example files (``data/examples/grasps/*.h5``) hold, these datasets — all of which we write::

    grasps/transforms                         (M, 4, 4) float64  T_object_gripper (frames below)
    grasps/qualities/flex/object_in_gripper   (M,) int64         1 success / 0 failure
    object/file      variable-length UTF-8 string  mesh file relative to a mesh root
    object/scale     float64   factor load_mesh applies to the file's vertices
    object/com       (3,)      centre of mass in the scaled mesh frame [m]
    object/mass      float64   [kg] = density × volume
    object/inertia   (3, 3)    about the centre of mass [kg m²] (sign convention below)
    object/volume    float64   [m³]
    object/density   float64   [kg/m³]
    object/friction  float64   Coulomb friction coefficient μ
    gripper/type     variable-length UTF-8 string  'panda' (our Franka Hand), else ours
    gripper/configuration  (1,) float64   each finger's opening ([0.04] for the panda)

Frames (``frames``, per gripper). ``grasps/transforms`` = T_object_tcp · T_tcp_gripper, with
our TCP ``acronym_tcp_depth_m`` (D = 0.1034 m) along the gripper frame's +z (approach):

- **Franka Hand** (the library's ``franka_hand``, by content): ACRONYM's own panda frame — the
  frame of its ``franka_gripper_collision_mesh.stl`` (the hand frame turned +90° about z), with
  x its closing axis. Our TCP is Franka's ``hand_tcp``, so T_tcp_gripper = Translation(0, 0, −D)
  · Rz(π): ACRONYM's x = −our x. ``gripper/type`` = ``panda``, ``gripper/configuration`` =
  [0.04] (each finger's opening, as ACRONYM's files hold it). These grasps are ACRONYM grasps:
  its scripts place its panda mesh and marker where our Franka Hand is.
- **Every other gripper**: a panda-style frame for our gripper (the axes of our TCP, origin D
  behind it; T_tcp_gripper = Translation(0, 0, −D)); ``gripper/type`` = our gripper's name
  (e.g. ``robotiq_2f85``), ``gripper/configuration`` = [max_width/2] (its fingers open to ±that
  along x, as the panda's [0.04]). Not a panda's grasps: a panda user should at least drop
  grasps wider than its 0.08 m; our Robotiq's own base (its palm back face, 0.1409 m behind the
  TCP) lies at z = −0.0375 m in this frame, our finger pads span z ∈ [0.056, 0.109] m, the
  panda marker's fingers [0.066, 0.112] m.

The root attributes record ``da2_frames`` (in words), ``da2_tcp_depth_m``,
``da2_T_tcp_gripper`` (4, 4), and ``da2_gripper`` / ``da2_gripper_sha256`` (ours). The mesh is
our normalised mesh as is (object frame, scale 1): ``load_mesh`` does not re-centre, so
``load_mesh(h5_file, mesh_root_dir=<export folder>)`` returns it in the frame of the poses.

Honest qualities. ``object_in_gripper`` is ACRONYM's FleX simulation outcome. We did not run
FleX: every grasp we export is a collision-free antipodal grasp — free of the object along its
approach and at the grasp, both contacts inside the friction cone of ``cone_tan`` (docs/spec.md §4)
—
so we write 1 for each and say in the dataset's attributes (``meaning``, ``simulated`` = 0) that
it means "passed our analytic checks", not "held in a physics simulation". We do not write
ACRONYM's other ``flex/object_motion_*`` datasets (simulated measurements). Where the physics
stage has simulated dual-arm lifts (a ``pair_lifts`` table: object_id, pair_id, success), the
results go beside, never into, ``flex``: ``grasps/qualities/da2_physics/pair_lifts_simulated``
and ``pair_lifts_succeeded`` (M,) per single grasp, and ``da2py/simulated_pairs/`` (pair_id,
grasp_index (P, 2) rows of grasps/transforms, success). Our own per-grasp measures are under
``grasps/qualities/da2/`` (n_pairs, best_score, width_m, cone_tan).

Object properties are computed from the exported mesh at ``InteropConfig.density_kg_m3``
(150 kg/m³, ACRONYM's value) — from the mesh itself when it is watertight, else from its convex
hull (``object/properties_from``). ``object/friction`` is the friction coefficient our grasps
were checked with: the friction cone's γ = tan(α/2) of the grasps (``grasps.cone_tan``; it is μ).
``object/inertia`` follows ACRONYM's published files: their diagonal is the inertia tensor's and
their off-diagonal entries are the products of inertia +∫xy dm — the tensor's off-diagonals
negated (checked against their example mug and table, whose values trimesh reproduces up to
that sign); ``object/inertia_tensor`` holds the tensor itself.

"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from da2_tasks.config import InteropConfig
from da2_tasks.interop.common import (
    ExportMetadata,
    ExportSummary,
    array,
    export_gripper,
    export_objects,
    write_h5,
    write_text,
)
from da2_tasks.interop.frames import ACRONYM_NATIVE, acronym_offset, tcp_to_acronym
from da2_tasks.store.files import write_public

ACRONYM_FORMAT = "acronym-h5"
SUCCESS_KEY = "grasps/qualities/flex/object_in_gripper"
SUCCESS_MEANING = (
    "1 = the grasp passed da2's ANALYTIC checks: collision-free against the object along its "
    "approach and at the grasp, both contacts inside the friction cone (cone_tan). Not a FleX "
    "or any physics simulation; no grasp was lifted or shaken."
)


def physical_properties(mesh, density_kg_m3: float) -> dict[str, object]:
    """ACRONYM's object/* properties of a mesh (scale 1) at a density.

    Returns com (3,), mass, inertia (3, 3) in ACRONYM's sign convention (module docstring),
    inertia_tensor (3, 3), volume, density, properties_from ('mesh' or 'convex_hull').
    """
    source, solid = "mesh", mesh
    if not (mesh.is_watertight and mesh.volume > 0):
        source, solid = "convex_hull", mesh.convex_hull
    solid = solid.copy()
    solid.density = float(density_kg_m3)
    tensor = np.asarray(solid.moment_inertia, dtype=np.float64)  # about the centre of mass
    products = -tensor + 2.0 * np.diag(np.diag(tensor))  # off-diagonals negated
    volume = float(solid.volume)
    return {
        "com": np.asarray(solid.center_mass, dtype=np.float64),
        "mass": density_kg_m3 * volume,
        "inertia": products,
        "inertia_tensor": tensor,
        "volume": volume,
        "density": float(density_kg_m3),
        "properties_from": source,
    }


def export_acronym(
    con,
    root: Path,
    out_dir: Path,
    metadata: ExportMetadata,
    config: InteropConfig = InteropConfig(),
) -> ExportSummary:
    """Write one ACRONYM file per 'ok' object with pairs (of the split), every single grasp,
    with the meshes they name under ``out_dir/meshes/`` (``con``: the warehouse's views)."""
    root, out_dir = Path(root), Path(out_dir)
    summary = ExportSummary(format=ACRONYM_FORMAT, out_dir=out_dir, split=metadata.split)
    gripper = export_gripper(con, config)

    def write(obj: dict, grasps: list[dict], lifts: list[dict] | None) -> Path:
        return write_acronym_object(root, out_dir, obj, grasps, lifts, gripper, metadata, config)

    return export_objects(con, root, metadata, summary, "export_single_grasps", write)


def acronym_gripper_type(gripper) -> str | None:
    """ACRONYM's ``gripper/type`` of the library gripper it has a frame of its own for (our
    Franka Hand: 'panda'), by content; None for every other gripper (``frames``)."""
    from da2_tasks.grasps.gripper import gripper_sha256

    for name, acronym_type in ACRONYM_NATIVE.items():
        if gripper.sha256 and gripper.sha256 == gripper_sha256(name):
            return acronym_type
    return None


def write_acronym_object(
    root: Path,
    out_dir: Path,
    obj: dict,
    grasps: list[dict],
    lifts: list[dict] | None,
    gripper,
    metadata: ExportMetadata,
    config: InteropConfig,
) -> Path:
    """One object's ACRONYM file (``out_dir/<object_id>.h5``) and its mesh: its ``grasps`` rows
    (the ``export_single_grasps`` query's: pose, grasp_id, width_m, cone_tan, n_pairs,
    best_score), its simulated ``lifts`` or None, ``obj`` the ``export_objects`` row."""
    from da2_tasks.objects.ingest import load_normalised

    object_id = obj["object_id"]
    mesh_rel = f"meshes/{object_id}.ply"
    write_public((root / obj["mesh_path"]).read_bytes(), out_dir / mesh_rel)
    mesh = load_normalised(root / obj["mesh_path"])
    props = physical_properties(mesh, config.density_kg_m3)
    m = len(grasps)
    depth = float(config.acronym_tcp_depth_m)
    acronym_type = acronym_gripper_type(gripper)
    native = acronym_type is not None
    transforms = tcp_to_acronym(array(grasps, "pose", 16).reshape(m, 4, 4), depth, native)
    turn = " @ Rz(pi)" if native else ""
    frame = (
        "ACRONYM's own panda hand frame (its franka_gripper_collision_mesh.stl; x closing = "
        "-x of da2's TCP)"
        if native
        else f"a panda-style frame for da2's {gripper.name} (not a panda: the axes of da2's TCP)"
    )
    grasp_ids = np.array([g["grasp_id"] for g in grasps], dtype=np.int32)
    cone_tan = np.array([g["cone_tan"] for g in grasps], dtype=np.float64)
    friction = float(np.nanmedian(cone_tan)) if m and np.isfinite(cone_tan).any() else np.nan

    def fill(h5):
        group = h5.create_group("grasps")
        group["transforms"] = transforms
        group["transforms"].attrs["frame"] = (
            f"T_object_gripper in {frame}: +z approach, x closing axis, fingertip centre at "
            f"z = {depth:g} m; = T_object_tcp @ Translation(0, 0, -{depth:g}){turn}"
        )
        success = group.create_dataset(
            "qualities/flex/object_in_gripper", data=np.ones(m, dtype=np.int64)
        )
        success.attrs["meaning"] = SUCCESS_MEANING
        success.attrs["simulated"] = np.int8(0)
        quality = group.create_group("qualities/da2")
        quality["n_pairs"] = np.array([g["n_pairs"] for g in grasps], dtype=np.int32)
        quality["best_score"] = np.array(
            [np.nan if g["best_score"] is None else g["best_score"] for g in grasps],
            dtype=np.float64,
        )
        quality["width_m"] = np.array([g["width_m"] for g in grasps], dtype=np.float64)
        quality["cone_tan"] = cone_tan
        quality.attrs["doc"] = (
            "n_pairs: kept dual-arm pairs using the grasp; best_score: their best combined "
            "score Q (NaN: none); width_m: contact distance [m]; cone_tan: friction cone "
            "gamma = tan(alpha/2) the contacts were checked with. Analytic, not simulated."
        )
        if lifts is not None:
            _write_lifts(h5, group, grasp_ids, lifts)
        obj_group = h5.create_group("object")
        write_text(obj_group, "file", mesh_rel)
        obj_group["scale"] = 1.0
        for key in ("com", "mass", "inertia", "inertia_tensor", "volume", "density"):
            obj_group[key] = props[key]
        obj_group["friction"] = friction
        write_text(obj_group, "properties_from", str(props["properties_from"]))
        obj_group.attrs["doc"] = (
            f"object frame of da2 (z-up, metres); com, mass, inertia about com, volume from the "
            f"{props['properties_from']} at density {config.density_kg_m3:g} kg/m^3; inertia: "
            "ACRONYM's convention (off-diagonals = +products of inertia), inertia_tensor: the "
            "tensor; friction: the friction coefficient mu = cone_tan of the grasps' checks"
        )
        grip = h5.create_group("gripper")
        write_text(grip, "type", acronym_type or gripper.name)
        grip["configuration"] = np.array([gripper.max_width_m / 2.0], dtype=np.float64)
        grip["configuration"].attrs["doc"] = (
            "finger opening per finger [m] at the pre-grasp (fully open): fingers at x = +-this"
        )
        h5.attrs["da2_frames"] = (
            f"grasps/transforms = T_object_gripper in {frame} (hand base: +z approach, x "
            f"closing axis, y = z x x): T_object_tcp @ Translation(0, 0, -{depth:g}){turn}; "
            "da2's TCP (contact midpoint, +z approach, +x from contact 2 to contact 1) is at "
            f"(0, 0, {depth:g}) in it. Object frame: da2's (z-up, volume centroid origin), "
            "mesh scale 1."
        )
        h5.attrs["da2_tcp_depth_m"] = depth
        h5.attrs["da2_T_tcp_gripper"] = acronym_offset(depth, native)
        h5.attrs["da2_gripper"] = gripper.name
        h5.attrs["da2_gripper_sha256"] = gripper.sha256
        h5.attrs["da2_gripper_max_width_m"] = gripper.max_width_m
        for key, value in metadata.attrs().items():
            h5.attrs[key] = value
        ext = h5.require_group("da2py")  # _write_lifts may have made it
        ext["grasp_ids"] = grasp_ids
        write_text(ext, "object_id", object_id)
        write_text(ext, "source_sha256", obj["source_sha256"])
        write_text(ext, "category", obj["category"])
        write_text(ext, "split", metadata.object_splits.get(object_id, ""))

    return write_h5(out_dir / f"{object_id}.h5", fill)


def _write_lifts(h5, group, grasp_ids: np.ndarray, lifts: list[dict]) -> None:
    """The physics stage's simulated pair lifts beside ACRONYM's flags (module docstring)."""
    m = len(grasp_ids)
    index = {int(g): i for i, g in enumerate(grasp_ids)}
    pairs = np.array(
        [[index[r["grasp_a"]], index[r["grasp_b"]]] for r in lifts], dtype=np.int32
    ).reshape(-1, 2)
    success = np.array([r["success"] for r in lifts], dtype=np.int8)
    simulated = np.bincount(pairs.reshape(-1), minlength=m).astype(np.int32)
    succeeded = np.bincount(pairs.reshape(-1), weights=np.repeat(success, 2), minlength=m).astype(
        np.int32
    )
    physics = group.create_group("qualities/da2_physics")
    physics["pair_lifts_simulated"] = simulated
    physics["pair_lifts_succeeded"] = succeeded
    physics.attrs["doc"] = (
        "SIMULATED by da2's physics stage (pair_lifts): dual-arm lifts of pairs using this "
        "grasp, and how many of them held the object"
    )
    sim = h5.create_group("da2py/simulated_pairs")
    sim["pair_id"] = np.array([r["pair_id"] for r in lifts], dtype=np.int32)
    sim["grasp_index"] = pairs
    sim["success"] = success
    sim.attrs["doc"] = "grasp_index: rows of grasps/transforms of the pair's two arms"

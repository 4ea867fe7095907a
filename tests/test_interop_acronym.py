"""ACRONYM's h5 layout: our export read the way ACRONYM's own loader reads its files.

The reference is ACRONYM's published reader (``acronym_tools.load_grasps`` / ``load_mesh``: the
datasets ``grasps/transforms``, ``grasps/qualities/flex/object_in_gripper``, ``object/file``,
``object/scale``) and its example files (``data/examples/grasps/*.h5``: also ``object/com``,
``mass``, ``inertia``, ``volume``, ``density``, ``friction``, ``gripper/type``,
``gripper/configuration``). ``acronym_reader`` below does what that loader does, in our words. When
a snapshot of the ACRONYM repository is on this machine (``ACRONYM_REPO``, a git directory;
default: the session mirror), the real ``acronym_tools`` also runs against our export, and our
physical-property convention is checked against its example mug; otherwise those tests skip.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import trimesh

from da2_tasks.config import InteropConfig
from da2_tasks.interop import acronym_h5
from da2_tasks.interop.exports import export_warehouse
from da2_tasks.interop.frames import acronym_offset, acronym_to_tcp, translation
from da2_tasks.store.queries import connect
from da2_tasks.store.warehouse import Warehouse

ACRONYM_REPO = Path(os.environ.get("ACRONYM_REPO", "/work/.mirror/NVlabs+acronym/repo"))
MUG = "data/examples/grasps/Mug_10f6e09036350e92b3f21f1137c3c347_0.0002682457830986903.h5"
MUG_MESH = "data/examples/meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj"
# ACRONYM's panda hand collision mesh: its scripts place it at grasps/transforms.
PANDA_MESH = "data/franka_gripper_collision_mesh.stl"

# What ACRONYM's published example files hold for the datasets its loader and scripts use:
# name → (shape with M = the number of grasps, numpy dtype kind), from its example mug and table.
REFERENCE = {
    "grasps/transforms": (("M", 4, 4), "f"),
    "grasps/qualities/flex/object_in_gripper": (("M",), "i"),
    "object/file": ((), "O"),
    "object/scale": ((), "f"),
    "object/com": ((3,), "f"),
    "object/mass": ((), "f"),
    "object/inertia": ((3, 3), "f"),
    "object/volume": ((), "f"),
    "object/density": ((), "f"),
    "object/friction": ((), "f"),
    "gripper/type": ((), "O"),
    "gripper/configuration": ((1,), "f"),
}
# ACRONYM's stick marker (create_gripper_marker): fingers from z = 0.066 to 0.11217 m.
MARKER_FINGER_Z = (0.066, 0.11217)


def acronym_reader(h5_file: Path, mesh_root: Path):
    """ACRONYM's loader in our words: the transforms and success flags; the mesh file joined to
    the mesh root and scaled by object/scale, with no re-centring."""
    with h5py.File(h5_file, "r") as h5:
        transforms = np.array(h5["grasps/transforms"])
        success = np.array(h5["grasps/qualities/flex/object_in_gripper"])
        mesh_file = h5["object/file"][()].decode("utf-8")
        scale = h5["object/scale"][()]
    mesh = trimesh.load(os.path.join(mesh_root, mesh_file))
    return transforms, success, mesh.apply_scale(scale)


@pytest.fixture(scope="module")
def exported(tiny_warehouse, tmp_path_factory):
    out = tmp_path_factory.mktemp("acronym") / "export"
    summary = export_warehouse(tiny_warehouse, out, acronym_h5.ACRONYM_FORMAT)
    assert summary.n_objects >= 5 and len(summary.files) == summary.n_objects
    return tiny_warehouse, out, summary


def grasps_of(root: Path, object_id: str) -> list[dict]:
    sql = "select * from grasps where object_id = $id order by grasp_id"
    return connect(root).sql(sql, params={"id": object_id}).to_arrow_table().to_pylist()


def test_every_key_of_the_reference_with_its_shape_and_dtype(exported):
    _, _, summary = exported
    for path in summary.files:
        with h5py.File(path, "r") as h5:
            m = len(h5["grasps/transforms"])
            assert m > 0
            for name, (shape, kind) in REFERENCE.items():
                assert name in h5, name
                expected = tuple(m if s == "M" else s for s in shape)
                assert h5[name].shape == expected, name
                assert h5[name].dtype.kind == kind, name
            for name in ("object/file", "gripper/type"):  # variable-length UTF-8, as theirs
                info = h5py.check_string_dtype(h5[name].dtype)
                assert info.encoding == "utf-8" and info.length is None, name
            assert h5["grasps/transforms"].dtype == np.float64
            assert h5["grasps/qualities/flex/object_in_gripper"].dtype == np.int64


def test_the_success_flag_says_it_is_analytic(exported):
    _, _, summary = exported
    with h5py.File(summary.files[0], "r") as h5:
        flag = h5["grasps/qualities/flex/object_in_gripper"]
        assert np.all(flag[()] == 1)
        assert "ANALYTIC" in flag.attrs["meaning"] and "Not a FleX" in flag.attrs["meaning"]
        assert flag.attrs["simulated"] == 0
        assert not any(k.startswith("object_motion") for k in h5["grasps/qualities/flex"])
        assert "da2_physics" not in h5["grasps/qualities"]  # nothing was simulated


def test_fingers_straddle_the_contacts_in_acronyms_frame(exported):
    """Our contacts, moved into ACRONYM's gripper frame by the exported transforms, lie on its
    closing axis between the fingers: contact 1 at +x, contact 2 at −x, within the opening,
    at the fingertip depth, inside the z-span of ACRONYM's marker fingers."""
    root, out, summary = exported
    depth = InteropConfig().acronym_tcp_depth_m
    for path in summary.files:
        transforms, _, _ = acronym_reader(path, out)
        with h5py.File(path, "r") as h5:
            opening = h5["gripper/configuration"][0]
            object_id = h5["da2py/object_id"][()].decode()
            assert h5.attrs["da2_tcp_depth_m"] == depth
            # Not the Franka Hand: a panda-style frame for our gripper, named as ours.
            assert h5["gripper/type"][()] == b"robotiq_2f85" == h5.attrs["da2_gripper"].encode()
            np.testing.assert_array_equal(
                h5.attrs["da2_T_tcp_gripper"], translation((0, 0, -depth))
            )
        grasps = grasps_of(root, object_id)
        assert len(grasps) == len(transforms)
        inverse = np.linalg.inv(transforms)  # T_gripper_object
        for key, sign in (("contact1", 1.0), ("contact2", -1.0)):
            points = np.array([g[key] for g in grasps])
            local = np.einsum("nij,nj->ni", inverse[:, :3, :3], points) + inverse[:, :3, 3]
            width = np.array([g["width_m"] for g in grasps])
            np.testing.assert_allclose(local[:, 0], sign * width / 2, atol=1e-9)
            assert np.all(np.abs(local[:, 0]) <= opening + 1e-9)
            np.testing.assert_allclose(local[:, 1], 0.0, atol=1e-9)
            np.testing.assert_allclose(local[:, 2], depth, atol=1e-9)
            assert np.all((local[:, 2] > MARKER_FINGER_Z[0]) & (local[:, 2] < MARKER_FINGER_Z[1]))
        rotation = transforms[:, :3, :3]
        np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-9)


def test_the_mesh_is_found_and_holds_the_contacts(exported):
    root, out, summary = exported
    for path in summary.files[:2]:
        _, _, mesh = acronym_reader(path, out)
        with h5py.File(path, "r") as h5:
            object_id = h5["da2py/object_id"][()].decode()
            com, volume = h5["object/com"][()], h5["object/volume"][()]
            mass, density = h5["object/mass"][()], h5["object/density"][()]
            inertia, friction = h5["object/inertia"][()], h5["object/friction"][()]
        original = trimesh.load(str(root / f"meshes/{object_id}.ply"))
        np.testing.assert_allclose(mesh.vertices, original.vertices)
        contacts = np.array([g["contact1"] for g in grasps_of(root, object_id)])
        _, distance, _ = trimesh.proximity.closest_point(mesh, contacts)
        assert distance.max() < 1e-6  # the poses' frame is the loaded mesh's
        assert mesh.is_watertight
        assert volume == pytest.approx(mesh.volume) and mass == pytest.approx(density * volume)
        np.testing.assert_allclose(com, mesh.center_mass, atol=1e-12)
        solid = mesh.copy()
        solid.density = density
        np.testing.assert_allclose(np.diag(inertia), np.diag(solid.moment_inertia))
        off = ~np.eye(3, dtype=bool)
        np.testing.assert_allclose(inertia[off], -solid.moment_inertia[off], atol=1e-15)
        assert density == InteropConfig().density_kg_m3 and friction == pytest.approx(0.4)


def test_simulated_pair_lifts_go_beside_the_flags(tiny_warehouse, tmp_path):
    """Where the physics stage wrote pair_lifts, its results are exported under clearly named
    keys, and flex/object_in_gripper stays the analytic flag."""
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    con = connect(root)
    object_id = con.sql("select min(object_id) from pairs").fetchall()[0][0]
    pairs = con.sql(
        "select pair_id, grasp_a, grasp_b from pairs where object_id = $id order by pair_id "
        "limit 4",
        params={"id": object_id},
    ).fetchall()
    n = len(pairs)
    Warehouse(root).write(
        "pair_lifts",
        object_id,
        {  # four lifts as the physics stage records them (values: any plausible ones)
            "object_id": [object_id] * n,
            "pair_id": [p[0] for p in pairs],
            "success": [True, False, True, True],
            "rise_m": [0.1, 0.0, 0.1, 0.1],
            "slip_a_m": [0.001] * n,
            "slip_b_m": [0.001] * n,
            "slip_a_deg": [0.5] * n,
            "slip_b_deg": [0.5] * n,
            "pads_touching": [4, 2, 4, 4],
            "payload_kg": [6.0] * n,
            "grip_force_n": [100.0] * n,
            "mu": [0.4] * n,
            "collision": ["patches"] * n,
        },
    )
    summary = export_warehouse(root, tmp_path / "out", acronym_h5.ACRONYM_FORMAT)
    path = next(p for p in summary.files if p.stem == object_id)
    with h5py.File(path, "r") as h5:
        ids = h5["da2py/grasp_ids"][()]
        simulated = h5["grasps/qualities/da2_physics/pair_lifts_simulated"][()]
        succeeded = h5["grasps/qualities/da2_physics/pair_lifts_succeeded"][()]
        index = h5["da2py/simulated_pairs/grasp_index"][()]
        assert h5["da2py/simulated_pairs/success"][()].tolist() == [1, 0, 1, 1]
        assert np.all(h5["grasps/qualities/flex/object_in_gripper"][()] == 1)
    np.testing.assert_array_equal(ids[index], [[p[1], p[2]] for p in pairs])
    assert simulated.sum() == 8 and succeeded.sum() == 6


def acronym_checkout(tmp_path: Path, *paths: str) -> Path:
    """acronym_tools, the example mug's h5 and ``paths`` from the snapshot (git archive into
    tmp_path), or skip."""
    if not (ACRONYM_REPO / "HEAD").is_file():
        pytest.skip(f"no ACRONYM snapshot at {ACRONYM_REPO} (set ACRONYM_REPO to a git dir)")
    archive = subprocess.run(
        ["git", "--git-dir", str(ACRONYM_REPO), "archive", "HEAD", "acronym_tools", MUG, *paths],
        capture_output=True,
        check=True,
    ).stdout
    tmp_path.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "x", "-C", str(tmp_path)], input=archive, check=True)
    return tmp_path


def run_acronym(checkout: Path, cwd: Path, script: str) -> str:
    """Run ``script`` with ACRONYM's real acronym_tools importable, in ``cwd``; its stdout.
    Skips when acronym_tools needs a package this venv lacks."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    run = subprocess.run(
        [sys.executable, "-c", script], cwd=cwd, env=env, capture_output=True, text=True
    )
    if run.returncode != 0 and "ModuleNotFoundError" in run.stderr:
        pytest.skip(f"acronym_tools needs a package this venv lacks: {run.stderr.splitlines()[-1]}")
    assert run.returncode == 0, run.stderr
    return run.stdout


def test_acronyms_own_reader_loads_our_export(exported, tmp_path):
    _, out, summary = exported
    checkout = acronym_checkout(tmp_path / "acronym")
    script = (
        "import glob, json, sys\n"
        "from acronym_tools import load_grasps, load_mesh, create_gripper_marker\n"
        "report = []\n"
        "for f in sorted(glob.glob('*.h5')):\n"
        "    T, success = load_grasps(f)\n"
        "    mesh = load_mesh(f, mesh_root_dir='.')\n"
        "    marker = create_gripper_marker().apply_transform(T[0])\n"
        "    report.append([f, list(T.shape), str(success.dtype), int(success.sum()),\n"
        "                   len(mesh.faces), bool(mesh.is_watertight), len(marker.vertices)])\n"
        "json.dump(report, sys.stdout)\n"
    )
    report = json.loads(run_acronym(checkout, out, script))
    assert [r[0] for r in report] == [p.name for p in summary.files]
    for name, shape, dtype, n_success, n_faces, watertight, marker in report:
        assert shape[1:] == [4, 4] and shape[0] == n_success and dtype == "int64", name
        assert n_faces > 0 and watertight and marker > 0, name


def test_our_property_convention_reproduces_acronyms_example(tmp_path):
    """physical_properties on ACRONYM's example mug (its mesh, scale and density) gives the
    com, mass, volume and inertia (in their sign convention) stored in their file."""
    checkout = acronym_checkout(tmp_path / "acronym", MUG_MESH)
    with h5py.File(checkout / MUG, "r") as h5:
        stored = {k: h5[f"object/{k}"][()] for k in ("com", "mass", "inertia", "volume")}
        density, scale = h5["object/density"][()], h5["object/scale"][()]
        assert h5["object/file"][()].decode() == "meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj"
    mesh = trimesh.load(str(checkout / MUG_MESH)).apply_scale(scale)
    ours = acronym_h5.physical_properties(mesh, density)
    assert ours["properties_from"] == "mesh"
    for key in ("com", "mass", "volume"):
        np.testing.assert_allclose(ours[key], stored[key], rtol=1e-5, atol=1e-9, err_msg=key)
    np.testing.assert_allclose(ours["inertia"], stored["inertia"], rtol=1e-3, atol=2e-10)


def test_cli_config_sets_the_density(tiny_warehouse, tmp_path, capsys):
    from flows import cli

    config = tmp_path / "interop.toml"
    config.write_text("[interop]\ndensity_kg_m3 = 500.0\n")
    out, wh = str(tmp_path / "out"), str(tiny_warehouse)
    argv = ["export", "--format", "acronym-h5", out, "--warehouse", wh, "--config", str(config)]
    assert cli.main(argv) == 0
    path = sorted((tmp_path / "out").glob("*.h5"))[0]
    with h5py.File(path, "r") as h5:
        assert h5["object/density"][()] == 500.0
        assert h5["object/mass"][()] == pytest.approx(500.0 * h5["object/volume"][()])
    config.write_text("[interop]\ndensity = 500.0\n")
    assert cli.main(argv) == 2
    assert "unknown config field 'interop.density'" in capsys.readouterr().err


def test_an_open_mesh_takes_its_properties_from_the_convex_hull():
    box = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)
    assert not open_box.is_watertight
    props = acronym_h5.physical_properties(open_box, 150.0)
    assert props["properties_from"] == "convex_hull"
    assert props["volume"] == pytest.approx(0.4 * 0.2 * 0.1)
    assert props["mass"] == pytest.approx(150.0 * 0.008)
    # A box's inertia about its centre: m/12 (b² + c²), ...; no products of inertia.
    expected = 150.0 * 0.008 / 12 * np.array([0.2**2 + 0.1**2, 0.4**2 + 0.1**2, 0.4**2 + 0.2**2])
    np.testing.assert_allclose(props["inertia"], np.diag(expected), atol=1e-12)


# ----------------------------------------------------------------------------------------------
# The Franka Hand in ACRONYM's own panda frame, against ACRONYM's example mug
# ----------------------------------------------------------------------------------------------

DEPTH = InteropConfig().acronym_tcp_depth_m
# Rz(π/2): composed after a transform, it turns x into y — the convention error of taking the
# hand frame's own axes (its fingers move along its y) for ACRONYM's.
SWAP_XY = np.array(
    [[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1]]
)


def outside_boxes(gripper, points: np.ndarray) -> np.ndarray:
    """Distance [m] of points (..., 3) in the TCP frame outside the nearest of the gripper's
    boxes (0 inside one)."""
    below = np.maximum(gripper.box_min - points[..., None, :], 0.0)
    above = np.maximum(points[..., None, :] - gripper.box_max, 0.0)
    return np.linalg.norm(below + above, axis=-1).min(axis=-1)


def to_local(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (n, 3) of the object frame in each pose's frame: (g, n, 3)."""
    inverse = np.linalg.inv(poses)
    return np.einsum("gij,nj->gni", inverse[:, :3, :3], points) + inverse[:, None, :3, 3]


@pytest.fixture(scope="module")
def franka_mug(tmp_path_factory):
    """Franka-Hand grasps sampled by our sampler on ACRONYM's example mug (loaded as ACRONYM
    loads it), written by our ACRONYM writer and read back by ACRONYM's own loader."""
    from da2_tasks.config import SamplingConfig
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.grasps.sampling import sample_grasps
    from da2_tasks.interop.common import ExportMetadata

    base = tmp_path_factory.mktemp("franka_mug")
    checkout = acronym_checkout(base / "acronym", MUG_MESH, PANDA_MESH)
    with h5py.File(checkout / MUG, "r") as h5:
        scale = h5["object/scale"][()]
    mesh = trimesh.load(str(checkout / MUG_MESH)).apply_scale(scale)
    gripper = load_gripper("franka_hand")
    grasps = sample_grasps(
        mesh, SamplingConfig(target_grasps=40), gripper, np.random.default_rng(0)
    )
    assert len(grasps.poses) == 40
    root, out = base / "warehouse", base / "export"
    (root / "meshes").mkdir(parents=True)
    mesh.export(str(root / "meshes/mug.ply"))
    obj = {
        "object_id": "mug",
        "mesh_path": "meshes/mug.ply",
        "source_sha256": "",
        "category": "Mug",
    }
    width = np.linalg.norm(grasps.contact1 - grasps.contact2, axis=1)
    rows = [
        {"pose": pose.reshape(-1).tolist(), "grasp_id": i, "width_m": w, "cone_tan": 0.4}
        | {"n_pairs": 0, "best_score": None}
        for i, (pose, w) in enumerate(zip(grasps.poses, width, strict=True))
    ]
    metadata = ExportMetadata("all", None, None, None, {})
    path = acronym_h5.write_acronym_object(
        root, out, obj, rows, None, gripper, metadata, InteropConfig()
    )
    script = (
        "import numpy as np\n"
        "from acronym_tools import load_grasps, load_mesh\n"
        f"T, success = load_grasps({path.name!r})\n"
        f"mesh = load_mesh({path.name!r}, mesh_root_dir='.')\n"
        "np.savez('loaded.npz', T=T, success=success, vertices=mesh.vertices, faces=mesh.faces)\n"
    )
    run_acronym(checkout, out, script)
    loaded = np.load(out / "loaded.npz")
    loaded_mesh = trimesh.Trimesh(loaded["vertices"], loaded["faces"], process=False)
    return checkout, gripper, grasps, path, loaded["T"], loaded_mesh


def test_franka_hand_export_is_acronyms_panda(franka_mug):
    _, _, grasps, path, transforms, _ = franka_mug
    with h5py.File(path, "r") as h5:
        assert h5["gripper/type"][()] == b"panda" and h5.attrs["da2_gripper"] == "franka_hand"
        np.testing.assert_array_equal(h5["gripper/configuration"][()], [0.04])  # as ACRONYM's
        offset = h5.attrs["da2_T_tcp_gripper"]
    np.testing.assert_allclose(offset, acronym_offset(DEPTH, native=True))
    np.testing.assert_allclose(offset[:3, :3], np.diag([-1.0, -1.0, 1.0]))  # Rz(π), D behind
    np.testing.assert_allclose(acronym_to_tcp(transforms, DEPTH, native=True), grasps.poses)


def test_franka_contacts_lie_on_acronyms_mug_the_acronym_way(franka_mug):
    """From the transforms ACRONYM's loader returns alone (and the widths), ACRONYM's panda
    convention — fingertip centre D along z, fingers closing along x — puts both contacts on
    the surface of the mesh ACRONYM's loader returns; taking y for the closing axis does not."""
    _, _, _, path, transforms, mesh = franka_mug
    with h5py.File(path, "r") as h5:
        half = h5["grasps/qualities/da2/width_m"][()] / 2.0
        opening = h5["gripper/configuration"][0]
    assert np.all(half <= opening)  # within the panda's fingers
    centre = transforms[:, :3, :3] @ np.array([0.0, 0.0, DEPTH]) + transforms[:, :3, 3]
    for axis, on_surface in ((0, True), (1, False)):
        closing = transforms[:, :3, axis]
        contacts = np.concatenate(
            [centre + half[:, None] * closing, centre - half[:, None] * closing]
        )
        _, distance, _ = trimesh.proximity.closest_point(mesh, contacts)
        if on_surface:
            assert distance.max() < 1e-5  # 0.01 mm: float32 mesh, exact poses
        else:
            assert np.mean(distance < 1e-5) < 0.5


def test_acronyms_panda_mesh_sits_on_our_franka_hand(franka_mug):
    """ACRONYM's panda collision mesh, placed at the loaded transforms as its scripts place it,
    lies inside our Franka Hand's boxes at our grasps' poses (to 0.25 mm: our boxes bound the
    same hand); at today's panda-style frame (no turn by π) its asymmetric housing sticks out."""
    checkout, gripper, grasps, _, transforms, _ = franka_mug
    vertices = trimesh.load(str(checkout / PANDA_MESH)).vertices
    placed = np.einsum("gij,nj->gni", transforms[:, :3, :3], vertices) + transforms[:, None, :3, 3]
    local = np.einsum(
        "gji,gnj->gni", grasps.poses[:, :3, :3], placed - grasps.poses[:, None, :3, 3]
    )
    assert outside_boxes(gripper, local).max() < 2.5e-4
    unturned = grasps.poses @ acronym_offset(DEPTH, native=False)
    local = to_local(grasps.poses[:1], trimesh.transform_points(vertices, unturned[0]))
    assert outside_boxes(gripper, local).max() > 2e-3


def test_acronyms_own_mug_grasps_hold_the_mug_in_our_franka_hand(franka_mug):
    """The reverse: ACRONYM's successful mug grasps, converted into our TCP frame, have mug
    material inside our Franka Hand's closing volume and no material inside its boxes (shrunk
    by 1 mm: they bound the hand) — for all but a few; with x and y swapped, far fewer."""
    checkout, gripper, _, _, _, _ = franka_mug
    transforms, success, mesh = acronym_reader(checkout / MUG, checkout / "data/examples")
    theirs = transforms[success == 1][::3]  # every third of ~1 300: enough, and small
    points = trimesh.sample.sample_surface(mesh, 5000, seed=0)[0]

    def shares(poses: np.ndarray) -> tuple[float, float]:
        local = to_local(poses, points)
        held = np.all((local >= gripper.closing_min) & (local <= gripper.closing_max), axis=-1)
        inside = np.zeros(len(poses), dtype=bool)
        for low, high in zip(gripper.box_min + 1e-3, gripper.box_max - 1e-3, strict=True):
            inside |= np.all((local > low) & (local < high), axis=-1).any(axis=1)
        return float(held.any(axis=1).mean()), float(1.0 - inside.mean())

    held, free = shares(acronym_to_tcp(theirs, DEPTH, native=True))
    assert held >= 0.95 and free >= 0.95
    _, free_swapped = shares(acronym_to_tcp(theirs, DEPTH, native=True) @ SWAP_XY)
    assert free_swapped < 0.7


def test_an_export_takes_the_runs_gripper():
    """export_gripper: the latest run's sampling.gripper; the config's without a run; one line
    naming the gripper when the run's cannot be loaded."""
    import duckdb

    from da2_tasks.interop.common import InteropError, export_gripper

    con = duckdb.connect()

    def runs(*configs: dict) -> None:
        values = [(json.dumps(c), f"2026-01-0{i + 1}") for i, c in enumerate(configs)]
        con.sql("create or replace table run_rows (config_json varchar, finished_at timestamp)")
        if values:
            con.executemany("insert into run_rows values (?, ?)", values)
        con.sql("create or replace view runs as select * from run_rows")

    runs({"sampling": {"gripper": "robotiq_2f85"}}, {"sampling": {"gripper": "franka_hand"}})
    franka = export_gripper(con, InteropConfig())
    assert franka.name == "franka_hand" and acronym_h5.acronym_gripper_type(franka) == "panda"
    runs()
    robotiq = export_gripper(con, InteropConfig())
    assert robotiq.name == "robotiq_2f85" and acronym_h5.acronym_gripper_type(robotiq) is None
    runs({"sampling": {"gripper": "/nowhere/my_gripper.json"}})
    with pytest.raises(
        InteropError, match=re.escape("gripper '/nowhere/my_gripper.json'")
    ) as error:
        export_gripper(con, InteropConfig())
    assert "\n" not in str(error.value)

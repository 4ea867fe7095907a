"""The DA² authors' h5 layout: frames, export → import round trips, duplicate imports."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import trimesh

from da2_tasks.config import InteropConfig, PairConfig, SamplingConfig
from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.interop import h5 as interop
from da2_tasks.reports.stats import connect
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.warehouse import Warehouse

GRIPPER = load_gripper()
OBJECT_ID = "00112233aabbccdd"


def random_poses(rng, n: int) -> np.ndarray:
    """(n, 4, 4) proper TCP poses with contacts along x; a few closing axes along ±z."""
    c1 = rng.normal(size=(n, 3)) * 0.2
    axis = rng.normal(size=(n, 3))
    axis[:3] = [[0, 0, 1], [0, 0, -1], [0, 1e-14, 1]]  # dex-net's degenerate basis
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    c2 = c1 - 0.03 * axis
    return tcp_poses(c1, c2, rng.normal(size=(n, 3)))


# ----------------------------------------------------------------------------------------------
# Frames
# ----------------------------------------------------------------------------------------------


def dexnet_transform(center, axis, angle, offset=0.0675):
    """The authors' `transforms` entry, written out as their code computes it (dex-net
    ParallelJawPtGrasp3D.unrotated_full_axis / rotated_full_axis, robotiq_85 T_mesh_gripper)."""
    grasp_axis_y = axis
    grasp_axis_x = np.array([grasp_axis_y[1], -grasp_axis_y[0], 0])
    if np.linalg.norm(grasp_axis_x) == 0:
        grasp_axis_x = np.array([1, 0, 0])
    grasp_axis_x = grasp_axis_x / np.linalg.norm(grasp_axis_x)
    grasp_axis_z = np.cross(grasp_axis_x, grasp_axis_y)
    unrotated = np.c_[grasp_axis_x, np.c_[grasp_axis_y, grasp_axis_z]]
    cos_t, sin_t = np.cos(angle), np.sin(angle)
    rotation_y = np.c_[[cos_t, 0, sin_t], np.c_[[0, 1, 0], [-sin_t, 0, cos_t]]]
    obj_grasp = np.eye(4)
    obj_grasp[:3, :3] = unrotated.dot(rotation_y)
    obj_grasp[:3, 3] = center
    mesh_gripper = np.eye(4)  # T_mesh_gripper.tf: translation, then rotation rows
    mesh_gripper[:3, 3] = [0.0, offset, 0.0]
    mesh_gripper[:3, :3] = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]
    return obj_grasp @ np.linalg.inv(mesh_gripper)  # T_grasp_gripper = identity


def test_our_fields_reproduce_the_authors_transforms(rng):
    poses = random_poses(rng, 40)
    fields = interop.tcp_to_da2(poses, GRIPPER.max_width_m, 0.0675)
    for k in range(len(poses)):
        expected = dexnet_transform(fields.center[k], fields.axis[k], fields.angle[k])
        np.testing.assert_allclose(fields.transforms[k], expected, atol=1e-12)
    np.testing.assert_allclose(interop.da2_to_tcp(fields.transforms, 0.0675), poses, atol=1e-12)


def test_field_meanings_in_our_tcp_frame(rng):
    poses = random_poses(rng, 30)
    fields = interop.tcp_to_da2(poses, GRIPPER.max_width_m, 0.0675)
    centre, x_axis, z_axis = poses[:, :3, 3], poses[:, :3, 0], poses[:, :3, 2]
    np.testing.assert_allclose(fields.axis, -x_axis)  # contact 1 → contact 2
    np.testing.assert_allclose(fields.center, centre)
    np.testing.assert_allclose(
        fields.end_points[:, 0], centre + 0.0425 * x_axis
    )  # contact 1's side
    np.testing.assert_allclose(fields.end_points[:, 1], centre - 0.0425 * x_axis)
    np.testing.assert_allclose(
        interop.approach_from_angle(fields.axis, fields.angle), z_axis, atol=1e-12
    )
    # The mesh frame: y along the approach, origin 6.75 cm behind the TCP; the authors' stick
    # marker's fingertips (x = ±0.041, y = 0.0675) sit on the closing line through the TCP.
    np.testing.assert_allclose(fields.transforms[:, :3, 1], z_axis, atol=1e-12)
    np.testing.assert_allclose(fields.transforms[:, :3, 3], centre - 0.0675 * z_axis, atol=1e-12)
    tip = fields.transforms @ np.array([0.041, 0.0675, 0.0, 1.0])
    np.testing.assert_allclose(tip[:, :3], centre - 0.041 * x_axis, atol=1e-12)
    mesh_frame = interop.tcp_to_mesh(0.0675)
    assert np.isclose(np.linalg.det(mesh_frame[:3, :3]), 1.0)


def test_omega_terciles_split_by_rank():
    omega = np.array([0.5, 0.1, 0.3, 0.2, 0.9, 0.0, 0.4])
    assert interop.omega_terciles(omega).tolist() == [
        2,
        0,
        1,
        0,
        2,
        0,
        1,
    ]  # sizes 3, 2, 2 as np.array_split


# ----------------------------------------------------------------------------------------------
# A warehouse of real sampled and labelled grasps on an asymmetric watertight object
# ----------------------------------------------------------------------------------------------


def l_shape() -> trimesh.Trimesh:
    """A plate with a post: watertight, its area centroid away from its volume centroid."""
    plate = trimesh.creation.box(extents=(0.5, 0.3, 0.04))
    post = trimesh.creation.box(
        extents=(0.04, 0.04, 0.4),
        transform=trimesh.transformations.translation_matrix((0.2, 0.1, 0.2)),
    )
    mesh = trimesh.boolean.union([plate, post], engine="manifold")
    mesh.apply_translation(-mesh.center_mass)
    assert mesh.is_watertight and np.linalg.norm(mesh.centroid) > 0.01
    return mesh


def build_real(root: Path) -> Warehouse:
    from da2_tasks.grasps import pairing, sampling

    wh = Warehouse(root).init()
    mesh = l_shape()
    atomic_write_bytes(mesh.export(file_type="ply"), wh.mesh_path(OBJECT_ID))
    wh.write(
        "objects",
        OBJECT_ID,
        {
            "object_id": [OBJECT_ID],
            "source_path": ["l.ply"],
            "source_sha256": ["0" * 64],
            "source_name": ["l_shape"],
            "source_set": ["test"],
            "category": ["bracket"],
            "status": ["ok"],
            "reason": [None],
            "scale": [1.0],
            "extents_m": [list(mesh.extents)],
            "n_vertices": [len(mesh.vertices)],
            "n_faces": [len(mesh.faces)],
            "watertight": [True],
            "area_m2": [mesh.area],
            "volume_m3": [mesh.volume],
            "mesh_path": [str(wh.mesh_path(OBJECT_ID).relative_to(wh.root))],
            "seed": [0],
        },
    )
    grasps = sampling.sample_grasps(
        mesh,
        SamplingConfig(target_grasps=60),
        GRIPPER,
        np.random.default_rng(0),
        mesh_key="l-shape",
    )
    n = len(grasps)
    wh.write(
        "grasps",
        OBJECT_ID,
        {
            "object_id": [OBJECT_ID] * n,
            "grasp_id": np.arange(n, dtype=np.int32),
            "pose": list(grasps.poses.reshape(n, 16)),
            "contact1": list(grasps.contact1),
            "contact2": list(grasps.contact2),
            "normal1": list(grasps.normal1),
            "normal2": list(grasps.normal2),
            "width_m": grasps.width_m,
            "block_id": grasps.block_id,
            "approach_index": grasps.approach_index,
            "cone_tan": np.full(n, 0.4),
            "gripper": np.zeros(n, dtype=np.int8),
        },
    )
    pairs = pairing.label_pairs(
        pairing.GraspSet(
            poses=grasps.poses,
            contact1=grasps.contact1,
            contact2=grasps.contact2,
            normal1=grasps.normal1,
            normal2=grasps.normal2,
        ),
        PairConfig(max_pairs=90, per_tercile=30),
        GRIPPER,
        0.05,
        np.random.default_rng(1),
    )
    m = len(pairs.grasp_a)
    assert n >= 30 and m >= 60
    wh.write(
        "pairs",
        OBJECT_ID,
        {
            "object_id": [OBJECT_ID] * m,
            "pair_id": np.arange(m, dtype=np.int32),
            "grasp_a": pairs.grasp_a.astype(np.int32),
            "grasp_b": pairs.grasp_b.astype(np.int32),
            "omega": pairs.omega,
            "msv": pairs.msv,
            "lambda_min": pairs.lambda_min,
            "cos_theta_g": pairs.cos_theta_g,
            "tercile": pairs.tercile.astype(np.int8),
        },
    )
    return wh


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    root = tmp_path_factory.mktemp("real")
    wh = build_real(root / "warehouse")
    summary = interop.export_warehouse(wh.root, root / "export", interop.DA2_FORMAT)
    return wh, root / "export", summary


def table(root: Path, name: str, object_id: str, order: str) -> list[dict]:
    """Rows of one object from a view (``name`` and ``order`` are this module's literals)."""
    sql = f"select * from {name} where object_id = $id order by {order}"
    return connect(root).sql(sql, params={"id": object_id}).to_arrow_table().to_pylist()


def test_export_writes_the_authors_layout(real):
    wh, out, summary = real
    assert summary.n_objects == 1 and summary.files == [out / f"{OBJECT_ID}.h5"]
    pairs = table(wh.root, "pairs", OBJECT_ID, "pair_id")
    n = len(pairs)
    with h5py.File(summary.files[0], "r") as h5:
        shapes = {
            name: h5[name].shape
            for name in (
                "grasps/axis",
                "grasps/angle",
                "grasps/center",
                "grasps/end_points",
                "grasps/grasp_points",
                "grasps/transforms",
                "grasps/qualities/Force_closure",
                "grasps/qualities/Dexterity",
                "grasps/qualities/Torque_optimization",
            )
        }
        assert shapes == {
            "grasps/axis": (n, 2, 3),
            "grasps/angle": (n, 2),
            "grasps/center": (n, 2, 3),
            "grasps/end_points": (n, 2, 2, 3),
            "grasps/grasp_points": (n, 4, 3),
            "grasps/transforms": (n, 2, 4, 4),
            "grasps/qualities/Force_closure": (n, 1),
            "grasps/qualities/Dexterity": (n, 1),
            "grasps/qualities/Torque_optimization": (n, 1),
        }
        np.testing.assert_allclose(
            h5["grasps/qualities/Force_closure"][:, 0], [1 - p["omega"] for p in pairs]
        )
        np.testing.assert_allclose(
            h5["grasps/qualities/Dexterity"][:, 0], [p["msv"] for p in pairs]
        )
        assert (
            h5["object/file"][()].decode("utf-8") == f"meshes/{OBJECT_ID}.ply"
            and h5["object/scale"][()] == 1.0
        )
        # It names its gripper (no run recorded here: InteropConfig's), each arm's, and the
        # jaws of end_points open to that gripper's width.
        gripper = load_gripper(InteropConfig().gripper)
        assert h5["da2py/gripper"][()].tolist() == [gripper.name.encode()] * 2
        assert h5.attrs["da2_gripper"] == gripper.name
        assert h5.attrs["da2_gripper_sha256"] == gripper.sha256
        jaws = np.diff(h5["grasps/end_points"][()], axis=2)
        np.testing.assert_allclose(np.linalg.norm(jaws, axis=-1), gripper.max_width_m)
        assert h5.attrs["da2_gripper_max_width_m"] == gripper.max_width_m


def test_the_authors_loader_finds_the_contacts_on_its_mesh(real):
    """Load as DA2_tools does (mesh − centroid, × scale; grasps/transforms): the stored contacts
    lie on that mesh, and each gripper's jaws straddle its contacts."""
    _, out, summary = real
    with h5py.File(summary.files[0], "r") as h5:
        mesh = trimesh.load(str(out / h5["object/file"][()].decode("utf-8")))
        mesh.apply_translation(-mesh.centroid)
        mesh.apply_scale(h5["object/scale"][()])
        points = np.asarray(h5["grasps/grasp_points"]).reshape(-1, 3)
        transforms = np.asarray(h5["grasps/transforms"])
        ends = np.asarray(h5["grasps/end_points"])
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    assert distance.max() < 1e-6
    contacts = points.reshape(-1, 2, 3)  # (2N, 2, 3) per arm
    jaws = (
        transforms.reshape(-1, 4, 4) @ np.array([[0.0425, 0.0675, 0, 1], [-0.0425, 0.0675, 0, 1]]).T
    )  # (2N, 4, 2)
    np.testing.assert_allclose(
        np.swapaxes(jaws[:, :3], 1, 2)[:, ::-1], ends.reshape(-1, 2, 3), atol=1e-12
    )
    along = np.einsum(
        "nj,nj->n",
        contacts[:, 0] - contacts[:, 1],
        ends.reshape(-1, 2, 3)[:, 0] - ends.reshape(-1, 2, 3)[:, 1],
    )
    assert np.all(along > 0)  # end point 0 is on contact 1's side


def test_export_names_both_grippers_and_spans_each_arms_own(real, tmp_path):
    """Mixed pairs (interop.gripper_b): arm 1's jaws span arm B's gripper, arm 0's arm A's."""
    from da2_tasks.config import InteropConfig

    wh, _out, default = real
    mixed = interop.export_warehouse(
        wh.root, tmp_path / "mixed", interop.DA2_FORMAT, InteropConfig(gripper_b="robotiq_2f140")
    )
    spans = {}
    for name, summary in (("default", default), ("mixed", mixed)):
        with h5py.File(summary.files[0], "r") as h5:
            ends = np.asarray(h5["grasps/end_points"])  # (N, 2, 2, 3)
            spans[name] = np.linalg.norm(ends[:, :, 0] - ends[:, :, 1], axis=-1)  # (N, 2)
            names = (h5["da2py"].attrs["gripper_arm0"], h5["da2py"].attrs["gripper_arm1"])
            assert names == ("robotiq_2f85", "robotiq_2f140" if name == "mixed" else "robotiq_2f85")
            if name == "mixed":
                mixed_transforms = np.asarray(h5["grasps/transforms"])
            else:
                transforms = np.asarray(h5["grasps/transforms"])
    np.testing.assert_allclose(spans["default"], 0.085, atol=1e-12)
    np.testing.assert_allclose(spans["mixed"][:, 0], 0.085, atol=1e-12)
    np.testing.assert_allclose(spans["mixed"][:, 1], 0.140, atol=1e-12)
    np.testing.assert_array_equal(mixed_transforms, transforms)  # the poses are the pairs'


def test_export_import_round_trip(real, tmp_path):
    wh, out, _ = real
    summary = interop.import_da2_folder(tmp_path / "imported", out)
    assert summary.n_files == 1 and summary.n_objects == 1
    new_id = summary.object_ids[0]
    before = table(wh.root, "pairs", OBJECT_ID, "pair_id")
    after = table(tmp_path / "imported", "pairs", new_id, "pair_id")
    assert len(after) == len(before)
    for old, new in zip(before, after, strict=True):
        for key in ("pair_id", "grasp_a", "grasp_b", "tercile"):
            assert old[key] == new[key], key
        for key in ("omega", "msv", "lambda_min", "cos_theta_g"):
            assert new[key] == pytest.approx(old[key], abs=1e-12), key
    old_grasps = {g["grasp_id"]: g for g in table(wh.root, "grasps", OBJECT_ID, "grasp_id")}
    new_grasps = table(tmp_path / "imported", "grasps", new_id, "grasp_id")
    used = {p["grasp_a"] for p in before} | {p["grasp_b"] for p in before}
    assert {g["grasp_id"] for g in new_grasps} == used  # the layout keeps the grasps of pairs only
    for grasp in new_grasps:
        old = old_grasps[grasp["grasp_id"]]
        for key in ("pose", "contact1", "contact2", "normal1", "normal2"):
            np.testing.assert_allclose(grasp[key], old[key], atol=1e-9, err_msg=key)
        assert np.isnan(grasp["cone_tan"]) and grasp["block_id"] == -1
    obj = table(tmp_path / "imported", "objects", new_id, "object_id")[0]
    assert obj["category"] == "bracket" and obj["watertight"] and obj["source_set"] == "da2-h5"
    original = trimesh.load(str(wh.root / f"meshes/{OBJECT_ID}.ply"), process=False)
    imported = trimesh.load(str(tmp_path / "imported" / obj["mesh_path"]), process=False)
    np.testing.assert_allclose(imported.vertices, original.vertices, atol=1e-9)
    kept = table(tmp_path / "imported", "imported_qualities", new_id, "pair_id")
    assert [q["force_closure"] for q in kept] == pytest.approx(
        [1 - p["omega"] for p in before], abs=1e-15
    )
    assert all(q["source_format"] == "da2-h5" for q in kept)


def test_the_import_kernel_returns_records_and_writes_nothing(real, tmp_path):
    from da2_tasks.interop.da2_h5 import import_da2_file, write_da2_import

    _, out, summary = real
    before = sorted(p for p in out.rglob("*"))
    imported = import_da2_file(summary.files[0], out, out)
    assert sorted(p for p in out.rglob("*")) == before
    assert imported.exported_object_id == OBJECT_ID and imported.mesh_ply
    assert len(imported.pairs) == len(imported.qualities) == imported.n_pairs > 0
    assert imported.n_grasps == len(imported.grasps) > 0
    wh = Warehouse(tmp_path / "wh").init()
    write_da2_import(wh, imported)
    assert wh.mesh_path(imported.object_id).is_file()
    assert len(wh.read("pairs", imported.object_id)) == imported.n_pairs


def strip_extensions(source: Path, target: Path) -> Path:
    """A copy of an exported file holding only the authors' datasets."""
    with h5py.File(source, "r") as old, h5py.File(target, "w") as new:
        for name in ("grasps", "object"):
            old.copy(name, new)
    return target


def test_import_of_the_authors_plain_layout(real, tmp_path):
    """No da2py/ extensions: grasps by equal rows, normals from the mesh, terciles by ω-rank,
    poses in the authors' frame moved to the volume centroid."""
    wh, out, summary = real
    folder = tmp_path / "plain"
    folder.mkdir()
    strip_extensions(summary.files[0], folder / "object.h5")
    result = interop.import_da2_folder(tmp_path / "imported", folder, meshes_dir=out)
    new_id = result.object_ids[0]
    before = table(wh.root, "pairs", OBJECT_ID, "pair_id")
    after = table(tmp_path / "imported", "pairs", new_id, "pair_id")
    old_grasps = {g["grasp_id"]: g for g in table(wh.root, "grasps", OBJECT_ID, "grasp_id")}
    new_grasps = {
        g["grasp_id"]: g for g in table(tmp_path / "imported", "grasps", new_id, "grasp_id")
    }
    assert len(new_grasps) == len({p["grasp_a"] for p in before} | {p["grasp_b"] for p in before})
    quality = {
        q["pair_id"]: q
        for q in table(tmp_path / "imported", "imported_qualities", new_id, "pair_id")
    }
    for pair in after:
        old = before[quality[pair["pair_id"]]["source_index"]]
        assert pair["omega"] == pytest.approx(old["omega"], abs=1e-12)
        arms_old = [old_grasps[old["grasp_a"]], old_grasps[old["grasp_b"]]]
        arms_new = [new_grasps[pair["grasp_a"]], new_grasps[pair["grasp_b"]]]
        if quality[pair["pair_id"]]["arms_swapped"]:
            arms_new = arms_new[::-1]
        for a, b in zip(
            arms_old, arms_new, strict=True
        ):  # the origin comes from the PLY's float32 vertices
            np.testing.assert_allclose(b["pose"], a["pose"], atol=1e-7)  # object frame restored
            np.testing.assert_allclose(b["contact1"], a["contact1"], atol=1e-7)
            assert np.dot(b["normal1"], a["normal1"]) > 0.99  # closest face of a box-like mesh
    omega = np.array([p["omega"] for p in after])
    tercile = np.array([p["tercile"] for p in after])
    np.testing.assert_array_equal(tercile, interop.omega_terciles(omega))
    assert all(p["grasp_a"] < p["grasp_b"] for p in after)
    assert np.all(np.diff(tercile) >= 0)  # pair ids ordered by (tercile, ω)


def test_an_import_whose_mesh_is_missing_is_refused_whole(real, tmp_path):
    """A file naming a mesh that is not under the mesh root is not an 'ok' object without its
    mesh: the import is refused, naming the file and --meshes, and writes nothing."""
    _, _, summary = real
    folder = tmp_path / "nomesh"
    folder.mkdir()
    strip_extensions(summary.files[0], folder / "object.h5")
    with pytest.raises(interop.InteropError, match=r"object\.h5: its mesh .* --meshes"):
        interop.import_da2_folder(tmp_path / "imported", folder)  # meshes/ is not beside it
    assert connect(tmp_path / "imported").sql("select count(*) from objects").fetchall() == [(0,)]


def test_bad_files_are_refused(tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "a.h5").write_bytes(b"not an h5 file")
    with pytest.raises(interop.InteropError, match="not an h5 file"):
        interop.import_da2_folder(tmp_path / "wh", folder)
    (folder / "a.h5").unlink()
    with h5py.File(folder / "b.h5", "w") as h5:
        h5["object/scale"] = 1.0
    with pytest.raises(interop.InteropError, match="no grasps/transforms"):
        interop.import_da2_folder(tmp_path / "wh", folder)
    with pytest.raises(interop.InteropError, match="not found"):
        interop.import_da2_folder(tmp_path / "wh", tmp_path / "missing")


def test_cli_export_and_import(real, tmp_path, capsys):
    from flows import cli

    wh, _, _ = real
    assert (
        cli.main(
            ["export", "--format", "da2-h5", str(tmp_path / "out"), "--warehouse", str(wh.root)]
        )
        == 0
    )
    assert (
        cli.main(
            [
                "import",
                "--format",
                "da2-h5",
                str(tmp_path / "out"),
                "--warehouse",
                str(tmp_path / "wh"),
            ]
        )
        == 0
    )
    assert "da2 import: 1 files: 1 objects" in capsys.readouterr().out
    assert (
        cli.main(
            [
                "import",
                "--format",
                "da2-h5",
                str(tmp_path / "nothing"),
                "--warehouse",
                str(tmp_path / "wh"),
            ]
        )
        == 2
    )


def test_an_object_without_pairs_imports_as_empty_tables(tmp_path):
    """The authors write `[]` for every dataset of an object whose pairs all failed."""
    folder = tmp_path / "empty"
    folder.mkdir()
    with h5py.File(folder / "none.h5", "w") as h5:
        for name in ("axis", "angle", "center", "end_points", "grasp_points", "transforms"):
            h5[f"grasps/{name}"] = np.zeros(0)
        for name in interop.QUALITY_NAMES:
            h5[f"grasps/qualities/{name}"] = np.zeros(0)
        h5["object/file"] = np.bytes_(b"plank.obj")
        h5["object/scale"] = 0.5
    trimesh.creation.box(extents=(0.9, 0.25, 0.03)).export(str(folder / "plank.obj"))
    summary = interop.import_da2_folder(tmp_path / "wh", folder)
    assert (summary.n_objects, summary.n_grasps, summary.n_pairs) == (1, 0, 0)
    con = connect(tmp_path / "wh")
    assert con.sql("select scale, status from objects").fetchall() == [(0.5, "ok")]
    assert con.sql("select count(*) from pairs").fetchall() == [(0,)]

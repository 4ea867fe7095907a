"""Simulated lifts: the two-face squeeze calibration in MuJoCo, the success criterion, the
stratified sample, and the lift stage on the tiny warehouse."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from da2_tasks.config import PhysicsConfig, load_config
from da2_tasks.physics import lift
from tests.helpers import scalar

pytest.importorskip("mujoco")

GRIP = 20.0  # N per pad
CONFIG = PhysicsConfig(grip_force_n=GRIP)


def board_squeeze():
    """A 6 cm board (0.06 × 0.4 × 0.3 m) squeezed on its faces x = ±0.03 by two grippers
    approaching from above at y = ±0.1 (TCP: +z approach = world −z, +x closing)."""
    import trimesh

    board = trimesh.creation.box(extents=(0.06, 0.4, 0.3))
    poses = []
    for y in (0.1, -0.1):
        pose = np.eye(4)
        z, x = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])
        pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        pose[:3, 3] = (0.0, y, 0.13)
        poses.append(pose)
    contacts = np.array(
        [[0.03, 0.1, 0.13], [-0.03, 0.1, 0.13], [0.03, -0.1, 0.13], [-0.03, -0.1, 0.13]]
    )
    return board, contacts[None], np.stack(poses)[None]


def test_squeezed_board_holds_below_the_friction_limit_and_drops_above():
    # four pads, each pressing with F_grip: friction carries at most 4 μ F_grip, i.e. each
    # gripper holds 2 μ F_grip / g
    board, contacts, poses = board_squeeze()
    limit = 2 * (2 * CONFIG.mu * GRIP / CONFIG.gravity)
    below = lift.simulate_pairs(
        board, contacts, poses, dataclasses.replace(CONFIG, payload_kg=0.8 * limit)
    )
    above = lift.simulate_pairs(
        board, contacts, poses, dataclasses.replace(CONFIG, payload_kg=1.2 * limit)
    )
    assert below.success[0] and below.pads_touching[0] == 4
    assert below.rise_m[0] > 0.18 and below.slip_m[0].max() < 0.005
    assert not above.success[0]
    assert above.rise_m[0] < 0.0  # it fell


def test_a_cloud_of_the_board_holds_and_drops_as_its_mesh_does(rng):
    # selection's own lift check runs on points, not a mesh: the board's surface sampled as a
    # camera cloud (3 mm apart, as selection's voxels) gives the same friction limit
    board, contacts, poses = board_squeeze()
    points, _ = trimesh_sample(board, rng)
    inertia = lift.box_inertia(points.max(axis=0) - points.min(axis=0), 1.0)
    limit = 2 * (2 * CONFIG.mu * GRIP / CONFIG.gravity)
    outcomes = []
    for share in (0.8, 1.2):
        config = dataclasses.replace(CONFIG, payload_kg=share * limit)
        result = lift.simulate_patches(points, inertia * share * limit, contacts, poses, config)
        outcomes.append(bool(result.success[0]))
    assert outcomes == [True, False]


def trimesh_sample(mesh, rng, spacing_m: float = 0.003):
    """Surface points of ``mesh`` about ``spacing_m`` apart (a cloud of every face)."""
    import trimesh

    count = int(mesh.area / spacing_m**2)
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(2**31)))
    return np.asarray(points), faces


@pytest.mark.parametrize("name", ["robotiq_2f85", "franka_hand", "robotiq_2f140"])
def test_each_grippers_lift_is_built_from_its_file_and_holds_the_friction_limit(name):
    import mujoco

    from da2_tasks.grasps.gripper import load_gripper

    gripper = load_gripper(name)
    board, contacts, poses = board_squeeze()
    vertices = lift.fine_vertices(board, CONFIG.patch_margin_m)
    patches = [
        lift.grasp_patch(vertices, contacts[0, 2 * g], contacts[0, 2 * g + 1], 0.02)
        for g in range(2)
    ]
    for override, mass in ((None, gripper.mass_kg), (2.5, 2.5)):
        config = dataclasses.replace(CONFIG, lift_gripper_mass_kg=override)
        xml = lift.scene_xml(patches, np.eye(3) * 1e-3, poses[0], config, gripper)
        model = mujoco.MjModel.from_xml_string(xml)
        assert model.body("base0").mass[0] == pytest.approx(mass)
    for side, row in zip("pn", gripper.pad_index, strict=True):
        lo, hi = gripper.box_min[row], gripper.box_max[row]
        np.testing.assert_allclose(model.geom(f"pad0{side}").size, (hi - lo) / 2, atol=1e-9)
        np.testing.assert_allclose(model.geom(f"pad0{side}").pos, (hi + lo) / 2, atol=1e-9)
        assert model.joint(f"slide0{side}").range[1] == pytest.approx(gripper.max_width_m / 2)
    com, inertia = lift.base_inertia(gripper, gripper.mass_kg)
    assert com[2] < 0 and np.all(np.linalg.eigvalsh(inertia) > 0)  # behind the TCP, proper
    # every gripper's pads hold the board below the friction limit and drop it above
    limit = 2 * (2 * CONFIG.mu * GRIP / CONFIG.gravity)
    below, above = (
        lift.simulate_pairs(board, contacts, poses, replace_payload(share * limit), gripper)
        for share in (0.8, 1.2)
    )
    assert below.success[0] and below.pads_touching[0] == 4, below
    assert not above.success[0]


def replace_payload(payload_kg: float) -> PhysicsConfig:
    return dataclasses.replace(CONFIG, payload_kg=payload_kg)


def test_open_jaws_do_not_count_as_a_lift():
    # jaws that cannot push leave the object resting on nothing: no rise, no pads
    board, contacts, poses = board_squeeze()
    weak = dataclasses.replace(CONFIG, payload_kg=1.0, grip_force_n=1e-3)
    result = lift.simulate_pairs(board, contacts, poses, weak)
    assert not result.success[0]


def test_stratified_sample_is_seeded_and_covers_every_stratum(rng):
    tercile = np.repeat([0, 1, 2], 50)
    payload = rng.random(150)
    first = lift.sample_pairs(tercile, payload, 12, np.random.default_rng(1))
    again = lift.sample_pairs(tercile, payload, 12, np.random.default_rng(1))
    np.testing.assert_array_equal(first, again)
    assert len(first) == len(set(first)) == 12
    for t in range(3):
        members = np.flatnonzero(tercile == t)
        median = np.median(payload[members])
        chosen = first[tercile[first] == t]
        assert np.sum(payload[chosen] <= median) == 2 and np.sum(payload[chosen] > median) == 2
    assert len(lift.sample_pairs(tercile[:5], payload[:5], 12, rng)) == 5  # fewer than asked


def test_lift_stage_on_the_tiny_warehouse(tiny_warehouse, tmp_path):
    from da2_tasks.store.warehouse import Warehouse
    from flows.physics import run_lifts

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    config = load_config("tiny")
    config = dataclasses.replace(
        config, physics=dataclasses.replace(config.physics, lift_pairs_per_object=2)
    )
    summary = run_lifts(root, config)
    assert not summary["failures"]
    assert summary["n_lifts"] == 2 * summary["n_objects"] > 0
    con = Warehouse(root).connect()
    orphans = scalar(
        con, "select count(*) from pair_lifts l anti join pair_physics x using (object_id, pair_id)"
    )
    assert orphans == 0
    bad = scalar(
        con,
        "select count(*) from pair_lifts where success and (rise_m < 0.15 or pads_touching < 4 "
        "or greatest(slip_a_m, slip_b_m) > 0.02)",
    )
    assert bad == 0
    from da2_tasks.reports.physics import LIFT_MEASURES, lift_auc
    from da2_tasks.store.queries import rows

    groups = rows(con, "lift_by_group")
    for grouping in ("tercile", "label", "payload_ok"):
        assert sum(r["n_lifts"] for r in groups if r["grouping"] == grouping) == summary["n_lifts"]
    assert [r.measure for r in lift_auc(root, n_boot=20)] == list(LIFT_MEASURES)
    again = run_lifts(root, config)  # every payload and lift task cached
    assert again["n_executed"] == 0 and again["n_cached"] == 2 * summary["n_objects"]

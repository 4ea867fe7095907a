"""The Franka FR3 pair: its kinematics against franka_description's, its analytic IK against
forward kinematics, and scene_reach rows of 7-joint arms."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from da2_tasks.config import ReachConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.reach import franka_ik, kernel
from da2_tasks.reach.arms import load_setup, parse_setup, setup_path
from schemas.tables import SCENE_REACH
from tests.test_reach import TABLE, top_down

CONFIG = ReachConfig()
SETUP = load_setup("fr3_pair")
MODEL = SETUP.model

# franka_description 1.0.1 robots/fr3/kinematics.yaml: each joint's origin (x, y, z, roll, pitch,
# yaw) in its parent link, the joint turning about its child's z; joint8 the flange
FRANKA_KINEMATICS = [
    (0, 0, 0.333, 0, 0, 0),
    (0, 0, 0, -np.pi / 2, 0, 0),
    (0, -0.316, 0, np.pi / 2, 0, 0),
    (0.0825, 0, 0, np.pi / 2, 0, 0),
    (-0.0825, 0.384, 0, -np.pi / 2, 0, 0),
    (0, 0, 0, np.pi / 2, 0, 0),
    (0.088, 0, 0, np.pi / 2, 0, 0),
]
FLANGE_Z = 0.107


def urdf_flange(q: np.ndarray) -> np.ndarray:
    """The flange pose by the URDF's chain of origins and z rotations (an independent FK)."""
    pose = np.eye(4)
    for (x, y, z, roll, pitch, yaw), angle in zip(FRANKA_KINEMATICS, q, strict=True):
        origin = np.eye(4)
        origin[:3, :3] = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()
        origin[:3, 3] = (x, y, z)
        turn = np.eye(4)
        turn[:3, :3] = Rotation.from_euler("z", angle).as_matrix()
        pose = pose @ origin @ turn
    flange = np.eye(4)
    flange[2, 3] = FLANGE_Z
    return pose @ flange


def in_limits(q: np.ndarray) -> np.ndarray:
    lower, upper = MODEL.joint_limits[:, 0], MODEL.joint_limits[:, 1]
    return ((q >= lower) & (q <= upper)).all(axis=-1)


@pytest.fixture
def configurations(rng) -> np.ndarray:
    """Random configurations within the FR3's joint limits: their poses are reachable."""
    lower, upper = MODEL.joint_limits.T
    return rng.uniform(lower, upper, (400, 7))


def test_forward_kinematics_is_franka_descriptions(configurations):
    ours = MODEL.flange(configurations)
    theirs = np.stack([urdf_flange(q) for q in configurations])
    assert np.abs(ours - theirs).max() < 1e-12
    # the setup's hand is the library's Franka Hand, mounted as franka_description mounts it
    np.testing.assert_allclose(
        MODEL.T_flange_tcp, load_gripper("franka_hand").T_flange_tcp, atol=1e-15
    )
    assert MODEL.n_joints == 7 and MODEL.ik == "franka"


def test_every_ik_solution_reproduces_its_pose_and_the_original_is_among_them(configurations):
    """With q7 set to the configuration's own, the configuration is one of the ≤ 8 solutions;
    on the sampled q7 grid every solution reproduces the pose to 1e-6."""
    poses = MODEL.flange(configurations)
    recovered = 0
    for q, pose in zip(configurations, poses, strict=True):  # one q7 per pose: q7 is per pose
        solutions = franka_ik.solve(MODEL, pose[None], q[None, 6])[0]  # (8, 7)
        found = np.isfinite(solutions).all(axis=1)
        assert 1 <= found.sum() <= franka_ik.SOLUTIONS_PER_Q7
        gap = np.abs(np.angle(np.exp(1j * (solutions[found] - q)))).max(axis=1)
        recovered += gap.min() < 1e-6
    assert recovered == len(configurations)  # complete: no branch of the arm is missed
    grid = kernel.redundant_values(MODEL, CONFIG)
    solutions = franka_ik.solve(MODEL, poses, grid)  # (n, 8 · k, 7), vectorised over poses
    found = np.isfinite(solutions).all(axis=-1)
    rows = np.nonzero(found)
    assert found.any(axis=1).mean() > 0.7  # most poses have a solution at some grid value
    assert np.abs(MODEL.flange(solutions[rows]) - poses[rows[0]]).max() < 1e-6
    np.testing.assert_array_equal(
        solutions[..., 6][found], np.broadcast_to(np.repeat(grid, 8), found.shape)[found]
    )


def test_solve_arm_keeps_exact_solutions_within_the_joint_limits(configurations):
    T_world_tcp = SETUP.T_world_base[0] @ MODEL.tcp(configurations)
    solutions = kernel.solve_arm(
        MODEL, SETUP.T_world_base[0], T_world_tcp, kernel.table_box(TABLE), None, CONFIG
    )
    slots = 8 * CONFIG.redundant_samples
    assert solutions.q.shape == (len(configurations), slots, 7)
    found = np.isfinite(solutions.q).all(axis=-1)
    rows = np.nonzero(found)
    T_base_tcp = np.linalg.inv(SETUP.T_world_base[0]) @ T_world_tcp
    assert np.abs(MODEL.tcp(solutions.q[rows]) - T_base_tcp[rows[0]]).max() < 1e-6
    assert in_limits(solutions.q[rows]).all()
    # the pre-grasp: the TCP backed off along its −z, the same q7, every joint close
    valid = np.nonzero(solutions.valid)
    assert len(valid[0]) > 0
    back_off = np.eye(4)
    back_off[2, 3] = -CONFIG.pregrasp_distance_m
    reached = MODEL.tcp(solutions.q_pre[valid])
    assert np.abs(reached - T_base_tcp[valid[0]] @ back_off).max() < 1e-6
    assert in_limits(solutions.q_pre[valid]).all()
    np.testing.assert_array_equal(solutions.q_pre[valid][:, 6], solutions.q[valid][:, 6])
    step = np.abs(solutions.q_pre[valid] - solutions.q[valid]).max(axis=-1)
    assert step.max() <= CONFIG.pregrasp_max_joint_step_rad


def test_manipulability_of_seven_joints_is_that_of_a_numerical_jacobian(configurations):
    """√det(J Jᵀ) of the 6×7 Jacobian, J by central differences of the flange pose."""
    q = configurations[:20]
    ours = MODEL.manipulability(MODEL.frames(q))
    step = 1e-6
    for row, value in zip(q, ours, strict=True):
        columns = []
        for joint in range(7):
            plus, minus = row.copy(), row.copy()
            plus[joint] += step
            minus[joint] -= step
            a, b = MODEL.flange(plus), MODEL.flange(minus)
            linear = (a[:3, 3] - b[:3, 3]) / (2 * step)
            spin = (a[:3, :3] - b[:3, :3]) / (2 * step) @ MODEL.flange(row)[:3, :3].T
            columns.append(np.r_[linear, spin[2, 1], spin[0, 2], spin[1, 0]])
        jacobian = np.stack(columns, axis=1)  # (6, 7)
        assert value == pytest.approx(np.sqrt(np.linalg.det(jacobian @ jacobian.T)), rel=1e-5)


def test_a_pair_at_the_table_centre_is_reachable_and_rows_hold_seven_joints():
    poses = np.stack([top_down(-0.2, 0.0, 0.2), top_down(0.2, 0.0, 0.2)])
    result = kernel.scene_reach(
        SETUP, np.eye(4), poses, np.array([0]), np.array([1]), None, TABLE, CONFIG
    )
    pairs = result.pairs
    assert pairs.reachable[0] and pairs.assignment[0] == 0  # grasp a (x < 0) by the left arm
    assert pairs.arm_arm_clearance[0] > CONFIG.arm_margin_m
    for arm, q, pose in ((0, pairs.q_left[0], poses[0]), (1, pairs.q_right[0], poses[1])):
        assert in_limits(q)
        np.testing.assert_allclose(SETUP.T_world_base[arm] @ MODEL.tcp(q), pose, atol=1e-6)
    table = kernel.reach_record(np.array([7]), SETUP.name, pairs).to_table("scene", "object")
    assert table.schema.equals(SCENE_REACH)
    assert table.column("setup").to_pylist() == ["fr3_pair"]
    assert [len(q) for q in table.column("q_left").to_pylist()] == [7]
    # far outside both arms' reach: no IK
    far = np.stack([top_down(-0.2, 1.5, 0.2), top_down(0.2, 1.5, 0.2)])
    result = kernel.scene_reach(
        SETUP, np.eye(4), far, np.array([0]), np.array([1]), None, TABLE, CONFIG
    )
    assert not result.pairs.reachable[0] and result.pairs.reason == ["no_ik"]


def test_a_model_of_another_structure_is_refused_by_the_franka_ik():
    data = json.loads(setup_path("fr3_pair").read_text())
    data["model"]["dh_a_m"][4] = -0.05  # a5 ≠ −a4: not the Panda/FR3 geometry
    other = parse_setup(data).model
    with pytest.raises(ValueError, match="Panda/FR3 structure"):
        franka_ik.solve(other, np.eye(4)[None], np.zeros(1))


def test_reach_cli_takes_the_arm_setup_by_name(tmp_path, capsys):
    from flows.cli import main

    (tmp_path / "tables").mkdir()
    with pytest.raises(SystemExit) as exit_:
        main(["reach", "--warehouse", str(tmp_path), "--arms", "no_such_pair"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "reach.setup" in err and "'no_such_pair'" in err and "fr3_pair" in err
    assert len(err.strip().splitlines()) == 1

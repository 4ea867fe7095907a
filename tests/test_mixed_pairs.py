"""Mixed pairs (``sampling.gripper_b``): arm A carries the 2F-85, arm B another gripper.

Grasps are sampled for each gripper, and each pair holds one of each: the invariants of today's
grasps and pairs hold with each grasp checked against its own gripper (trimesh for the surface
and the boxes, FCL for the gripper–gripper overlap of A's boxes against B's, a naive 6×12 grasp
matrix for the measures: the helpers of tests/test_gripper_sampling.py and test_measures.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from da2_tasks.config import PairConfig, PhysicsConfig, SamplingConfig, load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import label_pairs
from da2_tasks.grasps.sampling import sample_grasps, sample_run_grasps
from da2_tasks.physics import lift, payload
from da2_tasks.reach.arms import load_setup
from da2_tasks.scenes import crops
from da2_tasks.store.files import EMPTY_SHARD
from da2_tasks.store.warehouse import Warehouse
from schemas.records import (
    GraspSet,
    PairPhysics,
    PairSet,
    PairStats,
    ScenePairReach,
    ScenePairs,
    SceneRecord,
)
from tests.helpers import good_meshes
from tests.test_measures import check_pair_set
from tests.test_sampling import _box_sample_points

CONFIG = SamplingConfig(target_grasps=60)
PAIRS = PairConfig(max_pairs=60, per_tercile=20)
APPROACH_M = CONFIG.approach_distance_m


def _mixed(mesh: trimesh.Trimesh, name_b: str, key: str, config: SamplingConfig = CONFIG):
    grippers = [load_gripper(), load_gripper(name_b)]
    rngs = [np.random.default_rng(7), np.random.default_rng(8)]
    return grippers, sample_run_grasps(mesh, config, grippers, rngs, mesh_key=key)


def check_grasps_of_each_gripper(mesh: trimesh.Trimesh, grasps: GraspSet, grippers) -> None:
    """Contacts on the surface, widths within the grasp's own gripper's opening, no box of the
    grasp's own gripper (at the pose and along the approach) inside the mesh."""
    for contact in (grasps.contact1, grasps.contact2):
        _closest, distance, _faces = trimesh.proximity.closest_point(mesh, contact)
        assert distance.max() < 1e-6
    for index, gripper in enumerate(grippers):
        own = grasps.gripper == index
        assert own.any(), f"no grasp of {gripper.name}"
        assert (grasps.width_m[own] <= gripper.max_width_m + 1e-12).all()
        points = _box_sample_points(grasps.poses[own], APPROACH_M, gripper=gripper)
        signed = trimesh.proximity.signed_distance(mesh, points.reshape(-1, 3))
        assert (signed < 1e-6).all(), f"a box of {gripper.name} penetrates the mesh"


@pytest.fixture(scope="module")
def stool() -> trimesh.Trimesh:
    from da2_tasks.objects.procedural import builtin_objects

    mesh = next(o for o in builtin_objects(1) if o.category == "stool4").mesh.copy()
    mesh.apply_translation(-mesh.center_mass)
    return mesh


@pytest.mark.parametrize("name_b", ["franka_hand", "robotiq_2f140"])
def test_mixed_grasps_and_pairs_keep_the_invariants(stool, name_b):
    grippers, grasps = _mixed(stool, name_b, "stool4")
    assert np.array_equal(grasps.grasp_id, np.arange(len(grasps)))
    # arm A's grasps first, each gripper's exactly what sampling with it alone gives
    assert np.all(np.diff(grasps.gripper) >= 0)
    for index, gripper in enumerate(grippers):
        alone = sample_grasps(stool, CONFIG, gripper, np.random.default_rng(7 + index), "stool4")
        own = grasps.gripper == index
        assert np.array_equal(grasps.poses[own], alone.poses)
        assert np.array_equal(grasps.contact2[own], alone.contact2)
    assert grasps.stats["n_grasps"] == len(grasps) == 2 * CONFIG.target_grasps
    check_grasps_of_each_gripper(stool, grasps, grippers)

    pairs = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert len(pairs) == PAIRS.max_pairs, pairs.stats
    check_pair_set(pairs, grasps, PAIRS, grippers[0], grippers[1])
    again = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert np.array_equal(again.grasp_a, pairs.grasp_a) and np.array_equal(again.msv, pairs.msv)


def test_arm_b_with_the_2f140_grasps_what_no_2f85_can():
    """The mixing is real: a 10 cm slab beside a 3 cm bar. The 2F-85 (85 mm) grasps only the
    bar; with the 2F-140 on arm B, kept pairs hold the slab across its 10 cm on B's side."""
    slab = trimesh.creation.box([0.4, 0.3, 0.1])
    bar = trimesh.creation.box([0.4, 0.03, 0.03])
    bar.apply_translation([0.0, 0.3, 0.0])
    mesh = trimesh.util.concatenate([slab, bar])
    grippers, grasps = _mixed(
        mesh, "robotiq_2f140", "slab-and-bar", SamplingConfig(target_grasps=40)
    )
    check_grasps_of_each_gripper(mesh, grasps, grippers)
    assert (grasps.width_m[grasps.gripper == 0] < 0.085).all()
    pairs = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    check_pair_set(pairs, grasps, PAIRS, grippers[0], grippers[1])
    width_b = grasps.width_m[pairs.grasp_b]
    assert (width_b > 0.099).sum() >= 5, np.sort(width_b)


def test_a_gripper_without_grasps_leaves_no_pair_and_says_why(stool):
    grippers, grasps = _mixed(stool, "franka_hand", "stool4")
    only_a = GraspSet(
        grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
    )  # gripper: all 0
    pairs = label_pairs(
        only_a, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert len(pairs) == 0 and pairs.stats["n_candidates"] == 0
    assert (
        pairs.stats["reason"] == "no grasp of one gripper (120 of robotiq_2f85, 0 of franka_hand)"
    )


def test_one_gripper_gives_the_grasps_of_sample_grasps(stool):
    gripper = load_gripper()
    one = sample_run_grasps(stool, CONFIG, [gripper], [np.random.default_rng(7)], "stool4")
    alone = sample_grasps(stool, CONFIG, gripper, np.random.default_rng(7), "stool4")
    assert one.to_table("x").equals(alone.to_table("x"))
    assert (one.gripper == 0).all()


def test_gripper_b_keys_and_validation():
    from flows.keys import gripper_hash, grippers_hash

    default = load_config("tiny")
    same = load_config("tiny", sampling={"gripper_b": "robotiq_2f85"})
    mixed = load_config("tiny", sampling={"gripper_b": "franka_hand"})
    assert default.sampling.grippers == same.sampling.grippers == ("robotiq_2f85",)
    assert mixed.sampling.grippers == ("robotiq_2f85", "franka_hand")
    # a default run's hashes leave the new field out (its caches stay valid) ...
    assert "gripper_b" not in default.key_dict()["sampling"]
    # (the tiny preset's sampling hash as main computed it before the field existed, f1945d2)
    assert default.stage_hash("sampling") == "99b5007f8faf4178"
    # ... a mixed run's hold it and the second file's content
    assert mixed.stage_hash("sampling") != default.stage_hash("sampling")
    assert grippers_hash(mixed) == (gripper_hash("robotiq_2f85"), gripper_hash("franka_hand"))
    from da2_tasks.config import ConfigError

    with pytest.raises(ConfigError, match=r"sampling\.gripper_b"):
        load_config("tiny", sampling={"gripper_b": "no_such_gripper"})


@pytest.mark.render
def test_a_mixed_dataset_run(prefect_harness, tmp_path):
    """The dataset flow with gripper_b = the Franka Hand: grasps of both grippers, pairs of one
    of each, every invariant checked on the warehouse's tables."""
    from da2_tasks.objects import ingest
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    config = load_config(
        "tiny",
        sampling={"target_grasps": 40, "gripper_b": "franka_hand"},
        pairs={"max_pairs": 30, "per_tercile": 10},
        scenes={"scenes_per_object": 1},
        physics={"f_max_n": 100.0},  # above the Franka Hand's 70 N: its contacts get less
    )
    summary = run_dataset(tmp_path / "wh", config, folder, preset="tiny")
    assert summary["n_failed"] == 0, summary["failures"]
    wh = Warehouse(tmp_path / "wh")
    grippers = [load_gripper(), load_gripper("franka_hand")]
    ids = sorted(p.name.removeprefix("shard=") for p in (wh.tables_dir / "pairs").glob("shard=*"))
    ids = [i for i in ids if i != EMPTY_SHARD]
    assert len(ids) == 2, ids
    n_reached = 0
    for object_id in ids:
        grasps = GraspSet.from_table(wh.read("grasps", object_id))
        stats = PairStats.from_table(wh.read("pair_stats", object_id))
        pairs = dataclasses.replace(
            PairSet.from_table(wh.read("pairs", object_id)), stats=dataclasses.asdict(stats)
        )
        mesh = ingest.load_normalised(wh.mesh_path(object_id))
        check_grasps_of_each_gripper(mesh, grasps, grippers)
        assert len(pairs) > 0, stats
        check_pair_set(pairs, grasps, config.pairs, grippers[0], grippers[1])
        # the scene counts each arm's points in its own gripper's closing volume
        (scene_dir,) = [
            p
            for p in (wh.tables_dir / "scenes").glob("shard=*")
            if p.name != f"shard={EMPTY_SHARD}"
            and SceneRecord.from_table(wh.read("scenes", p.name[6:])).object_id == object_id
        ]
        scene = SceneRecord.from_table(wh.read("scenes", scene_dir.name[6:]))
        scene_pairs = ScenePairs.from_table(wh.read("scene_pairs", scene.scene_id))
        assert np.array_equal(scene_pairs.pair_id, pairs.pair_id)
        points, _view = np.load(wh.root / scene.points_path).values()
        world = scene.T_world_object @ grasps.poses
        for counts, rows, gripper in (
            (scene_pairs.n_points_a, pairs.grasp_a, grippers[0]),
            (scene_pairs.n_points_b, pairs.grasp_b, grippers[1]),
        ):
            expected = crops.closing_volume_counts(points, world[rows], gripper)
            np.testing.assert_array_equal(counts, expected)
            assert expected.any()
        # the payload: the optimal forces at each pair's maximum payload keep grasp_a's
        # contacts within 100 N, grasp_b's within the Franka Hand's 70 N, one at its limit
        physics = PairPhysics.from_table(wh.read("pair_physics", object_id))
        assert np.array_equal(physics.pair_id, pairs.pair_id)
        ok = physics.feasible
        assert ok.any() and physics.f_max == 100.0
        load = np.linalg.norm(physics.forces.reshape(-1, 4, 3), axis=-1)[ok]
        load *= physics.max_payload_kg[ok, None]
        limits = np.array([100.0, 100.0, 70.0, 70.0])
        assert np.all(load <= limits * (1 + 1e-5))
        np.testing.assert_allclose((load / limits).max(axis=1), 1.0, rtol=1e-4)
        # reach: the left arm carries the 2F-85 and takes grasp_a, the right the hand and grasp_b
        reach = ScenePairReach.from_table(wh.read("scene_reach", scene.scene_id))
        assert np.array_equal(reach.pair_id, pairs.pair_id)
        took = reach.reachable
        n_reached += int(took.sum())
        assert (reach.assignment[took] == 0).all()
        setup = load_setup(config.reach.setup, grippers[0])
        for arm, q, model, grasp in (
            (0, reach.q_left, setup.model, pairs.grasp_a),
            (1, reach.q_right, setup.with_gripper(grippers[1]).model, pairs.grasp_b),
        ):
            tcp = setup.T_world_base[arm] @ model.tcp(q[took])
            np.testing.assert_allclose(tcp, world[grasp[took]], atol=1e-6)
    assert n_reached > 0


# --------------------------------------------------------------- payload, lifts and reach


PHYSICS_100 = PhysicsConfig(f_max_n=100.0)  # above the Franka Hand's 70 N, below the 2F-85's


def cvxpy_max_payload(points, normals, limits_n, config: PhysicsConfig) -> float:
    """An independent formulation: the largest mass [kg] whose weight four cone forces balance
    with each ‖f_i‖ ≤ its own limit (object frame, cvxpy SOCs about −n)."""
    import cvxpy as cp

    axis = -normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    mass, f = cp.Variable(), cp.Variable((4, 3))
    skew = [np.cross(np.eye(3), p) for p in points]  # [p]×: row k is e_k × p, so [p]× f = p × f
    moment = sum(skew[i] @ f[i] for i in range(4))
    weight = cp.hstack([0.0, 0.0, config.gravity * mass])
    constraints = [cp.sum(f, axis=0) == weight, moment == 0]
    for i in range(4):
        along = axis[i] @ f[i]
        constraints += [
            cp.SOC(config.mu * along, f[i] - along * axis[i]),
            cp.SOC(cp.Constant(limits_n[i]), f[i]),
        ]
    problem = cp.Problem(cp.Maximize(mass), constraints)
    problem.solve(solver=cp.CLARABEL)
    return float(mass.value) if problem.status in ("optimal", "optimal_inaccurate") else 0.0


def test_each_contact_of_a_mixed_pair_is_bounded_by_its_own_gripper(rng):
    """2F-85 (235 N) on arm A, Franka Hand (70 N) on arm B, f_max_n = 100 N: grasp_a's contacts
    may press 100 N, grasp_b's only 70 N. The payload lies between the one-gripper value (all
    at 100 N) and the all-70-N one, equals an independent maximum-mass formulation, and the
    stored forces scaled to it keep each contact within its own limit, one at it."""
    from tests.test_physics_payload import box_pairs

    pytest.importorskip("cvxpy")
    a, b = load_gripper(), load_gripper("franka_hand")
    physics = payload.gripper_limited(PHYSICS_100, a.force_limit_n, b.force_limit_n)
    limits = payload.contact_limits(PHYSICS_100, a.force_limit_n, b.force_limit_n)
    assert physics.f_max_n == 100.0 and limits.tolist() == [100.0, 100.0, 70.0, 70.0]
    points, normals = box_pairs(rng, 40)
    one = payload.solve_payload(points, normals, payload.gripper_limited(physics, a.force_limit_n))
    mixed = payload.solve_payload(points, normals, physics, limits)
    weakest = payload.solve_payload(points, normals, dataclasses.replace(physics, f_max_n=70.0))
    f = one.feasible
    assert f.sum() >= 10 and (~f).any()
    np.testing.assert_array_equal(mixed.feasible, f)
    assert np.all(mixed.max_payload_kg[f] <= one.max_payload_kg[f] * (1 + 1e-6))
    assert np.all(mixed.max_payload_kg[f] >= weakest.max_payload_kg[f] * (1 - 1e-6))
    assert np.mean(mixed.max_payload_kg[f] < one.max_payload_kg[f] * 0.99) > 0.5  # it matters
    theirs = [
        cvxpy_max_payload(p, n, limits, physics) for p, n in zip(points[f], normals[f], strict=True)
    ]
    np.testing.assert_allclose(mixed.max_payload_kg[f], theirs, rtol=1e-4)
    # the optimal forces at the maximum payload: each contact within its own limit, one at it
    load = np.linalg.norm(mixed.forces[f], axis=-1) * mixed.max_payload_kg[f][:, None]
    assert np.all(load <= limits * (1 + 1e-5))
    np.testing.assert_allclose((load / limits).max(axis=1), 1.0, rtol=1e-4)
    # the screen decides with the same limits exactly as the solver
    for kg in (1.0, 3.0):
        ok, decided = payload.decide_payload_ok(points, normals, physics, kg, limits)
        np.testing.assert_array_equal(ok, mixed.payload_ok(kg))
        assert decided.any()
    lower, upper = payload.screen_bounds(points, normals, physics, limits)
    s = np.where(mixed.feasible, mixed.peak_force_per_kg, np.inf)
    assert np.all(lower <= s * (1 + 1e-6)) and np.all(upper >= s * (1 - 1e-6))


def test_equal_contact_limits_are_the_one_gripper_payload_bit_for_bit(rng):
    from tests.test_physics_payload import box_pairs

    points, normals = box_pairs(rng, 30)
    equal = np.full(4, PHYSICS_100.f_max_n)
    scalar, limited = (
        payload.solve_payload(points, normals, PHYSICS_100, limits) for limits in (None, equal)
    )
    for field in dataclasses.fields(scalar):
        np.testing.assert_array_equal(getattr(limited, field.name), getattr(scalar, field.name))
    for screen in (payload.screen_bounds, payload.screen_lower):
        np.testing.assert_array_equal(
            screen(points, normals, PHYSICS_100, equal), screen(points, normals, PHYSICS_100)
        )


def test_the_run_gives_contacts_their_limits_only_with_mixed_pairs():
    from flows.physics import run_physics_limits

    physics = {"f_max_n": 100.0}
    one = load_config("tiny", physics=physics)
    same = load_config("tiny", physics=physics, sampling={"gripper_b": "robotiq_2f85"})
    mixed = load_config("tiny", physics=physics, sampling={"gripper_b": "franka_hand"})
    for config in (one, same):
        assert run_physics_limits(config) == (one.physics, None)
    limited, limits = run_physics_limits(mixed)
    assert limited == mixed.physics and limits is not None
    assert limits.tolist() == [100.0, 100.0, 70.0, 70.0]


def _board_patches(board, contacts):
    vertices = lift.fine_vertices(board, PhysicsConfig().patch_margin_m)
    return [
        lift.grasp_patch(vertices, contacts[0, 2 * g], contacts[0, 2 * g + 1], 0.02)
        for g in range(2)
    ]


def test_a_mixed_lift_scene_gives_each_arm_its_own_gripper():
    """Arm 0 (grasp a) carries the 2F-85's pads, opening, mass and 100 N of jaw force; arm 1
    (grasp b) the Franka Hand's, its jaws capped at the hand's 70 N."""
    import mujoco

    from tests.test_physics_lift import board_squeeze

    a, b = load_gripper(), load_gripper("franka_hand")
    board, contacts, poses = board_squeeze()
    patches = _board_patches(board, contacts)
    config = dataclasses.replace(PHYSICS_100, grip_force_n=100.0)
    model = mujoco.MjModel.from_xml_string(
        lift.scene_xml(patches, np.eye(3) * 1e-3, poses[0], config, a, b)
    )
    for arm, gripper, force in ((0, a, 100.0), (1, b, 70.0)):
        assert model.body(f"base{arm}").mass[0] == pytest.approx(gripper.mass_kg)
        for side, row in zip("pn", gripper.pad_index, strict=True):
            lo, hi = gripper.box_min[row], gripper.box_max[row]
            np.testing.assert_allclose(model.geom(f"pad{arm}{side}").size, (hi - lo) / 2, atol=1e-9)
            np.testing.assert_allclose(model.geom(f"pad{arm}{side}").pos, (hi + lo) / 2, atol=1e-9)
            slide = model.joint(f"slide{arm}{side}")
            assert slide.range[1] == pytest.approx(gripper.max_width_m / 2)
            (motor,) = np.flatnonzero(model.actuator_trnid[:, 0] == slide.id)  # drives it
            np.testing.assert_allclose(model.actuator_forcerange[motor], [-force, force])
    assert not np.allclose(model.geom("pad0p").size, model.geom("pad1p").size)  # they differ
    # no second gripper (or the same one twice) is the one-gripper scene, character for character
    one = lift.scene_xml(patches, np.eye(3) * 1e-3, poses[0], config, a)
    assert lift.scene_xml(patches, np.eye(3) * 1e-3, poses[0], config, a, a) == one


def test_a_mixed_lift_drops_what_only_the_stronger_jaws_hold():
    """The board held by pads at 20 N (arm 0) and at a weak arm B's 7 N (its force limit): it
    slips out of arm B's grasp above 4 μ 7 N / g — a mass the same scene with arm A's gripper
    on both arms holds — and is held below it."""
    from tests.test_physics_lift import board_squeeze

    a = load_gripper()
    weak_b = dataclasses.replace(load_gripper("franka_hand"), force_limit_n=7.0)
    board, contacts, poses = board_squeeze()
    config = PhysicsConfig(grip_force_n=20.0)
    limit_b = 4 * config.mu * weak_b.force_limit_n / config.gravity  # [kg]

    def lifted(mass: float, gripper_b) -> bool:
        heavy = dataclasses.replace(config, payload_kg=mass)
        return bool(lift.simulate_pairs(board, contacts, poses, heavy, a, gripper_b).success[0])

    assert lifted(0.7 * limit_b, weak_b)
    assert not lifted(1.4 * limit_b, weak_b)
    assert lifted(1.4 * limit_b, None)


def _world_tcp(setup, arm: int, model, q: np.ndarray) -> np.ndarray:
    return setup.T_world_base[arm] @ model.tcp(q)


def test_mixed_reach_puts_each_gripper_on_its_own_arm():
    """UR5e pair, 2F-85 on the left arm (grasp a), Franka Hand on the right (grasp b): each
    arm's solutions place its own gripper's TCP on its grasp (not the other gripper's), only
    the 'ab' assignment is taken, and a crossed pair that one gripper reaches by the swap is
    out of reach."""
    from da2_tasks.config import ReachConfig
    from da2_tasks.reach import kernel
    from da2_tasks.reach.arms import load_setup
    from tests.test_reach import TABLE, top_down

    a, b = load_gripper(), load_gripper("franka_hand")
    setup = load_setup("ur5e_pair", a)
    model_b = setup.with_gripper(b).model
    assert abs(model_b.T_flange_tcp[2, 3] - setup.model.T_flange_tcp[2, 3]) > 0.02
    config = ReachConfig()

    def reach(poses, mixed: bool = True):
        return kernel.scene_reach(
            setup,
            np.eye(4),
            np.stack(poses),
            np.array([0]),
            np.array([1]),
            None,
            TABLE,
            config,
            model_b if mixed else None,
        )

    beside = [top_down(-0.1, 0.0, 0.25), top_down(0.1, 0.0, 0.25)]  # a left, b right
    result = reach(beside)
    assert result.grasp_ids.tolist() == [0] and result.right_grasp_ids.tolist() == [1]
    assert result.pairs.reachable[0] and result.pairs.assignment[0] == 0  # 'ab'
    for arm, solutions, own, other in (
        (0, result.left, setup.model, model_b),
        (1, result.right, model_b, setup.model),
    ):
        q = solutions.q[0][solutions.valid[0]]
        assert len(q)
        target = np.broadcast_to(beside[arm], (len(q), 4, 4))
        np.testing.assert_allclose(_world_tcp(setup, arm, own, q), target, atol=1e-9)
        assert not np.allclose(_world_tcp(setup, arm, other, q), target, atol=1e-3)
    reported = [result.pairs.q_left[0], result.pairs.q_right[0]]
    np.testing.assert_allclose(_world_tcp(setup, 0, setup.model, reported[0]), beside[0], atol=1e-9)
    np.testing.assert_allclose(_world_tcp(setup, 1, model_b, reported[1]), beside[1], atol=1e-9)
    # crossed: a right of the centre, b left; one gripper swaps the arms, mixed pairs cannot
    crossed = beside[::-1]
    swapped = reach(crossed, mixed=False).pairs
    assert swapped.reachable[0] and swapped.assignment[0] == 1  # 'ba'
    fixed = reach(crossed).pairs
    assert not fixed.reachable[0] and fixed.n_checks[0] > 0
    assert fixed.reason == ["arm_collision"]

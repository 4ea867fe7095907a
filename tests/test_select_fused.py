"""Selection on both cameras fused (learning/cloud.prepare_views), the free-space test inside
selection, and the closed-loop judge (learning/closed_loop.judge_scene) on a rendered scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from da2_tasks.config import RunConfig, SceneConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import closed_loop, freespace
from da2_tasks.learning.candidates import ScoreReference
from da2_tasks.learning.cloud import CameraView, CloudError, prepare_cloud, prepare_views
from da2_tasks.learning.select import find_candidates
from da2_tasks.scenes import render
from tests.helpers import crate_scene

SCENES = SceneConfig(intrinsics="realsense")
CONFIG = dataclasses.replace(RunConfig(), scenes=SCENES)
REFERENCE = ScoreReference(msv_max=0.08, threshold_medium=0.5, threshold_good=0.6)


def _select(**fields):
    return dataclasses.replace(CONFIG.select, **fields)


@pytest.fixture(scope="module")
def renderer():
    return render.get_renderer()


@pytest.fixture(scope="module")
def scene(renderer):
    """A crate on the table seen by the two antipodal cameras: (views, truth, mesh)."""
    views, truth, mesh, _ = crate_scene(renderer, SCENES, CONFIG.sampling.approach_distance_m)
    return views, truth, mesh


def _to_object(truth, cloud, points):
    pose = truth.pose_object_reference @ cloud.pose_camera_canonical
    return points @ pose[:3, :3].T + pose[:3, 3]


def test_fused_voxels_lie_on_the_mesh_and_normals_face_out(scene):
    views, truth, mesh = scene
    cloud = prepare_views(views, _select(unseen_space="ignore"), np.random.default_rng(0))
    assert cloud.counts["voxels_camera1"] > 0.2 * len(cloud.points)
    assert cloud.counts["voxels_camera2"] > 0.2 * len(cloud.points)
    rows = np.random.default_rng(1).choice(len(cloud.points), 2000, replace=False)
    points = _to_object(truth, cloud, cloud.points[rows])
    _, distance, face = trimesh.proximity.closest_point(mesh, points)
    assert np.quantile(distance, 0.99) < 0.006  # 5 mm noise clip, 3 mm voxels
    rotation = (truth.pose_object_reference @ cloud.pose_camera_canonical)[:3, :3]
    normals = cloud.normals[rows] @ rotation.T
    agree = np.einsum("ij,ij->i", normals, mesh.face_normals[face]) > np.cos(np.radians(30))
    for camera in (0, 1):  # each camera's voxels get the outward normal of the face it saw
        mine = cloud.view[rows] == camera
        assert agree[mine].mean() > 0.85


def test_first_camera_alone_is_the_single_cloud(scene):
    views, _, _ = scene
    config = _select(cameras="first", unseen_space="ignore")
    alone = prepare_cloud(views[0].points, config, np.random.default_rng(0))
    first = prepare_views(views, config, np.random.default_rng(0))
    np.testing.assert_array_equal(alone.points, first.points)
    np.testing.assert_array_equal(alone.pose_camera_canonical, first.pose_camera_canonical)
    rows = np.arange(0, len(alone.points), 97)
    np.testing.assert_array_equal(alone.normals[rows], first.normals[rows])


def test_accepted_grasps_keep_every_sample_out_of_the_true_mesh(scene):
    views, truth, mesh = scene
    gripper = load_gripper()
    for cameras in ("fused", "first"):  # unseen space rejected
        config = _select(cameras=cameras)
        found = find_candidates(views, gripper, config, REFERENCE.msv_max)
        if cameras == "first":  # one camera: the far side is unknown, the test drops poses
            assert found.counts["poses_known_free"] < found.counts["poses_cloud_free"]
        samples = freespace.box_samples(
            gripper, config.approach_distance_m, config.freespace_spacing_m
        )
        pose = truth.pose_object_reference @ found.cloud.pose_camera_canonical
        poses = np.einsum("ij,njk->nik", pose, found.grasps.poses)
        points = np.einsum("nij,sj->nsi", poses[:, :3, :3], samples) + poses[:, None, :3, 3]
        assert len(points) and not mesh.contains(points.reshape(-1, 3)).any()


def test_judged_picks_are_consistent(scene):
    views, truth, _ = scene
    gripper = load_gripper()
    methods = (
        "analytic",
        "random",
        "analytic_payload",
        "analytic_lift",
        "oracle",
        "oracle_payload",
        "oracle_lift",
    )
    judged = closed_loop.judge_scene(
        views, truth, gripper, CONFIG, REFERENCE, methods, sample_lifts=5, oracle_lift_tries=5
    )
    labels = judged.labels
    assert [p["method"] for p in judged.picks] == list(methods)
    for pick in judged.picks:
        assert set(pick) == set(closed_loop.PICK_COLUMNS)
        lifted = bool(pick["lifted"])
        assert pick["success"] == (pick["collision_free"] and pick["force_closure"] and lifted)
        assert (pick["failure"] is None) == pick["success"]
        if pick["lifted"] is not None:
            assert pick["collision_free"] and pick["force_closure"]
    oracle = judged.picks[methods.index("oracle")]
    if labels["true_pair"].any():
        assert oracle["collision_free"] and oracle["force_closure"]
        assert oracle["score"] == pytest.approx(np.nanmax(labels["score"][labels["true_pair"]]))
    summary = judged.candidates
    assert summary["n_candidates"] == len(labels["score"])
    assert summary["n_true"] == int(labels["true_pair"].sum())
    assert summary["n_sampled_lifted"] <= summary["n_sampled_lifts"] <= 5


def test_lift_check_reorders_only_by_a_held_lift_on_the_cloud(scene):
    from da2_tasks.learning.cloud_lift import lift_checked
    from da2_tasks.learning.select import rank

    views, _, _ = scene
    select = _select(cloud_lift_tries=6, cloud_lift_batch=3, cloud_lift_choice="first")
    found = find_candidates(views, load_gripper(), select, REFERENCE.msv_max)
    base, _, _ = rank(
        "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, select
    )
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, select)
    again, outcome_again, _ = lift_checked(found, base, CONFIG.physics, select)
    np.testing.assert_array_equal(order, again)  # deterministic
    np.testing.assert_array_equal(outcome, outcome_again)
    assert sorted(order) == list(range(len(base)))  # a permutation of the candidates
    tried = np.flatnonzero(np.isfinite(outcome))
    assert 0 < len(tried) <= select.cloud_lift_tries
    assert found.analytic["force_closure"][tried].all()  # only pairs that close on the cloud
    # the tried pairs are the first closing pairs of the base order, whole batches of them
    closing = base[found.analytic["force_closure"][base]]
    assert set(tried) == set(closing[: len(tried)])
    if (outcome == 1).any():  # the first that held leads; the others keep the base order
        held = closing[: len(tried)][outcome[closing[: len(tried)]] == 1]
        assert order[0] == held[0]
        np.testing.assert_array_equal(order[1:], base[base != held[0]])
        batches = list(closing).index(held[0]) // select.cloud_lift_batch + 1
        assert len(tried) == min(batches * select.cloud_lift_batch, len(closing))  # then stopped
    else:
        np.testing.assert_array_equal(order, base)


def test_least_sag_takes_the_held_try_whose_object_rose_most(scene):
    """'least_sag' lifts every try (not only until one holds) and leads with the held one of
    greatest rise, the rest in the base order; 'first' on the same tries leads with the first
    held, which least sag can only match or beat in rise."""
    from da2_tasks.learning.cloud_lift import cloud_lifts, first_closing, lift_checked
    from da2_tasks.learning.select import rank

    views, _, _ = scene
    select = _select(cloud_lift_tries=6, cloud_lift_batch=2)
    assert select.cloud_lift_choice == "least_sag"  # the default
    found = find_candidates(views, load_gripper(), select, REFERENCE.msv_max)
    base, _, _ = rank(
        "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, select
    )
    tries = first_closing(found, base, select)
    held, rise = cloud_lifts(found, tries, CONFIG.physics, select, select.cloud_lift_mass_factor)
    assert held.any(), "the test scene needs a try that holds"
    assert np.isfinite(rise[held]).all() and (rise[held] >= CONFIG.physics.success_rise_m).all()
    order, outcome, held_rise = lift_checked(found, base, CONFIG.physics, select)
    np.testing.assert_array_equal(outcome[tries], held)  # every try lifted, the same outcome
    np.testing.assert_array_equal(held_rise[tries], np.where(held, rise, np.nan))
    assert np.isfinite(held_rise).sum() == held.sum()  # a rise only where a try held
    assert np.isfinite(outcome).sum() == len(tries)
    best = tries[held][int(np.argmax(rise[held]))]
    assert order[0] == best
    np.testing.assert_array_equal(order[1:], base[base != best])
    first_held = dataclasses.replace(select, cloud_lift_choice="first")
    first, _, _ = lift_checked(found, base, CONFIG.physics, first_held)
    assert first[0] == tries[held][0]
    assert rise[list(tries).index(order[0])] >= rise[list(tries).index(first[0])]


def test_lift_check_second_pass_lifts_the_same_tries_lighter_before_the_fallback(scene):
    """A first pass no pair can hold (10 × the payload on two grippers' friction) leaves the
    second: the order is then exactly a single pass at the relaxed factor's, on the same tries;
    a relaxed factor ≥ the margin is no second pass; the fallback's pairs come only after."""
    from da2_tasks.learning.cloud_lift import lift_checked
    from da2_tasks.learning.select import rank

    views, _, _ = scene
    found = find_candidates(views, load_gripper(), _select(), REFERENCE.msv_max)
    base, _, _ = rank(
        "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, _select()
    )
    fallback, _, _ = rank("analytic", found, np.random.default_rng(0), None, CONFIG.physics)
    tries = dict(cloud_lift_tries=4, cloud_lift_batch=2, cloud_lift_fallback_factor=10.0)
    two = _select(cloud_lift_mass_factor=10.0, cloud_lift_relaxed_factor=1.0, **tries)
    one = _select(cloud_lift_mass_factor=1.0, cloud_lift_relaxed_factor=10.0, **tries)
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, two)
    single, single_outcome, _ = lift_checked(found, base, CONFIG.physics, one)
    np.testing.assert_array_equal(order, single)
    relaxed = np.isfinite(single_outcome)  # each pair's outcome is its last lift's
    np.testing.assert_array_equal(outcome[relaxed], single_outcome[relaxed])
    assert (outcome[~relaxed & np.isfinite(outcome)] == 0).all()  # slipped at 10 × only
    heavy_only = _select(cloud_lift_mass_factor=10.0, cloud_lift_relaxed_factor=10.0, **tries)
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, heavy_only)
    np.testing.assert_array_equal(order, base)  # nothing holds 10 ×: the base order unchanged
    assert (outcome[np.isfinite(outcome)] == 0).all() and np.isfinite(outcome).sum() == 4
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, two, fallback)
    tried = set(np.flatnonzero(np.isfinite(outcome)))
    first_tries = set(base[found.analytic["force_closure"][base]][:4])
    if (single_outcome == 1).any():  # the relaxed pass held: the fallback was never lifted
        assert tried == first_tries and order[0] in first_tries
    else:  # then the fallback's first closing pairs, at the margin (none can hold 10 ×)
        assert first_tries < tried and np.array_equal(order, base)


def test_the_fallbacks_firmest_held_try_comes_first(scene):
    """When no base try holds (10 × the payload, in both passes), the fallback's tries are
    lifted: with 'least_omega' all of them, the held one of least force-closure residual on the
    cloud first; with 'first' the first held, and lifting stops at its batch."""
    from da2_tasks.learning.cloud_lift import cloud_lifts, first_closing, lift_checked
    from da2_tasks.learning.select import rank

    views, _, _ = scene
    tries = dict(cloud_lift_tries=6, cloud_lift_batch=2, cloud_lift_mass_factor=10.0)
    firm = _select(cloud_lift_fallback_factor=1.0, cloud_lift_relaxed_factor=10.0, **tries)
    assert firm.cloud_lift_fallback_choice == "least_omega"  # the default
    found = find_candidates(views, load_gripper(), firm, REFERENCE.msv_max)
    base, _, _ = rank("analytic", found, np.random.default_rng(0), None, CONFIG.physics, firm)
    fallback, _, _ = rank(
        "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, firm
    )
    closing = first_closing(found, base, firm)
    more = first_closing(found, fallback, firm, closing)
    held, _ = cloud_lifts(found, more, CONFIG.physics, firm, 1.0)
    omega = found.analytic["omega"][more]
    firmest = more[held][int(np.argmin(omega[held]))]
    assert firmest != more[held][0], "the test scene needs a firmest held try after the first"
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, firm, fallback)
    assert (outcome[closing] == 0).all()  # no base try holds 10 ×
    np.testing.assert_array_equal(outcome[more], held)  # every fallback try lifted
    assert order[0] == firmest
    np.testing.assert_array_equal(order[1:], base[base != order[0]])
    first = dataclasses.replace(firm, cloud_lift_fallback_choice="first")
    order, outcome, _ = lift_checked(found, base, CONFIG.physics, first, fallback)
    assert order[0] == more[held][0]
    stop = (list(more).index(order[0]) // 2 + 1) * 2  # the batch it held in, then no more
    assert np.isfinite(outcome[more]).sum() == min(stop, len(more))


def test_analytic_payload_is_taken_about_payload_com(scene):
    """rank('analytic_payload') solves the payload about ``payload_com``'s centre: 'points_mean'
    about the canonical origin (the payload without a centre), 'hull_xy' about the cloud hull's
    centroid, which changes the payloads of an asymmetric cloud."""
    from da2_tasks.learning.cloud import analytic_pair_payload, centre_of_mass
    from da2_tasks.learning.select import rank
    from da2_tasks.physics.payload import gripper_limited

    views, _, _ = scene
    found = find_candidates(views, load_gripper(), _select(), REFERENCE.msv_max)
    physics = gripper_limited(CONFIG.physics, found.gripper.force_limit_n)
    points = np.asarray(found.cloud.points)
    pairs = (found.index_a, found.index_b, found.analytic["force_closure"], physics)
    payloads = {}
    for estimate, centre in (("points_mean", None), ("hull_xy", centre_of_mass(points, "hull_xy"))):
        select = _select(payload_com=estimate)
        _, payloads[estimate], _ = rank(
            "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, select
        )
        expected = analytic_pair_payload(
            points,
            found.cloud.normals,
            found.grasps.poses,
            *pairs,
            select.payload_candidates,
            found.max_width_m,
            select.contact_radius_m,
            centre,
        )
        np.testing.assert_array_equal(payloads[estimate], expected)
    assert np.linalg.norm(centre_of_mass(points, "hull_xy")[:2]) > 1e-3  # the centres differ
    assert not np.array_equal(payloads["points_mean"], payloads["hull_xy"], equal_nan=True)


def test_bad_inputs_give_one_line(scene):
    views, truth, _ = scene
    rng = np.random.default_rng(0)
    with pytest.raises(CloudError, match="at least one camera"):
        prepare_views([], _select(), rng)
    with pytest.raises(CloudError, match="needs its intrinsics"):
        prepare_views([views[0], CameraView(views[1].points)], _select(), rng)
    bad_pose = CameraView(views[1].points, np.full((4, 4), np.nan), views[1].intrinsics)
    with pytest.raises(CloudError, match="camera 2: its pose"):
        prepare_views([views[0], bad_pose], _select(), rng)
    with pytest.raises(CloudError, match="second camera is missing"):
        closed_loop.camera_views(None, None, "x", np.eye(4), [np.eye(4), None], None, SCENES, [])
    # a cloud with no table (a ball): every method's row says so, no exception
    direction = rng.normal(size=(5000, 3))
    ball = direction / np.linalg.norm(direction, axis=1, keepdims=True) * 0.3 + [0, 0, 2]
    judged = closed_loop.judge_scene(
        [CameraView(ball, np.eye(4), views[0].intrinsics)],
        truth,
        load_gripper(),
        CONFIG,
        REFERENCE,
        ("analytic", "oracle"),
    )
    for pick in judged.picks:
        assert pick["status"] == pick["failure"] == "bad_cloud"
        assert "\n" not in pick["reason"] and not pick["success"]


def test_seeds_cover_every_occupied_cell(rng):
    from da2_tasks.learning.cloud import cell_keys, draw_seeds

    plate = np.c_[rng.uniform(0, 0.5, (40000, 2)), np.zeros(40000)]  # a seat seen from above
    leg = np.c_[np.full((400, 2), 0.25), rng.uniform(-0.6, -0.05, 400)]  # a thin leg below it
    points = np.concatenate([plate, leg])
    seeds = draw_seeds(points, 3000, 0.02, rng)
    assert len(np.unique(seeds)) == len(seeds) == 3000
    keys, _, _ = cell_keys(points, 0.02)
    assert set(keys[seeds]) == set(keys)  # 625 + 28 cells < 3000 seeds: each cell has one
    assert (seeds >= 40000).sum() >= 28  # the leg gets its cells' share, not 1 % of the seeds
    uniform = draw_seeds(points, 3000, 0.0, rng)
    assert len(np.unique(uniform)) == 3000
    few = draw_seeds(points, 100, 0.02, rng)  # fewer seeds than cells: one per cell at most
    assert len(np.unique(keys[few])) == 100


def test_components_within_the_gap_are_the_object(rng):
    from da2_tasks.learning.cloud import largest_component

    seat = rng.uniform(0.0, 0.3, size=(3000, 3))
    leg = rng.uniform(0.0, 0.03, size=(300, 3)) + np.array([0.1, 0.1, -0.18])  # 15 cm below
    clutter = rng.uniform(0.0, 0.05, size=(200, 3)) + np.array([0.7, 0.0, 0.0])  # 40 cm away
    points = np.concatenate([seat, leg, clutter])
    mask = largest_component(points, 0.03, gap_m=0.25)
    assert mask[:3300].all() and not mask[3300:].any()
    assert not largest_component(points, 0.03)[3000:].any()  # gap 0: the seat alone


def test_hull_centre_of_mass_is_the_solid_centre_not_the_side_seen_best():
    """'hull_xy' puts the lift's centre of mass at the convex hull's centroid across the table,
    wherever the points crowd; it moves with the cloud; a flat cloud keeps the origin."""
    from da2_tasks.learning.cloud import centre_of_mass

    rng = np.random.default_rng(3)
    box = trimesh.creation.box([0.6, 0.4, 0.8])
    surface = box.sample(4000, seed=3)
    near = surface[surface[:, 0] > 0.25]  # the face a camera sees best, sampled 5 × densely
    crowded = np.concatenate([surface, *[near] * 5])
    solid = -crowded.mean(axis=0)  # the box's centre once the points' mean is the origin
    points = crowded + solid  # the canonical frame: origin at the points' mean
    assert np.linalg.norm(solid[:2]) > 0.05  # the mean is drawn well off the centre
    np.testing.assert_array_equal(centre_of_mass(points, "points_mean"), np.zeros(3))
    centre = centre_of_mass(points, "hull_xy")
    np.testing.assert_allclose(centre[:2], solid[:2], atol=2e-3)
    assert centre[2] == pytest.approx(points[:, 2].mean(), abs=1e-12)
    shift = rng.normal(size=3)
    np.testing.assert_allclose(centre_of_mass(points + shift, "hull_xy"), centre + shift, atol=1e-9)
    flat = points * np.array([1.0, 1.0, 0.0])
    np.testing.assert_array_equal(centre_of_mass(flat, "hull_xy"), np.zeros(3))


def test_cloud_lift_com_moves_the_lift_frame_and_nothing_else(scene):
    """Lifting with the centre of mass at 'hull_xy' is lifting, about the origin, the same cloud
    and grippers moved so that the hull's centre is the origin: the estimate enters the
    points, contacts and poses alike."""
    from da2_tasks.learning.cloud import centre_of_mass
    from da2_tasks.learning.cloud_lift import cloud_lifts, first_closing
    from da2_tasks.learning.select import rank

    views, _, _ = scene
    select = _select(cloud_lift_tries=4)
    found = find_candidates(views, load_gripper(), select, REFERENCE.msv_max)
    base, _, _ = rank(
        "analytic_payload", found, np.random.default_rng(0), None, CONFIG.physics, select
    )
    tries = first_closing(found, base, select)
    centre = centre_of_mass(found.cloud.points, "hull_xy")
    assert np.linalg.norm(centre) > 1e-3  # the two estimates differ on this cloud
    poses = found.grasps.poses.copy()
    poses[:, :3, 3] -= centre
    moved = dataclasses.replace(
        found,
        cloud=dataclasses.replace(found.cloud, points=found.cloud.points - centre),
        grasps=dataclasses.replace(found.grasps, poses=poses),
    )
    hull = dataclasses.replace(select, cloud_lift_com="hull_xy")
    origin = dataclasses.replace(select, cloud_lift_com="points_mean")  # about the frame's origin
    held, rise = cloud_lifts(found, tries, CONFIG.physics, hull, 1.0)
    held_moved, rise_moved = cloud_lifts(moved, tries, CONFIG.physics, origin, 1.0)
    np.testing.assert_array_equal(held, held_moved)
    np.testing.assert_allclose(rise, rise_moved, atol=1e-6)


def test_choose_takes_the_held_try_by_the_choice_ties_to_the_earlier():
    """The check's pick among one pass's tries (``cloud_lift.choose``, also the records'
    replay): never a try that did not hold, whatever its rise or ω; NaN ω sorts last; equal
    values go to the earlier try; nothing held is None for every choice."""
    from da2_tasks.learning.cloud_lift import choose

    held = np.array([False, True, True, False, True])
    rise = np.array([0.30, 0.19, 0.20, 0.25, 0.20])  # the unheld tries rose most
    omega = np.array([0.00, np.nan, 0.40, 0.01, 0.40])  # and closed firmest
    assert choose("least_sag", held, rise, omega) == 2  # 0.20 twice: the earlier
    assert choose("least_omega", held, rise, omega) == 2  # NaN after 0.40; 0.40 twice
    assert choose("first", held, rise, omega) == 1
    assert choose("least_omega", held, rise, np.full(5, np.nan)) == 1  # no ω known: the first
    assert choose("least_sag", held, np.where(held, np.nan, rise), omega) == 1
    for choice in ("least_sag", "least_omega", "first"):
        assert choose(choice, np.zeros(5, bool), rise, omega) is None
        assert choose(choice, np.zeros(0, bool), rise[:0], omega[:0]) is None

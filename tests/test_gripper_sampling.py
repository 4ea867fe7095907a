"""The library's other grippers (Robotiq 2F-140, Franka Hand) through sampling and pairing: the
invariants of today's 2F-85 grasps hold, checked independently of the sampler (trimesh
proximity for the surface and the boxes, FCL for gripper–gripper, a naive 6×12 grasp matrix for
the measures)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from da2_tasks.config import PairConfig, SamplingConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import GraspSet, label_pairs
from da2_tasks.grasps.sampling import sample_grasps
from tests.test_measures import check_pair_set
from tests.test_sampling import _box_sample_points

CONFIG = SamplingConfig(target_grasps=60)
PAIRS = PairConfig(max_pairs=60, per_tercile=20)
GRIPPERS = ("robotiq_2f140", "franka_hand")
OBJECTS = ("stool4", "crate")


@pytest.fixture(scope="module")
def objects() -> dict[str, trimesh.Trimesh]:
    from da2_tasks.objects.procedural import builtin_objects

    found = {}
    for obj in builtin_objects(1):
        if obj.category in OBJECTS and obj.category not in found:
            mesh = obj.mesh.copy()
            mesh.apply_translation(-mesh.center_mass)
            found[obj.category] = mesh
    return found


@pytest.fixture(scope="module")
def sampled(objects):
    """(gripper, object) → grasps, sampled once for the module."""
    return {
        (name, category): sample_grasps(
            mesh, CONFIG, load_gripper(name), np.random.default_rng(7), mesh_key=category
        )
        for name in GRIPPERS
        for category, mesh in objects.items()
    }


@pytest.mark.parametrize("category", OBJECTS)
@pytest.mark.parametrize("name", GRIPPERS)
def test_grasps_of_each_gripper_keep_the_invariants(objects, sampled, name, category):
    gripper, mesh, grasps = load_gripper(name), objects[category], sampled[(name, category)]
    assert len(grasps) >= CONFIG.target_grasps // 2, grasps.stats
    check_grasp_invariants(mesh, grasps, gripper, CONFIG.approach_distance_m)


def check_grasp_invariants(mesh, grasps, gripper, approach_distance_m: float) -> None:
    """Contacts on the surface within the opening, no box of ``gripper`` (at the pose and
    swept back by ``approach_distance_m``) inside ``mesh``, and that check not vacuous.

    grasps : anything with poses, contact1, contact2, width_m (a sampler's or a table's)"""
    # contacts on the surface, at most the gripper's opening apart
    for contact in (grasps.contact1, grasps.contact2):
        _closest, distance, _faces = trimesh.proximity.closest_point(mesh, contact)
        assert distance.max() < 1e-6
    assert (grasps.width_m <= gripper.max_width_m + 1e-12).all()
    # no box of this gripper, at the pose or swept along the approach, inside the mesh
    points = _box_sample_points(grasps.poses, approach_distance_m, gripper=gripper)
    signed = trimesh.proximity.signed_distance(mesh, points.reshape(-1, 3)).reshape(len(grasps), -1)
    assert (signed < 1e-6).all(), f"{(signed.max(axis=1) > 1e-6).sum()} grasps penetrate"
    # ... and the check is not vacuous: the same grasps slid along +x until the −x pad's inner
    # face lies 5 mm past contact 2, inside the material between the contacts, do collide
    slid = grasps.poses.copy()
    shift = gripper.max_width_m / 2 - grasps.width_m / 2 + 0.005
    slid[:, :3, 3] += shift[:, None] * slid[:, :3, 0]
    points = _box_sample_points(slid, 0.0, gripper=gripper)
    signed = trimesh.proximity.signed_distance(mesh, points.reshape(-1, 3)).reshape(len(grasps), -1)
    assert (signed.max(axis=1) > 1e-6).mean() > 0.5


def test_only_the_2f140_opens_wide_enough_for_a_10_cm_slab():
    """The grippers really differ: across a 10 cm slab only the 2F-140 (140 mm) closes; the
    Franka Hand (80 mm) and the 2F-85 (85 mm) find no antipodal pair within their opening."""
    slab = trimesh.creation.box([0.6, 0.4, 0.1])
    config = SamplingConfig(target_grasps=20)
    for name in ("robotiq_2f140", "franka_hand", "robotiq_2f85"):
        grasps = sample_grasps(slab, config, load_gripper(name), np.random.default_rng(1), "slab")
        if name == "robotiq_2f140":
            assert len(grasps) == config.target_grasps, grasps.stats
            assert (grasps.width_m >= 0.1 - 1e-9).all()
            assert (np.abs(grasps.poses[:, 2, 0]) > 0.9).all()  # closing across the thickness
        else:
            assert len(grasps) == 0 and "no antipodal" in grasps.stats["reason"]


@pytest.mark.parametrize("name", GRIPPERS)
def test_pairs_of_each_gripper_keep_the_invariants(sampled, name):
    """Force closure, terciles, measures equal to a naive recompute, and no gripper–gripper
    overlap (FCL, swept boxes of this gripper) in the kept pairs."""
    gripper = load_gripper(name)
    grasps = sampled[(name, "stool4")]
    grasp_set = GraspSet(
        grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
    )
    pairs = label_pairs(
        grasp_set, PAIRS, gripper, CONFIG.approach_distance_m, np.random.default_rng(3)
    )
    assert len(pairs) > 0, pairs.stats
    check_pair_set(pairs, grasp_set, PAIRS, gripper)

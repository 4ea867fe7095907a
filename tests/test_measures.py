"""Invariants of the dexterity measures, the box-overlap test and the pair labelling (docs/spec.md
§5)."""

from __future__ import annotations

import dataclasses
import itertools

import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from da2_tasks.config import PairConfig, SamplingConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import grippers_collide, obb_overlap
from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.grasps.pairing import GraspSet, label_pairs, stable_argsort
from da2_tasks.grasps.sampling import sample_grasps

APPROACH_M = SamplingConfig().approach_distance_m
SMALL_PAIRS = PairConfig(max_pairs=300, per_tercile=100)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20220415)


# ---------------------------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------------------------


def skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def naive_measures(contacts: np.ndarray, normals: np.ndarray) -> dict[str, np.ndarray]:
    """Per pair: the explicit 6×12 G, ω = ‖G c‖, SVD for σ_min and the major axis U[:, 0]."""
    out = {"omega": [], "lambda_min": [], "cos_theta_g": [], "gap": []}
    for points, normal in zip(contacts, normals, strict=True):
        grasp_matrix = np.hstack([np.vstack([np.eye(3), skew(p)]) for p in points])  # (6, 12)
        cone_axes = -normal.reshape(12)
        out["omega"].append(np.linalg.norm(grasp_matrix @ cone_axes))
        u, sigma, _ = np.linalg.svd(grasp_matrix)
        out["lambda_min"].append(sigma[-1] ** 2)
        major_force = u[:3, 0]
        out["cos_theta_g"].append(abs(major_force[2]) / np.linalg.norm(major_force))
        out["gap"].append((sigma[0] ** 2 - sigma[1] ** 2) / sigma[0] ** 2)
    return {key: np.array(value) for key, value in out.items()}


def random_pairs(rng: np.random.Generator, n: int, spread_m: float = 0.5):
    """n random pairs: grasp contacts ≤ 8.5 cm apart anywhere within spread_m, random normals."""
    first = rng.uniform(-spread_m, spread_m, (n, 2, 3))
    closing = rng.normal(size=(n, 2, 3))
    closing /= np.linalg.norm(closing, axis=-1, keepdims=True)
    width = rng.uniform(0.005, 0.085, (n, 2, 1))
    contacts = np.stack(
        [
            first[:, 0],
            first[:, 0] + width[:, 0] * closing[:, 0],
            first[:, 1],
            first[:, 1] + width[:, 1] * closing[:, 1],
        ],
        axis=1,
    )
    normals = rng.normal(size=(n, 4, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return contacts, normals  # (n, 4, 3) each


def fcl_box(centre: np.ndarray, rotation: np.ndarray, half: np.ndarray) -> fcl.CollisionObject:
    return fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(rotation, centre))


def fcl_collide(first: fcl.CollisionObject, second: fcl.CollisionObject) -> bool:
    return fcl.collide(first, second, fcl.CollisionRequest(), fcl.CollisionResult()) > 0


def fcl_grippers_collide(gripper, pose_a: np.ndarray, pose_b: np.ndarray, gripper_b=None) -> bool:
    """FCL's answer: does ``gripper`` at pose_a (swept boxes) touch ``gripper_b`` (default: the
    same gripper) at pose_b?"""
    boxes = []
    for each, pose in ((gripper, pose_a), (gripper_b or gripper, pose_b)):
        centres, half = each.boxes(APPROACH_M)
        world = centres @ pose[:3, :3].T + pose[:3, 3]
        boxes.append([fcl_box(c, pose[:3, :3], h) for c, h in zip(world, half, strict=True)])
    return any(fcl_collide(a, b) for a in boxes[0] for b in boxes[1])


def ring_grasps(rng: np.random.Generator, n: int, cone_tan: float = 0.4) -> GraspSet:
    """n collision-free grasps on a hoop (torus 0.66 m across, tube Ø 6 cm), by the real sampler."""
    hoop = trimesh.creation.torus(
        major_radius=0.3, minor_radius=0.03, major_sections=64, minor_sections=24
    )
    config = SamplingConfig(target_grasps=n, cone_tan=cone_tan)
    grasps = sample_grasps(hoop, config, load_gripper(), rng, mesh_key="hoop")
    assert len(grasps) == n, grasps.stats
    return GraspSet(grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2)


def test_symmetric_box_pair_has_zero_omega_and_width_msv():
    # Box 0.6 × 0.4 × 0.3 m at the origin; each arm pinches the top and bottom faces (z = ±h)
    # with antipodal normals, the two grasps mirrored through the origin.
    x0, y0, h = 0.25, 0.1, 0.15
    contacts = np.array([[[x0, y0, h], [x0, y0, -h], [-x0, -y0, h], [-x0, -y0, -h]]])
    normals = np.array([[[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]]])
    result = measures.pair_measures(contacts, normals)
    assert result["omega"][0] == pytest.approx(0.0, abs=1e-15)
    # Closed form: Q = 4·diag-block with eigenvalues 4h², 4(x0²+y0²), 4r² ⇒ σ_m = 2h = grasp width.
    assert result["lambda_min"][0] == pytest.approx(4 * h**2, rel=1e-12)
    assert result["msv"][0] == pytest.approx(2 * h, rel=1e-12)
    # The force block 4·I dominates ⇒ E is 3-D, contains ĝ₆ ⇒ the major axis is gravity itself.
    assert result["cos_theta_g"][0] == pytest.approx(1.0, abs=1e-12)
    # The spec's bound λ_min ≤ (w_a² + w_b²)/2 is tight here.
    assert result["lambda_min"][0] == pytest.approx(((2 * h) ** 2 + (2 * h) ** 2) / 2, rel=1e-12)


def test_lambda_min_bound_holds_for_random_pairs(rng):
    contacts, normals = random_pairs(rng, 2000, spread_m=1.0)
    width_sq = np.sum((contacts[:, [0, 2]] - contacts[:, [1, 3]]) ** 2, axis=-1)  # (n, 2)
    lam = measures.pair_measures(contacts, normals)["lambda_min"]
    assert np.all(lam <= width_sq.mean(axis=1) * (1 + 1e-9) + 1e-15)


@pytest.mark.parametrize(
    "order",
    [(2, 3, 0, 1), (1, 0, 3, 2), (3, 2, 1, 0), (0, 1, 3, 2)],
    ids=["swap-arms", "swap-contacts", "both", "one-arm-reversed"],
)
def test_measures_invariant_under_arm_swap_and_contact_order(rng, order):
    contacts, normals = random_pairs(rng, 500)
    reference = measures.pair_measures(contacts, normals)
    permuted = measures.pair_measures(contacts[:, order], normals[:, order])
    for key in ("omega", "lambda_min", "msv", "cos_theta_g"):
        np.testing.assert_allclose(
            permuted[key], reference[key], rtol=1e-9, atol=1e-12, err_msg=key
        )


def test_fast_measures_match_naive_svd(rng):
    contacts, normals = random_pairs(rng, 400, spread_m=0.6)
    contacts[200:] += rng.uniform(-1.0, 1.0, (200, 1, 3))  # pairs far from the origin too
    naive = naive_measures(contacts, normals)
    fast = measures.pair_measures(contacts, normals)
    np.testing.assert_allclose(fast["omega"], naive["omega"], rtol=1e-12)
    np.testing.assert_allclose(fast["lambda_min"], naive["lambda_min"], rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(fast["msv"], np.sqrt(naive["lambda_min"]), rtol=1e-8, atol=1e-10)
    unique = naive["gap"] > 1e-6  # a 1-D major eigenspace: U[:, 0] is the major axis
    assert unique.mean() > 0.99
    np.testing.assert_allclose(fast["cos_theta_g"][unique], naive["cos_theta_g"][unique], atol=1e-7)
    # The additive per-grasp path used by label_pairs and the eigvalsh-only λ_min agree too.
    gram = measures.grasp_gram(contacts[:, 0], contacts[:, 1]) + measures.grasp_gram(
        contacts[:, 2], contacts[:, 3]
    )
    np.testing.assert_allclose(
        measures.lambda_min(gram), naive["lambda_min"], rtol=1e-8, atol=1e-14
    )


def test_threaded_eigen_kernels_equal_single_thread(rng):
    contacts, _normals = random_pairs(rng, 40_000)  # more than two threaded chunks
    gram = measures.grasp_gram(contacts[:, 0], contacts[:, 1]) + measures.grasp_gram(
        contacts[:, 2], contacts[:, 3]
    )
    one = measures.eigen_measures(gram, threads=1)
    two = measures.eigen_measures(gram, threads=2)
    np.testing.assert_array_equal(one[0], two[0])
    np.testing.assert_array_equal(one[1], two[1])
    np.testing.assert_array_equal(
        measures.lambda_min(gram, threads=1), measures.lambda_min(gram, threads=3)
    )
    np.testing.assert_allclose(
        measures.lambda_min(gram), one[0], rtol=0, atol=1e-13
    )  # both λ_min kernels
    # Gathering per-grasp matrices chunk by chunk gives the same numbers as the summed stack.
    grasp_grams = np.concatenate(
        [
            measures.grasp_gram(contacts[:, 0], contacts[:, 1]),
            measures.grasp_gram(contacts[:, 2], contacts[:, 3]),
        ]
    )
    index_a, index_b = np.arange(len(contacts)), np.arange(len(contacts)) + len(contacts)
    np.testing.assert_array_equal(
        measures.pair_lambda_min(grasp_grams, index_a, index_b), measures.lambda_min(gram)
    )
    pair_lam, pair_cos = measures.pair_eigen_measures(grasp_grams, index_a, index_b)
    np.testing.assert_array_equal(pair_lam, one[0])
    np.testing.assert_array_equal(pair_cos, one[1])


def test_generic_major_eigenvector_path_matches_eigh(rng, ring):
    """The 3×3 null-vector shortcut for a 1-D major eigenspace equals the eigh-and-project path."""
    contacts, _normals = random_pairs(rng, 20_000, spread_m=1.0)
    # Nearly symmetric pairs (centroid ≈ origin): λ_max ≈ 4, multi-dimensional or tight E.
    x0 = rng.uniform(-0.4, 0.4, (6000, 3)) * [1, 1, 0]
    h = rng.uniform(0.005, 0.04, (6000, 1)) * [0, 0, 1]
    mirrored = np.stack([x0 + h, x0 - h, -x0 + h, -x0 - h], axis=1)
    mirrored += rng.normal(size=mirrored.shape) * 10.0 ** rng.uniform(-9, -1, (6000, 1, 1))
    index_a, index_b = np.triu_indices(len(ring), k=1)
    ring_grams = measures.grasp_gram(ring.contact1, ring.contact2)
    unstructured = rng.normal(size=(3000, 6, 12))
    for gram in (
        measures.grasp_gram(contacts[:, 0], contacts[:, 1])
        + measures.grasp_gram(contacts[:, 2], contacts[:, 3]),
        measures.grasp_gram(mirrored[:, 0], mirrored[:, 1])
        + measures.grasp_gram(mirrored[:, 2], mirrored[:, 3]),
        ring_grams[index_a] + ring_grams[index_b],  # realistic pairs (hoop)
        unstructured @ np.swapaxes(unstructured, 1, 2),  # symmetric, but not of the pair form
    ):
        eigenvalues = np.linalg.eigvalsh(gram)
        one_dimensional = eigenvalues[:, -2] < eigenvalues[:, -1] * (1 - 1e-6)
        assert one_dimensional.mean() > 0.0  # the shortcut is exercised
        fast_lam, fast_cos = measures._eigen_chunk(gram, 1e-6)
        ref_lam, ref_cos = measures._eigen_chunk_eigh(gram, 1e-6)
        np.testing.assert_allclose(fast_lam, ref_lam, rtol=0, atol=1e-13)
        np.testing.assert_allclose(fast_cos, ref_cos, rtol=0, atol=1e-8)


def test_cos_theta_g_in_unit_interval(rng):
    contacts, normals = random_pairs(rng, 3000, spread_m=1.5)
    cos = measures.pair_measures(contacts, normals)["cos_theta_g"]
    assert np.all((cos >= 0.0) & (cos <= 1.0))
    assert cos.min() < 0.2 and cos.max() > 0.8  # not a constant


def test_cos_theta_g_vertical_and_horizontal_major_axis():
    up = np.array([0, 0, 1.0])
    # Two arms pinching a horizontal plate top/bottom: Σp ∥ x couples (f_z, τ_y), which gives the
    # largest eigenvalue (unique): its force part is vertical.
    vertical = np.array([[[0.3, 0, 0.1], [0.3, 0, -0.1], [-0.1, 0, 0.2], [-0.1, 0, -0.2]]])
    normals = np.array([[up, -up, up, -up]])
    gram = measures.grasp_gram(vertical[:, 0], vertical[:, 1]) + measures.grasp_gram(
        vertical[:, 2], vertical[:, 3]
    )
    eigenvalues, eigenvectors = np.linalg.eigh(gram[0])
    assert (eigenvalues[-1] - eigenvalues[-2]) > 1e-4 * eigenvalues[-1]  # 1-D major eigenspace
    assert abs(eigenvectors[2, -1]) > 0.99 and np.allclose(eigenvectors[:2, -1], 0.0)
    assert measures.pair_measures(vertical, normals)["cos_theta_g"][0] == pytest.approx(
        1.0, abs=1e-12
    )
    # Four contacts at one height, Σp ∥ z: the two largest eigenvalues are equal (a 2-D E ⟂ ĝ₆,
    # the projection vanishes) and every vector of E has a horizontal force part.
    horizontal = np.array([[[0.1, 0, 0.2], [-0.1, 0, 0.2], [0, 0.1, 0.2], [0, -0.1, 0.2]]])
    side = np.array([[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]]])
    assert measures.pair_measures(horizontal, side)["cos_theta_g"][0] == pytest.approx(
        0.0, abs=1e-9
    )


def test_cos_theta_g_major_eigenspace_tolerance():
    # A nearly symmetric box pair (one contact moved by 10 nm): the three force eigenvalues split
    # by far less than eigen_tol·λ_max, so E is still the whole force block and contains ĝ₆.
    x0, y0, h = 0.25, 0.1, 0.15
    contacts = np.array([[[x0, y0, h], [x0, y0, -h], [-x0, -y0, h], [-x0, -y0, -h]]])
    contacts[0, 0] += [1e-8, -2e-8, 0.0]
    normals = np.array([[[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]]])
    assert measures.pair_measures(contacts, normals)["cos_theta_g"][0] == pytest.approx(
        1.0, abs=1e-9
    )
    # The same on matrices: force eigenvalues 4 + (2, 0, 1)·δ. Inside the tolerance E holds ĝ₆
    # (cos = 1); outside it E is the f_x axis alone (cos = 0).
    for delta, expected in [(1e-8, 1.0), (1e-3, 0.0)]:
        gram = np.diag([4 + 2 * delta, 4.0, 4 + delta, 0.5, 0.2, 0.1])[None]
        assert measures.cos_theta_g(gram, eigen_tol=1e-6)[0] == pytest.approx(expected, abs=1e-9)
    # A looser tolerance merges them again.
    gram = np.diag([4 + 2e-3, 4.0, 4 + 1e-3, 0.5, 0.2, 0.1])[None]
    assert measures.cos_theta_g(gram, eigen_tol=1e-2)[0] == pytest.approx(1.0, abs=1e-12)


def test_cos_theta_g_when_g6_is_orthogonal_to_the_major_eigenspace():
    # E = span(f_x, f_y) ⟂ ĝ₆: the projection vanishes, any unit vector of E has no vertical force.
    # (The smallest eigenvector here is f_z: picking it would give 1.)
    gram = np.diag([5.0, 5.0, 0.01, 1.0, 1.0, 1.0])[None]
    assert measures.cos_theta_g(gram)[0] == 0.0
    # Arms 2.6 m apart on a long beam, mirrored: the torque block exceeds 4, the major axis is a
    # pure torque (v_f = 0) ⇒ cos θ_G = 0 by definition.
    x0, y0, h = 1.2, 0.5, 0.02
    contacts = np.array([[[x0, y0, h], [x0, y0, -h], [-x0, -y0, h], [-x0, -y0, -h]]])
    normals = np.array([[[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]]])
    gram = measures.grasp_gram(contacts[:, 0], contacts[:, 1]) + measures.grasp_gram(
        contacts[:, 2], contacts[:, 3]
    )
    eigenvalues, eigenvectors = np.linalg.eigh(gram[0])
    assert eigenvalues[-1] > 4.5 and np.allclose(eigenvectors[:3, -1], 0.0)
    assert measures.pair_measures(contacts, normals)["cos_theta_g"][0] == 0.0


def test_rotation_and_translation_behaviour(rng):
    contacts, normals = random_pairs(rng, 300)
    reference = measures.pair_measures(contacts, normals)
    # Any rotation of the object frame: ω (norms of forces and torques) and λ_min are invariant.
    rotation = Rotation.random(random_state=1).as_matrix()
    rotated = measures.pair_measures(contacts @ rotation.T, normals @ rotation.T)
    np.testing.assert_allclose(rotated["omega"], reference["omega"], rtol=1e-10)
    np.testing.assert_allclose(
        rotated["lambda_min"], reference["lambda_min"], rtol=1e-7, atol=1e-13
    )
    # cos θ_G measures against gravity: invariant only under rotations about z.
    yaw = Rotation.from_euler("z", 1.234).as_matrix()
    yawed = measures.pair_measures(contacts @ yaw.T, normals @ yaw.T)
    np.testing.assert_allclose(yawed["cos_theta_g"], reference["cos_theta_g"], atol=1e-7)
    # Moving the origin by t changes τ by t × f: ω² = ‖f‖² + ‖τ + t × f‖² (not invariant).
    shift = np.array([0.2, -0.1, 0.3])
    shifted = measures.pair_measures(contacts + shift, normals)
    force = -normals.sum(axis=1)
    torque = np.cross(contacts, -normals).sum(axis=1)
    expected = np.sqrt(np.sum(force**2, 1) + np.sum((torque + np.cross(shift, force)) ** 2, 1))
    np.testing.assert_allclose(shifted["omega"], expected, rtol=1e-10)
    assert not np.allclose(shifted["omega"], reference["omega"])
    # ... and is invariant exactly when the forces cancel (mirrored antipodal contacts).
    paired = normals.copy()
    paired[:, 1], paired[:, 3] = -paired[:, 0], -paired[:, 2]
    np.testing.assert_allclose(
        measures.pair_measures(contacts + shift, paired)["omega"],
        measures.pair_measures(contacts, paired)["omega"],
        rtol=1e-9,
        atol=1e-12,
    )


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------


def test_obb_overlap_matches_fcl(rng):
    n = 4000
    centres_a = rng.uniform(-0.2, 0.2, (n, 3))
    centres_b = rng.uniform(-0.2, 0.2, (n, 3))
    half_a = rng.uniform(0.01, 0.2, (n, 3))
    half_b = rng.uniform(0.01, 0.2, (n, 3))
    rot_a = Rotation.random(n, random_state=2).as_matrix()
    rot_b = Rotation.random(n, random_state=3).as_matrix()
    # A quarter with (nearly) parallel axes, the case the epsilon guards.
    tilt = Rotation.from_rotvec(rng.normal(scale=1e-9, size=(n // 4, 3))).as_matrix()
    rot_b[: n // 4] = rot_a[: n // 4] @ tilt
    ours = obb_overlap(centres_a, rot_a, half_a, centres_b, rot_b, half_b)
    theirs = np.array(
        [
            fcl_collide(
                fcl_box(centres_a[k], rot_a[k], half_a[k]),
                fcl_box(centres_b[k], rot_b[k], half_b[k]),
            )
            for k in range(n)
        ]
    )
    assert 0.2 < theirs.mean() < 0.8  # both outcomes well represented
    assert np.mean(ours == theirs) >= 0.999
    # Disagreements may only be touching cases: shrinking or growing the boxes by 1 µm settles them.
    for k in np.flatnonzero(ours != theirs):
        grown = obb_overlap(
            centres_a[k], rot_a[k], half_a[k] + 1e-6, centres_b[k], rot_b[k], half_b[k] + 1e-6
        )
        shrunk = obb_overlap(
            centres_a[k], rot_a[k], half_a[k] - 1e-6, centres_b[k], rot_b[k], half_b[k] - 1e-6
        )
        assert grown and not shrunk


def test_obb_overlap_parallel_boxes_overlapping_face_to_face(rng):
    # Axes parallel up to rounding (the edge×edge axes are ~0): boxes overlapping by 0.1 mm along
    # one face normal must not be declared separated by rounding noise — the epsilon's job.
    n = 3000
    rot_a = Rotation.random(n, random_state=7).as_matrix()
    rot_b = rot_a @ Rotation.from_rotvec(rng.normal(scale=1e-16, size=(n, 3))).as_matrix()
    half_a = rng.uniform(0.001, 0.2, (n, 3))
    half_b = rng.uniform(0.001, 0.2, (n, 3))
    axis = rng.integers(0, 3, n)
    local = rng.uniform(-0.9, 0.9, (n, 3)) * (half_a + half_b)
    local[np.arange(n), axis] = (half_a + half_b)[np.arange(n), axis] - 1e-4
    centres_a = rng.uniform(-0.5, 0.5, (n, 3))
    centres_b = centres_a + np.einsum("nij,nj->ni", rot_a, local)
    assert np.all(obb_overlap(centres_a, rot_a, half_a, centres_b, rot_b, half_b))
    apart = centres_a + np.einsum("nij,nj->ni", rot_a, local + 2e-4 * np.eye(3)[axis])
    assert not np.any(obb_overlap(centres_a, rot_a, half_a, apart, rot_b, half_b))
    theirs = [
        fcl_collide(
            fcl_box(centres_a[k], rot_a[k], half_a[k]), fcl_box(centres_b[k], rot_b[k], half_b[k])
        )
        for k in range(300)
    ]
    assert all(theirs)


def test_obb_overlap_broadcasts_and_is_symmetric(rng):
    centres = rng.uniform(-0.2, 0.2, (30, 3))
    rots = Rotation.random(30, random_state=4).as_matrix()
    half = rng.uniform(0.02, 0.1, (30, 3))
    table = obb_overlap(
        centres[:, None], rots[:, None], half[:, None], centres[None], rots[None], half[None]
    )
    assert table.shape == (30, 30)
    assert np.array_equal(table, table.T)
    assert np.all(np.diag(table))
    single = [
        obb_overlap(centres[i], rots[i], half[i], centres[j], rots[j], half[j])
        for i, j in itertools.product(range(30), range(30))
    ]
    assert np.array_equal(np.reshape(single, (30, 30)), table)


@pytest.mark.parametrize("name_b", [None, "franka_hand", "robotiq_2f140"])
def test_grippers_collide_matches_fcl(rng, name_b):
    """Arm A's 2F-85 against arm B's gripper (the same, or another: mixed pairs)."""
    gripper = load_gripper()
    gripper_b = load_gripper(name_b) if name_b else None
    n = 600
    poses_a = np.tile(np.eye(4), (n, 1, 1))
    poses_b = np.tile(np.eye(4), (n, 1, 1))
    poses_a[:, :3, :3] = Rotation.random(n, random_state=5).as_matrix()
    poses_b[:, :3, :3] = Rotation.random(n, random_state=6).as_matrix()
    poses_a[:, :3, 3] = rng.uniform(-0.15, 0.15, (n, 3))
    poses_b[:, :3, 3] = rng.uniform(-0.15, 0.15, (n, 3))
    ours = grippers_collide(gripper, poses_a, poses_b, APPROACH_M, gripper_b)
    theirs = np.array(
        [
            fcl_grippers_collide(gripper, a, b, gripper_b)
            for a, b in zip(poses_a, poses_b, strict=True)
        ]
    )
    assert 0.2 < theirs.mean() < 0.95
    assert np.mean(ours == theirs) >= 0.995
    assert grippers_collide(gripper, poses_a[:0], poses_b[:0], APPROACH_M).shape == (0,)


# ---------------------------------------------------------------------------------------------
# Pair labelling
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ring() -> GraspSet:
    return ring_grasps(np.random.default_rng(7), 240)


def check_pair_set(pairs, grasps: GraspSet, config: PairConfig, gripper=None, gripper_b=None):
    """Every invariant of a labelled pair set; ``gripper_b``: mixed pairs (grasp_a of gripper
    0 with ``gripper``'s boxes, grasp_b of gripper 1 with ``gripper_b``'s)."""
    check_kept_pairs(pairs, grasps, config, gripper, gripper_b)
    stats = pairs.stats
    if gripper_b is None:
        assert stats["n_candidates"] == len(grasps) * (len(grasps) - 1) // 2
    else:
        assert grasps.gripper is not None
        assert (grasps.gripper[pairs.grasp_a] == 0).all()
        assert (grasps.gripper[pairs.grasp_b] == 1).all()
        n_a = np.count_nonzero(grasps.gripper == 0)
        assert stats["n_candidates"] == n_a * (len(grasps) - n_a)
    assert stats["n_candidates"] == (
        stats["n_too_close"]
        + stats["n_omega_fail"]
        + stats["n_lambda_fail"]
        + stats["n_force_closure"]
    )
    assert stats["n_kept"] == len(pairs)


def check_kept_pairs(pairs, grasps: GraspSet, config: PairConfig, gripper=None, gripper_b=None):
    """The invariants of kept pairs (a ``pairs`` table's rows too, which keep no counts):
    caps, order, terciles, measures equal to a naive recompute, no gripper–gripper overlap
    (``gripper_b``: arm B's boxes at grasp_b, mixed pairs)."""
    gripper = gripper or load_gripper()
    assert len(pairs) <= config.max_pairs
    assert np.all(np.bincount(pairs.tercile, minlength=3) <= config.per_tercile)
    assert pairs.grasp_a.dtype == np.int64 and pairs.tercile.dtype == np.int8
    assert np.all(pairs.grasp_a < pairs.grasp_b)
    assert len(set(zip(pairs.grasp_a.tolist(), pairs.grasp_b.tolist(), strict=True))) == len(pairs)
    assert np.all(pairs.omega < config.omega_max)
    assert np.all(pairs.lambda_min >= config.lambda_eps_m2)
    centres = grasps.poses[:, :3, 3]
    distance = np.linalg.norm(centres[pairs.grasp_a] - centres[pairs.grasp_b], axis=1)
    assert np.all(distance >= config.min_pair_distance_m)
    # Sorted by (tercile, ω); terciles partition ω.
    key = np.lexsort((pairs.omega, pairs.tercile))
    assert np.array_equal(key, np.arange(len(pairs)))
    for lower in range(2):
        low, high = pairs.omega[pairs.tercile == lower], pairs.omega[pairs.tercile == lower + 1]
        if len(low) and len(high):
            assert low.max() <= high.min()
    # The stored measures are those of the naive reference.
    naive = naive_measures(*grasps.pair_contacts(pairs.grasp_a, pairs.grasp_b))
    np.testing.assert_allclose(pairs.omega, naive["omega"], rtol=1e-10)
    np.testing.assert_allclose(pairs.lambda_min, naive["lambda_min"], rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(pairs.msv, np.sqrt(naive["lambda_min"]), rtol=1e-7)
    unique = naive["gap"] > 1e-6
    np.testing.assert_allclose(pairs.cos_theta_g[unique], naive["cos_theta_g"][unique], atol=1e-6)
    # No kept pair's grippers collide (FCL, swept boxes, each grasp's own gripper).
    assert not any(
        fcl_grippers_collide(gripper, grasps.poses[a], grasps.poses[b], gripper_b)
        for a, b in zip(pairs.grasp_a, pairs.grasp_b, strict=True)
    )


def test_label_pairs_invariants(ring):
    config = SMALL_PAIRS
    pairs = label_pairs(ring, config, load_gripper(), APPROACH_M, np.random.default_rng(3))
    check_pair_set(pairs, ring, config)
    stats = pairs.stats
    # The synthetic object exercises every filter and the replacement.
    assert stats["n_too_close"] > 0 and stats["n_omega_fail"] > 0
    assert stats["n_gripper_collisions_replaced"] > 0
    assert len(pairs) == config.max_pairs
    assert "reason" not in stats


def test_label_pairs_is_deterministic_per_seed(ring):
    gripper = load_gripper()
    first = label_pairs(ring, SMALL_PAIRS, gripper, APPROACH_M, np.random.default_rng(11))
    again = label_pairs(ring, SMALL_PAIRS, gripper, APPROACH_M, np.random.default_rng(11))
    other = label_pairs(ring, SMALL_PAIRS, gripper, APPROACH_M, np.random.default_rng(12))
    for name in ("grasp_a", "grasp_b", "omega", "msv", "lambda_min", "cos_theta_g", "tercile"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert first.stats == again.stats
    assert not np.array_equal(first.grasp_a, other.grasp_a)
    # A different batch size computes the same thing.
    batched = label_pairs(
        ring,
        dataclasses.replace(SMALL_PAIRS, batch_pairs=997),
        gripper,
        APPROACH_M,
        np.random.default_rng(11),
    )
    np.testing.assert_array_equal(batched.grasp_a, first.grasp_a)
    np.testing.assert_array_equal(batched.grasp_b, first.grasp_b)


@pytest.mark.parametrize("prune_rank", ["random", "msv"])
def test_label_pairs_against_naive_reference(prune_rank):
    """Every force-closure pair computed naively; the kept set must follow the spec's rules."""
    grasps = ring_grasps(np.random.default_rng(5), 70)
    config = PairConfig(max_pairs=90, per_tercile=30, prune_rank=prune_rank)
    gripper = load_gripper()
    pairs = label_pairs(grasps, config, gripper, APPROACH_M, np.random.default_rng(0))
    check_pair_set(pairs, grasps, config)

    index_a, index_b = np.triu_indices(len(grasps), k=1)
    centres = grasps.poses[:, :3, 3]
    far = np.linalg.norm(centres[index_a] - centres[index_b], axis=1) >= config.min_pair_distance_m
    naive = naive_measures(*grasps.pair_contacts(index_a, index_b))
    closure = (
        far & (naive["omega"] < config.omega_max) & (naive["lambda_min"] >= config.lambda_eps_m2)
    )
    assert pairs.stats["n_force_closure"] == closure.sum()
    assert pairs.stats["n_too_close"] == (~far).sum()
    order = np.flatnonzero(closure)[np.argsort(naive["omega"][closure], kind="stable")]
    tercile_of = {}
    for tercile, members in enumerate(np.array_split(order, 3)):
        tercile_of.update({(index_a[k], index_b[k]): tercile for k in members})
    kept = list(zip(pairs.grasp_a.tolist(), pairs.grasp_b.tolist(), strict=True))
    assert [tercile_of[pair] for pair in kept] == pairs.tercile.tolist()
    replaced = 0
    for tercile, members in enumerate(np.array_split(order, 3)):
        n_kept = np.count_nonzero(pairs.tercile == tercile)
        collides = np.array(
            [
                fcl_grippers_collide(gripper, grasps.poses[index_a[k]], grasps.poses[index_b[k]])
                for k in members
            ]
        )
        assert n_kept == min(config.per_tercile, np.count_nonzero(~collides))  # quota refilled
        if prune_rank == "msv":
            # Ranked by σ_m: the kept ones are the first per_tercile collision-free pairs, and
            # every colliding pair ranked before the last kept one was replaced.
            ranking = np.argsort(-np.sqrt(naive["lambda_min"][members]), kind="stable")
            free_rank = np.flatnonzero(~collides[ranking])[:n_kept]
            expected = {(index_a[members[r]], index_b[members[r]]) for r in ranking[free_rank]}
            assert expected == {
                pair for pair, t in zip(kept, pairs.tercile, strict=True) if t == tercile
            }
            replaced += np.count_nonzero(collides[ranking][: free_rank[-1] + 1])
    if prune_rank == "msv":
        assert pairs.stats["n_gripper_collisions_replaced"] == replaced > 0


@pytest.mark.parametrize("values", ["continuous", "few distinct", "signed zeros", "empty"])
def test_stable_argsort_is_numpys_stable_sort(values):
    """The labeller's fast ω sort is ``argsort(kind="stable")`` exactly: the order of ties
    (equal ω, −0.0 = 0.0 included) decides which pairs a tercile keeps."""
    rng = np.random.default_rng(3)
    x = {
        "continuous": rng.random(5000),
        "few distinct": rng.integers(0, 7, 5000).astype(np.float64),
        "signed zeros": rng.choice([-0.0, 0.0, 1.0, -1.0], 5000),
        "empty": np.zeros(0),
    }[values]
    np.testing.assert_array_equal(stable_argsort(x), np.argsort(x, kind="stable"))


def test_label_pairs_empty_cases(ring):
    gripper = load_gripper()
    one = GraspSet(
        *(
            getattr(ring, name)[:1]
            for name in ("poses", "contact1", "contact2", "normal1", "normal2")
        )
    )
    empty = label_pairs(one, SMALL_PAIRS, gripper, APPROACH_M, np.random.default_rng(0))
    assert len(empty) == 0 and "fewer than 2" in empty.stats["reason"]
    assert empty.grasp_a.dtype == np.int64 and empty.omega.dtype == np.float64

    # Rank-deficient pairs: every contact on the x axis, normals along it (ω = 0, λ_min = 0).
    x = np.arange(4)[:, None] * np.array([0.2, 0.0, 0.0])
    offset = np.array([0.02, 0.0, 0.0])
    axis = np.array([1.0, 0.0, 0.0])
    approach = np.tile([0.0, 0.0, 1.0], (4, 1))
    collinear = GraspSet(
        tcp_poses(x + offset, x - offset, approach),
        x + offset,
        x - offset,
        np.tile(axis, (4, 1)),
        np.tile(-axis, (4, 1)),
    )
    degenerate = label_pairs(collinear, SMALL_PAIRS, gripper, APPROACH_M, np.random.default_rng(0))
    assert len(degenerate) == 0
    assert degenerate.stats["n_lambda_fail"] == 6 and degenerate.stats["n_omega_fail"] == 0
    assert degenerate.stats["reason"] == "no force-closure pair"


def test_label_pairs_rejects_unknown_strategy(ring):
    with pytest.raises(ValueError, match="prune_rank"):
        label_pairs(
            ring,
            dataclasses.replace(SMALL_PAIRS, prune_rank="best"),
            load_gripper(),
            APPROACH_M,
            np.random.default_rng(0),
        )


# ---------------------------------------------------------------------------------------------
# λ_min ≥ ε certified by the 3×3 Schur complement (the labelling's fast path)
# ---------------------------------------------------------------------------------------------


def test_lambda_certificate_never_certifies_a_pair_below_epsilon(ring):
    gram = measures.grasp_gram(ring.contact1, ring.contact2)
    a, b = np.triu_indices(len(ring), k=1)
    lam = measures.pair_lambda_min(gram, a, b)
    for epsilon in (1e-6, *np.quantile(lam, [0.1, 0.5, 0.9]), float(lam[17])):
        certified = measures.lambda_min_certified(gram, a, b, float(epsilon))
        assert certified is not None
        assert np.all(lam[certified] >= epsilon)  # sound: every certified pair passes eigvalsh
        # and useful: pairs clearly above ε are certified (not all sent to eigvalsh)
        clear = lam > epsilon + 1e-6
        assert certified[clear].mean() > 0.999
    assert measures.lambda_min_certified(gram * 2.0, a, b, 1e-6) is None  # not of the pair form


@pytest.mark.parametrize("quantile", [None, 0.3])
@pytest.mark.parametrize("rank", ["random", "msv"])
def test_label_pairs_certified_equals_eigvalsh_for_every_pair(ring, quantile, rank):
    """The fast path's table equals the previous kernel's (λ_min of every ω-survivor by
    eigvalsh) bit for bit, also with ε inside the λ distribution (many pairs near it)."""
    from da2_tasks.grasps import pairing

    config = dataclasses.replace(SMALL_PAIRS, prune_rank=rank)
    if quantile is not None:
        gram = measures.grasp_gram(ring.contact1, ring.contact2)
        a, b = np.triu_indices(len(ring), k=1)
        lam = measures.pair_lambda_min(gram, a, b)
        config = dataclasses.replace(config, lambda_eps_m2=float(np.quantile(lam, quantile)))
    gripper = load_gripper()
    fast = label_pairs(ring, config, gripper, APPROACH_M, np.random.default_rng(5))
    reference = pairing._label_pairs(
        ring, config, gripper, APPROACH_M, np.random.default_rng(5), certify=False
    )
    for name in ("grasp_a", "grasp_b", "omega", "msv", "lambda_min", "cos_theta_g", "tercile"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name))
    assert fast.stats == reference.stats
    if quantile is not None:
        assert fast.stats["n_lambda_fail"] > 0  # the threshold was exercised

"""The minimum-peak-force payload kernel: analytic cases, an independent cvxpy formulation,
invariances and the screen's certificates."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from da2_tasks.config import PhysicsConfig
from da2_tasks.physics import payload

CONFIG = PhysicsConfig()
G = CONFIG.gravity


def squeeze(half_width: float = 0.2, spread: float = 0.1, height: float = 0.0):
    """A box squeezed on its faces x = ±half_width by two grasps at y = ±spread."""
    points = np.array(
        [
            [half_width, spread, height],
            [-half_width, spread, height],
            [half_width, -spread, height],
            [-half_width, -spread, height],
        ]
    )
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0]])
    return points[None], normals[None]


def box_pairs(rng, m: int):
    """Near-antipodal pairs on the faces of random boxes (centre of mass at the origin),
    normals tilted by up to ~17° — like the sampler's pairs — plus random-normal pairs."""
    half = rng.uniform(0.1, 0.4, size=(m, 1, 3))
    axis = rng.integers(0, 3, size=(m, 2))
    points = np.empty((m, 4, 3))
    normals = np.zeros((m, 4, 3))
    for grasp in range(2):
        on = rng.uniform(-1, 1, size=(m, 3)) * half[:, 0]
        k = axis[:, grasp]
        rows = np.arange(m)
        p1, p2 = on.copy(), on.copy()
        p1[rows, k] = half[rows, 0, k]
        p2[rows, k] = -half[rows, 0, k]
        points[:, 2 * grasp], points[:, 2 * grasp + 1] = p1, p2
        normals[rows, 2 * grasp, k] = 1.0
        normals[rows, 2 * grasp + 1, k] = -1.0
    normals = normals + rng.normal(scale=0.15, size=normals.shape)
    wild = rng.random(m) < 0.25
    normals[wild] = rng.normal(size=(int(wild.sum()), 4, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return points, normals


def cvxpy_payload(points, normals, config: PhysicsConfig):
    """An independent formulation: object-frame variables, cones as cvxpy SOCs about −n."""
    import cvxpy as cp

    loads = payload.gravity_directions(config)
    axis = -normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    s = cp.Variable()
    constraints = []
    for down in loads:
        f = cp.Variable((4, 3))
        torsion = cp.Variable(4) if config.torsion_m > 0 else None
        force = cp.sum(f, axis=0)
        moment = sum(cp.hstack(_cross(points[i], f[i])) for i in range(4))
        if torsion is not None:
            moment = moment + sum(torsion[i] * axis[i] for i in range(4))
        constraints += [force == -config.gravity * down, moment == 0]
        for i in range(4):
            normal_part = axis[i] @ f[i]
            tangential = f[i] - normal_part * axis[i]
            if torsion is None:
                constraints.append(cp.SOC(config.mu * normal_part, tangential))
            else:
                stacked = cp.hstack([tangential, torsion[i] / config.torsion_m])
                constraints.append(cp.SOC(config.mu * normal_part, stacked))
            constraints.append(cp.SOC(s, f[i]))
    problem = cp.Problem(cp.Minimize(s), constraints)
    problem.solve(solver=cp.CLARABEL)
    if problem.status in ("optimal", "optimal_inaccurate"):
        return float(s.value)
    return np.nan


def _cross(p, f):
    return [p[1] * f[2] - p[2] * f[1], p[2] * f[0] - p[0] * f[2], p[0] * f[1] - p[1] * f[0]]


@pytest.mark.parametrize("mu", [0.2, 0.4, 0.8])
def test_two_face_squeeze_matches_the_analytic_optimum(mu):
    # By the x- and y-mirror symmetries an optimum exists with every contact carrying m g / 4
    # upward; the cone forces f_n ≥ m g / (4 μ), so s* = (m g / 4) √(1 + μ²) / μ.
    config = dataclasses.replace(CONFIG, mu=mu)
    result = payload.solve_payload(*squeeze(), config)
    expected = G / 4 * np.sqrt(1 + mu**2) / mu
    assert result.feasible[0]
    assert result.peak_force_per_kg[0] == pytest.approx(expected, rel=1e-6)
    forces = result.forces[0]
    np.testing.assert_allclose(forces[:, 2], G / 4, rtol=1e-5)  # each lifts a quarter
    np.testing.assert_allclose(np.abs(forces[:, 0]), G / (4 * mu), rtol=1e-5)  # squeeze at μ
    # the DG16M-style label: with grip force F_grip = f_max / √(1+μ²) per pad, each gripper
    # holds 2 μ F_grip / g: payload_ok just below twice that, not just above
    f_grip = config.f_max_n / np.sqrt(1 + mu**2)
    limit = 2 * (2 * mu * f_grip / G)
    assert result.max_payload_kg[0] == pytest.approx(limit, rel=1e-6)
    assert result.payload_ok(limit * 0.99)[0]
    assert not result.payload_ok(limit * 1.01)[0]


def test_squeeze_optimum_does_not_depend_on_where_the_fingers_are():
    base = payload.solve_payload(*squeeze(), CONFIG).peak_force_per_kg[0]
    for spread, height in [(0.05, 0.0), (0.3, 0.0)]:
        moved = payload.solve_payload(*squeeze(spread=spread, height=height), CONFIG)
        assert moved.peak_force_per_kg[0] == pytest.approx(base, rel=1e-6)


def test_cones_open_inward_a_tray_on_four_fingertips():
    # four contacts on the bottom face z = −0.1 (outward normal −z): pushing up, s* = m g / 4.
    points = np.array(
        [[[0.1, 0.1, -0.1], [-0.1, 0.1, -0.1], [0.1, -0.1, -0.1], [-0.1, -0.1, -0.1]]]
    )
    up = np.tile([0.0, 0.0, -1.0], (1, 4, 1))
    below = payload.solve_payload(points, up, CONFIG)
    assert below.feasible[0]
    assert below.peak_force_per_kg[0] == pytest.approx(G / 4, rel=1e-6)
    # the same fingertips on the top face can only push down: nothing holds the weight
    above = payload.solve_payload(points * [1, 1, -1], -up, CONFIG)
    assert not above.feasible[0]
    assert above.status[0] == "PrimalInfeasible"
    assert above.max_payload_kg[0] == 0.0
    assert np.isnan(above.peak_force_per_kg[0])
    assert not above.forces.any()
    lower, upper = payload.screen_bounds(points * [1, 1, -1], -up, CONFIG)
    assert np.isinf(lower[0]) and np.isinf(upper[0])  # certified infeasible


@pytest.mark.parametrize(
    "changes",
    [{}, {"torsion_m": 0.01}, {"tilt_deg": 15.0}, {"mu": 0.7}],
    ids=["nominal", "torsion", "tilt", "mu0.7"],
)
def test_agrees_with_an_independent_cvxpy_formulation(rng, changes):
    pytest.importorskip("cvxpy")
    config = dataclasses.replace(CONFIG, **changes)
    points, normals = box_pairs(rng, 30 if not changes else 12)
    ours = payload.solve_payload(points, normals, config)
    theirs = np.array([cvxpy_payload(p, n, config) for p, n in zip(points, normals, strict=True)])
    assert ours.feasible.any() and (~ours.feasible).any()  # both kinds are exercised
    np.testing.assert_array_equal(ours.feasible, np.isfinite(theirs))
    f = ours.feasible
    np.testing.assert_allclose(ours.peak_force_per_kg[f], theirs[f], rtol=1e-4)


def test_optimal_forces_are_a_feasible_certificate(rng):
    points, normals = box_pairs(rng, 200)
    result = payload.solve_payload(points, normals, CONFIG)
    f = result.feasible
    forces = result.forces[f]
    axis = -normals[f]
    net_force = forces.sum(axis=1)
    net_moment = np.cross(points[f], forces).sum(axis=1)
    np.testing.assert_allclose(net_force, np.tile([0, 0, G], (f.sum(), 1)), atol=1e-5)
    np.testing.assert_allclose(net_moment, 0.0, atol=1e-5)
    along = np.einsum("mik,mik->mi", forces, axis)
    across = np.linalg.norm(forces - along[..., None] * axis, axis=-1)
    assert np.all(across <= CONFIG.mu * along + 1e-5)
    peak = np.linalg.norm(forces, axis=-1).max(axis=1)
    np.testing.assert_allclose(peak, result.peak_force_per_kg[f], rtol=1e-5)


def test_invariant_under_swapping_arms_and_contacts(rng):
    points, normals = box_pairs(rng, 100)
    base = payload.solve_payload(points, normals, CONFIG)
    for order in ([2, 3, 0, 1], [1, 0, 3, 2], [3, 2, 1, 0]):
        swapped = payload.solve_payload(points[:, order], normals[:, order], CONFIG)
        np.testing.assert_array_equal(swapped.feasible, base.feasible)
        np.testing.assert_allclose(swapped.max_payload_kg, base.max_payload_kg, rtol=1e-6)


def test_torsion_and_tilt_move_the_payload_the_right_way(rng):
    points, normals = box_pairs(rng, 60)
    base = payload.solve_payload(points, normals, CONFIG).max_payload_kg
    torsion = payload.solve_payload(
        points, normals, dataclasses.replace(CONFIG, torsion_m=0.01)
    ).max_payload_kg
    tilt = payload.solve_payload(
        points, normals, dataclasses.replace(CONFIG, tilt_deg=20.0)
    ).max_payload_kg
    assert np.all(torsion >= base * (1 - 1e-6))  # an extra capability never hurts
    assert np.all(tilt <= base * (1 + 1e-6))  # an extra load never helps
    assert np.any(torsion > base * 1.01) and np.any(tilt < base * 0.99)


def test_screen_bounds_are_certificates_and_decisions_are_exact(rng):
    points, normals = box_pairs(rng, 400)
    exact = payload.solve_payload(points, normals, CONFIG)
    lower, upper = payload.screen_bounds(points, normals, CONFIG)
    s = np.where(exact.feasible, exact.peak_force_per_kg, np.inf)
    assert np.all(lower <= s * (1 + 1e-6))
    assert np.all(upper >= s * (1 - 1e-6))
    for kg in (1.0, 6.0):
        ok, decided = payload.decide_payload_ok(points, normals, CONFIG, kg)
        np.testing.assert_array_equal(ok, exact.payload_ok(kg))
        assert decided.any() and not decided.all()  # both paths are exercised


def test_empty_batch():
    result = payload.solve_payload(np.zeros((0, 4, 3)), np.ones((0, 4, 3)), CONFIG)
    assert result.forces.shape == (0, 4, 3) and len(result.max_payload_kg) == 0


def test_the_grippers_force_limit_bounds_each_contact(rng):
    """min(f_max_n, force_limit_n): a 235 N 2F-85 leaves the 60 N label as it is; a 30 N jaw
    halves every payload (s* does not change, the limit does) and no stored force exceeds it."""
    from da2_tasks.grasps.gripper import load_gripper

    points, normals = box_pairs(rng, 40)
    strong = payload.gripper_limited(CONFIG, load_gripper("robotiq_2f85").force_limit_n)
    assert strong == CONFIG  # the default tables are unchanged
    for name in ("franka_hand", "robotiq_2f140"):
        assert payload.gripper_limited(CONFIG, load_gripper(name).force_limit_n) == CONFIG
    weak = payload.gripper_limited(CONFIG, 30.0)
    assert (weak.f_max_n, weak.grip_force_n) == (30.0, 30.0)
    full, halved = (
        payload.solve_payload(points, normals, CONFIG),
        payload.solve_payload(points, normals, weak),
    )
    assert full.feasible.any()
    np.testing.assert_array_equal(full.feasible, halved.feasible)
    np.testing.assert_allclose(halved.max_payload_kg, full.max_payload_kg / 2, rtol=1e-9)
    peak = np.linalg.norm(halved.forces, axis=-1).max(axis=-1)  # at 1 kg
    at_max = peak[halved.feasible] * halved.max_payload_kg[halved.feasible]
    assert np.all(at_max <= 30.0 * (1 + 1e-6))

"""The reach kernel's pruned clearances equal the plain rule bit for bit.

``CloudDistance.capsule_clearance`` queries the k-d tree only for samples that may be a
solution's minimum, ``_box_clearance`` evaluates only the (capsule, box) pairs that may come
closer than the horizon, and the distance grids evaluate their distances lazily from the
feature transform. Here the rule is computed the plain way — every sample, every box, scipy's
full distance transform, an exact tree distance for every sample whose grid bound is below the
decision distance — and compared with the kernel's results as bytes.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from da2_tasks.config import ReachConfig
from da2_tasks.grasps.gripper import tcp_poses
from da2_tasks.reach import kernel
from da2_tasks.reach.arms import load_setup
from da2_tasks.reach.capsules import point_box_distance, segment_samples

TABLE = (1.2, 1.2, 0.05)
CONFIG = ReachConfig()


def rule_clearance(p0, p1, radius, distance_to, spacing, horizon, midpoint_bound):
    """The sampled clearance of (m, e) capsules the plain way (the kernel before pruning)."""
    m, e = p0.shape[:2]
    half = np.sqrt(((p1 - p0) ** 2).sum(axis=-1)) / 2.0
    d_mid = midpoint_bound(((p0 + p1) / 2.0).reshape(-1, 3)).reshape(m, e)
    clearance = np.full((m, e), horizon)
    near = d_mid - half - radius <= horizon
    for c in range(e):
        rows = np.nonzero(near[:, c])[0]
        if not len(rows):
            continue
        samples = segment_samples(p0[rows, c], p1[rows, c], spacing)
        k = samples.shape[1]
        step = 2.0 * half[rows, c] / (k - 1)
        distance = distance_to(samples.reshape(-1, 3), radius[c] + float(step.max()) / 2.0)
        distance = distance.reshape(-1, k).min(axis=1)
        clearance[rows, c] = np.minimum(distance - radius[c] - step / 2.0, horizon)
    return clearance.min(axis=1)


def full_grid(grid: kernel._DistanceGrid, cloud: np.ndarray):
    """Point → min(scipy's whole distance transform − √3·voxel, bound); off the grid: bound."""
    free = np.ones(grid.shape, dtype=bool)
    free[tuple(np.floor((cloud - grid.origin) / grid.voxel).astype(np.int64).T)] = False
    values = ndimage.distance_transform_edt(free, sampling=grid.voxel) - np.sqrt(3.0) * grid.voxel

    def lookup(points: np.ndarray) -> np.ndarray:
        cell = np.floor((points - grid.origin) / grid.voxel).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < values.shape), axis=1)
        out = np.full(len(points), grid.bound)
        out[inside] = np.minimum(values[tuple(cell[inside].T)], grid.bound)
        return out

    return lookup


def rule_cloud(distance: kernel.CloudDistance, cloud: np.ndarray):
    """(per-sample rule, midpoint bound) of a cloud, from a fresh tree and full grids."""
    tree = cKDTree(cloud)
    fine, coarse = full_grid(distance.fine, cloud), full_grid(distance.coarse, cloud)

    def distance_to(points: np.ndarray, margin: float) -> np.ndarray:
        out = fine(points)
        close = np.nonzero(out < distance.clearance + margin)[0]
        found, _ = tree.query(points[close], distance_upper_bound=distance.bound)
        out[close] = np.minimum(found, distance.bound)
        return out

    return distance_to, coarse


def cloud_distance(cloud: np.ndarray) -> kernel.CloudDistance:
    exact, cull = kernel.cloud_bounds(load_setup().model, CONFIG)
    return kernel.CloudDistance(
        cloud,
        exact,
        cull,
        CONFIG.object_clearance_m,
        CONFIG.cloud_voxel_m,
        CONFIG.cull_voxel_m,
    )


def box_cloud(rng, n: int = 20000) -> np.ndarray:
    """Points on the surface of a 30 × 20 × 25 cm box standing on the table, plus a sphere."""
    size = np.array([0.3, 0.2, 0.25])
    points = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(3, size=n)
    points[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * size[face] / 2
    points[:, 2] += size[2] / 2
    sphere = rng.normal(size=(n // 4, 3))
    sphere = 0.08 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + [0.0, 0.0, 0.33]
    return np.vstack([points, sphere])


def bytes_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_lazy_grid_values_are_scipys_distance_transform(rng):
    cloud = box_cloud(rng, 4000)
    grid = kernel._DistanceGrid(cloud, 0.05, 0.01)
    lookup = full_grid(grid, cloud)
    cells = np.stack(np.meshgrid(*(np.arange(n) for n in grid.shape), indexing="ij"), -1)
    centres = (cells.reshape(-1, 3) + 0.5) * grid.voxel + grid.origin
    points = np.vstack([centres, rng.uniform(grid.origin - 0.1, grid.origin + 0.6, (5000, 3))])
    assert bytes_equal(grid(points), lookup(points))
    assert (grid(points) < grid.bound).mean() > 0.3  # the comparison sees uncapped values


@pytest.mark.parametrize("voxel", [0.01, 0.02])
def test_cropped_grid_values_are_the_whole_grids(rng, voxel):
    """The transform over the box of the occupied and the reserved cells (and, for a query
    outside it, over the box grown to hold it) gives the whole grid's values bit for bit."""
    for _ in range(6):
        cloud = box_cloud(rng, 3000) + rng.normal(scale=0.05, size=3)
        grid = kernel._DistanceGrid(cloud, 0.15, voxel)
        lookup = full_grid(grid, cloud)
        top = grid.origin + np.array(grid.shape) * voxel
        near = rng.uniform(cloud.min(axis=0) - 0.05, cloud.max(axis=0), (3000, 3))
        grid.reserve(near[:100])
        assert bytes_equal(grid(near), lookup(near))  # inside the reserved box, or grown once
        assert grid._box is not None
        crop = np.prod(grid._box[1] - grid._box[0] + 1)
        assert crop < 0.9 * np.prod(grid.shape)  # a crop, not the whole grid
        anywhere = rng.uniform(grid.origin - 0.05, top + 0.05, (3000, 3))
        assert bytes_equal(grid(anywhere), lookup(anywhere))  # grown to hold these too
        assert (grid(anywhere) < grid.bound).mean() > 0.05


def test_grid_bounds_enclose_the_exact_distance(rng):
    cloud = box_cloud(rng, 4000)
    grid = kernel._DistanceGrid(cloud, 0.2, 0.01)
    points = rng.uniform(cloud.min(axis=0) - 0.15, cloud.max(axis=0) + 0.15, (20000, 3))
    exact, _ = cKDTree(cloud).query(points)
    lower, tight_lower, tight_upper = grid.bounds(points)
    capped = np.minimum(exact, grid.bound)
    assert bytes_equal(lower, grid(points))
    assert np.all(lower <= tight_lower + 1e-12)
    assert np.all(tight_lower <= capped + 1e-12)
    assert np.all(capped <= tight_upper + 1e-12)
    assert np.median(tight_upper - tight_lower) < 2 * np.sqrt(3) * grid.voxel  # tighter


def random_capsules(rng, centre, m: int, e: int, spread: float):
    p0 = centre + rng.normal(scale=spread, size=(m, e, 3))
    p1 = p0 + rng.normal(scale=0.15, size=(m, e, 3))
    return p0, p1


def test_pruned_cloud_clearance_equals_the_rule(rng):
    cloud = box_cloud(rng)
    distance = cloud_distance(cloud)
    distance_to, coarse = rule_cloud(distance, cloud)
    radius = np.array([0.06, 0.045, 0.03])
    spacing, horizon = CONFIG.sample_spacing_m, CONFIG.clearance_horizon_m
    segments = [random_capsules(rng, [0.0, 0.0, 0.15], 1500, 3, 0.25) for _ in range(2)]
    pruned = distance.capsule_clearance(segments, radius, spacing, horizon, 1e-9)
    rule = np.minimum.reduce(
        [rule_clearance(*s, radius, distance_to, spacing, horizon, coarse) for s in segments]
    )
    assert bytes_equal(pruned, rule)
    # every kind of result occurs: inside the cloud, decided exactly, grid bounds, horizon
    assert (rule < 0).any() and (rule == horizon).any()
    assert ((rule > CONFIG.object_clearance_m) & (rule < horizon)).sum() > 50


def test_pruned_box_clearance_equals_the_rule(rng):
    setup = load_setup()
    table_min, table_max = kernel.table_box(TABLE)
    box_min = np.vstack([table_min, setup.obstacle_min])
    box_max = np.vstack([table_max, setup.obstacle_max])
    radius = np.array([0.065, 0.055, 0.045])
    spacing, horizon = CONFIG.sample_spacing_m, CONFIG.clearance_horizon_m

    def to_boxes(points, margin=0.0):
        return point_box_distance(points, box_min, box_max)

    for centre in ([0.0, 0.0, 0.05], [0.7, 0.0, 0.05], [-0.62, 0.1, 0.0]):
        segments = [random_capsules(rng, centre, 1500, 3, 0.2) for _ in range(2)]
        pruned = kernel._box_clearance(
            segments, radius, box_min, box_max, spacing, horizon, CONFIG.bound_rounding_m
        )
        rule = np.minimum.reduce(
            [rule_clearance(*s, radius, to_boxes, spacing, horizon, to_boxes) for s in segments]
        )
        assert bytes_equal(pruned, rule)
        assert (rule < 0).any() and (rule == horizon).any() and (rule < horizon).sum() > 100


@pytest.fixture(scope="module")
def scene():
    """A bench-like scene: the box-and-sphere cloud, surface grasps approaching inwards."""
    rng = np.random.default_rng(7)
    cloud = box_cloud(rng)
    n = 400
    pick = rng.choice(len(cloud), n, replace=False)
    centre = cloud[pick]
    inward = np.array([0.0, 0.0, 0.2]) - centre  # roughly into the object
    inward[:, 2] *= 0.3
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    helper = np.where(np.abs(inward[:, 2:]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    closing = np.cross(inward, helper)
    closing /= np.linalg.norm(closing, axis=1, keepdims=True)
    poses = tcp_poses(centre + 0.02 * closing, centre - 0.02 * closing, inward)
    a, b = np.triu_indices(n, k=1)
    choose = rng.choice(len(a), 1500, replace=False)
    return poses, a[choose], b[choose], cloud


def test_scene_reach_clearances_equal_the_rule(scene):
    poses, a, b, cloud = scene
    setup = load_setup()
    model = setup.model
    result = kernel.scene_reach(setup, np.eye(4), poses, a, b, cloud, TABLE, CONFIG)
    table_min, table_max = kernel.table_box(TABLE)
    box_min = np.vstack([table_min, setup.obstacle_min])
    box_max = np.vstack([table_max, setup.obstacle_max])

    def to_boxes(points, margin=0.0):
        return point_box_distance(points, box_min, box_max)

    distance_to, coarse = rule_cloud(cloud_distance(cloud), cloud)
    env = model.capsule_environment
    radius = model.capsule_radius[env]
    spacing, horizon = CONFIG.sample_spacing_m, CONFIG.clearance_horizon_m
    checked = 0
    for k, arm in enumerate((result.left, result.right)):
        T_world_base = setup.T_world_base[k]
        for values, to, bound, threshold in (
            (arm.environment_clearance, to_boxes, to_boxes, CONFIG.table_clearance_m),
            (arm.object_clearance, distance_to, coarse, CONFIG.object_clearance_m),
        ):
            rows = np.nonzero(np.isfinite(values))
            assert len(rows[0]) > 100
            pre = model.capsules(T_world_base @ model.frames(arm.q_pre[rows]))
            rule = np.minimum(
                rule_clearance(
                    arm.p0[rows][:, env], arm.p1[rows][:, env], radius, to, spacing, horizon, bound
                ),
                rule_clearance(pre[0][:, env], pre[1][:, env], radius, to, spacing, horizon, bound),
            )
            assert bytes_equal(values[rows], rule)
            assert not arm.valid[rows][rule <= threshold].any()
            assert (rule <= threshold).any() and (rule > threshold).any()
            checked += len(rule)
    assert checked > 1000
    assert 0 < result.pairs.reachable.sum() < len(a)

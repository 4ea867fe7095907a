"""Invariants of the embedded procedural object set (da2_tasks/procedural.py).

Every object must be one closed solid, reproducible byte for byte, and look like what it names:
the shape tests slice the mesh horizontally and count the disjoint regions of the cross-section
(legs near the floor, one board at seat height, a ring for an open container, ...).
"""

from __future__ import annotations

import io
import itertools
from dataclasses import dataclass

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from trimesh.transformations import translation_matrix

from da2_tasks.config import IngestConfig
from da2_tasks.objects import procedural
from da2_tasks.objects.procedural import (
    CATEGORIES,
    Count,
    ProceduralObject,
    Span,
    builtin_objects,
    export_bytes,
    make_object,
    shape_rng,
)

REQUIRED_CATEGORIES = {
    "stool3", "stool4", "tripod", "crate", "dustpan", "keyboard",
    "chair", "table", "bench", "shelf", "bucket",
}  # fmt: skip
SHAPE_SEEDS = (0, 7)  # the shape tests run on builtin_objects(2, seed) for each of these
SCAN_STEP_M = 0.006  # [m] height step of cross-section scans: several samples in a 2.6 cm rung


# ----------------------------------------------------------------------------------------------
# Cross-section analysis
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Region:
    """One connected filled region of a horizontal cross-section.

    area : float — outer loop area minus its holes [m²]
    holes : int — loops directly inside the outer loop
    centroid : (2,) float64 — of the outer loop [m]
    lower, upper : (2,) float64 — bounding box of the outer loop in x, y [m]
    """

    area: float
    holes: int
    centroid: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def extents(self) -> np.ndarray:
        return self.upper - self.lower


def _oriented_segments(mesh: trimesh.Trimesh, z: float) -> np.ndarray:
    """(n, 2, 2) cross-section segments at height z, each turned so that the solid lies on its
    left: outer loops run counter-clockwise, holes clockwise."""
    lines, faces = trimesh.intersections.mesh_plane(
        mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, z], return_faces=True
    )
    segments = np.asarray(lines, dtype=np.float64).reshape(-1, 2, 3)[:, :, :2].copy()
    direction = segments[:, 1] - segments[:, 0]  # (n, 2)
    outward = mesh.face_normals[faces][:, :2]  # (n, 2): the outside is on the segment's right
    backwards = outward[:, 0] * direction[:, 1] - outward[:, 1] * direction[:, 0] < 0.0
    segments[backwards] = segments[backwards, ::-1]
    return segments


def _crossings(segments: np.ndarray, point: np.ndarray) -> int:
    """Even-odd ray crossings (towards +x) of point (2,) with segments (n, 2, 2), any order."""
    (x0, y0), (x1, y1) = segments[:, 0].T, segments[:, 1].T
    straddles = (y0 > point[1]) != (y1 > point[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (point[1] - y0) * (x1 - x0) / (y1 - y0)
    return int(np.count_nonzero(straddles & (point[0] < x_cross)))


def regions_at(mesh: trimesh.Trimesh, z: float) -> list[Region]:
    """The disjoint filled regions of the cross-section of mesh with the plane at height z [m]."""
    segments = _oriented_segments(mesh, z)
    if len(segments) == 0:
        return []
    # loops: connected components of segments joined at (numerically) equal endpoints
    ends = segments.reshape(-1, 2)  # (2n, 2)
    pairs = cKDTree(ends).query_pairs(1e-9, output_type="ndarray")
    n_ends, n_segments = len(ends), len(segments)
    rows = np.concatenate([pairs[:, 0], 2 * np.arange(n_segments)])
    cols = np.concatenate([pairs[:, 1], 2 * np.arange(n_segments) + 1])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_ends, n_ends))
    loop_of = connected_components(graph, directed=False)[1][0::2]  # (n,) loop of each segment
    (x0, y0), (x1, y1) = segments[:, 0].T, segments[:, 1].T
    cross = x0 * y1 - x1 * y0  # (n,) shoelace terms
    loops = []
    for loop in np.unique(loop_of):
        mine = loop_of == loop
        area = 0.5 * cross[mine].sum()  # > 0 outer boundary, < 0 hole
        centroid = np.array([((x0 + x1) * cross)[mine].sum(), ((y0 + y1) * cross)[mine].sum()])
        points = segments[mine].reshape(-1, 2)
        if abs(area) > 1e-12:
            loops.append((area, centroid / (6.0 * area), points.min(0), points.max(0), mine))
    outer = [loop for loop in loops if loop[0] > 0.0]
    holes = [loop for loop in loops if loop[0] < 0.0]
    hole_count, hole_area = np.zeros(len(outer), dtype=int), np.zeros(len(outer))
    for area, _centroid, _lower, _upper, mine in holes:
        probe = segments[mine][0, 0]
        around = [i for i, loop in enumerate(outer) if _crossings(segments[loop[4]], probe) % 2]
        innermost = min(around, key=lambda i: outer[i][0])  # a hole lies in some outer loop
        hole_count[innermost] += 1
        hole_area[innermost] += -area
    return [
        Region(area - hole_area[i], int(hole_count[i]), centroid, lower, upper)
        for i, (area, centroid, lower, upper, _) in enumerate(outer)
    ]


def regions_at_fraction(mesh: trimesh.Trimesh, fraction: float) -> list[Region]:
    """Regions at a fraction of the object's height (the object rests on z = 0)."""
    return regions_at(mesh, fraction * mesh.bounds[1, 2])


def board_levels(mesh: trimesh.Trimesh) -> list[tuple[float, list[Region]]]:
    """(z, regions) at the middle of every slab between two consecutive heights of horizontal
    faces: one sample inside every board, seat, tread and gap of box-built furniture."""
    horizontal = np.abs(mesh.face_normals[:, 2]) > 0.999
    heights = np.unique(np.round(mesh.triangles_center[horizontal, 2], 6))
    middles = [(lo + hi) / 2.0 for lo, hi in itertools.pairwise(heights) if hi - lo > 0.002]
    return [(float(z), regions_at(mesh, z)) for z in middles]


def scan(mesh: trimesh.Trimesh, lo_frac: float, hi_frac: float) -> list[tuple[float, list[Region]]]:
    """(z, regions) at heights SCAN_STEP_M apart between two fractions of the height."""
    height = mesh.bounds[1, 2]
    heights = np.arange(lo_frac * height, hi_frac * height, SCAN_STEP_M)
    return [(float(z), regions_at(mesh, z)) for z in heights]


def total_area(level: tuple[float, list[Region]]) -> float:
    return sum(region.area for region in level[1])


def runs(flags: list[bool]) -> int:
    """Number of maximal runs of consecutive True values."""
    return sum(1 for i, flag in enumerate(flags) if flag and (i == 0 or not flags[i - 1]))


# ----------------------------------------------------------------------------------------------
# Fixtures
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def objects() -> list[ProceduralObject]:
    return builtin_objects(per_category=2, seed=0)


@pytest.fixture(scope="module")
def shape_objects(objects) -> dict[str, list[trimesh.Trimesh]]:
    """Category -> meshes drawn with every seed of SHAPE_SEEDS (2 per seed)."""
    drawn = list(objects) + [obj for seed in SHAPE_SEEDS[1:] for obj in builtin_objects(2, seed)]
    by_category: dict[str, list[trimesh.Trimesh]] = {}
    for obj in drawn:
        by_category.setdefault(obj.category, []).append(obj.mesh)
    return by_category


def test_cross_section_regions_of_known_solids():
    # the analysis the shape tests rely on: a square tube is one region with one hole, two
    # separate posts are two regions, areas and centroids exact
    outer = trimesh.creation.box((0.4, 0.3, 1.0))
    inner = trimesh.creation.box((0.2, 0.1, 2.0))
    tube = trimesh.boolean.difference([outer, inner], engine="manifold")
    (ring,) = regions_at(tube, 0.1)
    assert ring.holes == 1 and ring.area == pytest.approx(0.4 * 0.3 - 0.2 * 0.1)
    np.testing.assert_allclose(ring.extents, [0.4, 0.3], atol=1e-6)
    posts = trimesh.util.concatenate(
        [trimesh.creation.box((0.02, 0.02, 1.0), transform=translation_matrix([x, 0.1, 0.0]))
         for x in (-0.2, 0.3)]
    )  # fmt: skip
    found = sorted(regions_at(posts, 0.0), key=lambda region: region.centroid[0])
    assert [r.holes for r in found] == [0, 0]
    np.testing.assert_allclose([r.centroid for r in found], [[-0.2, 0.1], [0.3, 0.1]], atol=1e-6)
    np.testing.assert_allclose([r.area for r in found], [0.0004, 0.0004])
    assert regions_at(tube, 0.6) == []


# ----------------------------------------------------------------------------------------------
# The set, its names and its ranges
# ----------------------------------------------------------------------------------------------


def test_builtin_set_covers_the_categories_in_order(objects):
    assert len(CATEGORIES) >= 12
    assert set(CATEGORIES) >= REQUIRED_CATEGORIES
    assert len(set(CATEGORIES)) == len(CATEGORIES)
    assert len(objects) == 2 * len(CATEGORIES) >= 24
    assert len({obj.category for obj in objects}) >= 12
    expected = [(category, index) for category in CATEGORIES for index in range(2)]
    assert [(obj.category, obj.name) for obj in objects] == [
        (category, f"{category}_{index:02d}") for category, index in expected
    ]
    assert len({obj.name for obj in objects}) == len(objects)


def test_per_category_scales_the_set():
    assert builtin_objects(per_category=0) == []
    assert [obj.name for obj in builtin_objects(per_category=1)] == [f"{c}_00" for c in CATEGORIES]
    with pytest.raises(ValueError, match="per_category"):
        builtin_objects(per_category=-1)


def test_unknown_category_is_a_clear_error():
    with pytest.raises(ValueError, match=r"unknown procedural category 'sofa'.*stool3"):
        make_object("sofa", np.random.default_rng(0))


def test_every_range_is_documented_and_sane():
    tables = {
        name: value
        for name, value in vars(procedural).items()
        if name.isupper() and not name.startswith("_") and isinstance(value, dict)
    }
    assert len(tables) >= len(CATEGORIES)
    for table_name, ranges in tables.items():
        for key, span in ranges.items():
            assert isinstance(span, Span | Count), (table_name, key)
            assert key.endswith(("_m", "_rad", "_frac", "_count")), (table_name, key)
            assert 0 < span.low <= span.high, (table_name, key)
            if key.endswith("_m"):
                assert span.high <= 1.2, (table_name, key)  # metres, not millimetres


# ----------------------------------------------------------------------------------------------
# Every mesh is one closed solid
# ----------------------------------------------------------------------------------------------


def test_every_mesh_is_one_watertight_solid(objects):
    for obj in objects:
        mesh = obj.mesh
        assert mesh.is_watertight, obj.name
        assert mesh.is_winding_consistent, obj.name
        assert mesh.is_volume, obj.name
        assert mesh.volume > 0.0, obj.name
        assert mesh.body_count == 1, obj.name
        assert np.isfinite(mesh.vertices).all(), obj.name
        assert 80 <= len(mesh.faces) <= 5000, (obj.name, len(mesh.faces))
        assert mesh.vertices.dtype == np.float64


def test_ingestion_cleaning_leaves_every_mesh_unchanged(objects):
    # ingestion merges duplicate vertices and drops degenerate faces (docs/spec.md §3); a sliver or
    # a
    # needle left by the booleans would be dropped there and open a hole in the solid
    tolerance = IngestConfig().merge_tolerance_m
    for obj in objects:
        cleaned = obj.mesh.copy()
        cleaned.merge_vertices(merge_tex=True, merge_norm=True)
        cleaned.update_faces(cleaned.nondegenerate_faces(height=tolerance))
        assert len(cleaned.vertices) == len(obj.mesh.vertices), obj.name
        assert len(cleaned.faces) == len(obj.mesh.faces), obj.name
        assert cleaned.is_watertight, obj.name
        # and with a margin: the shortest triangle height is far above the tolerance
        triangles = obj.mesh.triangles  # (n_faces, 3, 3)
        longest = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
        assert (2.0 * obj.mesh.area_faces / longest).min() > 10.0 * tolerance, obj.name


def test_every_mesh_rests_on_the_floor_at_real_world_size(objects):
    for obj in objects:
        lower, upper = obj.mesh.bounds
        assert lower[2] == 0.0, obj.name
        np.testing.assert_allclose((lower[:2] + upper[:2]) / 2.0, 0.0, atol=1e-6)
        assert 0.4 <= obj.mesh.extents.max() <= 1.25, (obj.name, obj.mesh.extents)


# ----------------------------------------------------------------------------------------------
# Determinism and export
# ----------------------------------------------------------------------------------------------


def test_same_seed_gives_identical_meshes_and_bytes(objects):
    again = builtin_objects(per_category=2, seed=0)
    for first, second in zip(objects, again, strict=True):
        assert first.name == second.name
        np.testing.assert_array_equal(first.mesh.vertices, second.mesh.vertices)
        np.testing.assert_array_equal(first.mesh.faces, second.mesh.faces)
        assert export_bytes(first.mesh) == export_bytes(second.mesh)


def test_an_object_depends_only_on_its_own_generator(objects):
    # building one object alone (any order, any per_category) gives the same mesh
    for obj in objects[::5]:
        index = int(obj.name.rsplit("_", 1)[1])
        alone = make_object(obj.category, shape_rng(0, obj.category, index))
        np.testing.assert_array_equal(alone.vertices, obj.mesh.vertices)
        np.testing.assert_array_equal(alone.faces, obj.mesh.faces)
    # the generator is the documented one: SeedSequence([seed, category_index, index])
    documented = np.random.default_rng(np.random.SeedSequence([5, CATEGORIES.index("bench"), 1]))
    np.testing.assert_array_equal(shape_rng(5, "bench", 1).random(4), documented.random(4))


def test_different_seeds_and_indices_give_different_proportions(objects):
    other = builtin_objects(per_category=2, seed=1)
    for first, second in zip(objects, other, strict=True):
        assert not np.allclose(first.mesh.extents, second.mesh.extents, atol=1e-4), first.name
    for index_0, index_1 in zip(objects[::2], objects[1::2], strict=True):
        assert index_0.category == index_1.category
        assert not np.allclose(index_0.mesh.extents, index_1.mesh.extents, atol=1e-4), index_0.name


def test_export_bytes_round_trips_exactly(objects):
    for obj in objects:
        data = export_bytes(obj.mesh)
        assert data.startswith(b"ply\nformat binary_little_endian")
        loaded = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
        np.testing.assert_array_equal(loaded.vertices, obj.mesh.vertices)
        np.testing.assert_array_equal(loaded.faces, obj.mesh.faces)


def test_export_bytes_ignore_cached_normals(objects):
    # trimesh writes vertex normals when they happen to be cached; export_bytes must not
    mesh = objects[0].mesh
    fresh = trimesh.Trimesh(vertices=mesh.vertices.copy(), faces=mesh.faces.copy(), process=False)
    before = export_bytes(fresh)
    _ = fresh.vertex_normals
    assert export_bytes(fresh) == before == export_bytes(mesh)


# ----------------------------------------------------------------------------------------------
# Each object looks like what it names
# ----------------------------------------------------------------------------------------------

SMALL_AREA_M2 = 0.004  # a leg, wheel, rung or handle cut: under (6.3 cm)² [m²]
LEGGED = {"stool3": 3, "stool4": 4, "tripod": 3, "chair": 4, "table": 4, "bench": 4}


@pytest.mark.parametrize("category", sorted(LEGGED))
def test_legged_objects_stand_on_separate_small_legs(shape_objects, category):
    for mesh in shape_objects[category]:
        feet = regions_at_fraction(mesh, 0.05)
        assert len(feet) == LEGGED[category], [r.area for r in feet]
        assert all(r.area < SMALL_AREA_M2 and r.holes == 0 for r in feet)
        # legs stand apart: the feet are spread over most of the footprint
        centroids = np.array([r.centroid for r in feet])  # (n_legs, 2)
        distances = np.linalg.norm(centroids[:, None] - centroids[None], axis=-1)  # (n, n)
        gaps = distances[np.triu_indices(len(feet), 1)]
        assert gaps.min() > 0.2, gaps


@pytest.mark.parametrize("category", ["stool3", "stool4", "chair", "table", "bench"])
def test_seat_or_top_is_one_large_board_high_up(shape_objects, category):
    for mesh in shape_objects[category]:
        levels = board_levels(mesh)
        z_board, board = max(levels, key=total_area)
        assert len(board) == 1 and board[0].holes == 0
        assert board[0].area > 0.05  # a seat of at least ~22 × 22 cm [m²]
        assert z_board > 0.35 * mesh.bounds[1, 2]
        # under the board only legs and thin stretchers: much less material than the board
        below = [level for level in levels if level[0] < z_board - 0.05]
        assert below and all(total_area(level) < 0.5 * board[0].area for level in below)


def test_splayed_legs_spread_towards_the_floor(shape_objects):
    for category in ("stool3", "tripod"):
        for mesh in shape_objects[category]:
            low, high = regions_at_fraction(mesh, 0.05), regions_at_fraction(mesh, 0.25)
            assert len(low) == len(high) == 3
            radius_low = np.linalg.norm([r.centroid for r in low], axis=1).mean()
            radius_high = np.linalg.norm([r.centroid for r in high], axis=1).mean()
            assert radius_low > radius_high + 0.01, (category, radius_low, radius_high)


def test_tripod_is_tall_and_thin(shape_objects):
    for mesh in shape_objects["tripod"]:
        assert mesh.extents[2] >= 0.85
        assert mesh.volume < 0.1 * mesh.convex_hull.volume  # thin legs, mostly air


def test_chair_has_a_backrest_of_posts_slats_and_a_top_rail(shape_objects):
    for mesh in shape_objects["chair"]:
        z_seat = max(board_levels(mesh), key=total_area)[0]
        assert mesh.bounds[1, 2] > 1.6 * z_seat  # the back rises well above the seat
        back = regions_at_fraction(mesh, 0.75)  # between the seat and the top rail
        assert len(back) >= 3  # two posts and at least one slat
        assert all(r.area < SMALL_AREA_M2 for r in back)
        # all of them in one plane at the rear (+y) edge
        assert np.ptp([r.centroid[1] for r in back]) < 0.01
        assert min(r.centroid[1] for r in back) > 0.15
        top_rail = regions_at_fraction(mesh, 0.97)
        assert len(top_rail) == 1 and top_rail[0].extents[0] > 0.3 > top_rail[0].extents[1]


@pytest.mark.parametrize("category,max_fill", [("crate", 0.4), ("bucket", 0.35)])
def test_open_containers_have_a_cavity_and_thin_walls(shape_objects, category, max_fill):
    for mesh in shape_objects[category]:
        assert mesh.volume < max_fill * mesh.convex_hull.volume
        ring = regions_at_fraction(mesh, 0.3)
        assert len(ring) == 1 and ring[0].holes == 1
        outer_area = ring[0].extents.prod()
        assert ring[0].area < 0.3 * outer_area  # walls, not a solid block
        floor = regions_at(mesh, 0.005)
        assert len(floor) == 1 and floor[0].holes == 0  # closed at the bottom


def test_crate_has_a_hand_hole_in_each_short_wall(shape_objects):
    for mesh in shape_objects["crate"]:
        counts = [len(regions) for z, regions in board_levels(mesh) if z > 0.5 * mesh.extents[2]]
        # at the hand holes the wall ring is cut twice; above them it is whole again
        assert 2 in counts and counts[-1] == 1


def test_bucket_has_an_arched_handle_over_the_opening(shape_objects):
    for mesh in shape_objects["bucket"]:
        handle = regions_at_fraction(mesh, 0.85)
        assert len(handle) == 2 and all(r.area < SMALL_AREA_M2 for r in handle)
        # the two sides of the arch are on opposite sides of the opening
        assert handle[0].centroid[0] * handle[1].centroid[0] < 0
        apex = regions_at_fraction(mesh, 0.995)
        assert len(apex) == 1 and abs(apex[0].centroid[0]) < 0.03


def test_dustpan_is_a_low_pan_with_a_long_handle(shape_objects):
    for mesh in shape_objects["dustpan"]:
        plate = regions_at(mesh, 0.004)
        assert len(plate) == 1 and plate[0].area > 0.04  # the pan's floor
        assert mesh.extents[2] > 1.5 * plate[0].extents.max()  # the handle rises above the pan
        for fraction in (0.5, 0.85):
            handle = regions_at_fraction(mesh, fraction)
            assert len(handle) == 1 and handle[0].area < 0.002
        assert mesh.volume < 0.2 * mesh.convex_hull.volume


def test_keyboard_is_a_flat_case_with_a_grid_of_keys(shape_objects):
    for mesh in shape_objects["keyboard"]:
        length, depth, height = mesh.extents
        assert height < 0.05 and length > 2.5 * depth
        case = regions_at_fraction(mesh, 0.4)
        assert len(case) == 1 and case[0].area > 0.9 * length * depth
        keys = regions_at_fraction(mesh, 0.9)
        assert len(keys) >= 60
        assert np.median([r.area for r in keys]) < 0.001  # finger-sized caps
        assert max(r.extents[0] for r in keys) > 0.15  # the space bar


def test_shelf_has_two_side_panels_and_several_boards(shape_objects):
    for mesh in shape_objects["shelf"]:
        sides = regions_at_fraction(mesh, 0.02)  # below the raised lowest board
        assert len(sides) == 2
        assert abs(sides[0].centroid[0] - sides[1].centroid[0]) > 0.4
        assert all(r.extents[0] < 0.03 for r in sides)  # panels are thin
        boards = [z for z, regions in board_levels(mesh) if len(regions) == 1]
        assert len(boards) >= 3
        assert boards[0] < 0.12 and boards[-1] > 0.95 * mesh.extents[2]  # raised bottom, top board


def test_ladder_has_two_rails_and_rungs(shape_objects):
    for mesh in shape_objects["ladder"]:
        assert mesh.extents[2] > 2.5 * mesh.extents[0]
        assert len(regions_at_fraction(mesh, 0.05)) == 2
        rungs = runs([len(regions) == 1 for _, regions in scan(mesh, 0.0, 1.0)])
        assert rungs >= 3


def test_suitcase_has_a_body_on_wheels_and_a_carry_handle(shape_objects):
    for mesh in shape_objects["suitcase"]:
        wheels = regions_at_fraction(mesh, 0.03)
        assert len(wheels) == 4 and all(r.area < SMALL_AREA_M2 for r in wheels)
        body = regions_at_fraction(mesh, 0.5)
        assert len(body) == 1 and body[0].area > 0.07
        handle = regions_at_fraction(mesh, 0.98)
        assert len(handle) == 1 and handle[0].extents[1] < 0.05 and handle[0].extents[0] > 0.1


def test_step_stool_has_two_steps_on_four_feet(shape_objects):
    for mesh in shape_objects["step_stool"]:
        feet = regions_at_fraction(mesh, 0.03)
        assert len(feet) == 4 and all(r.area < SMALL_AREA_M2 for r in feet)
        depth = mesh.extents[1]
        upper = regions_at(mesh, mesh.bounds[1, 2] - 0.005)
        assert len(upper) == 1 and upper[0].extents[1] < 0.65 * depth  # the back half only
        assert upper[0].area > 0.05 and upper[0].centroid[1] > 0.05  # a tread, at the back
        height = mesh.extents[2]
        middle = [level for level in board_levels(mesh) if 0.3 * height < level[0] < 0.65 * height]
        _z_lower, lower = max(middle, key=total_area)
        assert len(lower) == 1 and lower[0].extents[1] > 0.9 * depth  # spans front to back

"""The embedded default object set: procedural large objects built by code (docs/spec.md §3).

Each category echoes the paper's real-world objects (stools, a tripod, a crate, a dustpan, a
keyboard) and ShapeNetSem's furniture (chairs, tables, benches, shelves). Every object is one
watertight, consistently wound, positive-volume solid: its parts (``trimesh.creation`` boxes,
cylinders, tori and convex hulls) are united with real booleans through manifold3d, so there are
no internal faces. Joined parts interpenetrate by ``OVERLAP_M`` so that no boolean sees two faces
merely touching.

Thin parts (legs, rungs, handles, rims, slats) are 1–5 cm thick, so a parallel-jaw gripper of
8.5 cm opening can grasp them; bodies are large (0.4–1.2 m), so that one arm alone can hardly
lift them — the point of a dual-arm dataset.

Frame: metres, z up, the object resting on the floor (lowest point at z = 0) and centred on its
bounding box in x and y. Ingestion later recentres and rescales (docs/spec.md §3).

Randomness: every proportion is drawn, in a fixed order, from the object's own generator
``default_rng(SeedSequence([seed, category_index, index]))`` (see ``shape_rng``); nothing reads the
global numpy RNG, so the same seed gives byte-identical meshes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import manifold3d
import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from trimesh.transformations import rotation_matrix, translation_matrix

# ----------------------------------------------------------------------------------------------
# Construction constants
# ----------------------------------------------------------------------------------------------

SECTIONS = 20  # facets around every cylinder or rod: round enough for grasping, few faces
TORUS_MAJOR_SECTIONS = 32  # facets along a torus' ring (bucket handle arc, before the cut)
TORUS_MINOR_SECTIONS = 12  # facets around a torus' tube
OVERLAP_M = 0.003  # [m] depth by which joined parts interpenetrate (no touching faces in booleans)
CUTTER_SIZE_M = 10.0  # [m] edge of the boxes used as half-spaces (the bucket handle's arc cut)
# trimesh boolean backend: manifold3d, exact and watertight
BOOLEAN_ENGINE: Literal["manifold"] = "manifold"
SIMPLIFY_TOLERANCE_M = 1e-5  # [m] the united solid is simplified to this tolerance, which collapses
#   the needle and sliver triangles booleans leave where parts meet (ingestion would drop them as
#   degenerate and break watertightness); 10 µm is far below any feature of these objects
NEEDLE_EDGE_M = 1e-6  # [m] vertices closer than this are merged after simplifying (edge collapse of
#   the needles manifold3d's simplify leaves where a part's edge meets another part's facet)
MIN_FACE_HEIGHT_M = 1e-7  # [m] every triangle's smallest height must exceed this: ten times the
#   ingestion's degenerate-face tolerance (IngestConfig.merge_tolerance_m)


# ----------------------------------------------------------------------------------------------
# Proportion ranges
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Span:
    """A closed interval a continuous proportion is drawn from uniformly (unit in the key name)."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class Count:
    """An inclusive integer interval a count is drawn from uniformly."""

    low: int
    high: int

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.low, self.high + 1))


Ranges = Mapping[str, Span | Count]


def draw_proportions(ranges: Ranges, rng: np.random.Generator) -> dict[str, float]:
    """Draw every proportion of ``ranges`` once, in its (fixed) insertion order.

    Returns
    -------
    dict name -> float (or int for a ``Count``), same keys and order as ``ranges``
    """
    return {name: span.draw(rng) for name, span in ranges.items()}


# Key suffixes: _m metres, _rad radians, _frac a dimensionless ratio, _count an integer.

STOOL3: Ranges = {
    "seat_radius_m": Span(0.15, 0.21),  # round seat
    "seat_thickness_m": Span(0.030, 0.050),
    "seat_height_m": Span(0.42, 0.70),  # floor to top of the seat (milking stool to bar stool)
    "leg_radius_m": Span(0.013, 0.020),  # round legs, 2.6–4 cm across
    "leg_joint_frac": Span(0.55, 0.75),  # seat-to-leg joint radius / seat radius
    "leg_splay_m": Span(0.04, 0.10),  # feet this much farther from the axis than the joints
    "rung_height_frac": Span(0.28, 0.42),  # rung height / seat height
    "rung_radius_m": Span(0.009, 0.012),  # rungs joining the legs (thinner than the legs)
}

STOOL4: Ranges = {
    "seat_width_m": Span(0.30, 0.42),  # x
    "seat_depth_m": Span(0.28, 0.40),  # y
    "seat_thickness_m": Span(0.025, 0.045),
    "seat_height_m": Span(0.42, 0.65),  # floor to top of the seat
    "leg_width_m": Span(0.030, 0.045),  # square legs
    "leg_inset_m": Span(0.010, 0.030),  # seat edge to the legs' outer faces
    "stretcher_height_frac": Span(0.20, 0.35),  # stretcher height / seat height
    "stretcher_thickness_m": Span(0.018, 0.026),  # square stretchers between the legs
}

TRIPOD: Ranges = {
    "height_m": Span(0.90, 1.20),  # floor to top of the head (surveying / camera tripod)
    "foot_radius_m": Span(0.30, 0.45),  # horizontal distance from the axis to each foot
    "leg_radius_m": Span(0.010, 0.016),
    "head_radius_m": Span(0.035, 0.050),  # the hub the legs hinge on
    "head_height_m": Span(0.040, 0.070),
    "column_radius_m": Span(0.011, 0.016),  # centre column hanging below the head
    "column_drop_frac": Span(0.30, 0.45),  # column length below the head / height
    "brace_radius_m": Span(0.006, 0.009),  # spreader struts from the column foot to the legs
}
TRIPOD_LEG_JOINT_FRAC = 0.6  # leg-to-head joint radius / head radius (legs hinge under the rim)
TRIPOD_BRACE_DROP_FRAC = 0.15  # braces slope down to the legs by this share of the column top

CRATE: Ranges = {
    "length_m": Span(0.45, 0.70),  # x
    "width_m": Span(0.30, 0.42),  # y
    "height_m": Span(0.24, 0.36),
    "wall_m": Span(0.012, 0.025),  # side-wall thickness: the rim is graspable
    "bottom_m": Span(0.012, 0.025),  # floor thickness
    "grip_length_m": Span(0.10, 0.14),  # hand-hole slot in each short wall, along y
    "grip_height_m": Span(0.030, 0.045),
    "grip_below_rim_m": Span(0.025, 0.045),  # rim to the top of the slot (the bar above it)
}

DUSTPAN: Ranges = {
    "pan_width_m": Span(0.26, 0.34),  # x, across the mouth
    "pan_depth_m": Span(0.20, 0.28),  # y, from the mouth (y = 0) to the back wall
    "back_height_m": Span(0.08, 0.12),
    "lip_height_m": Span(0.012, 0.020),  # side-wall height at the mouth
    "sheet_m": Span(0.008, 0.012),  # thickness of the floor, back and side walls
    "handle_length_m": Span(0.55, 0.80),  # upright (lobby) dustpan handle
    "handle_tilt_rad": Span(0.10, 0.35),  # handle lean from vertical, towards the back
    "handle_radius_m": Span(0.011, 0.016),
}

KEYBOARD: Ranges = {
    "length_m": Span(0.42, 0.48),  # x
    "depth_m": Span(0.13, 0.17),  # y
    "base_height_m": Span(0.016, 0.024),  # case thickness
    "key_height_m": Span(0.006, 0.010),  # keycap protrusion above the case
    "key_fill_frac": Span(0.72, 0.82),  # keycap width / key pitch
    "margin_m": Span(0.010, 0.018),  # case border around the key field
    "rows_count": Count(5, 6),
    "columns_count": Count(14, 16),
}
KEYBOARD_SPACEBAR_FRAC = 0.25  # the space bar spans the bottom row except this share at each end

CHAIR: Ranges = {
    "seat_width_m": Span(0.40, 0.48),  # x
    "seat_depth_m": Span(0.38, 0.46),  # y (the back is at +y)
    "seat_height_m": Span(0.42, 0.48),  # floor to top of the seat
    "seat_thickness_m": Span(0.025, 0.040),
    "leg_width_m": Span(0.030, 0.042),  # square legs; the rear ones rise into the back posts
    "leg_inset_m": Span(0.005, 0.020),  # seat edge to the legs' outer faces
    "back_height_m": Span(0.35, 0.48),  # seat top to the top of the backrest
    "rail_height_m": Span(0.06, 0.10),  # top rail of the backrest, vertical extent
    "rail_thickness_m": Span(0.018, 0.026),  # top rail and slats, along y
    "slat_width_m": Span(0.020, 0.030),  # vertical back slats, along x
    "slats_count": Count(2, 4),
    "stretcher_height_frac": Span(0.15, 0.28),  # H-stretcher height / seat height
    "stretcher_thickness_m": Span(0.016, 0.024),
}
CHAIR_SLAT_DEPTH_FRAC = 0.8  # slat thickness / top-rail thickness (slats sit inside the rail)

TABLE: Ranges = {
    "top_length_m": Span(0.55, 0.90),  # x
    "top_width_m": Span(0.40, 0.60),  # y
    "top_thickness_m": Span(0.020, 0.035),
    "height_m": Span(0.45, 0.75),  # coffee table to small dining table
    "leg_width_m": Span(0.035, 0.050),
    "leg_inset_m": Span(0.025, 0.060),  # top edge to the legs' outer faces
    "apron_height_m": Span(0.05, 0.09),  # boards under the top joining the legs
    "apron_thickness_m": Span(0.018, 0.025),
}

BENCH: Ranges = {
    "length_m": Span(0.90, 1.20),  # x
    "depth_m": Span(0.28, 0.38),  # y
    "seat_thickness_m": Span(0.030, 0.045),
    "height_m": Span(0.40, 0.48),  # floor to top of the seat
    "leg_width_m": Span(0.035, 0.050),
    "leg_inset_x_m": Span(0.05, 0.12),  # seat end to the legs (benches overhang their legs)
    "leg_inset_y_m": Span(0.015, 0.035),  # seat side to the legs' outer faces
    "stretcher_height_frac": Span(0.18, 0.30),  # stretcher height / seat height
    "stretcher_thickness_m": Span(0.020, 0.030),
}

SHELF: Ranges = {
    "height_m": Span(0.60, 1.10),
    "width_m": Span(0.45, 0.80),  # x, outside of the side panels
    "depth_m": Span(0.22, 0.32),  # y
    "panel_m": Span(0.016, 0.025),  # side panels and boards thickness
    "kick_m": Span(0.05, 0.08),  # floor to the underside of the lowest board
    "boards_count": Count(3, 5),  # including the top and the lowest board
}
SHELF_BOARD_SETBACK_M = 0.005  # [m] boards stand back this much from the panels' front and back

BUCKET: Ranges = {
    "top_radius_m": Span(0.13, 0.17),  # outer radius at the rim
    "bottom_frac": Span(0.75, 0.90),  # outer bottom radius / top radius (a tapered pail)
    "height_m": Span(0.25, 0.35),  # floor to rim
    "wall_m": Span(0.010, 0.015),
    "bottom_m": Span(0.010, 0.020),
    "handle_radius_m": Span(0.006, 0.010),  # wire handle tube radius (1.2–2 cm across)
    "pivot_drop_m": Span(0.020, 0.040),  # rim to the handle's pivots
    "handle_clearance_m": Span(0.008, 0.015),  # gap between the handle and the rim's outside
}
BUCKET_LUG_RADIUS_FRAC = 1.4  # pivot lug radius / handle tube radius

LADDER: Ranges = {
    "length_m": Span(1.00, 1.20),  # standing upright, z
    "width_m": Span(0.35, 0.45),  # x, outside of the rails
    "rail_width_m": Span(0.025, 0.035),  # x
    "rail_depth_m": Span(0.045, 0.065),  # y
    "rung_radius_m": Span(0.013, 0.018),
    "rung_pitch_m": Span(0.24, 0.28),  # spacing of rungs, the first one pitch above the floor
}

SUITCASE: Ranges = {
    "width_m": Span(0.40, 0.55),  # x
    "depth_m": Span(0.20, 0.28),  # y
    "body_height_m": Span(0.55, 0.75),
    "chamfer_m": Span(0.015, 0.030),  # bevel on the body's edges
    "wheel_radius_m": Span(0.025, 0.035),  # four castor wheels at the bottom corners
    "wheel_width_m": Span(0.018, 0.026),
    "handle_span_m": Span(0.12, 0.16),  # distance between the carry handle's posts
    "handle_clearance_m": Span(0.030, 0.040),  # body top to the underside of the grip
    "grip_radius_m": Span(0.011, 0.015),
    "post_width_m": Span(0.020, 0.028),  # handle posts along x
}
SUITCASE_BODY_LIFT_FRAC = 1.5  # body bottom height / wheel radius (wheels half housed)
SUITCASE_WHEEL_SIDE_M = 0.01  # [m] wheel outer face to the body's side

STEP_STOOL: Ranges = {
    "width_m": Span(0.38, 0.50),  # x, outside of the side panels
    "depth_m": Span(0.36, 0.46),  # y, front (y = 0) to back
    "step1_height_m": Span(0.20, 0.25),  # floor to top of the lower tread
    "step2_height_m": Span(0.40, 0.50),  # floor to top of the upper tread
    "tread_m": Span(0.020, 0.030),  # treads and riser thickness
    "panel_m": Span(0.018, 0.025),  # L-shaped side panels
    "foot_m": Span(0.05, 0.07),  # along y, each foot left by the arch cut-out
    "arch_height_m": Span(0.06, 0.10),  # cut-out under each side panel
}
STEP_STOOL_OVERHANG_M = 0.008  # [m] treads overhang the side panels and the front


# ----------------------------------------------------------------------------------------------
# Primitives and assembly
# ----------------------------------------------------------------------------------------------


class ProceduralGeometryError(RuntimeError):
    """A generated object is not one watertight positive-volume solid (a bug in its builder)."""


Vec3 = tuple[float, float, float]


def _box(extents: Vec3, center: Vec3) -> trimesh.Trimesh:
    """Axis-aligned box, extents (3,) [m] centred at center (3,) [m]."""
    return trimesh.creation.box(extents=extents, transform=translation_matrix(center))


def _box_between(lo: Vec3, hi: Vec3) -> trimesh.Trimesh:
    """Axis-aligned box spanning the corners lo (3,) and hi (3,) [m]."""
    lo_arr, hi_arr = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return _box(tuple(hi_arr - lo_arr), tuple((hi_arr + lo_arr) / 2.0))


def _rod(start: np.ndarray, end: np.ndarray, radius: float) -> trimesh.Trimesh:
    """Cylinder of radius [m] whose axis runs from start (3,) to end (3,) [m]."""
    segment = np.array([start, end], dtype=np.float64)  # (2, 3)
    return trimesh.creation.cylinder(radius=radius, sections=SECTIONS, segment=segment)


def _disc(radius: float, z_bottom: float, z_top: float) -> trimesh.Trimesh:
    """Vertical cylinder of radius [m] on the z axis, from z_bottom to z_top [m]."""
    return _rod(np.array([0.0, 0.0, z_bottom]), np.array([0.0, 0.0, z_top]), radius)


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex solid spanned by points (n, 3) [m] (prisms, wedges, frusta, chamfered boxes)."""
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))


def _circle(radius: float, z: float) -> np.ndarray:
    """(SECTIONS, 3) points on a horizontal circle of radius [m] around the z axis at height z."""
    angle = np.linspace(0.0, 2.0 * np.pi, SECTIONS, endpoint=False)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), np.full(SECTIONS, z)])


def _frustum(
    radius_bottom: float, radius_top: float, z_bottom: float, z_top: float
) -> trimesh.Trimesh:
    """Truncated cone around the z axis, from z_bottom to z_top [m]."""
    return _hull(np.vstack([_circle(radius_bottom, z_bottom), _circle(radius_top, z_top)]))


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(parts, engine=BOOLEAN_ENGINE)


def _difference(body: trimesh.Trimesh, cutters: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.difference([body, *cutters], engine=BOOLEAN_ENGINE)


def _half_space_above(z: float) -> trimesh.Trimesh:
    """A huge box standing for the half-space above height z [m]."""
    return _box((CUTTER_SIZE_M,) * 3, (0.0, 0.0, z + CUTTER_SIZE_M / 2.0))


def _oblique_leg(foot: np.ndarray, joint: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A splayed leg standing flat on the floor: the hull of a horizontal circle of radius [m]
    around foot (3,) at z = 0 and one around joint (3,) [m]; every horizontal cut is a circle."""
    return _hull(
        np.vstack(
            [
                _circle(radius, 0.0) + np.array([foot[0], foot[1], 0.0]),
                _circle(radius, joint[2]) + np.array([joint[0], joint[1], 0.0]),
            ]
        )
    )


def _simplified(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The solid simplified by manifold3d to SIMPLIFY_TOLERANCE_M (collapses needles, slivers)."""
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float64),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint64),
        )
    )
    simple = solid.simplify(SIMPLIFY_TOLERANCE_M).to_mesh64()
    vertices = np.asarray(simple.vert_properties, dtype=np.float64)[:, :3]  # (n, 3)
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(simple.tri_verts), process=False)


def _collapse_needles(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge vertices closer than NEEDLE_EDGE_M (each cluster to its lowest index) and drop the
    triangles that become degenerate: an edge collapse of every needle triangle."""
    pairs = cKDTree(mesh.vertices).query_pairs(NEEDLE_EDGE_M, output_type="ndarray")  # (k, 2)
    if len(pairs) == 0:
        return mesh
    n_vertices = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_vertices,) * 2)
    _, cluster = connected_components(graph, directed=False)  # (n_vertices,)
    representative = np.full(cluster.max() + 1, n_vertices)
    np.minimum.at(representative, cluster, np.arange(n_vertices))
    faces = representative[cluster][mesh.faces]  # (n_faces, 3)
    kept = (faces != np.roll(faces, 1, axis=1)).all(axis=1)  # (n_faces,) no repeated corner
    collapsed = trimesh.Trimesh(vertices=mesh.vertices, faces=faces[kept], process=False)
    collapsed.remove_unreferenced_vertices()
    return collapsed


def _min_face_height(mesh: trimesh.Trimesh) -> float:
    """Smallest triangle height of the mesh [m]: twice the area over the longest edge."""
    triangles = mesh.triangles  # (n_faces, 3, 3)
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2)  # (n_faces, 3)
    return float((2.0 * mesh.area_faces / edges.max(axis=1)).min())


def _finish(mesh: trimesh.Trimesh, category: str) -> trimesh.Trimesh:
    """Simplify the solid, rest it on z = 0, centre its bounding box in x, y, and check it.

    The lowest point is exactly 0 (float32 rounding keeps 0 exact).

    Raises
    ------
    ProceduralGeometryError
      if the result is not a single watertight, consistently wound, positive-volume body
      without degenerate triangles
    """
    mesh = _collapse_needles(_simplified(mesh))
    lower, upper = mesh.bounds
    offset = np.array([-(lower[0] + upper[0]) / 2.0, -(lower[1] + upper[1]) / 2.0, -lower[2]])
    # vertices rounded to float32, the precision trimesh hands manifold3d and writes into PLY,
    # so the mesh in memory is exactly the mesh export_bytes writes
    vertices = (mesh.vertices + offset).astype(np.float32).astype(np.float64)  # (n, 3)
    mesh = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, process=False)
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        raise ProceduralGeometryError(f"{category}: result is not closed or not consistently wound")
    if not mesh.volume > 0.0:
        raise ProceduralGeometryError(f"{category}: non-positive volume {mesh.volume:.3g} m^3")
    if mesh.body_count != 1:
        raise ProceduralGeometryError(f"{category}: {mesh.body_count} separate bodies, expected 1")
    min_height = _min_face_height(mesh)
    if min_height < MIN_FACE_HEIGHT_M:
        raise ProceduralGeometryError(f"{category}: a sliver triangle {min_height:.2g} m high")
    return mesh


def _four_legs(half_x: float, half_y: float, width: float, z_top: float) -> list[trimesh.Trimesh]:
    """Four square vertical legs of width [m], centred at (±half_x, ±half_y), from 0 to z_top."""
    return [
        _box((width, width, z_top), (sx * half_x, sy * half_y, z_top / 2.0))
        for sx in (-1.0, 1.0)
        for sy in (-1.0, 1.0)
    ]


def _rails_between_legs(
    half_x: float, half_y: float, z_center: float, size: tuple[float, float], axes: str
) -> list[trimesh.Trimesh]:
    """Rails joining the centres of legs at (±half_x, ±half_y), at height z_center [m].

    size : (thickness, height) of each rail [m]
    axes : "x" gives the front and back rails (along x), "y" the side rails, "xy" both.
    Rail ends stop at the legs' axes, so they are buried in the legs.
    """
    thickness, height = size
    rails = []
    if "x" in axes:
        rails += [
            _box((2.0 * half_x, thickness, height), (0.0, sy * half_y, z_center))
            for sy in (-1.0, 1.0)
        ]
    if "y" in axes:
        rails += [
            _box((thickness, 2.0 * half_y, height), (sx * half_x, 0.0, z_center))
            for sx in (-1.0, 1.0)
        ]
    return rails


def _splayed_leg_axis(
    angle: float, radius_foot: float, radius_joint: float, z_joint: float
) -> Callable[[float], np.ndarray]:
    """The axis of a splayed leg at polar angle [rad]: height z [m] -> point (3,) [m].

    The axis is at radius_foot from the z axis on the floor and at radius_joint at z_joint.
    """
    direction = np.array([np.cos(angle), np.sin(angle), 0.0])

    def point(z: float) -> np.ndarray:
        radius = radius_foot + (radius_joint - radius_foot) * z / z_joint
        return radius * direction + np.array([0.0, 0.0, z])

    return point


# ----------------------------------------------------------------------------------------------
# Builders: one per category, each (rng) -> raw solid (before _finish)
# ----------------------------------------------------------------------------------------------


def build_stool3(rng: np.random.Generator) -> trimesh.Trimesh:
    """Three-legged round stool: a disc seat on three splayed round legs joined by three rungs."""
    p = draw_proportions(STOOL3, rng)
    seat_bottom = p["seat_height_m"] - p["seat_thickness_m"]
    seat = _disc(p["seat_radius_m"], seat_bottom, p["seat_height_m"])
    radius_joint = p["leg_joint_frac"] * p["seat_radius_m"]
    z_joint = seat_bottom + OVERLAP_M
    legs = [
        _splayed_leg_axis(
            2.0 * np.pi * k / 3.0, radius_joint + p["leg_splay_m"], radius_joint, z_joint
        )
        for k in range(3)
    ]
    parts = [seat]
    parts += [_oblique_leg(leg(0.0), leg(z_joint), p["leg_radius_m"]) for leg in legs]
    z_rung = p["rung_height_frac"] * p["seat_height_m"]
    parts += [
        _rod(legs[k](z_rung), legs[(k + 1) % 3](z_rung), p["rung_radius_m"]) for k in range(3)
    ]
    return _union(parts)


def build_stool4(rng: np.random.Generator) -> trimesh.Trimesh:
    """Four-legged square stool: a board seat on four square legs braced by four stretchers."""
    p = draw_proportions(STOOL4, rng)
    seat_t, leg_w = p["seat_thickness_m"], p["leg_width_m"]
    seat_bottom = p["seat_height_m"] - seat_t
    seat = _box(
        (p["seat_width_m"], p["seat_depth_m"], seat_t), (0.0, 0.0, seat_bottom + seat_t / 2.0)
    )
    half_x = p["seat_width_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    half_y = p["seat_depth_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    z_stretcher = p["stretcher_height_frac"] * p["seat_height_m"]
    stretcher = (p["stretcher_thickness_m"], p["stretcher_thickness_m"])
    parts = [seat, *_four_legs(half_x, half_y, leg_w, seat_bottom + OVERLAP_M)]
    parts += _rails_between_legs(half_x, half_y, z_stretcher, stretcher, "x")
    # side stretchers a little higher, as mortised stools have them
    z_side = z_stretcher + 1.5 * stretcher[0]
    parts += _rails_between_legs(half_x, half_y, z_side, stretcher, "y")
    return _union(parts)


def build_tripod(rng: np.random.Generator) -> trimesh.Trimesh:
    """Tripod: three long splayed legs hinged on a cylindrical head, a centre column hanging
    below the head, and three spreader braces from the column's foot to the legs."""
    p = draw_proportions(TRIPOD, rng)
    head_bottom = p["height_m"] - p["head_height_m"]
    head = _disc(p["head_radius_m"], head_bottom, p["height_m"])
    z_joint = head_bottom + OVERLAP_M
    radius_joint = TRIPOD_LEG_JOINT_FRAC * p["head_radius_m"]
    legs = [
        _splayed_leg_axis(2.0 * np.pi * k / 3.0, p["foot_radius_m"], radius_joint, z_joint)
        for k in range(3)
    ]
    column_bottom = head_bottom - p["column_drop_frac"] * p["height_m"]
    column = _disc(p["column_radius_m"], column_bottom, z_joint)
    brace_foot = column_bottom - TRIPOD_BRACE_DROP_FRAC * (p["height_m"] - column_bottom)
    brace_start = np.array([0.0, 0.0, column_bottom + p["brace_radius_m"]])
    parts = [head, column]
    parts += [_oblique_leg(leg(0.0), leg(z_joint), p["leg_radius_m"]) for leg in legs]
    parts += [_rod(brace_start, leg(brace_foot), p["brace_radius_m"]) for leg in legs]
    return _union(parts)


def build_crate(rng: np.random.Generator) -> trimesh.Trimesh:
    """Open-top storage crate: a thick-walled box with a rounded hand-hole in each short wall."""
    p = draw_proportions(CRATE, rng)
    length, width, height, wall = p["length_m"], p["width_m"], p["height_m"], p["wall_m"]
    outer = _box((length, width, height), (0.0, 0.0, height / 2.0))
    cavity = _box_between(
        (-length / 2.0 + wall, -width / 2.0 + wall, p["bottom_m"]),
        (length / 2.0 - wall, width / 2.0 - wall, height + 1.0),
    )
    slot_h = p["grip_height_m"]
    slot_z = height - p["grip_below_rim_m"] - slot_h / 2.0
    straight = p["grip_length_m"] - slot_h  # the slot is a stadium: a box with round ends
    cutters = []
    for sx in (-1.0, 1.0):
        x_in, x_out = sx * (length / 2.0 - 2.0 * wall), sx * (length / 2.0 + wall)
        cutters.append(_box((3.0 * wall, straight, slot_h), (sx * length / 2.0, 0.0, slot_z)))
        cutters += [
            _rod(
                np.array([x_in, sy * straight / 2.0, slot_z]),
                np.array([x_out, sy * straight / 2.0, slot_z]),
                slot_h / 2.0,
            )
            for sy in (-1.0, 1.0)
        ]
    return _difference(outer, [cavity, *cutters])


def build_dustpan(rng: np.random.Generator) -> trimesh.Trimesh:
    """Upright dustpan: a floor plate, a back wall, two tapered side walls and a long handle
    rising from a socket on the back wall."""
    p = draw_proportions(DUSTPAN, rng)
    half_w, depth, sheet = p["pan_width_m"] / 2.0, p["pan_depth_m"], p["sheet_m"]
    back_h, handle_r = p["back_height_m"], p["handle_radius_m"]
    floor = _box_between((-half_w, 0.0, 0.0), (half_w, depth, sheet))
    back = _box_between((-half_w, depth - sheet, 0.0), (half_w, depth, back_h))
    profile = [(0.0, 0.0), (0.0, p["lip_height_m"]), (depth, back_h), (depth, 0.0)]  # (y, z)
    sides = [
        _hull(np.array([(x, y, z) for x in xs for y, z in profile]))
        for xs in ((-half_w, -half_w + sheet), (half_w - sheet, half_w))
    ]
    socket_center = np.array([0.0, depth - sheet / 2.0, back_h - 1.5 * handle_r])
    socket = _box((4.0 * handle_r, 3.0 * handle_r, 4.0 * handle_r), tuple(socket_center))
    lean = np.array([0.0, np.sin(p["handle_tilt_rad"]), np.cos(p["handle_tilt_rad"])])
    handle = _rod(socket_center, socket_center + p["handle_length_m"] * lean, handle_r)
    return _union([floor, back, *sides, socket, handle])


def build_keyboard(rng: np.random.Generator) -> trimesh.Trimesh:
    """Computer keyboard: a flat case with a grid of keycaps and a wide space bar."""
    p = draw_proportions(KEYBOARD, rng)
    length, depth, base_h, margin = p["length_m"], p["depth_m"], p["base_height_m"], p["margin_m"]
    rows, columns = int(p["rows_count"]), int(p["columns_count"])
    case = _box((length, depth, base_h), (0.0, 0.0, base_h / 2.0))
    pitch_x = (length - 2.0 * margin) / columns
    pitch_y = (depth - 2.0 * margin) / rows
    key_z = base_h + (p["key_height_m"] - OVERLAP_M) / 2.0  # keycaps sink OVERLAP_M into the case
    key_size = (
        p["key_fill_frac"] * pitch_x,
        p["key_fill_frac"] * pitch_y,
        p["key_height_m"] + OVERLAP_M,
    )

    def key_center(row: int, column: float) -> Vec3:
        x = -length / 2.0 + margin + (column + 0.5) * pitch_x
        y = -depth / 2.0 + margin + (row + 0.5) * pitch_y
        return (x, y, key_z)

    keys = [
        _box(key_size, key_center(row, column))
        for row in range(1, rows)
        for column in range(columns)
    ]
    bar_start = round(KEYBOARD_SPACEBAR_FRAC * columns)
    bar_end = columns - bar_start  # exclusive
    keys += [
        _box(key_size, key_center(0, column))
        for column in (*range(bar_start), *range(bar_end, columns))
    ]
    bar_size = ((bar_end - bar_start - 1) * pitch_x + key_size[0], key_size[1], key_size[2])
    keys.append(_box(bar_size, key_center(0, (bar_start + bar_end - 1) / 2.0)))
    return _union([case, *keys])


def build_chair(rng: np.random.Generator) -> trimesh.Trimesh:
    """Side chair: a board seat, four legs (the rear ones rising into the back posts), a top
    rail and vertical slats forming the backrest, and an H-stretcher between the legs."""
    p = draw_proportions(CHAIR, rng)
    seat_top, seat_t, leg_w = p["seat_height_m"], p["seat_thickness_m"], p["leg_width_m"]
    rail_t = p["rail_thickness_m"]
    seat_bottom = seat_top - seat_t
    seat = _box(
        (p["seat_width_m"], p["seat_depth_m"], seat_t), (0.0, 0.0, seat_bottom + seat_t / 2.0)
    )
    half_x = p["seat_width_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    half_y = p["seat_depth_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    back_top = seat_top + p["back_height_m"]
    leg_top = seat_bottom + OVERLAP_M
    front_legs = [
        _box_between(
            (sx * half_x - leg_w / 2.0, -half_y - leg_w / 2.0, 0.0),
            (sx * half_x + leg_w / 2.0, -half_y + leg_w / 2.0, leg_top),
        )
        for sx in (-1.0, 1.0)
    ]
    rear_posts = [
        _box_between(
            (sx * half_x - leg_w / 2.0, half_y - leg_w / 2.0, 0.0),
            (sx * half_x + leg_w / 2.0, half_y + leg_w / 2.0, back_top),
        )
        for sx in (-1.0, 1.0)
    ]
    rail_bottom = back_top - p["rail_height_m"]
    top_rail = _box_between(
        (-half_x, half_y - rail_t / 2.0, rail_bottom), (half_x, half_y + rail_t / 2.0, back_top)
    )
    slat_x = np.linspace(-half_x, half_x, int(p["slats_count"]) + 2)[1:-1]  # between the posts
    slat_t = CHAIR_SLAT_DEPTH_FRAC * rail_t
    slats = [
        _box_between(
            (x - p["slat_width_m"] / 2.0, half_y - slat_t / 2.0, seat_top - OVERLAP_M),
            (x + p["slat_width_m"] / 2.0, half_y + slat_t / 2.0, rail_bottom + OVERLAP_M),
        )
        for x in slat_x
    ]
    z_stretcher = p["stretcher_height_frac"] * seat_top
    thickness = p["stretcher_thickness_m"]
    side_stretchers = _rails_between_legs(half_x, half_y, z_stretcher, (thickness,) * 2, "y")
    cross_stretcher = _box((2.0 * half_x, thickness, thickness), (0.0, 0.0, z_stretcher))
    return _union(
        [seat, *front_legs, *rear_posts, top_rail, *slats, *side_stretchers, cross_stretcher]
    )


def build_table(rng: np.random.Generator) -> trimesh.Trimesh:
    """Small table: a rectangular top on four square legs joined by aprons under the top."""
    p = draw_proportions(TABLE, rng)
    top_t, leg_w = p["top_thickness_m"], p["leg_width_m"]
    top_bottom = p["height_m"] - top_t
    top = _box((p["top_length_m"], p["top_width_m"], top_t), (0.0, 0.0, top_bottom + top_t / 2.0))
    half_x = p["top_length_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    half_y = p["top_width_m"] / 2.0 - p["leg_inset_m"] - leg_w / 2.0
    apron_z = top_bottom - (p["apron_height_m"] - OVERLAP_M) / 2.0  # tops buried in the top
    apron_size = (p["apron_thickness_m"], p["apron_height_m"] + OVERLAP_M)
    aprons = _rails_between_legs(half_x, half_y, apron_z, apron_size, "xy")
    legs = _four_legs(half_x, half_y, leg_w, top_bottom + OVERLAP_M)
    return _union([top, *legs, *aprons])


def build_bench(rng: np.random.Generator) -> trimesh.Trimesh:
    """Backless bench: a long board seat on four legs, end stretchers and a centre stretcher."""
    p = draw_proportions(BENCH, rng)
    seat_t, leg_w = p["seat_thickness_m"], p["leg_width_m"]
    seat_bottom = p["height_m"] - seat_t
    seat = _box((p["length_m"], p["depth_m"], seat_t), (0.0, 0.0, seat_bottom + seat_t / 2.0))
    half_x = p["length_m"] / 2.0 - p["leg_inset_x_m"] - leg_w / 2.0
    half_y = p["depth_m"] / 2.0 - p["leg_inset_y_m"] - leg_w / 2.0
    z_stretcher = p["stretcher_height_frac"] * p["height_m"]
    thickness = p["stretcher_thickness_m"]
    end_stretchers = _rails_between_legs(half_x, half_y, z_stretcher, (thickness,) * 2, "y")
    long_stretcher = _box((2.0 * half_x, thickness, thickness), (0.0, 0.0, z_stretcher))
    legs = _four_legs(half_x, half_y, leg_w, seat_bottom + OVERLAP_M)
    return _union([seat, *legs, *end_stretchers, long_stretcher])


def build_shelf(rng: np.random.Generator) -> trimesh.Trimesh:
    """Open bookshelf: two side panels and several boards, the lowest one raised on a kick."""
    p = draw_proportions(SHELF, rng)
    height, panel = p["height_m"], p["panel_m"]
    half_w, half_d = p["width_m"] / 2.0, p["depth_m"] / 2.0
    panels = [
        _box_between((-half_w, -half_d, 0.0), (-half_w + panel, half_d, height)),
        _box_between((half_w - panel, -half_d, 0.0), (half_w, half_d, height)),
    ]
    board_bottoms = np.linspace(p["kick_m"], height - panel, int(p["boards_count"]))
    board_half_x = half_w - panel + OVERLAP_M  # boards sink OVERLAP_M into the panels
    board_half_y = half_d - SHELF_BOARD_SETBACK_M
    boards = [
        _box_between((-board_half_x, -board_half_y, z), (board_half_x, board_half_y, z + panel))
        for z in board_bottoms
    ]
    return _union([*panels, *boards])


def build_bucket(rng: np.random.Generator) -> trimesh.Trimesh:
    """Pail: a tapered open cylinder with wall thickness and a bottom, and an arched wire handle
    on two pivot lugs below the rim, clearing the rim."""
    p = draw_proportions(BUCKET, rng)
    r_top, height, wall = p["top_radius_m"], p["height_m"], p["wall_m"]
    r_bottom = p["bottom_frac"] * r_top
    slope = (r_top - r_bottom) / height  # d(radius)/dz of the walls

    def r_outer(z: float) -> float:
        return r_bottom + slope * z

    shell = _frustum(r_bottom, r_top, 0.0, height)
    z_cavity = (p["bottom_m"], height + 1.0)  # the cavity pokes through the rim: the pail is open
    cavity = _frustum(r_outer(z_cavity[0]) - wall, r_outer(z_cavity[1]) - wall, *z_cavity)
    pail = _difference(shell, [cavity])

    tube, z_pivot = p["handle_radius_m"], height - p["pivot_drop_m"]
    # the arc's axis passes the rim handle_clearance_m outside it
    arc_radius = float(np.hypot(r_top + tube + p["handle_clearance_m"], p["pivot_drop_m"]))
    ring = trimesh.creation.torus(
        major_radius=arc_radius,
        minor_radius=tube,
        major_sections=TORUS_MAJOR_SECTIONS,
        minor_sections=TORUS_MINOR_SECTIONS,
    )
    upright = translation_matrix([0.0, 0.0, z_pivot]) @ rotation_matrix(np.pi / 2.0, [1, 0, 0])
    ring.apply_transform(upright)  # the ring now stands in the xz plane
    arc = trimesh.boolean.intersection([ring, _half_space_above(z_pivot)], engine=BOOLEAN_ENGINE)
    lug_radius = BUCKET_LUG_RADIUS_FRAC * tube
    lugs = [
        _rod(
            np.array([sx * (r_outer(z_pivot) - wall / 2.0), 0.0, z_pivot]),
            np.array([sx * (arc_radius + tube), 0.0, z_pivot]),
            lug_radius,
        )
        for sx in (-1.0, 1.0)
    ]
    return _union([pail, arc, *lugs])


def build_ladder(rng: np.random.Generator) -> trimesh.Trimesh:
    """Straight ladder, standing: two rectangular rails and round rungs at a regular pitch."""
    p = draw_proportions(LADDER, rng)
    length, half_w = p["length_m"], p["width_m"] / 2.0
    rail_w, pitch = p["rail_width_m"], p["rung_pitch_m"]
    rails = [
        _box((rail_w, p["rail_depth_m"], length), (sx * (half_w - rail_w / 2.0), 0.0, length / 2.0))
        for sx in (-1.0, 1.0)
    ]
    rung_z = np.arange(pitch, length - pitch / 2.0, pitch)  # no rung closer than pitch/2 to the top
    rung_end = half_w - rail_w / 3.0  # rungs end inside the rails, not through them
    rungs = [
        _rod(np.array([-rung_end, 0.0, z]), np.array([rung_end, 0.0, z]), p["rung_radius_m"])
        for z in rung_z
    ]
    return _union([*rails, *rungs])


def build_suitcase(rng: np.random.Generator) -> trimesh.Trimesh:
    """Upright suitcase: a chamfered box body on four wheels with a carry handle on top."""
    p = draw_proportions(SUITCASE, rng)
    width, depth, body_h, chamfer = p["width_m"], p["depth_m"], p["body_height_m"], p["chamfer_m"]
    wheel_r, wheel_w, grip_r = p["wheel_radius_m"], p["wheel_width_m"], p["grip_radius_m"]
    body_bottom = SUITCASE_BODY_LIFT_FRAC * wheel_r
    body_top = body_bottom + body_h
    body_center = (0.0, 0.0, (body_bottom + body_top) / 2.0)
    # a box with bevelled edges: the hull of three boxes, each shrunk by the chamfer in two axes
    shrunk = [
        (width - 2.0 * chamfer, depth - 2.0 * chamfer, body_h),
        (width, depth - 2.0 * chamfer, body_h - 2.0 * chamfer),
        (width - 2.0 * chamfer, depth, body_h - 2.0 * chamfer),
    ]
    body = _hull(np.vstack([_box(extents, body_center).vertices for extents in shrunk]))
    wheel_x = width / 2.0 - SUITCASE_WHEEL_SIDE_M - wheel_w / 2.0
    wheel_y = depth / 2.0 - wheel_r - chamfer
    wheels = [
        _rod(
            np.array([sx * wheel_x - wheel_w / 2.0, sy * wheel_y, wheel_r]),
            np.array([sx * wheel_x + wheel_w / 2.0, sy * wheel_y, wheel_r]),
            wheel_r,
        )
        for sx in (-1.0, 1.0)
        for sy in (-1.0, 1.0)
    ]
    grip_z = body_top + p["handle_clearance_m"] + grip_r
    half_span, half_post = p["handle_span_m"] / 2.0, p["post_width_m"] / 2.0
    post_half_depth = grip_r + OVERLAP_M  # the posts are deeper than the grip, which ends inside
    posts = [
        _box_between(
            (sx * half_span - half_post, -post_half_depth, body_top - OVERLAP_M),
            (sx * half_span + half_post, post_half_depth, grip_z + grip_r + OVERLAP_M),
        )
        for sx in (-1.0, 1.0)
    ]
    grip = _rod(np.array([-half_span, 0.0, grip_z]), np.array([half_span, 0.0, grip_z]), grip_r)
    return _union([body, *wheels, *posts, grip])


def build_step_stool(rng: np.random.Generator) -> trimesh.Trimesh:
    """Two-step stool: L-shaped side panels with an arch cut-out (four feet), a lower and an
    upper tread, and a riser between them."""
    p = draw_proportions(STEP_STOOL, rng)
    half_w, depth, tread, panel = p["width_m"] / 2.0, p["depth_m"], p["tread_m"], p["panel_m"]
    h1, h2, overhang = p["step1_height_m"], p["step2_height_m"], STEP_STOOL_OVERHANG_M
    y_mid = depth / 2.0  # the upper step covers the back half
    panels = []
    for sx in (-1.0, 1.0):
        x_lo, x_hi = sorted((sx * half_w, sx * (half_w - panel)))
        panels.append(_box_between((x_lo, 0.0, 0.0), (x_hi, depth, h1 - tread + OVERLAP_M)))
        panels.append(_box_between((x_lo, y_mid, 0.0), (x_hi, depth, h2 - tread + OVERLAP_M)))
    x_tread = half_w + overhang
    # tread, riser and panel faces are staggered by fractions of a tread so none are coplanar
    tread1 = _box_between((-x_tread, -overhang, h1 - tread), (x_tread, y_mid + 0.4 * tread, h1))
    tread2 = _box_between((-x_tread, y_mid - overhang, h2 - tread), (x_tread, depth + overhang, h2))
    x_riser = half_w - panel / 2.0  # the riser ends halfway into the panels
    riser = _box_between(
        (-x_riser, y_mid - 0.25 * tread, h1 - OVERLAP_M),
        (x_riser, y_mid + 0.75 * tread, h2 - tread + OVERLAP_M),
    )
    arch = _box_between(
        (-x_tread - 1.0, p["foot_m"], -1.0),
        (x_tread + 1.0, depth - p["foot_m"], p["arch_height_m"]),
    )
    return _difference(_union([*panels, tread1, tread2, riser]), [arch])


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------

# Append only: a category's position is part of its objects' seeds (shape_rng).
_BUILDERS: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "stool3": build_stool3,
    "stool4": build_stool4,
    "tripod": build_tripod,
    "crate": build_crate,
    "dustpan": build_dustpan,
    "keyboard": build_keyboard,
    "chair": build_chair,
    "table": build_table,
    "bench": build_bench,
    "shelf": build_shelf,
    "bucket": build_bucket,
    "ladder": build_ladder,
    "suitcase": build_suitcase,
    "step_stool": build_step_stool,
}

CATEGORIES: tuple[str, ...] = tuple(_BUILDERS)  # built-in categories, in seed order


@dataclass(frozen=True)
class ProceduralObject:
    """One built-in object.

    name : str — category and index, e.g. ``"stool4_01"``; stable for a given seed
    category : str — one of ``CATEGORIES``
    mesh : trimesh.Trimesh — watertight solid, z-up, resting on z = 0 [m]
    """

    name: str
    category: str
    mesh: trimesh.Trimesh


def make_object(category: str, rng: np.random.Generator) -> trimesh.Trimesh:
    """Build one object of ``category`` with proportions drawn from ``rng``.

    Returns
    -------
    mesh : trimesh.Trimesh — one watertight, consistently wound, positive-volume solid [m],
      z-up, lowest point at z = 0, bounding box centred on the z axis

    Raises
    ------
    ValueError
      for an unknown category
    ProceduralGeometryError
      if the builder produced something other than one solid (a bug)
    """
    try:
        builder = _BUILDERS[category]
    except KeyError:
        known = ", ".join(CATEGORIES)
        raise ValueError(f"unknown procedural category {category!r}; known: {known}") from None
    return _finish(builder(rng), category)


def shape_rng(seed: int, category: str, index: int) -> np.random.Generator:
    """The generator of object ``index`` of ``category``.

    ``default_rng(SeedSequence([seed, category_index, index]))``, category_index being the
    category's position in ``CATEGORIES``.
    """
    return np.random.default_rng(np.random.SeedSequence([seed, CATEGORIES.index(category), index]))


def object_name(category: str, index: int) -> str:
    """Stable name of object ``index`` (0-based, the same index as in its seed): ``"chair_00"``."""
    return f"{category}_{index:02d}"


def builtin_objects(per_category: int = 2, seed: int = 0) -> list[ProceduralObject]:
    """The embedded default set: ``per_category`` objects of every category.

    Returns
    -------
    list of ProceduralObject, ``per_category * len(CATEGORIES)`` long, ordered by category (in
    ``CATEGORIES`` order) then index
    """
    if per_category < 0:
        raise ValueError(f"per_category must be >= 0, got {per_category}")
    return [
        ProceduralObject(
            name=object_name(category, index),
            category=category,
            mesh=make_object(category, shape_rng(seed, category, index)),
        )
        for category in CATEGORIES
        for index in range(per_category)
    ]


def export_bytes(mesh: trimesh.Trimesh) -> bytes:
    """Deterministic binary little-endian PLY of the mesh's vertices and faces.

    trimesh writes PLY vertices as float32; the meshes of this module are float32-exact (see
    ``_finish``), so loading the bytes back gives exactly their vertices and faces.

    Vertex normals and attributes are excluded explicitly: trimesh would otherwise write vertex
    normals only when they happen to be cached, so equal meshes could export different bytes.
    """
    data = mesh.export(
        file_type="ply", encoding="binary", vertex_normal=False, include_attributes=False
    )
    assert isinstance(data, bytes)  # trimesh returns bytes for a binary PLY
    return data

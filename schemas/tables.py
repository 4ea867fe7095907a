"""pyarrow schemas of every warehouse table, each field documented (unit, frame, meaning)."""

from __future__ import annotations

import pyarrow as pa


def _f(name: str, dtype: pa.DataType, doc: str, nullable: bool = False) -> pa.Field:
    return pa.field(name, dtype, nullable=nullable, metadata={"doc": doc})


POSE = pa.list_(pa.float64(), 16)  # row-major 4×4 rigid transform
VEC3 = pa.list_(pa.float64(), 3)

OBJECTS = pa.schema(
    [
        _f("object_id", pa.string(), "hex id: sha256 of source bytes + normalisation params, 16 chars"),
        _f("source_path", pa.string(), "source mesh file as given (relative to the meshes folder)"),
        _f("source_sha256", pa.string(), "sha256 of the source file's bytes"),
        _f("source_name", pa.string(), "file stem, or ShapeNetSem fullId; informative only"),
        _f("source_set", pa.string(), "'builtin' (procedural) or the meshes folder's name"),
        _f("category", pa.string(), "object category (ShapeNetSem metadata, builtin category, or 'unknown')"),
        _f("status", pa.string(), "'ok' or 'rejected'"),
        _f("reason", pa.string(), "one-line reason when rejected, else null", nullable=True),
        _f("scale", pa.float64(), "factor applied to source units so the longest side is s ~ U[0.6, 1.0] m", nullable=True),
        _f("extents_m", VEC3, "bounding-box side lengths of the normalised mesh [m]", nullable=True),
        _f("n_vertices", pa.int64(), "vertices of the normalised mesh"),
        _f("n_faces", pa.int64(), "faces of the normalised mesh"),
        _f("watertight", pa.bool_(), "normalised mesh is watertight (origin = volume centroid if so, else area centroid)"),
        _f("area_m2", pa.float64(), "surface area of the normalised mesh [m²]", nullable=True),
        _f("volume_m3", pa.float64(), "enclosed volume [m³]; null unless watertight", nullable=True),
        _f("mesh_path", pa.string(), "normalised mesh (PLY, object frame, z-up), relative to the warehouse", nullable=True),
        _f("seed", pa.int64(), "global seed of the run that produced this row"),
    ]
)

GRASPS = pa.schema(
    [
        _f("object_id", pa.string(), "object this grasp belongs to"),
        _f("grasp_id", pa.int32(), "index of the grasp within its object, 0..n-1"),
        _f("pose", POSE, "T_object_tcp, row-major: +z approach, +x closing axis (contact2 → contact1), origin at the contact midpoint [m]"),
        _f("contact1", VEC3, "first contact p1 on the surface, object frame [m]"),
        _f("contact2", VEC3, "second contact p2 (ray exit), object frame [m]"),
        _f("normal1", VEC3, "outward unit surface normal at contact1, object frame"),
        _f("normal2", VEC3, "outward unit surface normal at contact2, object frame"),
        _f("width_m", pa.float64(), "contact distance ‖p1 − p2‖ [m]"),
        _f("block_id", pa.int16(), "sampling block (i³ grid, x-major) holding contact1"),
        _f("approach_index", pa.int8(), "which of the n_approach directions was the first collision-free one"),
        _f("cone_tan", pa.float64(), "γ = tan(α/2) of the friction cone used to sample this grasp"),
    ]
)

PAIRS = pa.schema(
    [
        _f("object_id", pa.string(), "object this pair belongs to"),
        _f("pair_id", pa.int32(), "index of the pair within its object, ordered by (tercile, omega)"),
        _f("grasp_a", pa.int32(), "grasp_id of the first arm's grasp (grasp_a < grasp_b)"),
        _f("grasp_b", pa.int32(), "grasp_id of the second arm's grasp"),
        _f("omega", pa.float64(), "ω = ‖G c‖₂, force-closure residual (lower is better; < 1 kept)"),
        _f("msv", pa.float64(), "σ_m = σ_min(G) = sqrt(λ_min(GGᵀ)) [m] (higher is better)"),
        _f("lambda_min", pa.float64(), "λ_min(GGᵀ) [m²]"),
        _f("cos_theta_g", pa.float64(), "|cos| of the angle between gravity and the force ellipsoid's major axis (higher is better)"),
        _f("tercile", pa.int8(), "ω-tercile among the object's force-closure pairs (0 = lowest ω)"),
    ]
)

GRASP_STATS = pa.schema(
    [
        _f("object_id", pa.string(), "object"),
        _f("target", pa.int32(), "g, the requested number of grasps"),
        _f("n_grasps", pa.int32(), "collision-free, de-duplicated grasps found"),
        _f("shortfall", pa.int32(), "target − n_grasps (≥ 0)"),
        _f("n_points", pa.int64(), "first contacts sampled"),
        _f("n_antipodal", pa.int64(), "contact pairs within width and both friction cones"),
        _f("n_collision_free", pa.int64(), "contact pairs with a collision-free approach (before de-duplication)"),
        _f("n_fcl_queries", pa.int64(), "exact FCL checks made after the ray pre-filter"),
        _f("rounds", pa.int32(), "sampling rounds run"),
        _f("reason", pa.string(), "why fewer than target grasps (null when target reached)", nullable=True),
    ]
)

PAIR_STATS = pa.schema(
    [
        _f("object_id", pa.string(), "object"),
        _f("n_grasps", pa.int32(), "single grasps available"),
        _f("n_candidates", pa.int64(), "unordered grasp combinations C(g, 2)"),
        _f("n_too_close", pa.int64(), "candidates whose TCP centres are < min_pair_distance apart"),
        _f("n_omega_fail", pa.int64(), "candidates with ω ≥ omega_max"),
        _f("n_lambda_fail", pa.int64(), "candidates removed by λ_min < ε"),
        _f("n_force_closure", pa.int64(), "candidates passing both force-closure conditions"),
        _f("n_gripper_collisions_replaced", pa.int64(), "selected pairs whose grippers collided, replaced"),
        _f("n_kept", pa.int64(), "pairs written (≤ max_pairs)"),
        _f("reason", pa.string(), "why zero pairs (null otherwise)", nullable=True),
    ]
)

RUNS = pa.schema(
    [
        _f("run_id", pa.string(), "Prefect flow-run id"),
        _f("config_hash", pa.string(), "hash of the full RunConfig"),
        _f("code_version", pa.string(), "package version + KERNEL_VERSION + git commit when known"),
        _f("seed", pa.int64(), "global seed"),
        _f("preset", pa.string(), "config preset name"),
        _f("meshes", pa.string(), "meshes folder, or 'builtin'"),
        _f("started_at", pa.timestamp("us", tz="UTC"), "run start (UTC)"),
        _f("finished_at", pa.timestamp("us", tz="UTC"), "run end (UTC)"),
        _f("n_objects", pa.int64(), "source meshes seen"),
        _f("n_ok", pa.int64(), "objects ingested"),
        _f("n_rejected", pa.int64(), "objects rejected (see objects.reason)"),
        _f("n_tasks", pa.int64(), "task runs in this flow run"),
        _f("n_executed", pa.int64(), "task runs that executed (the rest were cache hits)"),
        _f("n_failed", pa.int64(), "task runs that failed (named in the run's log)"),
        _f("config_json", pa.string(), "the full RunConfig as JSON"),
    ]
)

SCHEMAS: dict[str, pa.Schema] = {
    "objects": OBJECTS,
    "grasps": GRASPS,
    "grasp_stats": GRASP_STATS,
    "pairs": PAIRS,
    "pair_stats": PAIR_STATS,
    "runs": RUNS,
}

# The column that names each table's shard (one file per value).
PARTITION_KEY: dict[str, str] = {
    "objects": "object_id",
    "grasps": "object_id",
    "grasp_stats": "object_id",
    "pairs": "object_id",
    "pair_stats": "object_id",
    "runs": "run_id",
}

TABLE_DOCS: dict[str, str] = {
    "objects": "one row per source mesh (ok or rejected)",
    "grasps": "one row per collision-free single grasp",
    "grasp_stats": "one row per object: how the grasp sampler fared",
    "pairs": "one row per kept grasp pair, with its dexterity measures",
    "pair_stats": "one row per object: how many pairs each filter removed",
    "runs": "one row per pipeline run",
}


def describe(table: str) -> list[tuple[str, str, str]]:
    """(column, type, doc) rows of a table's schema."""
    return [
        (f.name, str(f.type), (f.metadata or {}).get(b"doc", b"").decode())
        for f in SCHEMAS[table]
    ]

"""pyarrow schemas of every warehouse table, each field documented (unit, frame, meaning)."""

from __future__ import annotations

import pyarrow as pa


def _f(name: str, dtype: pa.DataType, doc: str, nullable: bool = False) -> pa.Field:
    return pa.field(name, dtype, nullable=nullable, metadata={"doc": doc})


POSE = pa.list_(pa.float64(), 16)  # row-major 4×4 rigid transform
VEC3 = pa.list_(pa.float64(), 3)

OBJECTS = pa.schema(
    [
        _f(
            "object_id",
            pa.string(),
            "hex id: sha256 of source bytes + normalisation params, 16 chars",
        ),
        _f("source_path", pa.string(), "source mesh file as given (relative to the meshes folder)"),
        _f("source_sha256", pa.string(), "sha256 of the source file's bytes"),
        _f("source_name", pa.string(), "file stem, or ShapeNetSem fullId; informative only"),
        _f("source_set", pa.string(), "'builtin' (procedural) or the meshes folder's name"),
        _f(
            "category",
            pa.string(),
            "object category (ShapeNetSem metadata, builtin category, or 'unknown')",
        ),
        _f("status", pa.string(), "'ok' or 'rejected'"),
        _f("reason", pa.string(), "one-line reason when rejected, else null", nullable=True),
        _f(
            "scale",
            pa.float64(),
            "factor applied to source units so the longest side is s ~ U[0.6, 1.0] m",
            nullable=True,
        ),
        _f(
            "extents_m", VEC3, "bounding-box side lengths of the normalised mesh [m]", nullable=True
        ),
        _f("n_vertices", pa.int64(), "vertices of the normalised mesh"),
        _f("n_faces", pa.int64(), "faces of the normalised mesh"),
        _f(
            "watertight",
            pa.bool_(),
            "normalised mesh is watertight (origin = volume centroid if so, else area centroid)",
        ),
        _f("area_m2", pa.float64(), "surface area of the normalised mesh [m²]", nullable=True),
        _f(
            "volume_m3", pa.float64(), "enclosed volume [m³]; null unless watertight", nullable=True
        ),
        _f(
            "mesh_path",
            pa.string(),
            "normalised mesh (PLY, object frame, z-up), relative to the warehouse",
            nullable=True,
        ),
        _f("seed", pa.int64(), "global seed of the run that produced this row"),
    ]
)

GRASPS = pa.schema(
    [
        _f("object_id", pa.string(), "object this grasp belongs to"),
        _f("grasp_id", pa.int32(), "index of the grasp within its object, 0..n-1"),
        _f(
            "pose",
            POSE,
            "T_object_tcp, row-major: +z approach, +x closing axis (contact2 → contact1), origin at the contact midpoint [m]",
        ),
        _f("contact1", VEC3, "first contact p1 on the surface, object frame [m]"),
        _f("contact2", VEC3, "second contact p2 (ray exit), object frame [m]"),
        _f("normal1", VEC3, "outward unit surface normal at contact1, object frame"),
        _f("normal2", VEC3, "outward unit surface normal at contact2, object frame"),
        _f("width_m", pa.float64(), "contact distance ‖p1 − p2‖ [m]"),
        _f("block_id", pa.int16(), "sampling block (i³ grid, x-major) holding contact1"),
        _f(
            "approach_index",
            pa.int8(),
            "which of the n_approach directions was the first collision-free one",
        ),
        _f("cone_tan", pa.float64(), "γ = tan(α/2) of the friction cone used to sample this grasp"),
        _f(
            "gripper",
            pa.int8(),
            "the gripper this grasp is for: 0 = sampling.gripper (arm A's), 1 = sampling.gripper_b (arm B's, mixed pairs); null (shards written before mixed pairs) = 0",
            nullable=True,
        ),
    ]
)

PAIRS = pa.schema(
    [
        _f("object_id", pa.string(), "object this pair belongs to"),
        _f(
            "pair_id",
            pa.int32(),
            "index of the pair within its object, ordered by (tercile, omega)",
        ),
        _f(
            "grasp_a",
            pa.int32(),
            "grasp_id of the first arm's grasp (grasp_a < grasp_b); with mixed pairs always arm A's (grasps.gripper 0)",
        ),
        _f(
            "grasp_b",
            pa.int32(),
            "grasp_id of the second arm's grasp; with mixed pairs always arm B's (grasps.gripper 1)",
        ),
        _f("omega", pa.float64(), "ω = ‖G c‖₂, force-closure residual (lower is better; < 1 kept)"),
        _f("msv", pa.float64(), "σ_m = σ_min(G) = sqrt(λ_min(GGᵀ)) [m] (higher is better)"),
        _f("lambda_min", pa.float64(), "λ_min(GGᵀ) [m²]"),
        _f(
            "cos_theta_g",
            pa.float64(),
            "|cos| of the angle between gravity and the force ellipsoid's major axis (higher is better)",
        ),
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
        _f(
            "n_collision_free",
            pa.int64(),
            "contact pairs with a collision-free approach (before de-duplication)",
        ),
        _f("n_fcl_queries", pa.int64(), "exact FCL checks made after the ray pre-filter"),
        _f("rounds", pa.int32(), "sampling rounds run"),
        _f(
            "reason",
            pa.string(),
            "why fewer than target grasps (null when target reached)",
            nullable=True,
        ),
    ]
)

PAIR_STATS = pa.schema(
    [
        _f("object_id", pa.string(), "object"),
        _f("n_grasps", pa.int32(), "single grasps available"),
        _f(
            "n_candidates",
            pa.int64(),
            "unordered grasp combinations C(g, 2); mixed pairs: g_A · g_B (one grasp of each gripper)",
        ),
        _f("n_too_close", pa.int64(), "candidates whose TCP centres are < min_pair_distance apart"),
        _f("n_omega_fail", pa.int64(), "candidates with ω ≥ omega_max"),
        _f("n_lambda_fail", pa.int64(), "candidates removed by λ_min < ε"),
        _f("n_force_closure", pa.int64(), "candidates passing both force-closure conditions"),
        _f(
            "n_gripper_collisions_replaced",
            pa.int64(),
            "selected pairs whose grippers collided, replaced",
        ),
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

INTRINSICS = pa.list_(pa.float64(), 6)  # fx, fy, cx, cy, width, height
PAIR2 = pa.list_(pa.float64(), 2)  # one value per camera (camera 1, camera 2)

SCENES = pa.schema(
    [
        _f("scene_id", pa.string(), "'<object_id>-<scene_index, 3 digits>'; stable across runs"),
        _f("object_id", pa.string(), "object standing in this scene"),
        _f(
            "scene_index",
            pa.int32(),
            "k of the object's scenes 0..K-1 (its RNG is child k of the object's stream 3)",
        ),
        _f(
            "status",
            pa.string(),
            "'ok', or 'skipped' when the object has no usable stable pose (poses NaN, no cloud)",
        ),
        _f("reason", pa.string(), "one-line reason when skipped, else null", nullable=True),
        _f(
            "T_world_object",
            POSE,
            "object frame → world (table top z = 0, +z up): standing stable pose, uniform yaw, resting on z = 0, bbox centred at x = y = 0 [m]",
        ),
        _f(
            "T_object_world",
            POSE,
            "ground-truth canonical transform T_obj←table (docs/spec.md §7); T_obj←cam_i = T_object_world · T_world_camera_i [m]",
        ),
        _f(
            "T_world_camera1",
            POSE,
            "camera 1 → world, OpenCV convention (x right, y down, z forward) [m]",
        ),
        _f(
            "T_world_camera2",
            POSE,
            "camera 2 (antipodal to camera 1, perturbed) → world, OpenCV convention [m]",
        ),
        _f(
            "intrinsics",
            INTRINSICS,
            "fx, fy, cx, cy [px], width, height [px]; OpenCV pixel centres (pixel (u, v) centred at (u, v))",
        ),
        _f(
            "intrinsics_preset", pa.string(), "intrinsics preset name ('kinect_azure', 'realsense')"
        ),
        _f(
            "look_at",
            VEC3,
            "point both cameras aim at: the centre of the placed object's bounding box, world [m]",
        ),
        _f(
            "yaw_rad",
            pa.float64(),
            "uniform yaw about world +z applied after the stable pose [rad]",
        ),
        _f("camera_radius_m", PAIR2, "camera distance to look_at, cameras 1 and 2 [m]"),
        _f(
            "camera_elevation_rad",
            PAIR2,
            "camera elevation above the table plane, cameras 1 and 2 [rad]",
        ),
        _f(
            "camera_azimuth_rad",
            PAIR2,
            "camera azimuth about look_at in [0, 2π), cameras 1 and 2 [rad]",
        ),
        _f(
            "points_path",
            pa.string(),
            "object cloud, relative to the warehouse: clouds/<scene_id>.npz with 'points' (n, 3) float32 world frame [m] and 'view' (n,) uint8 (0 camera 1, 1 camera 2); null when skipped",
            nullable=True,
        ),
        _f(
            "n_points",
            pa.int64(),
            "object points stored (both views, after voxel downsampling if any)",
        ),
        _f(
            "n_points_camera1",
            pa.int64(),
            "object pixels with depth seen by camera 1 (before downsampling)",
        ),
        _f(
            "n_points_camera2",
            pa.int64(),
            "object pixels with depth seen by camera 2 (before downsampling)",
        ),
        _f(
            "voxel_size_m",
            pa.float64(),
            "voxel edge of the stored cloud's downsampling [m]; 0 = the full cloud",
        ),
        _f(
            "depth_noise_m",
            pa.float64(),
            "σ of the Gaussian depth noise added on valid pixels [m] (clipped at ±depth_noise_clip_m)",
        ),
        _f("n_pairs", pa.int32(), "the object's pairs (rows of scene_pairs for this scene)"),
        _f("n_visible", pa.int32(), "pairs with ≥ min_points points in both closing volumes"),
        _f(
            "n_table_collision",
            pa.int32(),
            "pairs with a gripper (or its approach) intersecting the table",
        ),
        _f("n_usable", pa.int32(), "pairs visible and free of the table (training pairs)"),
        _f("seed", pa.int64(), "global seed of the run that produced this row"),
    ]
)

SCENE_PAIRS = pa.schema(
    [
        _f("scene_id", pa.string(), "scene (see scenes.scene_id)"),
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pairs"),
        _f("pair_id", pa.int32(), "pairs.pair_id of the object"),
        _f(
            "n_points_a",
            pa.int32(),
            "stored object points inside grasp_a's closing volume (TCP-frame box, docs/spec.md §2)",
        ),
        _f("n_points_b", pa.int32(), "stored object points inside grasp_b's closing volume"),
        _f(
            "visible",
            pa.bool_(),
            "n_points_a ≥ min_points and n_points_b ≥ min_points (docs/spec.md §7)",
        ),
        _f(
            "table_collision",
            pa.bool_(),
            "either gripper, or its approach path (approach_distance_m back along −z), intersects the table box",
        ),
        _f(
            "usable",
            pa.bool_(),
            "visible and not table_collision: the pair is a training sample of this scene",
        ),
    ]
)

IMPORTED_QUALITIES = pa.schema(
    [
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pairs"),
        _f("pair_id", pa.int32(), "pairs.pair_id the file's row became"),
        _f(
            "source_format",
            pa.string(),
            "layout the row was read from ('da2-h5': the DA² authors' per-object h5)",
        ),
        _f("source_file", pa.string(), "h5 file, relative to the imported folder"),
        _f("source_index", pa.int64(), "row of the pair in the file's grasps/* datasets"),
        _f(
            "arms_swapped",
            pa.bool_(),
            "the file's arm 0 became grasp_b (pairs keep grasp_a < grasp_b); measures are invariant",
        ),
        _f(
            "force_closure",
            pa.float64(),
            "grasps/qualities/Force_closure as stored (authors: 1 − ω; pairs.omega = 1 − this)",
            nullable=True,
        ),
        _f(
            "dexterity",
            pa.float64(),
            "grasps/qualities/Dexterity as stored (the authors' files: 2·σ_min((GGᵀ)⁻¹G); files da2 export writes: σ_m [m]); pairs.msv = this",
            nullable=True,
        ),
        _f(
            "torque_optimization",
            pa.float64(),
            "grasps/qualities/Torque_optimization as stored (the authors' files: ½ + ½·v_z/‖v_f‖; files da2 export writes: cos θ_G); pairs.cos_theta_g = this",
            nullable=True,
        ),
        _f(
            "object_origin_in_file",
            VEC3,
            "our object frame's origin in the file's frame [m] (pose_ours = pose_file − this): the one the export recorded, else the volume centroid of a watertight mesh, else zeros",
        ),
    ]
)

FORCES12 = pa.list_(pa.float64(), 12)  # four contact forces (a.p1, a.p2, b.p1, b.p2) × xyz

PAIR_PHYSICS = pa.schema(
    [
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pairs"),
        _f("pair_id", pa.int32(), "pairs.pair_id of the object"),
        _f(
            "feasible",
            pa.bool_(),
            "some contact forces inside the friction cones hold the object's weight",
        ),
        _f(
            "peak_force_per_kg",
            pa.float64(),
            "s*: the minimum over force sets of the largest contact force, per kg of payload [N/kg]; null when infeasible",
            nullable=True,
        ),
        _f(
            "max_payload_kg",
            pa.float64(),
            "f_max / s*: the heaviest payload the pair holds with every contact force ≤ f_max [kg]; 0 when infeasible",
        ),
        _f("payload_ok", pa.bool_(), "max_payload_kg ≥ payload_kg (the configured payload)"),
        _f(
            "forces",
            FORCES12,
            "optimal contact forces at 1 kg, object frame [N]: a.p1, a.p2, b.p1, b.p2 × (x, y, z); zeros when infeasible",
        ),
        _f("status", pa.string(), "conic solver status (Clarabel: Solved, PrimalInfeasible, …)"),
        _f("iterations", pa.int32(), "interior-point iterations the solver took for this pair"),
        _f(
            "com_source",
            pa.string(),
            "where the weight acts: 'volume' (volume centroid, watertight mesh) or 'area' (area-weighted surface centroid); the object frame's origin either way",
        ),
        _f("mu", pa.float64(), "friction coefficient used [1]"),
        _f("f_max", pa.float64(), "largest force per contact used [N]"),
        _f("payload_kg", pa.float64(), "payload payload_ok was decided at [kg]"),
        _f("torsion_m", pa.float64(), "soft-finger torsion length used [m]; 0 = point contacts"),
        _f("tilt_deg", pa.float64(), "tilted-gravity margin used [deg]; 0 = gravity along −z"),
    ]
)

PAIR_LIFTS = pa.schema(
    [
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pairs and pair_physics"),
        _f("pair_id", pa.int32(), "pairs.pair_id of the simulated pair"),
        _f(
            "success",
            pa.bool_(),
            "rose ≥ success_rise_m, slipped ≤ max_slip_m and ≤ max_slip_deg relative to each gripper, all four pads touching",
        ),
        _f("rise_m", pa.float64(), "centre-of-mass rise from the closed grip to the end [m]"),
        _f("slip_a_m", pa.float64(), "object displacement relative to gripper a's base [m]"),
        _f("slip_b_m", pa.float64(), "object displacement relative to gripper b's base [m]"),
        _f("slip_a_deg", pa.float64(), "object rotation relative to gripper a's base [deg]"),
        _f("slip_b_deg", pa.float64(), "object rotation relative to gripper b's base [deg]"),
        _f("pads_touching", pa.int8(), "finger pads (of 4) touching the object at the end"),
        _f("payload_kg", pa.float64(), "the simulated object's mass [kg]"),
        _f("grip_force_n", pa.float64(), "force limit of each jaw actuator [N]"),
        _f("mu", pa.float64(), "friction coefficient [1]"),
        _f(
            "collision",
            pa.string(),
            "object collision model: 'patches' (convex hull of the mesh near each grasp)",
        ),
    ]
)


JOINTS = pa.list_(pa.float64())  # one arm's joint angles [rad]: 6 for a UR5e, 7 for an FR3

SCENE_REACH = pa.schema(
    [
        _f("scene_id", pa.string(), "scene (see scenes.scene_id)"),
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pairs"),
        _f("pair_id", pa.int32(), "pairs.pair_id of the object"),
        _f("setup", pa.string(), "arm setup (da2_tasks/reach/arms/<setup>.json), e.g. 'ur5e_pair'"),
        _f(
            "reachable",
            pa.bool_(),
            "some arm assignment has IK solutions (grasp and 5 cm pre-grasp on one branch, within "
            "joint limits, clear of table, pedestals and object cloud) whose arm–arm capsule "
            "clearance exceeds reach.arm_margin_m",
        ),
        _f(
            "assignment",
            pa.string(),
            "'ab': grasp_a by the left arm, grasp_b by the right; 'ba': the swap; "
            "null: unreachable",
            nullable=True,
        ),
        _f(
            "reason",
            pa.string(),
            "null when reachable; 'no_ik': no assignment has valid single-arm solutions for both "
            "grasps; 'arm_collision': every such combination brings the arms closer than the "
            "margin",
            nullable=True,
        ),
        _f(
            "min_clearance_m",
            pa.float64(),
            "exact arm–arm clearance of the reported configurations [m]: the smallest distance "
            "between the two arms' capsules (grippers included) minus their radii; for an "
            "unreachable pair with combinations, its closest miss",
            nullable=True,
        ),
        _f(
            "environment_clearance_m",
            pa.float64(),
            "smallest clearance of either arm's link capsules to the table, the pedestals and the "
            "object cloud at grasp and pre-grasp [m] (sampled lower bounds; capped at "
            "reach.clearance_horizon_m)",
            nullable=True,
        ),
        _f(
            "joint_limit_margin_rad",
            pa.float64(),
            "smallest distance of any joint of either arm to its limit, at grasp and pre-grasp "
            "[rad]",
            nullable=True,
        ),
        _f(
            "manipulability_a",
            pa.float64(),
            "Yoshikawa manipulability √det(JJᵀ) of the arm holding grasp_a, at the grasp [m³]",
            nullable=True,
        ),
        _f("manipulability_b", pa.float64(), "... of the arm holding grasp_b [m³]", nullable=True),
        _f(
            "n_solutions",
            pa.int32(),
            "passing (assignment, left solution, right solution) combinations",
        ),
        _f(
            "n_checks",
            pa.int32(),
            "arm–arm checks made: combinations whose single-arm solutions are both valid",
        ),
        _f(
            "q_left",
            JOINTS,
            "the reported left-arm configuration at the grasp [rad], one angle per joint of the "
            "setup's arm (6 for ur5e_pair, 7 for fr3_pair; NaN when none)",
        ),
        _f("q_right", JOINTS, "... the right arm's [rad] (NaN when none)"),
    ]
)

SPLITS = pa.schema(
    [
        _f("split_set", pa.string(), "name of the split set ('default'; one shard per set)"),
        _f("object_id", pa.string(), "object ('ok' in objects)"),
        _f("category", pa.string(), "the object's category (held-out objects spread over these)"),
        _f("split", pa.string(), "'train', 'val' or 'test': every scene and pair of the object"),
        _f("seed", pa.int64(), "SplitConfig.seed the assignment was drawn with"),
        _f("val_fraction", pa.float64(), "SplitConfig.val_fraction (rounded to whole objects)"),
        _f("test_fraction", pa.float64(), "SplitConfig.test_fraction (rounded to whole objects)"),
        _f(
            "split_hash",
            pa.string(),
            "identity of the assignment (seed, fractions, objects, splits)",
        ),
    ]
)

MODELS = pa.schema(
    [
        _f("model_id", pa.string(), "training task's id: hash of split, data, configs, seed, code"),
        _f("kind", pa.string(), "'siamese', 'paper' or 'posed' (docs/spec.md §8)"),
        _f("widths", pa.string(), "TrainConfig.widths preset ('tiny' or 'paper')"),
        _f("n_parameters", pa.int64(), "trainable parameters"),
        _f("split_hash", pa.string(), "splits.split_hash the model was trained on"),
        _f("checkpoint_path", pa.string(), "final checkpoint, relative to the warehouse"),
        _f("epochs", pa.int32(), "epochs trained"),
        _f(
            "best_epoch",
            pa.int32(),
            "epoch kept: the best validation success AP (posed, with success labels), else balanced accuracy",
        ),
        _f("n_train_pairs", pa.int64(), "usable (scene, pair) samples of the training split"),
        _f("n_val_pairs", pa.int64(), "usable (scene, pair) samples of the validation split"),
        _f("device", pa.string(), "where it trained ('cpu', or 'cuda: <card name>')"),
        _f("seconds", pa.float64(), "wall-clock training time of the run that finished it [s]"),
        _f("train_config_json", pa.string(), "the TrainConfig as JSON"),
        _f("finished_at", pa.timestamp("us", tz="UTC"), "when training finished (UTC)"),
    ]
)

TRAIN_EPOCHS = pa.schema(
    [
        _f("model_id", pa.string(), "models.model_id"),
        _f("epoch", pa.int32(), "1-based epoch"),
        _f("split", pa.string(), "'train' (running means over the epoch's batches) or 'val'"),
        _f(
            "loss",
            pa.float64(),
            "class-weighted NLL (weights from the training split's counts), plus success_weight × the success BCE (posed)",
        ),
        _f("accuracy", pa.float64(), "fraction of pairs whose arg-max class is the label"),
        _f("balanced_accuracy", pa.float64(), "mean of the three per-class recalls"),
        _f("recall_bad", pa.float64(), "recall of class 0 (bad)", nullable=True),
        _f("recall_medium", pa.float64(), "recall of class 1 (medium)", nullable=True),
        _f("recall_good", pa.float64(), "recall of class 2 (good)", nullable=True),
        _f(
            "success_ap",
            pa.float64(),
            "average precision of P(success) over the pairs whose success is known (models with a success output)",
            nullable=True,
        ),
        _f("lr", pa.float64(), "Adam learning rate during the epoch"),
        _f(
            "seconds", pa.float64(), "wall-clock time of the epoch (train) or of the pass (val) [s]"
        ),
        _f("n_pairs", pa.int64(), "pairs seen"),
    ]
)

PREDICTIONS = pa.schema(
    [
        _f("model_id", pa.string(), "models.model_id (or 'analytic-cloud' for that reference)"),
        _f("scene_id", pa.string(), "scene of a val or test object"),
        _f("object_id", pa.string(), "object; (object_id, pair_id) joins pair_scores"),
        _f("pair_id", pa.int32(), "pairs.pair_id; one row per usable pair of the scene"),
        _f("split", pa.string(), "the object's split ('val' or 'test')"),
        _f("p_bad", pa.float64(), "P(class 0 | crops)"),
        _f("p_medium", pa.float64(), "P(class 1 | crops)"),
        _f("p_good", pa.float64(), "P(class 2 | crops): the ranking score of selection"),
        _f(
            "tie_break",
            pa.float64(),
            "seeded U[0, 1) key breaking ties in rankings (docs/spec.md §8 trap)",
        ),
    ]
)

SCHEMAS: dict[str, pa.Schema] = {
    "objects": OBJECTS,
    "grasps": GRASPS,
    "grasp_stats": GRASP_STATS,
    "pairs": PAIRS,
    "pair_stats": PAIR_STATS,
    "scenes": SCENES,
    "scene_pairs": SCENE_PAIRS,
    "runs": RUNS,
    "imported_qualities": IMPORTED_QUALITIES,
    "splits": SPLITS,
    "models": MODELS,
    "train_epochs": TRAIN_EPOCHS,
    "predictions": PREDICTIONS,
    "pair_physics": PAIR_PHYSICS,
    "pair_lifts": PAIR_LIFTS,
    "scene_reach": SCENE_REACH,
}

# The column that names each table's shard (one file per value).
PARTITION_KEY: dict[str, str] = {
    "objects": "object_id",
    "grasps": "object_id",
    "grasp_stats": "object_id",
    "pairs": "object_id",
    "pair_stats": "object_id",
    "scenes": "scene_id",
    "scene_pairs": "scene_id",
    "runs": "run_id",
    "imported_qualities": "object_id",
    "splits": "split_set",
    "models": "model_id",
    "train_epochs": "model_id",
    "predictions": "model_id",
    "pair_physics": "object_id",
    "pair_lifts": "object_id",
    "scene_reach": "scene_id",
}

TABLE_DOCS: dict[str, str] = {
    "objects": "one row per source mesh (ok or rejected)",
    "grasps": "one row per collision-free single grasp",
    "grasp_stats": "one row per object: how the grasp sampler fared",
    "pairs": "one row per kept grasp pair, with its dexterity measures",
    "pair_stats": "one row per object: how many pairs each filter removed",
    "scenes": "one row per rendered scene: poses, cameras, cloud file",
    "scene_pairs": "one row per (scene, pair): closing-volume point counts, visibility",
    "runs": "one row per pipeline run",
    "imported_qualities": "one row per imported pair: the qualities as the h5 file stored them",
    "splits": "one row per 'ok' object: its train/val/test split (by object, seeded)",
    "models": "one row per trained Dual-PointNetGPD model",
    "train_epochs": "one row per (model, epoch, train|val): loss, accuracy, recalls, lr",
    "predictions": "one row per (model, usable pair of a val/test scene): class probabilities",
    "pair_physics": "one row per kept pair: its force-optimised payload (minimum peak force)",
    "pair_lifts": "one row per simulated pair (da2 lift): the MuJoCo lift's outcome",
    "scene_reach": "one row per (scene, pair): can the setup's two arms execute the pair together",
}


def describe(table: str) -> list[tuple[str, str, str]]:
    """(column, type, doc) rows of a table's schema."""
    return [
        (f.name, str(f.type), (f.metadata or {}).get(b"doc", b"").decode()) for f in SCHEMAS[table]
    ]


DATASET_VERSIONS = pa.schema(
    [
        _f("run_id", pa.string(), "runs.run_id of the run whose dataset this row belongs to"),
        _f("object_id", pa.string(), "an object (ok or rejected) the run's sources produced"),
        _f(
            "recorded_at",
            pa.timestamp("us", tz="UTC"),
            "when the run recorded its version (UTC); the latest run_id is the current dataset",
        ),
    ]
)

SCHEMAS["dataset_versions"] = DATASET_VERSIONS
PARTITION_KEY["dataset_versions"] = "run_id"
TABLE_DOCS["dataset_versions"] = (
    "one row per (run, object): which objects formed the dataset as of each run"
)


def _true_measures() -> list[pa.Field]:
    """The measures of a pair's true contacts on the mesh (selection_checks, cloud_pairs)."""
    return [
        _f(
            "omega",
            pa.float64(),
            "ω of the true contacts on the mesh (object frame, origin at the centre of mass)",
            nullable=True,
        ),
        _f("lambda_min", pa.float64(), "λ_min(GGᵀ) of the true contacts [m²]", nullable=True),
        _f("msv", pa.float64(), "σ_m of the true contacts [m]", nullable=True),
        _f("cos_theta_g", pa.float64(), "cos θ_G of the true contacts", nullable=True),
    ]


def _lift_outcome(unsimulated: str) -> list[pa.Field]:
    """A pair's simulated lift (selection_checks, cloud_pairs); unsimulated : when it is null."""
    return [
        _f(
            "lifted",
            pa.bool_(),
            "the simulated lift (da2 lift's MuJoCo protocol at physics.payload_kg) held; null "
            + unsimulated,
            nullable=True,
        ),
        _f(
            "lift_rise_m",
            pa.float64(),
            "the object's rise in the simulated lift [m]",
            nullable=True,
        ),
        _f(
            "lift_slip_m",
            pa.float64(),
            "the larger of the object's displacements relative to each gripper in the lift [m]",
            nullable=True,
        ),
        _f(
            "pads_touching",
            pa.int8(),
            "finger pads (of 4) touching the object at the lift's end",
            nullable=True,
        ),
    ]


SELECTION_CHECKS = pa.schema(
    [
        _f(
            "scene_id",
            pa.string(),
            "scene whose cameras' clouds (object + table, re-rendered) selection ran on",
        ),
        _f("object_id", pa.string(), "object standing in the scene"),
        _f(
            "method",
            pa.string(),
            "'model' (a checkpoint's estimate of success, model_id says which), 'model_lift' (the model's order, first the pair its lift check on the cloud chose: of its tries that held, the least sag; when none held, of analytic_payload's tries that held, the least ω on the cloud), 'analytic' (analytic-from-cloud Q), 'analytic_payload' (the payload of the cloud's contacts), 'analytic_lift' (analytic_payload's order, lift-checked on the cloud as model_lift), 'random' (a random feasible pair), 'oracle' (highest true Q), 'oracle_payload' (highest exact payload), 'oracle_lift' (the first of ≤ 20 payload-ordered true pairs whose lift holds): all rank one candidate set",
        ),
        _f(
            "model_id",
            pa.string(),
            "checkpoint's model_id for methods 'model' and 'model_lift', else null",
            nullable=True,
        ),
        _f(
            "status",
            pa.string(),
            "'ok' (a pair was selected), 'no_pair' (no feasible pair on the cloud) or 'bad_cloud' (no support plane / object)",
        ),
        _f(
            "reason",
            pa.string(),
            "one-line reason when status is not 'ok', else null",
            nullable=True,
        ),
        _f(
            "n_cloud_points",
            pa.int64(),
            "points of the cameras' clouds (object and table), all cameras",
        ),
        _f(
            "n_object_voxels",
            pa.int64(),
            "3 mm object voxels after plane, component and voxel grid",
        ),
        _f("n_grasps", pa.int64(), "collision-free single grasps found on the cloud"),
        _f(
            "n_candidates",
            pa.int64(),
            "feasible pairs ranked (≥ min pair distance, no gripper overlap)",
        ),
        _f(
            "selected_score",
            pa.float64(),
            "what the method ranked by, at its pick: the model's P(success) (posed) or P(good) (scoring.score_candidates), Q (analytic on the cloud, oracle true), the payload [kg] (analytic_payload on the cloud, oracle_payload and oracle_lift exact), or the random key; model_lift and analytic_lift give their base method's, a fallback pick's included",
            nullable=True,
        ),
        _f(
            "analytic_score",
            pa.float64(),
            "analytic-from-cloud Q of the selected pair",
            nullable=True,
        ),
        _f(
            "mirrored",
            pa.bool_(),
            "a contact of the selected pair was unseen on the cloud and taken as the mirror image of its partner",
            nullable=True,
        ),
        _f(
            "far_unseen",
            pa.bool_(),
            "either grasp's far contact was unseen by every camera (its TCP placed behind the seen contact)",
            nullable=True,
        ),
        _f(
            "T_object_tcp_a",
            POSE,
            "selected gripper a in the object frame: T_object_world · T_world_camera1 · T_cam_tcp [m]",
            nullable=True,
        ),
        _f("T_object_tcp_b", POSE, "selected gripper b in the object frame [m]", nullable=True),
        _f(
            "mesh_collision",
            pa.bool_(),
            "either gripper (incl. approach sweep) touches the mesh (MeshCollider, exact)",
        ),
        _f(
            "table_collision",
            pa.bool_(),
            "either gripper (incl. approach) intersects the table box",
        ),
        _f("gripper_collision", pa.bool_(), "the two grippers (incl. approaches) overlap"),
        _f(
            "collision_free",
            pa.bool_(),
            "no mesh, table or gripper–gripper collision (false when no pair)",
        ),
        _f(
            "collision_part",
            pa.string(),
            "'+'-joined parts of a colliding pick: pad_near (the seed contact's pad), pad_far, linkage, palm, approach (only the sweep), table, gripper; null when collision-free",
            nullable=True,
        ),
        _f("contacts_found", pa.bool_(), "all four fingers hit the mesh closing along their axis"),
        _f(
            "antipodal",
            pa.bool_(),
            "contacts found and each gripper's contacts pass the friction-cone test (docs/spec.md §4)",
        ),
        _f(
            "force_closure",
            pa.bool_(),
            "contacts found, ω < 1 and λ_min(GGᵀ) ≥ ε (docs/spec.md §5) on the mesh contacts",
        ),
        *_true_measures(),
        _f("score", pa.float64(), "true Q = α(1 − ω) + β σ_m/msv_max + γ_w cos θ_G", nullable=True),
        _f("label", pa.int8(), "true class of Q: 0 bad, 1 medium, 2 good; −1 when no contacts"),
        _f("good", pa.bool_(), "collision_free, force_closure and label = 2 (the dataset's class)"),
        _f(
            "max_payload_kg",
            pa.float64(),
            "exact force-optimised max payload of the true contacts [kg]; null without force closure",
            nullable=True,
        ),
        *_lift_outcome("when not simulated (the pick collides or has no closure)"),
        _f(
            "success",
            pa.bool_(),
            "collision_free ∧ force_closure ∧ lifted: what closed-loop success means",
        ),
        _f(
            "failure",
            pa.string(),
            "the first failure that applies: bad_cloud, no_pair, collision, no_contact, no_closure, slip; null on success",
            nullable=True,
        ),
        _f(
            "msv_max",
            pa.float64(),
            "σ_m normaliser used [m] (checkpoint, else the warehouse's reference pairs)",
        ),
        _f("threshold_medium", pa.float64(), "Q ≥ this is medium (checkpoint or pair_scores)"),
        _f("threshold_good", pa.float64(), "Q ≥ this is good"),
        _f(
            "seconds",
            pa.float64(),
            "time to judge the scene: selection, the exact labels of every candidate, the lifts [s]",
        ),
    ]
)
SCHEMAS["selection_checks"] = SELECTION_CHECKS
PARTITION_KEY["selection_checks"] = "scene_id"
TABLE_DOCS["selection_checks"] = (
    "one row per (scene, method): the pair selected on the cameras' clouds alone, checked on the mesh and lifted"
)


CLOUD_PAIRS = pa.schema(
    [
        _f("scene_id", pa.string(), "scene whose two cameras' fused cloud selection ran on"),
        _f("object_id", pa.string(), "object standing in the scene"),
        _f(
            "pair_id",
            pa.int32(),
            "the candidate pair's row in the scene's selection (0 … n−1, selection's own order)",
        ),
        _f(
            "grasp_a",
            pa.int32(),
            "grasp a: its row in the scene's cloud file (grasp_poses, crops) — a < b, an index order, not an arm",
        ),
        _f("grasp_b", pa.int32(), "grasp b: its row in the scene's cloud file"),
        _f(
            "pose_a",
            POSE,
            "T_canonical_tcp of grasp a: TCP in the canonical frame of the scene's fused cloud (cloud_path; origin at the visible centroid, z the RANSAC table normal) [m]",
        ),
        _f("pose_b", POSE, "T_canonical_tcp of grasp b [m]"),
        _f(
            "width_a",
            pa.float64(),
            "distance between grasp a's two cloud contacts: the opening it closes to as selection sees it (the mirrored contact when the far side is unseen) [m]",
        ),
        _f("width_b", pa.float64(), "the same for grasp b [m]"),
        _f(
            "far_unseen_a",
            pa.bool_(),
            "grasp a's far contact was not seen by any camera (its TCP placed behind the seen contact)",
        ),
        _f("far_unseen_b", pa.bool_(), "the same for grasp b"),
        _f("n_closing_a", pa.int32(), "cloud voxels inside grasp a's closing volume"),
        _f("n_closing_b", pa.int32(), "cloud voxels inside grasp b's closing volume"),
        _f(
            "analytic_score",
            pa.float64(),
            "analytic-from-cloud Q of the cloud's own contacts (what selection estimates); null when the cloud gives none",
            nullable=True,
        ),
        _f(
            "analytic_force_closure",
            pa.bool_(),
            "force closure of the cloud's own contacts (analytic-from-cloud)",
        ),
        _f(
            "mirrored",
            pa.bool_(),
            "a contact of the pair was unseen on the cloud and taken as the mirror image of its partner",
        ),
        _f(
            "mesh_collision_a",
            pa.bool_(),
            "gripper a (incl. approach sweep) touches the true mesh (exact, through the true pose)",
        ),
        _f(
            "mesh_collision_b", pa.bool_(), "gripper b (incl. approach sweep) touches the true mesh"
        ),
        _f(
            "table_collision",
            pa.bool_(),
            "either gripper (incl. approach) intersects the table box",
        ),
        _f("gripper_collision", pa.bool_(), "the two grippers (incl. approaches) overlap"),
        _f("collision_free", pa.bool_(), "no mesh, table or gripper–gripper collision"),
        _f(
            "contacts_found",
            pa.bool_(),
            "all four fingers hit the mesh closing along their axes (the true contacts)",
        ),
        _f(
            "antipodal",
            pa.bool_(),
            "contacts found and each gripper's true contacts pass the friction-cone test (docs/spec.md §4)",
        ),
        _f(
            "force_closure",
            pa.bool_(),
            "contacts found, ω < omega_max and λ_min(GGᵀ) ≥ ε on the true contacts (docs/spec.md §5)",
        ),
        *_true_measures(),
        _f(
            "score",
            pa.float64(),
            "true Q = α(1 − ω) + β σ_m/msv_max + γ_w cos θ_G; null when no contacts",
            nullable=True,
        ),
        _f("label", pa.int8(), "true class of Q: 0 bad, 1 medium, 2 good; −1 when no contacts"),
        _f(
            "payload_ok",
            pa.bool_(),
            "force closure and the force-optimised true contacts hold physics.payload_kg (screen, then the exact solver)",
        ),
        _f(
            "max_payload_kg",
            pa.float64(),
            "exact force-optimised max payload of the true contacts [kg], where it was solved: every pair the screen could not decide, and every simulated pair; null elsewhere",
            nullable=True,
        ),
        _f(
            "lift_stratum",
            pa.string(),
            "why the pair was simulated: 'random' (a uniform draw of the collision-free force-closure pairs) or 'payload' (the lowest certified peak-force bounds of the rest); null: not simulated",
            nullable=True,
        ),
        *_lift_outcome("when not simulated"),
        _f(
            "success",
            pa.bool_(),
            "collision_free ∧ force_closure ∧ lifted: false wherever the pair collides or has no closure; null where it would need the lift and none was simulated",
            nullable=True,
        ),
        _f(
            "cloud_path",
            pa.string(),
            "the scene's fused cloud, relative to the warehouse (cloud_pairs/<scene>-<key>.npz: SceneCrops arrays over the candidate grasps, plus normals, views, grasp poses)",
        ),
        _f("msv_max", pa.float64(), "σ_m normaliser of score [m] (the training split's)"),
        _f("threshold_medium", pa.float64(), "score ≥ this is medium"),
        _f("threshold_good", pa.float64(), "score ≥ this is good"),
    ]
)
SCHEMAS["cloud_pairs"] = CLOUD_PAIRS
PARTITION_KEY["cloud_pairs"] = "scene_id"
TABLE_DOCS["cloud_pairs"] = (
    "one row per (scene, candidate pair selection proposes on both cameras' fused cloud): "
    "exact labels on the mesh, payload, a simulated lift for a sample"
)


CLOUD_PREDICTIONS = pa.schema(
    [
        _f("model_id", pa.string(), "models.model_id"),
        _f("scene_id", pa.string(), "scene of a val or test object"),
        _f("object_id", pa.string(), "object of the scene"),
        _f("pair_id", pa.int32(), "cloud_pairs.pair_id: a candidate whose success is known"),
        _f("split", pa.string(), "the object's split ('val' or 'test')"),
        _f("p_good", pa.float64(), "P(class 2 | crops, poses)"),
        _f(
            "p_success",
            pa.float64(),
            "P(success | crops, poses) (posed models); null for a model without that output",
            nullable=True,
        ),
        _f("score", pa.float64(), "what selection ranks by: p_success, else p_good"),
        _f("tie_break", pa.float64(), "seeded U[0, 1) key breaking ties in rankings"),
    ]
)
SCHEMAS["cloud_predictions"] = CLOUD_PREDICTIONS
PARTITION_KEY["cloud_predictions"] = "model_id"
TABLE_DOCS["cloud_predictions"] = (
    "one row per (model, candidate of a val/test scene whose success is known): its scores"
)

# The ``pair_scores`` view (da2_tasks/store/sql/views_scores.sql): a ``pairs`` row with its
# normalised measures, combined score and class, derived in SQL (never stored as shards). Exports
# write its rows; this schema documents (and types) the columns the view adds to ``pairs``.
PAIR_SCORES = pa.schema(
    [
        *PAIRS,
        _f(
            "q_for",
            pa.float64(),
            "Q_for = 1 − ω: force-closure quality in [0, 1] (higher is better)",
        ),
        _f(
            "q_dex",
            pa.float64(),
            "Q_dex = σ_m / max σ_m, the maximum over the training split's pairs (score_normaliser); null when that maximum is 0 or unknown",
            nullable=True,
        ),
        _f(
            "q_tor", pa.float64(), "Q_tor = cos θ_G: gravity along the force ellipsoid's major axis"
        ),
        _f(
            "score",
            pa.float64(),
            "combined Q = α Q_for + β Q_dex + γ_w Q_tor (the run's ScoreConfig weights); null when Q_dex is",
            nullable=True,
        ),
        _f(
            "label",
            pa.int8(),
            "class of Q: 0 bad (Q < threshold_medium), 1 medium, 2 good (Q ≥ threshold_good)",
        ),
        _f(
            "threshold_preset",
            pa.string(),
            "'balanced' (thresholds = terciles of Q over the training split's pairs) or 'paper' (the paper's fixed thresholds)",
        ),
        _f("threshold_medium", pa.float64(), "Q ≥ this is medium (or better)", nullable=True),
        _f("threshold_good", pa.float64(), "Q ≥ this is good", nullable=True),
    ]
)

# Derived views whose rows exports write, with their schemas and one-line purposes (not tables:
# nothing writes shards of them).
VIEW_SCHEMAS: dict[str, pa.Schema] = {"pair_scores": PAIR_SCORES}
VIEW_DOCS: dict[str, str] = {
    "pair_scores": "one row per kept pair: its dexterity measures, normalised measures, "
    "combined score Q and class (bad / medium / good)"
}

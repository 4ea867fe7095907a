"""Configuration: one frozen dataclass per stage, every field with its unit and why.

Loaded once at the boundary (CLI or flow), hashed into every cache key and into the run
manifest. Named presets (``tiny``, ``default``, ``paper``) replace edited constants; a TOML or
JSON file given with ``--config`` overrides individual fields (``[sampling] target_grasps = 500``).

All defaults are those of SPEC.md; where the paper and the spec differ, the comment says why.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class IngestConfig:
    """Mesh ingestion and normalisation (SPEC §3)."""

    scale_min_m: float = 0.6  # paper §III-A: longest bounding-box side drawn in [0.6, 1.0] m
    scale_max_m: float = 1.0  # ... objects above 1 m exceed a dual-arm workspace
    default_up: tuple[float, float, float] = (0.0, 0.0, 1.0)  # up-vector when no metadata gives one
    merge_tolerance_m: float = 1e-8  # vertices equal to this many decimals (file units) are
    #   merged, and faces lower than this are degenerate (dropped)
    min_area_m2: float = 1e-12  # a mesh with less total area than this is rejected as degenerate


@dataclass(frozen=True)
class SamplingConfig:
    """Block antipodal sampling of single grasps (SPEC §4, paper §III-B)."""

    gripper: str = "robotiq_2f85"  # gripper data file under da2_tasks/grippers/
    target_grasps: int = 1000  # g: collision-free single grasps per object (a cap, not a promise)
    blocks_per_axis: int = 3  # i: the bounding box is split into i×i×i blocks (paper §IV-A)
    cone_tan: float = 0.4  # γ = tan(α/2): friction-cone half-angle atan(γ) (paper §IV-A)
    ray_offset_m: float = 0.001  # the second contact must lie beyond 1 mm (skips self-hits)
    max_internal_passes: int = 3  # entry faces passed through on meshes with internal faces
    n_approach: int = 8  # approach directions tried per contact pair, evenly spaced
    approach_distance_m: float = 0.05  # pre-grasp back-off along −z checked for collisions
    dedup_center_m: float = 0.0025  # grasps closer than this (centre) ...
    dedup_axis_rad: float = 0.1  # ... and this (closing axis, sign-free) are duplicates
    max_rounds: int = 10  # sampling rounds per block before it is declared barren
    prior_yield: float = 0.5  # grasps per sampled point assumed for a block not yet sampled
    oversample: float = 1.2  # points drawn per block = missing grasps / yield × this
    max_points_per_block_round: int = 5000  # bounds one round's work per block
    barren_points: int = 2000  # a block with no grasp after this many points is barren
    area_estimate_points: int = 20000  # surface samples used to estimate each block's area share


@dataclass(frozen=True)
class PairConfig:
    """Pairing, dexterity measures and pruning (SPEC §5, paper §III-C)."""

    min_pair_distance_m: float = 0.05  # TCP centres closer than this cannot host two grippers
    omega_max: float = 1.0  # force-closure relaxation: keep ω < 1
    lambda_eps_m2: float = 1e-6  # λ_min(GGᵀ) ≥ ε guards rank deficiency only (SPEC §5: the
    #   authors' 0.01 exceeds max_width² and would reject every pair of a 2F-85)
    eigen_tol: float = 1e-6  # eigenvalues within tol·λ_max of λ_max span the major eigenspace
    max_pairs: int = 2001  # paper §III-C: at most 2001 pairs per object
    per_tercile: int = 667  # ... 667 from each ω-tercile
    prune_rank: str = "random"  # "random" (authors' code, keeps dexterity variety) or "msv"
    batch_pairs: int = 250_000  # pairs per vectorised batch (bounds memory: ~100 B per pair)
    threads: int = 0  # threads of the eigen kernels (results do not depend on it); 0 = all cores


@dataclass(frozen=True)
class ScoreConfig:
    """Combined score and classes (SPEC §5, paper §IV-C); applied in SQL."""

    alpha: float = 0.4  # weight of Q_for = 1 − ω
    beta: float = 0.5  # weight of Q_dex = σ_m / max σ_m
    gamma_w: float = 0.1  # weight of Q_tor = cos θ_G
    thresholds: str = "balanced"  # "balanced" (terciles of Q) or "paper" (the two below)
    paper_threshold_medium: float = 0.85  # paper §IV-C: Q ≥ this is medium ...
    paper_threshold_good: float = 0.92  # ... and Q ≥ this good (tuned to the authors' formulas)


@dataclass(frozen=True)
class SceneConfig:
    """Scene rendering (SPEC §6, paper §IV-A)."""

    scenes_per_object: int = 2  # rendered scenes per 'ok' object
    table_size_m: tuple[float, float, float] = (1.2, 1.2, 0.05)  # table box; its top is z = 0
    radius_min_m: float = 1.5  # camera distance to the look-at point (paper: 1.5–2.0 m)
    radius_max_m: float = 2.0
    elevation_min_deg: float = 10.0  # camera elevation above the table plane
    elevation_max_deg: float = 50.0
    second_azimuth_jitter_deg: float = 10.0  # antipodal camera: azimuth + 180° ± this
    second_elevation_jitter_deg: float = 10.0  # ... elevation ± this (clipped to the range)
    second_radius_jitter_m: float = 0.05  # ... radius ± this
    intrinsics: str = "kinect_azure"  # "kinect_azure" (1280×720) or "realsense" (640×480)
    depth_noise_m: float = 0.001  # σ of Gaussian depth noise on valid pixels
    depth_noise_clip_m: float = 0.005  # noise clipped at ± this
    voxel_size_m: float = 0.0  # 0 keeps the full cloud; > 0 stores a voxel-downsampled copy
    min_points: int = 20  # a pair is visible when both closing volumes hold ≥ this many points
    platform: str = "egl"  # PYOPENGL_PLATFORM: "egl" (default) or "osmesa"; used only when the
    #   environment variable is unset (the variable is the machine's choice and wins)
    znear_m: float = 0.05  # camera near clipping plane [m]: far below the 1.45 m minimum distance
    zfar_m: float = 6.0  # camera far plane [m]: beyond radius 2.05 m + the 1.2 m table diagonal;
    #   a tight range keeps the 24-bit depth buffer's resolution at ~µm
    canonical_ransac_iterations: int = 1000  # plane hypotheses tried on a real cloud (SPEC §7):
    #   three table points are drawn together with probability f³ (f ≈ 0.2 at 10° elevation)
    canonical_inlier_m: float = 0.005  # a point within this of a plane supports it [m]: the depth
    #   noise is clipped at 5 mm
    canonical_min_height_m: float = 0.006  # points this far above the support plane are object
    #   [m]: just above the inlier band (noise is clipped at 5 mm); thinner parts look like table
    canonical_sample_points: int = 4000  # points scoring each hypothesis (the refits use all)
    canonical_max_planes: int = 4  # planes peeled off by sequential RANSAC; the largest in area
    #   is the support (the table is larger than any face of a ≤ 1 m object)
    canonical_cell_m: float = 0.02  # grid cell measuring a plane's covered area [m]
    canonical_min_area_m2: float = 0.1  # a support plane covers at least this [m²] (a table)


@dataclass(frozen=True)
class RunConfig:
    """Everything a dataset run depends on. Its hash is part of every cache key."""

    seed: int = 0  # global seed; each object's RNG derives from (seed, mesh sha) — SPEC §9
    limit: int | None = None  # ingest at most this many source meshes (None: all)
    builtin_per_category: int = 2  # procedural objects generated per built-in category
    builtin_seed: int = 0  # seed of the procedural shapes (separate, so `seed` keeps the objects)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    scenes: SceneConfig = field(default_factory=SceneConfig)
    physics: PhysicsConfig = field(default_factory=lambda: PhysicsConfig())
    reach: ReachConfig = field(default_factory=lambda: ReachConfig())

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def stage_hash(self, *stages: str) -> str:
        """Hash of the seed and the named stage sections only.

        A task's cache key uses the stages it depends on, so that changing a scene
        parameter does not invalidate the (expensive) grasp sampling.
        """
        blob = {"seed": self.seed, **{s: _result_fields(s, getattr(self, s)) for s in stages}}
        return _hash_json(blob)

    @property
    def config_hash(self) -> str:
        return _hash_json(self.to_dict())


# Fields that change how a stage runs but never what it produces: left out of cache keys, so
# running with other settings reuses the cache.
EXECUTION_ONLY_FIELDS: dict[str, frozenset[str]] = {
    "pairs": frozenset({"threads"}),
    "reach": frozenset({"batch_checks"}),
}


def _result_fields(stage: str, section: Any) -> dict[str, Any]:
    fields = dataclasses.asdict(section)
    for name in EXECUTION_ONLY_FIELDS.get(stage, ()):
        fields.pop(name, None)
    return fields


def _hash_json(blob: Any) -> str:
    text = json.dumps(blob, sort_keys=True, separators=(",", ":"), default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


PRESETS: dict[str, dict[str, Any]] = {
    # Seconds on a laptop: for tests and smoke runs.
    "tiny": {
        "limit": 6,
        "builtin_per_category": 1,
        "sampling": {"target_grasps": 150, "area_estimate_points": 5000},
        "pairs": {"max_pairs": 300, "per_tercile": 100},
        "scenes": {"scenes_per_object": 1, "intrinsics": "realsense"},
    },
    # The embedded default set at the paper's per-object sizes.
    "default": {},
    # The paper's numbers where they differ from the default (§IV-A: 380+19 training scenes).
    "paper": {"scenes": {"scenes_per_object": 8}, "score": {"thresholds": "paper"}},
}


def _merge(base: Any, overrides: dict[str, Any]) -> Any:
    updates = {}
    for key, value in overrides.items():
        if not hasattr(base, key):
            raise ValueError(f"unknown config field {type(base).__name__}.{key}")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ValueError(f"config section {key!r} must be a table, got {value!r}")
            value = _merge(current, value)
        elif isinstance(current, tuple):
            value = tuple(value)
        updates[key] = value
    return dataclasses.replace(base, **updates)


def load_config(preset: str = "default", path: Path | None = None, **overrides: Any) -> RunConfig:
    """Build a RunConfig from a preset, an optional TOML/JSON file, then keyword overrides."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    config = _merge(RunConfig(), PRESETS[preset])
    if path is not None:
        text = Path(path).read_text()
        data = json.loads(text) if str(path).endswith(".json") else tomllib.loads(text)
        config = _merge(config, data)
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return _merge(config, overrides)


def load_config_dict(data: dict[str, Any]) -> RunConfig:
    """Rebuild a RunConfig from ``RunConfig.to_dict()`` (e.g. a flow parameter)."""
    return _merge(RunConfig(), data)


@dataclass(frozen=True)
class InteropConfig:
    """Exports and imports (``da2 export`` / ``da2 import``): frames, physical properties and
    tolerances of the DA² authors' h5, ACRONYM's h5 and our Parquet layout (SPEC §1, §2)."""

    gripper: str = "robotiq_2f85"  # our gripper model (max width for end_points, finger span)
    da2_mesh_offset_m: float = 0.0675  # the authors' robotiq_85 T_mesh_gripper: the mesh frame's
    #   origin lies this far behind the TCP along the approach (their marker's finger length)
    acronym_tcp_depth_m: float = 0.1034  # ACRONYM's gripper frame (Franka-panda hand base, +z
    #   approach, x closing) has its fingertip centre this far along +z: Franka's documented
    #   hand → TCP offset, which ACRONYM consumers (Contact-GraspNet) use; ACRONYM's marker
    #   fingers span z ∈ [0.066, 0.112] m, so our contacts land between them
    density_kg_m3: float = 150.0  # object/density of ACRONYM exports: the value of every ACRONYM
    #   file we inspected (its example mug and table); mass = density × volume
    dedup_decimals: int = 9  # without da2py/grasp_ids, arms equal to this many decimals
    #   (metres, rotation entries) are one single grasp
    import_seed: int = -1  # objects.seed of imported rows: not produced by a seeded run
    match_tol: float = 1e-9  # an imported file whose sorted ω and σ_m equal an object's to this
    #   (dimensionless / m; stored as float64, exact to ~1e-15) holds that object's pairs


@dataclass(frozen=True)
class PhysicsConfig:
    """Force-optimised payload labels (minimum-peak-force problem, Boyd & Wegbreit 2007)."""

    mu: float = 0.4  # Coulomb friction coefficient [1]: DG16M's μ, and the sampler's cone_tan
    f_max_n: float = 60.0  # largest force one contact may apply [N] (DG16M: 60 N per contact)
    payload_kg: float = 6.0  # mass a pair must hold for payload_ok [kg] (DG16M: 6 kg)
    gravity: float = 9.81  # gravitational acceleration [m/s²]; the weight acts at the centre of
    #   mass, the object frame's origin (SPEC §1)
    torsion_m: float = 0.0  # soft-finger torsion [m]: > 0 lets a contact apply a moment τ about
    #   its normal with ‖(f_t, τ/e)‖ ≤ μ f_n (e = this, ~ the pad's contact radius); 0 = point
    #   contacts with friction, as DG16M
    tilt_deg: float = 0.0  # tilted-gravity margin [deg]: > 0 also requires holding the weight
    #   with gravity tilted this far (arm accelerations, a tilted lift); 0 = gravity along −z
    tilt_directions: int = 4  # azimuths of the tilted gravity directions [1] (a polygonal
    #   approximation of the cone of directions; used only when tilt_deg > 0)
    solver_tol: float = 1e-8  # Clarabel's gap and feasibility tolerances [1]: s* to ~1e-7 N/kg
    screen_margin: float = 1e-6  # relative band around f_max / payload_kg [1] where the screen's
    #   bounds never decide (rounding); those pairs go to the exact solver
    # simulated lifts (da2 lift, MuJoCo; opt-in)
    lift_pairs_per_object: int = 20  # pairs simulated per object, stratified by tercile and
    #   max_payload_kg (the issue asks for ≥ 20)
    grip_force_n: float = 60.0  # force limit of each jaw's actuator [N]: each pad presses with
    #   this once closed (f_max of the payload stage)
    lift_height_m: float = 0.20  # the grippers' mocap targets rise this far [m]
    success_rise_m: float = 0.15  # the object must rise at least this [m]
    max_slip_m: float = 0.02  # ... and move at most this relative to each gripper base [m]
    max_slip_deg: float = 10.0  # ... and turn at most this relative to each gripper base [deg]
    lift_timestep_s: float = 0.002  # MuJoCo time step [s]
    lift_close_s: float = 0.5  # closing phase, gravity off (the object at rest) [s]
    lift_settle_s: float = 0.3  # gravity on, grippers still [s]
    lift_raise_s: float = 1.0  # the lift (smooth-step profile) [s]
    lift_hold_s: float = 0.5  # hold at the top [s]
    lift_jaw_kp: float = 10000.0  # jaw position-servo gain [N/m]: with its target 2 cm past
    #   closed, the force limit, not the gain, sets the grip force
    lift_jaw_damping: float = 50.0  # jaw joint damping [N s/m]: the jaws close without bouncing
    lift_gripper_mass_kg: float = 0.9  # each floating gripper's mass [kg] (a 2F-85: ~0.9 kg)
    lift_weld_solref: tuple[float, float] = (0.02, 1.0)  # mocap weld (time constant [s],
    #   damping ratio): the wrist compliance
    patch_margin_m: float = 0.02  # the object's collision part per grasp: mesh vertices within
    #   this of the contact segment [m] (the pads are 2.2 × 5.3 cm)


@dataclass(frozen=True)
class ReachConfig:
    """Dual-arm reachability of each scene's pairs (README "Dual-arm reachability")."""

    setup: str = (
        "ur5e_pair"  # arm setup file under da2_tasks/reach/arms/ (two arms, bases, capsules)
    )
    arm_margin_m: float = 0.02  # arm–arm capsule clearance must exceed this [m]: capsules are
    # already ~1 cm fatter than the links; 2 cm more absorbs controller tracking error
    pregrasp_distance_m: float = 0.05  # pre-grasp: the TCP backed off this far along its −z [m]
    # (the grasp stages' approach_distance_m), reached on the same IK branch
    pregrasp_max_joint_step_rad: float = 0.6  # grasp and pre-grasp solutions are one branch when no
    # joint differs by more than this [rad]: a 5 cm move needs ~0.1 rad away from singularities,
    # while another branch differs by > 1 rad in some joint
    table_clearance_m: float = 0.01  # link capsules must stay this far above the table and off
    # the pedestals [m], at the grasp and at the pre-grasp
    object_clearance_m: float = 0.005  # link capsules (not the gripper, whose boxes the grasp
    # stages check) must stay this far from the object's cloud [m]: ~5σ of the 1 mm depth noise
    sample_spacing_m: float = 0.02  # capsule axes are sampled this densely for the table and
    # cloud distances [m]; the result is a lower bound, at most half of this too small
    clearance_horizon_m: float = 0.05  # table and object clearances are searched up to this [m]
    # and stored capped at it: the checks need ≤ 1 cm, and a short search keeps them fast
    cloud_voxel_m: float = 0.01  # voxel of the fine distance grid of the cloud [m]: points it
    # proves farther than the decision distance skip the exact k-d tree (speed only)
    cull_voxel_m: float = 0.02  # voxel of the coarse distance grid that skips whole capsules
    # certainly far from the cloud [m] (speed only)
    batch_checks: int = 20_000  # configuration pairs per vectorised arm–arm batch (memory:
    # ~100 capsule pairs × ~25 float64 temporaries ≈ 400 MB at this size); results do not
    # depend on it

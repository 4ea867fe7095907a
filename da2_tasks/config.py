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
    compaction: CompactionConfig = field(default_factory=lambda: CompactionConfig())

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
EXECUTION_ONLY_FIELDS: dict[str, frozenset[str]] = {"pairs": frozenset({"threads"})}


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
class CompactionConfig:
    """The compacted query layer (``da2_tasks/store/compact.py``): how shards are packed."""

    part_rows: int = 1_000_000  # rows per compacted Parquet file at most [rows]; few files keep
    # a connection's setup cheap (one footer each), and one object's rows never span two files
    row_group_rows: int = 122_880  # rows per Parquet row group [rows]: DuckDB's own vector-
    # aligned row-group size, so its scans parallelise per group and prune by min/max stats
    small_part_fraction: float = 0.5  # a part under this fraction of part_rows is re-packed at
    # the next compaction [1], so incremental runs never leave a trail of tiny files
    keep_versions: int = 2  # compacted versions kept on disk (current + previous) [count], so a
    # reader that bound its views just before a compaction still finds its files
    read_threads: int = 8  # threads reading changed shards during a compaction [count]: file
    # opening is I/O-bound and pyarrow releases the GIL
    racy_margin_s: float = 0.05  # a table folder's mtime is recorded once it is this old [s]:
    # file-system timestamps tick coarsely (a jiffy, ≤ 10 ms), so a write just after the
    # compaction read it must not get the same timestamp and go unnoticed by the views

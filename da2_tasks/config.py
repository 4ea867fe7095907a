"""Configuration: one frozen dataclass per stage, every field with its unit and why.

Loaded once at the boundary (CLI or flow), hashed into every cache key and into the run
manifest. Named presets (``tiny``, ``default``, ``paper``) replace edited constants; a TOML or
JSON file given with ``--config`` overrides individual fields (``[sampling] target_grasps = 500``).

All defaults are those of SPEC.md; where the paper and the spec differ, the comment says why.

Validation (``validate``, run by every loader before any task): every field's value must have
the field's annotated type, and lie in the range or set declared next to it. The pattern for
a new section — nothing else to register::

    @dataclass(frozen=True)
    class MyConfig:
        n_items: PosInt = 10  # an int ≥ 1 (aliases: PosInt, NonNegInt, PosFloat, NonNegFloat,
        #   UnitFloat, Seed)
        ratio: Annotated[float, Range(0.0, 1.0, high_open=True)] = 0.5  # 0 ≤ ratio < 1
        mode: Annotated[str, OneOf("fast", "exact")] = "fast"
        size_m: tuple[float, float, float] = (1.0, 1.0, 1.0)  # type (and length) checked only

Supported types: int (bool refused), float (an int is accepted and stored as a float), str,
bool, ``X | None``, fixed-length ``tuple[...]`` and nested config dataclasses. A wrong value
raises ConfigError with one line naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any


class ConfigError(ValueError):
    """A configuration that cannot be used: the message is one line naming the field."""


@dataclass(frozen=True)
class Range:
    """Allowed numeric interval of a field, declared in its annotation (None: unbounded)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def allows(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return not (
            self.high is not None and (value >= self.high if self.high_open else value > self.high)
        )

    def describe(self) -> str:
        low = "-inf" if self.low is None else _number(self.low)
        high = "inf" if self.high is None else _number(self.high)
        return f"{'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"


def _number(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


@dataclass(frozen=True)
class OneOf:
    """The values a string field may take, declared in its annotation."""

    values: tuple[str, ...]

    def __init__(self, *values: str) -> None:
        object.__setattr__(self, "values", values)


MAX_SEED = 2**63 - 1  # seeds are stored as int64 (runs.seed) and feed numpy's SeedSequence
PosInt = Annotated[int, Range(1)]
NonNegInt = Annotated[int, Range(0)]
PosFloat = Annotated[float, Range(0.0, low_open=True)]
NonNegFloat = Annotated[float, Range(0.0)]
UnitFloat = Annotated[float, Range(0.0, 1.0)]
Seed = Annotated[int, Range(0, MAX_SEED)]
Elevation = Annotated[float, Range(0.0, 90.0)]  # degrees above the table plane


@dataclass(frozen=True)
class IngestConfig:
    """Mesh ingestion and normalisation (SPEC §3)."""

    scale_min_m: PosFloat = 0.6  # paper §III-A: longest bounding-box side drawn in [0.6, 1.0] m
    scale_max_m: PosFloat = 1.0  # ... objects above 1 m exceed a dual-arm workspace
    default_up: tuple[float, float, float] = (0.0, 0.0, 1.0)  # up-vector when no metadata gives one
    merge_tolerance_m: Annotated[float, Range(0.0, 1.0, low_open=True)] = 1e-8  # vertices equal
    #   to this many decimals (file units) are
    #   merged, and faces lower than this are degenerate (dropped)
    min_area_m2: NonNegFloat = 1e-12  # less total area than this: rejected as degenerate


@dataclass(frozen=True)
class SamplingConfig:
    """Block antipodal sampling of single grasps (SPEC §4, paper §III-B)."""

    gripper: str = "robotiq_2f85"  # gripper data file under da2_tasks/grippers/
    target_grasps: PosInt = 1000  # g: collision-free grasps per object (a cap, not a promise)
    blocks_per_axis: Annotated[int, Range(1, 100)] = 3  # i: the bounding box is split into i×i×i
    #   blocks (paper §IV-A)
    cone_tan: PosFloat = 0.4  # γ = tan(α/2): friction-cone half-angle atan(γ) (paper §IV-A)
    ray_offset_m: NonNegFloat = 0.001  # the second contact must lie beyond 1 mm (skips self-hits)
    max_internal_passes: NonNegInt = 3  # entry faces passed through on meshes with internal faces
    n_approach: PosInt = 8  # approach directions tried per contact pair, evenly spaced
    approach_distance_m: NonNegFloat = 0.05  # pre-grasp back-off along −z checked for collisions
    dedup_center_m: NonNegFloat = 0.0025  # grasps closer than this (centre) ...
    dedup_axis_rad: NonNegFloat = 0.1  # ... and this (closing axis, sign-free) are duplicates
    max_rounds: PosInt = 10  # sampling rounds per block before it is declared barren
    prior_yield: PosFloat = 0.5  # grasps per sampled point assumed for a block not yet sampled
    oversample: Annotated[float, Range(1.0)] = 1.2  # points per block = missing / yield × this
    max_points_per_block_round: PosInt = 5000  # bounds one round's work per block
    barren_points: PosInt = 2000  # a block with no grasp after this many points is barren
    area_estimate_points: PosInt = 20000  # surface samples used to estimate each block's area share


@dataclass(frozen=True)
class PairConfig:
    """Pairing, dexterity measures and pruning (SPEC §5, paper §III-C)."""

    min_pair_distance_m: NonNegFloat = 0.05  # TCP centres closer than this cannot host two grippers
    omega_max: PosFloat = 1.0  # force-closure relaxation: keep ω < 1
    lambda_eps_m2: NonNegFloat = 1e-6  # λ_min(GGᵀ) ≥ ε guards rank deficiency only (SPEC §5: the
    #   authors' 0.01 exceeds max_width² and would reject every pair of a 2F-85)
    eigen_tol: UnitFloat = 1e-6  # eigenvalues within tol·λ_max of λ_max span the major eigenspace
    max_pairs: PosInt = 2001  # paper §III-C: at most 2001 pairs per object
    per_tercile: PosInt = 667  # ... 667 from each ω-tercile
    prune_rank: Annotated[str, OneOf("random", "msv")] = "random"  # "random" (authors' code,
    #   keeps dexterity variety) or "msv"
    batch_pairs: PosInt = 250_000  # pairs per vectorised batch (bounds memory: ~100 B per pair)
    threads: NonNegInt = 0  # eigen-kernel threads (results do not depend on it); 0 = all cores


@dataclass(frozen=True)
class ScoreConfig:
    """Combined score and classes (SPEC §5, paper §IV-C); applied in SQL."""

    alpha: NonNegFloat = 0.4  # weight of Q_for = 1 − ω
    beta: NonNegFloat = 0.5  # weight of Q_dex = σ_m / max σ_m
    gamma_w: NonNegFloat = 0.1  # weight of Q_tor = cos θ_G
    thresholds: Annotated[str, OneOf("balanced", "paper")] = "balanced"  # "balanced" (terciles of
    #   Q) or "paper" (the two below)
    paper_threshold_medium: UnitFloat = 0.85  # paper §IV-C: Q ≥ this is medium ...
    paper_threshold_good: UnitFloat = 0.92  # ... and Q ≥ this good (tuned to the authors' formulas)


@dataclass(frozen=True)
class SceneConfig:
    """Scene rendering (SPEC §6, paper §IV-A)."""

    scenes_per_object: Annotated[int, Range(0, 1000)] = 2  # rendered scenes per 'ok' object
    table_size_m: tuple[float, float, float] = (1.2, 1.2, 0.05)  # table box; its top is z = 0
    radius_min_m: PosFloat = 1.5  # camera distance to the look-at point (paper: 1.5–2.0 m)
    radius_max_m: PosFloat = 2.0
    elevation_min_deg: Elevation = 10.0  # camera elevation above the table plane
    elevation_max_deg: Elevation = 50.0
    second_azimuth_jitter_deg: Annotated[float, Range(0.0, 180.0)] = 10.0  # antipodal camera:
    #   azimuth + 180° ± this
    second_elevation_jitter_deg: Elevation = 10.0  # ... elevation ± this (clipped to the range)
    second_radius_jitter_m: NonNegFloat = 0.05  # ... radius ± this
    intrinsics: Annotated[str, OneOf("kinect_azure", "realsense")] = "kinect_azure"  # (1280×720)
    #   or "realsense" (640×480): the presets of da2_tasks/scenes/cameras.py INTRINSICS
    depth_noise_m: NonNegFloat = 0.001  # σ of Gaussian depth noise on valid pixels
    depth_noise_clip_m: NonNegFloat = 0.005  # noise clipped at ± this
    voxel_size_m: NonNegFloat = 0.0  # 0 keeps the full cloud; > 0 stores a voxel-downsampled copy
    min_points: NonNegInt = 20  # a pair is visible when both closing volumes hold ≥ this
    platform: Annotated[str, OneOf("egl", "osmesa")] = "egl"  # PYOPENGL_PLATFORM: "egl" (default)
    #   or "osmesa"; used only when the
    #   environment variable is unset (the variable is the machine's choice and wins)
    znear_m: PosFloat = 0.05  # camera near clipping plane [m]: far below the 1.45 m minimum
    zfar_m: PosFloat = 6.0  # camera far plane [m]: beyond radius 2.05 m + the 1.2 m table diagonal;
    #   a tight range keeps the 24-bit depth buffer's resolution at ~µm
    canonical_ransac_iterations: PosInt = 1000  # plane hypotheses tried on a real cloud (SPEC §7):
    #   three table points are drawn together with probability f³ (f ≈ 0.2 at 10° elevation)
    canonical_inlier_m: PosFloat = 0.005  # a point within this of a plane supports it [m]: the
    #   depth
    #   noise is clipped at 5 mm
    canonical_min_height_m: NonNegFloat = 0.006  # points this far above the support plane are
    #   object
    #   [m]: just above the inlier band (noise is clipped at 5 mm); thinner parts look like table
    canonical_sample_points: Annotated[int, Range(3)] = 4000  # points scoring each hypothesis
    #   (the refits use all)
    canonical_max_planes: PosInt = 4  # planes peeled off by sequential RANSAC; the largest in area
    #   is the support (the table is larger than any face of a ≤ 1 m object)
    canonical_cell_m: PosFloat = 0.02  # grid cell measuring a plane's covered area [m]
    canonical_min_area_m2: NonNegFloat = 0.1  # a support plane covers at least this [m²] (a table)


@dataclass(frozen=True)
class RunConfig:
    """Everything a dataset run depends on. Its hash is part of every cache key."""

    seed: Seed = 0  # global seed; each object's RNG derives from (seed, mesh sha) — SPEC §9
    limit: PosInt | None = None  # ingest at most this many source meshes (None: all)
    builtin_per_category: Annotated[int, Range(1, 1000)] = 2  # procedural objects generated per
    #   built-in category
    builtin_seed: Seed = 0  # seed of the procedural shapes (separate, so `seed` keeps the objects)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    scenes: SceneConfig = field(default_factory=SceneConfig)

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


def _merge(base: Any, overrides: dict[str, Any], where: str = "") -> Any:
    """``base`` with ``overrides`` applied (unchecked: ``validate`` checks the result)."""
    updates = {}
    names = {f.name for f in dataclasses.fields(base)}
    for key, value in overrides.items():
        name = f"{where}{key}"
        if key not in names:
            known = ", ".join(sorted(names))
            raise ConfigError(f"unknown config field {name!r} (known here: {known})")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"config section {name!r} must be a table, got {value!r}")
            value = _merge(current, value, f"{name}.")
        updates[key] = value
    return dataclasses.replace(base, **updates)


def _check(hint: Any, value: Any, name: str) -> Any:
    """``value`` checked against a field's annotation (and coerced: int → float, list →
    tuple); raises ConfigError naming the field, the value and what is allowed."""
    constraints: tuple = ()
    if typing.get_origin(hint) is Annotated:
        hint, *rest = typing.get_args(hint)
        constraints = tuple(rest)
    origin, args = typing.get_origin(hint), typing.get_args(hint)

    def bad(allowed: str) -> ConfigError:
        return ConfigError(f"config field {name!r} = {value!r}: expected {allowed}")

    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        hint = inner if not constraints else Annotated[inner, *constraints]
        return _check(hint, value, name)
    if dataclasses.is_dataclass(hint):
        if type(value) is not hint:
            raise bad(f"a [{name}] section")
        return validate(value, f"{name}.")
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise bad(f"a list of {len(args)} values")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_check(a, v, f"{name}[{i}]") for i, (a, v) in pairs)
    if hint is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        value = float(value)
    elif hint is str and not isinstance(value, str):
        raise bad("a string")
    for constraint in constraints:
        if isinstance(constraint, Range) and not constraint.allows(value):
            kind = "an integer" if hint is int else "a number"
            raise bad(f"{kind} in {constraint.describe()}")
        if isinstance(constraint, OneOf) and value not in constraint.values:
            raise bad("one of " + ", ".join(repr(v) for v in constraint.values))
    return value


def validate(config: Any, where: str = "") -> Any:
    """Check every field of a config dataclass (recursively) against its annotation and its
    declared Range/OneOf; returns the config with values coerced (int → float, list →
    tuple). Raises ConfigError, one line naming the first bad field."""
    hints = typing.get_type_hints(type(config), include_extras=True)
    updates = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        checked = _check(hints[f.name], value, f"{where}{f.name}")
        if checked is not value:
            updates[f.name] = checked
    return dataclasses.replace(config, **updates) if updates else config


def _read_file(path: Path) -> dict[str, Any]:
    """A TOML or JSON config file; ConfigError (one line) when missing or unparsable."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except OSError as error:
        raise ConfigError(f"config file {path}: {error.strerror or error}") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as error:
        kind = "JSON" if path.suffix == ".json" else "TOML"
        raise ConfigError(f"config file {path}: {kind} syntax error: {error}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: expected a table of fields")
    return data


def load_config(preset: str = "default", path: Path | None = None, **overrides: Any) -> RunConfig:
    """Build a RunConfig from a preset, an optional TOML/JSON file, then keyword overrides;
    validated (``validate``) before it is returned. Raises ConfigError."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    config = _merge(RunConfig(), PRESETS[preset])
    if path is not None:
        config = _merge(config, _read_file(path))
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return validate(_merge(config, overrides))


def load_config_dict(data: dict[str, Any]) -> RunConfig:
    """Rebuild a RunConfig from ``RunConfig.to_dict()`` (e.g. a flow parameter), validated."""
    return validate(_merge(RunConfig(), data))

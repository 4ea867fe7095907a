"""Configuration: one frozen dataclass per stage, every field with its unit and why.

Loaded once at the boundary (CLI or flow), hashed into every cache key and into the run
manifest. Named presets (``tiny``, ``default``, ``paper``) replace edited constants; a TOML or
JSON file given with ``--config`` overrides individual fields (``[sampling] target_grasps = 500``).

All defaults are those of docs/spec.md; where the paper and the spec differ, the comment says why
(docs/departures.md collects the departures).

Validation (``validate``, run by every loader before any task, and by every ``da2`` flag that
sets a field — ``flows/cli/common.py`` ``flag``): every field's value must have the field's
annotated type, and lie in the range or set declared in its annotation. Every float is finite
(NaN and ±inf are refused wherever they come from). The pattern for a new section — nothing else
to register::

    @dataclass(frozen=True)
    class MyConfig:
        # Items per batch [count] (aliases: PosInt, NonNegInt, PosFloat, NonNegFloat, UnitFloat,
        # Seed).
        n_items: PosInt = 10
        # Share kept [1]: 0 ≤ ratio < 1.
        ratio: Annotated[float, Range(0.0, 1.0, high_open=True)] = 0.5
        mode: Annotated[str, OneOf("fast", "exact")] = "fast"
        # Box size [m]: three positive numbers (``tuple[X, ...]``: any length).
        size_m: tuple[PosFloat, PosFloat, PosFloat] = (1.0, 1.0, 1.0)

Supported types: int (bool refused), float (an int is accepted and stored as a float), str,
bool, ``X | None``, ``tuple[...]`` (fixed length, or ``tuple[X, ...]``) and nested config
dataclasses. Constraints: ``Range`` (numbers), ``OneOf`` (strings), ``NotIn`` (values excluded
from a range), ``DataFile`` (the name of a data file shipped in the package), ``GripperSpec`` (a
library gripper's name or a gripper file's path). A wrong value raises ConfigError with one line
naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar

PACKAGE_DIR = Path(__file__).parent  # da2_tasks/: DataFile folders are relative to it
S = TypeVar("S")  # a config section type (load_section)


class ConfigError(ValueError):
    """A configuration that cannot be used: the message is one line naming the field.

    expected : what the field allows ("an integer in [1, inf)"), for messages that name the
        value's origin another way (a ``da2`` flag); "" when the problem is not the value's.
    """

    def __init__(self, message: str, expected: str = "") -> None:
        super().__init__(message)
        self.expected = expected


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
        opening = "(" if self.low_open or self.low is None else "["
        closing = ")" if self.high_open or self.high is None else "]"
        return f"{opening}{low}, {high}{closing}"


def _number(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


@dataclass(frozen=True)
class OneOf:
    """The values a string field may take, declared in its annotation."""

    values: tuple[str, ...]

    def __init__(self, *values: str) -> None:
        object.__setattr__(self, "values", values)


@dataclass(frozen=True)
class NotIn:
    """Values a numeric field may not take although its Range holds them (``workers``: -1 or
    ≥ 1, not 0)."""

    values: tuple[float, ...]

    def __init__(self, *values: float) -> None:
        object.__setattr__(self, "values", values)


@dataclass(frozen=True)
class DataFile:
    """A string field naming a data file shipped in the package: ``<folder>/<value><suffix>``
    under da2_tasks/ (a gripper, an arm setup). Its choices are the files present."""

    folder: str
    suffix: str = ".json"

    @property
    def values(self) -> tuple[str, ...]:
        files = (PACKAGE_DIR / self.folder).glob(f"*{self.suffix}")
        return tuple(sorted(p.name.removesuffix(self.suffix) for p in files))


GRIPPER_DIR = PACKAGE_DIR / "grasps" / "grippers"  # the gripper library: <NAME>.json files


@dataclass(frozen=True)
class GripperSpec:
    """A string field naming a gripper (docs/grippers.md): a library NAME (a file of
    ``GRIPPER_DIR``) or the path of a user's gripper file (anything with a directory part or a
    ``.json`` suffix). A relative path is taken from the working directory when the config is
    loaded and stored absolute, so that worker processes (and Dask workers on other machines,
    which see the file at the same path) read the same file. In hashes a path is replaced by
    its file's content hash (``hashed``): a moved file keeps its cache, an edited one re-runs
    what depends on it. Validation checks that the name or the file exists; what the file
    holds is checked where it is loaded (``da2_tasks.grasps.gripper.load_gripper``; the CLI
    loads it before any run: flows/cli/common.py)."""

    @staticmethod
    def is_path(value: str) -> bool:
        """Whether ``value`` is a path (a directory part or a ``.json`` suffix), not a name."""
        candidate = Path(value)
        return candidate.suffix == ".json" or len(candidate.parts) > 1

    @staticmethod
    def library() -> tuple[str, ...]:
        """The names of the library's grippers."""
        return tuple(sorted(p.stem for p in GRIPPER_DIR.glob("*.json")))

    @staticmethod
    def path(value: str) -> Path:
        """The file ``value`` names. Raises FileNotFoundError naming the missing file, or the
        library's grippers."""
        if GripperSpec.is_path(value):
            if not Path(value).is_file():
                raise FileNotFoundError(f"gripper file {value!r} not found")
            return Path(value)
        path = GRIPPER_DIR / f"{value}.json"
        if not path.is_file():
            known = list(GripperSpec.library())
            raise FileNotFoundError(f"unknown gripper {value!r}; known grippers: {known}")
        return path

    @staticmethod
    def sha256(value: str) -> str:
        """Content hash (16 hex digits) of the file ``value`` names."""
        return hashlib.sha256(GripperSpec.path(value).read_bytes()).hexdigest()[:16]

    def resolve(self, value: str) -> str:
        """``value`` as stored: a library name as given, a path made absolute."""
        return str(Path(value).expanduser().absolute()) if self.is_path(value) else value

    def problem(self, value: str) -> str | None:
        """What ``value`` would have to be when it names no gripper (one line: the library's
        names for an unknown name), or None."""
        if self.is_path(value):
            return None if Path(value).is_file() else "an existing gripper file (no such file)"
        if value in self.library():
            return None
        names = ", ".join(repr(name) for name in self.library())
        return f"one of {names} (the library) or a gripper file's path"

    @staticmethod
    def hashed(value: str) -> str:
        """What hashes hold for ``value``: a library name itself (the keys it always had), a
        file's ``sha256:<content hash>``, never its path."""
        return f"sha256:{GripperSpec.sha256(value)}" if GripperSpec.is_path(value) else value


MAX_SEED = 2**63 - 1  # seeds are stored as int64 (runs.seed) and feed numpy's SeedSequence
PosInt = Annotated[int, Range(1)]
NonNegInt = Annotated[int, Range(0)]
PosFloat = Annotated[float, Range(0.0, low_open=True)]
NonNegFloat = Annotated[float, Range(0.0)]
UnitFloat = Annotated[float, Range(0.0, 1.0)]
Seed = Annotated[int, Range(0, MAX_SEED)]
Elevation = Annotated[float, Range(0.0, 90.0)]  # degrees above the table plane
# A share of a set [1], strictly between none and all.
OpenFraction = Annotated[float, Range(0.0, 1.0, low_open=True, high_open=True)]
# Threads of a thread pool [count]: -1 = every core (scipy's convention), else at least one.
Workers = Annotated[int, Range(-1), NotIn(0)]
PixelSize = tuple[PosInt, PosInt]  # an image's width × height [px]
Gripper = Annotated[str, GripperSpec()]  # a library gripper's name or a gripper file's path
# PYOPENGL_PLATFORM of offscreen rendering, used only when the environment variable is unset
# (the variable is the machine's choice and wins).
GLPlatform = Annotated[str, OneOf("egl", "osmesa")]


@dataclass(frozen=True)
class IngestConfig:
    """Mesh ingestion and normalisation (docs/spec.md §3)."""

    # Smallest longest bounding-box side an object is scaled to [m] (paper §III-A: drawn in
    # [0.6, 1.0] m).
    scale_min_m: PosFloat = 0.6
    # Largest longest side [m]: objects above 1 m exceed a dual-arm workspace.
    scale_max_m: PosFloat = 1.0
    # Up-vector of a mesh when no metadata gives one [1].
    default_up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    # Vertices equal to within this (file units) are merged, and faces smaller than this are
    # degenerate and dropped.
    merge_tolerance_m: Annotated[float, Range(0.0, 1.0, low_open=True)] = 1e-8
    # A mesh with less total area than this is rejected as degenerate [m²].
    min_area_m2: NonNegFloat = 1e-12


@dataclass(frozen=True)
class SamplingConfig:
    """Block antipodal sampling of single grasps (docs/spec.md §4, paper §III-B)."""

    # The gripper of every stage (docs/grippers.md): a library name (a file of
    # da2_tasks/grasps/grippers/, without .json) or the path of one's own gripper file: arm
    # A's, and arm B's unless gripper_b names another.
    gripper: Gripper = "robotiq_2f85"
    # Arm B's gripper (None: the same as `gripper`). Another gripper makes the pairs mixed:
    # grasps are sampled for each gripper (g each) and every pair holds one grasp of each —
    # docs/grippers.md "Mixed pairs".
    gripper_b: Gripper | None = None
    # g: collision-free grasps per object [count] (a cap, not a promise).
    target_grasps: PosInt = 1000
    # i: the bounding box is split into i×i×i blocks (paper §IV-A) [count].
    blocks_per_axis: Annotated[int, Range(1, 100)] = 3
    # γ = tan(α/2) [1]: the friction cone's half-angle is atan(γ) (paper §IV-A).
    cone_tan: PosFloat = 0.4
    # The second contact must lie beyond this along the ray [m]: skips the ray's self-hits.
    ray_offset_m: NonNegFloat = 0.001
    # Entry faces a ray passes through on meshes with internal faces [count].
    max_internal_passes: NonNegInt = 3
    # Approach directions tried per contact pair, evenly spaced [count].
    n_approach: PosInt = 8
    # Pre-grasp back-off along the TCP's −z that is checked for collisions [m].
    approach_distance_m: NonNegFloat = 0.05
    # Grasps whose TCP centres are closer than this [m] ...
    dedup_center_m: NonNegFloat = 0.0025
    # ... and whose closing axes (sign-free) differ by less than this [rad] are duplicates.
    dedup_axis_rad: NonNegFloat = 0.1
    # Sampling rounds per block before it is declared barren [count].
    max_rounds: PosInt = 10
    # Grasps per sampled point assumed for a block not yet sampled [1].
    prior_yield: PosFloat = 0.5
    # Points drawn per block = missing grasps / yield × this [1]; ≥ 1 so a round aims at least
    # at what is missing.
    oversample: Annotated[float, Range(1.0)] = 1.2
    # Points per block and round at most [count]: bounds one round's work.
    max_points_per_block_round: PosInt = 5000
    # A block with no grasp after this many points is barren [count].
    barren_points: PosInt = 2000
    # Surface samples estimating each block's share of the area [count].
    area_estimate_points: PosInt = 20000

    @property
    def grippers(self) -> tuple[str, ...]:
        """The run's grippers, arm A's first: one, or two when ``gripper_b`` names another
        (mixed pairs)."""
        if self.gripper_b is None or self.gripper_b == self.gripper:
            return (self.gripper,)
        return (self.gripper, self.gripper_b)


@dataclass(frozen=True)
class PairConfig:
    """Pairing, dexterity measures and pruning (docs/spec.md §5, paper §III-C)."""

    # TCP centres closer than this cannot host two grippers [m].
    min_pair_distance_m: NonNegFloat = 0.05
    # Force-closure relaxation: a pair is kept when ω < this [1].
    omega_max: PosFloat = 1.0
    # λ_min(GGᵀ) ≥ this guards against rank deficiency only [m²] (docs/spec.md §5: the
    # authors' 0.01 exceeds max_width² and would reject every pair of a 2F-85).
    lambda_eps_m2: NonNegFloat = 1e-6
    # Eigenvalues within this × λ_max of λ_max span the major eigenspace [1].
    eigen_tol: UnitFloat = 1e-6
    # Pairs kept per object at most (paper §III-C: 2001) [count] ...
    max_pairs: PosInt = 2001
    # ... 667 of them from each ω-tercile [count].
    per_tercile: PosInt = 667
    # Which pairs pruning keeps: "random" (the authors' code; keeps the dexterity variety) or
    # "msv" (the largest σ_m).
    prune_rank: Annotated[str, OneOf("random", "msv")] = "random"
    # Pairs per vectorised batch [count]: bounds memory at ~100 B per pair.
    batch_pairs: PosInt = 250_000
    # Threads of the eigen-kernel [count] (0 = every core); results do not depend on it.
    threads: NonNegInt = 0


@dataclass(frozen=True)
class ScoreConfig:
    """Combined score and classes (docs/spec.md §5, paper §IV-C); applied in SQL."""

    # Weight of Q_for = 1 − ω [1].
    alpha: NonNegFloat = 0.4
    # Weight of Q_dex = σ_m / max σ_m [1].
    beta: NonNegFloat = 0.5
    # Weight of Q_tor = cos θ_G [1].
    gamma_w: NonNegFloat = 0.1
    # Class thresholds: "balanced" (the terciles of Q) or "paper" (the two fields below).
    thresholds: Annotated[str, OneOf("balanced", "paper")] = "balanced"
    # Q ≥ this is 'medium' [1] (paper §IV-C) ...
    paper_threshold_medium: UnitFloat = 0.85
    # ... and Q ≥ this 'good' [1] (tuned to the authors' formulas).
    paper_threshold_good: UnitFloat = 0.92


@dataclass(frozen=True)
class SceneConfig:
    """Scene rendering (docs/spec.md §6, paper §IV-A)."""

    # Rendered scenes per 'ok' object [count].
    scenes_per_object: Annotated[int, Range(0, 1000)] = 2
    # The table box [m]; its top is z = 0.
    table_size_m: tuple[PosFloat, PosFloat, PosFloat] = (1.2, 1.2, 0.05)
    # Camera distance to the look-at point [m] (paper: 1.5–2.0 m), from ...
    radius_min_m: PosFloat = 1.5
    # ... to this [m].
    radius_max_m: PosFloat = 2.0
    # Camera elevation above the table plane [deg], from ...
    elevation_min_deg: Elevation = 10.0
    # ... to this [deg].
    elevation_max_deg: Elevation = 50.0
    # The antipodal camera's azimuth is the first's + 180° ± this [deg] ...
    second_azimuth_jitter_deg: Annotated[float, Range(0.0, 180.0)] = 10.0
    # ... its elevation ± this [deg] (clipped to the range) ...
    second_elevation_jitter_deg: Elevation = 10.0
    # ... and its radius ± this [m].
    second_radius_jitter_m: NonNegFloat = 0.05
    # Camera intrinsics: "kinect_azure" (1280×720) or "realsense" (640×480), the presets of
    # da2_tasks/scenes/cameras.py INTRINSICS.
    intrinsics: Annotated[str, OneOf("kinect_azure", "realsense")] = "kinect_azure"
    # σ of the Gaussian depth noise on valid pixels [m].
    depth_noise_m: NonNegFloat = 0.001
    # The noise is clipped at ± this [m].
    depth_noise_clip_m: NonNegFloat = 0.005
    # 0 keeps the full cloud; > 0 stores a copy voxel-downsampled on this grid [m].
    voxel_size_m: NonNegFloat = 0.0
    # A pair is visible when both closing volumes hold at least this many points [count].
    min_points: NonNegInt = 20
    # PYOPENGL_PLATFORM: "egl" or "osmesa", used only when the environment variable is unset.
    platform: GLPlatform = "egl"
    # Camera near clipping plane [m]: far below the 1.45 m minimum distance.
    znear_m: PosFloat = 0.05
    # Camera far plane [m]: beyond radius 2.05 m + the 1.2 m table diagonal; a tight range
    # keeps the 24-bit depth buffer's resolution at ~µm.
    zfar_m: PosFloat = 6.0
    # Plane hypotheses tried on a real cloud (docs/spec.md §7) [count]: three table points are
    # drawn together with probability f³ (f ≈ 0.2 at 10° elevation).
    canonical_ransac_iterations: PosInt = 1000
    # A point within this of a plane supports it [m]: the depth noise is clipped at 5 mm.
    canonical_inlier_m: PosFloat = 0.005
    # Points this far above the support plane are object [m]: just above the inlier band
    # (noise is clipped at 5 mm); thinner parts look like table.
    canonical_min_height_m: NonNegFloat = 0.006
    # Points scoring each hypothesis [count] (the refits use all); a plane needs three.
    canonical_sample_points: Annotated[int, Range(3)] = 4000
    # Planes peeled off by sequential RANSAC [count]; the largest in area is the support (the
    # table is larger than any face of a ≤ 1 m object).
    canonical_max_planes: PosInt = 4
    # Grid cell measuring a plane's covered area [m].
    canonical_cell_m: PosFloat = 0.02
    # A support plane covers at least this [m²] (a table).
    canonical_min_area_m2: NonNegFloat = 0.1


@dataclass(frozen=True)
class CompactionConfig:
    """The compacted query layer (``da2_tasks/store/compact.py``): how shards are packed."""

    # Rows per compacted Parquet file at most [rows]: few files keep a connection's setup cheap
    # (one footer each), and one object's rows never span two files.
    part_rows: PosInt = 1_000_000
    # Rows per Parquet row group [rows]: DuckDB's own vector-aligned row-group size, so its
    # scans parallelise per group and prune by min/max statistics.
    row_group_rows: PosInt = 122_880
    # A part under this fraction of part_rows is re-packed at the next compaction [1], so
    # incremental runs never leave a trail of tiny files (0: never re-packed).
    small_part_fraction: UnitFloat = 0.5
    # Compacted versions kept on disk (current + previous) [count], so a reader that bound its
    # views just before a compaction still finds its files; the current one is always kept.
    keep_versions: PosInt = 2
    # Threads reading changed shards during a compaction [count]: file opening is I/O-bound
    # and pyarrow releases the GIL.
    read_threads: PosInt = 8
    # A table folder's mtime is recorded once it is this old [s]: file-system timestamps tick
    # coarsely (a jiffy, ≤ 10 ms), so a write just after the compaction read it must not get
    # the same timestamp and go unnoticed by the views.
    racy_margin_s: NonNegFloat = 0.05
    # A committed query's result is stored with the compacted version (read back by the next
    # call) only up to this many rows [rows]: the report's aggregates are small; a bulk answer
    # (a training loader's 25 M rows) would copy the dataset at each call that asks for it.
    cache_max_rows: NonNegInt = 100_000
    # The run's end (flows.finish.warm_query_cache) stores the parameterless queries' results
    # up to this many rows [rows]: the bulk answers too (learning_samples, 25 M rows at 10 k
    # objects; payload_measures, 20 M), once per version, so a training run or the bootstrap
    # reads them back instead of re-joining and re-sorting.
    warm_max_rows: NonNegInt = 50_000_000


@dataclass(frozen=True)
class SelectConfig:
    """Best-pair selection on a raw camera cloud (docs/spec.md §8) and its closed-loop check.

    Geometry constants first (they change what is selected), then work bounds (they trade time
    for coverage), then execution-only settings.
    """

    # A cloud with fewer points is rejected [count]: RANSAC needs the table, and a ≥ 20-point
    # closing volume needs an object of hundreds of points.
    min_cloud_points: Annotated[int, Range(3)] = 500
    # RANSAC inlier band of the support plane [m] (docs/spec.md §8: 5 mm, the clipped depth
    # noise).
    plane_inlier_m: PosFloat = 0.005
    # The plane is fitted on one point per cell of this grid [m]: RANSAC scores hypotheses by
    # covered area anyway, and 300 k points cost 10× more for the same plane (inliers are then
    # re-selected on the full cloud).
    plane_fit_voxel_m: PosFloat = 0.01
    # RANSAC plane hypotheses [count] (as SceneConfig's: three table points are drawn together
    # with probability f³, f ≈ 0.2 at 10° elevation).
    plane_iterations: PosInt = 1000
    # Points scoring each hypothesis [count] (the refits use all): half of SceneConfig's 4000,
    # measured to find the same plane on the tiny scenes in half the time; a plane needs three.
    plane_sample_points: Annotated[int, Range(3)] = 2000
    # Points this far above the plane are object [m]: just above the 5 mm inlier band, as
    # SceneConfig.canonical_min_height_m.
    min_height_m: NonNegFloat = 0.006
    # Connectivity grid of "largest component" [m]: 26-connected cells of 1 cm join a surface
    # sampled every ~3 mm at 1.5–2 m across depth gaps of a few mm, and separate the object from
    # clutter ≥ 1 cm away.
    component_cell_m: PosFloat = 0.01
    # Other components with a point within this of the largest are the object too [m]:
    # occlusion splits an object (a stool's legs below its wide seat measured 11–17 cm from
    # it); clutter farther away drops out.
    component_gap_m: Annotated[float, Range(0.0, 1.0)] = 0.25
    # Object points are voxelised on this grid in the canonical frame [m] (docs/spec.md §7: the
    # grid of training, features.voxelise).
    voxel_size_m: PosFloat = 0.003
    # k of the PCA normals (docs/spec.md §8), oriented towards the camera [count]; a plane
    # needs three points.
    normal_neighbours: Annotated[int, Range(3)] = 30
    # γ = tan(α/2) of the antipodal test [1] (docs/spec.md §4, = SamplingConfig's).
    cone_tan: PosFloat = 0.4
    # First contacts drawn per cloud (voxels, without replacement) [count]: bounds the
    # antipodal search; ~10 % of a 1 m object's visible voxels.
    n_seeds: PosInt = 3000
    # Seeds: one voxel per occupied cell of this grid first [m], so thin legs and rims get
    # seeds beside a large seen face (a stool seat's top held 95 % of uniform seeds); 0: uniform
    # over the voxels.
    seed_cell_m: Annotated[float, Range(0.0, 0.2)] = 0.02
    # The closing ray's first sample, beyond the seed's own surface [m]: 2 voxels, more than
    # the 1 mm depth noise's 3σ.
    ray_start_m: NonNegFloat = 0.006
    # Spacing of the samples along the closing ray [m]: one voxel.
    ray_step_m: PosFloat = 0.003
    # A cloud point within this of a ray sample is the ray's hit [m]: one voxel (the grid
    # leaves at most ~2.6 mm between a surface and its nearest voxel).
    hit_radius_m: PosFloat = 0.003
    # Keep a seed whose closing ray meets no voxel: one camera sees one side of a part, so the
    # exit contact is hidden (measured on the tiny set: < 1 % of 3000 rays meet a voxel, and
    # none passes the cone test with signs). Its TCP is placed max_width/2 − finger_clearance_m
    # behind p1 along the ray; the closed loop tests what the hidden side does. False: only
    # fully seen antipodal pairs (docs/spec.md §8 literally).
    occluded_far_contact: bool = True
    # Gap between a seen contact and its finger pad [m].
    finger_clearance_m: NonNegFloat = 0.005
    # Contact pairs whose approaches are collision-checked (a random subset beyond) [count]:
    # 8 approaches each bound the checks to ~12 k poses; the free-space test keeps about a
    # fifth of the cloud-free poses, and 600 left half the scenes short of max_grasps
    # (bench/RESULTS.md, "bench_closed_loop").
    max_contact_pairs: PosInt = 1500
    # Approach directions tried per contact pair [count] (docs/spec.md §4's n_approach).
    n_approach: PosInt = 8
    # Pre-grasp back-off along −z whose swept boxes must hold no cloud point [m] (docs/spec.md
    # §4's approach_distance_m).
    approach_distance_m: NonNegFloat = 0.05
    # Collisions are first tested against one voxel per cell of this grid [m] (a subset of the
    # cloud, so a hit is a real hit); only the survivors see all points.
    coarse_voxel_m: PosFloat = 0.01
    # Every gripper box (approach included) stays this far above the estimated plane [m]: the
    # plane is known to the 5 mm inlier band.
    table_clearance_m: NonNegFloat = 0.005
    # A closing volume must hold at least this many voxels [count] (docs/spec.md §7
    # min_points).
    min_points: NonNegInt = 20
    # "fused": every camera cloud given (the paper's two antipodal views) in one frame, each
    # voxel's normal towards its own camera; "first": the first camera alone (docs/spec.md §8).
    cameras: Annotated[str, OneOf("fused", "first")] = "fused"
    # "reject": a grasp whose boxes or approach sweep reach space no camera saw as free is
    # dropped (learning/freespace.py; needs each camera's intrinsics); "ignore": only seen
    # points count as obstacles.
    unseen_space: Annotated[str, OneOf("reject", "ignore")] = "reject"
    # A point is seen free when the camera's depth there exceeds its depth by more than this
    # [m]: the depth noise's 5 mm clip, so a point seen free is free under that noise.
    freespace_margin_m: Annotated[float, Range(0.0, 0.1)] = 0.005
    # Grid of the sample points in each swept gripper box [m]: 1 cm, about 1 500 samples per
    # gripper; each lies ≥ half a cell inside its box, so a pad 2.5 mm beside a seen contact is
    # not tested against it.
    freespace_spacing_m: Annotated[float, Range(0.001, 0.1)] = 0.01
    # Each pixel's depth is the minimum over a (2r + 1)² window [px]: a sample beside a
    # silhouette meets the nearer surface (a sample projects anywhere within its pixel).
    freespace_window_px: Annotated[int, Range(0, 10)] = 1
    # A pixel with no depth return saw nothing within range (exact in simulation; False on a
    # sensor whose dark or specular surfaces return nothing).
    no_return_free: bool = True
    # Single grasps kept for pairing (a random subset beyond) [count]: C(150, 2) ≈ 11 k pairs
    # keep the all-pairs gripper–gripper check and scoring well under a second; a pair needs
    # two.
    max_grasps: Annotated[int, Range(2)] = 150
    # TCP centres at least this far apart [m] (docs/spec.md §5).
    min_pair_distance_m: NonNegFloat = 0.05
    # Analytic-from-cloud: a finger's contact is the first point within this of the closing
    # line [m] (one voxel), projected onto the line.
    contact_radius_m: PosFloat = 0.003
    # Force-closure relaxation: ω < this [1] (docs/spec.md §5, = PairConfig's) ...
    omega_max: PosFloat = 1.0
    # ... and λ_min(GGᵀ) ≥ this [m²] (docs/spec.md §5, = PairConfig's).
    lambda_eps_m2: NonNegFloat = 1e-6
    # Method analytic_payload solves the payload exactly for this many pairs (those of lowest
    # certified peak-force bound) [count]: ~2 ms each; the screen's bound orders the rest.
    payload_candidates: Annotated[int, Range(1, 100_000)] = 20
    # ... about this estimate of the object's centre of mass (cloud.centre_of_mass; the
    # estimates as cloud_lift_com's below): 'points_mean', the canonical origin, or 'hull_xy'.
    # 'hull_xy', the lift check's own: in the scenes where model_lift falls back to this
    # order (learn preset, 31 training and validation scenes), 18 picks lift on the mesh
    # against 15 (5 scenes gained, 2 lost: weak evidence, one centre for both).
    payload_com: Annotated[str, OneOf("points_mean", "hull_xy")] = "hull_xy"
    # Methods analytic_lift / model_lift lift the first this many pairs of their base order
    # (analytic_payload's / the model's; force closure on the cloud) in the simulator of
    # `da2 lift`, on the cloud [count]: ~0.1 s a lift. 30: least sag chooses from a larger
    # pool (learn preset, records replayed: 139 → 143 of 180 training scenes, 33 of 39
    # validation scenes either way, against 20; docs/learning.md); 45 and 60 pick worse (141
    # and 140, 31 and 32: where the first 30 all slip, the later ones rarely lift on the mesh).
    cloud_lift_tries: Annotated[int, Range(1, 1000)] = 30
    # ... this many at a time [count] (a batch is simulated whole before the next is chosen).
    cloud_lift_batch: Annotated[int, Range(1, 1000)] = 5
    # ... pairs whose four contacts were all seen tried before those with a mirrored contact
    # (a mirror image is an ideal antipodal contact: its payload flatters the pair).
    cloud_lift_seen_first: bool = False
    # ... each lifting this multiple of physics.payload_kg [1]. 1.0, the payload itself: with
    # cloud_lift_choice 'least_sag' the rise ranks the pairs that hold more finely than a
    # heavier mass (learn preset, records replayed: first held at 1.3 × then 1.0 × 129 of 180
    # training and 32 of 39 validation scenes, least sag at 1.0 × 139 and 33; docs/learning.md).
    cloud_lift_mass_factor: Annotated[float, Range(1.0, 10.0)] = 1.0
    # ... and when none of the base order's tries holds that much, the same tries are lifted
    # again at this multiple [1] before any fallback is tried (a value ≥
    # cloud_lift_mass_factor: no second pass). Phase 4 of issue 20 lifted 1.3 × then 1.0 ×.
    cloud_lift_relaxed_factor: Annotated[float, Range(1.0, 10.0)] = 1.0
    # ... and of the base order's tries that hold, the one chosen: 'least_sag' lifts all of
    # them and takes the one whose centre of mass rose most (the least slip under its weight;
    # of the model's pairs that held, the top quarter by rise lifts on the mesh 0.91 / 0.94 of
    # the time, the bottom quarter 0.59 / 0.72, training / validation scenes),
    # 'first' the first that holds (fewer lifts: stops at the first batch with one).
    cloud_lift_choice: Annotated[str, OneOf("least_sag", "first")] = "least_sag"
    # ... and when none of the base order's tries holds, model_lift tries this method's first
    # pairs too ('none': the model's first pair, unchecked): the payload ranks the pairs a model
    # doubts (learn preset, 30 tries: 131 → 143 of 180 training, 29 → 33 of 39 validation) ...
    cloud_lift_fallback: Annotated[str, OneOf("none", "analytic_payload")] = "analytic_payload"
    # ... whose pairs lift this multiple of the payload [1]: they are less often right when
    # they hold (0.60 / 0.59 of those holding 1.3 × lift on the mesh, 0.35 / 0.43 of those
    # holding only 1.0 ×).
    cloud_lift_fallback_factor: Annotated[float, Range(1.0, 10.0)] = 1.3
    # ... and of those that hold, the one chosen: 'least_omega' lifts all of them and takes the
    # one of least force-closure residual ω on the cloud (the firmest closure: the fallback's
    # picks fail mostly for no closure on the mesh), 'first' the first that holds. 'least_omega'
    # by the records (learn preset, the 31 training and validation scenes that fall back): 21
    # picks lift on the mesh against 18 (no closure 7 → 5, slip 3 → 2, collision 3 either way).
    cloud_lift_fallback_choice: Annotated[str, OneOf("first", "least_omega")] = "least_omega"
    # ... with the object's centre of mass at: 'points_mean', the canonical origin (the mean of
    # the object's points: drawn to the faces the cameras see best, 6.8 mm off the true centre
    # across the table, median, 27 mm at the 90th percentile, learn preset's 204 training
    # scenes, bench/bench_cloud_com.py); 'hull_xy', the centroid of the cloud's convex hull
    # across the table (0.3 mm, 8.7 mm) at the points' mean height (the hull's own height is
    # further off: 83 vs 33 mm, median).
    # 'hull_xy' by the records replayed (learn preset): the model's pairs that held the payload
    # on the cloud lift on the mesh 0.78 / 0.85 of the time (training / validation; 'points_mean'
    # 0.77 / 0.83), and 144 of 180 and 33 of 39 scenes' picks lift (143 and 33).
    cloud_lift_com: Annotated[str, OneOf("points_mean", "hull_xy")] = "hull_xy"
    # Pairs returned by default [count].
    top_k: PosInt = 5
    # The `paper` model scores at most this many pairs (a random subset) [count]: it runs the
    # whole network per pair — measured ~1 s per 1,000 pairs at tiny widths on 2 loaded cores;
    # siamese encodes each grasp once and scores every pair.
    max_model_pairs: PosInt = 2000
    # Pairs (or grasps) per network forward pass [count]: bounds memory.
    model_batch: PosInt = 2048
    # cloud_pairs (`da2 cloud-pairs`): collision-free force-closure candidates per scene whose
    # lift is simulated [count] (MuJoCo, ~40–100 ms each on a loaded core: 40 keep the learn
    # preset's table near a quarter hour on 2 cores; 0: no lifts, success known only where a
    # pair collides or has no closure).
    cloud_pair_lifts: NonNegInt = 40
    # ... of which this share is a uniform draw of them (an unbiased lift rate) [1]; the rest
    # are those of lowest certified peak-force bound (payload.screen_payload_ok: the pairs that
    # may need the least force, 0.7 of which lift against 0.19 of random ones, bench/RESULTS.md
    # "bench_closed_loop"), so that a model sees positives.
    cloud_pair_lift_random_share: UnitFloat = 0.5
    # Seed of the depth noise of `da2 export-cloud` (with the scene id).
    export_seed: Seed = 0
    # RANSAC, seeds, approach offsets and subsets draw from this seed.
    seed: Seed = 0
    # KD-tree query threads [count] (-1: every core); results do not depend on it.
    workers: Workers = -1


@dataclass(frozen=True)
class SplitConfig:
    """By-object train/val/test splits (docs/spec.md §8): the ``splits`` table."""

    # Seed of the object shuffle (its own, so a split can be redrawn alone).
    seed: Seed = 0
    # Share of the 'ok' objects held out for validation [1] (rounded, ≥ 1 object): 4 objects,
    # 8 scenes of the default 28 objects.
    val_fraction: OpenFraction = 0.15
    # Share held out for testing [1] (rounded, ≥ 1 object); the rest train. Held-out objects
    # are drawn round-robin over the categories (spread over the set).
    test_fraction: OpenFraction = 0.15


@dataclass(frozen=True)
class PhysicsConfig:
    """Force-optimised payload labels (minimum-peak-force problem, Boyd & Wegbreit 2007) and
    the simulated lifts of ``da2 lift``."""

    # Coulomb friction coefficient [1]: DG16M's μ, and the sampler's cone_tan; 0 would leave
    # only normal forces, which cannot hold a weight between two jaws.
    mu: PosFloat = 0.4
    # Largest force one contact may apply [N] (DG16M: 60 N per contact).
    f_max_n: PosFloat = 60.0
    # Mass a pair must hold for payload_ok [kg] (DG16M: 6 kg).
    payload_kg: PosFloat = 6.0
    # Gravitational acceleration [m/s²]; the weight acts at the centre of mass, the object
    # frame's origin (docs/spec.md §1).
    gravity: PosFloat = 9.81
    # Soft-finger torsion [m]: > 0 lets a contact apply a moment τ about its normal with
    # ‖(f_t, τ/e)‖ ≤ μ f_n (e = this, ~ the pad's contact radius); 0 = point contacts with
    # friction, as DG16M.
    torsion_m: NonNegFloat = 0.0
    # Tilted-gravity margin [deg]: > 0 also requires holding the weight with gravity tilted
    # this far (arm accelerations, a tilted lift); 0 = gravity along −z; below 90° (a tilt of
    # 90° or more is not a lift).
    tilt_deg: Annotated[float, Range(0.0, 90.0, high_open=True)] = 0.0
    # Azimuths of the tilted gravity directions [count]: a polygonal approximation of the cone
    # of directions, used only when tilt_deg > 0.
    tilt_directions: PosInt = 4
    # Clarabel's gap and feasibility tolerances [1]: s* to ~1e-7 N/kg.
    solver_tol: Annotated[float, Range(0.0, 1.0, low_open=True)] = 1e-8
    # Relative band around f_max / payload_kg where the screen's bounds never decide
    # (rounding) [1]; those pairs go to the exact solver.
    screen_margin: Annotated[float, Range(0.0, 1.0, high_open=True)] = 1e-6
    # Simulated lifts (da2 lift, MuJoCo; opt-in) from here on.
    # Pairs simulated per object [count], stratified over the ω-terciles and their halves by
    # max_payload_kg: 20 puts at least 3 in each of the 6 strata.
    lift_pairs_per_object: PosInt = 20
    # Force limit of each jaw's actuator [N]: each pad presses with this once closed (the
    # payload stage's f_max).
    grip_force_n: PosFloat = 60.0
    # The grippers' mocap targets rise this far [m].
    lift_height_m: PosFloat = 0.20
    # The object must rise at least this [m] ...
    success_rise_m: PosFloat = 0.15
    # ... and move at most this relative to each gripper base [m] ...
    max_slip_m: NonNegFloat = 0.02
    # ... and turn at most this relative to each gripper base [deg].
    max_slip_deg: Annotated[float, Range(0.0, 180.0)] = 10.0
    # MuJoCo's time step [s].
    lift_timestep_s: PosFloat = 0.002
    # Closing phase, gravity off (the object at rest) [s].
    lift_close_s: NonNegFloat = 0.5
    # Gravity on, grippers still [s].
    lift_settle_s: NonNegFloat = 0.3
    # The lift (a smooth-step profile) [s].
    lift_raise_s: NonNegFloat = 1.0
    # Hold at the top [s].
    lift_hold_s: NonNegFloat = 0.5
    # Jaw position-servo gain [N/m]: with its target 2 cm past closed, the force limit, not
    # the gain, sets the grip force.
    lift_jaw_kp: PosFloat = 10000.0
    # Jaw joint damping [N s/m]: the jaws close without bouncing.
    lift_jaw_damping: NonNegFloat = 50.0
    # Each floating gripper's mass [kg], to simulate another than its file's: None (the
    # default) = the gripper file's mass_kg (the 2F-85's 0.925 kg).
    lift_gripper_mass_kg: PosFloat | None = None
    # MuJoCo solref of the mocap weld, (time constant [s], damping ratio [1]): the wrist
    # compliance; both positive (MuJoCo's standard form).
    lift_weld_solref: tuple[PosFloat, PosFloat] = (0.02, 1.0)
    # The object's collision part per grasp: the mesh vertices within this of the contact
    # segment [m] (the pads are 2.2 × 5.3 cm).
    patch_margin_m: PosFloat = 0.02


@dataclass(frozen=True)
class ReachConfig:
    """Dual-arm reachability of each scene's pairs (README "Dual-arm reachability")."""

    # Arm setup file under da2_tasks/reach/arms/ (without .json): two arms, bases, capsules.
    setup: Annotated[str, DataFile("reach/arms")] = "ur5e_pair"
    # Arm–arm capsule clearance must exceed this [m]: the capsules are already ~1 cm fatter
    # than the links; 2 cm more absorbs controller tracking error.
    arm_margin_m: NonNegFloat = 0.02
    # Pre-grasp: the TCP backed off this far along its −z [m] (the grasp stages'
    # approach_distance_m), reached on the same IK branch.
    pregrasp_distance_m: NonNegFloat = 0.05
    # Grasp and pre-grasp solutions are one branch when no joint differs by more than this
    # [rad]: a 5 cm move needs ~0.1 rad away from singularities, while another branch differs
    # by > 1 rad in some joint.
    pregrasp_max_joint_step_rad: PosFloat = 0.6
    # Values of a 7-joint arm's redundant joint (the FR3's joint 7, its analytic IK's free
    # parameter) tried per grasp, evenly spaced inside the joint's limits [count]: up to 8
    # solutions each; the pre-grasp keeps the grasp's value. 6-joint arms ignore it.
    redundant_samples: Annotated[int, Range(1, 64)] = 5
    # Link capsules must stay this far above the table and off the pedestals [m], at the grasp
    # and at the pre-grasp.
    table_clearance_m: NonNegFloat = 0.01
    # Link capsules (not the gripper, whose boxes the grasp stages check) must stay this far
    # from the object's cloud [m]: ~5σ of the 1 mm depth noise.
    object_clearance_m: NonNegFloat = 0.005
    # Capsule axes are sampled this densely for the table and cloud distances [m]; the result
    # is a lower bound, at most half of this too small.
    sample_spacing_m: PosFloat = 0.02
    # Table and object clearances are searched up to this and stored capped at it [m]: the
    # checks need ≤ 1 cm, and a short search keeps them fast.
    clearance_horizon_m: PosFloat = 0.05
    # Voxel of the fine distance grid of the cloud [m]: points it proves farther than the
    # decision distance skip the exact k-d tree (speed only).
    cloud_voxel_m: PosFloat = 0.01
    # Voxel of the coarse distance grid that skips whole capsules certainly far from the cloud
    # [m] (speed only).
    cull_voxel_m: PosFloat = 0.02
    # Floating-point slack of the distance-grid bounds that let the cloud check skip k-d tree
    # queries [m]: rounding at 1 m coordinates is ~1e-16 m and a voxel 1e-2 m, so any value
    # between gives the same results (speed only).
    bound_rounding_m: NonNegFloat = 1e-9
    # Configuration pairs per vectorised arm–arm batch [count] (memory: ~100 capsule pairs ×
    # ~25 float64 temporaries ≈ 400 MB at this size); results do not depend on it.
    batch_checks: PosInt = 20_000


@dataclass(frozen=True)
class RunConfig:
    """Everything a dataset run depends on. Its hash is part of every cache key."""

    # Global seed; each object's RNG derives from (seed, mesh sha) — docs/spec.md §9.
    seed: Seed = 0
    # Ingest at most this many source meshes (None: all).
    limit: PosInt | None = None
    # Procedural objects generated per built-in category [count].
    builtin_per_category: Annotated[int, Range(1, 1000)] = 2
    # Seed of the procedural shapes (separate, so that `seed` keeps the objects).
    builtin_seed: Seed = 0
    ingest: IngestConfig = field(default_factory=IngestConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    scenes: SceneConfig = field(default_factory=SceneConfig)
    compaction: CompactionConfig = field(default_factory=CompactionConfig)
    select: SelectConfig = field(default_factory=SelectConfig)
    # By-object splits of the learning stage.
    splits: SplitConfig = field(default_factory=SplitConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    reach: ReachConfig = field(default_factory=ReachConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def key_dict(self) -> dict[str, Any]:
        """``to_dict`` without the fields that hold their key-neutral value
        (``KEY_NEUTRAL_FIELDS``): what ``config_hash`` hashes."""
        blob = self.to_dict()
        for f in dataclasses.fields(self):
            if isinstance(blob[f.name], dict):
                _hash_grippers(getattr(self, f.name), blob[f.name])
        for section, neutral in KEY_NEUTRAL_FIELDS.items():
            for name, value in neutral.items():
                if blob[section].get(name) == value:
                    del blob[section][name]
        return blob

    def stage_hash(self, *stages: str) -> str:
        """Hash of the seed and the named stage sections only.

        A task's cache key uses the stages it depends on, so that changing a scene
        parameter does not invalidate the (expensive) grasp sampling.
        """
        blob = {"seed": self.seed, **{s: _result_fields(s, getattr(self, s)) for s in stages}}
        return _hash_json(blob)

    @property
    def config_hash(self) -> str:
        return _hash_json(self.key_dict())


# Tasks a stage run holds in flight when given no task runner [count] (``flows.stage``; the
# default of `--workers` of the per-scene commands): each per-scene task keeps its scene in
# memory, and rendering (one GL thread) and the GIL serialise much of a task, so more threads
# than cores buy memory, not speed. Prefect's own default thread pool is unbounded.
DEFAULT_WORKERS = 2


# Fields that change how a stage runs but never what it produces: left out of cache keys, so
# running with other settings reuses the cache.
EXECUTION_ONLY_FIELDS: dict[str, frozenset[str]] = {
    "pairs": frozenset({"threads"}),
    "reach": frozenset({"batch_checks", "bound_rounding_m"}),
}


# Fields added after warehouses were built, each with the value that reproduces what those
# warehouses hold: left out of every hash while they hold it, so that adding a field re-runs
# no stage whose output it does not change (a user's existing cache stays valid).
KEY_NEUTRAL_FIELDS: dict[str, dict[str, Any]] = {
    # one gripper for both arms, as every run before mixed pairs
    "sampling": {"gripper_b": None},
    # 6-joint arms (the only setups before it) ignore it; 7-joint setups came with it
    "reach": {"redundant_samples": 5},
    # cloud_pairs' lift sample: no output of a stage before it depends on it
    "select": {
        "cloud_pair_lifts": 40,
        "cloud_pair_lift_random_share": 0.5,
        # the lift-checked methods: no stage before them reads these
        "cloud_lift_tries": 20,
        "cloud_lift_batch": 5,
        "cloud_lift_seen_first": False,
        "cloud_lift_mass_factor": 1.3,
        "cloud_lift_fallback": "analytic_payload",
        # (its picks changed with the cloud_lift kernel's version: cloud-lift-2)
        "cloud_lift_relaxed_factor": 1.0,
        # phase 4's choice and fallback (cloud-lift-3 changed the picks with the default
        # mass factor, which now enters the key)
        "cloud_lift_choice": "first",
        "cloud_lift_fallback_factor": 1.3,
        # the centre of mass every lift check before it assumed
        "cloud_lift_com": "points_mean",
        # the fallback's choice every lift check before it made
        "cloud_lift_fallback_choice": "first",
        # the centre of analytic_payload's payload before it
        "payload_com": "points_mean",
    },
}


def _result_fields(stage: str, section: Any) -> dict[str, Any]:
    fields = _hash_grippers(section, dataclasses.asdict(section))
    for name in EXECUTION_ONLY_FIELDS.get(stage, ()):
        fields.pop(name, None)
    for name, value in KEY_NEUTRAL_FIELDS.get(stage, {}).items():
        if fields.get(name) == value:
            del fields[name]
    return fields


@functools.cache
def _gripper_fields(section: type) -> tuple[str, ...]:
    """The fields of a config section whose annotation holds a GripperSpec."""
    hints = typing.get_type_hints(section, include_extras=True)
    return tuple(
        f.name
        for f in dataclasses.fields(section)
        if any(isinstance(c, GripperSpec) for c in _strip(hints[f.name])[1])
    )


def _hash_grippers(section: Any, fields: dict[str, Any]) -> dict[str, Any]:
    """``fields`` (``section`` as a dict) with each gripper path replaced by its file's content
    hash (``GripperSpec.hashed``), in place; library names stay (their keys never changed)."""
    kind: Any = type(section)  # a config dataclass (types are hashable; mypy sees type[Any])
    for name in _gripper_fields(kind):
        if isinstance(fields.get(name), str):
            fields[name] = GripperSpec.hashed(fields[name])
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
    # Learning and judging the picker (issue 20, `make learn-dataset`): 8 procedural objects per
    # category (112; the first 2 of each are the default set's), 3 scenes each, and a test split
    # of 31 objects from 13 categories — enough for intervals that separate methods — with 13
    # objects to validate and 68 to train.
    "learn": {
        "builtin_per_category": 8,
        "scenes": {"scenes_per_object": 3},
        "splits": {"val_fraction": 0.12, "test_fraction": 0.28},
    },
    # Judging a learn-trained picker once on objects no choice was made on (issue 20, `make
    # fresh-closed-loop`): 3 objects per category drawn with shape seed 1 (42 objects, none of
    # the learn preset's, whose shapes come from seed 0; the names repeat, the shapes do not),
    # 3 scenes each; `da2 closed-loop --split all` judges all 126 scenes.
    "fresh": {
        "builtin_per_category": 3,
        "builtin_seed": 1,
        "scenes": {"scenes_per_object": 3},
    },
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


def _given(overrides: dict[str, Any]) -> dict[str, Any]:
    """Keyword overrides without the values not given (None, at any depth: a flag not set)."""
    return {
        key: _given(value) if isinstance(value, dict) else value
        for key, value in overrides.items()
        if value is not None
    }


def _strip(hint: Any) -> tuple[Any, tuple]:
    """(the type, its constraints) of an annotation, ``Annotated`` and ``X | None`` unwrapped."""
    constraints: tuple = ()
    if typing.get_origin(hint) is Annotated:
        hint, *rest = typing.get_args(hint)
        constraints = tuple(rest)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        (hint,) = [a for a in typing.get_args(hint) if a is not type(None)]
        inner, more = _strip(hint)
        return inner, constraints + more
    return hint, constraints


def _numeric_rule(kind: str, constraints: tuple) -> str:
    """What Range/NotIn constraints allow, in words ("an integer in [-1, inf) other than 0")."""
    text = kind
    for constraint in constraints:
        if isinstance(constraint, Range):
            text += f" in {constraint.describe()}"
    excluded = [_number(v) for c in constraints if isinstance(c, NotIn) for v in c.values]
    return text + (f" other than {', '.join(excluded)}" if excluded else "")


def check_value(hint: Any, value: Any, name: str) -> Any:
    """``value`` checked against a field's annotation ``hint`` and coerced (int → float, list →
    tuple); raises ConfigError naming the field ``name``, the value and what is allowed.

    Every float must be finite, whether or not its field declares a Range."""
    if typing.get_origin(hint) is Annotated:
        inner, *rest = typing.get_args(hint)
        constraints = tuple(rest)
    else:
        inner, constraints = hint, ()
    origin, args = typing.get_origin(inner), typing.get_args(inner)

    def bad(allowed: str) -> ConfigError:
        return ConfigError(f"config field {name!r} = {value!r}: expected {allowed}", allowed)

    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return check_value(Annotated[inner, *constraints] if constraints else inner, value, name)
    if dataclasses.is_dataclass(inner):
        if type(value) is not inner:
            raise bad(f"a [{name}] section")
        return validate(value, f"{name}.")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad("a list of values")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_value(args[0], v, f"{name}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise bad(f"a list of {len(args)} values")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(check_value(a, v, f"{name}[{i}]") for i, (a, v) in pairs)
    numeric = tuple(c for c in constraints if isinstance(c, (Range, NotIn)))
    if inner is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
    elif inner is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
    elif inner is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        value = float(value)
        if not math.isfinite(value):  # NaN passes every comparison, inf every open bound
            raise bad(_numeric_rule("a finite number", numeric))
    elif inner is str and not isinstance(value, str):
        raise bad("a string")
    if numeric:
        allowed = all(
            c.allows(value) if isinstance(c, Range) else value not in c.values for c in numeric
        )
        if not allowed:
            raise bad(_numeric_rule("an integer" if inner is int else "a number", numeric))
    for constraint in constraints:
        if isinstance(constraint, (OneOf, DataFile)) and value not in constraint.values:
            raise bad("one of " + ", ".join(repr(v) for v in constraint.values))
        if isinstance(constraint, GripperSpec):
            value = constraint.resolve(value)
            problem = constraint.problem(value)
            if problem is not None:
                raise ConfigError(f"config field {name!r} = {value!r}: expected {problem}", problem)
    return value


def validate(config: Any, where: str = "") -> Any:
    """Check every field of a config dataclass (recursively) against its annotation and its
    declared constraints; returns the config with values coerced (int → float, list →
    tuple). Raises ConfigError, one line naming the first bad field."""
    hints = typing.get_type_hints(type(config), include_extras=True)
    updates = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        checked = check_value(hints[f.name], value, f"{where}{f.name}")
        if checked is not value:
            updates[f.name] = checked
    return dataclasses.replace(config, **updates) if updates else config


def field_hint(section: type, name: str) -> Any:
    """The annotation of field ``name`` of the config dataclass ``section`` (type and
    constraints): what a ``da2`` flag setting that field is checked against."""
    return typing.get_type_hints(section, include_extras=True)[name]


def value_type(hint: Any) -> type:
    """The scalar type (int, float, str, bool) an annotation holds."""
    inner, _ = _strip(hint)
    return inner


def choices(hint: Any) -> tuple[str, ...] | None:
    """The values a string annotation allows (OneOf, DataFile), or None when any string."""
    _, constraints = _strip(hint)
    for constraint in constraints:
        if isinstance(constraint, (OneOf, DataFile)):
            return tuple(constraint.values)
    return None


def _read_file(path: Path) -> dict[str, Any]:
    """A TOML or JSON config file; ConfigError (one line) when missing or unparsable."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except OSError as error:
        raise ConfigError(f"config file {path}: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path}: not UTF-8 text") from None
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
    """Build a RunConfig from a preset, an optional TOML/JSON file, then keyword overrides
    (``seed=1``, ``physics={"mu": 0.5}``; None values, at any depth, are not given);
    validated (``validate``) before it is returned. Raises ConfigError."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    config = _merge(RunConfig(), PRESETS[preset])
    if path is not None:
        config = _merge(config, _read_file(path))
    return validate(_merge(config, _given(overrides)))


def load_config_dict(data: dict[str, Any]) -> RunConfig:
    """Rebuild a RunConfig from ``RunConfig.to_dict()`` (e.g. a flow parameter), validated."""
    return validate(_merge(RunConfig(), data))


def load_section(section: type[S], overrides: dict[str, Any] | None = None, where: str = "") -> S:
    """A config section outside RunConfig (TrainConfig, InteropConfig, StatsConfig,
    PictureConfig): its defaults with ``overrides`` applied (None values are not given),
    validated. ``where`` prefixes the field names in messages ("interop.")."""
    return validate(_merge(section(), _given(overrides or {}), where), where)


@dataclass(frozen=True)
class TrainConfig:
    """Training Dual-PointNetGPD (docs/spec.md §7–§8). Presets: ``TRAIN_PRESETS``."""

    # The network: 'siamese' (a shared encoder per gripper), 'paper' (the union cloud) or
    # 'posed' (siamese over each crop in its TCP frame, pose and pair tokens, and P(success)).
    model: Annotated[str, OneOf("siamese", "paper", "posed")] = "siamese"
    # Layer widths: 'tiny' (siamese 3→32→64→128 / 256→128→64→3, ~53 k parameters, for CPUs)
    # or 'paper' (docs/spec.md §8: 3→64→128→512 or 1024 / …→512→256→3).
    widths: Annotated[str, OneOf("tiny", "paper")] = "tiny"
    # What the model trains on: the dataset's mesh-sampled 'scene_pairs', the 'cloud_pairs'
    # that selection itself proposes on each scene's cloud (labelled exactly on the mesh, some
    # lifted: what the picker ranks at test time), or 'both'.
    train_on: Annotated[str, OneOf("scene_pairs", "cloud_pairs", "both")] = "scene_pairs"
    # Weight of the success loss (binary cross-entropy over the pairs whose success is known)
    # beside the class NLL [1]; only a model with a success output (posed) uses it.
    success_weight: NonNegFloat = 1.0
    # Training candidates of a scene's cloud_pairs without a known success kept per scene
    # (a seeded draw; they teach the class head) beside every pair whose success is known
    # [count]: a scene has ~10⁴ candidates and ~10² lifts.
    cloud_unlabelled_per_scene: NonNegInt = 200
    # Dropout probability in the head [1] (PointNetGPD: 0.3); 1 would drop every unit.
    dropout: Annotated[float, Range(0.0, 1.0, high_open=True)] = 0.3
    # Points resampled per gripper each epoch [count] (docs/spec.md §7: 128 on a CPU, 512 in
    # the paper preset).
    points_per_gripper: PosInt = 128
    # Voxel grid of the clouds [m] (docs/spec.md §7: the same in selection).
    voxel_size_m: PosFloat = 0.003
    # Network points = canonical points / this [m], fixed (never per sample).
    scale_m: PosFloat = 0.5
    # A pair trains only when both closing volumes hold at least this many voxel points
    # [count] (docs/spec.md §7's visibility, counted on the 3 mm grid selection also uses).
    min_points: NonNegInt = 20
    # Pairs per step [count]; the last partial batch is dropped. Batch norm needs two samples
    # per batch.
    batch_size: Annotated[int, Range(2)] = 64
    # Passes over the training pairs [count].
    epochs: PosInt = 4
    # > 0: an epoch is a seeded draw of this many training pairs (bounds a CPU epoch); 0 =
    # every pair once [count].
    max_pairs_per_epoch: NonNegInt = 0
    # With max_pairs_per_epoch: every training pair whose success a simulated lift decided
    # (cloud_pairs' lift sample) is in every epoch, the rest of the epoch a seeded draw of the
    # others. A uniform draw shows an epoch few of them (on the learn preset ~39 lifts among
    # ~3,000 samples a scene: ~1 % of an epoch), and they are the success head's only positives
    # and its hard negatives (pairs that close but slip).
    lifts_every_epoch: bool = False
    # Adam's initial learning rate [1] (paper §V).
    lr: PosFloat = 5e-3
    # The rate halves every this many epochs [count] (paper §V).
    lr_halving_epochs: PosInt = 60
    # Adam's L2 penalty [1] (the paper gives none).
    weight_decay: NonNegFloat = 0.0
    # A random yaw about z per training sample (docs/spec.md §7).
    augment_yaw: bool = True
    # Seed of the weights, the shuffling and the crops (torch and numpy generators derive from
    # it).
    seed: Seed = 0
    # DataLoader worker processes [count] (0: the main process; the loader is vectorised per
    # batch, so one process keeps up with a CPU model).
    num_workers: NonNegInt = 0
    # torch intra-op threads [count] (0: torch's default); no effect on the results' meaning.
    threads: NonNegInt = 0
    # 'auto' (CUDA when present, else the CPU), 'cpu' or 'cuda'.
    device: Annotated[str, OneOf("auto", "cpu", "cuda")] = "auto"
    # Pairs per forward pass when predicting (no gradients) [count].
    eval_batch_size: PosInt = 512


# Named training presets (``da2 train --preset``); fields of TrainConfig. Separate from the
# dataset presets: a tiny model trains on any warehouse.
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    # A CPU run that trains and evaluates from the default warehouse in minutes on 2 cores.
    "tiny": {
        "widths": "tiny",
        "points_per_gripper": 128,
        "epochs": 6,
        "batch_size": 64,
        "max_pairs_per_epoch": 16000,
        "threads": 1,  # measured on 2 shared cores: one thread 9× faster than two (spin-waits)
    },
    # docs/spec.md §8's schedule (250 epochs, halving every 60), 512 points: for a GPU.
    "paper": {
        "widths": "paper",
        "points_per_gripper": 512,
        "epochs": 250,
        "batch_size": 128,
        "max_pairs_per_epoch": 0,
        "num_workers": 4,
    },
}

# The learn dataset preset's picker (issue 20): tiny's CPU schedule for the posed model on the
# scene pairs and selection's own candidates (cloud_pairs); its budget is 30 min on 2 cores
# (issue 20): an epoch trains on at most max_pairs_per_epoch pairs, its validation pass covers
# every validation sample (the candidates of known success among them). Every simulated lift in
# every epoch (phase 9, bench/RESULTS.md): on validation the network alone lifts 27 of 39 scenes
# against 13 with uniform epochs, and model_lift 31 against 28.
TRAIN_PRESETS["learn"] = {
    **TRAIN_PRESETS["tiny"],
    "model": "posed",
    "train_on": "both",
    "lifts_every_epoch": True,
}

# TrainConfig fields that change how training runs, never what it produces.
TRAIN_EXECUTION_ONLY = frozenset({"num_workers", "threads", "device", "eval_batch_size"})
# TrainConfig fields added after models were trained, with the value that reproduces those
# models: left out of train_config_hash while they hold it (as KEY_NEUTRAL_FIELDS for RunConfig).
TRAIN_KEY_NEUTRAL_FIELDS: dict[str, Any] = {
    "train_on": "scene_pairs",  # the only data before cloud_pairs
    "success_weight": 1.0,  # no model had a success output
    "cloud_unlabelled_per_scene": 200,  # no model trained on cloud_pairs
    "lifts_every_epoch": False,  # epochs were uniform draws
}


def load_train_config(preset: str = "tiny", **overrides: Any) -> TrainConfig:
    """A TrainConfig from a preset and keyword overrides (None values ignored), validated.
    Raises ConfigError."""
    if preset not in TRAIN_PRESETS:
        raise ConfigError(
            f"unknown training preset {preset!r}; choose one of {sorted(TRAIN_PRESETS)}"
        )
    return load_section(TrainConfig, {**TRAIN_PRESETS[preset], **_given(overrides)})


def train_config_hash(config: TrainConfig) -> str:
    """Hash of the fields that change a trained model (execution-only fields left out, and the
    fields of ``TRAIN_KEY_NEUTRAL_FIELDS`` while they hold their key-neutral value)."""
    fields = {k: v for k, v in dataclasses.asdict(config).items() if k not in TRAIN_EXECUTION_ONLY}
    for name, value in TRAIN_KEY_NEUTRAL_FIELDS.items():
        if fields.get(name) == value:
            del fields[name]
    return _hash_json(fields)


@dataclass(frozen=True)
class InteropConfig:
    """Exports and imports (``da2 export`` / ``da2 import``): frames, physical properties and
    tolerances of the DA² authors' h5, ACRONYM's h5 and our Parquet layout (docs/spec.md §1, §2).
    """

    # Our gripper model (the max width of end_points, the finger span) where no run says which
    # (imports; exports of a warehouse without runs: an export takes its latest run's
    # sampling.gripper): a library name or a gripper file's path, as sampling.gripper.
    gripper: Gripper = "robotiq_2f85"
    # Arm B's gripper model of a warehouse with mixed pairs (its sampling.gripper_b; None: the
    # same as `gripper`): the DA² layout's arm-1 end_points span its opening.
    gripper_b: Gripper | None = None
    # The authors' robotiq_85 T_mesh_gripper: the mesh frame's origin lies this far behind the
    # TCP along the approach [m] (their marker's finger length).
    da2_mesh_offset_m: NonNegFloat = 0.0675
    # ACRONYM's gripper frame (Franka-panda hand base, +z approach, x closing) has its
    # fingertip centre this far along +z [m]: Franka's documented hand → TCP offset (hand_tcp,
    # our Franka Hand's TCP), which ACRONYM consumers (Contact-GraspNet) use; ACRONYM's marker
    # fingers span z ∈ [0.066, 0.112] m, so our contacts land between them (any gripper).
    acronym_tcp_depth_m: NonNegFloat = 0.1034
    # object/density of ACRONYM exports [kg/m³]: the value of every ACRONYM file we inspected
    # (its example mug and table); mass = density × volume.
    density_kg_m3: PosFloat = 150.0
    # Without da2py/grasp_ids, arms equal to this many decimals (metres, rotation entries) are
    # one single grasp [count]; float64 holds ~15 significant decimals.
    dedup_decimals: Annotated[int, Range(0, 15)] = 9
    # objects.seed of imported rows: -1, not produced by a seeded run.
    import_seed: Annotated[int, Range(-1, MAX_SEED)] = -1
    # An imported file whose sorted ω and σ_m equal an object's to within this holds that
    # object's pairs [1 / m]; stored as float64, exact to ~1e-15.
    match_tol: NonNegFloat = 1e-9


def load_interop_config(path: Path | None = None) -> InteropConfig:
    """InteropConfig with the ``[interop]`` table of a TOML/JSON file (other tables are the
    dataset's and ignored here), validated. Raises ConfigError."""
    if path is None:
        return InteropConfig()
    section = _read_file(path).get("interop", {})
    if not isinstance(section, dict):
        raise ConfigError(f"config section 'interop' must be a table, got {section!r}")
    return load_section(InteropConfig, section, "interop.")


# Report-side settings (not part of RunConfig: they change no table, only how it is shown).


@dataclass(frozen=True)
class StatsConfig:
    """Statistics, figures and report (the paper's §IV-A, §IV-C figures)."""

    # Fig. 3a: equal bins over Q_for ∈ [0, 1] [count].
    bins_q_for: PosInt = 40
    # Fig. 3b: equal bins over Q ∈ [0, 1] [count].
    bins_score: PosInt = 40
    # Measure histograms: equal bins between each measure's min and max [count].
    bins_measures: PosInt = 30
    # The cone γ = tan(α/2) values Fig. 3a compares [1] (paper §IV-A).
    sweep_gammas: tuple[PosFloat, ...] = (0.2, 0.3, 0.4)
    # Objects (the first N sources) sampled with each γ of the sweep [count].
    sweep_limit: PosInt = 6
    # Every statistics figure, width × height [px].
    figure_size_px: PixelSize = (960, 540)
    # matplotlib dots per inch [1/in]: the text size (the pixel size stays fixed).
    figure_dpi: PosInt = 120
    # Pairs drawn in the report's Fig. 1-style object picture [count].
    picture_top_k: PosInt = 30
    # The licence of each known objects.source_set; other sets: looked up in the meshes folder.
    licences: tuple[tuple[str, str], ...] = (
        (
            "builtin",
            "MIT, as the project: generated by code (da2_tasks/objects/procedural.py), "
            "no third-party data",
        ),
        (
            "da2-h5",
            "that of the imported h5 files' origin: the DA² authors' dataset is built on "
            "ShapeNetSem (ShapeNet terms of use); files from `da2 export` keep their warehouse's",
        ),
    )


@dataclass(frozen=True)
class PictureConfig:
    """Fig. 1-style object pictures."""

    # Best pairs (by combined score) drawn [count].
    top_k: PosInt = 30
    # The 3-D render, width × height [px].
    render_size_px: PixelSize = (1000, 800)
    # The PNG written (render + title + colour bar), width × height [px].
    figure_size_px: PixelSize = (1200, 900)
    # The frame's text size [1/in]; the pixel size stays figure_size_px.
    figure_dpi: PosInt = 120
    # Vertical field of view of the camera [rad]: strictly between 0 and π.
    yfov_rad: Annotated[float, Range(0.0, math.pi, low_open=True, high_open=True)] = 0.7
    # Camera elevation above the object's xy-plane (z up) [deg].
    elevation_deg: Annotated[float, Range(-90.0, 90.0)] = 30.0
    # Camera azimuth about the object's z axis, from +x [deg].
    azimuth_deg: Annotated[float, Range(-360.0, 360.0)] = -55.0
    # The bounding sphere of object + grippers fills 1/margin of the view [1]; ≥ 1 keeps it
    # whole.
    margin: Annotated[float, Range(1.0)] = 1.08
    # Pair score → colour (low = purple, high = yellow): a matplotlib colormap name (checked
    # when drawn).
    colormap: str = "viridis"
    # Object colour, red, green, blue, alpha [1].
    object_rgba: tuple[UnitFloat, UnitFloat, UnitFloat, UnitFloat] = (0.72, 0.72, 0.74, 1.0)
    # The authors' marker spheres have a 1 cm radius [m] ...
    sphere_radius_m: PosFloat = 0.01
    # ... and sit 2 cm apart along the gripper's stem [m].
    sphere_spacing_m: PosFloat = 0.02
    # Spheres only on grasps reused by at least this many pairs [count].
    min_uses_for_spheres: PosInt = 2
    # "sticks": the authors' stick-figure marker, built from the gripper's boxes (fingers,
    # cross bar, stem; the object stays visible), or "boxes": the collision boxes themselves
    # (Gripper.visual_mesh()).
    gripper_style: Annotated[str, OneOf("sticks", "boxes")] = "sticks"
    # Radius of the stick figure's cylinders [m].
    stick_radius_m: PosFloat = 0.004
    # Ambient light level [1].
    ambient: UnitFloat = 0.3
    # Directional light from the camera [1] (another, weaker, from above).
    light_intensity: NonNegFloat = 2.0
    # PYOPENGL_PLATFORM when the environment does not set one.
    platform: GLPlatform = "egl"
    # The colour bar spans the drawn scores' q … 1 − q quantiles [1] (scores beyond get its end
    # colours): one outlier does not squeeze the other pairs into one colour; 0 = their whole
    # range.
    colour_quantile: Annotated[float, Range(0.0, 0.5, high_open=True)] = 0.05

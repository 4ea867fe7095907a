"""Typed in-memory forms of the warehouse tables: one record per table, beside its schema.

Each record is a frozen dataclass of numpy arrays (one per column, shapes documented) with
``to_table(...)`` — a pyarrow Table of exactly the table's schema in ``schemas.tables`` — and
``from_table(table)``, its inverse. Kernels return records, tasks write ``record.to_table(...)``;
nothing else builds a table's columns by hand. Keys that name the shard (``object_id``,
``scene_id``) are arguments of ``to_table``, not fields: a record is one object's (or scene's)
rows, and its shard is named by its key.

| table        | record       | produced by                              |
|--------------|--------------|------------------------------------------|
| grasps       | GraspSet     | ``grasps.sampling.sample_grasps``        |
| grasp_stats  | GraspStats   | the sampler's counters                   |
| pairs        | PairSet      | ``grasps.pairing.label_pairs``           |
| pair_stats   | PairStats    | the pairing counters                     |
| scenes       | SceneRecord  | the render task (``scenes.compose``)     |
| scene_pairs  | ScenePairs   | ``scenes.compose.build_scene``           |
| pair_physics | PairPhysics  | ``physics.payload.solve_payload``        |
| pair_lifts   | PairLifts    | ``physics.lift.simulate_pairs``          |
| scene_reach  | ScenePairReach | ``reach.kernel.scene_reach``           |
| predictions  | Predictions  | a model's (or the analytic reference's) scores |
| cloud_predictions | CloudPredictions | a model's scores of selection's candidates |
| selection_checks | SelectionChecks | the closed loop (``learning.closed_loop``) |
| imported_qualities | ImportedQualities | ``interop.da2_h5`` (an h5 file's own qualities) |
| cloud_pairs  | CloudPairs   | ``learning.cloud_pairs.scene_cloud_pairs`` |

Every reader of grasps goes through ``GraspSet.from_table``: grasp ids are ids, not row
numbers (an import keeps its gaps); ``GraspSet.rows_of`` is the one id → row map.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np
import pyarrow as pa

from schemas.tables import (
    CLOUD_PAIRS,
    CLOUD_PREDICTIONS,
    GRASP_STATS,
    GRASPS,
    IMPORTED_QUALITIES,
    PAIR_LIFTS,
    PAIR_PHYSICS,
    PAIR_STATS,
    PAIRS,
    PREDICTIONS,
    SCENE_PAIRS,
    SCENE_REACH,
    SCENES,
    SELECTION_CHECKS,
)


def _fixed(table: pa.Table, column: str, width: int) -> np.ndarray:
    """A fixed_size_list column as an (n, width) float64 array."""
    values = table.column(column).combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=np.float64).reshape(-1, width)


def _column(table: pa.Table, column: str, dtype: Any) -> np.ndarray:
    return np.asarray(table.column(column).to_numpy(zero_copy_only=False), dtype=dtype)


def _list_array(values: np.ndarray, width: int, nullable: bool = False) -> pa.FixedSizeListArray:
    """(n, width) floats as a fixed_size_list column; ``nullable``: an all-NaN row is null."""
    values = np.ascontiguousarray(values, dtype=np.float64).reshape(-1, width)
    flat = pa.array(values.reshape(-1), type=pa.float64())
    mask = pa.array(np.isnan(values).all(axis=1)) if nullable and len(values) else None
    return pa.FixedSizeListArray.from_arrays(flat, width, mask=mask)


def _joint_lists(values: np.ndarray) -> pa.ListArray:
    """(n, j) joint angles as a list column of j values per row (j: the setup's arm's joints)."""
    values = np.asarray(values, dtype=np.float64)
    width = values.shape[1] if values.ndim == 2 else 0
    offsets = pa.array(np.arange(len(values) + 1, dtype=np.int32) * width)
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), type=pa.float64()))


def _joints(table: pa.Table, column: str) -> np.ndarray:
    """A list column of equal-length joint rows (one arm setup per shard) as (n, j) float64."""
    chunk = table.column(column).combine_chunks()
    values = np.asarray(chunk.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    return values.reshape(len(chunk), -1) if len(chunk) else np.zeros((0, 6))


def pair_contacts(
    contact1: np.ndarray,
    contact2: np.ndarray,
    normal1: np.ndarray,
    normal2: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The four contacts and outward normals of each pair, order a.p1, a.p2, b.p1, b.p2: the
    one layout of a pair's contacts (``GraspSet.pair_contacts``, and per-grasp arrays of any
    other source: the selection's cloud contacts, the closed loop's exact labels).

    contact*, normal* : (g, 3) per-grasp arrays; index_a, index_b : (m,) rows of them
    Returns (points, normals), each (m, 4, 3) float64.
    """
    points = np.stack(
        [contact1[index_a], contact2[index_a], contact1[index_b], contact2[index_b]], axis=1
    )
    normals = np.stack(
        [normal1[index_a], normal2[index_a], normal1[index_b], normal2[index_b]], axis=1
    )
    return np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64)


def _nullable(values: np.ndarray, finite: bool = False) -> pa.Array:
    """Floats with NaN as null (a value that does not exist, e.g. no solution); ``finite``:
    ±inf too."""
    values = np.asarray(values, dtype=np.float64)
    mask = ~np.isfinite(values) if finite else np.isnan(values)
    return pa.array(values, mask=mask, type=pa.float64())


def _fixed_or_nan(table: pa.Table, column: str, width: int) -> np.ndarray:
    """A nullable fixed_size_list column as (n, width) float64, NaN rows where null."""
    chunk = table.column(column).combine_chunks()
    out = np.full((len(chunk), width), np.nan)
    valid = ~np.asarray(chunk.is_null().to_numpy(zero_copy_only=False), dtype=bool)
    if valid.any():
        values = chunk.filter(pa.array(valid)).flatten().to_numpy(zero_copy_only=False)
        out[valid] = np.asarray(values, dtype=np.float64).reshape(-1, width)
    return out


def _gripper_column(table: pa.Table) -> np.ndarray:
    """grasps.gripper as (g,) int8; null (a shard written before the column existed) is 0."""
    if "gripper" not in table.column_names:
        return np.zeros(table.num_rows, dtype=np.int8)
    column = table.column("gripper").combine_chunks().fill_null(0)
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.int8)


def _strings(table: pa.Table, column: str) -> list[Any]:
    return table.column(column).to_pylist()


def _first(table: pa.Table, column: str, default: Any) -> Any:
    """The value of a per-shard constant column (its first row), ``default`` with no rows."""
    return table.column(column)[0].as_py() if table.num_rows else default


def _build(schema: pa.Schema, columns: Mapping[str, Any]) -> pa.Table:
    """A Table of exactly ``schema`` from one value sequence per column (all columns named)."""
    arrays = []
    for schema_field in schema:
        value = columns[schema_field.name]
        if isinstance(value, pa.Array):
            arrays.append(value.cast(schema_field.type))
        else:
            arrays.append(pa.array(value, type=schema_field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


# --------------------------------------------------------------------------- grasps


@dataclass(frozen=True)
class GraspSet:
    """An object's single grasps, object frame (the ``grasps`` table).

    poses : (g, 4, 4) float64 — T_object_tcp
    contact1, contact2 : (g, 3) float64 — contacts [m]
    normal1, normal2 : (g, 3) float64 — outward unit normals at the contacts
    block_id : (g,) int16 — sampling block of contact1 (−1: not sampled here, e.g. imported)
    approach_index : (g,) int8 — first collision-free approach (−1: unknown)
    cone_tan : γ of the friction cone the grasps were sampled with (NaN: unknown)
    grasp_id : (g,) int32 — ids in the table (default 0..g−1; imports may leave gaps)
    gripper : (g,) int8 — the run's gripper each grasp is for: 0 = arm A's (``sampling.gripper``),
        1 = arm B's (``sampling.gripper_b``, mixed pairs); default all 0
    stats : the sampler's counters (``GraspStats.from_counts`` turns them into a row)
    """

    poses: np.ndarray
    contact1: np.ndarray
    contact2: np.ndarray
    normal1: np.ndarray
    normal2: np.ndarray
    block_id: np.ndarray | None = None
    approach_index: np.ndarray | None = None
    cone_tan: float = math.nan
    grasp_id: np.ndarray | None = None
    gripper: np.ndarray | None = None
    stats: dict[str, Any] = field(default_factory=dict, compare=False)

    schema: ClassVar[pa.Schema] = GRASPS

    def __post_init__(self) -> None:
        n = len(self.poses)
        if self.block_id is None:
            object.__setattr__(self, "block_id", np.full(n, -1, dtype=np.int16))
        if self.approach_index is None:
            object.__setattr__(self, "approach_index", np.full(n, -1, dtype=np.int8))
        if self.grasp_id is None:
            object.__setattr__(self, "grasp_id", np.arange(n, dtype=np.int32))
        if self.gripper is None:
            object.__setattr__(self, "gripper", np.zeros(n, dtype=np.int8))

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def width_m(self) -> np.ndarray:
        """(g,) float64 — contact distance ‖p1 − p2‖ [m]."""
        return np.linalg.norm(self.contact1 - self.contact2, axis=1)

    @classmethod
    def empty(cls, cone_tan: float = math.nan) -> GraspSet:
        return cls(
            poses=np.zeros((0, 4, 4)),
            contact1=np.zeros((0, 3)),
            contact2=np.zeros((0, 3)),
            normal1=np.zeros((0, 3)),
            normal2=np.zeros((0, 3)),
            cone_tan=cone_tan,
        )

    def pair_contacts(
        self, index_a: np.ndarray, index_b: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Contacts and normals of pairs in the order ``[a.p1, a.p2, b.p1, b.p2]``: the input
        of ``measures.pair_measures`` and of any explicit-G reference (tests, benchmarks).
        ``index_a``/``index_b`` are rows of this set (``contacts_of`` takes grasp ids).

        Returns contacts (n, 4, 3) [m], normals (n, 4, 3).
        """
        return pair_contacts(
            self.contact1, self.contact2, self.normal1, self.normal2, index_a, index_b
        )

    def rows_of(self, grasp_ids: np.ndarray) -> np.ndarray:
        """(k,) int64 rows of these grasp ids (``pairs.grasp_a``/``grasp_b``): the one id → row
        map. Raises KeyError naming an id this set does not hold."""
        assert self.grasp_id is not None
        ids = np.asarray(grasp_ids, dtype=np.int64)
        order = np.argsort(self.grasp_id, kind="stable")
        sorted_ids = self.grasp_id[order].astype(np.int64)
        position = np.searchsorted(sorted_ids, ids)
        found = position < len(sorted_ids)
        found[found] = sorted_ids[position[found]] == ids[found]
        if not found.all():
            raise KeyError(f"grasp id {int(ids[~found][0])} is not in this grasp set")
        return order[position].astype(np.int64)

    def pair_poses(self, grasp_a: np.ndarray, grasp_b: np.ndarray) -> np.ndarray:
        """(k, 2, 4, 4) T_object_tcp of pairs given by grasp ids (a, b)."""
        return np.stack([self.poses[self.rows_of(grasp_a)], self.poses[self.rows_of(grasp_b)]], 1)

    def contacts_of(
        self, grasp_a: np.ndarray, grasp_b: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``pair_contacts`` of pairs given by grasp ids (``pairs.grasp_a/b``), not rows."""
        return self.pair_contacts(self.rows_of(grasp_a), self.rows_of(grasp_b))

    def poses_by_id(self) -> np.ndarray:
        """(max grasp_id + 1, 4, 4) poses indexed by grasp_id (zeros where an id is absent)."""
        assert self.grasp_id is not None
        if len(self) == 0:
            return np.zeros((0, 4, 4))
        indexed = np.zeros((int(self.grasp_id.max()) + 1, 4, 4))
        indexed[self.grasp_id] = self.poses
        return indexed

    def to_table(self, object_id: str) -> pa.Table:
        n = len(self)
        return _build(
            GRASPS,
            {
                "object_id": [object_id] * n,
                "grasp_id": self.grasp_id,
                "pose": _list_array(self.poses, 16),
                "contact1": _list_array(self.contact1, 3),
                "contact2": _list_array(self.contact2, 3),
                "normal1": _list_array(self.normal1, 3),
                "normal2": _list_array(self.normal2, 3),
                "width_m": self.width_m,
                "block_id": self.block_id,
                "approach_index": self.approach_index,
                "cone_tan": np.full(n, self.cone_tan),
                "gripper": np.asarray(self.gripper, dtype=np.int8),
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> GraspSet:
        cone = _column(table, "cone_tan", np.float64)
        return cls(
            poses=_fixed(table, "pose", 16).reshape(-1, 4, 4),
            contact1=_fixed(table, "contact1", 3),
            contact2=_fixed(table, "contact2", 3),
            normal1=_fixed(table, "normal1", 3),
            normal2=_fixed(table, "normal2", 3),
            block_id=_column(table, "block_id", np.int16),
            approach_index=_column(table, "approach_index", np.int8),
            cone_tan=float(cone[0]) if len(cone) else math.nan,
            grasp_id=_column(table, "grasp_id", np.int32),
            gripper=_gripper_column(table),
        )


@dataclass(frozen=True)
class _OneRow:
    """A record that is one row of its table (keyed by ``object_id``)."""

    schema: ClassVar[pa.Schema]

    def to_table(self, object_id: str) -> pa.Table:
        values = {f.name: [getattr(self, f.name)] for f in fields(self)}
        return _build(self.schema, {"object_id": [object_id], **values})

    @classmethod
    def from_table(cls, table: pa.Table, row: int = 0) -> Any:
        values = table.slice(row, 1).to_pylist()[0]
        return cls(**{f.name: values[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class GraspStats(_OneRow):
    """How the grasp sampler fared on one object (one ``grasp_stats`` row)."""

    target: int
    n_grasps: int
    shortfall: int
    n_points: int
    n_antipodal: int
    n_collision_free: int
    n_fcl_queries: int
    rounds: int
    reason: str | None

    schema: ClassVar[pa.Schema] = GRASP_STATS

    @classmethod
    def from_counts(cls, counts: Mapping[str, Any]) -> GraspStats:
        """From ``sample_grasps``' counters (extra keys such as ``seconds`` are not stored)."""
        return cls(**{f.name: counts[f.name] for f in fields(cls)})


# --------------------------------------------------------------------------- pairs


@dataclass(frozen=True)
class PairSet:
    """An object's kept grasp pairs, ordered by (tercile, omega) (the ``pairs`` table).

    grasp_a, grasp_b : (m,) int64 — grasp indices, grasp_a < grasp_b; with mixed pairs grasp_a is
        arm A's (gripper 0) and grasp_b arm B's (gripper 1)
    omega : (m,) float64 — ‖G c‖₂ (< omega_max)
    msv : (m,) float64 — σ_min(G) [m]
    lambda_min : (m,) float64 — λ_min(GGᵀ) [m²] (≥ lambda_eps_m2)
    cos_theta_g : (m,) float64 — in [0, 1]
    tercile : (m,) int8 — ω-tercile among the force-closure pairs, 0 = lowest ω
    stats : counts (see ``label_pairs``) and, when m = 0, a one-line ``reason``
    pair_id : (m,) int32 — ids in the table (default 0..m−1, the order above)
    """

    grasp_a: np.ndarray
    grasp_b: np.ndarray
    omega: np.ndarray
    msv: np.ndarray
    lambda_min: np.ndarray
    cos_theta_g: np.ndarray
    tercile: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict, compare=False)
    pair_id: np.ndarray | None = None

    schema: ClassVar[pa.Schema] = PAIRS

    def __post_init__(self) -> None:
        if self.pair_id is None:
            object.__setattr__(self, "pair_id", np.arange(len(self.grasp_a), dtype=np.int32))

    def __len__(self) -> int:
        return len(self.grasp_a)

    def to_table(self, object_id: str) -> pa.Table:
        m = len(self)
        return _build(
            PAIRS,
            {
                "object_id": [object_id] * m,
                "pair_id": self.pair_id,
                "grasp_a": np.asarray(self.grasp_a, dtype=np.int32),
                "grasp_b": np.asarray(self.grasp_b, dtype=np.int32),
                "omega": self.omega,
                "msv": self.msv,
                "lambda_min": self.lambda_min,
                "cos_theta_g": self.cos_theta_g,
                "tercile": np.asarray(self.tercile, dtype=np.int8),
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> PairSet:
        """Rows in table order (pair_id order as written); grasp ids as int64 indices."""
        return cls(
            grasp_a=_column(table, "grasp_a", np.int64),
            grasp_b=_column(table, "grasp_b", np.int64),
            omega=_column(table, "omega", np.float64),
            msv=_column(table, "msv", np.float64),
            lambda_min=_column(table, "lambda_min", np.float64),
            cos_theta_g=_column(table, "cos_theta_g", np.float64),
            tercile=_column(table, "tercile", np.int8),
            pair_id=_column(table, "pair_id", np.int32),
        )


@dataclass(frozen=True)
class PairStats(_OneRow):
    """How many pairs each filter removed for one object (one ``pair_stats`` row)."""

    n_grasps: int
    n_candidates: int
    n_too_close: int
    n_omega_fail: int
    n_lambda_fail: int
    n_force_closure: int
    n_gripper_collisions_replaced: int
    n_kept: int
    reason: str | None

    schema: ClassVar[pa.Schema] = PAIR_STATS

    @classmethod
    def from_counts(cls, n_grasps: int, counts: Mapping[str, Any]) -> PairStats:
        """From ``label_pairs``' counters (a count it did not reach is 0, e.g. < 2 grasps)."""
        values = {f.name: counts.get(f.name, 0) for f in fields(cls)}
        values.update(n_grasps=n_grasps, reason=counts.get("reason"))
        return cls(**values)


# --------------------------------------------------------------------------- scenes

_NAN_POSE = np.full((4, 4), np.nan)
_NAN2 = np.full(2, np.nan)


@dataclass(frozen=True)
class SceneRecord:
    """One rendered (or skipped) scene: one ``scenes`` row; see the schema for every field.

    Poses are (4, 4) float64 arrays; ``intrinsics`` (6,), ``look_at`` (3,), the camera
    arrays (2,) — camera 1, camera 2.
    """

    scene_id: str
    object_id: str
    scene_index: int
    status: str
    reason: str | None
    T_world_object: np.ndarray
    T_object_world: np.ndarray
    T_world_camera1: np.ndarray
    T_world_camera2: np.ndarray
    intrinsics: np.ndarray
    intrinsics_preset: str
    look_at: np.ndarray
    yaw_rad: float
    camera_radius_m: np.ndarray
    camera_elevation_rad: np.ndarray
    camera_azimuth_rad: np.ndarray
    points_path: str | None
    n_points: int
    n_points_camera1: int
    n_points_camera2: int
    voxel_size_m: float
    depth_noise_m: float
    n_pairs: int
    n_visible: int
    n_table_collision: int
    n_usable: int
    seed: int

    schema: ClassVar[pa.Schema] = SCENES
    _WIDTHS: ClassVar[dict[str, int]] = {
        "T_world_object": 16,
        "T_object_world": 16,
        "T_world_camera1": 16,
        "T_world_camera2": 16,
        "intrinsics": 6,
        "look_at": 3,
        "camera_radius_m": 2,
        "camera_elevation_rad": 2,
        "camera_azimuth_rad": 2,
    }

    @classmethod
    def skipped(
        cls,
        scene_id: str,
        object_id: str,
        scene_index: int,
        reason: str,
        intrinsics: np.ndarray,
        **settings: Any,
    ) -> SceneRecord:
        """A scene of an object that has no usable stable pose: NaN poses, no cloud, no pairs.

        settings : intrinsics_preset, voxel_size_m, depth_noise_m, seed
        """
        return cls(
            scene_id=scene_id,
            object_id=object_id,
            scene_index=scene_index,
            status="skipped",
            reason=reason,
            T_world_object=_NAN_POSE,
            T_object_world=_NAN_POSE,
            T_world_camera1=_NAN_POSE,
            T_world_camera2=_NAN_POSE,
            intrinsics=np.asarray(intrinsics, dtype=np.float64),
            look_at=np.full(3, np.nan),
            yaw_rad=math.nan,
            camera_radius_m=_NAN2,
            camera_elevation_rad=_NAN2,
            camera_azimuth_rad=_NAN2,
            points_path=None,
            n_points=0,
            n_points_camera1=0,
            n_points_camera2=0,
            n_pairs=0,
            n_visible=0,
            n_table_collision=0,
            n_usable=0,
            **settings,
        )

    def to_table(self) -> pa.Table:
        columns: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in self._WIDTHS:
                columns[f.name] = _list_array(np.asarray(value), self._WIDTHS[f.name])
            else:
                columns[f.name] = [value]
        return _build(SCENES, columns)

    @classmethod
    def from_table(cls, table: pa.Table, row: int = 0) -> SceneRecord:
        values = table.slice(row, 1).to_pylist()[0]
        for name, width in cls._WIDTHS.items():
            array = np.asarray(values[name], dtype=np.float64)
            values[name] = array.reshape(4, 4) if width == 16 else array
        return cls(**{f.name: values[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class ScenePairs:
    """Every pair of an object in one scene: its ``scene_pairs`` rows.

    pair_id : (m,) int32 — pairs.pair_id
    n_points_a, n_points_b : (m,) int32 — stored points in each gripper's closing volume
    visible : (m,) bool — both counts ≥ min_points
    table_collision : (m,) bool — either gripper or its approach intersects the table
    """

    pair_id: np.ndarray
    n_points_a: np.ndarray
    n_points_b: np.ndarray
    visible: np.ndarray
    table_collision: np.ndarray

    schema: ClassVar[pa.Schema] = SCENE_PAIRS

    def __len__(self) -> int:
        return len(self.pair_id)

    @property
    def usable(self) -> np.ndarray:
        """(m,) bool — visible and free of the table: a training sample of this scene."""
        return self.visible & ~self.table_collision

    @classmethod
    def empty(cls) -> ScenePairs:
        none = np.zeros(0, dtype=np.int32)
        return cls(none, none, none, np.zeros(0, dtype=bool), np.zeros(0, dtype=bool))

    def to_table(self, scene_id: str, object_id: str) -> pa.Table:
        m = len(self)
        return _build(
            SCENE_PAIRS,
            {
                "scene_id": [scene_id] * m,
                "object_id": [object_id] * m,
                "pair_id": self.pair_id,
                "n_points_a": self.n_points_a,
                "n_points_b": self.n_points_b,
                "visible": self.visible,
                "table_collision": self.table_collision,
                "usable": self.usable,
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> ScenePairs:
        return cls(
            pair_id=_column(table, "pair_id", np.int32),
            n_points_a=_column(table, "n_points_a", np.int32),
            n_points_b=_column(table, "n_points_b", np.int32),
            visible=_column(table, "visible", bool),
            table_collision=_column(table, "table_collision", bool),
        )


# --------------------------------------------------------------------------- later stages


@dataclass(frozen=True)
class PairPhysics:
    """The force-optimised payload of an object's pairs (its ``pair_physics`` rows).

    pair_id : (m,) int32; feasible : (m,) bool; peak_force_per_kg : (m,) [N/kg] (NaN: infeasible)
    max_payload_kg : (m,) [kg]; payload_ok : (m,) bool; forces : (m, 12) [N] at 1 kg
    status : (m,) solver status; iterations : (m,) int32
    com_source, mu, f_max, payload_kg, torsion_m, tilt_deg : the settings of the whole shard
    """

    pair_id: np.ndarray
    feasible: np.ndarray
    peak_force_per_kg: np.ndarray
    max_payload_kg: np.ndarray
    payload_ok: np.ndarray
    forces: np.ndarray
    status: list[str]
    iterations: np.ndarray
    com_source: str
    mu: float
    f_max: float
    payload_kg: float
    torsion_m: float
    tilt_deg: float

    schema: ClassVar[pa.Schema] = PAIR_PHYSICS

    def __len__(self) -> int:
        return len(self.pair_id)

    def to_table(self, object_id: str) -> pa.Table:
        m = len(self)
        return _build(
            PAIR_PHYSICS,
            {
                "object_id": [object_id] * m,
                "pair_id": self.pair_id,
                "feasible": self.feasible,
                "peak_force_per_kg": _nullable(self.peak_force_per_kg),
                "max_payload_kg": self.max_payload_kg,
                "payload_ok": self.payload_ok,
                "forces": _list_array(self.forces, 12),
                "status": self.status,
                "iterations": self.iterations,
                "com_source": [self.com_source] * m,
                **{k: np.full(m, getattr(self, k)) for k in _PHYSICS_SETTINGS},
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> PairPhysics:
        return cls(
            pair_id=_column(table, "pair_id", np.int32),
            feasible=_column(table, "feasible", bool),
            peak_force_per_kg=_column(table, "peak_force_per_kg", np.float64),
            max_payload_kg=_column(table, "max_payload_kg", np.float64),
            payload_ok=_column(table, "payload_ok", bool),
            forces=_fixed(table, "forces", 12),
            status=_strings(table, "status"),
            iterations=_column(table, "iterations", np.int32),
            com_source=_first(table, "com_source", ""),
            **{k: float(_first(table, k, math.nan)) for k in _PHYSICS_SETTINGS},
        )


_PHYSICS_SETTINGS = ("mu", "f_max", "payload_kg", "torsion_m", "tilt_deg")


@dataclass(frozen=True)
class PairLifts:
    """Simulated lifts of a sample of an object's pairs (its ``pair_lifts`` rows).

    pair_id : (k,) int32; success : (k,) bool; rise_m : (k,) [m]
    slip_m : (k, 2) [m], slip_deg : (k, 2) [deg] — relative to gripper a, b
    pads_touching : (k,) int8; payload_kg, grip_force_n, mu, collision : the shard's settings
    """

    pair_id: np.ndarray
    success: np.ndarray
    rise_m: np.ndarray
    slip_m: np.ndarray
    slip_deg: np.ndarray
    pads_touching: np.ndarray
    payload_kg: float
    grip_force_n: float
    mu: float
    collision: str = "patches"

    schema: ClassVar[pa.Schema] = PAIR_LIFTS

    def __len__(self) -> int:
        return len(self.pair_id)

    def to_table(self, object_id: str) -> pa.Table:
        k = len(self)
        return _build(
            PAIR_LIFTS,
            {
                "object_id": [object_id] * k,
                "pair_id": self.pair_id,
                "success": self.success,
                "rise_m": self.rise_m,
                "slip_a_m": self.slip_m[:, 0],
                "slip_b_m": self.slip_m[:, 1],
                "slip_a_deg": self.slip_deg[:, 0],
                "slip_b_deg": self.slip_deg[:, 1],
                "pads_touching": self.pads_touching,
                "payload_kg": np.full(k, self.payload_kg),
                "grip_force_n": np.full(k, self.grip_force_n),
                "mu": np.full(k, self.mu),
                "collision": [self.collision] * k,
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> PairLifts:
        def per_gripper(unit: str) -> np.ndarray:  # slip_a_<unit>, slip_b_<unit> → (k, 2)
            a, b = (_column(table, f"slip_{g}_{unit}", np.float64) for g in ("a", "b"))
            return np.stack([a, b], axis=1).reshape(-1, 2)

        return cls(
            pair_id=_column(table, "pair_id", np.int32),
            success=_column(table, "success", bool),
            rise_m=_column(table, "rise_m", np.float64),
            slip_m=per_gripper("m"),
            slip_deg=per_gripper("deg"),
            pads_touching=_column(table, "pads_touching", np.int8),
            payload_kg=float(_first(table, "payload_kg", math.nan)),
            grip_force_n=float(_first(table, "grip_force_n", math.nan)),
            mu=float(_first(table, "mu", math.nan)),
            collision=_first(table, "collision", "patches"),
        )


ASSIGNMENTS = ("ab", "ba")  # scene_reach.assignment: which arm takes grasp_a (index 0, 1)


@dataclass(frozen=True)
class ScenePairReach:
    """Dual-arm reachability of every pair of one scene (its ``scene_reach`` rows).

    pair_id : (m,) int32; setup : the arm setup's name; reachable : (m,) bool
    assignment : (m,) int8 — 0 'ab', 1 'ba', −1 none; reason : (m,) None, 'no_ik', 'arm_collision'
    min_clearance_m, environment_clearance_m, joint_limit_margin_rad, manipulability_a,
    manipulability_b : (m,) float64 (NaN: none); n_solutions, n_checks : (m,) int32
    q_left, q_right : (m, j) [rad], j joints of the setup's arm (6 for a UR5e, 7 for an FR3;
        NaN: none)
    """

    pair_id: np.ndarray
    setup: str
    reachable: np.ndarray
    assignment: np.ndarray
    reason: list[str | None]
    min_clearance_m: np.ndarray
    environment_clearance_m: np.ndarray
    joint_limit_margin_rad: np.ndarray
    manipulability_a: np.ndarray
    manipulability_b: np.ndarray
    n_solutions: np.ndarray
    n_checks: np.ndarray
    q_left: np.ndarray
    q_right: np.ndarray

    schema: ClassVar[pa.Schema] = SCENE_REACH
    _NULLABLE: ClassVar[tuple[str, ...]] = (
        "min_clearance_m",
        "environment_clearance_m",
        "joint_limit_margin_rad",
        "manipulability_a",
        "manipulability_b",
    )

    def __len__(self) -> int:
        return len(self.pair_id)

    @classmethod
    def empty(cls, setup: str) -> ScenePairReach:
        """A scene without a placement (status 'skipped'): zero rows."""
        none, joints = np.zeros(0), np.zeros((0, 6))
        ints = np.zeros(0, dtype=np.int32)
        return cls(
            ints,
            setup,
            np.zeros(0, bool),
            np.zeros(0, np.int8),
            [],
            none,
            none,
            none,
            none,
            none,
            ints,
            ints,
            joints,
            joints,
        )

    def to_table(self, scene_id: str, object_id: str) -> pa.Table:
        m = len(self)
        names = np.array([*ASSIGNMENTS, None], dtype=object)  # −1 → the last entry, None
        return _build(
            SCENE_REACH,
            {
                "scene_id": [scene_id] * m,
                "object_id": [object_id] * m,
                "pair_id": np.asarray(self.pair_id, dtype=np.int32),
                "setup": [self.setup] * m,
                "reachable": self.reachable,
                "assignment": names[np.asarray(self.assignment, dtype=np.int64)].tolist(),
                "reason": self.reason,
                **{k: _nullable(getattr(self, k)) for k in self._NULLABLE},
                "n_solutions": self.n_solutions,
                "n_checks": self.n_checks,
                "q_left": _joint_lists(self.q_left),
                "q_right": _joint_lists(self.q_right),
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> ScenePairReach:
        codes = {name: i for i, name in enumerate(ASSIGNMENTS)}
        return cls(
            pair_id=_column(table, "pair_id", np.int32),
            setup=_first(table, "setup", ""),
            reachable=_column(table, "reachable", bool),
            assignment=np.array(
                [codes.get(a, -1) for a in _strings(table, "assignment")], dtype=np.int8
            ),
            reason=_strings(table, "reason"),
            **{k: _column(table, k, np.float64) for k in cls._NULLABLE},
            n_solutions=_column(table, "n_solutions", np.int32),
            n_checks=_column(table, "n_checks", np.int32),
            q_left=_joints(table, "q_left"),
            q_right=_joints(table, "q_right"),
        )


@dataclass(frozen=True)
class Predictions:
    """A model's scores on the evaluated (scene, pair) samples (its ``predictions`` rows).

    scene_id, object_id, split : (s,) str; pair_id : (s,) int32
    probabilities : (s, 3) float64 — P(bad), P(medium), P(good) (the analytic reference puts
        its Q in P(good) and zeros elsewhere)
    tie_break : (s,) float64 — seeded U[0, 1) keys breaking ranking ties
    """

    scene_id: list[str]
    object_id: list[str]
    pair_id: np.ndarray
    split: list[str]
    probabilities: np.ndarray
    tie_break: np.ndarray

    schema: ClassVar[pa.Schema] = PREDICTIONS

    def __len__(self) -> int:
        return len(self.pair_id)

    def to_table(self, model_id: str) -> pa.Table:
        p = np.asarray(self.probabilities, dtype=np.float64).reshape(-1, 3)
        return _build(
            PREDICTIONS,
            {
                "model_id": [model_id] * len(self),
                "scene_id": list(self.scene_id),
                "object_id": list(self.object_id),
                "pair_id": self.pair_id,
                "split": list(self.split),
                "p_bad": p[:, 0],
                "p_medium": p[:, 1],
                "p_good": p[:, 2],
                "tie_break": self.tie_break,
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> Predictions:
        p = [_column(table, name, np.float64) for name in ("p_bad", "p_medium", "p_good")]
        return cls(
            scene_id=_strings(table, "scene_id"),
            object_id=_strings(table, "object_id"),
            pair_id=_column(table, "pair_id", np.int32),
            split=_strings(table, "split"),
            probabilities=np.stack(p, axis=1).reshape(-1, 3),
            tie_break=_column(table, "tie_break", np.float64),
        )


@dataclass(frozen=True)
class CloudPredictions:
    """A model's scores on the evaluated candidates of selection (its ``cloud_predictions``
    rows): the val/test candidates whose success is known.

    scene_id, object_id, split : (s,) str; pair_id : (s,) int32 (``cloud_pairs.pair_id``)
    p_good, p_success, tie_break : (s,) float64 (p_success NaN: the model has no such output)
    """

    scene_id: list[str]
    object_id: list[str]
    pair_id: np.ndarray
    split: list[str]
    p_good: np.ndarray
    p_success: np.ndarray
    tie_break: np.ndarray

    schema: ClassVar[pa.Schema] = CLOUD_PREDICTIONS

    def __len__(self) -> int:
        return len(self.pair_id)

    def to_table(self, model_id: str) -> pa.Table:
        p_success = np.asarray(self.p_success, dtype=np.float64)
        known = np.isfinite(p_success)
        return _build(
            CLOUD_PREDICTIONS,
            {
                "model_id": [model_id] * len(self),
                "scene_id": list(self.scene_id),
                "object_id": list(self.object_id),
                "pair_id": self.pair_id,
                "split": list(self.split),
                "p_good": self.p_good,
                "p_success": pa.array(p_success, mask=~known, type=pa.float64()),
                "score": np.where(known, p_success, self.p_good),
                "tie_break": self.tie_break,
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> CloudPredictions:
        return cls(
            scene_id=_strings(table, "scene_id"),
            object_id=_strings(table, "object_id"),
            pair_id=_column(table, "pair_id", np.int32),
            split=_strings(table, "split"),
            p_good=_column(table, "p_good", np.float64),
            p_success=_column(table, "p_success", np.float64),
            tie_break=_column(table, "tie_break", np.float64),
        )


@dataclass(frozen=True)
class SelectionChecks:
    """Each method's pick on one scene's camera clouds, checked on the mesh and lifted (the
    scene's ``selection_checks`` rows, one per method and model).

    picks : one dict per row, keyed by the table's per-pick columns (``PICK_COLUMNS``:
        ``learning.closed_loop``'s picks; T_object_tcp_a/b a 16-list or None; None: null)
    n_cloud_points, msv_max, threshold_medium, threshold_good, seconds : the scene's
    """

    picks: tuple[dict[str, Any], ...]
    n_cloud_points: int
    msv_max: float
    threshold_medium: float
    threshold_good: float
    seconds: float

    schema: ClassVar[pa.Schema] = SELECTION_CHECKS
    _SCENE: ClassVar[tuple[str, ...]] = (
        "n_cloud_points",
        "msv_max",
        "threshold_medium",
        "threshold_good",
        "seconds",
    )

    def __len__(self) -> int:
        return len(self.picks)

    @classmethod
    def columns(cls) -> tuple[str, ...]:
        """The per-pick columns, in the table's order."""
        return tuple(
            f.name
            for f in SELECTION_CHECKS
            if f.name not in ("scene_id", "object_id") and f.name not in cls._SCENE
        )

    def to_table(self, scene_id: str, object_id: str) -> pa.Table:
        k = len(self)
        columns: dict[str, Any] = {"scene_id": [scene_id] * k, "object_id": [object_id] * k}
        for name in self.columns():  # a few methods per scene
            columns[name] = [_finite_or_none(pick.get(name)) for pick in self.picks]
        for name in self._SCENE:
            columns[name] = [getattr(self, name)] * k
        return _build(SELECTION_CHECKS, columns)

    @classmethod
    def from_table(cls, table: pa.Table) -> SelectionChecks:
        rows = table.select(list(cls.columns())).to_pylist()
        scene = {name: _first(table, name, math.nan) for name in cls._SCENE}
        return cls(picks=tuple(rows), **scene)


def _finite_or_none(value: Any) -> Any:
    """A float that is not finite is null; other values as they are."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


LIFT_STRATA = ("random", "payload")  # cloud_pairs.lift_stratum, by CloudPairs.lift_stratum


@dataclass(frozen=True)
class CloudPairs:
    """The candidate pairs selection proposes on one scene's fused cloud, labelled exactly on the
    mesh (the scene's ``cloud_pairs`` rows; docs/learning.md, "cloud_pairs").

    pair_id, grasp_a, grasp_b : (m,) int32 — the pair's row, its grasps' rows in the cloud file
    pose_a, pose_b : (m, 4, 4) T_canonical_tcp [m]; width_a, width_b : (m,) [m]
    far_unseen_a, far_unseen_b, analytic_force_closure, mirrored : (m,) bool
    n_closing_a, n_closing_b : (m,) int32; analytic_score : (m,) float64 (NaN: none)
    the exact flags (mesh_collision_a … force_closure, payload_ok) : (m,) bool
    omega, lambda_min, msv, cos_theta_g, score : (m,) float64 (NaN: no contacts); label (m,) int8
    max_payload_kg : (m,) float64 (NaN: not solved exactly)
    lift_stratum : (m,) int8 — −1 not simulated, else the row of ``LIFT_STRATA``
    lifted : (m,) bool (where simulated); lift_rise_m, lift_slip_m : (m,) (NaN: none);
    pads_touching : (m,) int8 (−1: not simulated)
    cloud_path, msv_max, threshold_medium, threshold_good : the scene's
    """

    pair_id: np.ndarray
    grasp_a: np.ndarray
    grasp_b: np.ndarray
    pose_a: np.ndarray
    pose_b: np.ndarray
    width_a: np.ndarray
    width_b: np.ndarray
    far_unseen_a: np.ndarray
    far_unseen_b: np.ndarray
    n_closing_a: np.ndarray
    n_closing_b: np.ndarray
    analytic_score: np.ndarray
    analytic_force_closure: np.ndarray
    mirrored: np.ndarray
    mesh_collision_a: np.ndarray
    mesh_collision_b: np.ndarray
    table_collision: np.ndarray
    gripper_collision: np.ndarray
    collision_free: np.ndarray
    contacts_found: np.ndarray
    antipodal: np.ndarray
    force_closure: np.ndarray
    omega: np.ndarray
    lambda_min: np.ndarray
    msv: np.ndarray
    cos_theta_g: np.ndarray
    score: np.ndarray
    label: np.ndarray
    payload_ok: np.ndarray
    max_payload_kg: np.ndarray
    lift_stratum: np.ndarray
    lifted: np.ndarray
    lift_rise_m: np.ndarray
    lift_slip_m: np.ndarray
    pads_touching: np.ndarray
    cloud_path: str
    msv_max: float
    threshold_medium: float
    threshold_good: float

    schema: ClassVar[pa.Schema] = CLOUD_PAIRS
    _POSES: ClassVar[tuple[str, ...]] = ("pose_a", "pose_b")
    _NULLABLE: ClassVar[tuple[str, ...]] = (
        "analytic_score",
        "omega",
        "lambda_min",
        "msv",
        "cos_theta_g",
        "score",
        "max_payload_kg",
    )
    _SIMULATED: ClassVar[tuple[str, ...]] = ("lift_rise_m", "lift_slip_m")
    _SCENE: ClassVar[tuple[str, ...]] = (
        "cloud_path",
        "msv_max",
        "threshold_medium",
        "threshold_good",
    )
    _TYPES: ClassVar[dict[str, Any]] = {
        "pair_id": np.int32,
        "grasp_a": np.int32,
        "grasp_b": np.int32,
        "n_closing_a": np.int32,
        "n_closing_b": np.int32,
        "label": np.int8,
        "width_a": np.float64,
        "width_b": np.float64,
    }

    def __len__(self) -> int:
        return len(self.pair_id)

    @classmethod
    def empty(
        cls, cloud_path: str, msv_max: float, threshold_medium: float, threshold_good: float
    ) -> CloudPairs:
        """No candidate (a scene selection could not use): no rows, the scene's settings."""
        arrays: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in cls._POSES:
                arrays[f.name] = np.zeros((0, 4, 4))
            elif f.name in ("lift_stratum", "pads_touching"):
                arrays[f.name] = np.zeros(0, np.int8)
            elif f.name in cls._NULLABLE or f.name in cls._SIMULATED:
                arrays[f.name] = np.zeros(0)
            elif f.name not in cls._SCENE:
                arrays[f.name] = np.zeros(0, cls._TYPES.get(f.name, bool))
        return cls(
            **arrays,
            cloud_path=cloud_path,
            msv_max=msv_max,
            threshold_medium=threshold_medium,
            threshold_good=threshold_good,
        )

    @property
    def simulated(self) -> np.ndarray:
        """(m,) bool: the pairs with a simulated lift."""
        return np.asarray(self.lift_stratum) >= 0

    @property
    def success(self) -> np.ndarray:
        """(m,) float64: 1 / 0 where known — collision-free ∧ force closure ∧ lifted; a pair
        that collides or has no closure fails without a lift — NaN where only a lift would
        tell."""
        true_pair = np.asarray(self.collision_free) & np.asarray(self.force_closure)
        out = np.where(true_pair, np.nan, 0.0)
        simulated = self.simulated & true_pair
        out[simulated] = np.asarray(self.lifted, dtype=np.float64)[simulated]
        return out

    def to_table(self, scene_id: str, object_id: str) -> pa.Table:
        m = len(self)
        simulated = self.simulated
        columns: dict[str, Any] = {"scene_id": [scene_id] * m, "object_id": [object_id] * m}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in self._POSES:
                columns[f.name] = _list_array(np.asarray(value).reshape(-1, 16), 16)
            elif f.name in self._NULLABLE or f.name in self._SIMULATED:
                columns[f.name] = _nullable(value, finite=True)
            elif f.name in self._SCENE:
                columns[f.name] = [value] * m
            elif f.name == "lift_stratum":
                names = np.array(LIFT_STRATA, dtype=object)[np.maximum(value, 0)]
                columns[f.name] = pa.array(names, mask=~simulated, type=pa.string())
            elif f.name in ("lifted", "pads_touching"):
                columns[f.name] = pa.array(value, mask=~simulated)
            else:
                columns[f.name] = value
        success = self.success
        columns["success"] = pa.array(success == 1.0, mask=np.isnan(success), type=pa.bool_())
        return _build(CLOUD_PAIRS, columns)

    @classmethod
    def from_table(cls, table: pa.Table) -> CloudPairs:
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in cls._POSES:
                values[f.name] = _fixed(table, f.name, 16).reshape(-1, 4, 4)
            elif f.name in cls._NULLABLE or f.name in cls._SIMULATED:
                values[f.name] = _column(table, f.name, np.float64)
            elif f.name in cls._SCENE:
                values[f.name] = _first(table, f.name, math.nan)
            elif f.name == "lift_stratum":
                names = np.asarray(_strings(table, f.name), dtype=object)
                stratum = np.full(len(names), -1, dtype=np.int8)
                for k, name in enumerate(LIFT_STRATA):  # two strata
                    stratum[names == name] = k
                values[f.name] = stratum
            elif f.name in ("lifted", "pads_touching"):
                column = table.column(f.name).combine_chunks()
                filled = column.fill_null(False if f.name == "lifted" else -1)
                dtype = bool if f.name == "lifted" else np.int8
                values[f.name] = np.asarray(filled.to_numpy(zero_copy_only=False), dtype=dtype)
            else:
                values[f.name] = _column(table, f.name, cls._TYPES.get(f.name, bool))
        return cls(**values)


# --------------------------------------------------------------------------- imports


@dataclass(frozen=True)
class ImportedQualities:
    """An imported file's qualities as it stored them, one row per pair (the
    ``imported_qualities`` table; ``interop.da2_h5`` says how they map to ``pairs``).

    pair_id : (m,) int32 — the ``pairs.pair_id`` each file row became
    source_index : (m,) int64 — the row of the pair in the file's ``grasps/*`` datasets
    arms_swapped : (m,) bool — the file's arm 0 became grasp_b (pairs keep grasp_a < grasp_b)
    force_closure, dexterity, torque_optimization : (m,) float64 as stored, or None when the
        file has no such dataset (null in the table)
    origin_in_file : (3,) float64 — our object frame's origin in the file's frame [m]
    source_format : the layout read ('da2-h5'); source_file : the file, relative to the
        imported folder
    """

    pair_id: np.ndarray
    source_index: np.ndarray
    arms_swapped: np.ndarray
    force_closure: np.ndarray | None
    dexterity: np.ndarray | None
    torque_optimization: np.ndarray | None
    origin_in_file: np.ndarray
    source_format: str
    source_file: str

    schema: ClassVar[pa.Schema] = IMPORTED_QUALITIES

    def __len__(self) -> int:
        return len(self.pair_id)

    def to_table(self, object_id: str) -> pa.Table:
        m = len(self)

        def stored(values: np.ndarray | None) -> Any:
            return [None] * m if values is None else np.asarray(values, dtype=np.float64)

        return _build(
            IMPORTED_QUALITIES,
            {
                "object_id": [object_id] * m,
                "pair_id": np.asarray(self.pair_id, dtype=np.int32),
                "source_format": [self.source_format] * m,
                "source_file": [self.source_file] * m,
                "source_index": np.asarray(self.source_index, dtype=np.int64),
                "arms_swapped": np.asarray(self.arms_swapped, dtype=bool),
                "force_closure": stored(self.force_closure),
                "dexterity": stored(self.dexterity),
                "torque_optimization": stored(self.torque_optimization),
                "object_origin_in_file": _list_array(np.tile(self.origin_in_file, (m, 1)), 3),
            },
        )

    @classmethod
    def from_table(cls, table: pa.Table) -> ImportedQualities:
        def stored(column: str) -> np.ndarray | None:
            values = table.column(column)
            if len(values) and values.null_count == len(values):
                return None
            return _column(table, column, np.float64)

        origin = _fixed(table, "object_origin_in_file", 3)
        first = table.slice(0, 1).to_pylist()
        return cls(
            pair_id=_column(table, "pair_id", np.int32),
            source_index=_column(table, "source_index", np.int64),
            arms_swapped=_column(table, "arms_swapped", bool),
            force_closure=stored("force_closure"),
            dexterity=stored("dexterity"),
            torque_optimization=stored("torque_optimization"),
            origin_in_file=origin[0] if len(origin) else np.zeros(3),
            source_format=first[0]["source_format"] if first else "",
            source_file=first[0]["source_file"] if first else "",
        )


RECORDS: dict[str, type] = {
    "grasps": GraspSet,
    "grasp_stats": GraspStats,
    "pairs": PairSet,
    "pair_stats": PairStats,
    "scenes": SceneRecord,
    "scene_pairs": ScenePairs,
    "pair_physics": PairPhysics,
    "pair_lifts": PairLifts,
    "scene_reach": ScenePairReach,
    "predictions": Predictions,
    "cloud_predictions": CloudPredictions,
    "selection_checks": SelectionChecks,
    "imported_qualities": ImportedQualities,
    "cloud_pairs": CloudPairs,
}

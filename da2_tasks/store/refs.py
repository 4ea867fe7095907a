"""Typed, frozen references passed between the pipeline's tasks (instead of untyped dicts).

A task gets and returns these: hashes, names, counts and the relative paths of what it wrote,
never meshes or arrays. Every path is relative to the warehouse root, so a task result (a
cache record) stays valid when the warehouse is moved, copied or mounted elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Artefact:
    """One file a task wrote, as the manifest records it.

    path : relative to the warehouse root (``tables/pairs/shard=<id>/data.parquet``,
        ``meshes/<id>.ply``, ``clouds/<scene_id>.npz``)
    sha256 : of the file's bytes
    size : bytes
    rows : Parquet row count; None for a mesh or a cloud
    """

    path: str
    sha256: str
    size: int
    rows: int | None = None


@dataclass(frozen=True)
class ObjectRef:
    """One ingested source: its identity, its verdict and the files the ingest task wrote.

    object_id : content hash of the source bytes + normalisation parameters
    source_sha256 : SHA-256 of the source file (seeds the object's RNG streams)
    status : 'ok' or 'rejected'; reason says why when rejected
    shards : what the ingest task wrote (the ``objects`` shard and, when ok, the mesh)
    """

    object_id: str
    source_sha256: str
    name: str
    category: str
    status: str
    reason: str | None
    shards: tuple[Artefact, ...] = ()


@dataclass(frozen=True)
class SampleResult:
    """The sample task's result: the object, its grasp count and its two shards."""

    obj: ObjectRef
    n_grasps: int
    reason: str | None
    shards: tuple[Artefact, ...]


@dataclass(frozen=True)
class LabelResult:
    """The label task's result: the object, its grasp and pair counts and its two shards."""

    obj: ObjectRef
    n_grasps: int
    n_pairs: int
    grasp_reason: str | None
    pair_reason: str | None
    shards: tuple[Artefact, ...]


@dataclass(frozen=True)
class SceneResult:
    """The render task's result for one scene (status 'ok' or 'skipped')."""

    obj: ObjectRef
    scene_id: str
    scene_index: int
    status: str
    reason: str | None
    n_points: int
    n_pairs: int
    n_visible: int
    n_usable: int
    shards: tuple[Artefact, ...]

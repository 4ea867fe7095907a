"""Mesh discovery, validation and normalisation (docs/spec.md §3).

A source is a file; its identity is the SHA-256 of its bytes plus the normalisation
parameters, never its name. Normalising a mesh: load, merge duplicate vertices, drop degenerate
faces, orient z-up, rescale so the longest bounding-box side is s ~ U[0.6, 1.0] m (the object's
own RNG), centre at the volume centroid (watertight) or the area centroid (otherwise).

A file is read whole, once, by the ingest: the bytes it parses are the bytes it hashes. The run
hashed each file when it found it (``hash_sources``: the cache key); when the ingest reads other
bytes — the file was rewritten, or is being rewritten, meanwhile — it raises ``SourceChanged``
instead of ingesting them, so a mesh changing during a run is either ingested whole and
consistently (the content its key names) or not at all, with the reason; the next run takes
its new content.

File names are bytes on Linux. One that is not UTF-8 (a name from another system's encoding)
is read by its real name and recorded with the undecodable bytes written ``\\xNN``
(``printable``): its ``objects`` row is like any other's.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from da2_tasks.config import IngestConfig
from da2_tasks.objects.layout import category_from_layout
from da2_tasks.rng import RngStream, object_rng

KERNEL_VERSION = "ingest-3"  # bump when normalisation changes its output
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
METADATA_FILE = "metadata.csv"


class MeshRejected(ValueError):
    """A source mesh that cannot be used; the message is the one-line reason."""


class SourceChanged(OSError):
    """A source file whose bytes are not the ones the run hashed when it found it."""


def printable(text: str) -> str:
    """A file name as a table can hold it: its undecodable bytes (Python's surrogate escapes of
    a non-UTF-8 name) written ``\\xNN``; a UTF-8 name is returned unchanged."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return os.fsencode(text).decode("utf-8", "backslashreplace")
    return text


@dataclass(frozen=True)
class SourceMesh:
    """One source file to ingest (paths and metadata only: tasks get these, not meshes).

    path : absolute path of the file
    rel_path : path relative to the meshes folder (recorded in ``objects.source_path``)
    up : the file's up-vector in its own coordinates
    """

    path: str
    rel_path: str
    name: str
    category: str
    up: tuple[float, float, float]
    source_set: str
    sha256: str = ""  # of the file's bytes, filled once by ``hashed``; "" until then


def hashed(source: SourceMesh) -> SourceMesh:
    """The source with its content hash: read once, then used by every cache key."""
    if source.sha256:
        return source
    return dataclasses.replace(source, sha256=sha256_bytes(Path(source.path).read_bytes()))


@dataclass(frozen=True)
class NormalisedMesh:
    mesh: object  # trimesh.Trimesh in the object frame
    scale: float
    watertight: bool


@dataclass(frozen=True)
class PathProblem:
    """A path that looks like a mesh (or may hold meshes) but cannot be ingested.

    Becomes a ``rejected`` row of ``objects`` with ``reason``, so nothing is skipped without a
    trace: an unreadable file or directory, a directory named like a mesh file, a dangling
    symlink, a symlink loop, a duplicate of another file (reason ``duplicate_of <path>``).
    """

    rel_path: str
    reason: str
    source_set: str
    name: str
    category: str = "unknown"
    sha256: str = ""  # the file's content hash where it could be read (duplicates)


@dataclass(frozen=True)
class Discovery:
    """What ``discover`` found: ingestible sources and the paths that become rejected rows."""

    sources: list[SourceMesh]
    problems: list[PathProblem]


def discover_sources(folder: Path, default_up=(0.0, 0.0, 1.0), source_set: str | None = None):
    """The mesh files of ``discover`` (the problems left out); see ``discover``."""
    return discover(folder, default_up, source_set).sources


def discover(folder: Path, default_up=(0.0, 0.0, 1.0), source_set: str | None = None) -> Discovery:
    """All mesh files under ``folder`` (recursively, sorted), with ShapeNetSem metadata if any.

    A ``metadata.csv`` at the folder's root in ShapeNetSem layout (``fullId``, ``category``,
    ``up``, ``front``, ``unit``) supplies category and up-vector; files match by stem, with or
    without the ``wss.`` prefix of ``fullId``. ``unit`` is ignored: every mesh is rescaled.

    Symlinked directories are followed once (a directory reached twice, or a link back to an
    ancestor, is a problem, not a loop); every path with a mesh suffix that is not a readable
    file, and every directory that cannot be listed, is a ``PathProblem``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"meshes folder not found: {folder}")
    name_of_set = source_set or folder.name
    metadata = _read_metadata(folder / METADATA_FILE)
    sources: list[SourceMesh] = []
    problems: list[PathProblem] = []

    def meta(stem: str) -> dict[str, str]:
        return metadata.get(stem) or metadata.get("wss." + stem) or {}

    def problem(rel: str, reason: str) -> None:
        stem = Path(rel).stem
        row = meta(stem)
        category = (
            (row.get("category") or "").split(",")[0].strip()
            or category_from_layout(folder, folder / rel)
            or "unknown"
        )
        name = row.get("fullId") or printable(stem)
        problems.append(
            PathProblem(printable(rel), printable(reason), name_of_set, name, printable(category))
        )

    for rel, kind, detail in _walk(folder):
        looks_like_mesh = Path(rel).suffix.lower() in MESH_SUFFIXES
        if kind == "file" and looks_like_mesh:
            path = folder / rel
            row = meta(path.stem)
            category = (  # metadata.csv first, then a meshes/<Category>/<file> layout
                (row.get("category") or "").split(",")[0].strip()
                or category_from_layout(folder, path)
                or "unknown"
            )
            sources.append(
                SourceMesh(
                    path=str(path.absolute()),
                    rel_path=printable(rel),
                    name=row.get("fullId") or printable(path.stem),
                    category=printable(category),
                    up=_parse_vector(row.get("up"), default_up),
                    source_set=name_of_set,
                )
            )
        elif kind == "dir-problem" or (kind != "file" and looks_like_mesh):
            problem(rel, detail)
    sources.sort(key=lambda s: s.rel_path)
    problems.sort(key=lambda p: p.rel_path)
    return Discovery(sources, problems)


def _walk(folder: Path):
    """(relative path, kind, detail) of every entry under ``folder``, sorted per directory.

    kind: 'file'; 'dir' (a directory with a mesh-like name: detail says so); 'other' (a
    dangling link, a socket, ...: detail says what); 'dir-problem' (a directory that could not
    be listed, or a symlink to a directory already visited). Directory symlinks are followed
    once: each real directory (device, inode) is listed at most once.
    """
    seen: dict[tuple[int, int], str] = {}
    root_stat = folder.stat()
    seen[(root_stat.st_dev, root_stat.st_ino)] = "."
    stack: list[tuple[Path, str]] = [(folder, "")]
    while stack:
        directory, prefix = stack.pop()
        try:
            entries = sorted(os.scandir(directory), key=lambda e: e.name)
        except OSError as error:
            yield prefix.rstrip("/") or ".", "dir-problem", f"unreadable directory ({_why(error)})"
            continue
        subdirs = []
        for entry in entries:
            rel = prefix + entry.name
            try:
                is_dir = entry.is_dir(follow_symlinks=True)
                is_file = not is_dir and entry.is_file(follow_symlinks=True)
            except OSError as error:
                yield rel, "other", f"unreadable path ({_why(error)})"
                continue
            if is_file:
                yield rel, "file", ""
            elif is_dir:
                try:
                    info = entry.stat(follow_symlinks=True)
                except OSError as error:
                    yield rel, "dir-problem", f"unreadable directory ({_why(error)})"
                    continue
                identity = (info.st_dev, info.st_ino)
                if identity in seen:
                    yield (
                        rel,
                        "dir-problem",
                        f"symlink to a directory already read as {seen[identity]!r} "
                        "(followed once: a loop or a second route to the same meshes)",
                    )
                    continue
                seen[identity] = rel
                yield rel, "dir", "a directory, not a mesh file"
                subdirs.append((Path(entry.path), rel + "/"))
            elif entry.is_symlink():
                target = os.readlink(entry.path)
                yield rel, "other", f"dangling symlink (its target {target!r} does not exist)"
            else:
                yield rel, "other", "not a regular file"
        stack.extend(reversed(subdirs))


def _why(error: OSError) -> str:
    return (error.strerror or type(error).__name__).lower()


def hash_sources(sources: list[SourceMesh]) -> tuple[list[SourceMesh], list[PathProblem]]:
    """Each source with its content hash, and the ones that could not be read as problems."""
    hashed_sources, problems = [], []
    for source in sources:
        try:
            hashed_sources.append(hashed(source))
        except OSError as error:
            problems.append(
                PathProblem(
                    source.rel_path,
                    f"unreadable file ({_why(error)})",
                    source.source_set,
                    source.name,
                    source.category,
                )
            )
    return hashed_sources, problems


def unique_sources(sources: list[SourceMesh]) -> tuple[list[SourceMesh], list[PathProblem]]:
    """Sources of distinct content (hashed): two files of equal bytes and up-vector are one
    object (docs/spec.md §3: identity is content, never the name), ingested under the first path;
    the
    others are problems whose reason is ``duplicate_of <first path>``."""
    first: dict[tuple, SourceMesh] = {}
    unique, duplicates = [], []
    for source in sources:
        identity = (source.sha256, source.up)
        if identity in first:
            duplicates.append(
                PathProblem(
                    source.rel_path,
                    f"duplicate_of {first[identity].rel_path} (same bytes and up-vector: "
                    "ingested once)",
                    source.source_set,
                    source.name,
                    source.category,
                    source.sha256,
                )
            )
            continue
        first[identity] = source
        unique.append(source)
    return unique, duplicates


def problem_row(problem: PathProblem, seed: int) -> dict:
    """The ``objects`` row (status 'rejected') of a path that could not be ingested.

    Its object_id hashes the path (there may be no content to hash), so the row is replaced
    by the real object once the file can be read (``superseded`` by source path).
    """
    object_id = hashlib.sha256(
        json.dumps(["path-problem", problem.source_set, problem.rel_path, problem.sha256]).encode()
    ).hexdigest()[:16]
    return rejected_row(
        object_id=object_id,
        source_path=problem.rel_path,
        source_sha256=problem.sha256,
        source_name=problem.name,
        source_set=problem.source_set,
        category=problem.category,
        reason=problem.reason,
        seed=seed,
    )


def rejected_row(
    *,
    object_id: str,
    source_path: str,
    source_sha256: str | None,
    source_name: str,
    source_set: str,
    category: str,
    reason: str | None,
    seed: int,
) -> dict:
    """An ``objects`` row of status 'rejected': the source's identity, no mesh (the geometry
    columns empty). ``ingest_source`` fills it in when the mesh passes."""
    return {
        "object_id": object_id,
        "source_path": source_path,
        "source_sha256": source_sha256,
        "source_name": source_name,
        "source_set": source_set,
        "category": category,
        "status": "rejected",
        "reason": reason,
        "scale": None,
        "extents_m": None,
        "n_vertices": 0,
        "n_faces": 0,
        "watertight": False,
        "area_m2": None,
        "volume_m3": None,
        "mesh_path": None,
        "seed": seed,
    }


def _read_metadata(path: Path) -> dict[str, dict[str, str]]:
    if not path.exists():
        return {}
    with path.open(newline="", encoding="utf-8-sig") as handle:
        rows = list(csv.DictReader(handle, escapechar="\\"))  # ShapeNetSem writes 0\,0\,1
    return {row["fullId"]: row for row in rows if row.get("fullId")}


def _parse_vector(text: str | None, default) -> tuple[float, float, float]:
    """ShapeNetSem writes vectors as ``0\\,0\\,1``; empty means the default."""
    if not text or not text.strip():
        return tuple(float(v) for v in default)
    values = [float(v) for v in text.replace("\\,", ",").split(",")]
    if len(values) != 3 or not np.all(np.isfinite(values)) or np.linalg.norm(values) == 0:
        return tuple(float(v) for v in default)
    return tuple(values)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def object_id_for(source_sha256: str, up, config: IngestConfig, seed: int) -> str:
    """The object's identity: source bytes + normalisation parameters (+ seed, which draws s,
    and the normalisation code's KERNEL_VERSION: a changed normalisation is another mesh)."""
    params = json.dumps(
        {
            "sha": source_sha256,
            "up": list(up),
            "ingest": asdict(config),
            "seed": seed,
            "kernel": KERNEL_VERSION,
        },
        sort_keys=True,
        default=list,
    )
    return hashlib.sha256(params.encode()).hexdigest()[:16]


def load_mesh(data: bytes, suffix: str):
    """Parse mesh bytes into one Trimesh (a GLB scene is concatenated). Raises MeshRejected."""
    import trimesh

    if not data:
        raise MeshRejected("empty file (0 bytes)")
    file_type = suffix.lower().lstrip(".")
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for unparsable input
        message = str(error).splitlines()[0][:160] if str(error) else type(error).__name__
        raise MeshRejected(f"not a readable {file_type.upper()} mesh: {message}") from error
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshRejected(
            f"not a mesh: the {file_type.upper()} file holds {type(loaded).__name__}"
        )
    if len(loaded.faces) == 0:
        raise MeshRejected(
            f"empty mesh: no faces read from the {file_type.upper()} file "
            f"({len(loaded.vertices)} vertices; not a mesh, or a point cloud)"
        )
    return loaded


def normalise(mesh, up, config: IngestConfig, rng: np.random.Generator) -> NormalisedMesh:
    """Validate and normalise a mesh into the object frame (docs/spec.md §1, §3). Raises
    MeshRejected."""
    import trimesh

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(vertices) == 0 or len(faces) == 0:
        raise MeshRejected(f"empty mesh: {len(vertices)} vertices, {len(faces)} faces")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
        raise MeshRejected(f"{bad} vertices are NaN or infinite")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshRejected("faces index vertices that do not exist")

    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    digits = max(0, round(-math.log10(config.merge_tolerance_m)))
    mesh.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=digits)
    mesh.update_faces(mesh.nondegenerate_faces(height=config.merge_tolerance_m))
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0 or mesh.area <= config.min_area_m2:
        raise MeshRejected(f"zero surface area (all {len(faces)} faces degenerate)")

    watertight = bool(mesh.is_watertight)
    if watertight:
        trimesh.repair.fix_winding(mesh)
        if mesh.volume < 0:
            mesh.invert()

    up = np.asarray(up, dtype=np.float64)
    rotation = trimesh.geometry.align_vectors(up / np.linalg.norm(up), [0.0, 0.0, 1.0])
    mesh.apply_transform(rotation)

    longest = float(np.max(mesh.extents))
    if not longest > 0:
        raise MeshRejected("zero-size bounding box")
    target = rng.uniform(config.scale_min_m, config.scale_max_m)
    scale = target / longest
    mesh.apply_scale(scale)

    origin = mesh.center_mass if watertight and mesh.volume > 0 else mesh.centroid
    mesh.apply_translation(-np.asarray(origin))
    return NormalisedMesh(mesh=mesh, scale=float(scale), watertight=watertight)


def ingest_source(source: SourceMesh, config: IngestConfig, seed: int) -> tuple[dict, bytes | None]:
    """Read, validate and normalise one source file.

    Returns the ``objects`` row (without ``mesh_path``) and the normalised mesh as PLY bytes,
    or the row of a rejected object and None. Never raises for bad mesh content. The file is
    read once: the bytes parsed are the bytes hashed. Raises SourceChanged when they are not
    the ones ``source.sha256`` names (the file changed since the run hashed it), OSError when
    it cannot be read.
    """
    data = Path(source.path).read_bytes()
    sha = sha256_bytes(data)
    if source.sha256 and sha != source.sha256:
        raise SourceChanged(
            f"{source.rel_path}: the file changed while the run read it (SHA-256 "
            f"{source.sha256[:12]}… when found, {sha[:12]}… now); not ingested: re-run once "
            "it is written"
        )
    object_id = object_id_for(sha, source.up, config, seed)
    row = rejected_row(
        object_id=object_id,
        source_path=source.rel_path,
        source_sha256=sha,
        source_name=source.name,
        source_set=source.source_set,
        category=source.category,
        reason=None,
        seed=seed,
    )
    try:
        mesh = load_mesh(data, Path(source.path).suffix)
        normalised = normalise(
            mesh, source.up, config, object_rng(seed, sha, RngStream.INGEST_SCALE)
        )
    except MeshRejected as rejection:
        row["reason"] = str(rejection)
        return row, None
    mesh = normalised.mesh
    row.update(ok_columns(mesh, normalised.scale, normalised.watertight))
    return row, mesh.export(file_type="ply")


def ok_columns(mesh, scale: float, watertight: bool) -> dict:
    """The columns that make a ``rejected_row`` an 'ok' one: status and the mesh's geometry
    (``mesh`` in the object frame; its volume only when ``watertight``)."""
    return {
        "status": "ok",
        "scale": scale,
        "extents_m": [float(v) for v in mesh.extents],
        "n_vertices": len(mesh.vertices),
        "n_faces": len(mesh.faces),
        "watertight": watertight,
        "area_m2": float(mesh.area),
        "volume_m3": float(mesh.volume) if watertight else None,
    }


def load_normalised(path: Path):
    """Load a normalised mesh written by ingestion (no processing: it is already clean)."""
    import trimesh

    return trimesh.load(str(path), file_type="ply", force="mesh", process=False)

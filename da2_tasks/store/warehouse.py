"""Warehouse I/O: atomic Parquet shards, content-addressed meshes, DuckDB views.

Layout under a warehouse root::

    tables/<table>/shard=<key>/data.parquet   one shard per (table, object|scene|run)
    meshes/<object_id>.ply                    normalised meshes (object frame), written once
    clouds/<scene_id>.npz                     each scene's object points (float32, world frame)
    sources/builtin/                          the embedded procedural set, as mesh files
    cache/                                    Prefect task results (the cache records)
    manifest.json                             every file the tasks wrote: sha256, size, rows
    .da2.lock                                 advisory lock of the run writing (pid, host)
    da2.duckdb                                the same views, for the DuckDB CLI

Parquet is the truth; DuckDB only reads it through one view per table (generated from
``schemas.SCHEMAS``) and the derived views of ``da2_tasks/store/sql/views_*.sql`` (committed
SQL). Every shard is written to a temporary file in its own folder and ``os.replace``d, so an
interrupted run never leaves a partial shard.

Nothing in the warehouse holds its own absolute path: cache keys and task results name files
relative to the root, ``da2.duckdb``'s views read ``tables/...`` relative to the warehouse
folder, so a warehouse can be moved, copied or mounted elsewhere and stay cached.

Damage (a shard truncated or deleted by hand, a disk error) is found by comparing the files
with ``manifest.json`` (``check_manifest``: cheap, sizes and Parquet footers; ``verify`` in
``da2_tasks/store/verify.py``: every byte). Opening the views never fails on a damaged shard:

- a shard not in the compacted version (new or rewritten since, or never compacted) whose
  footer cannot be read is left out of its view and named through ``on_damage``;
- a shard whose rows are in the compacted version and whose file was damaged afterwards keeps
  its compacted rows (as recorded, read intact when compacted). When the table folder is
  untouched since the compaction the views do not even look at the file (one ``stat`` per
  table), so nothing is named; when they do look (the table changed otherwise), it is named.
  Either way ``da2 verify`` and the start-of-run check of ``da2 dataset`` find the file, and
  the next run rewrites it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from da2_tasks.store.files import (
    DIR_MTIMES_MARKER,
    EMPTY_SHARD,
    FINGERPRINT_KEY,
    CompactionError,
    atomic_write,
    atomic_write_bytes,
    atomic_write_table,
    file_sha256,
    load_manifest,
    shard_file,
    shard_problem,
    write_shard,
)
from da2_tasks.store.refs import Artefact
from da2_tasks.store.versions import version_filter_views
from da2_tasks.store.views import create_views
from schemas import PARTITION_KEY, SCHEMAS

if TYPE_CHECKING:
    import duckdb

MANIFEST_FILE = "manifest.json"
LOCK_FILE = ".da2.lock"
DUCKDB_FILE = "da2.duckdb"
LOCK_POLL_S = 0.2  # how often a waiting run retries the warehouse lock [s]


@dataclass(frozen=True)
class Warehouse:
    root: Path

    @property
    def tables_dir(self) -> Path:
        return self.root / "tables"

    @property
    def meshes_dir(self) -> Path:
        return self.root / "meshes"

    @property
    def cache_dir(self) -> Path:
        return self.root / "cache"

    @property
    def duckdb_path(self) -> Path:
        return self.root / DUCKDB_FILE

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST_FILE

    def relative(self, path: Path | str) -> str:
        """A path inside the warehouse as the manifest and task results name it."""
        path = Path(path)
        if not path.is_absolute():
            return path.as_posix()
        return path.relative_to(self.root).as_posix()

    def artefact(self, path: Path | str) -> Artefact:
        """The manifest entry of a file just written (its hash, size and Parquet row count)."""
        full = self.root / self.relative(path)
        rows = pq.read_metadata(full).num_rows if full.suffix == ".parquet" else None
        return Artefact(self.relative(full), file_sha256(full), full.stat().st_size, rows)

    def read_manifest(self) -> dict[str, Artefact]:
        """Every file the runs recorded, by relative path ({} for a warehouse without one)."""
        try:
            data = json.loads(self.manifest_path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as error:
            raise WarehouseError(f"{self.manifest_path}: unreadable manifest ({error})") from error
        return {path: Artefact(path, **entry) for path, entry in data["artefacts"].items()}

    def update_manifest(
        self, added: Iterable[Artefact] = (), removed: Iterable[str] = ()
    ) -> dict[str, Artefact]:
        """Record written files and forget moved ones; the file is replaced atomically.

        Only the run holding the warehouse lock calls this (one writer at a time).
        """
        manifest = self.read_manifest()
        for path in removed:
            manifest.pop(path, None)
        for entry in added:
            manifest[entry.path] = entry
        blob = {
            "version": 1,
            "artefacts": {
                path: {"sha256": a.sha256, "size": a.size, "rows": a.rows}
                for path, a in sorted(manifest.items())
            },
        }
        atomic_write_bytes(json.dumps(blob, indent=1).encode(), self.manifest_path)
        return manifest

    def shard_path(self, table: str, key: str) -> Path:
        return shard_file(self.root, table, key)

    def mesh_path(self, object_id: str) -> Path:
        return self.meshes_dir / f"{object_id}.ply"

    def init(self) -> Warehouse:
        """Create the folders and a zero-row shard per table, so every view always exists.

        The zero-row shard gives a view its columns and types: one written by an older version
        of a table's schema (a column added since) is rewritten, or the view would miss it.
        """
        for table, schema in SCHEMAS.items():
            path = self.shard_path(table, EMPTY_SHARD)
            empty = schema.empty_table()
            if not path.exists() or not pq.read_schema(path).equals(
                empty.schema, check_metadata=False
            ):
                atomic_write_table(empty, path)
        marker = self.tables_dir / DIR_MTIMES_MARKER
        if not marker.exists():
            marker.touch()  # every shard of this warehouse is written through note_write
        self.meshes_dir.mkdir(parents=True, exist_ok=True)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        return self

    def write(
        self, table: str, key: str, rows: pa.Table | dict, fingerprint: str | None = None
    ) -> Path:
        """Validate ``rows`` against the table's schema and write its shard atomically.

        fingerprint : the cache key of the task writing it, kept in the file's metadata, so a
            later cache hit can tell whether the shard on disk is still the one it produced.
        """
        return write_shard(self.root, table, key, rows, fingerprint)

    def supersede(self, object_ids: set[str], label: str) -> list[Path]:
        """Move every shard and cloud of these objects to ``superseded/<label>/``.

        For objects replaced by a newer version of the same source (another seed, config or
        normalisation): the views stop seeing them, and nothing is deleted. Moving a shard
        folder out changes its table folder's mtime, which is all the views' check needs.
        """
        if not object_ids:
            return []
        destination = self.root / "superseded" / label
        moved = []
        for table, key in PARTITION_KEY.items():
            if key not in ("object_id", "scene_id"):
                continue
            for folder in sorted((self.tables_dir / table).glob("shard=*")):
                shard = folder.name.removeprefix("shard=")
                owner = shard if key == "object_id" else shard.rsplit("-", 1)[0]
                if owner in object_ids:
                    target = destination / "tables" / table / folder.name
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(folder, target)
                    moved.append(target)
        for cloud in sorted((self.root / "clouds").glob("*.npz")):
            if cloud.stem.rsplit("-", 1)[0] in object_ids:
                target = destination / "clouds" / cloud.name
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(cloud, target)
                moved.append(target)
        return moved

    def shard_fingerprint(self, table: str, key: str) -> str | None:
        """The fingerprint a shard was written with (None: no shard, or none recorded)."""
        try:
            metadata = pq.read_schema(self.shard_path(table, key)).metadata or {}
        except (OSError, pa.ArrowInvalid):
            return None
        value = metadata.get(FINGERPRINT_KEY)
        return value.decode() if value is not None else None

    def read(self, table: str, key: str) -> pa.Table:
        return pq.read_table(self.shard_path(table, key), schema=SCHEMAS[table])

    def readable_shards(self, table: str) -> tuple[list[Path], list[tuple[Path, str]]]:
        """(shards a view can read, [(damaged shard, why)]) of one table.

        Cheap: a shard is readable when its Parquet footer reads. Whether it is the file a run
        recorded (size, rows, hash against the manifest) is for ``check_manifest`` and ``da2
        verify``: a shard rewritten by a stage run outside the dataset flow (``da2 physics``,
        ``da2 reach``, ``da2 train``) is a valid shard the manifest has not seen yet, and the
        views must show it. Nothing is written.
        """
        good, bad = [], []
        for path in sorted((self.tables_dir / table).glob("shard=*/*.parquet")):
            problem = shard_problem(path, None)
            if problem is None:
                good.append(path)
            else:
                bad.append((path, problem))
        return good, bad

    def _manifest_or_empty(self) -> dict[str, Artefact]:
        try:
            return self.read_manifest()
        except WarehouseError:
            return {}

    def connect(
        self,
        read_only: bool = False,
        on_damage: Callable[[str], None] | None = None,
        version: str | None = None,
    ) -> duckdb.DuckDBPyConnection:
        """An in-memory DuckDB connection with every table as a view. Writes nothing.

        The views read the compacted layer when the warehouse has one, the shards otherwise
        (``views.create_views``; the same rows either way). A damaged shard never fails the
        connection: one not in the compacted version is left out of its view, one whose rows
        are is served from its compacted copy; each one the views see is named through
        ``on_damage`` (module docstring). A table with no shard is an empty view.

        read_only : sandbox the connection for user SQL (``da2 sql``): no file access outside
            the warehouse, no extension installs, settings locked. Statements that write are
            refused by ``run_read_only`` before they reach DuckDB.
        version : a run id: the views show the dataset as of that run
            (``versions.version_filter_views``); ValueError names the known ones.
        """
        import duckdb

        root = self.root.resolve()
        con = duckdb.connect()
        try:
            con.execute("SET VARIABLE da2_root = ?", [str(root)])
            con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
            create_views(con, root, self._compaction(on_damage), on_damage=on_damage)
            if version is not None:
                version_filter_views(con, root, version)  # damage: named just above
            if read_only:
                sandbox(con, root)
        except BaseException:  # an unknown version, say: the caller gets no connection to close
            con.close()
            raise
        return con

    def _compaction(self, on_damage: Callable[[str], None] | None) -> dict[str, Any] | None:
        """The current compacted version's manifest; None when there is none or it cannot be
        read (named through ``on_damage``: the views then read the shards)."""
        try:
            return load_manifest(self.root)
        except CompactionError as error:
            if on_damage is not None:
                on_damage(f"{error}; the views read the shards (run da2 compact)")
            return None

    def write_duckdb_file(self, on_damage: Callable[[str], None] | None = None) -> Path:
        """(Re)write ``da2.duckdb`` holding the same views, for users of the DuckDB CLI.

        The views are those of ``connect()`` as of now — over the current compacted version
        and the shards changed since — with every path relative to the warehouse folder
        (``da2_root()`` is '.'), so the file works wherever the warehouse is: open it from
        inside the folder (``cd warehouse && duckdb da2.duckdb``) or ``SET file_search_path =
        '<warehouse>'``. A snapshot: every command that writes shards rewrites it at its end.
        Written under a unique temporary name, so two writers never collide.
        """
        import duckdb

        root = self.root.resolve()

        def write(tmp: str) -> None:
            os.unlink(tmp)  # DuckDB creates the file itself
            try:
                with duckdb.connect(tmp) as con:
                    con.execute("SET file_search_path = ?", [str(root)])
                    con.execute("CREATE OR REPLACE MACRO da2_root() AS '.'")
                    create_views(con, root, self._compaction(on_damage), on_damage=on_damage)
            except BaseException:
                Path(tmp + ".wal").unlink(missing_ok=True)
                raise

        atomic_write(self.duckdb_path, write, ".duckdb.tmp")
        return self.duckdb_path


class WarehouseError(RuntimeError):
    """A warehouse that cannot be used as asked (locked, unreadable manifest, ...)."""


class WarehouseLocked(WarehouseError):
    """Another run holds the warehouse lock (and the caller would not wait longer)."""


def sandbox(con: duckdb.DuckDBPyConnection, root: Path) -> None:
    """Lock a connection down for user SQL: files only under ``root``, no extensions."""
    con.execute("SET allowed_directories = ?", [[str(Path(root).resolve()) + "/"]])
    con.execute("SET enable_external_access = false")
    con.execute("SET autoinstall_known_extensions = false")
    con.execute("SET autoload_known_extensions = false")
    con.execute("SET lock_configuration = true")


def check_manifest(wh: Warehouse) -> dict[str, str]:
    """The cheap check: {relative path: problem} for every recorded file that is missing,
    has another size than recorded, or (Parquet) whose footer or row count is wrong."""
    problems = {}
    for path, entry in wh._manifest_or_empty().items():
        problem = shard_problem(wh.root / path, entry)
        if problem is not None:
            problems[path] = problem
    return problems


def lock_holder(root: Path) -> str:
    """What the lock file says about its holder ('pid 123 on host x since ...')."""
    try:
        text = (Path(root) / LOCK_FILE).read_text().strip()
    except OSError:
        return "another process"
    return text or "another process"


@contextlib.contextmanager
def warehouse_lock(
    root: Path, wait_s: float | None = None, on_wait: Callable[[str], None] | None = None
) -> Iterator[None]:
    """Hold the warehouse's advisory lock (``flock`` on ``.da2.lock``) while writing.

    The lock file names the holder (pid, host, start time). A second run waits for it —
    ``on_wait`` gets one message naming the holder — for at most ``wait_s`` seconds (None:
    as long as it takes; 0: not at all), then raises WarehouseLocked. The kernel releases
    the lock when its holder exits, killed or not, so a crash never leaves it stale.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = None if wait_s is None else time.monotonic() + wait_s
        told = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                holder = lock_holder(root)
                if deadline is not None and time.monotonic() >= deadline:
                    raise WarehouseLocked(
                        f"warehouse {root} is in use by {holder}"
                        + (f" (waited {wait_s:g} s)" if wait_s else "")
                    ) from None
                if not told and on_wait is not None:
                    on_wait(f"warehouse {root} is in use by {holder}; waiting for it to finish")
                    told = True
                time.sleep(LOCK_POLL_S)
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {stamp}\n".encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def existing_objects(wh: Warehouse, sha256s: Iterable[str]) -> dict[str, str]:
    """{sha256: object_id} of the given content hashes the warehouse already holds.

    A hash matches an object when it is the object's source file (``objects.source_sha256``)
    or its normalised mesh (``meshes/<object_id>.ply``, hashed in the manifest) — the mesh
    ``da2 export`` writes beside each h5 file. An import calls this to refuse re-importing
    its own export (which would double the dataset).
    """
    wanted = set(sha256s)
    if not wanted:
        return {}
    found = {}
    for path, entry in wh._manifest_or_empty().items():
        if path.startswith("meshes/") and entry.sha256 in wanted:
            found[entry.sha256] = Path(path).stem
    with wh.connect() as con:
        for sha, object_id in con.execute(
            "SELECT source_sha256, object_id FROM objects WHERE source_sha256 IN "
            "(SELECT unnest(?::VARCHAR[]))",
            [sorted(wanted)],
        ).fetchall():
            found.setdefault(sha, object_id)
    return found


def fixed_width(table: pa.Table, column: str, width: int) -> np.ndarray:
    """A fixed_size_list column as an (n, width) float64 array (zero-copy where possible)."""
    values = table.column(column).combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=np.float64).reshape(-1, width)

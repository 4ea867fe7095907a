"""The files of a warehouse, below every other store module: where shards and compacted versions
lie, how a file is checked cheaply, and how every file is written atomically. No DuckDB here.

Shards: ``tables/<table>/shard=<key>/data.parquet``, one per (table, object|scene|run); a
zero-row ``shard=_empty`` per table gives an empty view its types. Compacted versions:
``compacted/CURRENT`` names the version the views read, ``compacted/<v>/manifest.json`` its
tables' parts (``compact.py`` builds them, ``views.py`` reads them).

Every file is written to a temporary file in its own folder (named for its writer's PID) and
``os.replace``d, so an interrupted write never leaves a partial file, and the temporary files of
a killed writer are told apart and removed by the next run.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from da2_tasks.store.refs import Artefact
from schemas import SCHEMAS

SQL_DIR = Path(__file__).resolve().parent / "sql"  # committed SQL, shipped as package data
EMPTY_SHARD = "_empty"
SHARD_FILE = "data.parquet"
FINGERPRINT_KEY = b"da2.fingerprint"  # Parquet metadata: the cache key of the task that wrote it
DIR_MTIMES_MARKER = ".dir-mtimes"  # under tables/: its presence says writers call note_write
HASH_CHUNK = 1 << 20  # bytes read at a time when hashing a file
_TABLE_NAME = re.compile(r"[a-z][a-z0-9_]*")


class SchemaError(ValueError):
    """Rows that do not match a table's schema."""


def check_identifier(table: str) -> None:
    """View DDL takes no bound parameters: table names must be plain identifiers."""
    if not _TABLE_NAME.fullmatch(table):
        raise SchemaError(f"table name {table!r} is not a plain identifier")


def to_table(table: str, rows: pa.Table | dict) -> pa.Table:
    """Rows as a pyarrow Table of exactly the table's schema (column order, types)."""
    schema = SCHEMAS[table]
    try:
        if isinstance(rows, pa.Table):
            return rows.select(schema.names).cast(schema)
        missing = set(schema.names) - set(rows)
        extra = set(rows) - set(schema.names)
        if missing or extra:
            raise SchemaError(
                f"{table}: missing columns {sorted(missing)}, unknown {sorted(extra)}"
            )
        return pa.Table.from_pydict({name: rows[name] for name in schema.names}, schema=schema)
    except (pa.ArrowInvalid, pa.ArrowTypeError, KeyError) as error:
        raise SchemaError(f"{table}: {error}") from error


# ------------------------------------------------------------------------- shards on disk


def shard_file(root: Path, table: str, key: str) -> Path:
    return Path(root) / "tables" / table / f"shard={key}" / SHARD_FILE


def scan_shards(root: Path, table: str) -> dict[str, tuple[int, int]]:
    """Every shard of a table: key -> (size [bytes], mtime [ns]) of its data file."""
    folder = Path(root) / "tables" / table
    found: dict[str, tuple[int, int]] = {}
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return found
    for entry in entries:
        if not entry.name.startswith("shard="):
            continue
        try:
            st = os.stat(os.path.join(entry.path, SHARD_FILE))
        except FileNotFoundError:
            continue  # a folder whose shard was moved away (supersede) or not yet written
        found[entry.name[len("shard=") :]] = (st.st_size, st.st_mtime_ns)
    return found


def table_dir_mtime(root: Path, table: str) -> int | None:
    """A table folder's mtime [ns] (None: no folder); ``note_write`` bumps it."""
    try:
        return os.stat(Path(root) / "tables" / table).st_mtime_ns
    except FileNotFoundError:
        return None


def note_write(root: Path, table: str) -> None:
    """Mark a table as written: bump its folder's mtime (``Warehouse.write`` calls it after
    each shard). With it, opening a connection costs one ``stat`` per table, not one per shard:
    a table whose folder is as old as at the compaction has no newer shard. Creating or
    removing a shard folder bumps it anyway; rewriting a shard in place needs this call."""
    tables = Path(root) / "tables"
    marker = tables / DIR_MTIMES_MARKER
    if not marker.exists():
        tables.mkdir(parents=True, exist_ok=True)
        marker.touch()
    os.utime(tables / table)


def write_shard(
    root: Path, table: str, key: str, rows: pa.Table | dict, fingerprint: str | None = None
) -> Path:
    """Validate ``rows`` against the table's schema and write its shard atomically
    (``Warehouse.write``; ``fingerprint`` kept in the file's metadata), then ``note_write``."""
    data = to_table(table, rows)
    if fingerprint is not None:
        data = data.replace_schema_metadata(
            {**(data.schema.metadata or {}), FINGERPRINT_KEY: fingerprint.encode()}
        )
    path = shard_file(root, table, key)
    atomic_write_table(data, path)
    note_write(root, table)
    return path


def shard_problem(path: Path, recorded: Artefact | None) -> str | None:
    """Why a file cannot be trusted without reading it all (None: it looks intact): missing,
    unreadable, another size than ``recorded`` or (Parquet) a footer or row count that is wrong.
    """
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return "missing"
    except OSError as error:
        return f"unreadable ({error.strerror or error})"
    if recorded is not None and size != recorded.size:
        return f"{size} bytes, the manifest recorded {recorded.size}"
    if path.suffix == ".parquet":
        try:
            rows = pq.read_metadata(path).num_rows
        except (OSError, ValueError, pa.ArrowException) as error:  # ValueError: a damaged
            # footer can fail to decode a column name (UnicodeDecodeError)
            return f"not a readable Parquet file ({str(error).splitlines()[0][:80]})"
        if recorded is not None and recorded.rows is not None and rows != recorded.rows:
            return f"{rows} rows, the manifest recorded {recorded.rows}"
    return None


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(HASH_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


# ------------------------------------------------------------------------- compacted versions

COMPACTED = "compacted"
CURRENT = "CURRENT"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 2
SHARD_COLUMN = "_shard"  # the shard key of each compacted row (hidden by the views)
SHARDS_FILE = "shards.json"  # per table and version: every shard's (size, mtime), part keys


class CompactionError(RuntimeError):
    """A compacted version that cannot be read (named, with the reason)."""


def compacted_dir(root: Path) -> Path:
    return Path(root) / COMPACTED


def current_version(root: Path) -> str | None:
    """The version ``CURRENT`` names (None: never compacted)."""
    try:
        data = json.loads((compacted_dir(root) / CURRENT).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as error:
        raise CompactionError(f"{compacted_dir(root) / CURRENT}: unreadable ({error})") from error
    return str(data["version"])


def load_manifest(root: Path, version: str | None = None) -> dict[str, Any] | None:
    """The manifest of a version (default: the current one); None when never compacted."""
    version = version if version is not None else current_version(root)
    if version is None:
        return None
    path = compacted_dir(root) / version / MANIFEST
    try:
        manifest: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CompactionError(f"{path}: unreadable ({error})") from error
    if manifest.get("format") != MANIFEST_FORMAT:
        raise CompactionError(
            f"{path}: format {manifest.get('format')!r}, expected {MANIFEST_FORMAT} "
            "(run da2 compact)"
        )
    return manifest


def load_table_shards(root: Path, manifest: dict[str, Any], table: str) -> dict[str, Any]:
    """A table's shard record in a version: {"shards": {key: [size, mtime]}, "parts": [...]}
    with each part's keys (kept apart from the manifest, which stays small)."""
    entry = manifest["tables"].get(table)
    if entry is None:
        return {"shards": {}, "parts": []}
    path = compacted_dir(root) / manifest["version"] / table / SHARDS_FILE
    try:
        record: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CompactionError(f"{path}: unreadable ({error})") from error
    return record


# ------------------------------------------------------------------------- atomic writes


def _temp_prefix() -> str:
    """Temp files carry their writer's PID, so a later run can tell abandoned ones."""
    return f".{os.getpid()}-"


def pid_alive(pid: int) -> bool:
    """Whether a process of that id runs (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # alive, another user's
    return True


def remove_abandoned_temp_files(root: Path, recursive: bool = True) -> list[Path]:
    """Delete temp files whose writer is gone (killed mid-write); those of live writers stay.

    They are invisible to the views (not ``*.parquet``) but would pile up after kills. A temp
    *folder* (an import's staging warehouse, an export being written: ``.<pid>-….tmp``) goes
    whole. ``recursive``: under ``root`` (else only its own entries: an export's parent).
    """
    removed = []
    found = Path(root).rglob(".*.tmp") if recursive else Path(root).glob(".*.tmp")
    for path in sorted(found, key=lambda p: len(p.parts)):  # a folder before what it holds
        pid_text = path.name[1:].split("-", 1)[0]
        if not pid_text.isdigit() or not path.parent.exists() or pid_alive(int(pid_text)):
            continue  # not ours, inside a folder just removed, or its writer is still writing
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _umask_mode() -> int:
    """Permissions an ordinary new file gets (mkstemp makes 0600 files)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, write: Callable[[str], object], suffix: str = ".tmp") -> None:
    """Write ``path`` atomically: ``write(tmp)`` fills a temp file in the same folder (named
    for the writer's PID, ending ``suffix``), which then gets an ordinary file's permissions and
    replaces ``path`` (``os.replace``); on any failure the temp file goes and ``path`` is as it
    was."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temp_prefix(), suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_table(
    data: pa.Table, path: Path, compression: str = "zstd", row_group_size: int | None = None
) -> None:
    """A Parquet file, written atomically (``compression`` and ``row_group_size`` as
    ``pq.write_table``'s)."""

    def write(tmp: str) -> None:
        pq.write_table(data, tmp, compression=compression, row_group_size=row_group_size)

    atomic_write(path, write, ".parquet.tmp")


def atomic_write_bytes(data: bytes, path: Path) -> None:
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def write_public(data: bytes, path: Path) -> Path:
    """``atomic_write_bytes``, then world-readable (reports are for people to open and share)."""
    atomic_write_bytes(data, path)
    os.chmod(path, 0o644)
    return path

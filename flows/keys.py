"""Cache keys of the pipeline's tasks (docs/spec.md §9), and the check that decides a repair.

A key is the hash of: the stage's name, the KERNEL_VERSION of every kernel the stage's output
goes through (``da2_tasks.versions``), the input content hashes, the hash of the config sections
the stage depends on (``RunConfig.stage_hash``) and the gripper file's hash. Never the
warehouse's path: the cache records live inside the warehouse (``<warehouse>/cache``) and name
files relative to it, so a moved or copied warehouse stays cached.

Tasks write their key into each Parquet shard's metadata (the shard's *fingerprint*). Before
submitting a task, the flow asks ``outputs_intact``: are the files this key would produce on
disk, written by this key, and undamaged (``manifest.json``'s sizes, readable footers)? When not
— a shard truncated or deleted by hand, a mesh or cloud deleted, a shard rewritten by a run with
another config, a task killed between two writes — the task is submitted with
``refresh_cache=True``: it runs again and overwrites its cache record, however many times the
damage happens, and only that object's task runs.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Collection
from pathlib import Path

from da2_tasks.grasps.gripper import GRIPPER_DIR
from da2_tasks.store.warehouse import Warehouse

KEY_FORMAT = "keys-2"  # bump when what a key hashes, or what a task returns, changes


def hash_key(*parts: str) -> str:
    """sha256 of the parts joined by "|" (with the key format, so old records never match)."""
    return hashlib.sha256("|".join((KEY_FORMAT, *parts)).encode()).hexdigest()


@functools.cache
def gripper_hash(name: str) -> str:
    """Content hash of a gripper's data file: editing its boxes changes every grasp."""
    return hashlib.sha256((GRIPPER_DIR / f"{name}.json").read_bytes()).hexdigest()[:16]


def outputs_intact(
    wh: Warehouse,
    fingerprint: str,
    shards: list[tuple[str, str]],
    files: list[str],
    damaged: set[str] | frozenset[str] = frozenset(),
) -> bool:
    """Whether a task's outputs on disk are the ones its key ``fingerprint`` wrote, undamaged.

    shards : [(table, shard key)] — every Parquet shard the task writes
    files : other files it writes (relative paths: meshes/<id>.ply, clouds/<id>.npz)
    damaged : relative paths the run's cheap check (``check_manifest``) found damaged
    A task that never ran here has no outputs: not intact, and running it is what happens
    anyway.
    """
    for table, key in shards:
        path = wh.shard_path(table, key)
        if wh.relative(path) in damaged or wh.shard_fingerprint(table, key) != fingerprint:
            return False
    return all(path not in damaged and (wh.root / path).is_file() for path in files)


def outputs_lost(
    wh: Warehouse,
    shards: list[tuple[str, str]],
    files: list[str],
    damaged: Collection[str],
    recorded: Collection[str],
) -> bool:
    """Whether a task's outputs that are not intact were damaged or lost — a repair — rather
    than rewritten by another configuration: one of them is ``damaged`` (the cheap check), or
    ``recorded`` in the manifest and gone from disk."""
    paths = [wh.relative(wh.shard_path(t, k)) for t, k in shards] + files
    return any(p in damaged or (p in recorded and not (wh.root / p).exists()) for p in paths)


def guarded_key(base: str, warehouse: str, shards: list[tuple[str, str]]) -> str:
    """The cache key ``base`` of a stage task run outside the dataset flow (physics, reach,
    selection), unless its shards on disk are not the ones that key wrote.

    The dataset flow's own tasks use ``outputs_intact`` and ``refresh_cache`` instead. Here a
    shard another configuration rewrote, or one deleted while the cache record remains, turns the
    key into a "rewrite" key so the task runs again; a damaged shard (unreadable footer) has no
    fingerprint and counts as absent.

    shards : [(table, shard key)] — every shard the task writes
    """
    wh = Warehouse(Path(warehouse))
    found = [wh.shard_fingerprint(table, key) for table, key in shards]
    if all(f == base for f in found):
        return base
    if all(f is None for f in found) and not (wh.cache_dir / base).exists():
        return base  # never run here
    return hash_key(base, "rewrite", *(f or "absent" for f in found))

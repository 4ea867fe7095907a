"""Cache keys of the pipeline's tasks (SPEC §9).

A key is the hash of: the stage's name, the KERNEL_VERSION of every kernel the stage's output
goes through (``da2_tasks.versions``), the input content hashes, the hash of the config sections
the stage depends on (``RunConfig.stage_hash``), the gripper file's hash, and the warehouse.
``guarded_key`` then checks that the shards on disk are the ones this key wrote.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from da2_tasks.grasps.gripper import GRIPPER_DIR
from da2_tasks.store.warehouse import Warehouse


def hash_key(*parts: str) -> str:
    """sha256 of the parts joined by "|"."""
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def warehouse_part(parameters) -> str:
    return str(Path(parameters["warehouse"]).resolve())


@functools.cache
def gripper_hash(name: str) -> str:
    """Content hash of a gripper's data file: editing its boxes changes every grasp."""
    return hashlib.sha256((GRIPPER_DIR / f"{name}.json").read_bytes()).hexdigest()[:16]


def guarded_key(base: str, warehouse: str, shards: list[tuple[str, str]]) -> str:
    """The cache key ``base`` (SPEC §9), unless the task's shards on disk are not the ones it wrote.

    Shards are keyed by object or scene, cache records by configuration: a run with another
    config rewrites the shards, and a later cache hit for the first config would then leave the
    other config's rows in place. Tasks write ``base`` into each shard's metadata; when a shard
    there carries another fingerprint, or is missing while the record remains (a deleted
    shard, a task killed between two writes), the key changes, so the task runs again.

    shards : [(table, shard key)] — every shard the task writes
    """
    wh = Warehouse(Path(warehouse))
    found = [wh.shard_fingerprint(table, key) for table, key in shards]
    if all(f == base for f in found):
        return base
    if all(f is None for f in found) and not (wh.cache_dir / base).exists():
        return base  # never run here
    return hash_key(base, "rewrite", *(f or "absent" for f in found))

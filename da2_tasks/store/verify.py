"""``da2 verify``: is every file the runs wrote intact, and every object complete?

Checks, against ``manifest.json`` (written atomically by each run from its tasks' results):

1. every recorded file exists, has its recorded size, SHA-256 and (Parquet) row count, and
   reads (``check_manifest``; its cheap part — size, footer, rows, and the hash of the files
   changed since the manifest was written — runs at the start of every ``da2 dataset``);
2. every Parquet shard on disk that the manifest does not know still has a readable footer;
3. every 'ok' object is complete across its tables: its mesh, its ``grasps``,
   ``grasp_stats``, ``pairs`` and ``pair_stats`` shards; every rendered scene its cloud and its
   ``scene_pairs`` shard;
4. the current compacted version (``store/compact.py``, what the views read) is readable: its
   record, and every part file present with the rows it recorded. A damaged one is rebuilt from
   the shards by the next run's (or ``da2 compact``'s) compaction (``flows/finish.py``).

Checks 1–3 read the shards themselves: a shard damaged after its rows were compacted is found
here even though the views keep serving its compacted rows.

Damage is reported per object, with the commands that repair it: for what the dataset flow
writes (meshes, clouds, the per-object and per-scene tables, the compacted layer) ``da2 dataset
--warehouse W --repair`` — the last run again (its preset, meshes and configuration,
``last_run``), hashing every file first as this check does, re-executing exactly the tasks
whose outputs are damaged (without ``--repair`` a run hashes only the files changed since the
manifest was written: a bit flipped in place by the disk keeps the file's time); for the tables
of the stage commands, that command with ``--repair`` and the flags it was run with
(``STAGE_REPAIRS``): it hashes every file first the same way, so its damaged outputs are not
taken for cache hits and their tasks run again (``flows.stage.Run.check_files``).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq

from da2_tasks.store.files import (
    COMPACTED,
    EMPTY_SHARD,
    SHARDS_FILE,
    CompactionError,
    load_manifest,
    load_table_shards,
    shard_problem,
)
from da2_tasks.store.warehouse import Warehouse, check_manifest
from schemas import PARTITION_KEY, SCHEMAS

OBJECT_TABLES = ("grasps", "grasp_stats", "pairs", "pair_stats")  # every 'ok' object has these


COMPACTED_OWNER = "compacted"  # Damage.owner of a compacted version's files
STAGE_REPAIRS = {  # tables no dataset run writes → the command that writes them again
    "pair_lifts": "da2 lift",
    "models": "da2 train",
    "train_epochs": "da2 train",
    "predictions": "da2 evaluate",
    "cloud_predictions": "da2 evaluate",
    "selection_checks": "da2 closed-loop",
    "cloud_pairs": "da2 cloud-pairs",
    "imported_qualities": "da2 import",
}
STAGE_COMMANDS = (  # they take --repair
    "da2 physics",
    "da2 lift",
    "da2 reach",
    "da2 train",
    "da2 evaluate",
    "da2 closed-loop",
    "da2 cloud-pairs",
)  # take --repair
KEPT_TABLES = ("runs",)  # one shard per past run: a record no command writes again


@dataclass(frozen=True)
class Damage:
    """One damaged or missing file, and the object (or scene) it belongs to."""

    path: str  # relative to the warehouse
    problem: str
    owner: str  # object_id (scene shards and clouds: the scene's object), or the run id


@dataclass
class VerifyReport:
    n_checked: int = 0
    damage: list[Damage] = field(default_factory=list)
    names: dict[str, str] = field(default_factory=dict)  # object_id → source name
    repairs: list[str] = field(default_factory=list)  # the commands that repair the damage

    @property
    def ok(self) -> bool:
        return not self.damage

    def lines(self) -> list[str]:
        """One line per damaged object (its files and problems), then the repair command."""
        by_owner: dict[str, list[Damage]] = defaultdict(list)
        for item in self.damage:
            by_owner[item.owner].append(item)
        lines = []
        for owner, items in sorted(by_owner.items()):
            name = self.names.get(owner)
            label = f"object {owner}" + (f" ({name})" if name else "")
            if owner == COMPACTED_OWNER:
                label = "compacted layer (rebuilt from the shards by the repair)"
            what = "; ".join(f"{d.path}: {d.problem}" for d in items)
            lines.append(f"{label}: {what}")
        if lines:
            lines += [f"repair: {command}" for command in self.repairs]
        return lines


def _owner(path: str) -> str:
    """The object a warehouse file belongs to (scene ids are '<object_id>-<index>')."""
    parts = Path(path).parts
    if parts[0] == "tables" and len(parts) >= 3:
        table, key = parts[1], parts[2].removeprefix("shard=")
        if PARTITION_KEY.get(table) == "scene_id":
            return key.rsplit("-", 1)[0]
        return key
    return Path(path).stem.rsplit("-", 1)[0] if parts[0] == "clouds" else Path(path).stem


def verify(wh: Warehouse, full: bool = True) -> VerifyReport:
    """Check the warehouse (module docstring); ``full`` hashes every file (else: cheap)."""
    report = VerifyReport()
    manifest = wh.read_manifest()
    damaged: set[str] = set()

    def add(path: str, problem: str) -> None:
        damaged.add(path)
        report.damage.append(Damage(path, problem, _owner(path)))

    problems = check_manifest(wh, full=full)
    for path in sorted(manifest):
        report.n_checked += 1
        problem = problems.get(path)
        if problem is None and full and path.endswith(".parquet"):
            try:  # as recorded, yet perhaps written unreadable (a page, not the footer)
                pq.read_table(wh.root / path)
            except Exception as error:  # pyarrow raises many types for corrupt pages
                problem = f"not a readable Parquet file ({str(error).splitlines()[0][:80]})"
        if problem is not None:
            add(path, problem)
    for table in SCHEMAS:
        good, bad = wh.readable_shards(table)
        report.n_checked += len(good) + len(bad)
        for shard, problem in bad:
            if wh.relative(shard) not in damaged:
                add(wh.relative(shard), problem)
    _check_complete(wh, report, damaged)
    for path, problem in sorted(compacted_problems(wh.root).items()):
        report.n_checked += 1
        report.damage.append(Damage(path, problem, COMPACTED_OWNER))
    report.repairs = _repair_commands(wh, report.damage)
    return report


def compacted_problems(root: Path) -> dict[str, str]:
    """{relative path: problem} of the current compacted version's files that cannot be read
    as recorded (its record, a missing part, a part whose footer or row count is wrong).
    Cheap: a few footers. {} for a warehouse never compacted."""
    root = Path(root)
    try:
        manifest = load_manifest(root)
    except CompactionError as error:
        return {COMPACTED: str(error)}
    if manifest is None:
        return {}
    version = manifest["version"]
    base = f"{COMPACTED}/{version}"
    problems: dict[str, str] = {}
    parts = [p for entry in manifest["tables"].values() for p in entry["parts"]]
    parts += [p for entry in manifest.get("materialised", {}).values() for p in entry["parts"]]
    for table in manifest["tables"]:
        try:
            load_table_shards(root, manifest, table)
        except CompactionError as error:
            problems[f"{base}/{table}/{SHARDS_FILE}"] = str(error).rsplit(": ", 1)[-1]
    for part in parts:
        path = f"{base}/{part['file']}"
        problem = shard_problem(root / path, None)
        if problem is None and pq.read_metadata(root / path).num_rows != part["rows"]:
            problem = f"{pq.read_metadata(root / path).num_rows} rows, recorded {part['rows']}"
        if problem is not None:
            problems[path] = problem
    return problems


def _check_complete(wh: Warehouse, report: VerifyReport, damaged: set[str]) -> None:
    """Every 'ok' object has its mesh and its per-object shards; every scene its cloud."""
    with wh.connect() as con:
        objects = con.sql(
            "select object_id, source_name, status, mesh_path from objects"
        ).fetchall()
        scenes = con.sql("select scene_id, object_id, status, points_path from scenes").fetchall()
    for object_id, name, status, mesh_path in objects:
        report.names[object_id] = name
        if status != "ok":
            continue
        expected = [mesh_path or wh.relative(wh.mesh_path(object_id))]
        expected += [wh.relative(wh.shard_path(t, object_id)) for t in OBJECT_TABLES]
        for path in expected:
            if path not in damaged and not (wh.root / path).is_file():
                damaged.add(path)
                report.damage.append(Damage(path, "missing", object_id))
    for scene_id, object_id, status, points_path in scenes:
        expected = [wh.relative(wh.shard_path("scene_pairs", scene_id))]
        if status == "ok" and points_path:
            expected.append(points_path)
        for path in expected:
            if path not in damaged and not (wh.root / path).is_file():
                damaged.add(path)
                report.damage.append(Damage(path, "missing", object_id))


def _table(path: str) -> str | None:
    parts = Path(path).parts
    return parts[1] if parts[0] == "tables" and len(parts) > 2 else None


def _repair_commands(wh: Warehouse, damage: list[Damage]) -> list[str]:
    """The commands that repair ``damage`` (module docstring), each once."""
    tables = {_table(d.path) for d in damage}
    commands = []
    by_run = [d for d in damage if d.owner != COMPACTED_OWNER and _table(d.path) is None]
    by_run += [d for d in damage if _table(d.path) not in (*STAGE_REPAIRS, *KEPT_TABLES, None)]
    if by_run and last_run(wh) is None:  # objects that came from an import only
        commands.append("no dataset run is recorded here: import their export again (da2 import)")
    elif by_run:  # the last run again (its own preset, meshes and config), every file hashed
        commands.append(f"da2 dataset --warehouse {wh.root} --repair")
    elif any(d.owner == COMPACTED_OWNER for d in damage):
        commands.append(f"da2 compact --warehouse {wh.root}")
    for command in sorted({STAGE_REPAIRS[t] for t in tables if t in STAGE_REPAIRS}):
        if command in STAGE_COMMANDS:  # its own files hashed first, the damaged ones rewritten
            command += f" --warehouse {wh.root} --repair"
            commands.append(f"{command} (with the flags it was run with: it writes them again)")
        else:
            commands.append(f"{command} --warehouse {wh.root} (as it was run: it writes it again)")
    if tables & set(KEPT_TABLES):
        commands.append(
            "a damaged runs shard is a past run's record, which no command writes again: "
            "restore it from a copy of the warehouse, or delete it"
        )
    return commands


def last_run(wh: Warehouse) -> dict | None:
    """The newest ``runs`` row's ``preset``, ``meshes`` and ``config_json`` (what ``da2
    dataset --repair`` runs again), read from the shards; None when no run is recorded (a
    damaged runs shard is skipped: it is reported by ``verify``)."""
    rows = []
    for path in (wh.tables_dir / "runs").glob("shard=*/*.parquet"):
        if path.parent.name == f"shard={EMPTY_SHARD}":
            continue
        try:
            rows += pq.read_table(
                path, columns=["finished_at", "preset", "meshes", "config_json"]
            ).to_pylist()
        except Exception:  # a damaged runs shard: reported by verify, not the repair's concern
            continue
    return max(rows, key=lambda r: r["finished_at"]) if rows else None

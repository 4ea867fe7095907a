"""What several test modules share: meshes, rows, small configurations, readers of a warehouse
and the `da2` command as a subprocess. Test modules import from here, never from each other
(fixtures live in ``conftest.py``)."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import duckdb
import pytest

from da2_tasks.config import RunConfig, SplitConfig, TrainConfig, load_config
from da2_tasks.store.files import SQL_DIR
from da2_tasks.store.warehouse import Warehouse
from schemas import SCHEMAS

# ------------------------------------------------------------------ meshes


def write_mesh(path: Path, mesh) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(str(path))
    return path


# Files that look like meshes but are not usable: name → (bytes, a word of the rejection reason).
BAD_MESHES = {
    "empty.obj": (b"", "empty file"),
    "garbage.stl": (bytes(range(256)) * 12, "empty mesh"),
    "text.ply": (b"hello world\n", "not a readable PLY"),
    "broken.off": (b"OFF\n3 1\nbroken\n", "not a readable OFF"),
    "nan.obj": (b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN"),
    "flat.obj": (b"v 0 0 0\nv 1 1 1\nv 2 2 2\nf 1 2 3\n", "zero surface area"),
    "nofaces.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "empty mesh"),
}


def good_meshes(folder: Path) -> None:
    """Two usable meshes: a procedural four-legged stool and a plank."""
    import trimesh

    from da2_tasks.objects.procedural import builtin_objects

    stool = next(o for o in builtin_objects(1) if o.category == "stool4")
    write_mesh(folder / "stool.ply", stool.mesh)
    write_mesh(folder / "plank.stl", trimesh.creation.box([0.9, 0.25, 0.03]))


# ------------------------------------------------------------------ rows and configurations


def object_row(object_id: str, category: str = "stool4", **columns) -> dict:
    """One ``objects`` row (columns of one-element lists) for ``Warehouse.write``; ``columns``
    override single values (``scale=0.8``)."""
    row = {
        "object_id": [object_id],
        "source_path": ["a.ply"],
        "source_sha256": ["0" * 64],
        "source_name": ["a"],
        "source_set": ["test"],
        "category": [category],
        "status": ["ok"],
        "reason": [None],
        "scale": [1.0],
        "extents_m": [[0.1, 0.2, 0.8]],
        "n_vertices": [8],
        "n_faces": [12],
        "watertight": [True],
        "area_m2": [1.0],
        "volume_m3": [0.01],
        "mesh_path": ["meshes/x.ply"],
        "seed": [0],
    }
    row.update({name: [value] for name, value in columns.items()})
    return row


def small_flow_config(limit: int = 100) -> RunConfig:
    """The tiny preset cut down for flow tests: 60 grasps, 60 pairs, 1 scene per object."""
    return load_config(
        "tiny",
        limit=limit,
        sampling={"target_grasps": 60},
        pairs={"max_pairs": 60, "per_tercile": 20},
        scenes={"scenes_per_object": 1},
    )


TABLES_BY_OBJECT = ("objects", "grasps", "grasp_stats", "pairs", "pair_stats")

# ------------------------------------------------------------------ reading a warehouse


def table_rows(wh: Warehouse, table: str, order: str) -> list[dict]:
    con = wh.connect()
    rows = con.sql(f"select * from {table} order by {order}").to_arrow_table().to_pylist()
    con.close()
    return rows


def assert_same_tables(a: Path, b: Path, tables=TABLES_BY_OBJECT) -> None:
    """The two warehouses hold the same rows in each of ``tables``."""
    for table in tables:
        assert table_rows(Warehouse(a), table, "all") == table_rows(Warehouse(b), table, "all"), (
            table
        )


def scalar(con, sql: str):
    """The single value a query returns (a count, a max)."""
    return con.sql(sql).fetchall()[0][0]


# the reference: a glob over every shard of a table, union_by_name (the views before compaction)
PER_SHARD_VIEW_SQL = (
    "CREATE OR REPLACE VIEW {table} AS SELECT * EXCLUDE (shard) FROM read_parquet("
    "da2_root() || '/tables/{table}/*/*.parquet', hive_partitioning = true, union_by_name = true)"
)


def per_shard_connection(root: Path):
    """A DuckDB connection whose views read every shard (and the committed derived views over
    them): the reference a compacted warehouse's views must equal."""
    con = duckdb.connect()
    con.execute("SET VARIABLE da2_root = ?", [str(root)])
    con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
    for table in SCHEMAS:
        con.execute(PER_SHARD_VIEW_SQL.format(table=table))
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):
        con.execute(sql_file.read_text())
    return con


def normal(value):
    """Floats to 12 significant digits: a sum or mean over other files (or other threads)
    adds in another order, so its last bits differ; quantiles, counts and keys are exact."""
    if isinstance(value, float):
        return float(f"{value:.12g}")
    if isinstance(value, list | tuple):
        return type(value)(normal(v) for v in value)
    return value


def sorted_rows(con, table: str) -> list[str]:
    """A table's rows as sorted ``repr``s of ``normal`` values: equal for equal row sets."""
    return sorted(repr(normal(r)) for r in con.sql(f"select * from {table}").fetchall())


def task_run_states(run_id: str, expected: int) -> list[str]:
    """The states Prefect recorded for a flow run's task runs (events land asynchronously)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    deadline = time.monotonic() + 30
    with get_client(sync_client=True) as client:
        while True:
            runs = client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[uuid.UUID(run_id)]))
            )
            states = [r.state.name for r in runs if r.state is not None]
            terminal = [s for s in states if s not in ("Pending", "Running", "Scheduled")]
            if len(terminal) >= expected or time.monotonic() > deadline:
                return terminal
            time.sleep(0.5)


def task_run_tables(run_id: str) -> dict[str, list[dict]]:
    """The table artifacts of a flow run's task runs, by task run name: what the UI shows on
    each task run's page (``--tasks object``: every stage of the object with its state)."""
    import json

    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        ArtifactFilter,
        ArtifactFilterFlowRunId,
        ArtifactFilterType,
        FlowRunFilter,
        FlowRunFilterId,
    )

    flow_run = uuid.UUID(run_id)
    with get_client(sync_client=True) as client:
        names = {
            r.id: r.name
            for r in client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[flow_run]))
            )
        }
        artifacts = client.read_artifacts(
            artifact_filter=ArtifactFilter(
                flow_run_id=ArtifactFilterFlowRunId(any_=[flow_run]),
                type=ArtifactFilterType(any_=["table"]),
            )
        )
    return {
        names[a.task_run_id]: json.loads(a.data) if isinstance(a.data, str) else a.data
        for a in artifacts
        if a.task_run_id in names
    }


# ------------------------------------------------------------------ the `da2` command


def run_da2(
    args: list[str], env: dict, timeout: float = 60, cwd: Path | None = None
) -> subprocess.CompletedProcess:
    """``python -m flows.cli ARGS`` in a subprocess (its own Prefect home via ``env``)."""
    return subprocess.run(
        [sys.executable, "-m", "flows.cli", *args],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def da2(
    args: list[str], env: dict, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """``run_da2`` with the fault tests' defaults (a working folder, two minutes)."""
    return run_da2(args, env, timeout, cwd)


def one_line(result: subprocess.CompletedProcess) -> str:
    """The single stderr line of a refused command (no traceback, nothing else)."""
    assert "Traceback" not in result.stderr, result.stderr
    assert result.stderr.count("\n") == 1, result.stderr
    return result.stderr


# ------------------------------------------------------------------ faults: signals, a small disk

INTERRUPTED = "interrupted; nothing half-written; re-run to resume"  # flows.cli.faults' line


def descendants(pid: int) -> list[int]:
    """Every live descendant process of ``pid`` (Linux /proc)."""
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                parent = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            tree.setdefault(parent, []).append(int(entry))
    found, stack = [], [pid]
    while stack:
        children = tree.get(stack.pop(), [])
        found += children
        stack += children
    return [p for p in found if _state(p) not in ("Z", "gone")]


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def start(args: list[str], env: dict) -> subprocess.Popen:
    """`da2 ARGS` started, its stdout and stderr one text stream."""
    return subprocess.Popen(
        [sys.executable, "-m", "flows.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def interrupt(args: list[str], env: dict, ready, signum: int = signal.SIGINT, timeout=300):
    """Start `da2 ARGS`, send ``signum`` once ``ready(output so far)`` holds; return (exit
    status, seconds from the signal to the exit, output after the signal, the processes it had
    started that are still alive 5 s after its exit)."""
    process = start(args, env)
    lines: list[tuple[float, str]] = []

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append((time.monotonic(), line))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout
    while not ready("".join(line for _, line in lines)):
        output = "".join(line for _, line in lines)
        assert process.poll() is None, output
        assert time.monotonic() < deadline, output
        time.sleep(0.05)
    children = descendants(process.pid)
    sent = time.monotonic()
    process.send_signal(signum)
    code = process.wait(60)
    elapsed = time.monotonic() - sent
    reader.join(10)
    gone = time.monotonic() + 5
    while [p for p in children if _state(p) not in ("Z", "gone")] and time.monotonic() < gone:
        time.sleep(0.1)
    survivors = [p for p in children if _state(p) not in ("Z", "gone")]
    return code, elapsed, "".join(line for at, line in lines if at >= sent), survivors


DROP_DAC = "-dac_override,-dac_read_search"
UNPRIVILEGED = (
    ["setpriv", f"--bounding-set={DROP_DAC}", f"--inh-caps={DROP_DAC}", "--"]
    if os.geteuid() == 0 and shutil.which("setpriv")
    else []  # not root: file modes apply anyway
)


def _can_mount_tmpfs() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return False
    probe = "mount -t tmpfs -o size=1m tmpfs /mnt"
    done = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", probe])
    return done.returncode == 0


NEEDS_TMPFS = pytest.mark.skipif(
    not _can_mount_tmpfs(), reason="needs root to mount a small tmpfs (unshare -m)"
)


def on_small_disk(size: str, folder: Path, script: str, env: dict) -> subprocess.CompletedProcess:
    """Run the shell ``script`` with ``folder`` a tmpfs of ``size`` (a private mount namespace:
    nothing outside the script sees it, and it is gone when the script ends). ``$DA2`` runs the
    da2 command."""
    folder.mkdir(parents=True, exist_ok=True)
    da2_command = f"{shlex.quote(sys.executable)} -m flows.cli"
    mount = f"mount -t tmpfs -o size={size} tmpfs {shlex.quote(str(folder))}"
    return subprocess.run(
        ["unshare", "-m", "--propagation", "private", "bash", "-c", f"{mount} && {script}"],
        env={**env, "DA2": da2_command},
        capture_output=True,
        text=True,
        timeout=600,
    )


def trained_copy(
    source: Path, root: Path, config: TrainConfig
) -> tuple[Path, TrainConfig, dict, dict]:
    """A copy of ``source`` at ``root``, trained with ``config`` (the default split) and
    evaluated: (root, config, the training summary, the evaluation summary)."""
    from flows.learning import run_evaluation, run_training

    shutil.copytree(source, root)
    result = run_training(root, config, SplitConfig())
    return root, config, result, run_evaluation(root, None, config)


def crate_scene(renderer, scenes, approach_distance_m: float):
    """A crate on the table seen by the two antipodal cameras (RealSense intrinsics):
    (views, truth, mesh) as ``closed_loop.judge_scene`` and ``cloud_pairs`` take them."""
    import numpy as np

    from da2_tasks.grasps.collision import MeshCollider
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning import closed_loop
    from da2_tasks.objects.procedural import build_crate
    from da2_tasks.scenes import placement
    from da2_tasks.transforms import invert_rigid

    rng = np.random.default_rng(11)
    mesh = build_crate(np.random.default_rng(5))
    mesh.apply_translation(-mesh.center_mass)
    plan = placement.plan_scene(mesh.vertices, placement.standing_rotation(mesh), scenes, rng)
    views = closed_loop.camera_views(
        renderer,
        mesh,
        "fused-crate",
        plan.pose_world_object,
        plan.cameras.poses,
        plan.intrinsics,
        scenes,
        [np.random.default_rng(k) for k in range(2)],
    )
    truth = closed_loop.SceneTruth(
        mesh=mesh,
        collider=MeshCollider(mesh, load_gripper(), approach_distance_m),
        pose_object_reference=invert_rigid(plan.pose_world_object) @ plan.cameras.poses[0],
        pose_world_object=plan.pose_world_object,
    )
    return views, truth, mesh, plan.cameras.poses[0]

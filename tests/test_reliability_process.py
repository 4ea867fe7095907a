"""Fault injection with real processes: two runs on one warehouse, ``kill -9`` at several
points (no orphan process may survive, checked by pid), and unreadable files and directories
(root ignores permissions: the run drops them with ``setpriv``, which takes
CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH out of its bounding set, so file modes apply to it).

Each run is the real ``da2`` command on the tiny preset with two objects; each test asserts the
warehouse afterwards with ``da2 verify``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import trimesh

from tests.helpers import write_mesh

pytestmark = pytest.mark.slow

SMALL = "[sampling]\ntarget_grasps = 40\n[pairs]\nmax_pairs = 60\nper_tercile = 20\n"


def _tiny(tmp_path: Path) -> list[str]:
    """The tiny preset, two objects, fewer grasps and pairs: each run is mostly start-up."""
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    return ["--preset", "tiny", "--limit", "2", "--config", str(config)]


DROP_DAC = "-dac_override,-dac_read_search"
UNPRIVILEGED = ["setpriv", f"--bounding-set={DROP_DAC}", f"--inh-caps={DROP_DAC}", "--"]


class Da2:
    """A running ``da2`` process whose output lines are collected as they come."""

    def __init__(self, args: list[str], env: dict, unprivileged: bool = False):
        prefix = UNPRIVILEGED if unprivileged else []
        self.process = subprocess.Popen(
            [*prefix, sys.executable, "-m", "flows.cli", *args],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_for(self, predicate, timeout: float = 180) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if self.process.poll() is not None:
                self._reader.join(5)
                if predicate():
                    return
                raise AssertionError(f"da2 exited ({self.process.returncode}):\n{self.output}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting:\n{self.output}")
            time.sleep(0.05)

    def finish(self, timeout: float = 300) -> int:
        code = self.process.wait(timeout)
        self._reader.join(10)
        return code


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        tree.setdefault(ppid, []).append(int(entry))
    return tree


def _descendants(pid: int) -> list[int]:
    tree, found, stack = _children(), [], [pid]
    while stack:
        for child in tree.get(stack.pop(), []):
            found.append(child)
            stack.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _verify(warehouse: Path, env: dict) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "flows.cli", "verify", "--warehouse", str(warehouse)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def test_concurrent_runs_on_one_warehouse_wait_for_each_other_or_exit_3(
    tmp_path, isolated_prefect_env
):
    """The warehouse lock, between real processes: while one holds it (this test first, then
    a da2 run), a run waits with a message naming the holder, and ``--wait 0`` exits 3 at
    once. Two da2 runs released together: one runs, the other waits for it, both succeed."""
    from da2_tasks.store.warehouse import warehouse_lock

    warehouse = tmp_path / "wh"
    args = ["dataset", *_tiny(tmp_path), "--warehouse", str(warehouse)]
    holder = f"pid {os.getpid()} on"
    with warehouse_lock(warehouse):
        runs = [Da2(args, isolated_prefect_env) for _ in range(2)]
        for run in runs:
            run.wait_for(lambda run=run: "waiting for it to finish" in run.output, timeout=120)
            assert holder in run.output
        started = time.monotonic()
        refused = subprocess.run(
            [sys.executable, "-m", "flows.cli", *args, "--wait", "0"],
            env=isolated_prefect_env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert refused.returncode == 3, refused.stdout + refused.stderr
        assert refused.stderr.count("\n") == 1 and holder in refused.stderr, refused.stderr
        # stdout: only the run's first line (how it would run), then nothing started
        (first,) = refused.stdout.splitlines()
        assert first.startswith("da2 dataset: 2 objects, --runner thread --tasks stage"), first
        assert time.monotonic() - started < 60  # no server started, no task run
    codes = [run.finish() for run in runs]
    assert codes == [0, 0], [run.output for run in runs]
    outputs = sorted((run.output for run in runs), key=lambda out: "(12 executed" in out)
    # 2 objects × 6 stages (ingest, sample, label, payload, render, reach)
    assert "12 tasks (0 executed, 12 cached, 0 failed)" in outputs[0]  # ran second, waited
    assert "12 tasks (12 executed, 0 cached, 0 failed)" in outputs[1]
    assert not list(warehouse.rglob("*.tmp"))
    _verify(warehouse, isolated_prefect_env)


def _server_of(run: Da2) -> int:
    servers = [p for p in _descendants(run.process.pid) if "uvicorn" in _cmdline(p)]
    assert len(servers) == 1, [_cmdline(p) for p in _descendants(run.process.pid)]
    return servers[0]


def _kill_and_check_no_orphan(run: Da2) -> None:
    server = _server_of(run)
    others = _descendants(run.process.pid)
    os.kill(run.process.pid, signal.SIGKILL)  # the da2 process only, not its group
    run.finish(30)
    deadline = time.monotonic() + 15
    while any(_alive(p) for p in others) and time.monotonic() < deadline:
        time.sleep(0.1)
    survivors = [(p, _cmdline(p)) for p in others if _alive(p)]
    assert not survivors, survivors
    assert not _alive(server)


def test_kill_minus_nine_leaves_no_orphan_and_the_next_run_completes(
    tmp_path, isolated_prefect_env
):
    warehouse = tmp_path / "wh"
    args = ["dataset", *_tiny(tmp_path), "--warehouse", str(warehouse)]
    # Kill 1: the temporary server is up, no task has finished.
    early = Da2(args, isolated_prefect_env)
    early.wait_for(lambda: "ingest:" in early.output)
    _kill_and_check_no_orphan(early)
    # Kill 2: mid-run, once one object's grasps are written.
    grasps = warehouse / "tables" / "grasps"
    late = Da2(args, isolated_prefect_env)
    late.wait_for(lambda: len(list(grasps.glob("shard=*/data.parquet"))) >= 2)
    _kill_and_check_no_orphan(late)
    killed = "1 earlier run of this warehouse had been killed: marked crashed"
    assert killed in late.output  # the first kill, found by the second run

    resumed = Da2(args, isolated_prefect_env)
    assert resumed.finish() == 0, resumed.output
    assert killed in resumed.output
    assert "2 objects (of 14 source meshes; limit 2): 2 ok, 0 rejected" in resumed.output
    assert not _descendants(resumed.process.pid)
    _verify(warehouse, isolated_prefect_env)


def test_kill_minus_nine_of_a_stage_command_leaves_no_orphan(tmp_path, isolated_prefect_env):
    """`da2 physics` (as every stage command) starts its temporary Prefect server tied to
    itself: killed with SIGKILL while it runs, the server dies with it."""
    warehouse = tmp_path / "wh"
    built = Da2(["dataset", *_tiny(tmp_path), "--warehouse", str(warehouse)], isolated_prefect_env)
    assert built.finish() == 0, built.output
    small = ["--preset", "tiny", "--config", str(tmp_path / "small.toml")]  # a stage: no --limit
    args = ["physics", *small, "--mu", "0.45", "--warehouse", str(warehouse)]
    run = Da2(args, isolated_prefect_env)
    run.wait_for(lambda: any("uvicorn" in _cmdline(p) for p in _descendants(run.process.pid)))
    _kill_and_check_no_orphan(run)


NEEDS_SETPRIV = pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("setpriv"), reason="needs root and setpriv"
)


@NEEDS_SETPRIV
def test_every_path_that_looks_like_a_mesh_becomes_a_row(tmp_path, isolated_prefect_env):
    """Unreadable file and directory, a directory named x.obj, a dangling link, a symlink
    loop, a symlinked directory (followed once) holding a duplicate: each is a row."""
    from da2_tasks.objects.procedural import builtin_objects

    meshes = tmp_path / "meshes"
    stool = next(o for o in builtin_objects(1) if o.category == "stool4")
    write_mesh(meshes / "stool.ply", stool.mesh)
    write_mesh(meshes / "plank.stl", trimesh.creation.box([0.9, 0.25, 0.03]))
    (meshes / "locked.obj").write_bytes((meshes / "plank.stl").read_bytes())
    (meshes / "locked.obj").chmod(0)
    write_mesh(meshes / "private" / "hidden.obj", trimesh.creation.box([0.5, 0.5, 0.5]))
    (meshes / "private").chmod(0)
    (meshes / "x.obj").mkdir()
    (meshes / "dangling.stl").symlink_to(tmp_path / "gone.stl")
    (meshes / "loop").symlink_to(".")
    extra = tmp_path / "extra"
    extra.mkdir()
    shutil.copy(meshes / "plank.stl", extra / "plank.stl")
    (meshes / "linked").symlink_to(extra)
    config = tmp_path / "small.toml"
    config.write_text("[sampling]\ntarget_grasps = 40\n[scenes]\nscenes_per_object = 0\n")
    warehouse = tmp_path / "wh"
    env = isolated_prefect_env
    args = ["dataset", "--meshes", str(meshes), "--warehouse", str(warehouse)]
    run = Da2([*args, "--preset", "tiny", "--config", str(config)], env, unprivileged=True)
    assert run.finish() == 0, run.output
    assert "8 objects: 2 ok, 6 rejected (1 duplicates)" in run.output, run.output

    import duckdb

    rows = dict(
        duckdb.sql(
            f"select source_path, coalesce(reason, 'ok') from read_parquet("
            f"'{warehouse}/tables/objects/*/*.parquet')"
        ).fetchall()
    )
    expected = {
        "stool.ply": "ok",
        "linked/plank.stl": "ok",  # sorted first: the link was followed
        "locked.obj": "unreadable file (permission denied)",
        "private": "unreadable directory (permission denied)",
        "x.obj": "a directory, not a mesh file",
        "dangling.stl": "dangling symlink",
        "loop": "symlink to a directory already read as '.'",
        "plank.stl": "duplicate_of linked/plank.stl",
    }
    assert set(rows) == set(expected), rows
    for path, reason in expected.items():
        assert reason in rows[path], (path, rows[path])


@NEEDS_SETPRIV
def test_an_unwritable_warehouse_or_parent_is_one_line(tmp_path, isolated_prefect_env):
    readonly = tmp_path / "readonly"
    (readonly / "tables").mkdir(parents=True)
    readonly.chmod(0o555)
    (tmp_path / "closed").mkdir(mode=0o555)
    for target in (readonly, tmp_path / "closed" / "new"):
        run = Da2(["dataset", "--warehouse", str(target)], isolated_prefect_env, unprivileged=True)
        assert run.finish(120) == 2, run.output
        assert run.output.count("\n") == 1 and "cannot write" in run.output, run.output

"""Fault injection, second trial (issue 25), with real runs of the dataset flow: content damage
repaired, Ctrl-C and SIGTERM of a run and of training, a full disk, a mesh rewritten during a
run, a file name that is not UTF-8, the commands over a warehouse whose cloud is gone.

Each test runs the real ``da2`` command in its own process (tests/test_faults.py has the
helpers) on the tiny preset, and asserts the warehouse afterwards with ``da2 verify``.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
from pathlib import Path

import pytest
import trimesh

from da2_tasks.store.files import file_sha256
from da2_tasks.store.warehouse import Warehouse
from tests.helpers import (
    INTERRUPTED,
    NEEDS_TMPFS,
    da2,
    interrupt,
    on_small_disk,
    one_line,
    start,
    write_mesh,
)

pytestmark = pytest.mark.slow

SMALL = (
    "[sampling]\ntarget_grasps = 40\n[pairs]\nmax_pairs = 60\nper_tercile = 20\n"
    "[scenes]\nscenes_per_object = 1\n"
)
TABLES = ("objects", "grasps", "grasp_stats", "pairs", "pair_stats", "scenes", "scene_pairs")


def _small(tmp_path: Path, text: str = SMALL) -> list[str]:
    config = tmp_path / "small.toml"
    config.write_text(text)
    return ["--preset", "tiny", "--limit", "2", "--config", str(config)]


def _tables(root: Path) -> dict[str, list]:
    with Warehouse(root).connect() as con:
        return {t: con.sql(f"select * from {t} order by all").fetchall() for t in TABLES}


def _verify(warehouse: Path, env: dict) -> subprocess.CompletedProcess:
    return da2(["verify", "--warehouse", str(warehouse)], env)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A two-object warehouse built by `da2 dataset` (a config file of its own: the repair
    must find it again); copy it before changing it."""
    root = tmp_path_factory.mktemp("built")
    env = {**os.environ, "PREFECT_HOME": str(root / "prefect-home")}
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    env.pop("PREFECT_API_URL", None)
    warehouse = root / "wh"
    result = da2(["dataset", *_small(root), "--warehouse", str(warehouse)], env, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    return warehouse


def _flip_a_byte(path: Path, keep_time: bool) -> None:
    """One byte of ``path`` changed in place: the size stays, and with ``keep_time`` so does
    the modification time (a disk's bit error; an edit by hand bumps it)."""
    stat = path.stat()
    data = bytearray(path.read_bytes())
    end = len(data)
    if path.suffix == ".parquet":  # in the data pages, not the footer (a footer check finds that)
        end -= 8 + int.from_bytes(data[-8:-4], "little")
    data[end // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    if keep_time:
        os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))


def test_same_size_damage_is_repaired_by_the_command_verify_prints(
    built, tmp_path, isolated_prefect_env
):
    """Finding: same-size damage (one flipped byte in a shard or a mesh) was found by `da2
    verify`, whose printed repair command then executed nothing, forever. Now a byte changed
    by hand is repaired by the next plain run (the file changed after the manifest: hashed), and
    one changed with its time kept by the command `da2 verify` prints."""
    env = isolated_prefect_env
    warehouse = tmp_path / "wh"
    shutil.copytree(built, warehouse)
    clean = _tables(warehouse)
    wh = Warehouse(warehouse)
    objects = sorted(p.stem for p in wh.meshes_dir.glob("*.ply"))
    edited, rotted = wh.shard_path("grasps", objects[0]), wh.mesh_path(objects[1])
    pairs = wh.shard_path("pairs", objects[0])

    _flip_a_byte(edited, keep_time=False)
    again = da2(["dataset", *_small(tmp_path), "--warehouse", str(warehouse)], env, timeout=900)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "1 repaired" in again.stdout, again.stdout
    assert _verify(warehouse, env).returncode == 0

    _flip_a_byte(pairs, keep_time=True)
    _flip_a_byte(rotted, keep_time=True)
    report = _verify(warehouse, env)
    assert report.returncode == 1
    assert report.stdout.count("content differs from what the run wrote (SHA-256)") == 2
    repair = [line for line in report.stdout.splitlines() if line.strip().startswith("repair:")]
    assert len(repair) == 1, report.stdout
    command = shlex.split(repair[0].split("repair:", 1)[1])
    assert command[:2] == ["da2", "dataset"], command
    fixed = da2(command[1:], env, timeout=900)
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert "2 repaired" in fixed.stdout, fixed.stdout
    assert _verify(warehouse, env).returncode == 0
    assert _tables(warehouse) == clean


def test_same_size_damage_of_a_stage_table_is_repaired_by_its_command(
    built, tmp_path, isolated_prefect_env
):
    """The tables no dataset run writes (`pair_lifts` here) are repaired by the command that
    writes them, which `da2 verify` names: with `--repair` (and the flags it was run with) it
    hashes every file first, so a shard damaged in place with its size, time and fingerprint
    kept is not taken for a cache hit; its task runs again, and only that one."""
    env = isolated_prefect_env
    warehouse = tmp_path / "wh"
    shutil.copytree(built, warehouse)
    flags = [*_small(tmp_path)[:2], *_small(tmp_path)[4:], "--pairs-per-object", "2"]
    lift = ["lift", "--warehouse", str(warehouse), *flags]  # (a stage command takes no --limit)
    first = da2(lift, env, timeout=900)
    assert first.returncode == 0, first.stdout + first.stderr
    lifted = _lifts(warehouse)
    shards = (warehouse / "tables" / "pair_lifts").glob("shard=*")
    shard = next(p for p in shards if p.name != "shard=_empty")
    _flip_a_byte(shard / "data.parquet", keep_time=True)
    report = _verify(warehouse, env)
    assert report.returncode == 1, report.stdout
    repair = [line for line in report.stdout.splitlines() if line.strip().startswith("repair:")]
    assert len(repair) == 1, report.stdout
    printed = shlex.split(repair[0].split("repair:", 1)[1].split("(", 1)[0])
    assert printed == ["da2", "lift", "--warehouse", str(warehouse), "--repair"], printed
    fixed = da2([*printed[1:], *flags], env, timeout=900)
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert "; 1 executed, " in fixed.stdout, fixed.stdout  # the damaged object's lifts only
    assert _verify(warehouse, env).returncode == 0
    assert _lifts(warehouse) == lifted


def _lifts(warehouse: Path) -> list:
    with Warehouse(warehouse).connect() as con:
        return con.sql("select * from pair_lifts order by all").fetchall()


# ------------------------------------------------------------------ signals


@pytest.mark.parametrize(
    ("signum", "runner"), [(signal.SIGINT, "thread"), (signal.SIGTERM, "process")]
)
def test_a_signal_ends_a_run_within_ten_seconds_with_one_line(
    tmp_path, isolated_prefect_env, signum, runner
):
    """Finding: Ctrl-C of `da2 dataset` took 152 s to exit, with 128 lines. Now SIGINT or
    SIGTERM mid-run ends it within 10 s with one line and exit 130, no process it started
    lives on, and the next run completes the warehouse."""
    warehouse = tmp_path / "wh"
    args = ["dataset", *_small(tmp_path), "--warehouse", str(warehouse), "--runner", runner]
    grasps = warehouse / "tables" / "grasps"

    def sampling(_output: str) -> bool:
        return len(list(grasps.glob("shard=[0-9a-f]*/data.parquet"))) >= 1

    code, elapsed, after, survivors = interrupt(args, isolated_prefect_env, sampling, signum)
    assert code == 130 and elapsed < 10, (code, elapsed, after)
    # the one line, last; before it at most a progress line printed as the signal came
    assert after.endswith(f"da2 dataset: {INTERRUPTED}\n"), after
    assert all(line.startswith("  ") for line in after.splitlines()[:-1]), after
    assert survivors == [], survivors  # its Prefect server and its workers are gone
    leftovers = [p for p in warehouse.rglob("*.tmp") if p.is_file()]
    assert all(p.name.startswith(".") for p in leftovers)  # invisible, removed by the next run
    resumed = da2(args, isolated_prefect_env, timeout=900)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "2 objects (of 14 source meshes; limit 2): 2 ok" in resumed.stdout
    assert _verify(warehouse, isolated_prefect_env).returncode == 0
    assert not list(warehouse.rglob("*.tmp"))


def test_ctrl_c_ends_training_within_ten_seconds_with_one_line(
    tiny_warehouse, tmp_path, isolated_prefect_env
):
    """Finding: Ctrl-C of `da2 train` printed 73 lines and the process stayed alive up to
    102 s."""
    warehouse = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, warehouse)
    args = ["train", "--warehouse", str(warehouse), "--preset", "tiny", "--epochs", "50"]
    code, elapsed, after, survivors = interrupt(
        args, isolated_prefect_env, lambda output: "training " in output
    )
    assert code == 130 and elapsed < 10 and survivors == [], (code, elapsed, after, survivors)
    assert after == f"da2 train: {INTERRUPTED}\n", after


# ------------------------------------------------------------------ disk full


@NEEDS_TMPFS
def test_a_full_disk_is_one_line_and_the_run_resumes_once_there_is_room(
    tmp_path, isolated_prefect_env
):
    """Finding: disk full during `da2 dataset` was 142–194 lines of traceback and left a
    `.duckdb.tmp.wal` behind. Now the run stops at the first write that fails: one line, exit
    4, nothing half-written; with room again the same command completes it."""
    disk = tmp_path / "disk"
    config = " ".join(shlex.quote(a) for a in _small(tmp_path))
    run = f"$DA2 dataset {config} --warehouse {disk}/wh"
    script = (
        f"{run} > {tmp_path}/full.out 2>&1; echo status=$?; "
        f"echo left: $(find {disk} -name '*.tmp*' -o -name '*.wal' | wc -l); "
        f"mount -o remount,size=64m {disk} && {run} > {tmp_path}/room.out 2>&1; echo status=$?; "
        f"$DA2 verify --warehouse {disk}/wh > {tmp_path}/verify.out 2>&1; echo status=$?"
    )
    result = on_small_disk("1200k", disk, script, isolated_prefect_env)
    full = (tmp_path / "full.out").read_text()
    assert result.stdout.split() == ["status=4", "left:", "0", "status=0", "status=0"], (
        result.stdout + result.stderr + full
    )
    assert "Traceback" not in full and "ERROR" not in full, full
    errors = [line for line in full.splitlines() if "error" in line]
    assert len(errors) == 1 and "no space left on device" in errors[0], full
    assert full.splitlines()[-1] == errors[0]  # the last line: nothing after the fault


# ------------------------------------------------------------------ meshes


def test_a_mesh_rewritten_during_a_run_is_never_ingested_torn(tmp_path, isolated_prefect_env):
    """Finding: a mesh rewritten during a run was ingested torn without a word. Now the
    ingest parses the bytes it hashes: the run names the file as changed (not ingested), and
    the next run ingests what the file holds then, consistently."""
    meshes = tmp_path / "meshes"
    for i in range(24):  # ingested first (--workers 1, sorted): the victim's task comes later
        write_mesh(meshes / f"box{i:02d}.stl", trimesh.creation.box([0.5 + 0.02 * i, 0.3, 0.05]))
    victim = write_mesh(meshes / "zz_plank.obj", trimesh.creation.box([0.9, 0.25, 0.03]))
    found = file_sha256(victim)
    config = tmp_path / "small.toml"
    config.write_text(
        "[sampling]\ntarget_grasps = 20\n[pairs]\nmax_pairs = 20\nper_tercile = 6\n"
        "[scenes]\nscenes_per_object = 0\n"
    )
    warehouse = tmp_path / "wh"
    args = ["dataset", "--preset", "tiny", "--limit", "30", "--config", str(config)]
    args += ["--meshes", str(meshes), "--warehouse", str(warehouse), "--workers", "1"]
    process = start(args, isolated_prefect_env)
    assert process.stdout is not None
    lines = []
    for line in process.stdout:
        lines.append(line)
        if line.startswith("ingest:"):  # every file hashed; the ingest tasks start now
            data = victim.read_bytes()
            victim.write_bytes(data[: len(data) // 2])  # a writer caught half-way
    output = "".join(lines)
    assert process.wait(300) == 1, output
    assert "Traceback" not in output
    (failed,) = [line for line in lines if "FAILED" in line]
    assert "zz_plank.obj" in failed and "changed while the run read it" in failed
    torn = file_sha256(victim)
    with Warehouse(warehouse).connect() as con:
        rows = con.execute(
            "select source_sha256 from objects where source_path = 'zz_plank.obj'"
        ).fetchall()
    assert rows == [] or rows == [(found,)], rows  # never the torn bytes under the old key
    again = da2(args, isolated_prefect_env, timeout=900)
    assert again.returncode == 0, again.stdout + again.stderr
    with Warehouse(warehouse).connect() as con:
        rows = con.execute(
            "select source_sha256 from objects where source_path = 'zz_plank.obj'"
        ).fetchall()
    assert rows == [(torn,)]  # what the file holds now, ingested as one whole


def test_a_file_name_that_is_not_utf8_is_a_row_like_any_other(tmp_path, isolated_prefect_env):
    """Finding: one non-UTF-8 file name in the meshes folder aborted the whole run (the cache
    key)."""
    meshes = tmp_path / "meshes"
    write_mesh(meshes / "plank.stl", trimesh.creation.box([0.9, 0.25, 0.03]))
    latin1 = os.fsencode(meshes) + b"/caf\xe9.stl"
    with open(latin1, "wb") as handle:
        handle.write(trimesh.creation.box([0.8, 0.3, 0.04]).export(file_type="stl"))
    config = tmp_path / "small.toml"
    config.write_text("[sampling]\ntarget_grasps = 20\n[scenes]\nscenes_per_object = 0\n")
    warehouse = tmp_path / "wh"
    args = ["dataset", "--preset", "tiny", "--config", str(config), "--meshes", str(meshes)]
    result = da2([*args, "--warehouse", str(warehouse)], isolated_prefect_env, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 objects: 2 ok, 0 rejected" in result.stdout
    with Warehouse(warehouse).connect() as con:
        paths = sorted(r[0] for r in con.sql("select source_path from objects").fetchall())
    assert paths == ["caf\\xe9.stl", "plank.stl"]
    assert _verify(warehouse, isolated_prefect_env).returncode == 0


# ------------------------------------------------------------------ select, show


def test_select_refuses_a_folder_and_the_cloud_itself_as_out(
    tiny_warehouse, tmp_path, isolated_prefect_env
):
    """Findings: `select --out DIR` was a traceback; `select --out` equal to `--cloud`
    overwrote the cloud."""
    with Warehouse(tiny_warehouse).connect() as con:
        ((scene,),) = con.sql("select scene_id from scenes where status = 'ok' limit 1").fetchall()
    cloud = tmp_path / "cloud.npy"
    env = isolated_prefect_env
    exported = da2(
        ["export-cloud", scene, "--out", str(cloud), "--warehouse", str(tiny_warehouse)], env
    )
    assert exported.returncode == 0, exported.stderr
    before = file_sha256(cloud)
    base = ["select", "--cloud", str(cloud), "--warehouse", str(tiny_warehouse)]
    for out, expected in ((cloud, "it would be overwritten"), (tmp_path, "is a folder")):
        result = da2([*base, "--out", str(out)], env)
        assert result.returncode == 2 and expected in one_line(result)
        assert file_sha256(cloud) == before


def test_show_scene_after_its_cloud_is_gone_is_one_line(
    tiny_warehouse, tmp_path, isolated_prefect_env
):
    """Finding: `da2 show scene` after its cloud was deleted was a traceback."""
    warehouse = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, warehouse)
    with Warehouse(warehouse).connect() as con:
        ((scene, points),) = con.sql(
            "select scene_id, points_path from scenes where status = 'ok' limit 1"
        ).fetchall()
    (warehouse / points).unlink()
    result = da2(
        ["show", "scene", scene, "--out", str(tmp_path / "s.png"), "--warehouse", str(warehouse)],
        isolated_prefect_env,
    )
    assert result.returncode == 2 and "is missing" in one_line(result)
    assert not (tmp_path / "s.png").exists()

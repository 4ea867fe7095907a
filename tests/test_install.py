"""A built, non-editable install works on its own: the wheel holds the committed SQL, the
grippers and py.typed, and an install of it (not the checkout) runs the tiny preset and ``da2
sql``. Nothing may resolve a path from the checkout."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# Not part of a build: local environments, outputs and caches.
NOT_SOURCES = shutil.ignore_patterns(
    ".git",
    ".venv",
    ".prefect",
    "warehouse",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
    ".import_linter_cache",
)
PACKAGE_DATA = (
    "da2_tasks/py.typed",
    "da2_tasks/grasps/grippers/robotiq_2f85.json",
    "da2_tasks/store/sql/views_scores.sql",
    "da2_tasks/store/sql/views_0_score_defaults.sql",
)


def _run(command: list[str], cwd: Path, env: dict[str, str], timeout: int = 300):
    done = subprocess.run(
        command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, f"{command}: {done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done


@pytest.mark.slow
@pytest.mark.render
def test_a_wheel_installed_elsewhere_runs_the_tiny_preset(tmp_path, isolated_prefect_env):
    source = tmp_path / "source"  # a copy: a build writes build/ and *.egg-info beside setup
    shutil.copytree(REPO, source, ignore=NOT_SOURCES)
    env = {k: v for k, v in isolated_prefect_env.items() if k != "PYTHONPATH"}
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            str(source),
            "-w",
            str(wheels),
        ],
        tmp_path,
        env,
    )
    (wheel,) = wheels.glob("da2-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [name for name in PACKAGE_DATA if name not in names]
    assert not missing, f"the wheel lacks package data: {missing}"
    queries = [n for n in names if n.startswith("da2_tasks/store/sql/queries/")]
    assert len(queries) == len(list((REPO / "da2_tasks/store/sql/queries").glob("*.sql")))
    assert not [n for n in names if n.startswith("tests/")]

    site = tmp_path / "site"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ],
        tmp_path,
        env,
    )
    shutil.rmtree(source)  # nothing may still point into a checkout
    work = tmp_path / "elsewhere"
    work.mkdir()
    env["PYTHONPATH"] = str(site)  # the install, before the venv's (editable) copy
    where = _run(
        [
            sys.executable,
            "-c",
            "import da2_tasks, flows, schemas; "
            "print(da2_tasks.__file__, flows.__file__, schemas.__file__)",
        ],
        work,
        env,
    )
    assert all(Path(p).is_relative_to(site) for p in where.stdout.split()), where.stdout

    warehouse = tmp_path / "wh"
    da2 = [sys.executable, "-m", "flows.cli"]
    _run(
        [*da2, "dataset", "--preset", "tiny", "--limit", "2", "--warehouse", str(warehouse)],
        work,
        env,
    )
    done = _run(
        [*da2, "sql", "--warehouse", str(warehouse), "select count(*) from objects"], work, env
    )
    assert "2" in done.stdout.split(), done.stdout
    done = _run(
        [*da2, "sql", "--warehouse", str(warehouse), "select count(*) from pair_scores"], work, env
    )  # the derived views load
    assert not list(work.iterdir()) or all(p.name == ".prefect" for p in work.iterdir())

"""Packaging: the optional extras of pyproject.toml, the one line a command prints when its
extra is missing, and the core working with every extra missing.

"Missing" is made real in a subprocess: ``sys.modules[name] = None`` makes every import of
``name`` fail as for a package that is not installed (``find_spec`` finds nothing either).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from da2_tasks.extras import EXTRAS
from tests.helpers import object_row

REPO = Path(__file__).resolve().parent.parent
ALL_EXTRA_MODULES = ",".join(module for modules in EXTRAS.values() for module in modules)
SHIM = (
    "import sys\n"
    "for name in filter(None, sys.argv[1].split(',')):\n"
    "    sys.modules[name] = None\n"
    "from flows.cli import main\n"
    "sys.exit(main(sys.argv[2:]))\n"
)


def _da2_without(modules: str, *argv: str, env=None, timeout: int = 120):
    return subprocess.run(
        [sys.executable, "-c", SHIM, modules, *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _pin(requirement: str) -> tuple[str, str]:
    name, version = requirement.split("==")
    return re.sub(r"[-_.]+", "-", name).lower(), version.split(";")[0].strip()


def _lock() -> dict[str, str]:
    lines = (REPO / "requirements.lock").read_text().splitlines()
    pins = [line.split("#")[0].strip() for line in lines]
    return dict(_pin(pin) for pin in pins if pin)


def test_every_extra_is_declared_and_pinned_as_in_the_lock():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    optional = project["optional-dependencies"]
    assert set(EXTRAS) <= set(optional), "an extra the CLI names is not in pyproject.toml"
    assert set(optional) - set(EXTRAS) == {"all", "test", "dev"}
    assert optional["all"] == [f"da2[{','.join(EXTRAS)}]"]
    lock = _lock()
    every = [r for group in [project["dependencies"], *optional.values()] for r in group]
    for requirement in every:
        if requirement.startswith("da2["):
            continue
        name, version = _pin(requirement)
        assert lock.get(name) == version, f"{requirement}: requirements.lock has {lock.get(name)}"
    core = {_pin(r)[0] for r in project["dependencies"]}
    heavy = {"torch", "mujoco", "pyrender-maintained", "pyopengl", "h5py", "prefect-dask"}
    assert not core & heavy, "an optional stage's package is a core dependency"


CASES = [
    (["train"], "learn", "da2 train: needs the 'learn' extra: pip install 'da2[learn]'"),
    (["evaluate"], "learn", "da2 evaluate: needs the 'learn' extra: pip install 'da2[learn]'"),
    (
        ["select", "--cloud", "c.npy", "--out", "b.json", "--checkpoint", "m.pt"],
        "learn",
        "da2 select: needs the 'learn' extra: pip install 'da2[learn]'",
    ),
    (["lift"], "sim", "da2 lift: needs the 'sim' extra: pip install 'da2[sim]'"),
    (["render"], "render", "da2 render: needs the 'render' extra: pip install 'da2[render]'"),
    (
        ["show", "object", "abc"],
        "render",
        "da2 show object: needs the 'render' extra: pip install 'da2[render]'",
    ),
    (
        ["export", "--format", "acronym-h5", "out"],
        "h5",
        "da2 export: needs the 'h5' extra: pip install 'da2[h5]'",
    ),
    (
        ["import", "--format", "da2-h5", "in"],
        "h5",
        "da2 import: needs the 'h5' extra: pip install 'da2[h5]'",
    ),
    (
        ["dataset", "--runner", "dask"],
        "dask",
        "da2 dataset: needs the 'dask' extra: pip install 'da2[dask]'",
    ),
    (
        ["closed-loop", "--checkpoint", "m.pt"],
        "learn,render",
        "da2 closed-loop: needs the 'learn' and 'render' extras: pip install 'da2[learn,render]'",
    ),
]


@pytest.mark.parametrize(("argv", "extras", "line"), CASES, ids=[c[0][0] for c in CASES])
def test_a_command_without_its_extra_is_one_line_and_exit_2(argv, extras, line, tmp_path):
    blocked = ",".join(m for extra in extras.split(",") for m in EXTRAS[extra])
    warehouse = tmp_path / "wh"
    done = _da2_without(blocked, *argv, "--warehouse", str(warehouse))
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines() == [line]
    assert not warehouse.exists()  # nothing ran


def test_the_render_stage_names_its_extra():
    code = (
        "import sys; sys.modules['pyrender'] = None\n"
        "from da2_tasks.scenes.render import RenderUnavailable, check_gl\n"
        "try:\n    check_gl()\nexcept RenderUnavailable as error:\n    print(error)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip() == "rendering needs the 'render' extra: pip install 'da2[render]'"


def test_the_core_parses_every_command_and_queries_without_any_extra(tmp_path):
    """Every command's parser builds with every extra missing (the CLI imports none of them
    to start), the commands that need none run, and `da2 sql` answers."""
    from da2_tasks.store.warehouse import Warehouse

    done = _da2_without(ALL_EXTRA_MODULES, "--help")
    assert done.returncode == 0, done.stderr
    # the grouped list: "  COMMAND  its one-line help" under each group's title
    commands = re.findall(r"^  ([a-z][a-z-]*) {2,}", done.stdout, flags=re.MULTILINE)
    assert {"dataset", "sql", "train", "lift", "export"} <= set(commands)
    every_help = (
        "import contextlib, io, sys\n"
        "for name in sys.argv[1].split(','):\n"
        "    sys.modules[name] = None\n"
        "from flows.cli import build_parser\n"
        "for command in sys.argv[2:]:\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            build_parser().parse_args([command, '--help'])\n"
        "        except SystemExit as done:\n"
        "            assert done.code == 0, command\n"
    )
    helps = subprocess.run(
        [sys.executable, "-c", every_help, ALL_EXTRA_MODULES, *commands],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert helps.returncode == 0, helps.stderr
    config = _da2_without(ALL_EXTRA_MODULES, "config", "--preset", "tiny")
    assert config.returncode == 0 and '"scenes_per_object": 1' in config.stdout, config.stderr
    root = tmp_path / "wh"
    Warehouse(root).init().write("objects", "aaaa", object_row("aaaa"))
    sql = ["sql", "--warehouse", str(root), "select count(*) as n from objects"]
    answered = _da2_without(ALL_EXTRA_MODULES, *sql)
    assert answered.returncode == 0 and "1" in answered.stdout.split(), answered.stderr


@pytest.mark.slow
def test_the_core_builds_a_dataset_without_any_extra(tmp_path, isolated_prefect_env):
    """ingest → sampling → labels → payloads → SQL with every extra missing, rendering off
    (`scenes.scenes_per_object = 0`): the run succeeds and its tables answer."""
    config = tmp_path / "core.toml"
    config.write_text("[scenes]\nscenes_per_object = 0\n")
    root = tmp_path / "wh"
    argv = ["dataset", "--preset", "tiny", "--limit", "1", "--config", str(config)]
    done = _da2_without(
        ALL_EXTRA_MODULES, *argv, "--warehouse", str(root), env=isolated_prefect_env, timeout=900
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    sql = ["sql", "--warehouse", str(root), "--csv"]
    query = "select count(*) as n from pair_scores join pair_physics using (object_id, pair_id)"
    answered = _da2_without(ALL_EXTRA_MODULES, *sql, query, env=isolated_prefect_env)
    assert answered.returncode == 0, answered.stderr
    assert int(answered.stdout.split()[-1]) > 0

"""Every flag of every ``da2`` command is checked by the rule of the config field it sets (or
of the annotation it declares): a bad value — out of range, NaN, inf — is one line on stderr
naming the flag, exit status 2, and nothing written. So are non-finite values in a config
file, and a checkpoint whose weights are not finite.

The real command in a subprocess (``python -m flows.cli``), as a user runs it, against a real
(empty) warehouse: the flags are refused before anything reads it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from da2_tasks.store.warehouse import Warehouse


def _da2(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PREFECT_HOME": str(cwd / ".prefect")}
    env.pop("PREFECT_API_URL", None)
    return subprocess.run(
        [sys.executable, "-m", "flows.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*"))


@pytest.fixture
def empty_warehouse(tmp_path) -> Path:
    root = tmp_path / "wh"
    Warehouse(root).init()
    return root


def _assert_one_line(result: subprocess.CompletedProcess, *named: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert result.stdout == "" and result.stderr.count("\n") == 1, result.stderr
    assert "Traceback" not in result.stderr
    for text in named:
        assert text in result.stderr, result.stderr


BAD_FLAGS = [  # (command and flags, the flag the line must name)
    # issue 25's tracebacks
    (["reach", "--workers", "0"], "--workers"),
    (["train", "--epochs", "0"], "--epochs"),
    (["train", "--seed", "-1"], "--seed"),
    (["physics", "--report", "--bootstrap", "0"], "--bootstrap"),
    # non-finite floats
    (["physics", "--mu", "nan"], "--mu"),
    (["physics", "--mu", "-1"], "--mu"),
    (["physics", "--payload-kg", "inf"], "--payload-kg"),
    (["lift", "--payload-kg", "-inf"], "--payload-kg"),
    (["lift", "--pairs-per-object", "0"], "--pairs-per-object"),
    (["select", "--cloud", "c.npy", "--out", "o.json", "--msv-max", "nan"], "--msv-max"),
    (["select", "--cloud", "c.npy", "--out", "o.json", "--top-k", "0"], "--top-k"),
    (["stats", "--gammas", "0.2", "nan"], "--gammas"),
    (["dataset", "--wait", "inf"], "--wait"),
    # every other numeric flag
    (["render", "--workers", "0"], "--workers"),
    (["render", "--scenes-per-object", "-1"], "--scenes-per-object"),
    (["render", "--seed", "-1"], "--seed"),
    (["stats", "--sweep-limit", "0"], "--sweep-limit"),
    (["stats", "--seed", "-1"], "--seed"),
    (["stats", "--workers", "0"], "--workers"),
    (["train", "--workers", "0"], "--workers"),
    (["evaluate", "--workers", "0"], "--workers"),
    (["show", "object", "x", "--top-k", "0"], "--top-k"),
    (["show", "scene", "x", "--max-points", "0"], "--max-points"),
    (["show", "arms", "x", "--pair", "-1"], "--pair"),
    (["show", "arms", "x", "--pair", "1", "--max-points", "0"], "--max-points"),
    (["sql", "select 1", "--max-rows", "0"], "--max-rows"),
    (["config", "--limit", "0"], "--limit"),
    (["physics", "--seed", "1.5"], "--seed"),
    (["reach", "--no-such-flag"], "--no-such-flag"),  # the top-level parser's error
    # choices derived from the config's OneOf
    (["train", "--model", "nonsense"], "--model"),
    (["train", "--device", "tpu"], "--device"),
    (["show", "object", "x", "--style", "lines"], "--style"),
]


@pytest.mark.parametrize(("flags", "named"), BAD_FLAGS, ids=[" ".join(f) for f, _ in BAD_FLAGS])
def test_a_bad_flag_is_one_line_naming_it_and_exit_2(flags, named, empty_warehouse):
    before = _files(empty_warehouse)
    result = _da2([*flags, "--warehouse", str(empty_warehouse)], empty_warehouse.parent)
    _assert_one_line(result, named)
    assert _files(empty_warehouse) == before


def test_train_on_cuda_without_a_cuda_torch_is_one_line(empty_warehouse):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine trains on CUDA")
    result = _da2(
        ["train", "--device", "cuda", "--warehouse", str(empty_warehouse)], empty_warehouse.parent
    )
    _assert_one_line(result, "--device cuda", "CUDA" if torch.version.cuda else "CPU-only")
    assert not (empty_warehouse / "models").exists()


NON_FINITE_CONFIG = {  # a config file's value, refused by the command that reads it
    "physics mu = nan": (["physics"], "c.toml", "[physics]\nmu = nan\n", "physics.mu"),
    "lift payload_kg = inf": (["lift"], "c.toml", "[physics]\npayload_kg = inf\n", "payload_kg"),
    "reach arm_margin_m = NaN": (
        ["reach"],
        "c.json",
        '{"reach": {"arm_margin_m": NaN}}',
        "reach.arm_margin_m",
    ),
    "reach arm_margin_m = -5": (["reach"], "c.toml", "[reach]\narm_margin_m = -5\n", "reach."),
    "config select.n_seeds = 0": (["config"], "c.toml", "[select]\nn_seeds = 0\n", "n_seeds"),
    "export density = inf": (
        ["export", "--format", "parquet", "out"],
        "c.toml",
        "[interop]\ndensity_kg_m3 = inf\n",
        "interop.density_kg_m3",
    ),
}


@pytest.mark.parametrize("case", sorted(NON_FINITE_CONFIG))
def test_a_bad_config_file_value_is_one_line_and_exit_2(case, empty_warehouse):
    command, name, text, named = NON_FINITE_CONFIG[case]
    path = empty_warehouse.parent / name
    path.write_text(text)
    before = _files(empty_warehouse)
    argv = [*command, "--config", str(path)]
    argv += ["--warehouse", str(empty_warehouse)] if command != ["config"] else []
    _assert_one_line(_da2(argv, empty_warehouse.parent), named)
    assert _files(empty_warehouse) == before


# --- checkpoints with non-finite weights ------------------------------------------------------


def _nan_checkpoint(path: Path) -> Path:
    """A tiny siamese checkpoint whose first weight tensor holds one NaN."""
    import torch

    from da2_tasks.learning import checkpoint, model

    config = model.tiny_config()
    net = model.build_model(config)
    with torch.no_grad():
        next(iter(net.parameters())).view(-1)[0] = float("nan")
    meta = checkpoint.CheckpointMeta(
        model_id="nan",
        model_config=config,
        threshold_medium=0.6,
        threshold_good=0.7,
        msv_max=0.02,
        scale_m=0.5,
        voxel_size_m=0.003,
        points_per_gripper=32,
        gripper="robotiq_2f85",
        split_hash="abc",
    )
    return checkpoint.save_checkpoint(path, net, meta)


def test_a_nan_weight_checkpoint_is_refused_on_load(tmp_path):
    import dataclasses

    import torch

    from da2_tasks.learning import checkpoint
    from da2_tasks.learning.model import build_model

    path = _nan_checkpoint(tmp_path / "nan.pt")
    with pytest.raises(checkpoint.CheckpointError, match=r"nan\.pt: 1 weight tensors hold NaN"):
        checkpoint.load_checkpoint(path)
    payload = checkpoint.read_checkpoint(path)
    meta = checkpoint.checkpoint_meta(payload, path)
    net = build_model(meta.model_config)
    net.load_state_dict({k: torch.nan_to_num(v) for k, v in payload["state_dict"].items()})
    checkpoint.save_checkpoint(tmp_path / "good.pt", net, meta)
    loaded, _ = checkpoint.load_checkpoint(tmp_path / "good.pt")  # the same weights, finite
    assert checkpoint.non_finite_tensors(loaded.state_dict()) == []
    checkpoint.save_checkpoint(tmp_path / "inf.pt", net, dataclasses.replace(meta, msv_max=1e400))
    with pytest.raises(checkpoint.CheckpointError, match="msv_max = inf"):
        checkpoint.load_checkpoint(tmp_path / "inf.pt")


def test_select_and_evaluate_refuse_a_nan_weight_checkpoint(empty_warehouse):
    folder = empty_warehouse.parent
    path = _nan_checkpoint(folder / "nan.pt")
    cloud = folder / "cloud.npy"
    offset = np.array([0.0, 0.0, 1.5])  # a camera-frame cloud 1.5 m ahead
    np.save(cloud, np.random.default_rng(0).uniform(-0.5, 0.5, (2000, 3)) + offset)
    before = _files(empty_warehouse)
    argv = ["select", "--cloud", str(cloud), "--checkpoint", str(path), "--out", "best.json"]
    _assert_one_line(_da2([*argv, "--warehouse", str(empty_warehouse)], folder), "nan.pt", "NaN")
    assert not (folder / "best.json").exists()
    argv = ["evaluate", "--checkpoint", str(path), "--warehouse", str(empty_warehouse)]
    _assert_one_line(_da2(argv, folder), "nan.pt", "NaN")
    assert _files(empty_warehouse) == before


@pytest.mark.slow
def test_closed_loop_refuses_a_nan_weight_checkpoint(tiny_warehouse, tmp_path):
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    path = _nan_checkpoint(tmp_path / "nan.pt")
    before = _files(root)
    argv = ["closed-loop", "--checkpoint", str(path), "--split", "all", "--warehouse", str(root)]
    _assert_one_line(_da2(argv, tmp_path, timeout=300), "nan.pt", "NaN")
    assert _files(root) == before  # no selection_checks shard, nothing else either

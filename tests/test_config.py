"""Configuration: presets, overrides, and which fields reach the cache keys."""

from __future__ import annotations

import pytest

from da2_tasks.config import PRESETS, RunConfig, load_config, load_config_dict


def test_stage_hashes_follow_only_what_changes_a_stages_output():
    base = load_config("default")
    assert base.stage_hash("pairs") == load_config("default", pairs={"threads": 1}).stage_hash(
        "pairs"
    )
    changed = load_config("default", pairs={"min_pair_distance_m": 0.06})
    assert changed.stage_hash("pairs") != base.stage_hash("pairs")
    assert changed.stage_hash("sampling") == base.stage_hash("sampling")
    assert load_config("default", seed=1).stage_hash("sampling") != base.stage_hash("sampling")
    with pytest.raises(ValueError, match="unknown config field"):
        load_config("default", sampling={"target_grasp": 5})


def test_every_preset_loads_and_round_trips_through_a_dict(tmp_path):
    for preset in PRESETS:
        config = load_config(preset)
        assert load_config_dict(config.to_dict()) == config
    path = tmp_path / "override.toml"
    path.write_text(
        "seed = 3\n[sampling]\ntarget_grasps = 500\n[scenes]\nintrinsics = 'realsense'\n"
    )
    config = load_config("default", path)
    assert (config.seed, config.sampling.target_grasps, config.scenes.intrinsics) == (
        3,
        500,
        "realsense",
    )
    assert config.config_hash != RunConfig().config_hash
    with pytest.raises(ValueError, match="unknown preset"):
        load_config("huge")

"""Configuration: presets, overrides, and which fields reach the cache keys."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import types
import typing
from pathlib import Path

import pytest

from da2_tasks.config import (
    PRESETS,
    ConfigError,
    InteropConfig,
    PictureConfig,
    ReachConfig,
    RunConfig,
    SamplingConfig,
    StatsConfig,
    TrainConfig,
    choices,
    field_hint,
    load_config,
    load_config_dict,
    load_interop_config,
    load_section,
    load_train_config,
    train_config_hash,
    value_type,
)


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


# --- cache keys: byte-identical to 3e23487 -------------------------------------------------
# Computed on 3e23487 (before every section was validated). A changed value re-runs every
# user's warehouse: change a pin only with a deliberate change of what a stage produces.

PINNED = {
    "tiny": (
        "d5cdf0393cbd21a1",
        {
            "compaction": "20528fea50e15069",
            "ingest": "36ea4d380d204c31",
            "pairs": "96d00e19b37987ea",
            "physics": "c954a93163618734",
            "reach": "dce7810badbf1b83",
            "sampling": "99b5007f8faf4178",
            "sampling+pairs": "8e8a3bbbec62c83f",
            "sampling+pairs+physics": "697fb3b82c1f336d",
            "sampling+pairs+scenes": "4f112fe30e8b53ca",
            "sampling+pairs+score+scenes+select": "47797a278a97389d",
            "scenes": "11714c4265ee50bb",
            "score": "10707859c987e8b6",
            "select": "87c0086efea6e922",
            "splits": "296fdb180178e97d",
        },
        {
            "compaction": "c0c4a2be9e0aeb0e",
            "ingest": "a30629041a4d209c",
            "pairs": "afffa318c6b4fb06",
            "physics": "df1edb6333d40dd8",
            "reach": "cd9697eeb0d62ee3",
            "sampling": "d0dcc99fa3a7165d",
            "scenes": "f1ae68cf3e4b472b",
            "score": "f65cd9b898e6bbac",
            "select": "c4851a5f13d848cf",
            "splits": "63682d680a139c9f",
        },
    ),
    "default": (
        "739d13974a6bd797",
        {
            "compaction": "20528fea50e15069",
            "ingest": "36ea4d380d204c31",
            "pairs": "64f636636553db6a",
            "physics": "c954a93163618734",
            "reach": "dce7810badbf1b83",
            "sampling": "8e5d104c48794b61",
            "sampling+pairs": "99ca90c2f9a82b68",
            "sampling+pairs+physics": "79b0a2d0d5122b78",
            "sampling+pairs+scenes": "91673570b706411a",
            "sampling+pairs+score+scenes+select": "4f6bcc765c508969",
            "scenes": "7fb8e9a62f8ad634",
            "score": "10707859c987e8b6",
            "select": "87c0086efea6e922",
            "splits": "296fdb180178e97d",
        },
        {
            "compaction": "c0c4a2be9e0aeb0e",
            "ingest": "a30629041a4d209c",
            "pairs": "1d385caca4fad905",
            "physics": "df1edb6333d40dd8",
            "reach": "cd9697eeb0d62ee3",
            "sampling": "f1a00bc5f3e1fad6",
            "scenes": "46e523efc2fcba3b",
            "score": "f65cd9b898e6bbac",
            "select": "c4851a5f13d848cf",
            "splits": "63682d680a139c9f",
        },
    ),
    "paper": (
        "dce97657a8d5d79c",
        {
            "compaction": "20528fea50e15069",
            "ingest": "36ea4d380d204c31",
            "pairs": "64f636636553db6a",
            "physics": "c954a93163618734",
            "reach": "dce7810badbf1b83",
            "sampling": "8e5d104c48794b61",
            "sampling+pairs": "99ca90c2f9a82b68",
            "sampling+pairs+physics": "79b0a2d0d5122b78",
            "sampling+pairs+scenes": "b3d3c7444203180d",
            "sampling+pairs+score+scenes+select": "579063834a9c95e0",
            "scenes": "c90471a837c897cb",
            "score": "c4920a23b4e298b6",
            "select": "87c0086efea6e922",
            "splits": "296fdb180178e97d",
        },
        {
            "compaction": "c0c4a2be9e0aeb0e",
            "ingest": "a30629041a4d209c",
            "pairs": "1d385caca4fad905",
            "physics": "df1edb6333d40dd8",
            "reach": "cd9697eeb0d62ee3",
            "sampling": "f1a00bc5f3e1fad6",
            "scenes": "8b1c929a82f3b256",
            "score": "e42f607c9b7a7704",
            "select": "c4851a5f13d848cf",
            "splits": "63682d680a139c9f",
        },
    ),
}
# Deliberate changes since 3e23487, each with its reason; every other key stays 3e23487's.
# The fused two-camera selection with the free-space test (issue 20) changed SelectConfig's
# defaults, so the selection/closed-loop keys and the whole-config hash moved once. The lifts'
# gripper mass became the gripper file's (physics.lift_gripper_mass_kg None; issue 22), so the
# keys hashing [physics] whole (lift, closed loop, cloud pairs: their lifts changed, lift-3)
# moved once; the payload key hashes the value it was written with (keys.PAYLOAD_KEY_VALUES).
# The lift check's least-sag choice at the payload itself over 30 tries (select.cloud_lift_*,
# issue 20) moved the select keys and the whole-config hash once more, and its centre of mass
# at the cloud's hull (select.cloud_lift_com 'hull_xy') once again; analytic_payload's centre
# (select.payload_com 'hull_xy') and the fallback's firmest held try
# (select.cloud_lift_fallback_choice 'least_omega') once more.
CHANGED_SINCE = {
    "tiny": {
        "config_hash": "c773fb2d59c2e77b",
        "physics": "1e768d68a51703d5",
        "sampling+pairs+physics": "cc5c6fb6c11501db",
        "section:physics": "83398fa9a0e07eb3",
        "sampling+pairs+score+scenes+select": "9be35d093154841f",
        "select": "43d7bb9d0aee7ca1",
        "section:select": "92c8c6b6cd3fb865",
    },
    "default": {
        "config_hash": "a82bbbbd070c0802",
        "physics": "1e768d68a51703d5",
        "sampling+pairs+physics": "cf8f8b5e3350b0f6",
        "section:physics": "83398fa9a0e07eb3",
        "sampling+pairs+score+scenes+select": "e095c83ec1798063",
        "select": "43d7bb9d0aee7ca1",
        "section:select": "92c8c6b6cd3fb865",
    },
    "paper": {
        "config_hash": "b84c15c43133c077",
        "physics": "1e768d68a51703d5",
        "sampling+pairs+physics": "cf8f8b5e3350b0f6",
        "section:physics": "83398fa9a0e07eb3",
        "sampling+pairs+score+scenes+select": "d70af123b4f5832b",
        "select": "43d7bb9d0aee7ca1",
        "section:select": "92c8c6b6cd3fb865",
    },
}
PINNED_TRAIN = {"tiny": "fb269da976b997ad", "paper": "0fba53d91e7e2a77"}


def _digest(blob) -> str:
    """The hash the config's keys use: sha256 of sorted compact JSON, 16 hex digits."""
    text = json.dumps(blob, sort_keys=True, separators=(",", ":"), default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@pytest.mark.parametrize("preset", sorted(PINNED))
def test_cache_keys_are_those_of_3e23487(preset):
    config_hash, stage_hashes, section_hashes = PINNED[preset]
    changed = CHANGED_SINCE.get(preset, {})
    config_hash = changed.get("config_hash", config_hash)
    stage_hashes = {k: changed.get(k, v) for k, v in stage_hashes.items()}
    section_hashes = {k: changed.get(f"section:{k}", v) for k, v in section_hashes.items()}
    config = load_config(preset)
    assert config.config_hash == config_hash
    assert _digest(config.key_dict()) == config_hash  # the dict it hashes, byte for byte
    for stages, expected in stage_hashes.items():
        assert config.stage_hash(*stages.split("+")) == expected, stages
    for section, expected in section_hashes.items():
        # fields added since 3e23487 hold their key-neutral value in every preset
        assert _digest(config.key_dict()[section]) == expected, section
    # the payload's own config hash is 3e23487's (no payload re-runs for the lifts' mass)
    from flows.keys import payload_config

    payload_hash = PINNED[preset][1]["sampling+pairs+physics"]
    assert payload_config(config).stage_hash("sampling", "pairs", "physics") == payload_hash
    # a validated round trip (what every flow task does with its parameter) keeps the key
    assert load_config_dict(json.loads(json.dumps(config.to_dict()))).config_hash == config_hash


def test_training_keys_are_those_of_3e23487():
    for preset, expected in PINNED_TRAIN.items():
        assert train_config_hash(load_train_config(preset)) == expected
    changed = load_train_config("tiny", model="paper", epochs=3, seed=1, device="cpu")
    assert train_config_hash(changed) == "bc3c8b7ab3c995bc"
    overridden = load_config(
        "tiny", seed=3, physics={"mu": 0.5, "payload_kg": 4.0}, reach={"arm_margin_m": 0.03}
    )
    from flows.keys import payload_config

    assert (
        overridden.config_hash,
        payload_config(overridden).stage_hash("sampling", "pairs", "physics"),
        overridden.stage_hash("reach"),
    ) == ("f348047a73d3c8df", "c36b1100d4c1d910", "b19d8136782fee63")  # config_hash: CHANGED_SINCE


# --- validation: every section, every float finite ------------------------------------------

BAD_VALUES = [  # (section, field, value): at least one per section, the five first
    ("physics", "mu", -1),
    ("reach", "arm_margin_m", -5),
    ("select", "n_seeds", 0),
    ("train", "epochs", -3),
    ("train", "model", "nonsense"),
    ("ingest", "scale_min_m", 0),
    ("sampling", "gripper", "nonsense"),
    ("pairs", "prune_rank", "best"),
    ("score", "paper_threshold_good", 1.5),
    ("scenes", "table_size_m", [1.2, 1.2, -0.05]),
    ("compaction", "keep_versions", 0),
    ("select", "workers", 0),
    ("splits", "val_fraction", 1.0),
    ("physics", "tilt_deg", 90),
    ("physics", "lift_weld_solref", [0.02, 0]),
    ("reach", "setup", "../arms/ur5e_pair"),
    ("reach", "batch_checks", 0),
    ("train", "batch_size", 1),
    ("train", "device", "tpu"),
    ("interop", "density_kg_m3", 0),
    ("interop", "dedup_decimals", 16),
    ("stats", "sweep_gammas", [0.2, -0.3]),
    ("stats", "figure_size_px", [960, 0]),
    ("picture", "gripper_style", "lines"),
    ("picture", "object_rgba", [0.7, 0.7, 0.7, 2.0]),
]
OUTSIDE_RUN = {
    "train": TrainConfig,
    "interop": InteropConfig,
    "stats": StatsConfig,
    "picture": PictureConfig,
}


def _load(section: str, field: str, value):
    """Load a config with one field set, through the loader that section is read by."""
    if section == "train":
        return load_train_config("tiny", **{field: value})
    if section in OUTSIDE_RUN:
        return load_section(OUTSIDE_RUN[section], {field: value}, f"{section}.")
    return load_config("default", **{section: {field: value}})


@pytest.mark.parametrize(("section", "field", "value"), BAD_VALUES)
def test_a_bad_value_of_every_section_is_refused_naming_it(section, field, value):
    with pytest.raises(ConfigError) as caught:
        _load(section, field, value)
    message = str(caught.value)
    assert "\n" not in message and field in message and "expected" in message, message


def _sections() -> dict[str, type]:
    """Every config section by name: RunConfig's and those loaded on their own."""
    run = RunConfig()
    named = {
        f.name: type(getattr(run, f.name))
        for f in dataclasses.fields(run)
        if dataclasses.is_dataclass(getattr(run, f.name))
    }
    return {**named, **OUTSIDE_RUN}


def _float_fields(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if value_type(field_hint(cls, f.name)) is float]


@pytest.mark.parametrize("section", sorted(_sections()))
def test_nan_and_inf_are_refused_for_every_float_field(section):
    cls = _sections()[section]
    names = _float_fields(cls)
    assert names or section == "stats", section  # stats: tuples of floats only
    for name in names:
        for value in (math.nan, math.inf, -math.inf):
            with pytest.raises(ConfigError, match=f"{name}' = (nan|inf|-inf): expected"):
                _load(section, name, value)
    for f in dataclasses.fields(cls):  # tuples of floats: every element finite
        default = getattr(cls(), f.name)
        if isinstance(default, tuple) and default and isinstance(default[0], float):
            with pytest.raises(ConfigError, match=rf"{f.name}\[0\]' = nan"):
                _load(section, f.name, (math.nan, *default[1:]))


def _constraints(hint) -> tuple:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):  # X | None
        (hint,) = [a for a in typing.get_args(hint) if a is not type(None)]
    return typing.get_args(hint)[1:] if typing.get_origin(hint) is typing.Annotated else ()


def test_every_scalar_number_declares_its_range():
    """Ranges are declared beside each field: an int or float field without one is a defect
    (its unit and why are in the comment above it)."""
    from da2_tasks.config import Range

    for section, cls in _sections().items():
        for f in dataclasses.fields(cls):
            hint = field_hint(cls, f.name)
            if value_type(hint) in (int, float):
                assert any(isinstance(c, Range) for c in _constraints(hint)), (
                    f"{section}.{f.name} declares no Range"
                )


def test_field_comments_stand_above_their_fields():
    """Every field of every section has a comment block directly above it (unit, why) and no
    comment inside its statement: trailing comments are what the formatter wrapped into
    parenthesised values split mid-sentence."""
    import ast
    import io
    import tokenize

    from da2_tasks import config as module

    source = Path(module.__file__).read_text()
    lines = source.splitlines()
    comments = {
        t.start[0]
        for t in tokenize.generate_tokens(io.StringIO(source).readline)
        if t.type == tokenize.COMMENT
    }
    sections = {cls.__name__ for cls in _sections().values()} | {"RunConfig"}
    tree = ast.parse(source)
    for node in tree.body:
        if not (isinstance(node, ast.ClassDef) and node.name in sections):
            continue
        for statement in node.body:
            if not isinstance(statement, ast.AnnAssign):
                continue
            name = f"{node.name}.{statement.target.id}"
            inside = set(range(statement.lineno, statement.end_lineno + 1)) & comments
            assert not inside, f"{name}: comment inside the field's statement (put it above)"
            is_section = "default_factory" in lines[statement.lineno - 1]
            above = lines[statement.lineno - 2].strip()
            assert is_section or above.startswith("#"), f"{name}: no comment above the field"


def test_data_file_choices_are_the_shipped_files():
    from da2_tasks.grasps.gripper import GRIPPER_DIR
    from da2_tasks.reach.arms import ARMS_DIR

    # a gripper is a library name or any file: no closed set, the refusal lists the library
    assert choices(field_hint(SamplingConfig, "gripper")) is None
    with pytest.raises(ConfigError) as caught:
        load_config("tiny", sampling={"gripper": "no_such_gripper"})
    grippers = [p.stem for p in GRIPPER_DIR.glob("*.json")]
    assert len(grippers) >= 3 and all(repr(name) in str(caught.value) for name in grippers)
    setups = choices(field_hint(ReachConfig, "setup"))
    assert setups == tuple(sorted(p.stem for p in ARMS_DIR.glob("*.json"))) != ()


NON_FINITE_FILES = {
    "physics.mu = nan (TOML)": ("c.toml", "[physics]\nmu = nan\n", "physics.mu"),
    "payload_kg = inf (TOML)": ("c.toml", "[physics]\npayload_kg = inf\n", "physics.payload_kg"),
    "arm_margin_m = nan (JSON)": (
        "c.json",
        '{"reach": {"arm_margin_m": NaN}}',
        "reach.arm_margin_m",
    ),
    "lambda_eps = -inf (JSON)": ("c.json", '{"select": {"lambda_eps_m2": -Infinity}}', "select."),
    "solref [inf, 1] (TOML)": ("c.toml", "[physics]\nlift_weld_solref = [inf, 1]\n", "solref[0]"),
    "splits = nan (TOML)": ("c.toml", "[splits]\ntest_fraction = nan\n", "splits.test_fraction"),
}


@pytest.mark.parametrize("case", sorted(NON_FINITE_FILES))
def test_non_finite_values_in_config_files_are_refused(case, tmp_path):
    name, text, field = NON_FINITE_FILES[case]
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(field)):
        load_config("tiny", path)


def test_interop_config_files_are_validated(tmp_path):
    path = tmp_path / "interop.toml"
    path.write_text("[interop]\ndensity_kg_m3 = nan\n")
    with pytest.raises(ConfigError, match=r"interop\.density_kg_m3' = nan"):
        load_interop_config(path)
    path.write_text("[interop]\ndensity_kg_m3 = 500\n[sampling]\ntarget_grasps = 5\n")
    assert load_interop_config(path).density_kg_m3 == 500.0  # an int becomes a float
    path.write_text("[interop]\ndensity = 500\n")
    with pytest.raises(ConfigError, match=r"unknown config field 'interop\.density'"):
        load_interop_config(path)


def test_flags_not_given_set_nothing():
    """None at any depth of the keyword overrides is a flag not given, not a value."""
    assert load_config("tiny", physics={"mu": None}, limit=None) == load_config("tiny")
    assert load_train_config("tiny", epochs=None) == load_train_config("tiny")

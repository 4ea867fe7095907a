"""By-object splits (docs/spec.md §8) and the training-split normalisation of pair_scores."""

from __future__ import annotations

import shutil
from collections import Counter

import numpy as np
import pytest

from da2_tasks.config import SplitConfig
from da2_tasks.learning.splits import SplitError, make_split, split_counts


def _objects(n_categories=14, per_category=2):
    ids = [f"{c:02d}{k}{'f' * 13}" for c in range(n_categories) for k in range(per_category)]
    categories = [f"cat{c}" for c in range(n_categories) for _ in range(per_category)]
    return ids, categories


def test_split_is_disjoint_covering_and_spread_over_categories():
    ids, categories = _objects()
    split = make_split(ids, categories, SplitConfig())
    assert sorted(split.object_ids) == sorted(ids)  # covering, each object once
    assert len(set(split.object_ids)) == len(ids)
    counts = Counter(split.splits)
    assert (counts["train"], counts["val"], counts["test"]) == (20, 4, 4)
    held = [c for c, s in zip(split.categories, split.splits, strict=True) if s != "train"]
    assert len(set(held)) == len(held)  # 8 held-out objects from 8 different categories


def test_split_is_deterministic_order_free_and_seeded():
    ids, categories = _objects()
    first = make_split(ids, categories, SplitConfig(seed=3))
    order = np.random.default_rng(0).permutation(len(ids))
    again = make_split([ids[i] for i in order], [categories[i] for i in order], SplitConfig(seed=3))
    assert again == first
    other = make_split(ids, categories, SplitConfig(seed=4))
    assert other.splits != first.splits and other.split_hash != first.split_hash


def test_ineligible_objects_train_and_too_few_objects_fail():
    ids, categories = _objects(4, 2)
    eligible = [not i.startswith("00") for i in ids]  # category 0 has no usable scene
    split = make_split(
        ids, categories, SplitConfig(val_fraction=0.25, test_fraction=0.25), eligible
    )
    for object_id, name in zip(split.object_ids, split.splits, strict=True):
        if object_id.startswith("00"):
            assert name == "train"
    with pytest.raises(SplitError, match="at least one must train"):
        split_counts(2, SplitConfig())


def test_the_learn_preset_holds_out_enough_objects_none_sharing_a_training_seed():
    """Issue 20: ≥ 8 procedural objects per category, ≥ 3 scenes each, ≥ 24 test objects from
    ≥ 12 categories; a held-out object's generator (procedural.shape_rng) is no training one's."""
    from da2_tasks.config import load_config
    from da2_tasks.objects.procedural import CATEGORIES, object_name, shape_rng

    config = load_config("learn")
    assert config.builtin_per_category >= 8 and config.scenes.scenes_per_object >= 3
    made = [(c, k) for c in CATEGORIES for k in range(config.builtin_per_category)]
    names = [object_name(c, k) for c, k in made]
    split = make_split(names, [c for c, _ in made], config.splits)
    test = split.members("test")
    assert len(test) >= 24 and len({n.rsplit("_", 1)[0] for n in test}) >= 12
    of = dict(zip(names, made, strict=True))

    def streams(members):  # each object's first draws: its generator, whatever seeded it
        return {
            tuple(shape_rng(config.builtin_seed, *of[n]).integers(0, 2**63, 4)) for n in members
        }

    train = streams(split.members("train"))
    held = streams(test + split.members("val"))
    assert len(train) == len(split.members("train")) and len(held) == len(names) - len(train)
    assert not train & held


def test_pair_scores_thresholds_come_from_the_training_split(tiny_warehouse, tmp_path):
    from da2_tasks.store.queries import connect
    from flows.learning import update_splits

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    shutil.rmtree(root / "tables" / "splits")  # the dataset run's own split: start without one
    before = connect(root).sql("select distinct threshold_good from pair_scores").fetchall()
    result = update_splits(root, SplitConfig())
    assert result["written"] and sum(result["counts"].values()) == 6
    assert not update_splits(root, SplitConfig())["written"]  # unchanged: not rewritten
    con = connect(root)
    good, medium = con.sql(
        "select distinct threshold_good, threshold_medium from pair_scores"
    ).fetchall()[0]
    expected = con.sql(
        "select quantile_cont(score, 2.0 / 3), quantile_cont(score, 1.0 / 3) from pair_scores "
        "where object_id in (select object_id from splits where split = 'train')"
    ).fetchall()[0]
    assert (good, medium) == pytest.approx(expected)
    assert before[0][0] != pytest.approx(good)  # all objects vs training objects differ
    max_msv = con.sql(
        "select max(msv) from pairs where object_id in "
        "(select object_id from splits where split = 'train')"
    ).fetchall()[0][0]
    q_dex_max = con.sql(
        "select max(q_dex) from pair_scores where object_id in "
        "(select object_id from splits where split = 'train')"
    ).fetchall()[0][0]
    assert q_dex_max == pytest.approx(1.0) and max_msv > 0

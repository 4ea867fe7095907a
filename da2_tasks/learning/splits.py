"""By-object train / val / test splits (docs/spec.md §8): seeded, held-out objects spread over
categories.

A split is by object: every scene and pair of an object is in the object's split, so a test
score measures objects the model never saw. The held-out objects are drawn round-robin over
the categories (categories in a seeded random order, each category's objects in a seeded random
order; the first pass takes one object of each category, the next pass a second, …): the
first ``n_test`` objects of that sequence test, the next ``n_val`` validate, the rest train. So
held-out objects come from as many different categories as there are held-out objects (up to
the number of categories), and no category is held out twice before every category was once.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from da2_tasks.config import SplitConfig
from da2_tasks.rng import RngStream

KERNEL_VERSION = "splits-1"
SPLIT_NAMES = ("train", "val", "test")


class SplitError(ValueError):
    """Too few objects for the requested split."""


@dataclass(frozen=True)
class Split:
    """object_ids, categories, splits : (n,) lists aligned, sorted by object_id; split_hash : the
    split's identity (seed, fractions and the assignment)."""

    object_ids: tuple[str, ...]
    categories: tuple[str, ...]
    splits: tuple[str, ...]
    split_hash: str

    def members(self, name: str) -> list[str]:
        return [o for o, s in zip(self.object_ids, self.splits, strict=True) if s == name]


def split_counts(n: int, config: SplitConfig) -> tuple[int, int, int]:
    """(n_train, n_val, n_test): rounded fractions, ≥ 1 held out each when the fraction is > 0."""
    n_val = max(1, round(n * config.val_fraction)) if config.val_fraction > 0 else 0
    n_test = max(1, round(n * config.test_fraction)) if config.test_fraction > 0 else 0
    n_train = n - n_val - n_test
    if n_train < 1:
        raise SplitError(
            f"{n} 'ok' objects cannot be split into train/val/test with fractions "
            f"{config.val_fraction}/{config.test_fraction} held out (at least one must train)"
        )
    return n_train, n_val, n_test


def make_split(object_ids, categories, config: SplitConfig, eligible=None) -> Split:
    """Assign each object to 'train', 'val' or 'test' (deterministic for the inputs and seed;
    independent of their order).

    object_ids : (n,) str; categories : (n,) str, aligned
    eligible : (n,) bool or None — objects that may be held out (e.g. those with a usable scene
        pair: an object no scene can evaluate would only shrink the test set); the others
        train. None: every object. The counts are fractions of all n objects.
    """
    eligible = np.ones(len(object_ids), bool) if eligible is None else np.asarray(eligible, bool)
    if len(eligible) != len(object_ids):
        raise SplitError("eligible must align with object_ids")
    can_hold = {o for o, e in zip(object_ids, eligible, strict=True) if e}
    pairs = sorted(zip(object_ids, categories, strict=True))
    if len({o for o, _ in pairs}) != len(pairs):
        raise SplitError("object ids are not unique")
    _, n_val, n_test = split_counts(len(pairs), config)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, int(RngStream.SPLITS)]))
    by_category: dict[str, list[str]] = {}
    for object_id, category in pairs:
        if object_id in can_hold:
            by_category.setdefault(category, []).append(object_id)
    names = sorted(by_category)
    category_order = [names[i] for i in rng.permutation(len(names))]
    shuffled = {c: [by_category[c][i] for i in rng.permutation(len(by_category[c]))] for c in names}
    sequence = [
        shuffled[c][k]
        for k in range(max((len(v) for v in shuffled.values()), default=0))
        for c in category_order
        if k < len(shuffled[c])
    ]  # round-robin over categories
    assigned = {o: "test" for o in sequence[:n_test]}
    assigned |= {o: "val" for o in sequence[n_test : n_test + n_val]}
    object_list = [o for o, _ in pairs]
    split_list = [assigned.get(o, "train") for o in object_list]
    identity = json.dumps(
        [config.seed, config.val_fraction, config.test_fraction, object_list, split_list]
    )
    return Split(
        object_ids=tuple(object_list),
        categories=tuple(c for _, c in pairs),
        splits=tuple(split_list),
        split_hash=hashlib.sha256(identity.encode()).hexdigest()[:16],
    )

"""The payload AUC statistic: weighted Mann–Whitney against brute force, the bootstrap."""

from __future__ import annotations

import numpy as np

from da2_tasks.reports.physics import MEASURES, bootstrap_auc, weighted_auc


def brute_auc(values, positive, weights):
    pos, neg = np.flatnonzero(positive), np.flatnonzero(~positive)
    wins = (values[pos, None] > values[None, neg]) + 0.5 * (values[pos, None] == values[None, neg])
    pair_w = weights[pos, None] * weights[None, neg]
    return np.sum(wins * pair_w) / np.sum(pair_w)


def test_weighted_auc_matches_brute_force_with_ties(rng):
    values = rng.integers(0, 8, size=60).astype(float)  # many ties
    positive = rng.random(60) < 0.3
    weights = rng.integers(0, 4, size=(5, 60)).astype(float)
    ours = weighted_auc(values, positive, weights)
    theirs = [brute_auc(values, positive, w) for w in weights]
    np.testing.assert_allclose(ours, theirs, rtol=1e-12)
    # a perfect separator and its reverse
    assert weighted_auc(positive.astype(float), positive, np.ones((1, 60)))[0] == 1.0
    assert weighted_auc(-positive.astype(float), positive, np.ones((1, 60)))[0] == 0.0


def _table(rng, n_objects=8, per_object=40):
    table = []
    for k in range(n_objects):
        signal = rng.normal(size=per_object)
        ok = signal + rng.normal(scale=0.5, size=per_object) > 1.0
        for i in range(per_object):
            table.append(
                {
                    "object_id": f"obj{k}",
                    "q_for": float(signal[i]),  # informative
                    "msv": float(rng.normal()),  # noise
                    "q_tor": float(-signal[i]),  # inverted
                    "score": None if i == 0 else float(signal[i]),
                    "payload_ok": bool(ok[i]),
                }
            )
    return table


def test_bootstrap_is_seeded_and_brackets_the_estimate(rng):
    table = _table(rng)
    first = bootstrap_auc(table, n_boot=200, seed=3)
    assert [r.measure for r in first] == list(MEASURES)
    assert first == bootstrap_auc(table, n_boot=200, seed=3)
    assert first != bootstrap_auc(table, n_boot=200, seed=4)
    by = {r.measure: r for r in first}
    assert by["q_for"].auc > 0.8 and by["q_tor"].auc < 0.2 and 0.3 < by["msv"].auc < 0.7
    for row in first:
        assert row.lo <= row.auc <= row.hi
        assert row.n_objects == 8 and row.n_pos + row.n_neg == len(table)

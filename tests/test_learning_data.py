"""The loader (docs/spec.md §7) and the tie-order trap of the ranking SQL (docs/spec.md §8)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from da2_tasks.config import SplitConfig, load_train_config  # noqa: E402


@pytest.fixture(scope="module")
def crops_warehouse(tiny_warehouse, tmp_path_factory):
    """A copy of the tiny warehouse with splits and every scene's crops; (root, crops, samples)."""
    from flows import learning

    root = tmp_path_factory.mktemp("learning-data") / "wh"
    shutil.copytree(tiny_warehouse, root)
    learning.update_splits(root, SplitConfig())
    scenes = learning._scene_rows(root)
    crops = {
        s["scene_id"]: learning.scene_crops.fn(
            {k: s[k] for k in ("scene_id", "object_id", "points_path", "T_world_object")},
            str(root),
            0.003,
            "robotiq_2f85",
        )
        for s in scenes
    }
    from da2_tasks.store.warehouse import Warehouse

    on_disk = learning.CropsOnDisk(Warehouse(root), crops, keep=True)
    samples = learning.read_samples(Warehouse(root), on_disk, 20)
    return root, on_disk, samples


def _datasets(crops_warehouse, **overrides):
    from da2_tasks.learning.samples import datasets

    _, crops, samples = crops_warehouse
    config = load_train_config("tiny", points_per_gripper=32, **overrides)
    return datasets(samples, crops, config)


def test_samples_are_usable_pairs_with_dense_crops(crops_warehouse):
    from da2_tasks.store.queries import connect, run_query

    root, crops, samples = crops_warehouse
    con = connect(root)
    listed = run_query(con, "learning_samples").to_pylist()
    expected = con.sql(
        "select count(*) from scene_pairs sp join scenes s using (scene_id) "
        "where sp.usable and s.status = 'ok'"
    ).fetchall()[0][0]
    assert len(listed) == expected  # every object has a split in the tiny warehouse
    assert {r["split"] for r in listed} <= {"train", "val", "test"}
    assert all(r["label"] in (0, 1, 2) for r in listed)
    assert len(samples.label) > 100 and set(samples.split) <= {"train", "val", "test"}
    usable = connect(root).sql("select count(*) from scene_pairs where usable").fetchall()[0][0]
    assert len(samples.label) <= usable
    for k, scene_id in enumerate(samples.scene_ids):
        scene = crops[scene_id]
        rows = samples.pair_row[samples.scene == k]
        assert np.array_equal(scene.pair_id[rows], samples.pair_id[samples.scene == k])
        assert (scene.n_points_a[rows] >= 20).all() and (scene.n_points_b[rows] >= 20).all()
        # the voxel cloud is centred (canonical origin = mean of the visible points)
        assert np.abs(scene.points.mean(axis=0)).max() < 0.05


def test_batches_have_network_shapes_and_fixed_scale(crops_warehouse):
    from da2_tasks.learning.data import make_loader

    train = _datasets(crops_warehouse)["train"]
    batch = next(iter(make_loader(train, 16, 1, shuffle=True, drop_last=True)))
    assert batch["points_a"].shape == (16, 32, 3) and batch["points_a"].dtype == torch.float32
    assert batch["label"].shape == (16,) and batch["label"].dtype == torch.int64
    # fixed scale 1 / 0.5 m, never per sample: objects ≤ 1 m give |coordinates| ≤ ~2
    assert batch["points_a"].abs().max() < 2.5
    norms = batch["points_a"].norm(dim=2).amax(dim=1)
    assert not torch.allclose(norms, torch.ones_like(norms))


def test_yaw_keeps_heights_and_pair_distances(crops_warehouse):
    train = _datasets(crops_warehouse)["train"]
    plain = _datasets(crops_warehouse, augment_yaw=False)["train"]
    index = np.arange(8)
    a = train.batch(index, np.random.default_rng(1))
    b = plain.batch(index, np.random.default_rng(1))
    # the same crop draws, rotated about z: z unchanged, a→b distances unchanged
    assert torch.allclose(a["points_a"][..., 2], b["points_a"][..., 2], atol=1e-6)
    dist_a = (a["points_a"].mean(1) - a["points_b"].mean(1)).norm(dim=1)
    dist_b = (b["points_a"].mean(1) - b["points_b"].mean(1)).norm(dim=1)
    assert torch.allclose(dist_a, dist_b, atol=1e-5)
    assert not torch.allclose(a["points_a"], b["points_a"])


def test_loader_is_deterministic_for_a_seed_and_resamples_per_epoch(crops_warehouse):
    from da2_tasks.learning.data import make_loader

    def epoch(seed, number):
        train = _datasets(crops_warehouse, seed=seed)["train"]
        return [b for b in make_loader(train, 16, number, shuffle=True, drop_last=True)]

    first, again = epoch(0, 1), epoch(0, 1)
    assert len(first) == len(again) > 0
    for x, y in zip(first, again, strict=True):
        assert torch.equal(x["sample"], y["sample"]) and torch.equal(x["points_a"], y["points_a"])
    assert not torch.equal(first[0]["points_a"], epoch(0, 2)[0]["points_a"])
    assert not torch.equal(first[0]["points_a"], epoch(1, 1)[0]["points_a"])


def test_workers_draw_different_crops_and_repeat_for_a_seed(crops_warehouse):
    from torch.utils.data import DataLoader

    from da2_tasks.learning.data import collate_batch, seed_worker

    train = _datasets(crops_warehouse)["train"]

    def run():
        generator = torch.Generator().manual_seed(7)
        same = [list(range(8)), list(range(8))]  # one batch to each of two workers
        loader = DataLoader(
            train,
            batch_sampler=same,
            num_workers=2,
            worker_init_fn=seed_worker,
            generator=generator,
            collate_fn=collate_batch,
        )
        return list(loader)

    first = run()
    assert torch.equal(first[0]["sample"], first[1]["sample"])
    assert not torch.equal(first[0]["points_a"], first[1]["points_a"])  # workers differ
    second = run()
    for x, y in zip(first, second, strict=True):
        assert torch.equal(x["points_a"], y["points_a"])  # and repeat for the seed


def test_no_label_leak_through_tie_order(crops_warehouse):
    """All-equal P(good): the model's ranking must be as good as random, not pair_id order."""
    from da2_tasks.learning.samples import tie_break_keys
    from da2_tasks.store.queries import connect, run_query
    from da2_tasks.store.warehouse import Warehouse

    root, _, samples = crops_warehouse
    held = np.isin(samples.split, ["val", "test"])
    scene_ids = np.asarray(samples.scene_ids, dtype=object)[samples.scene[held]]
    n = int(held.sum())
    Warehouse(root).write(
        "predictions",
        "ties",
        {
            "model_id": ["ties"] * n,
            "scene_id": scene_ids.tolist(),
            "object_id": samples.object_id[held].tolist(),
            "pair_id": samples.pair_id[held].tolist(),
            "split": samples.split[held].tolist(),
            "p_bad": [1 / 3] * n,
            "p_medium": [1 / 3] * n,
            "p_good": [1 / 3] * n,
            "tie_break": tie_break_keys(0, scene_ids, samples.pair_id[held]).tolist(),
        },
    )
    con = connect(root)
    for split in ("val", "test"):
        ranked = run_query(con, "learning_ranking", model_id="ties", split=split, k=10).to_pylist()
        by_method = {(r["method"], r["scene_id"]): r for r in ranked}
        scenes = {r["scene_id"] for r in ranked}
        assert scenes
        for scene in scenes:
            model, random = by_method[("model", scene)], by_method[("random", scene)]
            assert model["top_k_precision"] == random["top_k_precision"]
            assert model["top1_good"] == random["top1_good"]
    # the trap is real: pair_id follows (tercile, ω), so its order carries the label
    correlation = con.sql(
        "select min(r) from (select corr(pair_id, omega) r from pairs group by object_id)"
    ).fetchall()[0][0]
    assert correlation > 0.5


def test_epoch_draw_holds_every_always_index_once_and_draws_the_rest():
    """``lifts_every_epoch``'s sampler: each epoch holds every ``always`` index and distinct
    others up to its size, seeded; the others change between epochs, the always ones never."""
    from da2_tasks.learning.data import EpochDraw

    always = np.array([3, 17, 17, 40, 99])  # repeated index: once

    def draw(seed, count=30, n=100):
        return list(EpochDraw(n, count, always, torch.Generator().manual_seed(seed)))

    first = draw(0)
    assert len(first) == len(set(first)) == 30
    assert {3, 17, 40, 99} <= set(first) and all(0 <= i < 100 for i in first)
    assert first == draw(0) and set(first) != set(draw(1))  # seeded; another epoch, other draw
    assert first[:4] != [3, 17, 40, 99]  # shuffled together, not always-first
    assert sorted(draw(0, count=2)) == [3, 17, 40, 99]  # more always than count: all of them
    assert sorted(draw(0, count=500)) == list(range(100))  # count beyond n: every sample once
    with pytest.raises(ValueError, match="outside"):
        EpochDraw(10, 5, np.array([10]), torch.Generator())


def test_training_epochs_hold_every_simulated_pair_with_lifts_every_epoch(crops_warehouse):
    """The training loader with ``lifts_every_epoch``: the samples flagged ``simulated`` are in
    every epoch of ``max_pairs_per_epoch`` pairs (here a few scene pairs stand in for them)."""
    from da2_tasks.learning.data import make_loader

    train = _datasets(crops_warehouse)["train"]
    flagged = np.arange(0, len(train), max(1, len(train) // 10))[:10]
    for epoch in (1, 2):
        loader = make_loader(train, 16, epoch, True, False, num_samples=64, always=flagged)
        seen = np.concatenate([b["sample"].numpy() for b in loader])
        assert len(seen) == len(set(seen.tolist())) == 64
        assert set(flagged.tolist()) <= set(seen.tolist())

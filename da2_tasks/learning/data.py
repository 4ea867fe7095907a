"""The point-cloud loader (docs/spec.md §7): (scene, pair) samples → two crops, two poses, labels.

Each scene's voxel cloud and crop index are built once (``features.build_scene_crops``, a
cached task per scene); this module only gathers: a sample's crops are drawn from the CSR
lists (``features.sample_crops``, vectorised over a batch), rotated by a random yaw about z
(training only; the same yaw for both grippers of a pair: it is a rotation of the scene) and
scaled by the fixed 1 / ``scale_m``; the two grippers' T_canonical_tcp turn with the same yaw
(the posed model's input). No KD-tree per sample.

Batches are fetched whole (``__getitems__``, which ``DataLoader`` calls with a batch of
indices), so the per-sample Python cost vanishes. Randomness: one numpy generator per process,
seeded from (seed, epoch) in the main process and, in a worker, from the worker's torch seed
(``seed_worker``; it derives from the loader's seeded ``generator``), so the samples are
deterministic for a seed and differ between workers and epochs.

torch is imported at this module's top: only learning code paths import it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler, SequentialSampler

from da2_tasks.learning import features


@dataclass(frozen=True)
class SampleSet:
    """Which (scene, pair) samples a dataset serves, and their labels.

    scene : (s,) int — index into the dataset's scene list; pair_row : (s,) int — row of the
    scene's ``SceneCrops.pair_id``; label : (s,) int64 (0 bad, 1 medium, 2 good)
    success : (s,) float — 1 / 0 where a simulated lift (or a failed exact check) decided
        whether the pair succeeds, NaN where unknown; None: unknown everywhere
    simulated : (s,) bool — where a simulated lift decided it; None: nowhere
    """

    scene: np.ndarray
    pair_row: np.ndarray
    label: np.ndarray
    success: np.ndarray | None = None
    simulated: np.ndarray | None = None


class PairDataset(Dataset):
    """Samples of pairs: ``points_a``, ``points_b`` (n, 3) float32 in the network frame,
    ``pose_a``, ``pose_b`` (4, 4) float32 T_canonical_tcp [m] (turned by the crops' yaw),
    ``label`` (int64), ``success`` (float32, NaN: unknown) and ``sample`` (its index).

    scenes : [SceneCrops]; samples : the (scene, pair row, label) triples served
    points_per_gripper : n; scale_m : fixed scale [m]; augment_yaw : random yaw per sample
    """

    def __init__(
        self,
        scenes: list[features.SceneCrops],
        samples: SampleSet,
        points_per_gripper: int,
        scale_m: float,
        augment_yaw: bool,
        seed: int,
    ):
        self.points_per_gripper = int(points_per_gripper)
        self.scale_m = float(scale_m)
        self.augment_yaw = bool(augment_yaw)
        self.seed = int(seed)
        # One cloud and one CSR index over every scene: global point and grasp-row numbers.
        point_base = np.cumsum([0] + [len(s.points) for s in scenes])
        row_base = np.cumsum([0] + [len(s.grasp_ids) for s in scenes])
        self.points = (
            np.concatenate([s.points for s in scenes]).astype(np.float32)
            if scenes
            else np.zeros((0, 3), np.float32)
        )  # (M, 3)
        index_base = np.cumsum([0] + [len(s.indices) for s in scenes])
        self.offsets = np.concatenate(
            [s.offsets[:-1] + index_base[k] for k, s in enumerate(scenes)] + [index_base[-1:]]
        ).astype(np.int64)  # (U + 1,)
        self.indices = (
            np.concatenate([s.indices + np.int32(point_base[k]) for k, s in enumerate(scenes)])
            if scenes
            else np.zeros(0, np.int32)
        )  # (K,) int32: global point numbers (< 2³¹)
        scene = np.asarray(samples.scene, dtype=np.int64)
        pair_row = np.asarray(samples.pair_row, dtype=np.int64)
        row_a = np.concatenate([s.row_a for s in scenes]) if scenes else np.zeros(0, np.int64)
        row_b = np.concatenate([s.row_b for s in scenes]) if scenes else np.zeros(0, np.int64)
        pair_base = np.cumsum([0] + [len(s.pair_id) for s in scenes])
        flat = pair_base[scene] + pair_row if len(scene) else np.zeros(0, np.int64)
        self.grasp_a = row_a[flat].astype(np.int64) + row_base[scene]  # (S,) global rows
        self.grasp_b = row_b[flat].astype(np.int64) + row_base[scene]
        self.poses = (
            np.concatenate([s.poses for s in scenes]) if scenes else np.zeros((0, 4, 4))
        )  # (U, 4, 4) T_canonical_tcp of the global grasp rows
        self.labels = np.asarray(samples.label, dtype=np.int64)
        self.success = (
            np.full(len(self.labels), np.nan, dtype=np.float32)
            if samples.success is None
            else np.asarray(samples.success, dtype=np.float32)
        )
        self.simulated = (
            np.zeros(len(self.labels), dtype=bool)
            if samples.simulated is None
            else np.asarray(samples.simulated, dtype=bool)
        )
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0]))

    def __len__(self) -> int:
        return len(self.labels)

    def set_epoch(self, epoch: int) -> None:
        """Reseed the main process's generator for an epoch (workers reseed in seed_worker)."""
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(epoch)]))

    def batch(self, sample: np.ndarray, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """A batch of samples (b,) → points_a, points_b (b, n, 3), pose_a, pose_b (b, 4, 4),
        label (b,), success (b,), sample (b,)."""
        sample = np.asarray(sample, dtype=np.int64)
        b, n = len(sample), self.points_per_gripper
        rows = np.concatenate([self.grasp_a[sample], self.grasp_b[sample]])  # (2b,)
        chosen = features.sample_crops(self.offsets, self.indices, rows, n, rng)  # (2b, n)
        points = self.points[chosen].reshape(2, b, n, 3)  # (2, b, n, 3) canonical [m]
        poses = self.poses[rows].reshape(2, b, 4, 4)  # (2, b, 4, 4) T_canonical_tcp
        if self.augment_yaw:
            rotation = features.yaw_rotations(rng, b)  # (b, 3, 3)
            points = np.einsum("bij,kbnj->kbni", rotation.astype(np.float32), points)
            turn = np.tile(np.eye(4), (b, 1, 1))
            turn[:, :3, :3] = rotation
            poses = np.einsum("bij,kbjl->kbil", turn, poses)  # same yaw for a and b
        points = features.network_points(points, self.scale_m)
        poses = poses.astype(np.float32)
        return {
            "points_a": torch.from_numpy(np.ascontiguousarray(points[0])),
            "points_b": torch.from_numpy(np.ascontiguousarray(points[1])),
            "pose_a": torch.from_numpy(np.ascontiguousarray(poses[0])),
            "pose_b": torch.from_numpy(np.ascontiguousarray(poses[1])),
            "label": torch.from_numpy(self.labels[sample]),
            "success": torch.from_numpy(self.success[sample]),
            "sample": torch.from_numpy(sample),
        }

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        return self.batch(np.asarray(indices), self.rng)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        one = self.batch(np.asarray([index]), self.rng)
        return {key: value[0] for key, value in one.items()}


def seed_worker(worker_id: int) -> None:
    """worker_init_fn: the worker's dataset generator from its torch seed (which the loader
    derives from its seeded generator and the worker id)."""
    info = torch.utils.data.get_worker_info()
    if info is None:  # not in a worker process: the dataset keeps its own generator
        return
    seed = torch.initial_seed() % 2**63
    dataset = info.dataset
    rng = np.random.default_rng(np.random.SeedSequence([seed, worker_id]))
    setattr(dataset, "rng", rng)  # noqa: B010  (our PairDataset in every worker)


def collate_batch(batch):
    """Batches come whole from ``__getitems__``; single samples (no batching) pass through."""
    if isinstance(batch, dict):
        return batch
    return torch.utils.data.default_collate(batch)


def make_loader(
    dataset: PairDataset,
    batch_size: int,
    epoch: int,
    shuffle: bool,
    drop_last: bool,
    num_workers: int = 0,
    num_samples: int | None = None,
    always: np.ndarray | None = None,
) -> DataLoader:
    """A DataLoader for one epoch: order and crops are deterministic for (dataset.seed, epoch).

    num_samples : with shuffle, draw this many distinct samples (an epoch of a bounded size)
    always : with shuffle and num_samples, sample indices drawn into every epoch, the rest of
        its num_samples a draw of the others (``EpochDraw``)
    """
    generator = torch.Generator()
    generator.manual_seed(
        int(np.random.SeedSequence([dataset.seed, epoch, 1]).generate_state(1)[0])
    )
    dataset.set_epoch(epoch)
    sampler: torch.utils.data.Sampler[int]
    if shuffle:
        count = None if not num_samples else min(int(num_samples), len(dataset))
        if count is not None and always is not None and len(always):
            sampler = EpochDraw(len(dataset), count, always, generator)
        else:
            sampler = RandomSampler(dataset, num_samples=count, generator=generator)
    else:
        sampler = SequentialSampler(dataset)
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        drop_last=drop_last,
        num_workers=num_workers,
        worker_init_fn=seed_worker if num_workers else None,
        generator=generator,
        collate_fn=collate_batch,
        persistent_workers=False,
    )


class EpochDraw(torch.utils.data.Sampler[int]):
    """An epoch of ``count`` distinct samples of ``n`` that holds every index of ``always`` (all of
    them, when they are more than ``count``) and a draw without replacement of the others for the
    rest, shuffled together; deterministic for the generator's state."""

    def __init__(self, n: int, count: int, always: np.ndarray, generator: torch.Generator):
        self.always = np.unique(np.asarray(always, dtype=np.int64))
        if len(self.always) and not (self.always[0] >= 0 and self.always[-1] < n):
            raise ValueError(f"always: indices outside 0..{n - 1}")
        self.others = np.setdiff1d(np.arange(n, dtype=np.int64), self.always)
        self.n_others = min(max(int(count) - len(self.always), 0), len(self.others))
        self.generator = generator

    def __len__(self) -> int:
        return len(self.always) + self.n_others

    def __iter__(self):
        drawn = torch.randperm(len(self.others), generator=self.generator)[: self.n_others]
        chosen = np.concatenate([self.always, self.others[drawn.numpy()]])
        order = torch.randperm(len(chosen), generator=self.generator).numpy()
        yield from chosen[order].tolist()

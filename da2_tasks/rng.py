"""Randomness (docs/spec.md §9): one generator per object and stage, independent of scheduling
order.

Each object's generator is ``default_rng(SeedSequence([seed, int(sha[:16], 16), stream]))``: the
global seed, the object's source hash and the stage's stream id. Separate streams mean that a
change in one stage (more sampling rounds, another pruning rank) never shifts the random numbers
of another. The stream ids are part of the data's identity: never renumber them.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class RngStream(IntEnum):
    """The stream id of each stage's object generator."""

    INGEST_SCALE = 0  # the longest side's draw s ~ U[0.6, 1.0] m
    SAMPLING = 1  # block antipodal sampling of single grasps
    PAIRS = 2  # pruning to at most 2001 pairs
    SCENES = 3  # scenes: scene k uses child k of this stream (placement, cameras, noise)
    SPLITS = 5  # by-object splits: one generator per run, SeedSequence([split seed, 5])
    LIFTS = 4  # the stratified sample of pairs simulated by da2 lift
    SAMPLING_B = 6  # sampling of arm B's grasps when it carries another gripper (mixed pairs)


def object_rng(seed: int, sha256: str, stream: RngStream) -> np.random.Generator:
    """The object's generator for one stage: independent of scheduling order and of other stages.

    seed : the run's global seed; sha256 : the object's source hash (hex); stream : the stage
    """
    return np.random.default_rng(np.random.SeedSequence([seed, int(sha256[:16], 16), int(stream)]))

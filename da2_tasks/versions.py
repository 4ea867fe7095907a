"""Which kernels each stage's output goes through: the one list behind cache keys and ``runs``.

Prefect's default cache policy hashes only a task's own source, not the kernels it calls; each
kernel module therefore declares a ``KERNEL_VERSION`` (bumped when its output changes), and a
stage's cache key holds the versions of every kernel its output depends on, in this order
(docs/spec.md §9). ``runs.code_version`` records them all.
"""

from __future__ import annotations

import importlib

# kernel name → module declaring its KERNEL_VERSION (imported lazily: no GL or torch needed)
KERNEL_MODULES: dict[str, str] = {
    "ingest": "da2_tasks.objects.ingest",
    "sampling": "da2_tasks.grasps.sampling",
    "pairing": "da2_tasks.grasps.pairing",
    "geometry": "da2_tasks.grasps.collision",
    "scenes": "da2_tasks.scenes.placement",  # placement, cameras and the per-scene composition
    "render": "da2_tasks.scenes.render",
    "crops": "da2_tasks.scenes.crops",
    "canonical": "da2_tasks.scenes.canonical",
    "features": "da2_tasks.learning.features",  # voxels, canonical frame, crops (numpy)
    "splits": "da2_tasks.learning.splits",
    "train": "da2_tasks.learning.train",  # models, loader, checkpoints, training loop (torch lazy)
    "physics": "da2_tasks.physics.payload",
    "lift": "da2_tasks.physics.lift",
}

# stage → the kernels its output depends on, in cache-key order
STAGE_KERNELS: dict[str, tuple[str, ...]] = {
    "ingest": ("ingest",),
    "sample": ("sampling",),
    "label": ("sampling", "pairing", "geometry"),
    "render": ("scenes", "render", "crops", "sampling", "pairing", "geometry"),
    "crops_learning": ("features", "crops"),
    "train": ("splits", "features", "crops", "train"),
    "physics": ("sampling", "pairing", "geometry", "physics"),
    "lift": ("sampling", "pairing", "geometry", "physics", "lift"),
}


def kernel_version(kernel: str) -> str:
    """The ``KERNEL_VERSION`` of one kernel module."""
    return str(importlib.import_module(KERNEL_MODULES[kernel]).KERNEL_VERSION)


def stage_versions(stage: str) -> tuple[str, ...]:
    """The kernel versions a stage's cache key holds, in order."""
    return tuple(kernel_version(kernel) for kernel in STAGE_KERNELS[stage])


def kernel_versions() -> dict[str, str]:
    """Every kernel's version (for ``runs.code_version`` and the manifest)."""
    return {kernel: kernel_version(kernel) for kernel in KERNEL_MODULES}


# Selection on a raw cloud and its closed-loop check (docs/spec.md §8).
KERNEL_MODULES["select_cloud"] = "da2_tasks.learning.cloud"
KERNEL_MODULES["select"] = "da2_tasks.learning.select"
KERNEL_MODULES["closed_loop"] = "da2_tasks.learning.closed_loop"
KERNEL_MODULES["cloud_lift"] = "da2_tasks.learning.cloud_lift"  # model_lift's, analytic_lift's
KERNEL_MODULES["freespace"] = "da2_tasks.learning.freespace"
KERNEL_MODULES["candidates"] = "da2_tasks.learning.candidates"
# the analytic-from-cloud reference of ``da2 evaluate``: selection's cloud scores on the crops
STAGE_KERNELS["analytic"] = ("select_cloud", "features", "crops")
STAGE_KERNELS["closed_loop"] = (
    "closed_loop",
    "select",
    "cloud_lift",
    "select_cloud",
    "render",
    "sampling",
    "geometry",
    "canonical",
    "freespace",
    "candidates",
    "physics",
    "lift",
)


# the dual-arm reachability stage (da2_tasks/reach): one kernel module; the arm setup file's
# hash enters its cache key separately (flows/reach.py)
KERNEL_MODULES["reach"] = "da2_tasks.reach.kernel"
STAGE_KERNELS["reach"] = ("reach",)
# cloud_pairs: selection's candidates on both cameras, labelled on the mesh, lifted (issue 20)
KERNEL_MODULES["cloud_pairs"] = "da2_tasks.learning.cloud_pairs"
# (not the cloud lift check: cloud_pairs ranks no candidate)
STAGE_KERNELS["cloud_pairs"] = (
    *(k for k in STAGE_KERNELS["closed_loop"] if k != "cloud_lift"),
    "features",
    "cloud_pairs",
)

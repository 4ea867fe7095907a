"""Checkpoints (docs/spec.md §8): weights + everything needed to use them on a new cloud.

A checkpoint file (``torch.save`` of plain containers, loadable with ``weights_only=True``)::

    {"format": "da2-checkpoint-1",
     "state_dict": {name: tensor},            the model's weights
     "meta": {...},                           CheckpointMeta as plain dicts/lists/numbers
     "optimizer_state": {...} | None,         for resuming a killed training run
     "epoch": int | None}                     epochs completed when it was written

The meta holds the model config, the label thresholds and the σ_m normaliser of the training
split (the labels the model learnt), the network-frame scale, the voxel size, the crop size and
the gripper: the selection pipeline must prepare a new cloud exactly as training did.

Loading refuses (CheckpointError, one line naming the file) a file that is no checkpoint, weights
that do not fit the stored model config, and non-finite numbers in the weights or the meta:
a NaN weight scores every pair NaN, which would otherwise be written as predictions.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from da2_tasks.learning.model import ModelConfig

CHECKPOINT_FORMAT = "da2-checkpoint-1"


UNSAFE_PAYLOAD = (
    "it holds Python objects besides tensors and plain containers: not loaded, since loading "
    "them can run code"
)


class CheckpointError(ValueError):
    """Not a usable checkpoint: unreadable, weights that do not fit its model config, or
    weights and meta numbers that are not finite."""


@dataclass(frozen=True)
class CheckpointMeta:
    """What a model was trained on and how its inputs were prepared."""

    model_id: str  # the training task's id (hash of split, shards, configs, seed, code)
    model_config: ModelConfig
    threshold_medium: float  # Q ≥ this is 'medium' (training split's class thresholds)
    threshold_good: float  # Q ≥ this is 'good'
    msv_max: float  # σ_m normaliser of Q_dex over the training split [m]
    scale_m: float  # network points = canonical points / scale_m (fixed, docs/spec.md §7) [m]
    voxel_size_m: float  # voxel grid of the clouds the model saw [m]
    points_per_gripper: int  # crop size per gripper
    gripper: str  # gripper file whose closing volume defines the crops
    split_hash: str  # hash of the splits table the model was trained on

    def to_dict(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        data["model_config"] = self.model_config.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CheckpointMeta:
        names = {f.name for f in dataclasses.fields(cls)}
        missing = names - set(data)
        if missing:
            raise ValueError(f"meta lacks {sorted(missing)}")
        values = {name: data[name] for name in names}
        values["model_config"] = ModelConfig.from_dict(dict(data["model_config"]))
        return cls(**values)


def save_checkpoint(path, model, meta: CheckpointMeta, optimizer_state=None, epoch=None) -> Path:
    """Write a checkpoint atomically (temp file in the same folder, then ``os.replace``)."""
    import torch

    from da2_tasks.store.files import atomic_write_bytes

    payload = {
        "format": CHECKPOINT_FORMAT,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "meta": meta.to_dict(),
        "optimizer_state": optimizer_state,
        "epoch": None if epoch is None else int(epoch),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    path = Path(path)
    atomic_write_bytes(buffer.getvalue(), path)
    return path


def read_checkpoint(path, device: str = "cpu") -> dict[str, Any]:
    """The raw payload (``weights_only=True``), its format checked; CheckpointError otherwise.
    A ``da2 export model`` folder (or its ``.safetensors`` file) is read by
    ``portable.read_portable``: the same payload from safetensors and JSON, no pickle."""
    import pickle

    import torch

    from da2_tasks.learning.portable import is_portable, read_portable

    path = Path(path)
    if is_portable(path):
        return read_portable(path, device)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        text = str(error).lower()
        if "weights_only" in text or "weights only" in text:  # torch's advice to load it
            first = UNSAFE_PAYLOAD  # unsafely ("weights_only=False") is not passed on
        raise CheckpointError(f"{path}: not a readable checkpoint ({first})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a da2 checkpoint (format {CHECKPOINT_FORMAT!r})")
    return payload


def checkpoint_meta(payload: dict[str, Any], path="checkpoint") -> CheckpointMeta:
    """The payload's CheckpointMeta; CheckpointError when it is missing, malformed or holds a
    non-finite number (a NaN threshold or σ_m normaliser makes every score NaN)."""
    try:
        meta = CheckpointMeta.from_dict(dict(payload["meta"]))
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: bad checkpoint meta ({error})") from None
    for f in dataclasses.fields(meta):
        value = getattr(meta, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise CheckpointError(f"{path}: bad checkpoint meta ({f.name} = {value})")
    return meta


def load_checkpoint(path, device: str = "cpu"):
    """(model in eval mode on ``device``, CheckpointMeta); CheckpointError when the weights do not
    match the stored model config (another architecture or widths) or the file is no checkpoint."""
    from da2_tasks.learning.model import build_model

    payload = read_checkpoint(path, device)
    meta = checkpoint_meta(payload, path)
    model = build_model(meta.model_config)
    load_weights(model, payload["state_dict"], meta.model_config, path)
    model.to(device)
    model.eval()
    return model, meta


def load_weights(model, state_dict: dict, config: ModelConfig, path="checkpoint") -> None:
    """``model.load_state_dict`` with a one-line CheckpointError on any key or shape mismatch,
    or on a weight (batch-norm statistics included) that is NaN or ±inf."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(expected))
    wrong = sorted(
        k
        for k in set(expected) & set(state_dict)
        if tuple(expected[k].shape) != tuple(state_dict[k].shape)
    )
    if missing or unexpected or wrong:
        first = (missing or unexpected or wrong)[0]
        raise CheckpointError(
            f"{path}: weights do not match the model config (kind {config.kind!r}, encoder "
            f"{list(config.encoder_widths)}, head {list(config.head_widths)}): {len(missing)} "
            f"missing, {len(unexpected)} unexpected, {len(wrong)} of another shape (first: {first})"
        )
    not_finite = non_finite_tensors(state_dict)
    if not_finite:
        raise CheckpointError(
            f"{path}: {len(not_finite)} weight tensors hold NaN or inf (first: {not_finite[0]}); "
            "the model would score every pair NaN — retrain it, or use another checkpoint"
        )
    model.load_state_dict(state_dict, strict=True)


def non_finite_tensors(state_dict: dict) -> list[str]:
    """Names of the floating-point tensors of ``state_dict`` holding NaN or ±inf, sorted."""
    import torch

    return sorted(
        name
        for name, tensor in state_dict.items()
        if torch.is_floating_point(tensor) and not bool(torch.isfinite(tensor).all())
    )

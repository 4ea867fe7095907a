"""Dual-PointNetGPD models (docs/spec.md §8, paper §IV-B): one interface, two ways to combine two
crops.

Every model maps the two grippers' crops of a pair to log-probabilities of the three classes
(0 bad, 1 medium, 2 good)::

    log_probs(points_a, points_b) -> (B, 3)   points_* : (B, n, 3) float32, network frame

The network frame is the canonical frame (origin = mean of the visible object points, z = table
normal) scaled by a fixed 1 / 0.5 m (``features.network_points``), never per sample.

- ``paper``: the union of both crops (2n points) in one PointNet — shared MLP 3→64→128→1024
  (1×1 convolutions, batch norm, ReLU), a global max over points, FC 1024→512→256→3 with
  dropout 0.3, no spatial transformer. The faithful baseline; it sees which points came from
  which gripper only through their positions.
- ``siamese`` (default): one shared PointNet encoder per gripper (3→64→128→512, global max),
  the symmetric fusion ``[f_a + f_b, |f_a − f_b|]`` and a head 1024→512→256→3. Swapping the
  arms swaps f_a and f_b, which leaves both halves of the fusion bit-identical, so the model is
  exactly swap-invariant; and N grasps are ranked with N encoder passes (``encode``) plus a cheap
  head over the pairs (``head_log_probs``).

torch is imported at this module's top: only learning code paths import it (``import
da2_tasks`` never does).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

MODEL_KINDS = ("paper", "siamese")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a Dual-PointNetGPD model (nanoGPT's GPTConfig style)."""

    kind: str = "siamese"  # 'siamese' (shared encoder per gripper) or 'paper' (union cloud)
    encoder_widths: tuple[int, ...] = (64, 128, 512)  # per-point MLP 3→...; the last is the
    #   feature width F (paper model: 1024, as PointNet)
    head_widths: tuple[int, ...] = (512, 256)  # hidden FC layers of the classifier head
    dropout: float = 0.3  # dropout after each hidden FC layer of the head (PointNetGPD: 0.3)
    n_classes: int = 3  # bad / medium / good (docs/spec.md §5)

    def __post_init__(self):
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"unknown model kind {self.kind!r}; choose one of {MODEL_KINDS}")
        if not self.encoder_widths or not self.head_widths:
            raise ValueError("encoder_widths and head_widths need at least one layer each")

    @property
    def feature_width(self) -> int:
        return int(self.encoder_widths[-1])

    @property
    def head_input_width(self) -> int:
        # siamese: [f_a + f_b, |f_a − f_b|]; paper: one global feature of the union cloud
        return 2 * self.feature_width if self.kind == "siamese" else self.feature_width

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, numbers, strings): what a checkpoint stores."""
        data = dataclasses.asdict(self)
        data["encoder_widths"] = list(self.encoder_widths)
        data["head_widths"] = list(self.head_widths)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config fields {sorted(unknown)}")
        values = dict(data)
        for name in ("encoder_widths", "head_widths"):
            if name in values:
                values[name] = tuple(int(w) for w in values[name])
        return cls(**values)


def paper_config(kind: str = "siamese") -> ModelConfig:
    """docs/spec.md §8's widths: paper 3→64→128→1024 / 1024→512→256→3; siamese 3→64→128→512 /
    1024→512→256→3."""
    if kind == "paper":
        return ModelConfig(kind="paper", encoder_widths=(64, 128, 1024), head_widths=(512, 256))
    return ModelConfig(kind=kind, encoder_widths=(64, 128, 512), head_widths=(512, 256))


def tiny_config(kind: str = "siamese") -> ModelConfig:
    """CPU widths: siamese 3→32→64→128 / 256→128→64→3 (~53 k parameters)."""
    return ModelConfig(kind=kind, encoder_widths=(32, 64, 128), head_widths=(128, 64))


class PointEncoder(nn.Module):
    """PointNet without transformers: shared per-point MLP (1×1 conv, BN, ReLU), global max."""

    def __init__(self, widths: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c_out in widths:
            layers += [nn.Conv1d(c_in, c_out, 1), nn.BatchNorm1d(c_out), nn.ReLU()]
            c_in = c_out
        self.mlp = nn.Sequential(*layers)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = points.transpose(1, 2)  # (B, 3, n)
        x = self.mlp(x)  # (B, F, n)
        return torch.amax(x, dim=2)  # (B, F): global max over points (any n)


class Head(nn.Module):
    """FC layers (Linear, BN, ReLU, dropout) then a linear layer to the class logits."""

    def __init__(self, c_in: int, widths: tuple[int, ...], dropout: float, n_classes: int):
        super().__init__()
        layers: list[nn.Module] = []
        for c_out in widths:
            layers += [nn.Linear(c_in, c_out), nn.BatchNorm1d(c_out), nn.ReLU()]
            layers.append(nn.Dropout(dropout))
            c_in = c_out
        layers.append(nn.Linear(c_in, n_classes))
        self.layers = nn.Sequential(*layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.layers(features)  # (B, n_classes) logits


class PaperModel(nn.Module):
    """``paper``: one PointNet over the union of both crops (2n points)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = PointEncoder(config.encoder_widths)
        self.head = Head(
            config.head_input_width, config.head_widths, config.dropout, config.n_classes
        )

    def log_probs(self, points_a: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
        union = torch.cat([points_a, points_b], dim=1)  # (B, 2n, 3)
        features = self.encoder(union)  # (B, F)
        return F.log_softmax(self.head(features), dim=1)  # (B, 3)

    def forward(self, points_a: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
        return self.log_probs(points_a, points_b)


class SiameseModel(nn.Module):
    """``siamese``: a shared encoder per gripper, symmetric fusion, a classifier head."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = PointEncoder(config.encoder_widths)
        self.head = Head(
            config.head_input_width, config.head_widths, config.dropout, config.n_classes
        )

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """(B, n, 3) → (B, F): one gripper's crop feature."""
        return self.encoder(points)

    def head_log_probs(self, f_a: torch.Tensor, f_b: torch.Tensor) -> torch.Tensor:
        """(B, F), (B, F) → (B, 3); symmetric in (f_a, f_b) bit for bit."""
        fused = torch.cat([f_a + f_b, torch.abs(f_a - f_b)], dim=1)  # (B, 2F)
        return F.log_softmax(self.head(fused), dim=1)  # (B, 3)

    def log_probs(self, points_a: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
        # Two encoder calls of identical shapes (not one call on the concatenation), so that a
        # swap runs the very same computations and the output is exactly swap-invariant.
        return self.head_log_probs(self.encode(points_a), self.encode(points_b))

    def forward(self, points_a: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
        return self.log_probs(points_a, points_b)


def build_model(config: ModelConfig) -> nn.Module:
    """The model a config describes (fresh weights from torch's current generator)."""
    if config.kind == "paper":
        return PaperModel(config)
    return SiameseModel(config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

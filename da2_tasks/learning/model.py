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
- ``posed``: the siamese encoder over each crop **in its own TCP frame** (the crop turned and
  moved with its gripper, so it shows what the fingers and palm face, whatever the yaw), plus a
  pose token per gripper (TCP position / ``scale_m``, closing axis, approach, canonical frame)
  through a small MLP, and a pair token of swap-safe pair geometry (``pair_features``: the
  grippers' distance, the grasp line's tilt, its midpoint and its closest point to the visible
  centroid — the lever arm a lift depends on — and the axes' alignments). Fusion
  ``[g_a + g_b, |g_a − g_b|, h(pair)]`` with g = [crop feature, pose token]: exactly
  swap-invariant as siamese. The head has four outputs: the three class logits and the logit of
  P(success) (a lift of the pair holds: collision-free ∧ force closure ∧ lifted).

Every model takes ``(points_a, points_b, pose_a, pose_b)``; paper and siamese ignore the poses
(T_canonical_tcp [m], (B, 4, 4)), posed needs them. ``outputs`` gives the class log-probabilities
and the success logit (None for a model without a success head); ``ranking_scores`` what
selection ranks by: P(success) for posed, P(good) otherwise.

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

MODEL_KINDS = ("paper", "siamese", "posed")
POSE_FEATURES = 9  # per gripper: TCP position / scale_m, closing axis x, approach z
PAIR_FEATURES = 11  # pair_features: distance, tilt, midpoint (3), closest point (3), 3 alignments


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a Dual-PointNetGPD model (nanoGPT's GPTConfig style)."""

    kind: str = "siamese"  # 'siamese' (shared encoder per gripper), 'paper' (union cloud) or
    #   'posed' (siamese over TCP-frame crops, with pose and pair tokens and a success output)
    encoder_widths: tuple[int, ...] = (64, 128, 512)  # per-point MLP 3→...; the last is the
    #   feature width F (paper model: 1024, as PointNet)
    head_widths: tuple[int, ...] = (512, 256)  # hidden FC layers of the classifier head
    dropout: float = 0.3  # dropout after each hidden FC layer of the head (PointNetGPD: 0.3)
    n_classes: int = 3  # bad / medium / good (docs/spec.md §5)
    pose_widths: tuple[int, ...] = ()  # posed: MLP of each gripper's pose token 9→...
    pair_widths: tuple[int, ...] = ()  # posed: MLP of the pair token 11→...
    scale_m: float = 0.5  # posed: TCP positions are divided by this [m] (the points' scale)

    def __post_init__(self):
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"unknown model kind {self.kind!r}; choose one of {MODEL_KINDS}")
        if not self.encoder_widths or not self.head_widths:
            raise ValueError("encoder_widths and head_widths need at least one layer each")
        if self.kind == "posed" and not (self.pose_widths and self.pair_widths):
            raise ValueError("a posed model needs pose_widths and pair_widths")
        if not self.scale_m > 0:
            raise ValueError(f"scale_m must be > 0, got {self.scale_m}")

    @property
    def feature_width(self) -> int:
        return int(self.encoder_widths[-1])

    @property
    def head_input_width(self) -> int:
        # siamese: [f_a + f_b, |f_a − f_b|]; paper: one global feature of the union cloud;
        # posed: [g_a + g_b, |g_a − g_b|, h(pair)] with g = [crop feature, pose token]
        if self.kind == "posed":
            return 2 * (self.feature_width + self.pose_widths[-1]) + self.pair_widths[-1]
        return 2 * self.feature_width if self.kind == "siamese" else self.feature_width

    @property
    def has_success(self) -> bool:
        """Whether the model predicts P(success) (a fourth output)."""
        return self.kind == "posed"

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, numbers, strings): what a checkpoint stores. A siamese or paper
        model's dict is that of the versions before ``posed`` (no pose fields), so their
        checkpoints and exports are unchanged."""
        data = dataclasses.asdict(self)
        for name in WIDTH_FIELDS:
            data[name] = list(getattr(self, name))
        if self.kind != "posed":
            for name in POSED_FIELDS:
                del data[name]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config fields {sorted(unknown)}")
        values = dict(data)
        for name in WIDTH_FIELDS:
            if name in values:
                values[name] = tuple(int(w) for w in values[name])
        return cls(**values)


WIDTH_FIELDS = ("encoder_widths", "head_widths", "pose_widths", "pair_widths")
POSED_FIELDS = ("pose_widths", "pair_widths", "scale_m")  # only a posed model's dict has them


def paper_config(kind: str = "siamese") -> ModelConfig:
    """docs/spec.md §8's widths: paper 3→64→128→1024 / 1024→512→256→3; siamese 3→64→128→512 /
    1024→512→256→3; posed the siamese widths with pose 9→64→128 and pair 11→64→128 tokens,
    head 1408→512→256→4."""
    if kind == "paper":
        return ModelConfig(kind="paper", encoder_widths=(64, 128, 1024), head_widths=(512, 256))
    if kind == "posed":
        return ModelConfig(
            kind="posed",
            encoder_widths=(64, 128, 512),
            head_widths=(512, 256),
            pose_widths=(64, 128),
            pair_widths=(64, 128),
        )
    return ModelConfig(kind=kind, encoder_widths=(64, 128, 512), head_widths=(512, 256))


def tiny_config(kind: str = "siamese") -> ModelConfig:
    """CPU widths: siamese 3→32→64→128 / 256→128→64→3 (~53 k parameters); posed the same
    encoder, pose 9→32→64 and pair 11→32→64 tokens, head 448→128→64→4."""
    if kind == "posed":
        return ModelConfig(
            kind="posed",
            encoder_widths=(32, 64, 128),
            head_widths=(128, 64),
            pose_widths=(32, 64),
            pair_widths=(32, 64),
        )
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

    def outputs(self, points_a, points_b, pose_a=None, pose_b=None):
        """(B, 3) class log-probabilities and None (no success output); poses unused."""
        union = torch.cat([points_a, points_b], dim=1)  # (B, 2n, 3)
        features = self.encoder(union)  # (B, F)
        return F.log_softmax(self.head(features), dim=1), None  # (B, 3)

    def log_probs(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.outputs(points_a, points_b, pose_a, pose_b)[0]

    def forward(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.log_probs(points_a, points_b, pose_a, pose_b)


class SiameseModel(nn.Module):
    """``siamese``: a shared encoder per gripper, symmetric fusion, a classifier head."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = PointEncoder(config.encoder_widths)
        self.head = Head(
            config.head_input_width, config.head_widths, config.dropout, config.n_classes
        )

    def encode(self, points: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n, 3) → (B, F): one gripper's crop feature (the pose is unused)."""
        return self.encoder(points)

    def head_outputs(self, f_a, f_b, pose_a=None, pose_b=None):
        """(B, F), (B, F) → ((B, 3) log-probabilities, None); symmetric in (f_a, f_b) bit for
        bit."""
        fused = torch.cat([f_a + f_b, torch.abs(f_a - f_b)], dim=1)  # (B, 2F)
        return F.log_softmax(self.head(fused), dim=1), None  # (B, 3)

    def head_log_probs(self, f_a: torch.Tensor, f_b: torch.Tensor) -> torch.Tensor:
        return self.head_outputs(f_a, f_b)[0]

    def outputs(self, points_a, points_b, pose_a=None, pose_b=None):
        # Two encoder calls of identical shapes (not one call on the concatenation), so that a
        # swap runs the very same computations and the output is exactly swap-invariant.
        return self.head_outputs(self.encode(points_a), self.encode(points_b))

    def log_probs(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.outputs(points_a, points_b)[0]

    def forward(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.log_probs(points_a, points_b)


class TokenMLP(nn.Module):
    """A few numbers → a feature: Linear and ReLU layers."""

    def __init__(self, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        for c_out in widths:
            layers += [nn.Linear(c_in, c_out), nn.ReLU()]
            c_in = c_out
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def tcp_crop(points: torch.Tensor, pose: torch.Tensor, scale_m: float) -> torch.Tensor:
    """(B, n, 3) network-frame points → the same points in their gripper's TCP frame (still
    divided by ``scale_m``): ``R^T (p − t / scale_m)``; pose (B, 4, 4) T_canonical_tcp [m]."""
    rotation = pose[:, :3, :3]
    origin = pose[:, :3, 3] / scale_m
    return torch.bmm(points - origin[:, None, :], rotation)


def pose_token(pose: torch.Tensor, scale_m: float) -> torch.Tensor:
    """(B, 4, 4) T_canonical_tcp [m] → (B, 9): TCP position / scale_m, closing axis, approach."""
    return torch.cat([pose[:, :3, 3] / scale_m, pose[:, :3, 0], pose[:, :3, 2]], dim=1)


def pair_features(pose_a: torch.Tensor, pose_b: torch.Tensor, scale_m: float) -> torch.Tensor:
    """(B, 11) swap-safe geometry of a pair (bit-identical when a and b are swapped): the TCPs'
    distance / scale_m; the grasp line's tilt |u_z|; its midpoint / scale_m (3); the point of the
    line closest to the canonical origin (the visible centroid, where the centre of mass is
    guessed) / scale_m (3): the lever arm of the weight about the grasp line; |x_a · x_b|, z_a ·
    z_b and (x_a · u)² + (x_b · u)² (closing axes against each other, approaches, closing axes
    against the line)."""
    t_a, t_b = pose_a[:, :3, 3] / scale_m, pose_b[:, :3, 3] / scale_m
    d = t_a - t_b  # swapped: exactly −d
    distance = torch.sqrt((d * d).sum(dim=1, keepdim=True))  # (B, 1), identical under swap
    u = d / distance.clamp_min(1e-9)  # swapped: exactly −u
    midpoint = (t_a + t_b) * 0.5
    closest = midpoint - (midpoint * u).sum(dim=1, keepdim=True) * u  # even in u
    x_a, x_b = pose_a[:, :3, 0], pose_b[:, :3, 0]
    z_a, z_b = pose_a[:, :3, 2], pose_b[:, :3, 2]
    along = (x_a * u).sum(dim=1, keepdim=True) ** 2 + (x_b * u).sum(dim=1, keepdim=True) ** 2
    return torch.cat(
        [
            distance,
            torch.abs(u[:, 2:3]),
            midpoint,
            closest,
            torch.abs((x_a * x_b).sum(dim=1, keepdim=True)),
            (z_a * z_b).sum(dim=1, keepdim=True),
            along,
        ],
        dim=1,
    )


class PosedModel(nn.Module):
    """``posed``: TCP-frame crops, pose and pair tokens, class and success outputs (module
    docstring)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = PointEncoder(config.encoder_widths)
        self.pose = TokenMLP(POSE_FEATURES, config.pose_widths)
        self.pair = TokenMLP(PAIR_FEATURES, config.pair_widths)
        self.head = Head(
            config.head_input_width, config.head_widths, config.dropout, config.n_classes + 1
        )

    def encode(self, points: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n, 3) network-frame crop and (B, 4, 4) pose → (B, F + P): one gripper's feature."""
        if pose is None:
            raise ValueError("a posed model needs the grippers' poses")
        scale = self.config.scale_m
        crop = self.encoder(tcp_crop(points, pose, scale))
        return torch.cat([crop, self.pose(pose_token(pose, scale))], dim=1)

    def head_outputs(self, g_a, g_b, pose_a=None, pose_b=None):
        """Per-gripper features and poses → ((B, 3) log-probabilities, (B,) success logit);
        symmetric in (a, b) bit for bit."""
        if pose_a is None or pose_b is None:
            raise ValueError("a posed model needs the grippers' poses")
        pair = self.pair(pair_features(pose_a, pose_b, self.config.scale_m))
        fused = torch.cat([g_a + g_b, torch.abs(g_a - g_b), pair], dim=1)
        logits = self.head(fused)  # (B, 4)
        n = self.config.n_classes
        return F.log_softmax(logits[:, :n], dim=1), logits[:, n]

    def outputs(self, points_a, points_b, pose_a=None, pose_b=None):
        # separate encoder calls of identical shapes, as siamese: exactly swap-invariant
        return self.head_outputs(
            self.encode(points_a, pose_a), self.encode(points_b, pose_b), pose_a, pose_b
        )

    def log_probs(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.outputs(points_a, points_b, pose_a, pose_b)[0]

    def forward(self, points_a, points_b, pose_a=None, pose_b=None) -> torch.Tensor:
        return self.log_probs(points_a, points_b, pose_a, pose_b)


def ranking_scores(log_probs: torch.Tensor, success_logit: torch.Tensor | None) -> torch.Tensor:
    """What selection ranks a pair by: P(success) when the model predicts it, else P(good)."""
    if success_logit is not None:
        return torch.sigmoid(success_logit)
    return log_probs[:, 2].exp()


def build_model(config: ModelConfig) -> nn.Module:
    """The model a config describes (fresh weights from torch's current generator)."""
    if config.kind == "paper":
        return PaperModel(config)
    if config.kind == "posed":
        return PosedModel(config)
    return SiameseModel(config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

"""Training Dual-PointNetGPD (docs/spec.md §8): class-weighted NLL, Adam, a checkpoint every epoch.

A model with a success output (``posed``) also learns P(success) where a sample's success is
known (a simulated lift, or a failed exact check): the loss is the class NLL plus
``success_weight`` × the binary cross-entropy over those samples only (a masked loss: the
unknown lifts add nothing), and the epoch kept is the one of the best validation average
precision of success (balanced accuracy where no validation sample has a success label).

``fit`` runs the epochs from the last checkpoint in its folder (a killed run resumes there),
writes ``last.pt`` atomically after every epoch (weights, optimizer, epoch, meta) and reports
each epoch's train and validation metrics to a callback (the flow writes them into
``train_epochs`` and prints a progress line). The learning rate halves every
``lr_halving_epochs`` (a function of the epoch, so a resumed run continues the schedule).

torch is imported inside the functions: importing this module (for its KERNEL_VERSION) is free.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from da2_tasks.config import TrainConfig

KERNEL_VERSION = "train-3"  # covers model.py, data.py, checkpoint.py and this training loop
LAST_CHECKPOINT = "last.pt"
BEST_CHECKPOINT = "best.pt"  # the epoch of the best validation selection_score so far
FINAL_CHECKPOINT = "model.pt"
CLASS_NAMES = ("bad", "medium", "good")


@dataclass(frozen=True)
class EpochMetrics:
    """One pass's metrics. recall : (3,) with NaN for a class absent from the pass;
    success_ap : average precision of P(success) over the samples whose success is known (NaN
    without a success output or such samples)."""

    loss: float
    accuracy: float
    balanced_accuracy: float
    recall: tuple[float, float, float]
    n_pairs: int
    seconds: float
    success_ap: float = float("nan")

    @property
    def selection_score(self) -> float:
        """What model selection maximises: success AP where known, else balanced accuracy."""
        return self.success_ap if np.isfinite(self.success_ap) else self.balanced_accuracy


def average_precision(scores: np.ndarray, truth: np.ndarray, tie_break: np.ndarray) -> float:
    """Average precision of ranking ``scores`` descending (ties by ``tie_break``, never by
    index): the mean over the positives of the precision at each one's rank; NaN without a
    positive."""
    truth = np.asarray(truth, dtype=bool)
    if not truth.any():
        return float("nan")
    order = np.lexsort((tie_break, -np.asarray(scores, dtype=np.float64)))
    hits = truth[order]
    ranks = np.flatnonzero(hits) + 1.0
    return float(np.mean(np.arange(1, len(ranks) + 1) / ranks))


def confusion_matrix(truth: np.ndarray, predicted: np.ndarray, n_classes: int = 3) -> np.ndarray:
    """(n_classes, n_classes) int64 counts; rows = truth, columns = prediction."""
    flat = np.asarray(truth, np.int64) * n_classes + np.asarray(predicted, np.int64)
    return np.bincount(flat, minlength=n_classes * n_classes).reshape(n_classes, n_classes)


def metrics_from_confusion(
    confusion: np.ndarray, loss: float, seconds: float, success_ap: float = float("nan")
) -> EpochMetrics:
    support = confusion.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(support > 0, np.diag(confusion) / np.maximum(support, 1), np.nan)
    total = int(confusion.sum())
    return EpochMetrics(
        loss=float(loss),
        accuracy=float(np.trace(confusion) / total) if total else float("nan"),
        balanced_accuracy=float(np.nanmean(recall)) if np.isfinite(recall).any() else float("nan"),
        recall=(float(recall[0]), float(recall[1]), float(recall[2])),
        n_pairs=total,
        seconds=float(seconds),
        success_ap=float(success_ap),
    )


def class_weights(labels: np.ndarray, n_classes: int = 3) -> np.ndarray:
    """(n_classes,) float32: N / (n_classes · n_c) from the training split's counts (a class
    with no sample gets weight 0)."""
    counts = np.bincount(np.asarray(labels, np.int64), minlength=n_classes).astype(np.float64)
    weights = np.where(counts > 0, counts.sum() / (n_classes * np.maximum(counts, 1)), 0.0)
    return weights.astype(np.float32)


def learning_rate(config: TrainConfig, epoch: int) -> float:
    """The rate of 1-based ``epoch``: halved every ``lr_halving_epochs`` (paper §V)."""
    return config.lr * 0.5 ** ((epoch - 1) // max(1, config.lr_halving_epochs))


def resolve_device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def device_problem(name: str) -> str | None:
    """Why torch cannot train on the device ``name`` of TrainConfig.device here, or None.

    'cuda' needs a CUDA build of torch and a visible GPU; without them torch fails deep in the
    first ``.to(device)``. Checked before anything is written."""
    import torch

    if name != "cuda" or torch.cuda.is_available():
        return None
    if torch.version.cuda is None:
        return f"this torch {torch.__version__} is a CPU-only build (use --device cpu or auto)"
    return "torch sees no CUDA GPU on this machine (use --device cpu or auto)"


def device_label(device: str) -> str:
    import torch

    if device.startswith("cuda"):
        return f"cuda: {torch.cuda.get_device_name(0)}"
    return "cpu"


def setup_torch(threads: int, seed: int) -> None:
    """Intra-op threads (0: torch's default) and the seed of the weights' initialisation."""
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)


def batch_outputs(model, batch: dict, device: str):
    """A model's (log-probabilities (b, 3), success logit (b,) or None) on a loader batch."""
    return model.outputs(
        batch["points_a"].to(device),
        batch["points_b"].to(device),
        batch["pose_a"].to(device),
        batch["pose_b"].to(device),
    )


def predict_probabilities(model, loader, device: str) -> np.ndarray:
    """(S, 4) float64 class probabilities P(bad, medium, good) and P(success) (NaN without a
    success output) of a loader's samples, in its order (eval mode)."""
    import torch

    model.eval()
    parts = []
    with torch.no_grad():
        for batch in loader:
            log_probs, success = batch_outputs(model, batch, device)
            p_success = (
                torch.full((len(log_probs), 1), float("nan"))
                if success is None
                else torch.sigmoid(success).cpu()[:, None]
            )
            parts.append(
                torch.cat([log_probs.exp().cpu(), p_success], dim=1).numpy().astype(np.float64)
            )
    return np.concatenate(parts) if parts else np.zeros((0, 4))


def batch_loss(log_probs, success_logit, batch: dict, weight, success_weight: float, device):
    """The training loss of a batch: class-weighted NLL (mean), plus ``success_weight`` × the
    mean binary cross-entropy of the success logit over the samples whose success is known."""
    from torch.nn import functional as F

    label = batch["label"].to(device)
    loss = F.nll_loss(log_probs, label, weight=weight)
    if success_logit is not None and success_weight > 0:
        target = batch["success"].to(device)
        known = target.isfinite()
        if bool(known.any()):
            loss = loss + success_weight * F.binary_cross_entropy_with_logits(
                success_logit[known], target[known]
            )
    return loss


def evaluate_pass(
    model, loader, weights, device: str, success_weight: float = 1.0
) -> tuple[EpochMetrics, np.ndarray]:
    """Loss and metrics of one pass without gradients; also the (S, 4) probabilities (the
    three classes and success) in the loader's order."""
    import torch

    started = time.perf_counter()
    model.eval()
    weight = torch.as_tensor(weights, device=device)
    confusion = np.zeros((3, 3), np.int64)
    loss_sum, weight_sum, probabilities, truth = 0.0, 0.0, [], []
    with torch.no_grad():
        for batch in loader:
            log_probs, success = batch_outputs(model, batch, device)
            label = batch["label"].to(device)
            batch_weight = float(weight[label].sum())
            loss = batch_loss(log_probs, success, batch, weight, success_weight, device)
            loss_sum += float(loss) * batch_weight
            weight_sum += batch_weight
            confusion += confusion_matrix(label.cpu().numpy(), log_probs.argmax(1).cpu().numpy())
            p_success = (
                torch.full((len(label), 1), float("nan"))
                if success is None
                else torch.sigmoid(success).cpu()[:, None]
            )
            probabilities.append(torch.cat([log_probs.exp().cpu(), p_success], dim=1).numpy())
            truth.append(batch["success"].numpy())
    loss = loss_sum / weight_sum if weight_sum else float("nan")
    stacked = np.concatenate(probabilities) if probabilities else np.zeros((0, 4))
    known_truth = np.concatenate(truth) if truth else np.zeros(0)
    known = np.isfinite(known_truth) & np.isfinite(stacked[:, 3])
    ap = average_precision(
        stacked[known, 3], known_truth[known] > 0.5, np.arange(int(known.sum()))
    )  # tie-break: the loader's order (a seeded shuffle of no meaning) — scores rarely tie
    seconds = time.perf_counter() - started
    return metrics_from_confusion(confusion, loss, seconds, ap), stacked


def fit(
    model,
    make_train_loader: Callable[[int], Iterable[dict]],
    val_loader,
    config: TrainConfig,
    weights: np.ndarray,
    folder: Path,
    meta,
    device: str,
    on_epoch: Callable[[int, float, EpochMetrics, EpochMetrics], None],
    best_score: float = float("-inf"),
) -> int:
    """Train ``model`` for ``config.epochs`` epochs, resuming from ``folder/last.pt``.

    make_train_loader : epoch (1-based) → that epoch's training DataLoader
    on_epoch : called after each epoch with (epoch, lr, train metrics, val metrics)
    best_score : the best validation ``selection_score`` of the epochs already run (resuming);
        ``best.pt`` is rewritten whenever an epoch beats it (model selection on validation)
    Returns the epoch it resumed after (0 for a fresh run).
    """
    import torch

    from da2_tasks.learning.checkpoint import load_weights, read_checkpoint, save_checkpoint

    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    start = 0
    last = folder / LAST_CHECKPOINT
    if last.exists():
        payload = read_checkpoint(last, device)
        load_weights(model, payload["state_dict"], meta.model_config, last)
        if payload.get("optimizer_state") is not None:
            optimizer.load_state_dict(payload["optimizer_state"])
        start = int(payload.get("epoch") or 0)
    weight = torch.as_tensor(weights, device=device)
    for epoch in range(start + 1, config.epochs + 1):
        lr = learning_rate(config, epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr
        model.train()
        started = time.perf_counter()
        confusion = np.zeros((3, 3), np.int64)
        loss_sum, weight_sum = 0.0, 0.0
        for batch in make_train_loader(epoch):
            label = batch["label"].to(device)
            optimizer.zero_grad(set_to_none=True)
            log_probs, success = batch_outputs(model, batch, device)
            loss = batch_loss(log_probs, success, batch, weight, config.success_weight, device)
            loss.backward()
            optimizer.step()
            batch_weight = float(weight[label].sum())
            loss_sum += float(loss.detach()) * batch_weight
            weight_sum += batch_weight
            confusion += confusion_matrix(
                label.cpu().numpy(), log_probs.detach().argmax(1).cpu().numpy()
            )
        mean_loss = loss_sum / weight_sum if weight_sum else float("nan")
        train_metrics = metrics_from_confusion(confusion, mean_loss, time.perf_counter() - started)
        val_metrics, _ = evaluate_pass(model, val_loader, weights, device, config.success_weight)
        on_epoch(epoch, lr, train_metrics, val_metrics)  # rows first: a kill before the
        score = val_metrics.selection_score  # save reruns the epoch
        if (np.isfinite(score) and score > best_score) or not (folder / BEST_CHECKPOINT).exists():
            best_score = score if np.isfinite(score) else best_score
            save_checkpoint(folder / BEST_CHECKPOINT, model, meta, None, epoch)
        save_checkpoint(last, model, meta, optimizer.state_dict(), epoch)
    return start


@dataclass(frozen=True)
class Trained:
    """What ``train_and_select`` did: the model chosen and how it was trained."""

    best_epoch: int  # the epoch model.pt holds (best validation selection_score)
    resumed: int  # the epoch it resumed after (0: a fresh run)
    n_parameters: int
    n_train: int  # training pairs
    n_val: int  # validation pairs
    device: str  # device_label of where it trained


def epoch_rows(
    model_id: str, epoch: int, lr: float, train: EpochMetrics, val: EpochMetrics
) -> list[dict]:
    """The two ``train_epochs`` rows of one epoch (train, val)."""
    return [
        {
            "model_id": model_id,
            "epoch": epoch,
            "split": split,
            "loss": m.loss,
            "accuracy": m.accuracy,
            "balanced_accuracy": m.balanced_accuracy,
            "recall_bad": m.recall[0],
            "recall_medium": m.recall[1],
            "recall_good": m.recall[2],
            "success_ap": m.success_ap if np.isfinite(m.success_ap) else None,
            "lr": lr,
            "seconds": m.seconds,
            "n_pairs": m.n_pairs,
        }
        for split, m in (("train", train), ("val", val))
    ]


def train_and_select(
    datasets: dict,
    config: TrainConfig,
    meta,
    folder: Path,
    rows: list[dict],
    on_rows: Callable[[list[dict]], None],
    say: Callable[[str], None],
) -> Trained:
    """Train a model (``fit``, resuming from ``folder/last.pt``), then write ``folder/model.pt``:
    the epoch of the best validation ``selection_score`` (model selection on the validation
    split; the test split stays untouched).

    datasets : {'train', 'val', ...} ``PairDataset``s (``samples.datasets``)
    meta : the model's ``CheckpointMeta`` (its model config builds the model)
    rows : the ``train_epochs`` rows already written (a resumed run keeps them)
    on_rows : given every ``train_epochs`` row so far after each epoch (to write them)
    say : one progress line at a time
    """
    from da2_tasks.learning.checkpoint import load_weights, read_checkpoint, save_checkpoint
    from da2_tasks.learning.data import make_loader
    from da2_tasks.learning.model import build_model, count_parameters

    setup_torch(config.threads, config.seed)
    model = build_model(meta.model_config)
    device = resolve_device(config.device)
    weights = class_weights(datasets["train"].labels)
    rows = list(rows)
    n_train = len(datasets["train"])
    per_epoch = min(config.max_pairs_per_epoch or n_train, n_train)
    say(
        f"  training {meta.model_config.kind} ({config.widths}, "
        f"{count_parameters(model):,} parameters) on {device}: {n_train} train pairs "
        f"({per_epoch} per epoch), {len(datasets['val'])} val pairs, class weights "
        f"{np.round(weights, 3).tolist()}"
    )

    # the samples in every epoch (lifts_every_epoch): found once, not per epoch
    always = np.flatnonzero(datasets["train"].simulated) if config.lifts_every_epoch else None

    def loader(epoch: int):
        return make_loader(
            datasets["train"],
            config.batch_size,
            epoch,
            shuffle=True,
            drop_last=True,
            num_workers=config.num_workers,
            num_samples=config.max_pairs_per_epoch or None,
            always=always,
        )

    val_loader = make_loader(
        datasets["val"], config.eval_batch_size, 0, shuffle=False, drop_last=False
    )

    def on_epoch(epoch: int, lr: float, train: EpochMetrics, val: EpochMetrics) -> None:
        rows[:] = [r for r in rows if r["epoch"] < epoch] + epoch_rows(
            meta.model_id, epoch, lr, train, val
        )
        on_rows(rows)
        say(
            f"  epoch {epoch:>3}/{config.epochs}  lr {lr:.2e}  train loss "
            f"{train.loss:.3f} acc {train.accuracy:.3f} bal "
            f"{train.balanced_accuracy:.3f}  |  val loss {val.loss:.3f} acc "
            f"{val.accuracy:.3f} bal {val.balanced_accuracy:.3f}"
            + (f" success AP {val.success_ap:.3f}" if np.isfinite(val.success_ap) else "")
            + f"  ({train.seconds + val.seconds:.1f} s)"
        )

    best = max(
        (_row_selection_score(r) for r in rows if r["split"] == "val"), default=float("-inf")
    )
    resumed = fit(model, loader, val_loader, config, weights, folder, meta, device, on_epoch, best)
    if resumed:
        say(f"  resumed after epoch {resumed} from {folder / LAST_CHECKPOINT}")
    best_path = folder / BEST_CHECKPOINT
    best_path = best_path if best_path.exists() else folder / LAST_CHECKPOINT
    chosen = read_checkpoint(best_path, device)
    load_weights(model, chosen["state_dict"], meta.model_config, best_path)
    best_epoch = int(chosen["epoch"])
    save_checkpoint(folder / FINAL_CHECKPOINT, model, meta, None, best_epoch)
    chosen_by = "success AP" if np.isfinite(_best_ap(rows)) else "balanced accuracy"
    say(f"  model = epoch {best_epoch} (best validation {chosen_by})")
    return Trained(
        best_epoch=best_epoch,
        resumed=resumed,
        n_parameters=count_parameters(model),
        n_train=n_train,
        n_val=len(datasets["val"]),
        device=device_label(device),
    )


def _row_selection_score(row: dict) -> float:
    ap = row.get("success_ap")
    return float(ap) if ap is not None and np.isfinite(ap) else float(row["balanced_accuracy"])


def _best_ap(rows: list[dict]) -> float:
    aps = [r.get("success_ap") for r in rows if r["split"] == "val"]
    return max((float(a) for a in aps if a is not None and np.isfinite(a)), default=float("nan"))


def model_config_for(config: TrainConfig):
    """The network of a training config: its widths' preset, with the config's dropout (and,
    for posed, its scale)."""
    import dataclasses

    from da2_tasks.learning.model import paper_config, tiny_config

    base = tiny_config(config.model) if config.widths == "tiny" else paper_config(config.model)
    if base.kind == "posed":
        base = dataclasses.replace(base, scale_m=config.scale_m)
    return dataclasses.replace(base, dropout=config.dropout)

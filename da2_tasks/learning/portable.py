"""Portable weights (``da2 export model``): a model folder other code loads without unpickling
anything — the weights as safetensors, everything needed to prepare an input as JSON, and a
model card.

Layout of ``da2 export model [--checkpoint FILE] DIR``::

    DIR/model.safetensors   the model's state_dict (safetensors: a JSON header and raw tensors;
                            reading it executes no code)
    DIR/config.json         architecture (ModelConfig), input (frame, points per gripper, scale,
                            voxel size, gripper), labels (class thresholds, σ_m normaliser) and
                            provenance (model id, split hash, epoch, the weights' SHA-256)
    DIR/README.md           the model card: what it predicts from what, how to load it, and the
                            evaluation numbers of the committed SQL (``da2 evaluate``)

``da2 select``, ``da2 evaluate`` and ``load_checkpoint`` take the folder (or its
``model.safetensors``) wherever they take a checkpoint file: ``read_portable`` returns the same
payload ``checkpoint.read_checkpoint`` does, built from safetensors and JSON only, after checking
the weights' SHA-256 against config.json.

torch and safetensors are imported inside the functions: the constants here are free to import.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

PORTABLE_FORMAT = "da2-portable-model-1"
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
CARD_FILE = "README.md"
CLASS_NAMES = ("bad", "medium", "good")
INPUT_FRAME = (
    "canonical frame: origin at the mean of the visible object points, z along the table normal "
    "(up), x arbitrary about z; coordinates divided by scale_m (fixed, never per sample)"
)
CROP = (
    "per gripper, the voxelised object points (voxel_size_m grid, in the canonical frame) inside "
    "the gripper's closing box (TCP frame), resampled to points_per_gripper points: without "
    "replacement when there are enough, else every point once and the rest drawn again"
)


INTERFACES = {
    "paper": "log_probs(points_a, points_b) -> (B, 3) log-probabilities of bad, medium, good; "
    "points_* (B, n, 3) float32 in the input frame",
    "posed": "outputs(points_a, points_b, pose_a, pose_b) -> ((B, 3) log-probabilities of bad, "
    "medium, good; (B,) logit of P(success): the pair's lift holds); points_* (B, n, 3) float32 "
    "in the input frame, pose_* (B, 4, 4) float32 T_canonical_tcp [m]; selection ranks by "
    "sigmoid(logit)",
}
INTERFACES["siamese"] = INTERFACES["paper"]


def weights_file(path: Path) -> Path:
    """A model folder's weights file; any other path unchanged."""
    path = Path(path)
    return path / WEIGHTS_FILE if path.is_dir() else path


def is_portable(path: Path) -> bool:
    """Whether ``path`` names a portable model: its folder or its ``.safetensors`` file."""
    path = Path(path)
    return path.is_dir() or path.suffix == ".safetensors"


def portable_config(
    meta, epoch: int | None, n_parameters: int, weights_sha256: str
) -> dict[str, Any]:
    """config.json's content from a CheckpointMeta (``meta_from_config`` inverts it)."""
    return {
        "format": PORTABLE_FORMAT,
        "architecture": {
            **meta.model_config.to_dict(),
            "n_parameters": int(n_parameters),
            "interface": INTERFACES[meta.model_config.kind],
        },
        "input": {
            "frame": INPUT_FRAME,
            "crop": CROP,
            "points_per_gripper": int(meta.points_per_gripper),
            "scale_m": float(meta.scale_m),
            "voxel_size_m": float(meta.voxel_size_m),
            "gripper": meta.gripper,
        },
        "labels": {
            "classes": list(CLASS_NAMES),
            "threshold_medium": float(meta.threshold_medium),
            "threshold_good": float(meta.threshold_good),
            "msv_max": float(meta.msv_max),
            "score": "Q = alpha (1 - omega) + beta sigma_m / msv_max + gamma_w cos(theta_G); "
            "bad Q < threshold_medium <= medium < threshold_good <= good",
        },
        "provenance": {
            "model_id": meta.model_id,
            "split_hash": meta.split_hash,
            "epoch": None if epoch is None else int(epoch),
            "weights_sha256": weights_sha256,
        },
    }


def meta_from_config(config: dict[str, Any], path: Path):
    """The CheckpointMeta a config.json describes; CheckpointError naming what is wrong."""
    from da2_tasks.learning.checkpoint import CheckpointError, CheckpointMeta
    from da2_tasks.learning.model import ModelConfig

    if not isinstance(config, dict) or config.get("format") != PORTABLE_FORMAT:
        raise CheckpointError(f"{path}: not a da2 model config (format {PORTABLE_FORMAT!r})")
    try:
        architecture = {
            k: v
            for k, v in config["architecture"].items()
            if k not in ("n_parameters", "interface")
        }
        inputs, labels = config["input"], config["labels"]
        return CheckpointMeta(
            model_id=str(config["provenance"]["model_id"]),
            model_config=ModelConfig.from_dict(architecture),
            threshold_medium=float(labels["threshold_medium"]),
            threshold_good=float(labels["threshold_good"]),
            msv_max=float(labels["msv_max"]),
            scale_m=float(inputs["scale_m"]),
            voxel_size_m=float(inputs["voxel_size_m"]),
            points_per_gripper=int(inputs["points_per_gripper"]),
            gripper=str(inputs["gripper"]),
            split_hash=str(config["provenance"]["split_hash"]),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise CheckpointError(
            f"{path}: bad model config ({type(error).__name__}: {error})"
        ) from None


def read_portable(path: Path, device: str = "cpu") -> dict[str, Any]:
    """The payload of ``checkpoint.read_checkpoint`` from a model folder (or its weights file):
    safetensors and JSON only, never pickle. CheckpointError when a file is missing or
    unreadable, the config is not ours, or the weights differ from the SHA-256 config.json
    records."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from da2_tasks.learning.checkpoint import CHECKPOINT_FORMAT, CheckpointError

    weights = weights_file(path)
    config_path = weights.parent / CONFIG_FILE
    for needed in (weights, config_path):
        if not needed.is_file():
            raise CheckpointError(f"{needed}: missing (a `da2 export model` folder holds it)")
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{config_path}: not JSON ({error})") from None
    meta = meta_from_config(config, config_path)
    recorded = config["provenance"].get("weights_sha256")
    if recorded != hashlib.sha256(weights.read_bytes()).hexdigest():
        raise CheckpointError(f"{weights}: SHA-256 differs from {CONFIG_FILE} (damaged or edited)")
    try:
        state_dict = load_file(weights, device=device)
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{weights}: not readable safetensors ({error})") from None
    return {
        "format": CHECKPOINT_FORMAT,
        "state_dict": state_dict,
        "meta": meta.to_dict(),
        "optimizer_state": None,
        "epoch": config["provenance"].get("epoch"),
    }


def export_model(
    checkpoint: Path,
    out_dir: Path,
    evaluation: str | None = None,
    source: Path | None = None,
    overwrite: bool = False,
) -> dict:
    """Write the portable folder of ``checkpoint`` (a checkpoint file or a model folder) into
    ``out_dir`` (module docstring), whole or not at all as every export
    (``interop.staging.staged_folder``); returns config.json's content.

    evaluation : the evaluation summary for the card (``reports.learning.evaluation_report``'s
        text), or None when the model has no predictions
    source : the warehouse the model comes from (never written into), or None
    overwrite : replace ``out_dir`` when it holds files, once the new folder is complete
    Raises CheckpointError for an unusable checkpoint, staging.FolderRefused when ``out_dir``
    cannot take the export (nothing is written then).
    """
    from safetensors.torch import save_file

    from da2_tasks.interop.staging import staged_folder
    from da2_tasks.learning.checkpoint import checkpoint_meta, load_weights, read_checkpoint
    from da2_tasks.learning.model import build_model, count_parameters

    payload = read_checkpoint(checkpoint)
    meta = checkpoint_meta(payload, checkpoint)
    model = build_model(meta.model_config)
    load_weights(model, payload["state_dict"], meta.model_config, checkpoint)  # checks shapes
    tensors = {k: v.detach().cpu().contiguous() for k, v in payload["state_dict"].items()}
    with staged_folder(Path(out_dir), source, overwrite) as staging:
        weights = staging / WEIGHTS_FILE
        save_file(tensors, str(weights), metadata={"format": "pt", "da2": PORTABLE_FORMAT})
        digest = hashlib.sha256(weights.read_bytes()).hexdigest()
        config = portable_config(meta, payload.get("epoch"), count_parameters(model), digest)
        (staging / CONFIG_FILE).write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
        (staging / CARD_FILE).write_text(model_card(config, evaluation))
        for path in staging.iterdir():
            path.chmod(0o644)
    return config


def model_card(config: dict[str, Any], evaluation: str | None) -> str:
    """The model card (Markdown with the Hub's YAML front matter) of a config.json."""
    arch, inputs, labels = config["architecture"], config["input"], config["labels"]
    provenance = config["provenance"]
    widths = f"encoder 3→{'→'.join(map(str, arch['encoder_widths']))}, head "
    widths += f"{'→'.join(map(str, arch['head_widths']))}→{arch['n_classes']}"
    lines = [
        "---",
        'library_name: "pytorch"',
        'license: "mit"',
        "tags:",
        *(f'- "{t}"' for t in ("robotics", "grasping", "dual-arm", "point-cloud", "pointnet")),
        "---",
        "",
        f"# Dual-PointNetGPD `{provenance['model_id']}`",
        "",
        "Classifies a dual-arm grasp pair as bad, medium or good from the object points inside "
        "each gripper's closing volume (docs/learning.md of da2, after DA², Zhai et al., RA-L "
        "2022).",
        "",
        f"- Architecture: `{arch['kind']}` ({widths}, dropout {arch['dropout']}; "
        f"{arch['n_parameters']:,} parameters). {arch['interface']}.",
        f"- Input: {inputs['points_per_gripper']} points per gripper, {inputs['crop']}. Frame: "
        f"{inputs['frame']}; scale_m = {inputs['scale_m']} m, voxel_size_m = "
        f"{inputs['voxel_size_m']} m, gripper `{inputs['gripper']}`.",
        f"- Labels: {labels['score']}; threshold_medium = {labels['threshold_medium']:.6g}, "
        f"threshold_good = {labels['threshold_good']:.6g}, msv_max = {labels['msv_max']:.6g} m "
        "(all from the training split).",
        f"- Trained on split `{provenance['split_hash']}`, epoch {provenance['epoch']} (the best "
        "validation balanced accuracy).",
        "",
        "## Load it",
        "",
        "```python",
        "from da2_tasks.learning.checkpoint import load_checkpoint",
        'model, meta = load_checkpoint("path/to/this/folder")  # safetensors + JSON, no pickle',
        "```",
        "",
        "Without da2: `safetensors.torch.load_file('model.safetensors')` gives the state_dict of "
        "the architecture `config.json` describes; `da2 select --checkpoint DIR` and `da2 "
        "evaluate --checkpoint DIR` take the folder.",
        "",
        "## Evaluation",
        "",
    ]
    if evaluation:
        lines += [
            "From the committed SQL over the predictions on the validation and test objects "
            "(`da2 evaluate`; means over scenes, 95 % bootstrap intervals over objects):",
            "",
            "```text",
            evaluation.strip(),
            "```",
        ]
    else:
        lines.append("Not evaluated: the warehouse held no predictions of this model.")
    lines.append("")
    return "\n".join(lines)

"""A PyTorch ``Dataset`` over an export, for other training code: no warehouse, no Prefect, no CLI.

``ExportPairDataset(folder, split)`` reads a ``da2 export --format parquet`` or ``--format hf``
folder and serves the samples the training stage trains on (docs/learning.md): every usable
(scene, pair) of the split's scenes whose voxel crops both hold ≥ ``min_points`` points, with

    points_a, points_b : (n, 3) float32 — the two grippers' crops in the network frame
    pose_a, pose_b     : (4, 4) float32 — the two grippers' T_canonical_tcp [m] (the crops'
                         canonical frame before scaling; turned by the same yaw as the crops)
    label              : int64 — 0 bad, 1 medium, 2 good (pair_scores.label)
    success            : float32 — NaN (an export holds no lift of a scene pair)
    sample             : int64 — the sample's index (``scene_ids``, ``pair_ids``, ``scores``)

The samples come from the committed ``learning_samples`` query, run by DuckDB over the export's
files; each scene's cloud is voxelised and cropped by ``features.build_scene_crops`` and batches
are drawn by ``data.PairDataset`` — the very kernels of ``da2 train``, so the crops and labels are
the ones it trains on. Batches come whole (``__getitems__``): use ``data.make_loader`` (or a
``DataLoader`` with ``collate_fn=data.collate_batch``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from da2_tasks.learning import features
from da2_tasks.learning.data import PairDataset, SampleSet

# The tables the samples and crops are read from, by the name the committed SQL uses.
TABLES = ("scenes", "scene_pairs", "splits", "grasps", "pair_scores")
# Their config names in an hf export (data/<config>/).
HF_CONFIGS = {
    "scenes": "scenes",
    "scene_pairs": "scene_pairs",
    "splits": "splits",
    "grasps": "grasps",
    "pair_scores": "pairs",
}
SPLIT_NAMES = {"train": "train", "val": "val", "validation": "val", "test": "test"}


def export_files(folder: Path, split: str) -> tuple[dict[str, list[Path]], str | None]:
    """The Parquet files of ``TABLES`` in an export (split: 'train', 'val' or 'test'), and the
    gripper its latest run used (None when it does not say). An hf export's files are those of
    ``split`` only (none when the split has no rows); a parquet export has one file per table.
    ValueError (InteropError) when ``folder`` is neither."""
    from da2_tasks.interop import hf, parquet
    from da2_tasks.interop.common import InteropError

    folder = Path(folder)
    try:
        layout = json.loads((folder / "manifest.json").read_text()).get("format")
    except (OSError, json.JSONDecodeError, AttributeError) as error:
        raise InteropError(
            f"{folder}: not a da2 export (no readable manifest.json: {error})"
        ) from None
    if layout == hf.LAYOUT:
        manifest = hf.read_manifest(folder)
        hub = hf.HUB_SPLITS[split]
        files = {  # a split without rows has no file (and scenes may have none)
            name: [
                folder / f
                for f in manifest["configs"][config]["splits"].get(hub, {}).get("files", [])
            ]
            for name, config in HF_CONFIGS.items()
        }
        return files, manifest.get("gripper")
    manifest = parquet.read_manifest(folder)
    entries = {**manifest["tables"], **manifest["views"]}
    files = {name: [folder / entries[name]["file"]] for name in TABLES}
    runs = _latest_run_config(folder / manifest["tables"]["runs"]["file"])
    return files, runs.get("sampling", {}).get("gripper")


def _latest_run_config(path: Path) -> dict:
    import pyarrow.parquet as pq

    runs = pq.read_table(path, columns=["finished_at", "config_json"]).to_pylist()
    latest = max(runs, key=lambda r: r["finished_at"], default=None)
    return json.loads(latest["config_json"]) if latest else {}


class ExportPairDataset(PairDataset):
    """The training samples of one split of an export (module docstring).

    folder : a ``da2 export --format parquet`` or ``hf`` folder
    split : 'train', 'val' (or 'validation') or 'test'
    points_per_gripper, voxel_size_m, scale_m, min_points : as ``TrainConfig``'s (defaults: the
        tiny training preset's); a checkpoint's meta gives the values a model was trained with
    augment_yaw : a random yaw about z per sample (default: in the training split only)
    seed : crops and yaws are deterministic for (seed, epoch); ``set_epoch`` moves on
    gripper : gripper file whose closing box defines the crops (default: the export's)
    """

    def __init__(
        self,
        folder: str | Path,
        split: str = "train",
        points_per_gripper: int = 128,
        voxel_size_m: float = 0.003,
        scale_m: float = 0.5,
        min_points: int = 20,
        augment_yaw: bool | None = None,
        seed: int = 0,
        gripper: str | None = None,
    ):
        import duckdb

        from da2_tasks.config import SamplingConfig
        from da2_tasks.grasps.gripper import load_gripper
        from da2_tasks.store.queries import run_query
        from schemas import SCHEMAS, VIEW_SCHEMAS

        if split not in SPLIT_NAMES:
            raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLIT_NAMES)}")
        self.folder = Path(folder)
        self.split = SPLIT_NAMES[split]
        files, export_gripper = export_files(self.folder, self.split)
        self.gripper = gripper or export_gripper or SamplingConfig().gripper
        con = duckdb.connect()
        for name, paths in files.items():
            relation = (
                con.read_parquet([str(p) for p in paths])
                if paths
                else con.from_arrow({**SCHEMAS, **VIEW_SCHEMAS}[name].empty_table())
            )
            relation.create_view(name)
        samples = run_query(con, "learning_samples").to_pydict()  # (scene_id, pair_id) order
        keep = np.asarray(samples["split"], dtype=object) == self.split
        scene_of = np.asarray(samples["scene_id"], dtype=object)[keep]
        self.scene_ids = tuple(sorted(set(scene_of.tolist())))
        scenes = [  # per scene (tens); each vectorised over its grasps
            _scene_crops(con, self.folder, scene_id, load_gripper(self.gripper), voxel_size_m)
            for scene_id in self.scene_ids
        ]
        con.close()
        scene = np.searchsorted(np.asarray(self.scene_ids, dtype=object), scene_of)
        pair_id = np.asarray(samples["pair_id"], dtype=np.int64)[keep]
        pair_row, dense = _pair_rows(scenes, scene, pair_id, min_points)
        self.pair_ids = pair_id[dense]
        self.object_ids = np.asarray(samples["object_id"], dtype=object)[keep][dense]
        self.scores = np.asarray(samples["score"], dtype=np.float64)[keep][dense]
        label = np.asarray(samples["label"], dtype=np.int64)[keep][dense]
        self.sample_scene = scene[dense]
        super().__init__(
            scenes,
            SampleSet(scene[dense], pair_row[dense], label),
            points_per_gripper,
            scale_m,
            augment_yaw=self.split == "train" if augment_yaw is None else bool(augment_yaw),
            seed=seed,
        )


def _scene_crops(con, folder: Path, scene_id: str, gripper, voxel_size_m: float):
    """A scene's SceneCrops (``features.build_scene_crops``; its ``poses`` are the cropped
    grasps' T_canonical_tcp)."""
    from da2_tasks.store.warehouse import fixed_width

    (object_id, points_path, world_object), *_ = con.execute(
        "select object_id, points_path, T_world_object from scenes where scene_id = ?", [scene_id]
    ).fetchall()
    grasps = con.sql(
        "select grasp_id, pose from grasps where object_id = ? order by grasp_id",
        params=[object_id],
    ).to_arrow_table()
    usable = con.execute(
        "select sp.pair_id, p.grasp_a, p.grasp_b from scene_pairs sp join pair_scores p "
        "using (object_id, pair_id) where sp.scene_id = ? and sp.usable order by sp.pair_id",
        [scene_id],
    ).fetchnumpy()
    ids = grasps.column("grasp_id").to_numpy().astype(np.int64)
    poses = np.zeros((int(ids.max()) + 1 if len(ids) else 0, 4, 4))
    poses[ids] = fixed_width(grasps, "pose", 16).reshape(-1, 4, 4)
    world_object = np.asarray(world_object, dtype=np.float64).reshape(4, 4)
    with np.load(folder / points_path) as data:
        points_world = data["points"]
    return features.build_scene_crops(
        points_world,
        world_object,
        poses,
        usable["pair_id"].astype(np.int32),
        usable["grasp_a"].astype(np.int64),
        usable["grasp_b"].astype(np.int64),
        gripper,
        voxel_size_m,
    )


def _pair_rows(
    scenes: list[features.SceneCrops], scene: np.ndarray, pair_id: np.ndarray, min_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's row in its scene's ``pair_id`` and whether it is dense: cropped, with ≥
    ``min_points`` voxel points in both closing volumes. One search over every scene's pairs,
    keyed by (scene, pair_id) — the crops list each scene's pairs in ascending pair_id."""
    if not scenes or not len(scene):
        return np.zeros(len(scene), np.int64), np.zeros(len(scene), bool)
    width = int(max([pair_id.max(), *(s.pair_id.max() for s in scenes if len(s.pair_id))])) + 1
    base = np.cumsum([0] + [len(s.pair_id) for s in scenes])
    keys = np.concatenate([k * width + s.pair_id.astype(np.int64) for k, s in enumerate(scenes)])
    n_a = np.concatenate([s.n_points_a for s in scenes])
    n_b = np.concatenate([s.n_points_b for s in scenes])
    wanted = scene * width + pair_id
    position = np.minimum(np.searchsorted(keys, wanted), max(len(keys) - 1, 0))
    found = keys[position] == wanted if len(keys) else np.zeros(len(wanted), bool)
    dense = found & (n_a[position] >= min_points) & (n_b[position] >= min_points)
    return position - base[scene], dense

"""Publishing (docs/export.md): the hf export loads with `datasets` and DuckDB to the warehouse's
rows, the standalone loader serves the training stage's samples, a round trip ends in a training
step, portable weights load without pickle and feed `da2 select` / `da2 evaluate`, and the 3-D
viewer pages are self-contained and draw in a real browser."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from da2_tasks.interop import hf
from da2_tasks.interop.common import InteropError
from da2_tasks.interop.exports import export_warehouse
from da2_tasks.store.queries import connect
from flows.cli import main

# `datasets` reads these when imported: never the Hub, and its caches in a temporary folder.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("HF_HOME", tempfile.mkdtemp(prefix="da2-hf-home-"))
torch = pytest.importorskip("torch")
pytest.importorskip("datasets")  # the test extra (pyproject [test])

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hf_export(tiny_warehouse, tmp_path_factory):
    out = tmp_path_factory.mktemp("hf") / "export"
    summary = export_warehouse(tiny_warehouse, out, hf.HF_FORMAT)
    return tiny_warehouse, out, summary


@pytest.fixture(scope="module")
def parquet_export(tiny_warehouse, tmp_path_factory):
    out = tmp_path_factory.mktemp("pq") / "export"
    export_warehouse(tiny_warehouse, out, "parquet")
    return out


def warehouse_rows(root: Path) -> dict[str, dict[str, list[str]]]:
    """{config: {hub split: sorted row reprs}} straight from the warehouse's views."""
    con = connect(root)
    split_of = dict(con.sql("select object_id, split from splits").fetchall())
    out: dict[str, dict[str, list[str]]] = {}
    for config in hf.CONFIGS:
        table = con.sql("SELECT * FROM " + config.source).to_arrow_table()
        per: dict[str, list[str]] = {s: [] for s in hf.HUB_SPLITS.values()}
        for row in table.to_pylist():
            split = hf.HUB_SPLITS.get(split_of.get(row["object_id"], ""), hf.UNASSIGNED)
            per.setdefault(split, []).append(repr(row))
        out[config.name] = {s: sorted(v) for s, v in per.items()}
    return out


def digest(rows: list[str]) -> str:
    return hashlib.sha256("\n".join(rows).encode()).hexdigest()


# Run as a user without da2 would: any import of da2 fails, the Hub is unreachable on purpose.
READER = """
import sys
for name in ("da2_tasks", "flows", "schemas", "da2"):
    sys.modules[name] = None
import hashlib, json
import duckdb
from datasets import get_dataset_config_names, load_dataset
from huggingface_hub import DatasetCard

folder, cache = sys.argv[1], sys.argv[2]
report = {"configs": get_dataset_config_names(folder), "datasets": {}, "duckdb": {}}
card = DatasetCard.load(folder + "/README.md")
report["card_configs"] = [c["config_name"] for c in card.data.configs]
declared = {c["config_name"]: [f["split"] for f in c["data_files"]] for c in card.data.configs}
for config in ("objects", "grasps", "pairs", "scenes", "scene_pairs", "splits", "physics",
               "lifts", "reach"):
    for split in ("train", "validation", "test"):
        if split in declared.get(config, []):
            ds = load_dataset(folder, config, split=split, cache_dir=cache)
            rows = sorted(repr(r) for r in ds.to_list())
            report["datasets"][f"{config}/{split}"] = [
                len(ds), hashlib.sha256("\\n".join(rows).encode()).hexdigest()
            ]
        glob = f"{folder}/data/{config}/{split}-*.parquet"
        found = duckdb.sql("SELECT count(*) FROM glob(?)", params=[glob]).fetchall()[0][0]
        report["duckdb"][f"{config}/{split}"] = duckdb.sql(
            "SELECT count(*) FROM read_parquet(?)", params=[glob]
        ).fetchall()[0][0] if found else 0
report["default"] = len(load_dataset(folder, split="train", cache_dir=cache))
print(json.dumps(report))
"""


def _offline_env(tmp_path: Path) -> dict:
    env = dict(os.environ)
    env.update(
        HF_HUB_OFFLINE="1",
        HF_DATASETS_OFFLINE="1",
        HF_HOME=str(tmp_path / "hf-home"),
        HF_HUB_DISABLE_TELEMETRY="1",
    )
    return env


def test_hf_folder_loads_with_datasets_and_duckdb_to_the_warehouse_rows(hf_export, tmp_path):
    root, out, summary = hf_export
    run = subprocess.run(
        [sys.executable, "-I", "-c", READER, str(out), str(tmp_path / "cache")],
        capture_output=True,
        text=True,
        env=_offline_env(tmp_path),
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    names = [c.name for c in hf.CONFIGS if c.name != "lifts"]  # no lifts in the tiny set
    assert sorted(report["configs"]) == sorted(names) and report["card_configs"] == names
    expected = warehouse_rows(root)
    for config, splits in expected.items():
        assert not splits.get(hf.UNASSIGNED), config  # every tiny object has a split
        for split in hf.HUB_SPLITS.values():
            rows, key = splits[split], f"{config}/{split}"
            if not rows:  # not declared: `datasets` refuses a split without rows
                assert key not in report["datasets"] and report["duckdb"][key] == 0, key
                continue
            assert report["datasets"][key] == [len(rows), digest(rows)], key
            assert report["duckdb"][key] == len(rows), key
    assert expected["pairs"]["train"] and expected["pairs"]["validation"]
    assert "lifts" not in report["configs"] and not any(expected["lifts"].values())
    assert report["default"] == len(expected["pairs"]["train"])  # `pairs` is the default config
    assert summary.n_rows == sum(len(r) for s in expected.values() for r in s.values())


def test_hf_card_documents_every_column_labels_and_provenance(hf_export):
    root, out, _ = hf_export
    card = (out / "README.md").read_text()
    front, body = card.split("\n---\n", 1)
    manifest = json.loads((out / "manifest.json").read_text())
    for config in hf.CONFIGS:
        declared = list(manifest["configs"][config.name]["splits"])
        if not declared:  # lifts: no rows in the tiny set, not a config of the folder
            assert f'config_name: "{config.name}"' not in front
            assert f"`{config.name}` (no rows: not in this folder)" in body
            continue
        section = body.split(f"\n### {config.name}\n", 1)[1].split("\n### ", 1)[0]
        for field in config.schema:
            doc = field.metadata[b"doc"].decode().replace("|", "\\|")
            assert f"| `{field.name}` |" in section and doc in section, (config.name, field.name)
        assert f'path: "data/{config.name}/validation-*.parquet"' in front
    con = connect(root)
    medium, good, msv_max = con.sql(
        "select any_value(threshold_medium), any_value(threshold_good), "
        "(select max_msv from score_normaliser) from pair_scores"
    ).fetchall()[0]
    labels = body.split("## How the labels were made", 1)[1].split("\n## ", 1)[0]
    assert f"{medium:.6g}" in labels and f"{good:.6g}" in labels and f"{msv_max:.4g}" in labels
    run = con.sql("select run_id, config_json from runs order by finished_at desc").fetchall()[0]
    cone = json.loads(run[1])["sampling"]["cone_tan"]
    assert f"γ = tan(α/2) = {cone:g}" in labels
    provenance = out / manifest["source_manifest"]
    assert manifest["dataset_version"] == run[0] and f"`{run[0]}`" in body
    sha = hashlib.sha256(provenance.read_bytes()).hexdigest()
    assert manifest["source_manifest_sha256"] == sha and sha in body
    assert 'license: "mit"' in front  # the tiny set is procedural: the project's licence
    for entry in manifest["files"]:  # the files the manifest lists are the folder's files
        assert hashlib.sha256((out / entry["path"]).read_bytes()).hexdigest() == entry["sha256"]
    listed = {e["path"] for e in manifest["files"]} | {"manifest.json"}
    assert listed == {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    objects = pq.read_table(out / "data/objects/train-00000-of-00001.parquet").to_pylist()
    assert objects and all((out / o["mesh_path"]).is_file() for o in objects)


def test_hf_export_is_deterministic_and_refuses_what_it_must(hf_export, tmp_path, capsys):
    root, out, _ = hf_export
    again = tmp_path / "again"
    assert main(["export", "--format", "hf", str(again), "--warehouse", str(root)]) == 0
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert all((out / f).read_bytes() == (again / f).read_bytes() for f in files)
    capsys.readouterr()
    code = main(["export", "--format", "hf", str(again), "--warehouse", str(root)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "not empty" in err
    assert sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file()) == files
    split = tmp_path / "split"
    code = main(
        ["export", "--format", "hf", str(split), "--split", "train", "--warehouse", str(root)]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "every split" in err and not split.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging left


def test_hf_export_refuses_a_warehouse_without_splits_leaving_nothing(tiny_warehouse, tmp_path):
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    shutil.rmtree(root / "tables" / "splits")
    shutil.rmtree(root / "compacted", ignore_errors=True)
    with pytest.raises(InteropError, match="no splits"):
        export_warehouse(root, tmp_path / "out", hf.HF_FORMAT)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wh"]


def test_small_files_and_row_groups_still_load_whole(hf_export, tmp_path):
    root, _, _ = hf_export
    layout = hf.HubLayout(row_group_bytes=4_000, max_file_bytes=40_000)
    out = tmp_path / "small"
    from da2_tasks.interop.common import export_metadata

    out.mkdir()
    with connect(root) as con:
        hf.export_hf(con, root, out, export_metadata(con, None), layout=layout)
    files = sorted((out / "data" / "grasps").glob("train-*.parquet"))
    assert len(files) > 1 and all(f"-of-{len(files):05d}" in f.name for f in files)
    for path in files:
        meta = pq.ParquetFile(path).metadata
        assert meta.num_row_groups > 1
        table = pq.read_table(path)
        assert table.nbytes <= 2 * layout.max_file_bytes  # cut by the mean row size
        assert meta.row_group(0).num_rows == hf.row_group_rows(table, layout)
    import duckdb

    n = duckdb.sql(f"SELECT count(*) FROM '{out}/data/grasps/train-*.parquet'").fetchall()[0][0]
    assert n == len(warehouse_rows(root)["grasps"]["train"])
    with pytest.raises(ValueError, match="exceeds"):
        hf.HubLayout(row_group_bytes=10, max_file_bytes=5)


def test_rows_without_a_split_go_to_unassigned_and_the_card_declares_it():
    import pyarrow as pa

    from da2_tasks.interop.hf_card import ConfigFacts, front_matter

    ids = pa.array(["a", "b", "c", None])
    names = hf.hub_splits(ids, {"a": "train", "b": "val"})
    assert names.tolist() == ["train", "validation", hf.UNASSIGNED, hf.UNASSIGNED]
    splits = {s: {"rows": 1, "files": []} for s in ("train", "validation", "test", "unassigned")}
    facts = ConfigFacts("objects", "objects", "x", pa.schema([]), splits)
    from da2_tasks.interop.hf_card import CardFacts

    card = CardFacts((facts,), "objects", None, "0" * 64, "p", None, {}, {}, ())
    assert 'path: "data/objects/unassigned-*.parquet"' in front_matter(card)


# --- the standalone loader -----------------------------------------------------------------


@pytest.fixture(scope="module")
def flow_samples(tiny_warehouse, tmp_path_factory, prefect_harness):
    """The training stage's own samples and crops (flows.learning) on a copy of the warehouse."""
    from da2_tasks.config import load_train_config
    from da2_tasks.store.warehouse import Warehouse
    from flows import learning

    root = tmp_path_factory.mktemp("samples") / "wh"
    shutil.copytree(tiny_warehouse, root)
    config = load_train_config("tiny")
    scenes = learning._scene_rows(root)
    results = {
        s["scene_id"]: learning.scene_crops.fn(
            {k: s[k] for k in ("scene_id", "object_id", "points_path", "T_world_object")},
            str(root),
            config.voxel_size_m,
            learning._gripper_of(root),
        )
        for s in scenes
    }
    wh = Warehouse(root)
    crops = learning.CropsOnDisk(wh, results, keep=True)  # the crops files the tasks wrote
    return learning.read_samples(wh, crops, config.min_points), crops


@pytest.mark.parametrize("layout", ["hf", "parquet"])
@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_loader_serves_the_training_stages_samples(
    hf_export, parquet_export, flow_samples, layout, split
):
    from da2_tasks.learning.loader import ExportPairDataset

    folder = hf_export[1] if layout == "hf" else parquet_export
    data = ExportPairDataset(folder, split="validation" if split == "val" else split)
    samples, crops = flow_samples
    mine = samples.split == split
    scene_ids = np.asarray(samples.scene_ids, dtype=object)
    expected = sorted(
        zip(
            scene_ids[samples.scene[mine]].tolist(),
            samples.pair_id[mine].tolist(),
            samples.label[mine].tolist(),
            strict=True,
        )
    )
    got = sorted(
        zip(
            np.asarray(data.scene_ids, dtype=object)[data.sample_scene].tolist(),
            data.pair_ids.tolist(),
            data.labels.tolist(),
            strict=True,
        )
    )
    assert got == expected and len(got) > 0
    for k, scene_id in enumerate(data.scene_ids):  # the very crops of the scene-crops task
        flow = crops[scene_id]
        start = sum(len(crops[s].points) for s in data.scene_ids[:k])
        np.testing.assert_array_equal(data.points[start : start + len(flow.points)], flow.points)


def test_loader_batches_crop_inside_each_grippers_box(hf_export):
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.data import make_loader
    from da2_tasks.learning.loader import ExportPairDataset

    data = ExportPairDataset(hf_export[1], split="train", points_per_gripper=32, seed=3)
    assert data.augment_yaw  # training split: the yaw augmentation is on
    batch = next(iter(make_loader(data, 16, epoch=1, shuffle=True, drop_last=True)))
    again = next(iter(make_loader(data, 16, epoch=1, shuffle=True, drop_last=True)))
    assert all(torch.equal(batch[k], again[k]) for k in batch if k != "success")  # (seed, epoch)
    assert batch["success"].isnan().all()  # an export holds no lift of a scene pair: unknown
    gripper = load_gripper()
    for arm in ("a", "b"):
        points = batch[f"points_{arm}"].numpy().astype(np.float64) * data.scale_m  # canonical [m]
        pose = batch[f"pose_{arm}"].numpy().astype(np.float64)  # (b, 4, 4) T_canonical_tcp
        local = np.einsum("bji,bnj->bni", pose[:, :3, :3], points - pose[:, None, :3, 3])
        tol = 1e-5
        assert np.all(local >= gripper.closing_min - tol) and np.all(
            local <= gripper.closing_max + tol
        )
    z_axes = batch["pose_a"].numpy()[:, :3, 2]
    assert np.ptp(np.degrees(np.arctan2(z_axes[:, 1], z_axes[:, 0]))) > 1.0  # turned, not fixed


def _code_block(path: Path, marker: str) -> str:
    text = path.read_text()
    found = re.search(re.escape(marker) + r"\s*```python\n(.*?)```", text, re.S)
    assert found, f"{path}: no python block after {marker}"
    return found.group(1)


def test_round_trip_export_load_dataset_loader_and_a_training_step(
    hf_export, tmp_path, monkeypatch
):
    """docs/learning.md's example, run verbatim on the hf export, after `datasets` read the same
    labels the loader serves."""
    from datasets import load_dataset

    _, out, _ = hf_export
    pairs = load_dataset(str(out), "pairs", split="train", cache_dir=str(tmp_path / "cache"))
    label_of = {(r["object_id"], r["pair_id"]): r["label"] for r in pairs}
    block = _code_block(ROOT / "docs" / "learning.md", "<!-- loader-example -->")
    assert len([line for line in block.splitlines() if line.strip()]) <= 10  # lines of code
    (tmp_path / "export").symlink_to(out)
    monkeypatch.chdir(tmp_path)
    torch.manual_seed(0)
    namespace: dict = {}
    exec(compile(block, "docs/learning.md", "exec"), namespace)
    train, net = namespace["train"], namespace["net"]
    served = {
        (o, int(p)): int(lab)
        for o, p, lab in zip(train.object_ids, train.pair_ids, train.labels, strict=True)
    }
    assert served and all(label_of[key] == label for key, label in served.items())
    assert torch.isfinite(namespace["loss"])
    torch.manual_seed(0)
    fresh = namespace["model"].build_model(namespace["model"].tiny_config())
    assert any(
        not torch.equal(a, b)
        for a, b in zip(net.state_dict().values(), fresh.state_dict().values(), strict=True)
    )  # the optimiser stepped


# --- portable weights ----------------------------------------------------------------------


def _checkpoint(path: Path, gripper: str = "robotiq_2f85", points: int = 32) -> Path:
    from da2_tasks.learning.checkpoint import CheckpointMeta, save_checkpoint
    from da2_tasks.learning.model import build_model, tiny_config

    torch.manual_seed(1)
    meta = CheckpointMeta(
        model_id="portable-test", model_config=tiny_config(), threshold_medium=0.55,
        threshold_good=0.72, msv_max=0.048, scale_m=0.5, voxel_size_m=0.003,
        points_per_gripper=points, gripper=gripper, split_hash="s",
    )  # fmt: skip
    model = build_model(tiny_config())
    for buffer in model.buffers():  # batch-norm statistics that are not the defaults
        buffer.add_(1)
    return save_checkpoint(path, model, meta, epoch=3)


def test_exported_model_loads_without_unpickling_to_the_same_model(tmp_path, monkeypatch, capsys):
    import pickle

    from da2_tasks.learning.checkpoint import CheckpointError, load_checkpoint, read_checkpoint
    from da2_tasks.learning.portable import CONFIG_FILE, WEIGHTS_FILE

    source = _checkpoint(tmp_path / "model.pt")
    folder = tmp_path / "portable"
    args = ["export", "model", "--checkpoint", str(source), str(folder), "--warehouse", "nowhere"]
    assert main(args) == 0, capsys.readouterr().err
    original = read_checkpoint(source)

    def refuse(*_args, **_kwargs):
        raise AssertionError("unpickling while loading a portable model")

    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    for path in (folder, folder / WEIGHTS_FILE):
        model, meta = load_checkpoint(path)
        assert meta.to_dict() == {**original["meta"]}
        state = model.state_dict()
        assert state.keys() == original["state_dict"].keys()
        assert all(torch.equal(state[k], v) for k, v in original["state_dict"].items())
        assert read_checkpoint(path)["epoch"] == 3
    config = json.loads((folder / CONFIG_FILE).read_text())
    assert config["input"]["points_per_gripper"] == 32 and config["labels"]["msv_max"] == 0.048
    assert (
        config["architecture"]["kind"] == "siamese"
        and "Not evaluated" in (folder / "README.md").read_text()
    )
    monkeypatch.undo()
    weights = (folder / WEIGHTS_FILE).read_bytes()
    (folder / WEIGHTS_FILE).write_bytes(weights[:-4] + b"\0\0\0\0")  # one tensor's bytes changed
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(folder)
    capsys.readouterr()
    assert main(args) == 2 and "not empty" in capsys.readouterr().err  # refuses a non-empty folder


@pytest.mark.slow
def test_evaluate_and_select_take_the_model_folder(
    tiny_warehouse, tmp_path, prefect_harness, capsys
):
    from da2_tasks.config import load_config
    from da2_tasks.store.warehouse import Warehouse
    from flows.select import export_scene_cloud

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    assert main(["export", "model", str(tmp_path / "latest"), "--warehouse", str(root)]) == 2
    err = capsys.readouterr().err.strip()  # no trained model in the warehouse: one line
    assert len(err.splitlines()) == 1 and "no trained model" in err
    assert not (tmp_path / "latest").exists()
    source = _checkpoint(tmp_path / "model.pt")
    folder = tmp_path / "portable"
    export = ["export", "model", "--checkpoint", str(source), str(folder)]
    assert main([*export, "--warehouse", str(root)]) == 0
    predictions = {}
    for name, path in (("pt", source), ("folder", folder)):
        code = main(
            ["evaluate", "--checkpoint", str(path), "--no-figures", "--warehouse", str(root)]
        )
        assert code == 0, capsys.readouterr().err
        predictions[name] = (
            connect(root)
            .sql(
                "select scene_id, pair_id, p_bad, p_medium, p_good from predictions "
                "where model_id = 'portable-test' order by all"
            )
            .fetchall()
        )
    assert predictions["pt"] and predictions["pt"] == predictions["folder"]
    card_dir = tmp_path / "with-evaluation"
    assert (
        main(
            [
                "export",
                "model",
                "--checkpoint",
                str(folder),
                str(card_dir),
                "--warehouse",
                str(root),
            ]
        )
        == 0
    )
    card = (card_dir / "README.md").read_text()
    assert "top-10 precision" in card and "balanced acc." in card  # the committed SQL's numbers
    scene_id = sorted(r[0] for r in connect(root).sql("select scene_id from scenes").fetchall())[0]
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, export_scene_cloud(Warehouse(root), scene_id, load_config("tiny"))[0])
    chosen = {}
    for name, path in (("pt", source), ("folder", folder)):
        out = tmp_path / f"{name}.json"
        args = ["select", "--cloud", str(cloud), "--checkpoint", str(path), "--out", str(out)]
        assert main([*args, "--warehouse", str(root)]) == 0, capsys.readouterr().err
        chosen[name] = json.loads(out.read_text())
    assert chosen["folder"]["model_id"] == "portable-test"
    assert chosen["folder"]["pairs"] == chosen["pt"]["pairs"]


# --- 3-D viewers ---------------------------------------------------------------------------


# The only URLs in trimesh 5.2.4's template: a comment in three.js and the XHTML namespace name.
OFFLINE_PAGE_URLS = {
    "https://github.com/mrdoob/three.js/pull/23228",
    "http://www.w3.org/1999/xhtml",
}


def _glb_scene(page: str):
    import trimesh

    data = re.search(r'base64_data="([A-Za-z0-9+/=]+)"', page)
    assert data, "no embedded glTF"
    import io

    return trimesh.load(io.BytesIO(base64.b64decode(data.group(1))), file_type="glb")


@pytest.fixture(scope="module")
def viewer_pages(tiny_warehouse, tmp_path_factory):
    out = tmp_path_factory.mktemp("viewers")
    con = connect(tiny_warehouse)
    object_id = con.sql(
        "select object_id from object_pair_counts order by n_pairs desc, 1"
    ).fetchall()[0][0]
    scene_id = con.execute(
        "select scene_id from scenes where object_id = ?", [object_id]
    ).fetchall()[0][0]
    wh = str(tiny_warehouse)
    assert (
        main(
            [
                "show",
                "object",
                object_id,
                "--html",
                str(out / "object.html"),
                "--top-k",
                "5",
                "--warehouse",
                wh,
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "show",
                "scene",
                scene_id,
                "--html",
                str(out / "scene.html"),
                "--top-k",
                "4",
                "--warehouse",
                wh,
            ]
        )
        == 0
    )
    return out


def test_viewer_pages_are_self_contained_with_mesh_cloud_table_and_pairs(viewer_pages):
    import trimesh

    for name, n_pairs, base in (("object", 5, trimesh.Trimesh), ("scene", 4, trimesh.PointCloud)):
        page = (viewer_pages / f"{name}.html").read_text()
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)  # nothing fetched
        urls = set(re.findall(r"https?://[^\s\"'()]+", page))  # three.js's comments and names
        assert urls <= OFFLINE_PAGE_URLS, urls - OFFLINE_PAGE_URLS
        assert 'loader.load("data:' in page  # the scene comes from the page itself
        assert "THREE.WebGLRenderer" in page and "camera.up.set(0,0,1)" in page
        assert page.count("<tr><td style='background:#") == n_pairs  # one panel row per pair
        scene = _glb_scene(page)
        kinds = [type(g) for g in scene.geometry.values()]
        assert sum(k is base for k in kinds) >= 1
        hands = [n for n in scene.graph.nodes_geometry if n.startswith("pair")]
        assert len(hands) == 2 * n_pairs
        assert ("table" in scene.graph.nodes_geometry) == (name == "scene")


def _screenshot(chromium: str, page: Path, png: Path) -> np.ndarray:
    from PIL import Image

    run = subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--enable-unsafe-swiftshader",  # WebGL in software (SwiftShader): no GPU in CI
            "--window-size=1000,700",
            "--virtual-time-budget=5000",
            f"--screenshot={png}",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0 and png.is_file(), run.stderr[-2000:]
    return np.asarray(Image.open(png).convert("RGB"))


@pytest.mark.slow
def test_viewer_draws_in_headless_chromium(viewer_pages, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine (`apt-get install chromium`; .ci/run installs it)")
    for name in ("object", "scene"):
        page = viewer_pages / f"{name}.html"
        drawn = _screenshot(chromium, page, tmp_path / f"{name}.png")[:, 450:]  # right of the panel
        # The same page whose render call draws nothing: the check must tell the two apart.
        blank_page = tmp_path / f"{name}-blank.html"
        text = page.read_text()
        assert "renderer.render(scene,camera)" in text
        blank_page.write_text(text.replace("renderer.render(scene,camera)", "0"))
        blank = _screenshot(chromium, blank_page, tmp_path / f"{name}-blank.png")[:, 450:]
        ink = (drawn.min(axis=2) < 235).mean()  # not the white background
        colours = len(np.unique(drawn.reshape(-1, 3) // 16, axis=0))
        assert ink > 0.02 and colours > 20, (name, ink, colours)
        assert (blank.min(axis=2) < 235).mean() < 0.001, name


def test_stats_report_links_one_viewer_per_category(tiny_warehouse, tmp_path):
    from da2_tasks.reports.report import write_report
    from da2_tasks.reports.viewer import viewer_name

    files = write_report(tiny_warehouse, tmp_path, picture=False)
    categories = sorted(
        r[0]
        for r in connect(tiny_warehouse)
        .sql("select distinct o.category from objects o join pairs p using (object_id)")
        .fetchall()
    )
    markdown = files.report_md.read_text()
    page_html = files.report_html.read_text()
    for category in categories:
        name = viewer_name(category)
        assert (tmp_path / name).stat().st_size > 100_000  # three.js inline
        assert f"]({name})" in markdown and f"href='{name}'" in page_html

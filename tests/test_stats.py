"""Statistics: every committed query against a small warehouse with a known answer; the figures,
report, card and manifest; the γ-sweep's plumbing and the `da2 stats` / `da2 card` commands."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from da2_tasks.config import RunConfig, StatsConfig
from da2_tasks.reports import card, collect, figures, report
from da2_tasks.store import queries
from da2_tasks.store.queries import rows
from da2_tasks.store.warehouse import Warehouse

# object -> (category, status, cone_tan, n_grasps, pairs [(grasp_a, grasp_b, omega, msv, cos θ_G)])
KNOWN = {
    "a1": (
        "chair",
        "ok",
        0.4,
        4,
        [
            (0, 1, 0.02, 0.040, 0.9),
            (0, 2, 0.12, 0.030, 0.5),
            (0, 3, 0.35, 0.020, 0.1),
            (1, 2, 0.55, 0.010, 0.0),
        ],
    ),
    "a2": ("chair", "ok", 0.4, 3, [(0, 1, 0.05, 0.035, 0.8), (1, 2, 0.25, 0.015, 0.3)]),
    "b1": (
        "table",
        "ok",
        0.2,
        3,
        [(0, 1, 0.01, 0.038, 1.0), (0, 2, 0.63, 0.005, 0.2), (1, 2, 0.88, 0.002, 0.6)],
    ),
    "b2": ("table", "rejected", 0.2, 0, []),
}
LAMBDA_FAIL = {"a1": 2, "a2": 0, "b1": 1}
SCORE_WEIGHTS = (0.4, 0.5, 0.1)


def query(con, name, **params):
    return rows(con, name, **params)


def object_row(object_id: str, category: str, status: str, mesh_path: str | None = None) -> dict:
    ok = status == "ok"
    return {
        "object_id": [object_id],
        "source_path": [f"{object_id}.ply"],
        "source_sha256": ["0" * 64],
        "source_name": [f"name_{object_id}"],
        "source_set": ["test"],
        "category": [category],
        "status": [status],
        "reason": [None if ok else "empty mesh"],
        "scale": [1.0 if ok else None],
        "extents_m": [[0.6, 0.4, 0.8] if ok else None],
        "n_vertices": [8],
        "n_faces": [12],
        "watertight": [True],
        "area_m2": [1.0],
        "volume_m3": [0.1],
        "mesh_path": [mesh_path],
        "seed": [0],
    }


def grasp_rows(object_id: str, n: int, cone_tan: float) -> dict:
    pose = np.eye(4).reshape(16)
    return {
        "object_id": [object_id] * n,
        "grasp_id": np.arange(n, dtype=np.int32),
        "pose": [pose] * n,
        "contact1": [[0.01 * i, 0.0, 0.02] for i in range(n)],
        "contact2": [[0.01 * i, 0.0, -0.02] for i in range(n)],
        "normal1": [[0.0, 0.0, 1.0]] * n,
        "normal2": [[0.0, 0.0, -1.0]] * n,
        "width_m": np.full(n, 0.04),
        "block_id": np.zeros(n, dtype=np.int16),
        "approach_index": np.zeros(n, dtype=np.int8),
        "cone_tan": np.full(n, cone_tan),
        "gripper": np.zeros(n, dtype=np.int8),
    }


def pair_rows(object_id: str, pairs: list[tuple]) -> dict:
    m = len(pairs)
    msv = np.array([p[3] for p in pairs], dtype=np.float64)
    return {
        "object_id": [object_id] * m,
        "pair_id": np.arange(m, dtype=np.int32),
        "grasp_a": np.array([p[0] for p in pairs], dtype=np.int32),
        "grasp_b": np.array([p[1] for p in pairs], dtype=np.int32),
        "omega": np.array([p[2] for p in pairs], dtype=np.float64),
        "msv": msv,
        "lambda_min": msv**2,
        "cos_theta_g": np.array([p[4] for p in pairs], dtype=np.float64),
        "tercile": (np.arange(m) % 3).astype(np.int8),
    }


def run_row(run_id: str = "run-1", config: RunConfig | None = None) -> dict:
    import datetime as dt

    config = config or RunConfig()
    when = dt.datetime(2024, 1, 1, tzinfo=dt.UTC)
    return {
        "run_id": [run_id],
        "config_hash": [config.config_hash],
        "code_version": ["0.1.0"],
        "seed": [config.seed],
        "preset": ["default"],
        "meshes": ["builtin"],
        "started_at": [when],
        "finished_at": [when],
        "n_objects": [4],
        "n_ok": [3],
        "n_rejected": [1],
        "n_tasks": [10],
        "n_executed": [10],
        "n_failed": [0],
        "config_json": [json.dumps(config.to_dict(), sort_keys=True)],
    }


def pair_stats_row(object_id: str, n_kept: int) -> dict:
    return {
        "object_id": [object_id],
        "n_grasps": [4],
        "n_candidates": [10],
        "n_too_close": [1],
        "n_omega_fail": [1],
        "n_lambda_fail": [LAMBDA_FAIL[object_id]],
        "n_force_closure": [8 - LAMBDA_FAIL[object_id]],
        "n_gripper_collisions_replaced": [1],
        "n_kept": [n_kept],
        "reason": [None],
    }


def build_known(root: Path, known: dict = KNOWN, with_run: bool = True) -> Path:
    wh = Warehouse(root).init()
    for object_id, (category, status, cone_tan, n_grasps, pairs) in known.items():
        wh.write("objects", object_id, object_row(object_id, category, status))
        if status != "ok":
            continue
        wh.write("grasps", object_id, grasp_rows(object_id, n_grasps, cone_tan))
        wh.write("pairs", object_id, pair_rows(object_id, pairs))
        if object_id in LAMBDA_FAIL:
            wh.write("pair_stats", object_id, pair_stats_row(object_id, len(pairs)))
    if with_run:
        wh.write("runs", "run-1", run_row())
    return root


@pytest.fixture(scope="module")
def known_root(tmp_path_factory) -> Path:
    return build_known(tmp_path_factory.mktemp("known") / "warehouse")


@pytest.fixture(scope="module")
def con(known_root):
    return queries.connect(known_root)


def all_pairs():
    """(object_id, pair_id, omega, msv, cos, cone_tan) of every known pair."""
    return [
        (oid, i, p[2], p[3], p[4], spec[2])
        for oid, spec in KNOWN.items()
        for i, p in enumerate(spec[4])
    ]


def scores() -> dict[tuple[str, int], float]:
    alpha, beta, gamma_w = SCORE_WEIGHTS
    max_msv = max(p[3] for p in all_pairs())
    return {
        (oid, i): alpha * (1 - omega) + beta * msv / max_msv + gamma_w * cos
        for oid, i, omega, msv, cos, _ in all_pairs()
    }


# ----------------------------------------------------------------------------------------------
# Each query, a known answer
# ----------------------------------------------------------------------------------------------


# The one row a parameterless query returns over the known warehouse.
KNOWN_ROWS = {
    "table1_dataset_row": {
        "max_pairs_per_object": 4,
        "mean_pairs_per_object": 3.0,
        "n_objects": 3,
        "n_objects_with_pairs": 3,
        "n_pairs": 9,
        "n_grasps": 10,
        "n_measure_kinds": 3,
        "n_label_classes": 3,
    },
    "pair_filters": {
        "n_objects": 3,
        "n_candidates": 30,
        "n_too_close": 3,
        "n_omega_fail": 3,
        "n_lambda_fail": 3,
        "n_objects_lambda_fail": 2,
        "n_force_closure": 21,
        "n_gripper_collisions_replaced": 3,
        "n_kept": 9,
    },
    "dataset_counts": {
        "n_objects": 4,
        "n_ok": 3,
        "n_rejected": 1,
        "n_categories": 2,
        "n_grasps": 10,
        "n_pairs": 9,
        "n_bad": 3,
        "n_medium": 3,
        "n_good": 3,
        "n_scenes": 0,
        "n_scene_pairs": 0,
        "n_scene_pairs_visible": 0,
        "n_scene_pairs_usable": 0,
        "n_imported_pairs": 0,
    },
}


@pytest.mark.parametrize("name", sorted(KNOWN_ROWS))
def test_a_one_row_query_gives_its_known_row(con, name):
    assert query(con, name) == [KNOWN_ROWS[name]]


def test_pairs_by_q_for_counts_each_gamma_separately_with_empty_bins(con):
    table = query(con, "pairs_by_q_for", bins=10)
    assert len(table) == 20  # two γ × ten bins, empty ones included
    counts = {(r["cone_tan"], r["bin"]): r["n_pairs"] for r in table}
    # Q_for × 10: a1 9.8 8.8 6.5 4.5, a2 9.5 7.5 (γ 0.4); b1 9.9 3.7 1.2 (γ 0.2)
    expected = {
        (0.4, 9): 2,
        (0.4, 8): 1,
        (0.4, 7): 1,
        (0.4, 6): 1,
        (0.4, 4): 1,
        (0.2, 9): 1,
        (0.2, 3): 1,
        (0.2, 1): 1,
    }
    assert {k: v for k, v in counts.items() if v} == expected
    first = next(r for r in table if r["cone_tan"] == 0.2 and r["bin"] == 3)
    assert (first["q_for_lo"], first["q_for_hi"]) == pytest.approx((0.3, 0.4))


def test_q_for_by_gamma(con):
    table = {r["cone_tan"]: r for r in query(con, "q_for_by_gamma")}
    assert sorted(table) == [0.2, 0.4]
    assert (table[0.2]["n_objects"], table[0.2]["n_pairs"]) == (1, 3)
    assert (table[0.4]["n_objects"], table[0.4]["n_pairs"]) == (2, 6)
    q = [1 - omega for _, _, omega, _, _, gamma in all_pairs() if gamma == 0.4]
    assert table[0.4]["mean_q_for"] == pytest.approx(np.mean(q))
    assert table[0.4]["median_q_for"] == pytest.approx(np.median(q))


def test_pairs_by_score_histogram(con):
    table = query(con, "pairs_by_score", bins=10)
    assert [r["bin"] for r in table] == list(range(10))
    expected = np.bincount(
        np.minimum(np.floor(np.array(list(scores().values())) * 10).astype(int), 9), minlength=10
    )
    assert [r["n_pairs"] for r in table] == expected.tolist()
    assert sum(r["n_pairs"] for r in table) == 9


def test_class_balance_under_both_presets(con):
    table = query(con, "class_balance", paper_medium=0.85, paper_good=0.92)
    assert [(r["preset"], r["label"]) for r in table] == [
        (p, label) for p in ("balanced", "paper") for label in range(3)
    ]
    values = np.array(list(scores().values()))
    medium, good = np.quantile(values, [1 / 3, 2 / 3])  # linear interpolation = quantile_cont
    balanced = [r for r in table if r["preset"] == "balanced"]
    assert all(r["active"] for r in balanced)
    assert balanced[0]["threshold_medium"] == pytest.approx(medium)
    assert balanced[0]["threshold_good"] == pytest.approx(good)
    assert [r["n_pairs"] for r in balanced] == [3, 3, 3]  # nine distinct scores split in thirds
    paper = [r for r in table if r["preset"] == "paper"]
    assert not any(r["active"] for r in paper)
    expected = [
        int(np.sum(values < 0.85)),
        int(np.sum((values >= 0.85) & (values < 0.92))),
        int(np.sum(values >= 0.92)),
    ]
    assert [r["n_pairs"] for r in paper] == expected
    assert sum(r["fraction"] for r in paper) == pytest.approx(1.0)
    assert [r["label_name"] for r in paper] == ["bad", "medium", "good"]


def test_the_balanced_preset_agrees_with_pair_scores(con):
    labels = con.sql("select label, count(*) from pair_scores group by 1 order by 1").fetchall()
    balance = query(con, "class_balance", paper_medium=0.85, paper_good=0.92)
    assert [n for _, n in labels] == [r["n_pairs"] for r in balance if r["preset"] == "balanced"]


def test_per_category_counts(con):
    table = query(con, "per_category_counts")
    assert [r["category"] for r in table] == ["chair", "table"]  # most pairs first
    chair, table_row = table
    assert (
        chair["n_objects"],
        chair["n_ok"],
        chair["n_rejected"],
        chair["n_grasps"],
        chair["n_pairs"],
    ) == (2, 2, 0, 7, 6)
    assert (
        table_row["n_objects"],
        table_row["n_ok"],
        table_row["n_rejected"],
        table_row["n_grasps"],
        table_row["n_pairs"],
    ) == (2, 1, 1, 3, 3)
    assert chair["pairs_per_object"] == 3.0 and table_row["pairs_per_object"] == 3.0
    chair_scores = [s for (oid, _), s in scores().items() if oid.startswith("a")]
    assert chair["mean_score"] == pytest.approx(np.mean(chair_scores))
    assert chair["n_bad"] + chair["n_medium"] + chair["n_good"] == 6


def test_measure_histograms_cover_every_pair(con):
    table = query(con, "measure_histograms", bins=4)
    assert sorted({r["measure"] for r in table}) == [
        "cos_theta_g",
        "log10_lambda_min",
        "msv",
        "omega",
    ]
    for measure in ("omega", "msv", "log10_lambda_min", "cos_theta_g"):
        part = [r for r in table if r["measure"] == measure]
        assert [r["bin"] for r in part] == [0, 1, 2, 3]
        assert sum(r["n_pairs"] for r in part) == 9
    omega = np.array([p[2] for p in all_pairs()])
    part = [r for r in table if r["measure"] == "omega"]
    assert part[0]["bin_lo"] == pytest.approx(omega.min()) and part[-1]["bin_hi"] == pytest.approx(
        omega.max()
    )
    expected = np.bincount(
        np.minimum(np.floor((omega - omega.min()) / np.ptp(omega) * 4).astype(int), 3), minlength=4
    )
    assert [r["n_pairs"] for r in part] == expected.tolist()
    lam = [r for r in table if r["measure"] == "log10_lambda_min"]
    msv = np.array([p[3] for p in all_pairs()])
    assert lam[0]["bin_lo"] == pytest.approx(np.log10(msv.min() ** 2))


def test_measure_summary(con):
    table = {r["measure"]: r for r in query(con, "measure_summary")}
    assert list(table) == ["omega", "msv", "lambda_min", "cos_theta_g"]
    cos = np.array([p[4] for p in all_pairs()])
    assert table["cos_theta_g"]["median"] == pytest.approx(np.median(cos))
    assert table["cos_theta_g"]["p05"] == pytest.approx(np.quantile(cos, 0.05))
    assert table["msv"]["max"] == pytest.approx(0.040) and table["omega"]["n"] == 9


def test_object_summary(con):
    table = query(con, "object_summary")
    assert [r["object_id"] for r in table] == ["a1", "b1", "a2", "b2"]  # pairs desc, then id
    a1 = table[0]
    assert (a1["n_grasps"], a1["n_pairs"]) == (4, 4)
    assert a1["max_score"] == pytest.approx(
        max(s for (oid, _), s in scores().items() if oid == "a1")
    )
    assert table[-1]["n_pairs"] == 0 and table[-1]["mean_score"] is None


def test_object_top_pairs_counts_grasp_reuse(con):
    top = query(con, "object_top_pairs", object_id="a1", k=2)
    assert [r["rank"] for r in top] == [1, 2]
    by_score = sorted(((s, i) for (oid, i), s in scores().items() if oid == "a1"), reverse=True)
    assert [r["pair_id"] for r in top] == [
        i for _, i in by_score[:2]
    ]  # pairs 0 and 1 share grasp 0
    assert [r["grasp_a"] for r in top] == [0, 0]
    assert [r["uses_a"] for r in top] == [2, 2] and [r["use_index_a"] for r in top] == [0, 1]
    assert [r["uses_b"] for r in top] == [1, 1] and [r["use_index_b"] for r in top] == [0, 0]
    assert len(top[0]["pose_a"]) == 16
    assert query(con, "object_top_pairs", object_id="b2", k=5) == []


def test_runs_and_sources(con):
    runs = query(con, "runs_summary")
    assert [r["run_id"] for r in runs] == ["run-1"] and json.loads(runs[0]["config_json"])[
        "seed"
    ] == 0
    sources = query(con, "source_sets")
    assert sources == [
        {
            "source_set": "test",
            "n_objects": 4,
            "n_ok": 3,
            "n_rejected": 1,
            "categories": "chair, table",
            "min_scale": 1.0,
            "max_scale": 1.0,
        }
    ]


def test_export_queries(con):
    assert [r["object_id"] for r in query(con, "export_objects")] == ["a1", "a2", "b1"]
    arms = query(con, "export_pair_arms", object_id="a1")
    assert [r["pair_id"] for r in arms] == [0, 1, 2, 3]
    assert arms[3]["contact1_a"] == pytest.approx([0.01, 0.0, 0.02]) and arms[3]["grasp_b"] == 2
    single = query(con, "export_single_grasps", object_id="a1")
    assert [r["n_pairs"] for r in single] == [3, 2, 2, 1]
    assert single[3]["best_score"] == pytest.approx(scores()[("a1", 2)])


def test_run_query_refuses_wrong_parameters(con):
    with pytest.raises(queries.QueryError, match="binds"):
        rows(con, "pairs_by_score")
    with pytest.raises(queries.QueryError, match="binds"):
        rows(con, "table1_dataset_row", bins=3)
    with pytest.raises(queries.QueryError, match="no committed query"):
        rows(con, "no_such_query")


def test_coverage_gaps_name_the_rejected_object_and_those_without_a_good_pair(con):
    gaps = query(con, "coverage_gaps")
    no_good = {
        oid
        for (oid,) in con.sql(
            "select object_id from object_pair_counts where n_good = 0"
        ).fetchall()
    }
    assert [(g["object_id"], g["gap"]) for g in gaps if g["gap"] == "rejected"] == [
        ("b2", "rejected")
    ]
    assert {g["object_id"] for g in gaps if g["gap"] == "no good pair"} == no_good
    assert next(g for g in gaps if g["gap"] == "rejected")["reason"] == "empty mesh"
    assert all(g["scene_id"] is None for g in gaps)  # no scenes rendered here
    for name in ("physics_summary", "lift_summary", "reach_summary", "learning_models"):
        assert query(con, name) == [], name  # no such stage ran


def test_queries_on_an_empty_warehouse(tmp_path):
    con = queries.connect(tmp_path / "empty")
    assert rows(con, "table1_dataset_row")[0]["n_pairs"] == 0
    assert rows(con, "pairs_by_q_for", bins=5) == []
    assert [r["n_pairs"] for r in rows(con, "pairs_by_score", bins=5)] == [0] * 5
    assert [
        r["n_pairs"] for r in rows(con, "class_balance", paper_medium=0.85, paper_good=0.92)
    ] == [0] * 6


# ----------------------------------------------------------------------------------------------
# Figures, report, card, manifest
# ----------------------------------------------------------------------------------------------

SMALL = StatsConfig(figure_size_px=(480, 270), figure_dpi=60)


def assert_png(path: Path, size: tuple[int, int]) -> None:
    assert path.is_file() and path.stat().st_size > 1000
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == size
        pixels = np.asarray(image.convert("L"), dtype=np.float64)
    assert pixels.std() > 5.0  # something is drawn, not a blank canvas


def test_report_writes_fig3a_fig3b_table1_and_figures_of_the_configured_size(known_root, tmp_path):
    files = report.write_report(known_root, tmp_path / "out", SMALL, picture=False)
    assert set(files.figures) == {"fig3a", "fig3b", "measures", "class_balance", "per_category"}
    for path in files.figures.values():
        assert_png(path, (480, 270))
    text = files.report_md.read_text()
    for needle in (
        "Table I",
        "Fig. 3a",
        "Fig. 3b",
        "![Fig. 3a](fig3a_pairs_by_q_for.png)",
        "DA² (paper)",
        "| this warehouse | up to 4",
        "Class balance",
        "`class_balance`",
    ):
        assert needle in text, needle
    html = files.report_html.read_text()
    assert html.count("data:image/png;base64,") == 5 and "<table>" in html


def test_the_default_figures_have_the_default_size(known_root, tmp_path):
    path = figures.figure_pairs_by_q_for(collect.collect(known_root).curves, tmp_path / "f.png")
    assert_png(path, StatsConfig().figure_size_px)


def test_card_and_manifest(known_root, tmp_path):
    card_path, manifest_path = card.write_card(known_root, tmp_path / "card")
    manifest = json.loads(manifest_path.read_text())
    parquet = sorted((known_root / "tables").glob("*/shard=*/*.parquet"))
    listed = {s["path"]: s for s in manifest["shards"]}
    assert len(listed) == len(parquet)
    some = parquet[0]
    entry = listed[some.relative_to(known_root).as_posix()]
    assert entry["sha256"] == hashlib.sha256(some.read_bytes()).hexdigest()
    assert manifest["counts"]["n_pairs"] == 9 and manifest["classes"]["balanced"]["counts"] == {
        "bad": 3,
        "medium": 3,
        "good": 3,
    }
    assert (
        manifest["runs"][0]["seed"] == 0
        and manifest["runs"][0]["config"]["sampling"]["cone_tan"] == 0.4
    )
    assert "sampling" in manifest["code_version"]["kernels"]
    assert manifest["sources"][0]["licence"].startswith("unknown")
    text = card_path.read_text()
    assert (
        "| grasp pairs (bad / medium / good) | 9 (3 / 3 / 3) |" in text
        and "## Sources and licences" in text
    )
    again = card.build_manifest(known_root)
    assert json.dumps(again, sort_keys=True, default=str) == json.dumps(
        manifest, sort_keys=True, default=str
    )


def test_builtin_sources_carry_the_project_licence():
    assert card.licence_of("builtin", [], StatsConfig()).startswith("MIT")


# ----------------------------------------------------------------------------------------------
# The γ-sweep
# ----------------------------------------------------------------------------------------------


def test_sweep_curves_take_gamma_from_the_data_not_the_folder(tmp_path):
    root = build_known(tmp_path / "warehouse")
    for folder, gamma in (("gamma-0.2", 0.2), ("gamma-odd-name", 0.3)):
        known = {oid: (spec[0], spec[1], gamma, spec[3], spec[4]) for oid, spec in KNOWN.items()}
        build_known(root / "sweeps" / folder, known)
    curves = collect.sweep_curves(root, bins=10)
    assert [c.cone_tan for c in curves] == [0.2, 0.3]
    assert all(c.summary["n_pairs"] == 9 and int(c.n_pairs.sum()) == 9 for c in curves)
    collected = collect.collect(root, SMALL)
    assert collected.curves_from_sweep and len(collected.curves) == 2


@pytest.mark.render
def test_gamma_sweep_runs_one_warehouse_per_gamma_with_the_latest_run_config(tmp_path, monkeypatch):
    import flows.pipeline
    from flows import cli

    root = build_known(tmp_path / "warehouse")
    calls = []

    def fake_run_dataset(warehouse, config, meshes, preset, task_runner=None, stages=(), echo=True):
        assert not echo  # the sweep's runs print nothing of their own: one line per run here
        calls.append((Path(warehouse), config.sampling.cone_tan, config.limit, preset, stages))
        known = {
            oid: (spec[0], spec[1], config.sampling.cone_tan, spec[3], spec[4])
            for oid, spec in KNOWN.items()
        }
        build_known(Path(warehouse), known, with_run=False)
        Warehouse(Path(warehouse)).write("runs", "r", run_row("r", config))
        return {
            "n_failed": 0,
            "failures": [],
            **{
                k: 0
                for k in flows.pipeline.RunSummary.__dataclass_fields__
                if k not in ("failures", "rejected", "task_states")
            },
            "run_id": "r",
            "rejected": [],
            "task_states": [],
        }

    monkeypatch.setattr(flows.pipeline, "run_dataset", fake_run_dataset)
    code = cli.main(
        [
            "stats",
            "gamma-sweep",
            "--warehouse",
            str(root),
            "--gammas",
            "0.2",
            "0.3",
            "--sweep-limit",
            "2",
        ]
    )
    assert code == 0
    assert [(c[0], c[1], c[2], c[4]) for c in calls] == [
        (root / "sweeps" / "gamma-0.2", 0.2, 2, ("ingest", "sample", "label")),
        (root / "sweeps" / "gamma-0.3", 0.3, 2, ("ingest", "sample", "label")),
    ]
    assert calls[0][3] == "default"  # the latest run's preset
    assert_png(root / "reports" / "fig3a_gamma_sweep.png", StatsConfig().figure_size_px)
    # A sweep warehouse built with another configuration is rebuilt, not mixed.
    calls.clear()
    assert (
        cli.main(
            [
                "stats",
                "gamma-sweep",
                "--warehouse",
                str(root),
                "--gammas",
                "0.2",
                "--sweep-limit",
                "3",
            ]
        )
        == 0
    )
    assert calls[0][2] == 3


def test_known_fields_drops_what_the_code_no_longer_has():
    from flows.cli.stats import known_fields

    data = RunConfig().to_dict()
    data["sampling"]["retired_field"] = 1
    data["retired_section"] = {}
    kept, dropped = known_fields(data, RunConfig)
    assert dropped == ["sampling.retired_field", "retired_section"]
    assert "retired_field" not in kept["sampling"] and kept["sampling"]["cone_tan"] == 0.4


# ----------------------------------------------------------------------------------------------
# Commands
# ----------------------------------------------------------------------------------------------


def test_da2_stats_and_card_commands(known_root, tmp_path, capsys):
    from flows import cli

    out = tmp_path / "reports"
    assert (
        cli.main(
            [
                "stats",
                "--no-sweep",
                "--no-picture",
                "--warehouse",
                str(known_root),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    for name in (
        "report.md",
        "report.html",
        "fig3a_pairs_by_q_for.png",
        "fig3b_pairs_by_score.png",
        "DATASET_CARD.md",
        "manifest.json",
    ):
        assert (out / name).is_file(), name
    assert oct((out / "report.md").stat().st_mode & 0o777) == "0o644"
    assert cli.main(["card", "--warehouse", str(known_root), "--out", str(tmp_path / "card")]) == 0
    assert "da2 card: wrote" in capsys.readouterr().out
    assert cli.main(["stats", "--no-sweep", "--warehouse", str(tmp_path / "missing")]) == 2


@pytest.mark.render
def test_every_command_parses_and_show_holds_both_pictures():
    from flows import cli

    parser = cli.build_parser()
    assert parser.parse_args(["show", "object", "abc"]).object_id == "abc"
    assert parser.parse_args(["show", "scene", "x-000"]).scene_id == "x-000"
    for command in ("dataset", "render", "stats", "card", "info", "config"):
        assert callable(parser.parse_args([command]).func), command


def test_da2_stats_version_reports_that_versions_objects_only(tmp_path, capsys):
    """Two runs, the source of object b1 removed between them: `da2 stats --version <first>`
    counts b1 in the report, card and manifest; `--version latest` does not; the plain report
    (every object the warehouse holds) still does; an unknown run id is one line, exit 2."""
    import datetime as dt

    from da2_tasks.store.versions import record_dataset_version
    from flows import cli

    root = build_known(tmp_path / "warehouse")
    wh = Warehouse(root)
    later = run_row("run-2")
    later["started_at"] = later["finished_at"] = [dt.datetime(2024, 1, 2, tzinfo=dt.UTC)]
    wh.write("runs", "run-2", later)
    record_dataset_version(wh.root, "run-1", KNOWN)
    record_dataset_version(wh.root, "run-2", [k for k in KNOWN if k != "b1"])

    def stats(*flags: str) -> dict:
        out = tmp_path / "_".join(flags or ("all",))
        argv = ["stats", "--no-sweep", "--no-picture", "--warehouse", str(root), "--out", str(out)]
        assert cli.main([*argv, *flags]) == 0
        manifest = json.loads((out / "manifest.json").read_text())
        shard_keys = {s["key"] for s in manifest["shards"] if s["table"] == "pairs"}
        card_text, report_text = (
            (out / "DATASET_CARD.md").read_text(),
            (out / "report.md").read_text(),
        )
        return {
            "counts": (manifest["counts"]["n_ok"], manifest["counts"]["n_pairs"]),
            "runs": [r["run_id"] for r in manifest["runs"]],
            "pairs shards": shard_keys,
            "card": "| table | 1 | 3 | 3 |" in card_text,  # b1: 3 grasps, 3 pairs
            "report names the version": "Dataset version `" in report_text,
            "version": manifest["dataset_version"],
        }

    first, latest, everything = stats("--version", "run-1"), stats("--version", "latest"), stats()
    assert first == {
        "counts": (3, 9),
        "runs": ["run-1"],
        "pairs shards": {"a1", "a2", "b1"},
        "card": True,
        "report names the version": True,
        "version": "run-1",
    }
    assert latest == {
        "counts": (2, 6),
        "runs": ["run-2", "run-1"],
        "pairs shards": {"a1", "a2"},
        "card": False,
        "report names the version": True,
        "version": "latest",
    }
    assert everything["counts"] == (3, 9) and everything["version"] is None
    assert not everything["report names the version"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["stats", "--no-sweep", "--warehouse", str(root), "--version", "nope"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no dataset version for run 'nope'" in err

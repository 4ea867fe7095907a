"""The report a researcher reads, on the tiny preset after every stage (dataset, lifts, train,
evaluate): every figure is drawn, non-empty, of its size, and its text fits (nothing leaves the
figure or overlaps another text; no legend over data); the report carries the numbers the
commands print, the coverage gaps with their reasons, captions with their parameters; the card
loads as it says. And the number format and the layout check themselves, on known cases."""

from __future__ import annotations

import dataclasses
import re
import shutil

import numpy as np
import pytest
from PIL import Image

from da2_tasks import plotting
from da2_tasks.config import StatsConfig
from da2_tasks.formats import counted, format_number, format_share

# --------------------------------------------------------------------------- known cases


@pytest.mark.parametrize(
    ("fraction", "text"),
    [
        (0.0, "0 %"),
        (0.0005, "0.05 %"),
        (0.001111, "0.111 %"),
        (0.4367, "43.7 %"),
        (0.9996, "> 99.9 %"),
        (1.0, "100 %"),
        (1e-8, "< 0.001 %"),
        (None, "–"),
        (float("nan"), "n/a"),
    ],
)
def test_a_share_is_never_rounded_to_none_or_all(fraction, text):
    assert format_share(fraction) == text


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.0, "0"), (0.5535, "0.553"), (67050.0, "67,050"), (4.413e-4, "4.41e-04"), (300.0, "300")],
)
def test_numbers_have_three_significant_digits(value, text):
    assert format_number(value) == text


def test_counted_nouns_agree_with_their_count():
    assert [counted(1, "scene"), counted(2, "scene"), counted(3, "category", "categories")] == [
        "1 scene",
        "2 scenes",
        "3 categories",
    ]


def _figure_with(legend_inside: bool, text_outside: bool, overlap: bool):
    with plotting.style():
        figure, axes = plotting.new_figure((480, 320), 80)
        ax = axes[0, 0]
        ax.plot([0, 1], [0, 1], label="a line")
        if legend_inside:
            ax.legend(loc="center")
        else:
            plotting.legend_right(ax)
        if text_outside:
            figure.text(0.98, 0.5, "a long label that runs off the edge")
        if overlap:
            ax.text(0.5, 0.5, "one label")
            ax.text(0.5, 0.5, "another label")
        figure.tight_layout()
    return figure


def test_the_layout_check_finds_each_problem_and_passes_a_clean_figure():
    clean = _figure_with(False, False, False)
    assert plotting.layout_problems(clean) == []
    problems = plotting.layout_problems(_figure_with(True, True, True))
    assert any("legend lies over the data" in p for p in problems)
    assert any("leaves the figure" in p for p in problems)
    assert any("'one label' and 'another label' overlap" in p for p in problems)
    for figure in (clean,):
        plotting.png_bytes(figure)


def test_convex_hull_and_box_corners():
    rng = np.random.default_rng(3)
    points = rng.random((200, 2))
    hull = plotting.convex_hull_2d(points)
    edges = np.roll(hull, -1, axis=0) - hull  # counter-clockwise: every point left of each edge
    rel = points[:, None, :] - hull[None, :, :]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    assert (cross >= -1e-12).all()
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 3.0]
    corners = plotting.box_corners(np.zeros((1, 3)), np.ones((1, 3)), pose)
    assert corners.shape == (1, 8, 3) and np.allclose(corners.min(axis=1), [[1, 2, 3]])


# --------------------------------------------------------------------------- the tiny preset

TRAIN = {"epochs": 2, "batch_size": 32, "points_per_gripper": 32, "max_pairs_per_epoch": 0}


@pytest.fixture(scope="module")
def full(tiny_warehouse, tmp_path_factory, prefect_harness):
    """A copy of the tiny warehouse (folder ``warehouse``) after every stage: simulated lifts
    (2 per object), a model trained 2 epochs and evaluated."""
    pytest.importorskip("torch")
    pytest.importorskip("mujoco")
    from da2_tasks.config import SplitConfig, load_config, load_train_config
    from flows.learning import run_evaluation, run_training
    from flows.physics import run_lifts

    root = tmp_path_factory.mktemp("report") / "warehouse"
    shutil.copytree(tiny_warehouse, root)
    config = load_config("tiny")
    config = dataclasses.replace(
        config, physics=dataclasses.replace(config.physics, lift_pairs_per_object=2)
    )
    assert not run_lifts(root, config)["failures"]
    train = load_train_config("tiny", **TRAIN)
    run_training(root, train, SplitConfig())
    run_evaluation(root, None, train)
    return root


@pytest.fixture(scope="module")
def drawn(full):
    from da2_tasks.reports import report
    from da2_tasks.store.warehouse import Warehouse

    con = Warehouse(full).connect()
    data = report.collect_report(con, full, StatsConfig())
    figures = report.draw_report_figures(data, StatsConfig())
    yield con, data, figures
    con.close()


def test_every_report_figure_is_drawn_and_its_text_fits(drawn, tmp_path):
    from da2_tasks.reports.report import REPORT_FIGURES

    _, _, figures = drawn
    assert set(figures) == set(REPORT_FIGURES)  # physics, lifts, reach and learning included
    for key, figure in figures.items():
        assert plotting.layout_problems(figure.figure) == [], key
        path = tmp_path / figure.file
        path.write_bytes(plotting.png_bytes(figure.figure))
        with Image.open(path) as image:
            assert image.size == StatsConfig().figure_size_px, key
            assert np.asarray(image.convert("L"), dtype=float).std() > 5.0, key
        # a caption says how many it shows and from which committed query
        assert "n = " in figure.caption and re.search(r"Quer(y|ies) `", figure.caption), key


def test_the_fig1_picture_fits(full, drawn):
    from da2_tasks.config import PictureConfig
    from da2_tasks.reports import pictures

    con, data, _ = drawn
    best = next(o for o in data.stats.objects if o["n_pairs"])
    figure = pictures.object_picture(con, full, best["object_id"], PictureConfig(top_k=10))
    assert plotting.layout_problems(figure) == []
    plotting.png_bytes(figure)


def test_the_report_carries_the_numbers_the_commands_print(full, drawn, tmp_path):
    from da2_tasks.reports import report
    from da2_tasks.reports.learning import evaluation_report

    con, data, _ = drawn
    learning = data.learning
    assert learning is not None
    model = learning.model
    printed = evaluation_report(full, model["model_id"])  # what `da2 evaluate` prints
    # the same numbers (repr: NaN equals NaN), from the same committed SQL and bootstrap
    assert repr(learning.classification) == repr(printed["classification"])
    assert repr(learning.ranking) == repr(printed["ranking"])
    files = report.write_report(full, tmp_path / "reports", picture=False)
    text = files.report_md.read_text()
    assert f"the epoch kept is {model['best_epoch']}" in text
    for needle in ("## Coverage", "## Contents", "| validation |", "| test |", "μ = "):
        assert needle in text, needle
    # every figure is in the page with a caption, every PNG written
    for file, title in report.REPORT_FIGURES.values():
        assert f"![{title}]({file})\n\n*{title}.* " in text, file
        assert (tmp_path / "reports" / file).is_file()
    assert str(full.resolve()) not in text and not re.search(r"\d\d:\d\d:\d\d\.\d", text)
    physics = con.sql(
        "select count(*), count(*) filter (where payload_ok) from pair_physics"
    ).fetchall()[0]
    assert f"{physics[1]:,} of {physics[0]:,}" in text  # da2 physics: ok of pairs


def test_coverage_lists_every_scene_without_a_usable_pair(drawn):
    con, data, _ = drawn
    expected = {
        row[0]
        for row in con.sql(
            "select s.scene_id from scenes s join object_pair_counts p using (object_id) "
            "where s.status = 'ok' and s.n_usable = 0 and p.n_good > 0"
        ).fetchall()
    }
    listed = {g["scene_id"] for g in data.coverage if g["gap"] == "no usable pair"}
    assert listed == expected and expected  # the tiny keyboard lies flat: its pairs hit the table
    keyboard = next(g for g in data.coverage if g["gap"] == "no usable pair")
    assert "hit the table" in keyboard["reason"]
    no_good = {g["object_id"] for g in data.coverage if g["gap"] == "no good pair"}
    assert no_good == {
        r[0]
        for r in con.sql("select object_id from object_pair_counts where n_good = 0").fetchall()
    }


def test_the_card_says_what_was_simulated_and_its_snippet_loads(full, tmp_path, monkeypatch):
    from da2_tasks.reports.card import write_card

    card, _ = write_card(full, tmp_path / "card")
    text = card.read_text()
    for needle in (
        "was lifted in a physics simulator (MuJoCo, `pair_lifts`)",
        "## Intended use",
        "## Out of scope",
        "γ_w = 0.1",
        "**Splits**",
        "**Reachability**",
        "**Payload**",
        "@article{zhai2022da2,",
        "@software{da2_tool,",
        "## Coverage",
    ):
        assert needle in text, needle
    assert str(full.resolve()) not in text
    snippet = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(full.parent)  # the snippet reads ./warehouse
    names: dict = {}
    exec(snippet, names)
    n_pairs = names["con"].sql("select count(*) from pairs").fetchall()[0][0]
    assert names["pairs"].num_rows == n_pairs > 0


def test_show_arms_draws_no_arm_without_a_solution_and_says_why(full, drawn, tmp_path, capsys):
    from da2_tasks.config import SceneConfig
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.reach.arms import load_setup
    from da2_tasks.reach.pictures import arms_figure
    from flows.cli import main

    con, _, _ = drawn
    scene_id, pair_id = con.sql(
        "select scene_id, pair_id from scene_reach where reason = 'no_ik' "
        "order by scene_id, pair_id limit 1"
    ).fetchall()[0]
    out = tmp_path / "arms.png"
    argv = ["show", "arms", scene_id, "--pair", str(pair_id), "--out", str(out)]
    assert main([*argv, "--warehouse", str(full)]) == 0 and out.stat().st_size > 10_000
    setup, gripper = load_setup("ur5e_pair"), load_gripper("robotiq_2f85")
    tcp = [np.eye(4), np.eye(4)]
    tcp[0][:3, 3], tcp[1][:3, 3] = [0.0, 0.2, 0.3], [0.0, -0.2, 0.3]
    none = np.full(setup.model.n_joints, np.nan)
    ready = setup.model.ready_rad
    ready = (
        np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
        if ready is None
        else ready
    )

    def top_patches(configurations) -> int:
        figure = arms_figure(
            setup, configurations, SceneConfig().table_size_m, "t", tcp_poses=tcp,
            gripper=gripper, note="unreachable (no_ik): …",
        )  # fmt: skip
        assert plotting.layout_problems(figure) == []
        count = len(figure.axes[1].patches)
        plotting.png_bytes(figure)
        return count

    boxes = 1 + len(setup.obstacle_min) + 2 * len(gripper.box_min)  # table, pedestals, grippers
    assert top_patches([none, none]) == boxes  # no arm drawn without a solution
    assert top_patches([ready, ready]) == boxes + 2 * setup.model.n_capsules

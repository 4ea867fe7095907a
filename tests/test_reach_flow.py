"""The reach stage end to end on the tiny warehouse: `da2 reach`, table, cache, SQL, pictures."""

from __future__ import annotations

import dataclasses
import shutil

import pytest

from da2_tasks.config import load_config
from da2_tasks.store.queries import connect

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def reached(tiny_warehouse, tmp_path_factory):
    """A copy of the tiny warehouse after `da2 reach`."""
    from flows.cli import main

    root = tmp_path_factory.mktemp("reach") / "warehouse"
    shutil.copytree(tiny_warehouse, root)
    assert main(["reach", "--preset", "tiny", "--warehouse", str(root)]) == 0
    return root


def test_every_scene_pair_gets_a_reach_row(reached):
    con = connect(reached)
    missing = con.execute(
        "select count(*) from scene_pairs sp anti join scene_reach r using (scene_id, pair_id)"
    ).fetchall()[0][0]
    assert missing == 0
    n_rows, n_reachable, n_scenes = con.execute(
        "select count(*), count(*) filter (where reachable), count(distinct scene_id) "
        "from scene_reach"
    ).fetchall()[0]
    assert (
        n_scenes == con.execute("select count(*) from scenes where status = 'ok'").fetchall()[0][0]
    )
    assert 0 < n_reachable < n_rows
    bad = con.execute(
        "select count(*) from scene_reach where reachable and (assignment is null or "
        "min_clearance_m <= 0.02 or n_solutions = 0 or reason is not null)"
    ).fetchall()[0][0]
    assert bad == 0
    from da2_tasks.reach.select import reachable_pairs

    assert reachable_pairs(con).num_rows == n_reachable


def test_reach_is_cached_per_scene_and_reruns_on_config_change(reached):
    from flows.reach import run_reach

    config = load_config("tiny")
    again = run_reach(reached, config)
    assert again["n_executed"] == 0 and not again["failures"]
    stricter = dataclasses.replace(
        config, reach=dataclasses.replace(config.reach, arm_margin_m=0.2)
    )
    rerun = run_reach(reached, stricter)
    assert rerun["n_executed"] == rerun["n_scenes"]
    assert rerun["n_reachable"] < again["n_reachable"]
    # another gripper moves the TCP (its own mounting offset): every scene re-runs, other rows
    restored = run_reach(reached, config)
    assert restored["n_executed"] == restored["n_scenes"]
    assert restored["n_reachable"] == again["n_reachable"]

    def rows() -> list[tuple]:
        with connect(reached) as con:
            return con.execute(
                "select scene_id, pair_id, reachable, q_left::varchar from scene_reach "
                "order by 1, 2"
            ).fetchall()

    before = rows()
    franka = dataclasses.replace(
        config, sampling=dataclasses.replace(config.sampling, gripper="franka_hand")
    )
    moved = run_reach(reached, franka)
    assert moved["n_executed"] == moved["n_scenes"] and not moved["failures"]
    assert rows() != before
    back = run_reach(reached, config)  # the 2F-85's rows again, for the tests below
    assert back["n_executed"] == back["n_scenes"]
    assert rows() == before


def test_category_query_figure_and_show_arms(reached, tmp_path):
    from da2_tasks.reach.select import reach_report_figure, reachable_good_by_category
    from flows.cli import main

    con = connect(reached)
    rows = reachable_good_by_category(con)
    assert rows[-1]["category"] == "(all)"
    total = rows[-1]
    assert total["n_pairs"] == sum(r["n_pairs"] for r in rows[:-1])
    assert 0 <= total["n_good_reachable"] <= min(total["n_good"], total["n_reachable"])
    figure = reach_report_figure(con, tmp_path / "reach.png")
    assert figure.stat().st_size > 10_000

    scene_id, pair_id = con.execute(
        "select scene_id, pair_id from scene_reach where reachable order by scene_id, pair_id "
        "limit 1"
    ).fetchall()[0]
    out = tmp_path / "arms.png"
    argv = ["show", "arms", scene_id, "--pair", str(pair_id), "--out", str(out)]
    assert main([*argv, "--warehouse", str(reached)]) == 0
    assert out.stat().st_size > 10_000
    assert main(["show", "arms", "nope", "--pair", "0", "--warehouse", str(reached)]) == 2


def test_reach_without_a_warehouse_exits_2(tmp_path, capsys):
    from flows.cli import main

    assert main(["reach", "--warehouse", str(tmp_path / "none")]) == 2
    assert "no warehouse" in capsys.readouterr().err

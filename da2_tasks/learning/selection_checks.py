"""The closed loop's per-scene record (docs/spec.md §8, docs/learning.md "Closed loop in
simulation"): selection on the scene's camera clouds alone, every method's top pair of the one
candidate set checked on the mesh and lifted (``closed_loop.judge_scene``), as one
``selection_checks`` record.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from da2_tasks.config import RunConfig
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.learning import closed_loop
from da2_tasks.learning.candidates import ScoreReference
from schemas.records import SelectionChecks

# what the closed loop judges, in its tables' order: the models, the cloud-only references,
# then the oracles (what a ranker of these candidates could reach)
REFERENCE_METHODS = ("analytic", "analytic_payload", "analytic_lift", "random")
ORACLE_METHODS = ("oracle", "oracle_payload", "oracle_lift")


def closed_loop_checks(
    views: Sequence[Any] | None,
    truth: closed_loop.SceneTruth | None,
    gripper: Gripper,
    config: RunConfig,
    scorers: Sequence[Any],
    reference: tuple[float, float, float],
    unusable: str | None = None,
) -> SelectionChecks:
    """Every method's pick on one scene, judged: selection, the mesh, the lift.

    views, truth : the scene's camera views and truth (``flows.select.judged_scene``)
    scorers : the models (``select.ModelScorer``), each one 'model' row; none: references only
    reference : (msv_max, threshold_medium, threshold_good) of the labels the checks give
    unusable : why the scene could not be rendered for selection (no second camera): every
        method's row says so, status 'bad_cloud'
    A cloud selection cannot use (no support plane, no feasible pair) gives every method's row
    with the reason, never an error.
    """
    methods = (*(closed_loop.MODEL_METHODS if scorers else ()), *REFERENCE_METHODS, *ORACLE_METHODS)
    scene = {
        "msv_max": float(reference[0]),
        "threshold_medium": float(reference[1]),
        "threshold_good": float(reference[2]),
    }
    start = time.perf_counter()
    if unusable is not None or views is None or truth is None:
        reason = unusable or "no views"
        picks = [
            {
                **closed_loop.failed_pick(method, "bad_cloud", reason),
                "model_id": closed_loop.model_id_of(scorer),
            }
            for method, scorer in closed_loop.pick_entries(methods, scorers)
        ]
        return SelectionChecks(tuple(picks), 0, seconds=0.0, **scene)
    judged = closed_loop.judge_scene(
        views,
        truth,
        gripper,
        config,
        ScoreReference(*reference),
        methods,
        scorers,
        sample_lifts=0,
    )
    return SelectionChecks(
        tuple(judged.picks),
        sum(len(view.points) for view in views),
        seconds=time.perf_counter() - start,
        **scene,
    )

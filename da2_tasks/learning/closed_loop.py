"""The closed-loop check in simulation (docs/spec.md §8, the paper's Table II without a robot).

A rendered scene's camera-1 cloud (``camera_cloud``: what a depth camera gives — table included,
camera frame) goes through selection alone; the chosen pair is mapped through the true pose,
``T_object_tcp = T_object_world · T_world_camera1 · T_cam_tcp``, and tested on the mesh with the
exact checks of the grasp stage (``check_pairs``):

- collision_free: neither gripper (incl. its approach sweep) touches the mesh
  (``grasps.sampling.MeshCollider``) nor the table box (``scenes.placement.table_collisions``),
  and the two grippers do not overlap (``grasps.collision.grippers_collide``);
- contacts: each finger closes from its inner face (x = ±max_width/2 in the TCP frame) along the
  closing axis towards the other finger; its contact is the first mesh hit (embree ray), its
  normal that face's outward normal; ``contacts_found`` when both fingers of both grippers hit
  before passing each other;
- force_closure: ω < omega_max and λ_min(GGᵀ) ≥ ε of those four contacts (docs/spec.md §5, object
  frame, origin at the centre of mass as in ``pairs``); ``antipodal``: each gripper's contacts
  also pass the friction-cone test of docs/spec.md §4;
- the true score Q (docs/spec.md §5 weights, σ_m over the given normaliser) and its label with the
given
  thresholds (0 bad, 1 medium, 2 good).

No torch, no warehouse: the flow (``flows.select``) reads the rows and writes the table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from da2_tasks.config import PairConfig, PhysicsConfig, RunConfig, SceneConfig, ScoreConfig
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.learning import candidates
from da2_tasks.physics.payload import gripper_limited
from da2_tasks.scenes import render

KERNEL_VERSION = "closed-loop-4"  # bump when the rendered clouds, the checks or the lift change


def camera_cloud(
    renderer,
    mesh,
    mesh_key: str,
    pose_world_object: np.ndarray,
    pose_world_camera: np.ndarray,
    intrinsics,
    config: SceneConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """One camera's full cloud — object and table — in that camera's frame (OpenCV) [m].

    Renders the depth of the object and the table box (``DepthRenderer.render`` with the
    table), keeps every pixel with depth, adds the scene's depth noise (N(0, σ) clipped) and
    back-projects. Returns (n, 3) float32.
    """
    views = renderer.render(
        mesh_key,
        mesh,
        pose_world_object,
        np.asarray(pose_world_camera, dtype=np.float64)[None],
        intrinsics,
        config.znear_m,
        config.zfar_m,
        config.table_size_m,
    )
    depth = views.depth[0]
    valid = depth > 0.0
    noise = render.depth_noise(
        int(valid.sum()), config.depth_noise_m, config.depth_noise_clip_m, rng
    )
    return render.backproject(depth, valid, intrinsics, noise).astype(np.float32)


def check_pairs(
    collider,
    gripper: Gripper,
    poses_a: np.ndarray,
    poses_b: np.ndarray,
    pose_world_object: np.ndarray,
    table_size_m: tuple[float, float, float],
    approach_distance_m: float,
    msv_max: float,
    threshold_medium: float,
    threshold_good: float,
    pairs: PairConfig = PairConfig(),
    score: ScoreConfig = ScoreConfig(),
    cone_tan: float = 0.4,
) -> dict[str, np.ndarray]:
    """The grasp stage's exact checks of n pairs given in the object frame
    (``candidates.label_grasps`` then ``candidates.label_pairs``, grasp a of pair i at row i,
    grasp b at row n + i).

    collider : ``grasps.collision.MeshCollider`` of the mesh; poses_a, poses_b : (n, 4, 4)
    T_object_tcp. Returns a dict of (n,) arrays: mesh_collision_a/_b, table_collision,
    gripper_collision, collision_free, contacts_found, antipodal, force_closure, omega,
    lambda_min, msv, cos_theta_g, score, label (int8; −1 where no contacts), true_pair, good.
    """
    poses_a = np.asarray(poses_a, dtype=np.float64).reshape(-1, 4, 4)
    poses_b = np.asarray(poses_b, dtype=np.float64).reshape(-1, 4, 4)
    n = len(poses_a)
    both = np.concatenate([poses_a, poses_b])
    grasps = candidates.label_grasps(
        collider, gripper, both, pose_world_object, table_size_m, approach_distance_m, cone_tan
    )
    return candidates.label_pairs(
        grasps,
        both,
        np.arange(n),
        n + np.arange(n),
        gripper,
        approach_distance_m,
        candidates.ScoreReference(msv_max, threshold_medium, threshold_good),
        pairs,
        score,
    )


# ---------------------------------------------------------------------------------------------
# The judge: selection on the clouds alone, then the mesh, then a simulated lift
# ---------------------------------------------------------------------------------------------

JUDGED_METHODS = (
    "model",
    "analytic",
    "random",
    "oracle",
    "oracle_payload",
    "oracle_lift",
    "analytic_payload",
    "analytic_lift",
    "model_lift",
)  # each method's tie-break stream is its position here: append, never reorder
MODEL_METHODS = ("model", "model_lift")  # one pick per scorer
# The random streams after the methods' (fixed: appending a method must not move them): the
# judge's sample of lifted true pairs, and cloud_pairs' lift sample.
SAMPLE_STREAM, CLOUD_PAIRS_STREAM = 8, 9
ORACLE_LIFT_BATCH = 5  # oracle_lift simulates its tries this many at a time, until one holds
FAILURES = ("bad_cloud", "no_pair", "collision", "no_contact", "no_closure", "slip")


@dataclass(frozen=True)
class SceneTruth:
    """What the judge knows and selection does not.

    mesh : trimesh.Trimesh, object frame (origin at the centre of mass); collider : its
    ``grasps.collision.MeshCollider`` (built with the sampling stage's approach distance)
    pose_object_reference : (4, 4) T_object_ref — selection's frame (the first camera's) in the
        object frame: ``T_object_world · T_world_camera1``
    pose_world_object : (4, 4) T_world_object (the table's top is z = 0 of the world)
    """

    mesh: Any
    collider: Any
    pose_object_reference: np.ndarray
    pose_world_object: np.ndarray


@dataclass(frozen=True)
class SceneJudgement:
    """One scene's judged picks and how good its candidate set was.

    picks : one dict per method (the ``selection_checks`` columns of that method's top pair)
    candidates : the scene's candidate-set summary (counts of true / good / lifted candidates)
    labels : the exact labels of every candidate pair (``candidates.label_pairs``), or None
    """

    picks: list[dict]
    candidates: dict
    labels: dict[str, np.ndarray] | None


def method_stream(
    seed: int, method: str, n_candidates: int
) -> tuple[np.random.Generator, np.ndarray]:
    """A judged method's random stream and its tie-break over ``n_candidates`` pairs.

    The stream is seeded by ``select.seed`` and the method's place in ``JUDGED_METHODS``; the
    tie-break is its first draw, and ``select.rank`` draws from what is left. Every caller that
    must reproduce the judge's picks (``bench/bench_lift_check.py``) takes both from here.
    """
    rng = np.random.default_rng([seed, JUDGED_METHODS.index(method) + 1])
    tie = rng.random(n_candidates)
    return rng, tie


def model_id_of(scorer) -> str | None:
    """The model id of a scorer's picks (None: a method without a model)."""
    return None if scorer is None else str(scorer.model_id)


def pick_entries(methods: tuple[str, ...], scorers) -> list[tuple[str, Any]]:
    """(method, its scorer) of each pick judged: one pick per scorer of each model method
    (``MODEL_METHODS``), one per other method (scorer None)."""
    return [
        (method, scorer)
        for method in methods
        for scorer in (tuple(scorers or ()) if method in MODEL_METHODS else (None,))
    ]


@dataclass(frozen=True)
class LabelledCandidates:
    """Selection's candidates on a scene's clouds, each labelled exactly on the mesh.

    found : ``select.Candidates`` (the prepared cloud, its grasps, the pairs, the cloud's own
        analytic scores), canonical frame of the cloud
    pose_object_canonical : (4, 4) T_object_canonical — the cloud's canonical frame in the
        object frame, through the true pose
    poses : (g, 4, 4) T_object_tcp of the candidate grasps
    grasp_labels : ``candidates.GraspLabels`` of those grasps; labels : ``candidates.label_pairs``
        of the pairs (row i ↔ ``found.index_a[i]``, ``found.index_b[i]``)
    """

    found: Any
    pose_object_canonical: np.ndarray
    poses: np.ndarray
    grasp_labels: candidates.GraspLabels
    labels: dict[str, np.ndarray]


def scene_candidates(views, gripper: Gripper, config: RunConfig, msv_max: float):
    """Selection's candidate pairs on the clouds, as the closed loop finds them
    (``select.find_candidates`` seeded by ``config.select.seed``; msv_max: σ_m normaliser [m]).

    Raises ``cloud.CloudError`` (a bad cloud) or ``cloud.NoFeasiblePair`` (no pair).
    """
    from da2_tasks.learning import select

    rng = np.random.default_rng(config.select.seed)
    return select.find_candidates(views, gripper, config.select, msv_max, config.score, rng)


def label_candidates(
    views,
    truth: SceneTruth,
    gripper: Gripper,
    config: RunConfig,
    reference: candidates.ScoreReference,
) -> LabelledCandidates:
    """Selection's candidate pairs on the clouds (``select.find_candidates``, seeded by
    ``config.select.seed``), mapped through the true pose and labelled on the mesh: the one
    candidate set the closed loop's methods rank and ``cloud_pairs`` stores.

    Raises ``cloud.CloudError`` (a bad cloud) or ``cloud.NoFeasiblePair`` (no pair).
    """
    found = scene_candidates(views, gripper, config, reference.msv_max)
    pose_object_canonical = truth.pose_object_reference @ found.cloud.pose_camera_canonical
    poses = np.einsum("ij,njk->nik", pose_object_canonical, found.grasps.poses)  # (g, 4, 4)
    sampling = config.sampling
    grasp_labels = candidates.label_grasps(
        truth.collider,
        gripper,
        poses,
        truth.pose_world_object,
        config.scenes.table_size_m,
        sampling.approach_distance_m,
        sampling.cone_tan,
    )
    labels = candidates.label_pairs(
        grasp_labels,
        poses,
        found.index_a,
        found.index_b,
        gripper,
        sampling.approach_distance_m,
        reference,
        config.pairs,
        config.score,
    )
    return LabelledCandidates(found, pose_object_canonical, poses, grasp_labels, labels)


def lift_rows(
    mesh,
    grasp_labels,
    found,
    poses: np.ndarray,
    rows: np.ndarray,
    physics: PhysicsConfig,
    gripper: Gripper | None = None,
) -> dict[int, tuple]:
    """Simulated lifts of candidate pairs (rows): {row: (held, rise [m], max slip [m] or None,
    pads touching)} — ``physics.lift.simulate_pairs`` on the true contacts and poses."""
    from da2_tasks.physics import lift

    if len(rows) == 0:
        return {}
    a, b = found.index_a[rows], found.index_b[rows]
    contacts, _ = candidates.pair_contacts(grasp_labels, a, b)
    pair_poses = np.stack([poses[a], poses[b]], axis=1)
    result = lift.simulate_pairs(mesh, contacts, pair_poses, physics, gripper)
    out = {}
    for k, row in enumerate(rows):  # one record per simulated pair
        slip = result.slip_m[k]
        out[int(row)] = (
            bool(result.success[k]),
            float(result.rise_m[k]),
            float(np.max(slip)) if np.isfinite(slip).all() else None,
            int(result.pads_touching[k]),
        )
    return out


def judge_scene(
    views,
    truth: SceneTruth,
    gripper: Gripper,
    config: RunConfig,
    reference: candidates.ScoreReference,
    methods: tuple[str, ...] = ("analytic", "random", "oracle"),
    scorers=None,
    lift: bool = True,
    oracle_payload_candidates: int = 20,
    oracle_lift_tries: int = 20,
    sample_lifts: int = 30,
) -> SceneJudgement:
    """Selection on a scene's clouds alone, each method's top pair judged on the mesh and lifted.

    views : what ``select.find_candidates`` takes (the cameras' ``cloud.CameraView``s, or one bare
        cloud), in selection's frame (``truth.pose_object_reference`` maps it to the object)
    methods : rows of ``JUDGED_METHODS``: 'model' (one pick per scorer of ``scorers``), 'analytic'
        (analytic-from-cloud), 'random' (a random feasible pair), 'analytic_payload' (the
        payload of the cloud's contacts, ``select.rank``), 'analytic_lift' and 'model_lift'
        (analytic_payload's and each model's order with the pair whose simulated lift on the
        cloud held with the least sag first: ``cloud_lift``, no mesh), 'oracle' (the truly best
        candidate: every candidate labelled exactly, the collision-free force-closure pair of
        highest true Q), 'oracle_payload' (the true pair of highest exact payload: the
        ``oracle_payload_candidates`` true pairs of lowest certified peak force, solved exactly),
        'oracle_lift' (the first of up to ``oracle_lift_tries`` true pairs, in oracle_payload's
        order, whose simulated lift holds: what a ranker that predicts the simulator could reach)
    sample_lifts : also lift this many random true pairs (the share of the candidate set that
        lifts, in ``candidates``)
    lift : simulate the lift (``physics.lift``, the simulator of ``da2 lift``) of every pick that
        is collision-free with force closure; success = collision-free ∧ force closure ∧ lifted

    Each pick's ``failure`` is the first that applies: bad_cloud, no_pair (selection found none),
    collision (mesh, table or the other gripper; ``collision_part`` says which), no_contact
    (a finger closes on nothing), no_closure, slip (the simulated lift failed); None = success.
    """
    from da2_tasks.learning import select
    from da2_tasks.learning.cloud import CloudError, NoFeasiblePair

    unknown = [m for m in methods if m not in JUDGED_METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; choose from {JUDGED_METHODS}")
    scorers = tuple(scorers or ())
    if set(MODEL_METHODS) & set(methods) and not scorers:
        raise ValueError(f"methods {MODEL_METHODS} need a scorer")
    entries = pick_entries(methods, scorers)
    try:
        judged = label_candidates(views, truth, gripper, config, reference)
    except CloudError as error:
        failure = "no_pair" if isinstance(error, NoFeasiblePair) else "bad_cloud"
        picks = [
            {**failed_pick(method, failure, str(error)), "model_id": model_id_of(scorer)}
            for method, scorer in entries
        ]
        return SceneJudgement(picks, {"n_candidates": 0, "status": failure}, None)
    found, poses, grasp_labels, labels = (
        judged.found,
        judged.poses,
        judged.grasp_labels,
        judged.labels,
    )
    sampling = config.sampling
    physics = gripper_limited(config.physics, gripper.force_limit_n)  # payloads and lifts
    true_rows = np.flatnonzero(labels["true_pair"])
    payload_kg = None
    if {"oracle_payload", "oracle_lift"} & set(methods):
        payload_kg = _payload_ranking(
            grasp_labels, found, labels, physics, oracle_payload_candidates
        )
    chosen: dict[tuple[str, str | None], tuple[int, float]] = {}  # (method, model) → pick
    lift_order = np.zeros(0, dtype=np.int64)  # oracle_lift's tries, best first
    for method, scorer in entries:
        method_rng, tie = method_stream(config.select.seed, method, len(labels["score"]))
        q = np.nan_to_num(labels["score"], nan=-np.inf)
        if method == "oracle":
            order = np.lexsort((tie, -q, ~labels["true_pair"]))
            ranking = labels["score"]
        elif method in ("oracle_payload", "oracle_lift"):
            assert payload_kg is not None
            kg = np.nan_to_num(payload_kg, nan=-np.inf)
            order = np.lexsort((tie, -q, -kg, ~labels["true_pair"]))
            ranking = payload_kg
            if method == "oracle_lift":
                lift_order = order[: min(oracle_lift_tries, len(true_rows))]
        else:
            order, ranking, _ = select.rank(
                method, found, method_rng, scorer, physics, config.select
            )
        chosen[method, model_id_of(scorer)] = (int(order[0]), float(ranking[order[0]]))
    sample_rng = np.random.default_rng([config.select.seed, SAMPLE_STREAM])
    sampled = np.sort(
        sample_rng.choice(true_rows, size=min(sample_lifts, len(true_rows)), replace=False)
    )
    lifted: dict[int, tuple] = {}
    if lift:
        picked = np.array([row for row, _ in chosen.values()], dtype=np.int64)
        todo = np.unique(np.concatenate([picked[labels["true_pair"][picked]], sampled]))
        lifted = lift_rows(truth.mesh, grasp_labels, found, poses, todo, physics, gripper)
        for start in range(0, len(lift_order), ORACLE_LIFT_BATCH):  # until one holds
            if any(lifted[int(r)][0] for r in lift_order[:start]):
                lift_order = lift_order[:start]
                break
            batch = np.array(
                [r for r in lift_order[start : start + ORACLE_LIFT_BATCH] if int(r) not in lifted],
                dtype=np.int64,
            )
            lifted.update(
                lift_rows(truth.mesh, grasp_labels, found, poses, batch, physics, gripper)
            )
        if ("oracle_lift", None) in chosen and len(lift_order):
            held = np.flatnonzero([lifted[int(r)][0] for r in lift_order])
            taken = int(held[0]) if len(held) else 0
            row = int(lift_order[taken])
            if len(held):
                lift_order = lift_order[: taken + 1]  # the tries it took
            chosen["oracle_lift", None] = (row, float(np.asarray(payload_kg)[row]))
    rows = np.array([row for row, _ in chosen.values()], dtype=np.int64)  # (k,) picked pairs
    payloads = _payloads(grasp_labels, found, labels, np.unique(rows), physics)
    colliding = np.unique(rows[~labels["collision_free"][rows]])
    parts = {}
    if len(colliding):
        both = np.concatenate([found.index_a[colliding], found.index_b[colliding]])
        hit = candidates.part_collisions(
            truth.mesh, gripper, poses[both], sampling.approach_distance_m
        )
        for k, row in enumerate(colliding):
            parts[int(row)] = _collision_part(
                hit,
                k,
                len(colliding),
                labels,
                int(row),
                found.grasps.occluded,
                found.index_a[row],
                found.index_b[row],
            )
    picks = []
    for (method, model_id), (row, ranking_score) in chosen.items():
        picks.append(
            _pick(
                method,
                model_id,
                row,
                ranking_score,
                found,
                poses,
                labels,
                lifted.get(row),
                parts.get(row),
                lift,
                payloads.get(row),
            )
        )
    summary = _candidate_summary(found, labels)
    if lift:
        summary["n_sampled_lifts"] = len(sampled)
        summary["n_sampled_lifted"] = int(sum(lifted[int(r)][0] for r in sampled))
        summary["sampled"] = [
            {
                "score": _finite(labels["score"][r]),
                "label": int(labels["label"][r]),
                "lifted": lifted[int(r)][0],
            }
            for r in sampled
        ]
        if ("oracle_lift", None) in chosen:
            summary["oracle_lift_tries"] = len(lift_order)
            summary["oracle_lift_held"] = int(sum(lifted[int(r)][0] for r in lift_order))
    return SceneJudgement(picks, summary, labels)


COLLISION_PARTS = ("pad_near", "pad_far", "linkage", "palm", "approach", "table", "gripper")


def _collision_part(
    hit: dict[str, np.ndarray],
    k: int,
    n: int,
    labels: dict[str, np.ndarray],
    row: int,
    occluded: np.ndarray,
    grasp_a: int,
    grasp_b: int,
) -> str:
    """'+'-joined parts of a colliding pick (``COLLISION_PARTS``, in that order): for each
    gripper hitting the mesh, its parts at the grasp pose — pad_near (the +x pad, on the seed
    contact's side), pad_far (the −x pad, the side selection may not have seen), linkage, palm —
    or approach when only the sweep hits; then table, gripper (the two grippers overlap)."""
    found: set[str] = set()
    for side, offset in (("a", 0), ("b", n)):
        if not labels[f"mesh_collision_{side}"][row]:
            continue
        for part, name in (("pad_pos", "pad_near"), ("pad_neg", "pad_far")):
            if hit[part][offset + k]:
                found.add(name)
        for part in ("linkage", "palm"):
            if hit[part][offset + k]:
                found.add(part)
        if hit["sweep_only"][offset + k]:
            found.add("approach")
    if labels["table_collision"][row]:
        found.add("table")
    if labels["gripper_collision"][row]:
        found.add("gripper")
    return "+".join(p for p in COLLISION_PARTS if p in found)


def failure_of(labels: dict[str, np.ndarray], row: int, lifted) -> str | None:
    """The first cause (``FAILURES``) by which candidate ``row``'s pick fails on the mesh, or
    None for a success; ``lifted``: its ``lift_rows`` outcome, None where it was not lifted."""
    if not labels["collision_free"][row]:
        return "collision"
    if not labels["contacts_found"][row]:
        return "no_contact"
    if not labels["force_closure"][row]:
        return "no_closure"
    if lifted is not None and not lifted[0]:
        return "slip"
    return None


def _finite(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def _pick(
    method: str,
    model_id: str | None,
    row: int,
    ranking_score: float,
    found,
    poses: np.ndarray,
    labels: dict[str, np.ndarray],
    lifted,
    part: str | None,
    lift: bool,
    max_payload_kg: float | None,
) -> dict:
    a, b = int(found.index_a[row]), int(found.index_b[row])
    occluded = found.grasps.occluded
    failure = failure_of(labels, row, lifted)
    true_pair = bool(labels["true_pair"][row])
    return {
        "method": method,
        "model_id": model_id,
        "status": "ok",
        "reason": None,
        "n_object_voxels": int(found.counts["voxels"]),
        "n_grasps": int(found.counts["grasps"]),
        "n_candidates": int(found.counts["pairs"]),
        "selected_score": _finite(ranking_score),
        "analytic_score": _finite(found.analytic["score"][row]),
        "mirrored": bool(found.analytic["mirrored"][row]),
        "far_unseen": bool(occluded[a] | occluded[b]),
        "T_object_tcp_a": poses[a].reshape(16).tolist(),
        "T_object_tcp_b": poses[b].reshape(16).tolist(),
        "mesh_collision": bool(labels["mesh_collision_a"][row] | labels["mesh_collision_b"][row]),
        "table_collision": bool(labels["table_collision"][row]),
        "gripper_collision": bool(labels["gripper_collision"][row]),
        "collision_free": bool(labels["collision_free"][row]),
        "collision_part": part,
        "contacts_found": bool(labels["contacts_found"][row]),
        "antipodal": bool(labels["antipodal"][row]),
        "force_closure": bool(labels["force_closure"][row]),
        "omega": _finite(labels["omega"][row]),
        "lambda_min": _finite(labels["lambda_min"][row]),
        "msv": _finite(labels["msv"][row]),
        "cos_theta_g": _finite(labels["cos_theta_g"][row]),
        "score": _finite(labels["score"][row]),
        "label": int(labels["label"][row]),
        "good": bool(labels["good"][row]),
        "max_payload_kg": max_payload_kg,
        "lifted": None if lifted is None else lifted[0],
        "lift_rise_m": None if lifted is None else _finite(lifted[1]),
        "lift_slip_m": None if lifted is None else lifted[2],
        "pads_touching": None if lifted is None else lifted[3],
        "success": bool(true_pair and lift and lifted is not None and lifted[0]),
        "failure": failure if lift or failure != "slip" else None,
    }


def failed_pick(method: str, failure: str, reason: str) -> dict:
    pick: dict[str, Any] = {name: None for name in PICK_COLUMNS}
    pick.update(
        method=method,
        status=failure,
        reason=reason,
        n_object_voxels=0,
        n_grasps=0,
        n_candidates=0,
        mesh_collision=False,
        table_collision=False,
        gripper_collision=False,
        collision_free=False,
        contacts_found=False,
        antipodal=False,
        force_closure=False,
        label=-1,
        good=False,
        success=False,
        failure=failure,
    )
    return pick


def _payload_ranking(
    grasp_labels, found, labels: dict[str, np.ndarray], physics: PhysicsConfig, n_exact: int
) -> np.ndarray:
    """(m,) float — exact max payload [kg] of the ``n_exact`` true pairs of lowest certified
    lower bound on the peak force (``payload.screen_lower``, cheap and vectorised: the pairs
    that may need the least force); NaN for every other pair."""
    from da2_tasks.physics import payload

    out = np.full(len(labels["score"]), np.nan)
    true = np.flatnonzero(labels["true_pair"])
    if len(true) == 0:
        return out
    points, normals = candidates.pair_contacts(
        grasp_labels, found.index_a[true], found.index_b[true]
    )
    lower = payload.screen_lower(points, normals, physics)  # (t,) N/kg, inf: infeasible
    best = np.argsort(lower, kind="stable")[:n_exact]
    exact = payload.solve_payload(points[best], normals[best], physics)
    out[true[best]] = exact.max_payload_kg
    return out


def _payloads(
    grasp_labels, found, labels: dict[str, np.ndarray], rows: np.ndarray, physics: PhysicsConfig
) -> dict[int, float]:
    """Exact max payload [kg] of the given pairs with force closure ({row: kg})."""
    from da2_tasks.physics import payload

    rows = rows[labels["force_closure"][rows]]
    if len(rows) == 0:
        return {}
    points, normals = candidates.pair_contacts(
        grasp_labels, found.index_a[rows], found.index_b[rows]
    )
    exact = payload.solve_payload(points, normals, physics)
    return {int(r): float(v) for r, v in zip(rows, exact.max_payload_kg, strict=True)}


def _candidate_summary(found, labels: dict[str, np.ndarray]) -> dict:
    """How good the scene's candidate set is, judged exactly."""
    occluded = found.grasps.occluded
    far_unseen = occluded[found.index_a] | occluded[found.index_b]
    return {
        "status": "ok",
        "n_candidates": len(labels["score"]),
        "n_collision_free": int(labels["collision_free"].sum()),
        "n_true": int(labels["true_pair"].sum()),
        "n_good": int(labels["good"].sum()),
        "n_far_unseen": int(far_unseen.sum()),
        "n_far_unseen_collide": int((far_unseen & ~labels["collision_free"]).sum()),
        "n_grasps": int(found.counts["grasps"]),
        "n_grasps_far_unseen": int(occluded.sum()),
        **{f"count_{k}": int(v) for k, v in found.counts.items()},
    }


PICK_COLUMNS = (
    "method",
    "model_id",
    "status",
    "reason",
    "n_object_voxels",
    "n_grasps",
    "n_candidates",
    "selected_score",
    "analytic_score",
    "mirrored",
    "far_unseen",
    "T_object_tcp_a",
    "T_object_tcp_b",
    "mesh_collision",
    "table_collision",
    "gripper_collision",
    "collision_free",
    "collision_part",
    "contacts_found",
    "antipodal",
    "force_closure",
    "omega",
    "lambda_min",
    "msv",
    "cos_theta_g",
    "score",
    "label",
    "good",
    "max_payload_kg",
    "lifted",
    "lift_rise_m",
    "lift_slip_m",
    "pads_touching",
    "success",
    "failure",
)


def camera_views(
    renderer,
    mesh,
    mesh_key: str,
    pose_world_object: np.ndarray,
    poses_world_camera: Sequence[np.ndarray | None] | np.ndarray | None,
    intrinsics,
    config: SceneConfig,
    rngs: list[np.random.Generator],
) -> list:
    """Each camera's full cloud (``camera_cloud``) as a ``cloud.CameraView`` posed in the first
    camera's frame: what the paper's rig gives selection.

    poses_world_camera : (c, 4, 4) T_world_camera (OpenCV); rngs : one depth-noise generator
    per camera. Returns c views, the first at the identity.
    """
    from da2_tasks.learning.cloud import CameraView, CloudError
    from da2_tasks.transforms import invert_rigid

    if poses_world_camera is None or any(pose is None for pose in poses_world_camera):
        raise CloudError("the scene has no pose for every camera (a second camera is missing)")
    poses = np.asarray(poses_world_camera, dtype=np.float64).reshape(-1, 4, 4)
    for number, pose in enumerate(poses, start=1):
        if not np.isfinite(pose).all():
            raise CloudError(f"camera {number}: its pose is not finite")
    pose_reference_world = invert_rigid(poses[0])
    return [
        CameraView(
            camera_cloud(
                renderer, mesh, mesh_key, pose_world_object, pose, intrinsics, config, rng
            ),
            np.eye(4) if k == 0 else pose_reference_world @ pose,  # the first: exactly I
            intrinsics,
        )
        for k, (pose, rng) in enumerate(zip(poses, rngs, strict=True))  # the rig's cameras
    ]

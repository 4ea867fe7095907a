"""Best-pair selection on a raw camera cloud (docs/spec.md §8): cloud → top-k pairs as two
T_cam_tcp.

``select_pairs(clouds, ...)`` runs the geometry of ``learning.cloud`` (support plane, object,
canonical frame, voxels, normals, single grasps, collision-free pairs) once — on one bare camera
cloud, or on the rig's posed camera views fused (``cloud.CameraView``) — and ranks the candidate
pairs by one or more methods:

- ``model``: a checkpoint's P(success) (posed) or P(good) (siamese, paper), by
  ``scoring.score_candidates``. Crops are the voxels in each grasp's closing volume
  (``features.crop_index``), ``points_per_gripper`` drawn per grasp, scaled by the checkpoint's
  ``scale_m``. Siamese and posed encode each grasp once and run the head over the pairs; the
  paper model runs per pair (at most ``max_model_pairs``, a random subset).
- ``analytic``: analytic-from-cloud, the docs/spec.md §5 measures from the cloud's contacts and
normals
  (``cloud.analytic_pair_scores``); force-closure pairs first, then by Q.
- ``random``: a uniformly random feasible pair (the closed loop's reference).
- ``analytic_payload``: the force-optimised payload of the cloud's contacts
  (``cloud.analytic_pair_payload``, centre of mass by ``payload_com``), exact for the
  ``payload_candidates`` cloud-force-closure pairs of lowest certified peak-force bound; then Q.

Ties are broken by a seeded random key, never by index order (docs/spec.md §8 trap). Poses are
returned
as ``T_cam_tcp = T_cam_canonical · T_canonical_tcp``. torch is imported only by the model scorer.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from da2_tasks.config import PhysicsConfig, ScoreConfig, SelectConfig
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.learning import cloud as cloud_ops
from da2_tasks.learning.cloud import CloudError, NoFeasiblePair

METHODS = ("model", "analytic", "random", "analytic_payload", "analytic_lift", "model_lift")
LIFT_CHECKED = {"analytic_lift": "analytic_payload", "model_lift": "model"}  # method → its base
KERNEL_VERSION = "select-3"  # bump when ranking or the returned poses change


@dataclass(frozen=True)
class Candidates:
    """The geometry shared by every method: the prepared cloud, its grasps and feasible pairs."""

    cloud: cloud_ops.PreparedCloud
    grasps: cloud_ops.CloudGrasps
    index_a: np.ndarray
    index_b: np.ndarray
    analytic: dict[str, np.ndarray]
    timings: dict[str, float]
    counts: dict[str, int]
    gripper: Gripper  # the grasps': bounds rank's contact forces, and is the cloud lift's

    @property
    def max_width_m(self) -> float:
        """The gripper's opening [m]: where the cloud's contacts are sought."""
        return self.gripper.max_width_m


@dataclass(frozen=True)
class Selection:
    """The top-k pairs of one method, best first.

    pose_camera_canonical : (4, 4) T_cam_canonical (the estimated canonical frame)
    poses_a, poses_b : (k, 4, 4) T_cam_tcp of the two grippers
    canonical_a, canonical_b : (k, 4, 4) T_canonical_tcp
    grasp_a, grasp_b : (k,) rows of ``Candidates.grasps``
    ranking_score : (k,) what the method ranked by (P(good), Q, or a random key)
    scores : (k,) arrays: p_bad/p_medium/p_good (model), and the analytic measures
    """

    method: str
    pose_camera_canonical: np.ndarray
    poses_a: np.ndarray
    poses_b: np.ndarray
    canonical_a: np.ndarray
    canonical_b: np.ndarray
    grasp_a: np.ndarray
    grasp_b: np.ndarray
    ranking_score: np.ndarray
    scores: dict[str, np.ndarray] = field(default_factory=dict)


Clouds = np.ndarray | Sequence[cloud_ops.CameraView]


def prepare(clouds: Clouds, config: SelectConfig, rng: np.random.Generator):
    """Steps 1–5 of ``learning.cloud`` on one bare cloud or on posed camera views.

    clouds : (n, 3) — one camera's cloud in its frame (OpenCV) [m], with no intrinsics, so no
        free-space test (``cloud.prepare_cloud``); or ``cloud.CameraView``s (the rig's cameras,
        fused or the first alone per ``config.cameras``; ``cloud.prepare_views``)
    """
    if isinstance(clouds, np.ndarray):
        return cloud_ops.prepare_cloud(clouds, config, rng)
    return cloud_ops.prepare_views(list(clouds), config, rng)


def find_candidates(
    clouds: Clouds,
    gripper: Gripper,
    config: SelectConfig,
    msv_max: float,
    score: ScoreConfig = ScoreConfig(),
    rng: np.random.Generator | None = None,
) -> Candidates:
    """Steps 1–8 of ``learning.cloud`` on the clouds (``prepare``); NoFeasiblePair when no pair.

    msv_max : σ_m normaliser [m]
    """
    rng = np.random.default_rng(config.seed) if rng is None else rng
    timings: dict[str, float] = {}
    start = time.perf_counter()
    cloud = prepare(clouds, config, rng)
    timings.update({f"prepare_{k}": v for k, v in cloud.timings.items()})
    timings["prepare"] = time.perf_counter() - start
    start = time.perf_counter()
    grasps = cloud_ops.cloud_grasps(cloud, gripper, config, rng)
    timings["grasps"] = time.perf_counter() - start
    start = time.perf_counter()
    index_a, index_b = cloud_ops.candidate_pairs(grasps.poses, gripper, config)
    timings["pairs"] = time.perf_counter() - start
    counts = {**cloud.counts, **grasps.counts, "pairs": len(index_a)}
    if len(index_a) == 0:
        raise NoFeasiblePair(
            f"no feasible pair: {grasps.counts['grasps']} collision-free grasps on "
            f"{cloud.counts['voxels']} object voxels, no two of them at "
            f"≥ {config.min_pair_distance_m} m without gripper overlap"
        )
    start = time.perf_counter()
    analytic = cloud_ops.analytic_pair_scores(
        cloud.points,
        cloud.normals,
        grasps.poses,
        index_a,
        index_b,
        msv_max,
        gripper.max_width_m,
        score,
        config.contact_radius_m,
        config.omega_max,
        config.lambda_eps_m2,
    )
    timings["analytic"] = time.perf_counter() - start
    return Candidates(cloud, grasps, index_a, index_b, analytic, timings, counts, gripper)


class ModelScorer:
    """A checkpoint's P(good) over candidate pairs (torch imported here only)."""

    def __init__(self, path, gripper: Gripper, config: SelectConfig):
        from da2_tasks.learning.checkpoint import CheckpointError, load_checkpoint

        self.model, self.meta = load_checkpoint(path)
        if self.meta.gripper != gripper.name:
            raise CheckpointError(
                f"{path}: trained for gripper {self.meta.gripper!r}, not {gripper.name!r}"
            )
        if abs(self.meta.voxel_size_m - config.voxel_size_m) > 1e-12:
            raise CheckpointError(
                f"{path}: trained on a {self.meta.voxel_size_m} m voxel grid, selection uses "
                f"{config.voxel_size_m} m"
            )
        self.gripper = gripper
        self.config = config

    @property
    def model_id(self) -> str:
        return self.meta.model_id

    def probabilities(self, candidates: Candidates, rng: np.random.Generator) -> np.ndarray:
        """(m, 4) float64 P(bad, medium, good, success) per candidate pair (P(success) NaN for a
        model without it; NaN rows: not scored)."""
        from da2_tasks.learning import scoring

        poses = candidates.grasps.poses
        crops, counts = scoring.grasp_crops(
            candidates.cloud.points,
            poses,
            self.gripper,
            self.meta.points_per_gripper,
            self.meta.scale_m,
            rng,
        )
        index_a, index_b = candidates.index_a, candidates.index_b
        m = len(index_a)
        rows = np.arange(m)
        if self.meta.model_config.kind == "paper" and m > self.config.max_model_pairs:
            rows = np.sort(rng.choice(m, size=self.config.max_model_pairs, replace=False))
        out = np.full((m, 4), np.nan)
        out[rows] = scoring.pair_outputs(
            self.model, crops, poses, index_a[rows], index_b[rows], self.config.model_batch, counts
        )
        return out


def rank(
    method: str,
    candidates: Candidates,
    rng: np.random.Generator,
    scorer: ModelScorer | None = None,
    physics: PhysicsConfig = PhysicsConfig(),
    config: SelectConfig = SelectConfig(),
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Order of the candidate pairs for one method, best first.

    method : one of ``METHODS``; 'analytic_lift' and 'model_lift' are 'analytic_payload' and
        'model' with the pair their lift check on the cloud chose moved to the front
        (``cloud_lift.lift_checked``: of the tries that hold, the one of least sag; when none
        does, model_lift's fallback order's held try of least ω)
    physics, config : the payload model, the lift simulator and their budgets
    Returns order (m,), the ranking score (m,) and extra per-pair arrays (model probabilities).
    """
    from da2_tasks.physics.payload import gripper_limited

    # no contact presses harder than its jaw can
    physics = gripper_limited(physics, candidates.gripper.force_limit_n)
    if method in LIFT_CHECKED:  # the base's order, the pair its lift check on the cloud chose first
        from da2_tasks.learning.cloud_lift import lift_checked

        base, ranking, base_extra = rank(
            LIFT_CHECKED[method], candidates, rng, scorer, physics, config
        )
        fallback = None
        if method == "model_lift" and config.cloud_lift_fallback != "none":
            fallback, _, _ = rank(
                config.cloud_lift_fallback, candidates, rng, None, physics, config
            )
        order, lifted, rise = lift_checked(candidates, base, physics, config, fallback)
        return order, ranking, {**base_extra, "cloud_lifted": lifted, "cloud_rise_m": rise}
    m = len(candidates.index_a)
    tie = rng.random(m)  # seeded tie-break: never the index order
    extra: dict[str, np.ndarray] = {}
    if method == "model":
        from da2_tasks.learning.scoring import ranking_column

        if scorer is None:
            raise ValueError("method 'model' needs a checkpoint")
        probs = scorer.probabilities(candidates, rng)
        extra = {"p_bad": probs[:, 0], "p_medium": probs[:, 1], "p_good": probs[:, 2]}
        if np.isfinite(probs[:, 3]).any():
            extra["p_success"] = probs[:, 3]
        ranking = ranking_column(probs)
        key = np.nan_to_num(ranking, nan=-1.0)
        order = np.lexsort((tie, -key))
        return order, ranking, extra
    if method == "analytic":
        q = candidates.analytic["score"]
        fc = candidates.analytic["force_closure"]
        order = np.lexsort((tie, -np.nan_to_num(q, nan=-np.inf), ~fc))
        return order, q, extra
    if method == "random":
        return np.argsort(tie), tie, extra
    if method == "analytic_payload":
        grasps = candidates.grasps
        kg = cloud_ops.analytic_pair_payload(
            candidates.cloud.points,
            candidates.cloud.normals,
            grasps.poses,
            candidates.index_a,
            candidates.index_b,
            candidates.analytic["force_closure"],
            physics,
            config.payload_candidates,
            candidates.max_width_m,
            config.contact_radius_m,
            cloud_ops.centre_of_mass(np.asarray(candidates.cloud.points), config.payload_com),
        )
        q = np.nan_to_num(candidates.analytic["score"], nan=-np.inf)
        fc = candidates.analytic["force_closure"]
        order = np.lexsort((tie, -q, -np.nan_to_num(kg, nan=-np.inf), ~fc))
        return order, kg, extra
    raise ValueError(f"unknown selection method {method!r}; choose one of {METHODS}")


def top_pairs(
    method: str,
    candidates: Candidates,
    top_k: int,
    rng: np.random.Generator,
    scorer: ModelScorer | None = None,
    physics: PhysicsConfig = PhysicsConfig(),
    config: SelectConfig = SelectConfig(),
) -> Selection:
    """The method's top-k pairs of the candidates as a Selection (physics, config: as ``rank``)."""
    start = time.perf_counter()
    order, ranking, extra = rank(method, candidates, rng, scorer, physics, config)
    candidates.timings[f"rank_{method}"] = time.perf_counter() - start
    best = order[: max(1, top_k)]
    a, b = candidates.index_a[best], candidates.index_b[best]
    poses = candidates.grasps.poses
    camera = candidates.cloud.pose_camera_canonical
    scores = {name: values[best] for name, values in extra.items()}
    for name in ("score", "omega", "msv", "cos_theta_g", "force_closure", "mirrored"):
        scores[f"analytic_{name}"] = candidates.analytic[name][best]
    return Selection(
        method=method,
        pose_camera_canonical=camera,
        poses_a=np.einsum("ij,njk->nik", camera, poses[a]),
        poses_b=np.einsum("ij,njk->nik", camera, poses[b]),
        canonical_a=poses[a],
        canonical_b=poses[b],
        grasp_a=a,
        grasp_b=b,
        ranking_score=ranking[best],
        scores=scores,
    )


def select_pairs(
    clouds: Clouds,
    gripper: Gripper,
    config: SelectConfig,
    msv_max: float,
    methods: tuple[str, ...] = ("analytic",),
    top_k: int | None = None,
    scorer: ModelScorer | None = None,
    score: ScoreConfig = ScoreConfig(),
    physics: PhysicsConfig = PhysicsConfig(),
) -> tuple[Candidates, dict[str, Selection]]:
    """The whole pipeline: candidates once, then each method's top-k.

    Raises CloudError (bad cloud, no support plane) or NoFeasiblePair (a CloudError too).
    """
    rng = np.random.default_rng(config.seed)
    candidates = find_candidates(clouds, gripper, config, msv_max, score, rng)
    k = config.top_k if top_k is None else top_k
    selections = {}
    for method in methods:
        method_rng = np.random.default_rng([config.seed, METHODS.index(method) + 1])
        selections[method] = top_pairs(method, candidates, k, method_rng, scorer, physics, config)
    return candidates, selections


__all__ = [
    "METHODS",
    "Candidates",
    "CloudError",
    "ModelScorer",
    "NoFeasiblePair",
    "Selection",
    "find_candidates",
    "rank",
    "select_pairs",
    "top_pairs",
]

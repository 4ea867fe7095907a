"""Selection's own lift check: the simulator of ``da2 lift`` run on the camera cloud alone.

A pair that closes on the cloud and holds its weight on paper may still slip: the payload model
knows the contact normals, not the shape between the pads. Methods ``analytic_lift`` and
``model_lift`` therefore lift their base order's first pairs (``analytic_payload``'s, the
model's) in MuJoCo, on what the cameras saw: each grasp's collision part is the convex hull of
the cloud's voxels near its contact segment (``physics.lift.simulate_patches``, the same patches
the dataset's lifts build from a fine mesh), its contacts where the fingers meet the cloud
(``cloud.cloud_contacts``, mirrored where one side is unseen), the centre of mass estimated from
the cloud (``cloud.centre_of_mass``: its convex hull's centroid across the table by default),
the inertia that of the cloud's bounding box at the lifted mass. Of the base's tries that hold,
the one the object sags least in (the greatest rise of its centre of mass) comes first — or the
first that holds, by choice; when none does, a fallback order's first pairs are lifted with a
margin above the payload, and of them that hold the one whose closure on the cloud is firmest
(least ω) comes first — or the first that holds; the rest keep their order. No mesh, no true
pose: what a robot could run before it moves.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from da2_tasks.config import PhysicsConfig, SelectConfig
from da2_tasks.learning import cloud as cloud_ops

KERNEL_VERSION = "cloud-lift-3"  # bump when the cloud's lift scene or the order it gives change


def cloud_lifts(
    candidates,
    rows: np.ndarray,
    physics: PhysicsConfig,
    config: SelectConfig,
    mass_factor: float,
    centre: np.ndarray | None = None,
):
    """Simulated lifts of candidate pairs ``rows`` on the cloud, of an object ``mass_factor`` ×
    ``physics.payload_kg`` heavy: held (len(rows),) bool and the rise of the object's centre of
    mass (len(rows),) [m] (``physics.lift.LiftResult.rise_m``; NaN where a contact was not
    found on the cloud: not lifted).

    physics : as ``select.rank`` gives it, already bounded by the gripper's force limit
    centre : the cloud's ``cloud.centre_of_mass`` by ``config.cloud_lift_com`` (None: computed here;
        a caller lifting batches of one cloud passes it once)"""
    from da2_tasks.physics import lift

    rows = np.asarray(rows, dtype=np.int64)
    if len(rows) == 0:
        return np.zeros(0, dtype=bool), np.zeros(0)
    points = np.asarray(candidates.cloud.points, dtype=np.float64)
    grasps = np.unique(np.concatenate([candidates.index_a[rows], candidates.index_b[rows]]))
    poses = candidates.grasps.poses[grasps]
    c1, c2, _, _, found, _ = cloud_ops.cloud_contacts(
        points,
        candidates.cloud.normals,
        poses,
        candidates.max_width_m,
        config.contact_radius_m,
    )
    at = np.searchsorted(grasps, [candidates.index_a[rows], candidates.index_b[rows]])  # (2, r)
    held, rise = np.zeros(len(rows), dtype=bool), np.full(len(rows), np.nan)
    known = found[at[0]] & found[at[1]]
    if not known.any():
        return held, rise
    a, b = at[0][known], at[1][known]
    if centre is None:  # the lift's frame: origin at the estimated centre of mass
        centre = cloud_ops.centre_of_mass(points, config.cloud_lift_com)
    contacts = np.stack([c1[a], c2[a], c1[b], c2[b]], axis=1) - centre  # (r, 4, 3)
    pair_poses = np.stack([poses[a], poses[b]], axis=1)
    pair_poses[..., :3, 3] -= centre
    extents = points.max(axis=0) - points.min(axis=0)
    heavier = dataclasses.replace(physics, payload_kg=physics.payload_kg * mass_factor)
    result = lift.simulate_patches(
        points - centre,
        lift.box_inertia(extents, heavier.payload_kg),
        contacts,
        pair_poses,
        heavier,
        candidates.gripper,
    )
    held[known], rise[known] = result.success, result.rise_m
    return held, rise


def lift_checked(
    candidates,
    order: np.ndarray,
    physics: PhysicsConfig,
    config: SelectConfig,
    fallback: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``order`` with the pair chosen by its lift on the cloud moved to the front.

    Passes, each of pairs lifted ``cloud_lift_batch`` at a time: the first ``cloud_lift_tries``
    pairs of ``order`` that close on the cloud (analytic force closure, ``first_closing``),
    lifting ``cloud_lift_mass_factor`` × the payload; the same pairs again at
    ``cloud_lift_relaxed_factor`` (when lighter); then, with a ``fallback`` order, the first
    ``cloud_lift_tries`` of that order not tried yet, at ``cloud_lift_fallback_factor``. In the
    base order's passes ``cloud_lift_choice`` picks among the pairs that held: 'least_sag' lifts
    every try and takes the one whose centre of mass rose most (ties: the earlier in
    ``order``), 'first' stops at the first batch with a pair that held and takes it; in the
    fallback's pass ``cloud_lift_fallback_choice`` does: 'least_omega' lifts every try and takes
    the held one of least force-closure residual ω on the cloud (ties: the earlier), 'first' as
    above. None holding leaves the order as it was. Returns the order (m,), each pair's outcome
    (m,) float: 1 held, 0 slipped (in its last lift), NaN not tried, and where it held, the rise
    of the object's centre of mass in that lift (m,) [m] (NaN elsewhere).
    """
    order = np.asarray(order, dtype=np.int64)
    outcome, held_rise = np.full(len(order), np.nan), np.full(len(order), np.nan)
    closing = first_closing(candidates, order, config)
    passes = [(closing, config.cloud_lift_mass_factor, config.cloud_lift_choice)]
    if config.cloud_lift_relaxed_factor < config.cloud_lift_mass_factor:
        passes.append((closing, config.cloud_lift_relaxed_factor, config.cloud_lift_choice))
    if fallback is not None:
        more = first_closing(candidates, np.asarray(fallback, dtype=np.int64), config, closing)
        passes.append((more, config.cloud_lift_fallback_factor, config.cloud_lift_fallback_choice))
    centre = cloud_ops.centre_of_mass(np.asarray(candidates.cloud.points), config.cloud_lift_com)
    for rows, factor, choice in passes:
        for start in range(0, len(rows), config.cloud_lift_batch):
            batch = rows[start : start + config.cloud_lift_batch]
            held, rise = cloud_lifts(candidates, batch, physics, config, factor, centre)
            outcome[batch] = held
            held_rise[batch] = np.where(held, rise, np.nan)
            if choice == "first" and held.any():  # batches until one holds
                break
        # this pass's rises: an earlier pass over the same rows held none (else it returned)
        rises = held_rise[rows]
        at = choose(choice, np.isfinite(rises), rises, candidates.analytic["omega"][rows])
        if at is not None:
            chosen = rows[at]
            return np.concatenate([[chosen], order[order != chosen]]), outcome, held_rise
    return order, outcome, held_rise


def choose(choice: str, held: np.ndarray, rise: np.ndarray, omega: np.ndarray) -> int | None:
    """Which of one pass's tries the check takes, by ``choice`` (``SelectConfig``'s
    ``cloud_lift_choice`` / ``cloud_lift_fallback_choice``): 'least_sag' the held try whose
    centre of mass rose most, 'least_omega' the held try of least force-closure residual on the
    cloud (NaN: no closure known, last), 'first' the first held; ties go to the earlier try.

    held : (t,) bool, the tries in their order; rise : (t,) [m] and omega : (t,), the same tries
    Returns the position among the tries, None when none held. Pure: the closed loop's check and
    ``bench/bench_lift_records.py``'s replay of recorded lifts both take their pick from it.
    """
    at = np.flatnonzero(np.asarray(held, dtype=bool))
    if len(at) == 0:
        return None
    if choice == "least_sag":
        return int(at[np.argmax(np.nan_to_num(np.asarray(rise, float)[at], nan=-np.inf))])
    if choice == "least_omega":  # the firmest closure on the cloud
        return int(at[np.argmin(np.nan_to_num(np.asarray(omega, float)[at], nan=np.inf))])
    return int(at[0])


def first_closing(candidates, order, config: SelectConfig, tried=()) -> np.ndarray:
    """The first ``cloud_lift_tries`` pairs of ``order`` that close on the cloud and are not in
    ``tried`` (seen pairs first with ``cloud_lift_seen_first``)."""
    closing = order[candidates.analytic["force_closure"][order] & ~np.isin(order, tried)]
    if config.cloud_lift_seen_first:  # stable: seen pairs in their order, then mirrored ones
        closing = closing[np.argsort(candidates.analytic["mirrored"][closing], kind="stable")]
    return closing[: config.cloud_lift_tries]

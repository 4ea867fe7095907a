"""Force-optimised payload of a dual-arm grasp pair (the minimum-peak-force problem).

Per pair, with contacts ``p = [a.p1, a.p2, b.p1, b.p2]`` in the object frame (whose origin is
the object's centre of mass: the volume centroid of a watertight mesh, else the area-weighted
surface centroid — docs/spec.md §1) and inward cone axes ``c_i = −n_i`` (``n`` outward normals):

    minimise s   subject to   Σ_i G_i f_i = −w_gravity,
                              f_i ∈ K_i = {f : ‖f − (c_i·f) c_i‖ ≤ μ c_i·f},
                              ‖f_i‖ ≤ s,

with ``G_i = [I₃; [p_i]×]`` and ``w_gravity = (m g ĝ, 0)`` the weight of a mass m at the centre
of mass (no torque about it), ĝ = (0, 0, −1) (Boyd & Wegbreit, IEEE T-RO 2007). The optimal
peak force ``s*`` scales linearly with m, so one solve at 1 kg gives ``s*`` in N/kg and
``max_payload_kg = f_max / s*`` (0 when no force set holds the object), from which
``payload_ok = max_payload_kg ≥ payload_kg`` at any payload.

Each contact force is written in its contact frame, ``f_i = R_i u_i`` with ``R_i = [c_i t_i
b_i]`` orthonormal, ``u_i = (f_n, f_t, f_b)``: the cones become ``(μ f_n, f_t, f_b) ∈ SOC₃`` and
``(s, u_i) ∈ SOC₄`` (‖R u‖ = ‖u‖) with constant coefficients, and only the equality block
``G_i R_i`` changes from pair to pair. One Clarabel problem is therefore set up per batch with
a fixed sparsity pattern and updated in place (``DefaultSolver.update(A=…)``) for each pair.

Options (``PhysicsConfig``):

- soft-finger torsion ``torsion_m = e > 0``: each contact may also apply a moment τ about c_i,
  inside the elliptic cone ``‖(f_t, f_b, τ/e)‖ ≤ μ f_n`` (the variable is τ/e, whose wrench
  column is ``(0, e c_i)``); ``‖f_i‖`` bounds the force only;
- tilted-gravity margin ``tilt_deg = θ > 0``: the same s must also hold the weight when gravity
  is tilted by θ toward ``tilt_directions`` azimuths (a polygonal approximation of the cone of
  directions; each direction has its own force set). The stored forces are the nominal ones.

Per-contact force limits (mixed pairs, docs/grippers.md): with limits ``F_i`` (``contact_limits``:
each contact's own jaw, min(f_max, its gripper's ``force_limit_n``)) the bound becomes
``‖f_i‖ ≤ s w_i`` with ``w_i = F_i / f_max`` (``f_max`` the largest F_i, ``gripper_limited``), so
``max_payload_kg = f_max / s*`` is the largest mass at which every contact stays within its own
limit, and ``s*`` the peak force per kg with each contact's scaled by f_max / F_i. Without
limits every w_i is 1 and each step is the scalar problem's, bit for bit.

``screen_payload_ok`` decides ``payload_ok`` for most pairs of a batch without the conic solver,
from certified bounds ``L ≤ s* ≤ U``: U from an explicitly feasible force set (the minimum-norm
solution plus internal squeezing forces), L from weak duality (a few candidate duals, then
subgradient descent on the dual for the pairs still open). It never replaces the exact
optimum that the table stores.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from da2_tasks.config import PhysicsConfig

KERNEL_VERSION = "physics-1"  # bump when the payload optimisation changes its output


def gripper_limited(
    config: PhysicsConfig, force_limit_n: float, force_limit_b_n: float | None = None
) -> PhysicsConfig:
    """``config`` with its contact forces bounded by the gripper's jaw (``Gripper.force_limit_n``
    [N]): no contact presses harder than its jaw can, so the payload's per-contact limit is
    min(``f_max_n``, limit) and the simulated lifts' grip force min(``grip_force_n``, limit)
    (docs/grippers.md). Every gripper of the library holds ≥ 60 N, the defaults of both.

    force_limit_b_n : arm B's gripper's limit (mixed pairs): the bound is then the stronger
        jaw's, and each contact or jaw gets its own from ``contact_limits`` (the payload) or
        its gripper (the lifts, ``lift.arm_grip_forces``).
    """
    limit = float(force_limit_n)
    if force_limit_b_n is not None:
        limit = max(limit, float(force_limit_b_n))
    return dataclasses.replace(
        config,
        f_max_n=min(config.f_max_n, limit),
        grip_force_n=min(config.grip_force_n, limit),
    )


def contact_limits(
    config: PhysicsConfig, force_limit_n: float, force_limit_b_n: float
) -> np.ndarray:
    """Each contact's force limit [N], contact order a.p1, a.p2, b.p1, b.p2: min(``f_max_n``,
    the force limit of its grasp's gripper) — arm A's for grasp_a, arm B's for grasp_b (mixed
    pairs). ``config`` is the run's own (not yet ``gripper_limited``); the largest entry is
    ``gripper_limited(config, force_limit_n, force_limit_b_n).f_max_n``. (4,) float64."""
    a = min(config.f_max_n, float(force_limit_n))
    b = min(config.f_max_n, float(force_limit_b_n))
    return np.array([a, a, b, b])


def _weights(config: PhysicsConfig, limits_n: np.ndarray | None) -> np.ndarray:
    """w_i = F_i / f_max of each contact (4,): ones without per-contact limits. Raises
    ValueError on a limit that is not positive and finite."""
    if limits_n is None:
        return np.ones(4)
    limits = np.asarray(limits_n, dtype=np.float64).reshape(4)
    if not (np.isfinite(limits).all() and (limits > 0).all()):
        raise ValueError(f"per-contact force limits must be positive and finite, got {limits}")
    return limits / config.f_max_n


_SOLVED = {"Solved", "AlmostSolved"}
_INFEASIBLE = {"PrimalInfeasible", "AlmostPrimalInfeasible"}


@dataclass(frozen=True)
class PayloadResult:
    """The minimum-peak-force optimum of each pair at 1 kg.

    feasible : (m,) bool — a force set holds the object (solver status solved)
    peak_force_per_kg : (m,) float64 — s* [N/kg] (with per-contact limits: the largest
        ‖f_i‖ f_max / F_i); NaN when not feasible
    max_payload_kg : (m,) float64 — f_max / s* [kg]; 0 when not feasible
    forces : (m, 4, 3) float64 — optimal contact forces at 1 kg [N], object frame, contact
        order a.p1, a.p2, b.p1, b.p2; zeros when not feasible
    status : (m,) object — Clarabel's status ("Solved", "PrimalInfeasible", …)
    iterations : (m,) int32 — interior-point iterations
    """

    feasible: np.ndarray
    peak_force_per_kg: np.ndarray
    max_payload_kg: np.ndarray
    forces: np.ndarray
    status: np.ndarray
    iterations: np.ndarray

    def payload_ok(self, payload_kg: float) -> np.ndarray:
        """The DG16M-style label at ``payload_kg`` [kg]."""
        return self.feasible & (self.max_payload_kg >= payload_kg)


# ---------------------------------------------------------------------------------------------
# Geometry shared by the solver and the screen
# ---------------------------------------------------------------------------------------------


def contact_frames(axis: np.ndarray) -> np.ndarray:
    """Orthonormal frames ``R = [c t b]`` (columns) about unit cone axes c.

    axis : (..., 3) float64 — unit inward axes c = −n
    Returns (..., 3, 3) float64 with R[..., :, 0] = c and det R = +1.
    """
    c = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    helper = np.where(
        np.abs(c[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    t = np.cross(c, helper)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(c, t)
    return np.stack([c, t, b], axis=-1)


def gravity_directions(config: PhysicsConfig) -> np.ndarray:
    """Unit gravity directions the grasp must hold: −z, then the tilted ones. (L, 3)."""
    down = np.array([[0.0, 0.0, -1.0]])
    if config.tilt_deg <= 0.0:
        return down
    theta = np.radians(config.tilt_deg)
    azimuth = 2.0 * np.pi * np.arange(config.tilt_directions) / config.tilt_directions
    tilted = np.stack(
        [
            np.sin(theta) * np.cos(azimuth),
            np.sin(theta) * np.sin(azimuth),
            -np.cos(theta) * np.ones_like(azimuth),
        ],
        axis=1,
    )
    return np.concatenate([down, tilted])


def _cross_matrix_times(points: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """``p × v`` for each column v: points (m, 4, 3), vectors (m, 4, 3, k) → (m, 4, 3, k)."""
    return np.cross(points[..., :, None], vectors, axis=-2)


def equality_blocks(points: np.ndarray, frames: np.ndarray, torsion_m: float) -> np.ndarray:
    """``G_i R_i`` (and the torsion column) of each pair: (m, 6, 4·d), d = 3 (+1 with torsion)."""
    m = points.shape[0]
    force = frames  # (m, 4, 3, 3): rows of I₃ R
    moment = _cross_matrix_times(points, frames)  # [p]× R
    block = np.concatenate([force, moment], axis=2)  # (m, 4, 6, 3)
    if torsion_m > 0.0:
        torsion = np.concatenate([np.zeros_like(frames[..., 0]), torsion_m * frames[..., 0]], -1)
        block = np.concatenate([block, torsion[..., None]], axis=3)  # (m, 4, 6, 4)
    d = block.shape[3]
    return block.transpose(0, 2, 1, 3).reshape(m, 6, 4 * d)


# ---------------------------------------------------------------------------------------------
# Exact solve: Clarabel, one fixed-pattern problem updated per pair
# ---------------------------------------------------------------------------------------------


class _Layout:
    """Rows, cones and the CSC pattern of the conic problem for a configuration.

    x = [s, u_(load l, contact i, component k)]; rows: 6 equality rows per load, then per load
    and contact the friction cone (dim d) and the force bound (dim 4).
    """

    def __init__(self, config: PhysicsConfig, weights: np.ndarray) -> None:
        import clarabel

        self.d = 4 if config.torsion_m > 0.0 else 3
        self.loads = gravity_directions(config)
        n_load = len(self.loads)
        d = self.d
        self.n_var = 1 + n_load * 4 * d
        n_rows = n_load * (6 + 4 * d + 16)
        dense = np.zeros((n_rows, self.n_var))
        self.b = np.zeros(n_rows)
        cones = [clarabel.ZeroConeT(6 * n_load)]
        row = 6 * n_load
        for load in range(n_load):
            self.b[6 * load : 6 * load + 3] = -config.gravity * self.loads[load]  # −w_gravity
            dense[6 * load : 6 * load + 6, self._cols(load)] = 1.0  # pattern of G R
        for load in range(n_load):
            for contact in range(4):
                col = 1 + (load * 4 + contact) * d
                dense[row, col] = -config.mu
                for k in range(1, d):
                    dense[row + k, col + k] = -1.0
                cones.append(clarabel.SecondOrderConeT(d))
                row += d
                dense[row, 0] = -weights[contact]  # ‖f_i‖ ≤ s w_i
                for k in range(3):
                    dense[row + 1 + k, col + k] = -1.0
                cones.append(clarabel.SecondOrderConeT(4))
                row += 4
        self.cones = cones
        self.template = dense
        cols, rows = np.nonzero(dense.T)  # CSC order: column-major
        self.csc_rows, self.csc_cols = rows, cols
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=self.n_var))])

    def _cols(self, load: int) -> slice:
        return slice(1 + load * 4 * self.d, 1 + (load + 1) * 4 * self.d)

    def values(self, blocks: np.ndarray) -> np.ndarray:
        """The CSC values of A for each pair's equality blocks (m, 6, 4d) → (m, nnz)."""
        m = blocks.shape[0]
        full = np.broadcast_to(self.template, (m, *self.template.shape)).copy()
        for load in range(len(self.loads)):
            full[:, 6 * load : 6 * load + 6, self._cols(load)] = blocks
        return full[:, self.csc_rows, self.csc_cols]


def _settings(config: PhysicsConfig):
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False  # keeps the pattern fixed for in-place updates
    settings.input_sparse_dropzeros = False
    settings.max_threads = 1
    settings.tol_gap_abs = config.solver_tol
    settings.tol_gap_rel = config.solver_tol
    settings.tol_feas = config.solver_tol
    return settings


def solve_payload(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    contact_limits_n: np.ndarray | None = None,
) -> PayloadResult:
    """The exact minimum-peak-force optimum of each pair at 1 kg.

    points : (m, 4, 3) float64 — contacts about the centre of mass, object frame [m]
    normals : (m, 4, 3) float64 — outward unit normals
    contact_limits_n : (4,) each contact's force limit [N] (``contact_limits``; mixed pairs),
        relative to ``config.f_max_n``; None: ``f_max_n`` for every contact
    """
    import clarabel
    import scipy.sparse as sp

    points = np.asarray(points, dtype=np.float64)
    m = points.shape[0]
    frames = contact_frames(-np.asarray(normals, dtype=np.float64))
    layout = _Layout(config, _weights(config, contact_limits_n))
    values = layout.values(equality_blocks(points, frames, config.torsion_m))
    x = np.zeros((m, layout.n_var))
    status = np.empty(m, dtype=object)
    iterations = np.zeros(m, dtype=np.int32)
    if m:
        q = np.zeros(layout.n_var)
        q[0] = 1.0
        P = sp.csc_matrix((layout.n_var, layout.n_var))
        A = sp.csc_matrix((values[0], layout.csc_rows, layout.indptr), shape=layout.template.shape)
        solver = clarabel.DefaultSolver(P, q, A, layout.b, layout.cones, _settings(config))
        for k in range(m):  # one conic solve per pair: the solver's loop, not numpy's
            if k:
                solver.update(A=values[k])
            solution = solver.solve()
            status[k] = str(solution.status)
            iterations[k] = solution.iterations
            x[k] = solution.x
    feasible = np.isin(status, list(_SOLVED)) if m else np.zeros(0, dtype=bool)
    peak = np.where(feasible, x[:, 0], np.nan)
    u = x[:, 1 : 1 + 4 * layout.d].reshape(m, 4, layout.d)[..., :3]  # nominal load, forces
    forces = np.einsum("mijk,mik->mij", frames, u)
    forces[~feasible] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        max_payload = np.where(feasible, config.f_max_n / peak, 0.0)
    return PayloadResult(
        feasible=feasible,
        peak_force_per_kg=peak,
        max_payload_kg=max_payload,
        forces=forces,
        status=status,
        iterations=iterations,
    )


# ---------------------------------------------------------------------------------------------
# Screen: certified bounds L ≤ s* ≤ U, batched numpy
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScreenResult:
    """Certified bounds on s* [N/kg] and the decision they allow at a payload.

    lower, upper : (m,) float64 — L ≤ s* ≤ U (U = inf: no feasible force set found;
        L = inf: certified infeasible)
    decided : (m,) bool — the bounds settle payload_ok at the payload asked for
    payload_ok : (m,) bool — the label where decided (False elsewhere)
    """

    lower: np.ndarray
    upper: np.ndarray
    decided: np.ndarray
    payload_ok: np.ndarray


def _cone_support(v: np.ndarray, axis: np.ndarray, mu: float) -> np.ndarray:
    """h(v) = max {f·v : f ∈ K(axis, μ), ‖f‖ ≤ 1} (the support of cone ∩ unit ball).

    v, axis : (..., 3); axis unit. ‖v‖ when v lies in the cone, 0 in its polar cone, else
    ‖v‖ cos(angle(v, axis) − atan μ).
    """
    norm = np.linalg.norm(v, axis=-1)
    along = np.einsum("...k,...k->...", v, axis)
    across = np.sqrt(np.maximum(norm**2 - along**2, 0.0))
    half = np.arctan(mu)
    inside = across <= mu * along
    # ‖v‖ cos(φ − β) = along cos β + across sin β
    mixed = np.maximum(along * np.cos(half) + across * np.sin(half), 0.0)
    return np.where(inside, norm, mixed)


def _cone_ok(forces: np.ndarray, axis: np.ndarray, mu: float, slack: float) -> np.ndarray:
    along = np.einsum("...k,...k->...", forces, axis)
    across = np.linalg.norm(forces - along[..., None] * axis, axis=-1)
    return across <= mu * along - slack


def _grasp_matrix(points: np.ndarray) -> np.ndarray:
    """G = [G_1 … G_4] with G_i = [I₃; [p_i]×] of each pair: (m, 6, 12)."""
    m = points.shape[0]
    eye = np.broadcast_to(np.eye(3), (m, 4, 3, 3))
    moment = _cross_matrix_times(points, eye)
    return np.concatenate([eye, moment], axis=2).transpose(0, 2, 1, 3).reshape(m, 6, 12)


def _least_squares(points: np.ndarray, target: np.ndarray):
    """G, (GGᵀ)⁻¹ and the minimum-norm dual ``y₀ = (GGᵀ)⁻¹(−w)`` of each pair."""
    G = _grasp_matrix(points)
    gram = G @ G.transpose(0, 2, 1)
    gram_inv = np.linalg.inv(gram + 1e-12 * np.eye(6))
    return G, gram_inv, gram_inv @ target


def screen_lower(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    contact_limits_n: np.ndarray | None = None,
) -> np.ndarray:
    """A certified lower bound L ≤ s* [N/kg] by weak duality (nominal problem).

    For any y ∈ R⁶, ``−w·y = Σ f_i·G_iᵀy ≤ s Σ_i w_i h_i(G_iᵀy)`` with h_i the support function
    of K_i ∩ unit ball and w_i the contact's weight (1 without ``contact_limits_n``, as
    ``solve_payload``), so ``s* ≥ −w·y / Σ w_i h_i(G_iᵀy)``; ``Σ w_i h_i = 0 < −w·y`` certifies
    that no force set exists (L = inf). y is tried along the lifting force, the minimum-norm
    solution's dual ``(GGᵀ)⁻¹(−w)`` and mixes of both; ``s Σ w_i ≥ ‖Σ f_i‖ = m g`` always holds.
    """
    points = np.asarray(points, dtype=np.float64)
    axis = _unit_axes(normals)
    target = _target(config)
    G, _, y0 = _least_squares(points, target)
    return _lower_from(G, y0, axis, target, config, _weights(config, contact_limits_n))


def _unit_axes(normals: np.ndarray) -> np.ndarray:
    axis = -np.asarray(normals, dtype=np.float64)
    return axis / np.linalg.norm(axis, axis=-1, keepdims=True)


def _target(config: PhysicsConfig) -> np.ndarray:
    target = np.zeros(6)
    target[2] = config.gravity  # −w_gravity at 1 kg
    return target


def _dual_bound(G, y, axis, target, mu: float, weights: np.ndarray) -> np.ndarray:
    """``−w·y / Σ_i w_i h_i(G_iᵀy)`` (inf when Σ w h = 0 < −w·y: infeasible; 0 when −w·y ≤ 0)."""
    m = G.shape[0]
    v = np.einsum("mji,mj->mi", G, y).reshape(m, 4, 3)
    support = (_cone_support(v, axis, mu) * weights).sum(axis=1)
    gain = y @ target
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(gain > 0, np.where(support > 1e-12 * gain, gain / support, np.inf), 0.0)


def _lower_from(G, y0, axis, target, config: PhysicsConfig, weights: np.ndarray) -> np.ndarray:
    m = G.shape[0]
    lift = np.zeros((m, 6))
    lift[:, 2] = 1.0
    y0_unit = y0 / np.linalg.norm(y0, axis=1, keepdims=True)
    candidates = [lift, y0_unit] + [lift + t * y0_unit for t in (0.25, 1.0, 4.0)]
    lower = np.full(m, config.gravity / weights.sum())
    for y in candidates:
        lower = np.maximum(lower, _dual_bound(G, y, axis, target, config.mu, weights))
    return lower


def _support_gradient(v: np.ndarray, axis: np.ndarray, mu: float) -> np.ndarray:
    """A (sub)gradient of h(v) = max {f·v : f ∈ K, ‖f‖ ≤ 1}: its maximiser f*. (..., 3)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    along = np.einsum("...k,...k->...", v, axis)[..., None]
    perp = v - along * axis
    across = np.linalg.norm(perp, axis=-1, keepdims=True)
    half = np.arctan(mu)
    inside = across <= mu * along
    polar = along * np.cos(half) + across * np.sin(half) <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        edge = np.cos(half) * axis + np.sin(half) * np.nan_to_num(perp / across)
        return np.where(inside, np.nan_to_num(v / norm), np.where(polar, 0.0, edge))


def refine_lower(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    lower: np.ndarray,
    iterations: int = 40,
    contact_limits_n: np.ndarray | None = None,
) -> np.ndarray:
    """Tighten weak-duality lower bounds by subgradient descent on the dual.

    With ``−w·y`` fixed to 1 (y_fz = 1 / g), ``s* = 1 / min_y Σ_i w_i h_i(G_iᵀy)`` (strong
    duality); every iterate's ``1 / Σ w h`` is a valid bound, the best is kept. Starts from the
    lifting direction and the least-squares dual, whichever bounds better.
    """
    weights = _weights(config, contact_limits_n)
    points = np.asarray(points, dtype=np.float64)
    axis = _unit_axes(normals)
    target = _target(config)
    G, _, y0 = _least_squares(points, target)
    m = points.shape[0]
    lift = np.zeros((m, 6))
    lift[:, 2] = 1.0
    starts = [lift, y0]
    bounds = [_dual_bound(G, y, axis, target, config.mu, weights) for y in starts]
    y = np.where((bounds[1] > bounds[0])[:, None], starts[1], starts[0])
    y = y / (y @ target)[:, None]  # −w·y = 1
    best = np.maximum(lower, np.maximum(*bounds))
    scale = np.linalg.norm(y, axis=1, keepdims=True)
    for k in range(iterations):
        v = np.einsum("mji,mj->mi", G, y).reshape(m, 4, 3)
        maximiser = _support_gradient(v, axis, config.mu) * weights[:, None]
        grad = np.einsum("mji,mj->mi", G.transpose(0, 2, 1), maximiser.reshape(m, 12))
        grad[:, 2] = 0.0  # stay on −w·y = 1
        size = np.linalg.norm(grad, axis=1, keepdims=True)
        step = 0.2 * scale / np.sqrt(k + 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            y = y - np.nan_to_num(step * grad / size)
        best = np.maximum(best, _dual_bound(G, y, axis, target, config.mu, weights))
    return best


def screen_upper(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    grid: int = 16,
    contact_limits_n: np.ndarray | None = None,
) -> np.ndarray:
    """A certified upper bound U ≥ s* [N/kg] from an explicit force set (nominal problem).

    The minimum-norm solution ``f₀ = Gᵀ(GGᵀ)⁻¹(−w)`` plus internal squeezing forces
    ``α z_a + β z_b`` (each grasp's cone axes projected onto the null space of G, so the sum
    still balances gravity) on a (grid × grid) grid of (α, β); the best force set inside all
    cones (with a 1e-9 N slack) gives U = max_i ‖f_i‖ / w_i, inf when none is.
    """
    weights = _weights(config, contact_limits_n)
    points = np.asarray(points, dtype=np.float64)
    axis = _unit_axes(normals)
    target = _target(config)
    G, gram_inv, y0 = _least_squares(points, target)
    m = points.shape[0]
    f0 = np.einsum("mji,mj->mi", G, y0).reshape(m, 4, 3)

    def null_project(vec: np.ndarray) -> np.ndarray:
        flat = vec.reshape(m, 12)
        coef = np.einsum("mij,mjk,mk->mi", gram_inv, G, flat)
        return (flat - np.einsum("mji,mj->mi", G, coef)).reshape(m, 4, 3)

    squeeze_a = axis.copy()
    squeeze_a[:, 2:] = 0.0
    squeeze_b = axis.copy()
    squeeze_b[:, :2] = 0.0
    z_a, z_b = null_project(squeeze_a), null_project(squeeze_b)
    # squeezes up to 2 f_max / μ per kg-weight: beyond that no payload passes anyway
    alpha = np.linspace(0.0, 1.0, grid) ** 2 * 2.0 * config.f_max_n / config.mu  # [N]
    forces = (
        f0[:, None, None]
        + alpha[None, :, None, None, None] * z_a[:, None, None]
        + alpha[None, None, :, None, None] * z_b[:, None, None]
    )  # (m, grid, grid, 4, 3)
    ok = _cone_ok(forces, axis[:, None, None], config.mu, 1e-9).all(axis=-1)
    peak = np.sqrt((np.einsum("...k,...k->...", forces, forces) / weights**2).max(axis=-1))
    return np.where(ok, peak, np.inf).reshape(m, -1).min(axis=1)


def screen_bounds(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    contact_limits_n: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Certified bounds ``(L, U)``, ``L ≤ s* ≤ U`` [N/kg]: ``screen_lower``, ``screen_upper``."""
    limits = contact_limits_n
    return (
        screen_lower(points, normals, config, limits),
        screen_upper(points, normals, config, contact_limits_n=limits),
    )


def screen_payload_ok(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    payload_kg: float,
    contact_limits_n: np.ndarray | None = None,
) -> ScreenResult:
    """``payload_ok`` at ``payload_kg`` where the screen's bounds decide it.

    payload_ok ⇔ s* ≤ f_max / payload_kg: decided True when U meets that, False when L exceeds
    it. Only valid for the nominal problem (no torsion, no tilt). contact_limits_n : as
    ``solve_payload``.
    """
    if config.torsion_m > 0.0 or config.tilt_deg > 0.0:
        m = len(points)
        nothing = np.zeros(m, dtype=bool)
        return ScreenResult(np.zeros(m), np.full(m, np.inf), nothing, nothing)
    points = np.asarray(points, dtype=np.float64)
    limit = config.f_max_n / payload_kg
    margin = config.screen_margin * limit  # near the limit the exact solver decides
    normals = np.asarray(normals, dtype=np.float64)
    limits = contact_limits_n
    lower = screen_lower(points, normals, config, limits)
    no = lower > limit + margin
    upper = np.full(len(points), np.inf)
    maybe = np.flatnonzero(~no)  # U is needed only where L does not already say no
    if len(maybe):
        upper[maybe] = screen_upper(points[maybe], normals[maybe], config, contact_limits_n=limits)
    yes = upper <= limit - margin
    open_ = np.flatnonzero(~(yes | no))  # still open: tighten L on the dual
    if len(open_):
        lower[open_] = refine_lower(
            points[open_], normals[open_], config, lower[open_], contact_limits_n=limits
        )
        no = lower > limit + margin
    return ScreenResult(lower=lower, upper=upper, decided=yes | no, payload_ok=yes)


def decide_payload_ok(
    points: np.ndarray,
    normals: np.ndarray,
    config: PhysicsConfig,
    payload_kg: float,
    contact_limits_n: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``payload_ok`` at ``payload_kg``: the screen, then the exact solver for the rest
    (contact_limits_n : as ``solve_payload``).

    Returns (payload_ok (m,) bool, decided_by_screen (m,) bool).
    """
    limits = contact_limits_n
    screen = screen_payload_ok(points, normals, config, payload_kg, limits)
    ok = screen.payload_ok.copy()
    rest = np.flatnonzero(~screen.decided)
    if len(rest):
        exact = solve_payload(points[rest], normals[rest], config, limits)
        ok[rest] = exact.payload_ok(payload_kg)
    return ok, screen.decided

"""The nonlinear quarter-car plant, eq. (1)-(3) of the paper.

State ``x = [z_s, z_s', z_u, z_u']`` (m, m/s, m, m/s), absolute displacements
from static equilibrium. The actuator force ``u`` (N) acts between body and
wheel, positive pushing the body up; the road height ``z_r`` (m) enters through
the tire spring.

Two layers:

* numpy functions (``linear_matrices``, ``delta_f``, ``state_matrix``, the
  forces) that controllers and the filter are designed on;
* numba kernels that the single and the batched environment both call, so the
  physics exists once: one RK4 step (``_rk4`` on ``_rhs``, eq. 1-2), run for
  one car (``integrate_period``) or across a block of cars at once
  (``integrate_lanes``, which the compiler vectorises).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from susp_gym.models.base import layout, record_layout
from susp_gym.models.quarter_car import QUARTER_CAR, P, coefficients, dynamics, limit_values
from susp_gym.params import QuarterCarParams

# FMA contraction and reciprocal multiplication only: no flag that changes NaN or infinity handling.
FASTMATH = {"contract", "arcp"}

STATE_NAMES: tuple[str, ...] = QUARTER_CAR.state_names
STATE_UNITS: tuple[str, ...] = tuple(s.unit for s in QUARTER_CAR.states)
N_PARAMS = len(P)

# What the kernels record at every physics step (the end of each RK4 sub-step): the body
# acceleration with the force then acting (m/s^2), RSD and RTF. The scores are taken on it.
F = layout(("body_acc", "rsd", "rtf"), "PhysicsSample")
PHYSICS_RECORD = np.dtype([(name, np.float64) for name in F._fields])
"""One physics step's sample (:data:`F`) as a structured dtype: ``fine.view(PHYSICS_RECORD)[..., 0]``."""

# Rows of the lane block of integrate_lanes, one column per car: state, force (N), the
# process-noise accelerations (m/s^2), the car's packed parameters, out: the body
# acceleration at the end of the period (m/s^2); then, last because their length varies,
# the period's 2 n_sub + 1 road samples every h / 2 s, the state after each sub-step
# (4 n_sub, lane_history_row) and out: the 3 n_sub physics samples (F per sub-step).
if N_PARAMS != 10:
    raise ImportError(f"_lane_coefficients reads 10 packed parameters, the layout has {N_PARAMS}")
L, _ = record_layout((("x", 4), ("u", 1), ("w", 2), ("params", N_PARAMS), ("acc", 1), ("road", 0)), "LaneRows")


# --------------------------------------------------------------------------- #
# Design-side model (numpy), derived from the declaration
# --------------------------------------------------------------------------- #
def linear_matrices(params: QuarterCarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of eq. (3): ``x' = A_f x + B_f u + E z_r + Δf(x)``.

    Returns:
        ``(A_f, B_f, E)`` with shapes (4, 4), (4, 1) and (4, 1).
    """
    return QUARTER_CAR.linear_matrices(params)


def delta_f(x: np.ndarray, params: QuarterCarParams) -> np.ndarray:
    """The nonlinear term ``Δf(x)`` of eq. (3), shape (..., 4)."""
    return QUARTER_CAR.delta_f(x, params)


def state_matrix(x: np.ndarray, params: QuarterCarParams) -> np.ndarray:
    """The state-dependent matrix ``A_f(x)`` of eq. (15), with ``A_f(x) x = A_f x + Δf(x)``."""
    return QUARTER_CAR.state_matrix(x, params)


def body_acceleration(x: np.ndarray, u: np.ndarray | float, params: QuarterCarParams) -> np.ndarray:
    """Body acceleration ``z_s''`` (m/s^2) from eq. (1), for x of shape (..., 4)."""
    return QUARTER_CAR.body_accelerations(x, u, params)[..., 0]


# --------------------------------------------------------------------------- #
# Simulation kernels (numba), shared by the single and the batched env
# --------------------------------------------------------------------------- #
@njit(cache=True, inline="always")
def _rhs(
    z_s: float,
    v_s: float,
    z_u: float,
    v_u: float,
    u: float,
    z_r: float,
    w_s: float,
    w_u: float,
    q: tuple[float, ...],
) -> tuple[float, float, float, float]:
    # The model's x' (eq. 1-2) on scalars; q: the packed parameters as a tuple (a lane of a batch passes its own).
    x = (z_s, v_s, z_u, v_u)
    return dynamics(x, (u,), (z_r,), (w_s, w_u), coefficients(x, q), q)


@njit(cache=True, inline="always")
def _coefficients(p: np.ndarray) -> tuple[float, ...]:
    # The parameters _rhs takes: a packed array as a tuple (kept in registers, no array view).
    return to_fixed_tuple(p, N_PARAMS)


@njit(cache=True, inline="always")
def _rk4(
    a0: float,
    a1: float,
    a2: float,
    a3: float,
    u: float,
    r0: float,
    r1: float,
    r2: float,
    w_s: float,
    w_u: float,
    h: float,
    c: tuple[float, ...],
) -> tuple[float, float, float, float]:
    # One classical RK4 step of h; the road at the step's start, middle and end (r0, r1, r2); c as in _rhs.
    k10, k11, k12, k13 = _rhs(a0, a1, a2, a3, u, r0, w_s, w_u, c)
    return _rk4_from(a0, a1, a2, a3, k10, k11, k12, k13, u, r1, r2, w_s, w_u, h, c)


@njit(cache=True, inline="always")
def _rk4_from(
    a0: float,
    a1: float,
    a2: float,
    a3: float,
    k10: float,
    k11: float,
    k12: float,
    k13: float,
    u: float,
    r1: float,
    r2: float,
    w_s: float,
    w_u: float,
    h: float,
    c: tuple[float, ...],
) -> tuple[float, float, float, float]:
    # _rk4 given its first stage k1 = x'(start): the previous step's end, where the kernels
    # read the body acceleration anyway, so a sub-step costs four evaluations of _rhs as before.
    hh = 0.5 * h
    k20, k21, k22, k23 = _rhs(a0 + hh * k10, a1 + hh * k11, a2 + hh * k12, a3 + hh * k13, u, r1, w_s, w_u, c)
    k30, k31, k32, k33 = _rhs(a0 + hh * k20, a1 + hh * k21, a2 + hh * k22, a3 + hh * k23, u, r1, w_s, w_u, c)
    k40, k41, k42, k43 = _rhs(a0 + h * k30, a1 + h * k31, a2 + h * k32, a3 + h * k33, u, r2, w_s, w_u, c)
    s = h / 6.0
    return (
        a0 + s * (k10 + 2.0 * k20 + 2.0 * k30 + k40),
        a1 + s * (k11 + 2.0 * k21 + 2.0 * k31 + k41),
        a2 + s * (k12 + 2.0 * k22 + 2.0 * k32 + k42),
        a3 + s * (k13 + 2.0 * k23 + 2.0 * k33 + k43),
    )


@njit(cache=True, fastmath=FASTMATH)
def integrate_period(
    x: np.ndarray,
    u: float,
    road: np.ndarray,
    i0: int,
    n_sub: int,
    h: float,
    w_s: float,
    w_u: float,
    p: np.ndarray,
    fine: np.ndarray,
) -> float:
    """Advance ``x`` in place by ``n_sub`` RK4 steps of ``h`` seconds with the force held.

    Args:
        x: State (4,), overwritten.
        u: Actuator force (N), constant over the period (zero-order hold).
        road: Road height sampled every ``h / 2`` s; the period starts at sample ``i0``.
        i0: Index of the period's start in ``road`` (``2 * n_sub * k`` for period k).
        n_sub: Physics sub-steps per control period.
        h: Physics step, s.
        w_s, w_u: Process-noise accelerations on body and wheel, held over the period.
        p: Packed parameters (``QuarterCarParams.as_array``).
        fine: (>= n_sub, 3) out: row j the physics sample (:data:`F`) at the end of sub-step j.

    Returns:
        The body acceleration ``z_s''`` (m/s^2) at the end of the period.
    """
    a0 = x[0]
    a1 = x[1]
    a2 = x[2]
    a3 = x[3]
    c = _coefficients(p)
    k10, k11, k12, k13 = _rhs(a0, a1, a2, a3, u, road[i0], w_s, w_u, c)
    for j in range(n_sub):
        r = i0 + 2 * j
        a0, a1, a2, a3 = _rk4_from(a0, a1, a2, a3, k10, k11, k12, k13, u, road[r + 1], road[r + 2], w_s, w_u, h, c)
        k10, k11, k12, k13 = _rhs(a0, a1, a2, a3, u, road[r + 2], w_s, w_u, c)
        rsd, rtf = limit_values((a0, a1, a2, a3), (road[r + 2],), c)
        fine[j, F.body_acc] = k11
        fine[j, F.rsd] = rsd
        fine[j, F.rtf] = rtf
    x[0] = a0
    x[1] = a1
    x[2] = a2
    x[3] = a3
    return k11


@njit(cache=True)
def lane_rows(n_sub: int) -> int:
    """Rows of a lane block for ``n_sub`` physics steps per period."""
    return L.road + 2 * n_sub + 1 + 4 * n_sub + 3 * n_sub


@njit(cache=True)
def lane_history_row(n_sub: int) -> int:
    """The first row of a lane block's sub-step states: the state after sub-step j is rows ``this + 4 j ..``."""
    return L.road + 2 * n_sub + 1


@njit(cache=True)
def lane_fine_row(n_sub: int) -> int:
    """The first row of a lane block's physics samples: sub-step j's :data:`F` entry e is row ``this + 3 j + e``."""
    return lane_history_row(n_sub) + 4 * n_sub


@njit(cache=True, inline="always")
def _lane_coefficients(lanes: np.ndarray, c: int) -> tuple[float, ...]:
    # The packed parameters _rhs takes, from column c of a lane block (rows L.params + P.*);
    # written out for the speed of the vectorised loop (checked against N_PARAMS at import).
    r = L.params
    return (
        lanes[r, c], lanes[r + 1, c], lanes[r + 2, c], lanes[r + 3, c], lanes[r + 4, c],
        lanes[r + 5, c], lanes[r + 6, c], lanes[r + 7, c], lanes[r + 8, c], lanes[r + 9, c],
    )  # fmt: skip


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def integrate_lanes(lanes: np.ndarray, n: int, n_sub: int, h: float) -> None:
    """:func:`integrate_period` for the first ``n`` columns (cars) of a lane block, in place.

    The same RK4 step as :func:`integrate_period`, with the loop over cars
    innermost: the compiler runs it on SIMD registers, several cars per
    instruction, where one car's RK4 stages form a chain of dependent
    operations that leaves the core mostly waiting. Every car keeps its own
    state, force, noise, parameters and road (rows ``L``); all share ``n_sub``
    and ``h``. The numpy error model keeps the loop free of division checks
    (a zero mass gives inf, which the caller's divergence check catches).
    """
    # The RK4 loop stores nothing but each sub-step's state (rows of its own, so that the
    # compiler can keep the loop over cars on SIMD registers: more stores per iteration
    # made it give up); the physics samples are taken from those states in a second pass.
    hist = lane_history_row(n_sub)
    for j in range(n_sub):
        r = L.road + 2 * j
        s = L.x if j == 0 else hist + 4 * (j - 1)
        d = hist + 4 * j
        for c in range(n):
            a0, a1, a2, a3 = _rk4(
                lanes[s, c], lanes[s + 1, c], lanes[s + 2, c], lanes[s + 3, c],
                lanes[L.u, c], lanes[r, c], lanes[r + 1, c], lanes[r + 2, c],
                lanes[L.w, c], lanes[L.w + 1, c], h, _lane_coefficients(lanes, c),
            )  # fmt: skip
            lanes[d, c] = a0
            lanes[d + 1, c] = a1
            lanes[d + 2, c] = a2
            lanes[d + 3, c] = a3
    f0 = lane_fine_row(n_sub)
    for j in range(n_sub):
        r = L.road + 2 * j + 2  # the road at the end of sub-step j
        s = hist + 4 * j
        f = f0 + 3 * j
        for c in range(n):
            q = _lane_coefficients(lanes, c)
            _, acc, _, _ = _rhs(
                lanes[s, c], lanes[s + 1, c], lanes[s + 2, c], lanes[s + 3, c],
                lanes[L.u, c], lanes[r, c], lanes[L.w, c], lanes[L.w + 1, c], q,
            )  # fmt: skip
            rsd, rtf = limit_values((lanes[s, c], lanes[s + 1, c], lanes[s + 2, c], lanes[s + 3, c]), (lanes[r, c],), q)
            lanes[f + F.body_acc, c] = acc
            lanes[f + F.rsd, c] = rsd
            lanes[f + F.rtf, c] = rtf
    last = hist + 4 * (n_sub - 1)
    for c in range(n):
        lanes[L.x, c] = lanes[last, c]
        lanes[L.x + 1, c] = lanes[last + 1, c]
        lanes[L.x + 2, c] = lanes[last + 2, c]
        lanes[L.x + 3, c] = lanes[last + 3, c]
        lanes[L.acc, c] = lanes[f0 + 3 * (n_sub - 1) + F.body_acc, c]


def simulate(
    params: QuarterCarParams,
    road: np.ndarray,
    forces: np.ndarray,
    n_sub: int,
    h: float,
    x0: np.ndarray | None = None,
    fine: bool = False,
) -> tuple[np.ndarray, ...]:
    """Open-loop simulation with a force sequence held over each control period.

    Args:
        params: The car.
        road: Road heights every ``h / 2`` s, at least ``2 * n_sub * len(forces) + 1`` samples.
        forces: Force per control period, N.
        n_sub: Physics sub-steps per control period.
        h: Physics step, s.
        x0: Initial state, zeros by default (the paper's ``x(0)``).

    Returns:
        ``(states, body_acc)``: states of shape (n + 1, 4) at the period boundaries
        and the body acceleration at the end of each period, shape (n,). With
        ``fine=True``, also the physics samples (:data:`F`) at every sub-step, (n * n_sub, 3).
    """
    forces = np.asarray(forces, dtype=np.float64).reshape(-1)
    n = forces.size
    if road.size < 2 * n_sub * n + 1:
        raise ValueError(f"road has {road.size} samples, need {2 * n_sub * n + 1} for {n} periods")
    p = params.as_array()
    x = np.zeros(4) if x0 is None else np.array(x0, dtype=np.float64)
    states = np.empty((n + 1, 4))
    acc = np.empty(n)
    samples = np.empty((n * n_sub, 3))
    states[0] = x
    for k in range(n):
        acc[k] = integrate_period(x, forces[k], road, 2 * n_sub * k, n_sub, h, 0.0, 0.0, p, samples[k * n_sub :])
        states[k + 1] = x
    return (states, acc, samples) if fine else (states, acc)


# Below this a road is all but flat; the reward's comfort unit is kept at least this large
# (an engineering choice, far below any road scored here: passive on the paper road has 0.23).
PASSIVE_RMS_FLOOR = 0.01  # m/s^2


def passive_rms_acc(params: QuarterCarParams, road: np.ndarray, n_periods: int, n_sub: int, h: float) -> float | None:
    """RMS body acceleration of the passive car (no force, no process noise) over ``n_periods`` on ``road``.

    Taken over the physics samples, as ``rms_acc`` is; at least :data:`PASSIVE_RMS_FLOOR`.
    ``None`` where the passive car does not complete the road (its travel used up, or
    the state no longer finite): there its RMS is no unit of comfort, since with the
    printed damper the acceleration grows by orders of magnitude before the travel
    runs out, and the robustness suite's ratio leaves such episodes out too.

    Args:
        params: The car.
        road: Road heights every ``h / 2`` s, at least ``2 * n_sub * n_periods + 1`` samples.
        n_periods: Control periods of the episode.
        n_sub: Physics sub-steps per control period.
        h: Physics step, s.
    """
    _, _, samples = simulate(params, road, np.zeros(n_periods), n_sub, h, fine=True)
    acc, rsd = samples[:, F.body_acc], samples[:, F.rsd]
    if not (np.all(np.abs(rsd) < 1.0) and np.all(np.isfinite(acc))):
        return None
    return max(float(np.sqrt(np.mean(np.square(acc)))), PASSIVE_RMS_FLOOR)

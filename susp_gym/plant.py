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

from susp_gym.params import (
    N_PARAMS,
    P_BS,
    P_BSN,
    P_KS,
    P_KSN,
    P_KT,
    P_MS,
    P_MU,
    P_ODD,
    QuarterCarParams,
)

# FMA contraction and reciprocal multiplication only: no flag that changes NaN or infinity handling.
FASTMATH = {"contract", "arcp"}

STATE_NAMES: tuple[str, ...] = ("z_s", "z_s_dot", "z_u", "z_u_dot")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "m", "m/s")


# --------------------------------------------------------------------------- #
# Design-side model (numpy)
# --------------------------------------------------------------------------- #
def spring_force(deflection: np.ndarray | float, params: QuarterCarParams) -> np.ndarray:
    """Suspension spring force ``f_s = K_s d + K_sn d^3`` (N), ``d = z_s - z_u``."""
    d = np.asarray(deflection, dtype=np.float64)
    return params.k_s * d + params.k_sn * d**3


def damper_force(velocity: np.ndarray | float, params: QuarterCarParams) -> np.ndarray:
    """Damper force (N) for the relative velocity ``v = z_s' - z_u'``.

    ``B_s v + B_sn v^2`` as printed in eq. (2), or ``B_s v + B_sn v|v|`` when
    ``params.damper == "odd"``.
    """
    v = np.asarray(velocity, dtype=np.float64)
    quad = v * np.abs(v) if params.damper == "odd" else v**2
    return params.b_s * v + params.b_sn * quad


def tire_force(z_u: np.ndarray | float, z_r: np.ndarray | float, params: QuarterCarParams) -> np.ndarray:
    """Dynamic tire force ``f_t = K_t (z_u - z_r)`` (N)."""
    return params.k_t * (np.asarray(z_u, dtype=np.float64) - np.asarray(z_r, dtype=np.float64))


def linear_matrices(params: QuarterCarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of eq. (3): ``x' = A_f x + B_f u + E z_r + Δf(x)``.

    Returns:
        ``(A_f, B_f, E)`` with shapes (4, 4), (4, 1) and (4, 1).
    """
    ms, mu, ks, bs, kt = params.m_s, params.m_u, params.k_s, params.b_s, params.k_t
    a_f = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-ks / ms, -bs / ms, ks / ms, bs / ms],
            [0.0, 0.0, 0.0, 1.0],
            [ks / mu, bs / mu, -(ks + kt) / mu, -bs / mu],
        ]
    )
    b_f = np.array([[0.0], [1.0 / ms], [0.0], [-1.0 / mu]])
    e = np.array([[0.0], [0.0], [0.0], [kt / mu]])
    return a_f, b_f, e


def nonlinear_force(x: np.ndarray, params: QuarterCarParams) -> np.ndarray:
    """Nonlinear part of the suspension force, ``K_sn d^3 + B_sn q(v)`` (N), for x of shape (..., 4)."""
    x = np.asarray(x, dtype=np.float64)
    d = x[..., 0] - x[..., 2]
    v = x[..., 1] - x[..., 3]
    quad = v * np.abs(v) if params.damper == "odd" else v**2
    return params.k_sn * d**3 + params.b_sn * quad


def delta_f(x: np.ndarray, params: QuarterCarParams) -> np.ndarray:
    """The nonlinear term ``Δf(x)`` of eq. (3), shape (..., 4)."""
    x = np.asarray(x, dtype=np.float64)
    fn = nonlinear_force(x, params)
    out = np.zeros(x.shape, dtype=np.float64)
    out[..., 1] = -fn / params.m_s
    out[..., 3] = fn / params.m_u
    return out


def effective_coefficients(x: np.ndarray, params: QuarterCarParams) -> tuple[np.ndarray, np.ndarray]:
    """Secant stiffness and damping at state x: ``f_s = k_eff d``, ``f_d = b_eff v``.

    These fold the nonlinear terms into a state-dependent linear model (eq. 15).
    """
    x = np.asarray(x, dtype=np.float64)
    d = x[..., 0] - x[..., 2]
    v = x[..., 1] - x[..., 3]
    k_eff = params.k_s + params.k_sn * d**2
    b_eff = params.b_s + params.b_sn * (np.abs(v) if params.damper == "odd" else v)
    return k_eff, b_eff


def state_matrix(x: np.ndarray, params: QuarterCarParams) -> np.ndarray:
    """The state-dependent matrix ``A_f(x)`` of eq. (15), with ``A_f(x) x = A_f x + Δf(x)``."""
    k_eff, b_eff = effective_coefficients(np.asarray(x)[..., :4], params)
    return _a_matrix(float(k_eff), float(b_eff), params.m_s, params.m_u, params.k_t)


def _a_matrix(k: float, b: float, ms: float, mu: float, kt: float) -> np.ndarray:
    return np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / ms, -b / ms, k / ms, b / ms],
            [0.0, 0.0, 0.0, 1.0],
            [k / mu, b / mu, -(k + kt) / mu, -b / mu],
        ]
    )


def body_acceleration(x: np.ndarray, u: np.ndarray | float, params: QuarterCarParams) -> np.ndarray:
    """Body acceleration ``z_s''`` (m/s^2) from eq. (1), for x of shape (..., 4)."""
    x = np.asarray(x, dtype=np.float64)
    f = spring_force(x[..., 0] - x[..., 2], params) + damper_force(x[..., 1] - x[..., 3], params)
    return (np.asarray(u, dtype=np.float64) - f) / params.m_s


# --------------------------------------------------------------------------- #
# Simulation kernels (numba), shared by the single and the batched env
# --------------------------------------------------------------------------- #
@njit(cache=True, inline="always")
def secant_coefficients(d: float, v: float, p: np.ndarray) -> tuple[float, float]:
    """Secant stiffness and damping (kernel form of :func:`effective_coefficients`).

    ``k = K_s + K_sn d^2``; ``b = B_s + B_sn v`` (printed damper) or ``B_s + B_sn |v|`` (odd).
    """
    k = p[P_KS] + p[P_KSN] * d * d
    b = p[P_BS] + p[P_BSN] * abs(v) if p[P_ODD] > 0.5 else p[P_BS] + p[P_BSN] * v
    return k, b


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
    # eq. (1)-(2); q = (K_s, K_sn, B_s, B_sn, odd, m_s, m_u, K_t) as scalars: a lane of a batch passes its own.
    ks, ksn, bs, bsn, odd, ms, mu, kt = q
    d = z_s - z_u
    v = v_s - v_u
    quad = v * abs(v) if odd > 0.5 else v * v
    f_susp = ks * d + ksn * d * d * d + bs * v + bsn * quad
    f_t = kt * (z_u - z_r)
    return v_s, (u - f_susp) / ms + w_s, v_u, (f_susp - f_t - u) / mu + w_u


@njit(cache=True, inline="always")
def _coefficients(p: np.ndarray) -> tuple[float, ...]:
    # The parameters _rhs takes, from a packed array.
    return (p[P_KS], p[P_KSN], p[P_BS], p[P_BSN], p[P_ODD], p[P_MS], p[P_MU], p[P_KT])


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
    hh = 0.5 * h
    k10, k11, k12, k13 = _rhs(a0, a1, a2, a3, u, r0, w_s, w_u, c)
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

    Returns:
        The body acceleration ``z_s''`` (m/s^2) at the end of the period.
    """
    a0 = x[0]
    a1 = x[1]
    a2 = x[2]
    a3 = x[3]
    c = _coefficients(p)
    for j in range(n_sub):
        r = i0 + 2 * j
        a0, a1, a2, a3 = _rk4(a0, a1, a2, a3, u, road[r], road[r + 1], road[r + 2], w_s, w_u, h, c)
    x[0] = a0
    x[1] = a1
    x[2] = a2
    x[3] = a3
    _, acc, _, _ = _rhs(a0, a1, a2, a3, u, road[i0 + 2 * n_sub], w_s, w_u, c)
    return acc


# Rows of the lane block of integrate_lanes: one column per car.
L_X = 0  # (4) state
L_U = 4  # force, N
L_W = 5  # (2) process-noise accelerations on body and wheel, m/s^2
L_P = 7  # (N_PARAMS) the car's parameters
L_ACC = L_P + N_PARAMS  # out: body acceleration at the end of the period, m/s^2
L_ROAD = L_ACC + 1  # (2 n_sub + 1) the period's road samples, every h / 2 s


@njit(cache=True)
def lane_rows(n_sub: int) -> int:
    """Rows of a lane block for ``n_sub`` physics steps per period."""
    return L_ROAD + 2 * n_sub + 1


@njit(cache=True, inline="always")
def _lane_coefficients(lanes: np.ndarray, c: int) -> tuple[float, ...]:
    # The parameters _rhs takes, from column c of a lane block (rows L_P + P_*).
    return (
        lanes[L_P + P_KS, c], lanes[L_P + P_KSN, c], lanes[L_P + P_BS, c], lanes[L_P + P_BSN, c],
        lanes[L_P + P_ODD, c], lanes[L_P + P_MS, c], lanes[L_P + P_MU, c], lanes[L_P + P_KT, c],
    )  # fmt: skip


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def integrate_lanes(lanes: np.ndarray, n: int, n_sub: int, h: float) -> None:
    """:func:`integrate_period` for the first ``n`` columns (cars) of a lane block, in place.

    The same RK4 step as :func:`integrate_period`, with the loop over cars
    innermost: the compiler runs it on SIMD registers, several cars per
    instruction, where one car's RK4 stages form a chain of dependent
    operations that leaves the core mostly waiting. Every car keeps its own
    state, force, noise, parameters and road (rows ``L_*``); all share ``n_sub``
    and ``h``. The numpy error model keeps the loop free of division checks
    (a zero mass gives inf, which the caller's divergence check catches).
    """
    for j in range(n_sub):
        r = L_ROAD + 2 * j
        for c in range(n):
            a0, a1, a2, a3 = _rk4(
                lanes[L_X, c], lanes[L_X + 1, c], lanes[L_X + 2, c], lanes[L_X + 3, c],
                lanes[L_U, c], lanes[r, c], lanes[r + 1, c], lanes[r + 2, c],
                lanes[L_W, c], lanes[L_W + 1, c], h, _lane_coefficients(lanes, c),
            )  # fmt: skip
            lanes[L_X, c] = a0
            lanes[L_X + 1, c] = a1
            lanes[L_X + 2, c] = a2
            lanes[L_X + 3, c] = a3
    r = L_ROAD + 2 * n_sub
    for c in range(n):
        _, acc, _, _ = _rhs(
            lanes[L_X, c], lanes[L_X + 1, c], lanes[L_X + 2, c], lanes[L_X + 3, c],
            lanes[L_U, c], lanes[r, c], lanes[L_W, c], lanes[L_W + 1, c], _lane_coefficients(lanes, c),
        )  # fmt: skip
        lanes[L_ACC, c] = acc


def simulate(
    params: QuarterCarParams,
    road: np.ndarray,
    forces: np.ndarray,
    n_sub: int,
    h: float,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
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
        and the body acceleration at the end of each period, shape (n,).
    """
    forces = np.asarray(forces, dtype=np.float64).reshape(-1)
    n = forces.size
    if road.size < 2 * n_sub * n + 1:
        raise ValueError(f"road has {road.size} samples, need {2 * n_sub * n + 1} for {n} periods")
    p = params.as_array()
    x = np.zeros(4) if x0 is None else np.array(x0, dtype=np.float64)
    states = np.empty((n + 1, 4))
    acc = np.empty(n)
    states[0] = x
    for k in range(n):
        acc[k] = integrate_period(x, forces[k], road, 2 * n_sub * k, n_sub, h, 0.0, 0.0, p)
        states[k + 1] = x
    return states, acc

"""Kalman filter of eq. (16)-(20) on the state-dependent model of eq. (15).

At every sample the nonlinear spring and damper are folded into secant
coefficients at the current estimate, ``A_f(x_hat)``, and the model is
discretised by zero-order hold:

    Phi = expm(A_f(x_hat) dt),   Gamma_u = int_0^dt expm(A_f(x_hat) s) ds G,
    G = [B_f, E],                u~ = [u, z_r]                      (eq. 15-16)

    x_hat(k|k-1) = Phi x_hat(k-1) + Gamma_u u~(k-1)                   (eq. 18)
    P(k|k-1)     = Phi P(k-1) Phi^T + Q
    K(k)         = P(k|k-1) H^T (H P(k|k-1) H^T + R)^-1
    x_hat(k)     = x_hat(k|k-1) + K (y(k) - H x_hat(k|k-1))
    P(k)         = (I - K H) P(k|k-1) (I - K H)^T + K R K^T            (eq. 20, Joseph form)

The force and the road are known inputs of the predictor, exactly as in eq. (18)
(the paper's assumption: ``u~ = [u, z_r]`` in eq. 15). The paper's printed
``Phi(x_hat(k-1)) P Phi^T(x_hat(k))`` uses two different Phi; we use the same
one on both sides, as a covariance propagation must. The Joseph form keeps P
symmetric positive definite in floating point.

One cycle is :func:`kf_cycle`, a numba function on tuples that the single and
the batched env both run (through :mod:`susp_gym.core`); :func:`kf_step` and
:func:`kf_step_road_free` are its array forms, and :class:`KalmanFilter` wraps
the known-road one for direct use. The ZOH is :func:`_zoh4`: balancing, scaling
and squaring, Paterson-Stockmeyer for the series (docs/PERFORMANCE.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from susp_gym.models.quarter_car import (
    QUARTER_CAR,
    coefficients,
    dynamics,
    from_relative,
    tangent_coefficients,
)
from susp_gym.models.quarter_car import to_relative as _to_relative
from susp_gym.params import QuarterCarParams
from susp_gym.plant import FASTMATH
from susp_gym.sensors import H_MATRIX

_TAYLOR_ORDER = 10  # with ||A dt / 2^s|| <= 0.5 the truncation error is below 1e-11
# Psi = sum_k (A h)^k / (k+1)!, k = 0.._TAYLOR_ORDER: its coefficients 1 / (k+1)!.
_PSI_COEF = tuple(1.0 / math.factorial(k + 1) for k in range(_TAYLOR_ORDER + 1))
_BALANCE_SWEEPS = 2  # of Parlett-Reinsch: ||A_f dt|| from about 55 to about 1.3 (squarings 7 -> 2)

# The kernels carry 4-vectors as 4-tuples and 4x4 matrices as row-major 16-tuples:
# numba keeps them in registers and creates no array views, each of which costs a
# reference count (about 12 ns) on the per-car path of the batched env.


@njit(cache=True, inline="always")
def _mm4(x: tuple, y: tuple) -> tuple:
    """``x @ y`` of two row-major 4x4 tuples."""
    return (
        x[0] * y[0] + x[1] * y[4] + x[2] * y[8] + x[3] * y[12],
        x[0] * y[1] + x[1] * y[5] + x[2] * y[9] + x[3] * y[13],
        x[0] * y[2] + x[1] * y[6] + x[2] * y[10] + x[3] * y[14],
        x[0] * y[3] + x[1] * y[7] + x[2] * y[11] + x[3] * y[15],
        x[4] * y[0] + x[5] * y[4] + x[6] * y[8] + x[7] * y[12],
        x[4] * y[1] + x[5] * y[5] + x[6] * y[9] + x[7] * y[13],
        x[4] * y[2] + x[5] * y[6] + x[6] * y[10] + x[7] * y[14],
        x[4] * y[3] + x[5] * y[7] + x[6] * y[11] + x[7] * y[15],
        x[8] * y[0] + x[9] * y[4] + x[10] * y[8] + x[11] * y[12],
        x[8] * y[1] + x[9] * y[5] + x[10] * y[9] + x[11] * y[13],
        x[8] * y[2] + x[9] * y[6] + x[10] * y[10] + x[11] * y[14],
        x[8] * y[3] + x[9] * y[7] + x[10] * y[11] + x[11] * y[15],
        x[12] * y[0] + x[13] * y[4] + x[14] * y[8] + x[15] * y[12],
        x[12] * y[1] + x[13] * y[5] + x[14] * y[9] + x[15] * y[13],
        x[12] * y[2] + x[13] * y[6] + x[14] * y[10] + x[15] * y[14],
        x[12] * y[3] + x[13] * y[7] + x[14] * y[11] + x[15] * y[15],
    )


@njit(cache=True, inline="always")
def _mmt4(x: tuple, y: tuple) -> tuple:
    """``x @ y.T`` of two row-major 4x4 tuples."""
    return (
        x[0] * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3],
        x[0] * y[4] + x[1] * y[5] + x[2] * y[6] + x[3] * y[7],
        x[0] * y[8] + x[1] * y[9] + x[2] * y[10] + x[3] * y[11],
        x[0] * y[12] + x[1] * y[13] + x[2] * y[14] + x[3] * y[15],
        x[4] * y[0] + x[5] * y[1] + x[6] * y[2] + x[7] * y[3],
        x[4] * y[4] + x[5] * y[5] + x[6] * y[6] + x[7] * y[7],
        x[4] * y[8] + x[5] * y[9] + x[6] * y[10] + x[7] * y[11],
        x[4] * y[12] + x[5] * y[13] + x[6] * y[14] + x[7] * y[15],
        x[8] * y[0] + x[9] * y[1] + x[10] * y[2] + x[11] * y[3],
        x[8] * y[4] + x[9] * y[5] + x[10] * y[6] + x[11] * y[7],
        x[8] * y[8] + x[9] * y[9] + x[10] * y[10] + x[11] * y[11],
        x[8] * y[12] + x[9] * y[13] + x[10] * y[14] + x[11] * y[15],
        x[12] * y[0] + x[13] * y[1] + x[14] * y[2] + x[15] * y[3],
        x[12] * y[4] + x[13] * y[5] + x[14] * y[6] + x[15] * y[7],
        x[12] * y[8] + x[13] * y[9] + x[14] * y[10] + x[15] * y[11],
        x[12] * y[12] + x[13] * y[13] + x[14] * y[14] + x[15] * y[15],
    )


@njit(cache=True, inline="always")
def _mv4(x: tuple, v0: float, v1: float, v2: float, v3: float) -> tuple:
    """``x @ v`` for a row-major 4x4 tuple."""
    return (
        x[0] * v0 + x[1] * v1 + x[2] * v2 + x[3] * v3,
        x[4] * v0 + x[5] * v1 + x[6] * v2 + x[7] * v3,
        x[8] * v0 + x[9] * v1 + x[10] * v2 + x[11] * v3,
        x[12] * v0 + x[13] * v1 + x[14] * v2 + x[15] * v3,
    )


@njit(cache=True, inline="always")
def _poly2(c0: float, c1: float, c2: float, x: tuple, x2: tuple, y: tuple) -> tuple:
    """``c0 I + c1 x + c2 x2 + y`` for row-major 4x4 tuples."""
    return (
        c0 + c1 * x[0] + c2 * x2[0] + y[0], c1 * x[1] + c2 * x2[1] + y[1],
        c1 * x[2] + c2 * x2[2] + y[2], c1 * x[3] + c2 * x2[3] + y[3],
        c1 * x[4] + c2 * x2[4] + y[4], c0 + c1 * x[5] + c2 * x2[5] + y[5],
        c1 * x[6] + c2 * x2[6] + y[6], c1 * x[7] + c2 * x2[7] + y[7],
        c1 * x[8] + c2 * x2[8] + y[8], c1 * x[9] + c2 * x2[9] + y[9],
        c0 + c1 * x[10] + c2 * x2[10] + y[10], c1 * x[11] + c2 * x2[11] + y[11],
        c1 * x[12] + c2 * x2[12] + y[12], c1 * x[13] + c2 * x2[13] + y[13],
        c1 * x[14] + c2 * x2[14] + y[14], c0 + c1 * x[15] + c2 * x2[15] + y[15],
    )  # fmt: skip


_ZERO16 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)


@njit(cache=True, inline="always")
def _rescale(b: tuple, i: int, f: float) -> tuple:
    # D^-1 B D for D = I except D_ii = f (a power of two: exact).
    g = 1.0 / f
    r0, r1, r2, r3 = (g if i == 0 else 1.0), (g if i == 1 else 1.0), (g if i == 2 else 1.0), (g if i == 3 else 1.0)
    c0, c1, c2, c3 = (f if i == 0 else 1.0), (f if i == 1 else 1.0), (f if i == 2 else 1.0), (f if i == 3 else 1.0)
    return (
        b[0] * r0 * c0, b[1] * r0 * c1, b[2] * r0 * c2, b[3] * r0 * c3,
        b[4] * r1 * c0, b[5] * r1 * c1, b[6] * r1 * c2, b[7] * r1 * c3,
        b[8] * r2 * c0, b[9] * r2 * c1, b[10] * r2 * c2, b[11] * r2 * c3,
        b[12] * r3 * c0, b[13] * r3 * c1, b[14] * r3 * c2, b[15] * r3 * c3,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _zoh4(a: tuple, g0: tuple, g1: tuple, dt: float) -> tuple:
    """``(Phi, Gamma_0, Gamma_1)`` of ``x' = A x + [g0, g1] u`` over ``dt``, on tuples.

    1. Balance: ``B = D^-1 A D`` with ``D`` diagonal of powers of two (Parlett-
       Reinsch, as LAPACK's gebal; exact in floating point). The suspension's
       ``A_f dt`` has a norm near 55 from the tire stiffness over the wheel
       mass but a spectral radius near 0.7; balanced, its norm is near 1.3.
    2. Scale: ``h = dt / 2^s`` with ``||B h|| <= 0.5``.
    3. ``Psi = sum_k (B h)^k / (k+1)!`` to ``k = 10``, by Paterson-Stockmeyer
       (5 products instead of Horner's 10); ``Phi = I + B h Psi``,
       ``Gamma = Psi D^-1 G h``.
    4. Square ``s`` times: ``(Phi, Gamma) <- (Phi^2, Phi Gamma + Gamma)``.
    5. Undo the balancing: ``Phi <- D Phi D^-1``, ``Gamma <- D Gamma``.
    """
    b = a
    d = (1.0, 1.0, 1.0, 1.0)
    for _ in range(_BALANCE_SWEEPS):
        for i in range(4):
            diag = abs(b[5 * i])
            col = abs(b[i]) + abs(b[4 + i]) + abs(b[8 + i]) + abs(b[12 + i]) - diag
            row = abs(b[4 * i]) + abs(b[4 * i + 1]) + abs(b[4 * i + 2]) + abs(b[4 * i + 3]) - diag
            # Written so that NaN and infinity skip: a diverged estimate must not hang or overflow here.
            if 0.0 < col < np.inf and 0.0 < row < np.inf:
                # A power of two near sqrt(row / col), from the exponents: row / col itself may overflow.
                f = math.ldexp(1.0, (math.frexp(row)[1] - math.frexp(col)[1]) // 2)
                if f != 1.0:
                    b = _rescale(b, i, f)
                    d = (
                        d[0] * (f if i == 0 else 1.0), d[1] * (f if i == 1 else 1.0),
                        d[2] * (f if i == 2 else 1.0), d[3] * (f if i == 3 else 1.0),
                    )  # fmt: skip
    norm = 0.0
    for i in range(4):
        norm = max(norm, abs(b[4 * i]) + abs(b[4 * i + 1]) + abs(b[4 * i + 2]) + abs(b[4 * i + 3]))
    norm *= dt
    s = 0
    while norm > 0.5 and s < 64:  # capped: an infinite norm (a diverged estimate) must not hang
        norm *= 0.5
        s += 1
    h = dt / (2.0**s)
    x = (
        b[0] * h, b[1] * h, b[2] * h, b[3] * h, b[4] * h, b[5] * h, b[6] * h, b[7] * h,
        b[8] * h, b[9] * h, b[10] * h, b[11] * h, b[12] * h, b[13] * h, b[14] * h, b[15] * h,
    )  # fmt: skip
    c = _PSI_COEF
    x2 = _mm4(x, x)
    x3 = _mm4(x2, x)
    # Psi = C0 + X^3 (C1 + X^3 (C2 + X^3 C3)), C_j = c_3j I + c_3j+1 X + c_3j+2 X^2 (c_11 = 0).
    t = _poly2(c[9], c[10], 0.0, x, x2, _ZERO16)
    t = _poly2(c[6], c[7], c[8], x, x2, _mm4(x3, t))
    t = _poly2(c[3], c[4], c[5], x, x2, _mm4(x3, t))
    psi = _poly2(c[0], c[1], c[2], x, x2, _mm4(x3, t))
    phi = _poly2(1.0, 0.0, 0.0, x, x2, _mm4(x, psi))
    d0, d1, d2, d3 = d
    v0 = _mv4(psi, g0[0] / d0, g0[1] / d1, g0[2] / d2, g0[3] / d3)
    v1 = _mv4(psi, g1[0] / d0, g1[1] / d1, g1[2] / d2, g1[3] / d3)
    v0 = (v0[0] * h, v0[1] * h, v0[2] * h, v0[3] * h)
    v1 = (v1[0] * h, v1[1] * h, v1[2] * h, v1[3] * h)
    for _ in range(s):
        p0 = _mv4(phi, v0[0], v0[1], v0[2], v0[3])
        p1 = _mv4(phi, v1[0], v1[1], v1[2], v1[3])
        v0 = (v0[0] + p0[0], v0[1] + p0[1], v0[2] + p0[2], v0[3] + p0[3])
        v1 = (v1[0] + p1[0], v1[1] + p1[1], v1[2] + p1[2], v1[3] + p1[3])
        phi = _mm4(phi, phi)
    phi = (
        phi[0], d0 * phi[1] / d1, d0 * phi[2] / d2, d0 * phi[3] / d3,
        d1 * phi[4] / d0, phi[5], d1 * phi[6] / d2, d1 * phi[7] / d3,
        d2 * phi[8] / d0, d2 * phi[9] / d1, phi[10], d2 * phi[11] / d3,
        d3 * phi[12] / d0, d3 * phi[13] / d1, d3 * phi[14] / d2, phi[15],
    )  # fmt: skip
    return phi, (d0 * v0[0], d1 * v0[1], d2 * v0[2], d3 * v0[3]), (d0 * v1[0], d1 * v1[1], d2 * v1[2], d3 * v1[3])


@njit(cache=True, inline="always")
def _matrix(a: np.ndarray) -> tuple:
    return (
        a[0, 0], a[0, 1], a[0, 2], a[0, 3], a[1, 0], a[1, 1], a[1, 2], a[1, 3],
        a[2, 0], a[2, 1], a[2, 2], a[2, 3], a[3, 0], a[3, 1], a[3, 2], a[3, 3],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _store_matrix(m: tuple, a: np.ndarray) -> None:
    for i in range(4):
        for j in range(4):
            a[i, j] = m[4 * i + j]


@njit(cache=True, fastmath=FASTMATH)
def zoh_discretize(a: np.ndarray, g: np.ndarray, dt: float, phi: np.ndarray, gam: np.ndarray) -> None:
    """Zero-order-hold discretisation ``(Phi, Gamma)`` of ``x' = A x + G u`` over ``dt``.

    The filters' discretisation (:func:`_zoh4`), on arrays.

    Args:
        a: (4, 4) continuous state matrix.
        g: (4, m) continuous input matrix, m = 1 or 2.
        dt: Sample time, s.
        phi: (4, 4) output.
        gam: (4, m) output.
    """
    m = g.shape[1]
    if a.shape[0] != 4 or a.shape[1] != 4 or g.shape[0] != 4 or m < 1 or m > 2:
        raise ValueError("zoh_discretize takes A of shape (4, 4) and G of shape (4, 1) or (4, 2)")
    g0 = (g[0, 0], g[1, 0], g[2, 0], g[3, 0])
    g1 = (g[0, 1], g[1, 1], g[2, 1], g[3, 1]) if m == 2 else _ZERO4
    ph, c0, c1 = _zoh4(_matrix(a), g0, g1, dt)
    _store_matrix(ph, phi)
    for i in range(4):
        gam[i, 0] = c0[i]
        if m == 2:
            gam[i, 1] = c1[i]


# The filters' matrices come from the model's dynamics, linear for fixed coefficients c:
# its value at a unit vector of the state (or input) is that column of A (or G).
_E0, _E1, _E2, _E3 = (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)
_NO_U = (0.0,)
_NO_R = (0.0,)
_NO_W = (0.0, 0.0)
_ACC_STATE = QUARTER_CAR.acceleration_states[0]  # the body acceleration is this state's derivative


@njit(cache=True, inline="always")
def _rows(c0: tuple, c1: tuple, c2: tuple, c3: tuple) -> tuple:
    # Four columns as a row-major 4x4 tuple.
    return (
        c0[0], c1[0], c2[0], c3[0], c0[1], c1[1], c2[1], c3[1],
        c0[2], c1[2], c2[2], c3[2], c0[3], c1[3], c2[3], c3[3],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _column(x: tuple, c: tuple, p: np.ndarray, relative: bool) -> tuple:
    # One column of A for coefficients c: the dynamics at basis vector x (of the relative coordinates
    # when `relative`: x' = T f(T^-1 x_r), the road held, its rate unknown).
    if relative:
        return _to_relative(dynamics(from_relative(x, _NO_R), _NO_U, _NO_R, _NO_W, c, p), _NO_R)
    return dynamics(x, _NO_U, _NO_R, _NO_W, c, p)


@njit(cache=True, inline="always")
def _model(x0: float, x1: float, x2: float, x3: float, p: np.ndarray, relative: bool) -> tuple:
    # (A(x_hat), B, E) with the secant coefficients at the estimate (absolute or relative).
    x = (x0, x1, x2, x3)
    c = coefficients(from_relative(x, _NO_R) if relative else x, p)
    a = _rows(_column(_E0, c, p, relative), _column(_E1, c, p, relative), _column(_E2, c, p, relative),
              _column(_E3, c, p, relative))  # fmt: skip
    b = dynamics((0.0, 0.0, 0.0, 0.0), (1.0,), _NO_R, _NO_W, c, p)
    e = dynamics((0.0, 0.0, 0.0, 0.0), _NO_U, (1.0,), _NO_W, c, p)
    if relative:
        return a, _to_relative(b, _NO_R), _ZERO4
    return a, b, e


@njit(cache=True, inline="always")
def model_known_road(x0: float, x1: float, x2: float, x3: float, p: np.ndarray) -> tuple:
    """``(A_f(x_hat), B_f, E)`` of eq. (15) as tuples, for packed params ``p``."""
    return _model(x0, x1, x2, x3, p, False)


@njit(cache=True)
def fill_model(xhat: np.ndarray, p: np.ndarray, a: np.ndarray, g: np.ndarray) -> None:
    """Write ``A_f(x_hat)`` (4, 4) and ``G = [B_f, E]`` (4, 2) of eq. (15) for packed params ``p``."""
    am, b_f, e = model_known_road(xhat[0], xhat[1], xhat[2], xhat[3], p)
    _store_matrix(am, a)
    for i in range(4):
        g[i, 0] = b_f[i]
        g[i, 1] = e[i]


@njit(cache=True, inline="always")
def _joseph(pn: tuple, k0: tuple, r0: float, k1: tuple, r1: float) -> tuple:
    # (I - K H) P (I - K H)^T (given as pn) + K R K^T for K = [k0, k1], R = diag(r0, r1),
    # symmetric by construction (the upper triangle mirrored).
    a00 = pn[0] + k0[0] * k0[0] * r0 + k1[0] * k1[0] * r1
    a01 = pn[1] + k0[0] * k0[1] * r0 + k1[0] * k1[1] * r1
    a02 = pn[2] + k0[0] * k0[2] * r0 + k1[0] * k1[2] * r1
    a03 = pn[3] + k0[0] * k0[3] * r0 + k1[0] * k1[3] * r1
    a11 = pn[5] + k0[1] * k0[1] * r0 + k1[1] * k1[1] * r1
    a12 = pn[6] + k0[1] * k0[2] * r0 + k1[1] * k1[2] * r1
    a13 = pn[7] + k0[1] * k0[3] * r0 + k1[1] * k1[3] * r1
    a22 = pn[10] + k0[2] * k0[2] * r0 + k1[2] * k1[2] * r1
    a23 = pn[11] + k0[2] * k0[3] * r0 + k1[2] * k1[3] * r1
    a33 = pn[15] + k0[3] * k0[3] * r0 + k1[3] * k1[3] * r1
    return (a00, a01, a02, a03, a01, a11, a12, a13, a02, a12, a22, a23, a03, a13, a23, a33)


@njit(cache=True, inline="always")
def kf_cycle(
    x: tuple,
    pc: tuple,
    a: tuple,
    g0: tuple,
    g1: tuple,
    u0: float,
    u1: float,
    y0: float,
    y1: float,
    hm: tuple,
    dt: float,
    q: tuple,
    r0: float,
    r1: float,
) -> tuple:
    """One predict-update cycle on tuples; returns ``(x_hat, P)``.

    Predicts with the model ``A`` and inputs ``g0 u0 + g1 u1`` held over ``dt``,
    adds ``diag(q)``, then updates with ``y = H x + v`` (``hm``: H as a
    row-major 8-tuple), ``R = diag(r0, r1)``, in Joseph form.
    """
    phi, c0, c1 = _zoh4(a, g0, g1, dt)
    xp = _mv4(phi, x[0], x[1], x[2], x[3])
    z0 = xp[0] + c0[0] * u0 + c1[0] * u1
    z1 = xp[1] + c0[1] * u0 + c1[1] * u1
    z2 = xp[2] + c0[2] * u0 + c1[2] * u1
    z3 = xp[3] + c0[3] * u0 + c1[3] * u1
    pp = _mmt4(_mm4(phi, pc), phi)
    # P(k|k-1) + Q, symmetric by construction (the upper triangle mirrored).
    p = (
        pp[0] + q[0], pp[1], pp[2], pp[3],
        pp[1], pp[5] + q[1], pp[6], pp[7],
        pp[2], pp[6], pp[10] + q[2], pp[11],
        pp[3], pp[7], pp[11], pp[15] + q[3],
    )  # fmt: skip
    h00, h01, h02, h03, h10, h11, h12, h13 = hm
    ph0 = _mv4(p, h00, h01, h02, h03)  # P H^T, first column
    ph1 = _mv4(p, h10, h11, h12, h13)
    s00 = r0 + h00 * ph0[0] + h01 * ph0[1] + h02 * ph0[2] + h03 * ph0[3]
    s01 = h00 * ph1[0] + h01 * ph1[1] + h02 * ph1[2] + h03 * ph1[3]
    s11 = r1 + h10 * ph1[0] + h11 * ph1[1] + h12 * ph1[2] + h13 * ph1[3]
    det = s00 * s11 - s01 * s01
    i00 = s11 / det
    i01 = -s01 / det
    i11 = s00 / det
    k0 = (
        ph0[0] * i00 + ph1[0] * i01,
        ph0[1] * i00 + ph1[1] * i01,
        ph0[2] * i00 + ph1[2] * i01,
        ph0[3] * i00 + ph1[3] * i01,
    )
    k1 = (
        ph0[0] * i01 + ph1[0] * i11,
        ph0[1] * i01 + ph1[1] * i11,
        ph0[2] * i01 + ph1[2] * i11,
        ph0[3] * i01 + ph1[3] * i11,
    )
    e0 = y0 - (h00 * z0 + h01 * z1 + h02 * z2 + h03 * z3)
    e1 = y1 - (h10 * z0 + h11 * z1 + h12 * z2 + h13 * z3)
    xn = (
        z0 + k0[0] * e0 + k1[0] * e1,
        z1 + k0[1] * e0 + k1[1] * e1,
        z2 + k0[2] * e0 + k1[2] * e1,
        z3 + k0[3] * e0 + k1[3] * e1,
    )
    # Joseph form: (I - K H) P (I - K H)^T + K R K^T.
    ikh = (
        1.0 -k0[0] * h00 - k1[0] * h10, -k0[0] * h01 - k1[0] * h11,
        -k0[0] * h02 - k1[0] * h12, -k0[0] * h03 - k1[0] * h13,
        -k0[1] * h00 - k1[1] * h10, 1.0 -k0[1] * h01 - k1[1] * h11,
        -k0[1] * h02 - k1[1] * h12, -k0[1] * h03 - k1[1] * h13,
        -k0[2] * h00 - k1[2] * h10, -k0[2] * h01 - k1[2] * h11,
        1.0 -k0[2] * h02 - k1[2] * h12, -k0[2] * h03 - k1[2] * h13,
        -k0[3] * h00 - k1[3] * h10, -k0[3] * h01 - k1[3] * h11,
        -k0[3] * h02 - k1[3] * h12, 1.0 -k0[3] * h03 - k1[3] * h13,
    )  # fmt: skip
    return xn, _joseph(_mmt4(_mm4(ikh, p), ikh), k0, r0, k1, r1)


@njit(cache=True, inline="always")
def _h_tuple(hm: np.ndarray) -> tuple:
    return (hm[0, 0], hm[0, 1], hm[0, 2], hm[0, 3], hm[1, 0], hm[1, 1], hm[1, 2], hm[1, 3])


@njit(cache=True, inline="always")
def _cycle_arrays(
    xhat: np.ndarray, cov: np.ndarray, model: tuple, u0: float, u1: float, y: np.ndarray, hm: tuple, dt: float,
    q: np.ndarray, r: np.ndarray,
) -> None:  # fmt: skip
    # kf_cycle on arrays, in place.
    a, g0, g1 = model
    xn, pn = kf_cycle(
        (xhat[0], xhat[1], xhat[2], xhat[3]), _matrix(cov), a, g0, g1, u0, u1, y[0], y[1], hm, dt,
        (q[0], q[1], q[2], q[3]), r[0], r[1],
    )  # fmt: skip
    for i in range(4):
        xhat[i] = xn[i]
    _store_matrix(pn, cov)


@njit(cache=True, fastmath=FASTMATH)
def kf_step(
    xhat: np.ndarray,
    cov: np.ndarray,
    u_prev: float,
    zr_prev: float,
    y: np.ndarray,
    dt: float,
    p: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    hm: np.ndarray,
) -> None:
    """One cycle of the paper's known-road filter: predict with the last ``[u, z_r]``, update with ``y``.

    The array form of :func:`kf_cycle` on :func:`model_known_road`, which the envs call on tuples.

    Args:
        xhat: (4,) estimate, updated in place.
        cov: (4, 4) covariance, updated in place.
        u_prev: Force applied over the last period, N.
        zr_prev: Road height at the start of the last period, m (the ZOH input of eq. 18).
        y: (2,) measurement at the end of the period.
        dt: Sample time, s.
        p: Packed parameters of the filter's (nominal) model.
        q: (4,) diagonal of the discrete process-noise covariance Q.
        r: (2,) diagonal of the measurement-noise covariance R.
        hm: (2, 4) output matrix H of eq. (17).
    """
    model = model_known_road(xhat[0], xhat[1], xhat[2], xhat[3], p)
    _cycle_arrays(xhat, cov, model, u_prev, zr_prev, y, _h_tuple(hm), dt, q, r)


# --------------------------------------------------------------------------- #
# Road-free filter in relative coordinates (observable: docs/ROBUSTNESS.md)
# --------------------------------------------------------------------------- #
H_RELATIVE = QUARTER_CAR.output_matrix_relative()
"""The two sensors of eq. (17) in the relative state ``[z_s - z_u, z_s', z_u - z_r, z_u']``."""

RELATIVE_STATE_NAMES: tuple[str, ...] = tuple(s.name for s in QUARTER_CAR.relative_states)

# Scale of the unknown road velocity, m/s. The paper road's vertical velocity peaks at
# 0.15 m/s (RMS 0.057); a white stand-in for a smooth, correlated signal must be larger
# than its RMS or the filter trusts the model too long between the bump's slopes. With 0.3 m/s
# and the default sensors the velocity errors on the paper road are 1.8-1.9x Table 2's RMS
# (tests/test_filters.py); the known-road filter, which is told the road, does better.
DEFAULT_ROAD_VELOCITY_STD = 0.3
# Model-error floor of the road-free filter (discrete Q diagonal, relative-state units squared).
# Smaller than the known-road floor: there is no held-road error to cover, the road enters only
# through its velocity (covered by road_free_q), what remains is the secant linearisation.
DEFAULT_ROAD_FREE_Q_FLOOR = (1e-8, 1e-7, 1e-8, 1e-5)


@njit(cache=True, inline="always")
def model_relative(x0: float, x1: float, x2: float, x3: float, p: np.ndarray) -> tuple:
    """``(A_r(x_hat), B_r, 0)`` of the relative model (:func:`fill_model_relative`) as tuples."""
    return _model(x0, x1, x2, x3, p, True)


@njit(cache=True)
def fill_model_relative(xr: np.ndarray, p: np.ndarray, a: np.ndarray, g: np.ndarray) -> None:
    """Write ``A_r(x_hat)`` (4, 4) and the force column ``B_r`` (4, 1) of the relative model.

    With ``x_r = [d, z_s', e, z_u']``, ``d = z_s - z_u``, ``e = z_u - z_r`` and
    the secant coefficients ``k = K_s + K_sn d^2``, ``b`` (as in :func:`fill_model`):

        d'    = z_s' - z_u'
        z_s'' = (u - k d - b (z_s' - z_u')) / m_s
        e'    = z_u' - z_r'                       (z_r' enters as process noise)
        z_u'' = (k d + b (z_s' - z_u') - K_t e - u) / m_u

    The road appears only through its velocity, which the filter does not know.
    """
    am, b_r, _ = model_relative(xr[0], xr[1], xr[2], xr[3], p)
    _store_matrix(am, a)
    for i in range(4):
        g[i, 0] = b_r[i]


@njit(cache=True, fastmath=FASTMATH)
def kf_step_road_free(
    xhat: np.ndarray,
    cov: np.ndarray,
    u_prev: float,
    y: np.ndarray,
    dt: float,
    p: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
) -> None:
    """One cycle of the road-free filter on ``x_r = [z_s - z_u, z_s', z_u - z_r, z_u']``.

    Same predictor and update as :func:`kf_step` (:func:`kf_cycle`), on the
    relative model of :func:`fill_model_relative` with the force as the only
    known input; the unknown road velocity is covered by ``q`` (see
    :func:`road_free_q`).

    Args:
        xhat: (4,) relative estimate, updated in place.
        cov: (4, 4) covariance, updated in place.
        u_prev: Force applied over the last period, N.
        y: (2,) measurement (deflection, relative velocity) at the end of the period.
        dt: Sample time, s.
        p: Packed parameters of the filter's (nominal) model.
        q: (4,) diagonal of the discrete process-noise covariance.
        r: (2,) diagonal of the measurement-noise covariance.
    """
    model = model_relative(xhat[0], xhat[1], xhat[2], xhat[3], p)
    _cycle_arrays(xhat, cov, model, u_prev, 0.0, y, _h_tuple(H_RELATIVE), dt, q, r)


@njit(cache=True, inline="always")
def accelerometer_update(
    x: tuple, pc: tuple, y_acc: float, u: float, r_acc: float, p: np.ndarray, relative: bool
) -> tuple:
    """Scalar measurement update with a body accelerometer, ``y = z_s'' + v``, ``var(v) = r_acc``.

    ``z_s'' = (u - f_s(d) - f_d(v)) / m_s`` (eq. 1) is predicted with the nonlinear
    spring and damper at the estimate; the gain uses its Jacobian (an extended
    Kalman update). Applied after the two-channel update of :func:`kf_cycle`
    (independent noises: sequential updates are exact). On tuples, as
    :func:`kf_cycle`; returns ``(x_hat, P)`` (Joseph form).

    Args:
        x: Estimate (4-tuple), absolute (``relative=False``) or relative coordinates.
        pc: Covariance (row-major 16-tuple).
        y_acc: Accelerometer reading, m/s^2.
        u: Force command over the period, N.
        r_acc: Accelerometer noise variance, (m/s^2)^2.
        p: Packed parameters of the filter's (nominal) model.
        relative: The estimate is ``[z_s - z_u, z_s', z_u - z_r, z_u']``.
    """
    xa = from_relative(x, _NO_R) if relative else x
    pred = dynamics(xa, (u,), _NO_R, _NO_W, coefficients(xa, p), p)[_ACC_STATE]
    # The gain's row: the tangent model's body-acceleration row, in the estimate's coordinates.
    ct = tangent_coefficients(xa, p)
    h0 = _column(_E0, ct, p, relative)[_ACC_STATE]
    h1 = _column(_E1, ct, p, relative)[_ACC_STATE]
    h2 = _column(_E2, ct, p, relative)[_ACC_STATE]
    h3 = _column(_E3, ct, p, relative)[_ACC_STATE]
    ph = _mv4(pc, h0, h1, h2, h3)
    s = r_acc + h0 * ph[0] + h1 * ph[1] + h2 * ph[2] + h3 * ph[3]
    innov = y_acc - pred
    k = (ph[0] / s, ph[1] / s, ph[2] / s, ph[3] / s)
    xn = (x[0] + k[0] * innov, x[1] + k[1] * innov, x[2] + k[2] * innov, x[3] + k[3] * innov)
    ikh = (
        1.0 - k[0] * h0, -k[0] * h1, -k[0] * h2, -k[0] * h3,
        -k[1] * h0, 1.0 - k[1] * h1, -k[1] * h2, -k[1] * h3,
        -k[2] * h0, -k[2] * h1, 1.0 - k[2] * h2, -k[2] * h3,
        -k[3] * h0, -k[3] * h1, -k[3] * h2, 1.0 - k[3] * h3,
    )  # fmt: skip
    return xn, _joseph(_mmt4(_mm4(ikh, pc), ikh), k, r_acc, _ZERO4, 0.0)


def road_free_q(params: QuarterCarParams, dt: float, road_velocity_std: float, floor: np.ndarray) -> np.ndarray:
    """Discrete process-noise diagonal of the road-free filter.

    The road velocity ``w = z_r'`` is modelled as white, held over a period,
    with standard deviation ``road_velocity_std`` (m/s). It drives the relative
    state through ``Gamma_w = int_0^dt expm(A_r s) ds [0, 0, -1, 0]^T`` (the
    linear model at rest), so ``Q = diag(floor) + road_velocity_std^2 diag(Gamma_w Gamma_w^T)``.

    Args:
        params: The filter's (nominal) model.
        dt: Sample time, s.
        road_velocity_std: Scale of the unknown road velocity, m/s.
        floor: (4,) model-error floor added to the diagonal.
    """
    a = np.empty((4, 4))
    g = np.empty((4, 1))
    fill_model_relative(np.zeros(4), params.as_array(), a, g)
    phi = np.empty((4, 4))
    gam = np.empty((4, 1))
    _, road_rate = QUARTER_CAR.relative_transform()  # x_r' gains D z_r': the road velocity's column
    zoh_discretize(a, road_rate, float(dt), phi, gam)
    return np.asarray(floor, dtype=np.float64).reshape(4) + road_velocity_std**2 * gam[:, 0] ** 2


# The span of the preview the road-preview filter fits for the road velocity: 0.1 s at any dt
# (10 samples at 10 ms), which averages the scanner's noise to a fifth of one sample's; a choice
# of the benchmark, not tuned (docs/CONTROL.md, "Preview in the filter").
PREVIEW_RATE_SECONDS = 0.1
# The road-preview filter's road-velocity error beyond the scanner's noise, m/s: what the fit and
# the held mean miss of a rough road's velocity (content faster than the 0.1 s fit, and within a
# period). Chosen on training roads, not on a scored road (docs/CONTROL.md, "Preview in the filter").
PREVIEW_RATE_FLOOR = 0.1


def preview_rate_weights(preview_steps: int, dt: float, preview_std: float) -> tuple[np.ndarray, float]:
    """Weights ``c`` of the road's mean velocity over the next period from the preview, and its noise std.

    The preview ``p_j = z_r(t + j dt) - z_r(t) + n_j`` (``n_j`` independent, std
    ``preview_std``) is exact at lag 0. Without noise, ``w = p_1 / dt``, the mean
    velocity over ``[t, t + dt]`` exactly. With noise, ``p(tau) = a tau + b tau^2``
    (through the origin) is fitted by least squares to the first
    ``m = round(PREVIEW_RATE_SECONDS / dt)`` samples (at least 2, at most
    ``preview_steps``) and ``w = p(dt) / dt``; a preview of one sample is not
    fitted (``p_1 / dt``). Either way ``w = c @ p[:len(c)]``.

    Args:
        preview_steps: Samples in the preview (>= 1).
        dt: Control period, s.
        preview_std: The scanner's noise std, m (0: exact).

    Returns:
        ``(c, std)``: the weights (1/s) and the standard deviation of ``w``'s noise, m/s.
    """
    if preview_steps < 1:
        raise ValueError(f"the road velocity from a preview needs preview_steps >= 1, got {preview_steps}")
    m = min(preview_steps, max(2, round(PREVIEW_RATE_SECONDS / dt)))
    if preview_std == 0.0 or m < 2:
        c = np.zeros(1)
        c[0] = 1.0 / dt
    else:
        tau = dt * np.arange(1, m + 1)
        basis = np.stack([tau, tau * tau], axis=1)
        c = np.array([dt, dt * dt]) @ np.linalg.pinv(basis) / dt
    return c, float(preview_std * np.linalg.norm(c))


def preview_rate_std(preview_steps: int, dt: float, preview_std: float) -> float:
    """The road-preview filter's default ``road_velocity_std``: the fit's noise with :data:`PREVIEW_RATE_FLOOR`, m/s."""
    _, noise = preview_rate_weights(preview_steps, dt, preview_std)
    return math.hypot(noise, PREVIEW_RATE_FLOOR)


def to_relative(x: np.ndarray, z_r: np.ndarray | float) -> np.ndarray:
    """Absolute state(s) ``(..., 4)`` and road height(s) to ``[z_s - z_u, z_s', z_u - z_r, z_u']``."""
    return QUARTER_CAR.to_relative_array(x, np.asarray(z_r, dtype=np.float64)[..., None])


class KalmanFilter:
    """The paper's known-road Kalman filter as a plain object.

    Args:
        params: The filter's model of the car (the nominal parameters).
        dt: Sample time, s.
        q: Diagonal of the discrete process-noise covariance (4,), state units squared.
        r: Diagonal of the measurement-noise covariance (2,): m^2 and (m/s)^2.
        p0: Initial covariance diagonal (4,).
    """

    def __init__(
        self,
        params: QuarterCarParams,
        dt: float,
        q: np.ndarray,
        r: np.ndarray,
        p0: np.ndarray | None = None,
    ) -> None:
        self.params = params
        self.dt = float(dt)
        self.q = np.asarray(q, dtype=np.float64).reshape(4)
        self.r = np.asarray(r, dtype=np.float64).reshape(2)
        self.p0 = np.full(4, 1e-6) if p0 is None else np.asarray(p0, dtype=np.float64).reshape(4)
        self._p = params.as_array()
        self.reset()

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Start from ``x0`` (zeros by default) with covariance ``diag(p0)``."""
        self.x = np.zeros(4) if x0 is None else np.array(x0, dtype=np.float64)
        self.cov = np.diag(self.p0)

    def step(self, u_prev: float, zr_prev: float, y: np.ndarray) -> np.ndarray:
        """Run one predict-update cycle and return a copy of the new estimate."""
        kf_step(
            self.x,
            self.cov,
            float(u_prev),
            float(zr_prev),
            np.asarray(y, dtype=np.float64),
            self.dt,
            self._p,
            self.q,
            self.r,
            H_MATRIX,
        )
        return self.x.copy()


def discretize(params: QuarterCarParams, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma_u)`` of eq. (16) at state ``x``, for inspection and tests."""
    a = np.empty((4, 4))
    g = np.empty((4, 2))
    fill_model(np.asarray(x, dtype=np.float64), params.as_array(), a, g)
    phi = np.empty((4, 4))
    gam = np.empty((4, 2))
    zoh_discretize(a, g, float(dt), phi, gam)
    return phi, gam

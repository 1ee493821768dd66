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
(the paper's assumption, DOMAIN.md section 2). The paper's printed
``Phi(x_hat(k-1)) P Phi^T(x_hat(k))`` uses two different Phi; we use the same
one on both sides, as a covariance propagation must. The Joseph form keeps P
symmetric positive definite in floating point.

The kernels are numba functions on small arrays so that the single and the
batched env share them; :class:`KalmanFilter` wraps them for direct use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from susp_gym.params import P_BS, P_BSN, P_KS, P_KSN, P_KT, P_MS, P_MU, P_ODD, QuarterCarParams
from susp_gym.plant import FASTMATH, secant_coefficients
from susp_gym.sensors import H_MATRIX

_TAYLOR_ORDER = 10  # with ||A dt / 2^s|| <= 0.5 the truncation error is below 1e-10
N_WORK = 96  # floats of scratch zoh_discretize needs

# Offsets of the scratch blocks in ``work`` (4x4 blocks row-major with stride 4 unless noted).
_W_AH, _W_PSI, _W_TMP, _W_GTMP = 0, 16, 32, 48  # zoh_discretize
_W_PHI, _W_GAM = 64, 80  # its results, read by kf_predict
_W_PTMP, _W_XN = 96, 112  # kf_predict: Phi P, the new estimate (4)
_W_PH, _W_KG, _W_IKH, _W_UTMP = 64, 72, 80, 96  # kf_update: P H^T and K (stride 2), I - K H, a product


@njit(cache=True)
def zoh_discretize(a: np.ndarray, g: np.ndarray, dt: float, phi: np.ndarray, gam: np.ndarray, work: np.ndarray) -> None:
    """Zero-order-hold discretisation ``(Phi, Gamma)`` of ``x' = A x + G u`` over ``dt``.

    Scaling and squaring on the block matrix ``[[A, G], [0, 0]]``, carried as its
    two blocks: ``Psi = sum_k (A h)^k / (k+1)!``, ``Phi = I + A h Psi``,
    ``Gamma = Psi G h``, then ``s`` squarings ``(Phi, Gamma) <- (Phi^2, Phi Gamma + Gamma)``.

    Args:
        a: (n, n) continuous state matrix, n <= 4.
        g: (n, m) continuous input matrix, m <= 4.
        dt: Sample time, s.
        phi: (n, n) output.
        gam: (n, m) output.
        work: Scratch of at least ``N_WORK`` floats.
    """
    n = a.shape[0]
    m = g.shape[1]
    # The filters' sizes get loops with constant bounds, which the compiler
    # unrolls (about twice as fast); same operations in the same order.
    if n == 4 and m == 2:
        _zoh_sized(a, g, dt, work, 4, 2)
    elif n == 4 and m == 1:
        _zoh_sized(a, g, dt, work, 4, 1)
    else:
        _zoh_sized(a, g, dt, work, n, m)
    for i in range(n):
        for j in range(n):
            phi[i, j] = work[_W_PHI + 4 * i + j]
        for j in range(m):
            gam[i, j] = work[_W_GAM + 4 * i + j]


# 4x4 matrices as 16-tuples (row-major): numba keeps them in registers, where the
# flat scratch of the general path is reloaded after every store (it may alias ``a``
# and ``g``). Every sum starts from 0.0 and adds the terms in the general loops'
# order, so both paths give the same bits.
@njit(cache=True, inline="always")
def _mm4(x: tuple, y: tuple) -> tuple:
    """``x @ y`` of two row-major 4x4 tuples, summed as ``((((0 + x_i0 y_0j) + x_i1 y_1j) + ...)``."""
    return (
        0.0 + x[0] * y[0] + x[1] * y[4] + x[2] * y[8] + x[3] * y[12],
        0.0 + x[0] * y[1] + x[1] * y[5] + x[2] * y[9] + x[3] * y[13],
        0.0 + x[0] * y[2] + x[1] * y[6] + x[2] * y[10] + x[3] * y[14],
        0.0 + x[0] * y[3] + x[1] * y[7] + x[2] * y[11] + x[3] * y[15],
        0.0 + x[4] * y[0] + x[5] * y[4] + x[6] * y[8] + x[7] * y[12],
        0.0 + x[4] * y[1] + x[5] * y[5] + x[6] * y[9] + x[7] * y[13],
        0.0 + x[4] * y[2] + x[5] * y[6] + x[6] * y[10] + x[7] * y[14],
        0.0 + x[4] * y[3] + x[5] * y[7] + x[6] * y[11] + x[7] * y[15],
        0.0 + x[8] * y[0] + x[9] * y[4] + x[10] * y[8] + x[11] * y[12],
        0.0 + x[8] * y[1] + x[9] * y[5] + x[10] * y[9] + x[11] * y[13],
        0.0 + x[8] * y[2] + x[9] * y[6] + x[10] * y[10] + x[11] * y[14],
        0.0 + x[8] * y[3] + x[9] * y[7] + x[10] * y[11] + x[11] * y[15],
        0.0 + x[12] * y[0] + x[13] * y[4] + x[14] * y[8] + x[15] * y[12],
        0.0 + x[12] * y[1] + x[13] * y[5] + x[14] * y[9] + x[15] * y[13],
        0.0 + x[12] * y[2] + x[13] * y[6] + x[14] * y[10] + x[15] * y[14],
        0.0 + x[12] * y[3] + x[13] * y[7] + x[14] * y[11] + x[15] * y[15],
    )


@njit(cache=True, inline="always")
def _mv4(x: tuple, v0: float, v1: float, v2: float, v3: float, c0: float, c1: float, c2: float, c3: float) -> tuple:
    """``c + x @ v`` for a row-major 4x4 tuple, summed as ``((((c_i + x_i0 v_0) + x_i1 v_1) + ...)``."""
    return (
        c0 + x[0] * v0 + x[1] * v1 + x[2] * v2 + x[3] * v3,
        c1 + x[4] * v0 + x[5] * v1 + x[6] * v2 + x[7] * v3,
        c2 + x[8] * v0 + x[9] * v1 + x[10] * v2 + x[11] * v3,
        c3 + x[12] * v0 + x[13] * v1 + x[14] * v2 + x[15] * v3,
    )


@njit(cache=True, inline="always")
def _scaled_plus_identity(c: float, x: tuple) -> tuple:
    """``c x + I`` for a row-major 4x4 tuple (the diagonal: ``c x_ii + 1``)."""
    return (
        c * x[0] + 1.0, c * x[1], c * x[2], c * x[3],
        c * x[4], c * x[5] + 1.0, c * x[6], c * x[7],
        c * x[8], c * x[9], c * x[10] + 1.0, c * x[11],
        c * x[12], c * x[13], c * x[14], c * x[15] + 1.0,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _zoh4(a: np.ndarray, g: np.ndarray, dt: float, work: np.ndarray, m: int) -> None:
    # _zoh_sized for n = 4, m = 1 or 2, on 16-tuples; same operations in the same order.
    norm = 0.0
    for i in range(4):
        row = 0.0
        for j in range(4):
            row += abs(a[i, j])
        norm = max(norm, row)
    norm *= dt
    s = 0
    while norm > 0.5 and s < 64:  # capped: an infinite norm (a diverged estimate) must not hang
        norm *= 0.5
        s += 1
    h = dt / (2.0**s)
    ah = (
        a[0, 0] * h, a[0, 1] * h, a[0, 2] * h, a[0, 3] * h,
        a[1, 0] * h, a[1, 1] * h, a[1, 2] * h, a[1, 3] * h,
        a[2, 0] * h, a[2, 1] * h, a[2, 2] * h, a[2, 3] * h,
        a[3, 0] * h, a[3, 1] * h, a[3, 2] * h, a[3, 3] * h,
    )  # fmt: skip
    psi = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    for k in range(_TAYLOR_ORDER, 0, -1):
        psi = _scaled_plus_identity(1.0 / (k + 1.0), _mm4(ah, psi))
    phi = _scaled_plus_identity(1.0, _mm4(ah, psi))
    # Gamma's columns: (Psi G) h, then Gamma <- Gamma + Phi Gamma at each squaring.
    g0 = _mv4(psi, g[0, 0], g[1, 0], g[2, 0], g[3, 0], 0.0, 0.0, 0.0, 0.0)
    c0 = (g0[0] * h, g0[1] * h, g0[2] * h, g0[3] * h)
    c1 = (0.0, 0.0, 0.0, 0.0)
    if m == 2:
        g1 = _mv4(psi, g[0, 1], g[1, 1], g[2, 1], g[3, 1], 0.0, 0.0, 0.0, 0.0)
        c1 = (g1[0] * h, g1[1] * h, g1[2] * h, g1[3] * h)
    for _ in range(s):
        c0 = _mv4(phi, c0[0], c0[1], c0[2], c0[3], c0[0], c0[1], c0[2], c0[3])
        if m == 2:
            c1 = _mv4(phi, c1[0], c1[1], c1[2], c1[3], c1[0], c1[1], c1[2], c1[3])
        phi = _mm4(phi, phi)
    for i in range(16):
        work[_W_PHI + i] = phi[i]
    for i in range(4):
        work[_W_GAM + 4 * i] = c0[i]
        if m == 2:
            work[_W_GAM + 4 * i + 1] = c1[i]


@njit(cache=True, inline="always")
def _zoh_sized(a: np.ndarray, g: np.ndarray, dt: float, work: np.ndarray, n: int, m: int) -> None:
    # Leaves Phi at work[_W_PHI:] and Gamma at work[_W_GAM:], row-major with stride 4.
    # All scratch is indexed flat: a reshaped view costs a runtime call and a
    # reference count per use, more than the arithmetic of these 4x4 products.
    if n == 4 and (m == 1 or m == 2):
        _zoh4(a, g, dt, work, m)
        return
    norm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(a[i, j])
        norm = max(norm, row)
    norm *= dt
    s = 0
    while norm > 0.5 and s < 64:  # capped: an infinite norm (a diverged estimate) must not hang
        norm *= 0.5
        s += 1
    h = dt / (2.0**s)
    for i in range(n):
        for j in range(n):
            work[_W_AH + 4 * i + j] = a[i, j] * h
            work[_W_PSI + 4 * i + j] = 0.0
        work[_W_PSI + 4 * i + i] = 1.0
    # Horner: Psi = I + Ah/2 (I + Ah/3 (... (I + Ah/(N+1))))
    for k in range(_TAYLOR_ORDER, 0, -1):
        c = 1.0 / (k + 1.0)
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for r in range(n):
                    acc += work[_W_AH + 4 * i + r] * work[_W_PSI + 4 * r + j]
                work[_W_TMP + 4 * i + j] = c * acc
        for i in range(n):
            for j in range(n):
                work[_W_PSI + 4 * i + j] = work[_W_TMP + 4 * i + j]
            work[_W_PSI + 4 * i + i] += 1.0
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for r in range(n):
                acc += work[_W_AH + 4 * i + r] * work[_W_PSI + 4 * r + j]
            work[_W_PHI + 4 * i + j] = acc
        work[_W_PHI + 4 * i + i] += 1.0
        for j in range(m):
            acc = 0.0
            for r in range(n):
                acc += work[_W_PSI + 4 * i + r] * g[r, j]
            work[_W_GAM + 4 * i + j] = acc * h
    for _ in range(s):
        for i in range(n):
            for j in range(m):
                acc = work[_W_GAM + 4 * i + j]
                for r in range(n):
                    acc += work[_W_PHI + 4 * i + r] * work[_W_GAM + 4 * r + j]
                work[_W_GTMP + 4 * i + j] = acc
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for r in range(n):
                    acc += work[_W_PHI + 4 * i + r] * work[_W_PHI + 4 * r + j]
                work[_W_TMP + 4 * i + j] = acc
        for i in range(n):
            for j in range(n):
                work[_W_PHI + 4 * i + j] = work[_W_TMP + 4 * i + j]
            for j in range(m):
                work[_W_GAM + 4 * i + j] = work[_W_GTMP + 4 * i + j]


@njit(cache=True)
def fill_model(xhat: np.ndarray, p: np.ndarray, a: np.ndarray, g: np.ndarray) -> None:
    """Write ``A_f(x_hat)`` (4, 4) and ``G = [B_f, E]`` (4, 2) of eq. (15) for packed params ``p``."""
    d = xhat[0] - xhat[2]
    v = xhat[1] - xhat[3]
    k, b = secant_coefficients(d, v, p)
    ms = p[P_MS]
    mu = p[P_MU]
    kt = p[P_KT]
    for i in range(4):
        for j in range(4):
            a[i, j] = 0.0
    a[0, 1] = 1.0
    a[1, 0] = -k / ms
    a[1, 1] = -b / ms
    a[1, 2] = k / ms
    a[1, 3] = b / ms
    a[2, 3] = 1.0
    a[3, 0] = k / mu
    a[3, 1] = b / mu
    a[3, 2] = -(k + kt) / mu
    a[3, 3] = -b / mu
    for i in range(4):
        g[i, 0] = 0.0
        g[i, 1] = 0.0
    g[1, 0] = 1.0 / ms
    g[3, 0] = -1.0 / mu
    g[3, 1] = kt / mu


@njit(cache=True)
def kf_predict(
    xhat: np.ndarray,
    cov: np.ndarray,
    a: np.ndarray,
    g: np.ndarray,
    inputs: np.ndarray,
    dt: float,
    q: np.ndarray,
    work: np.ndarray,
) -> None:
    """Time update in place: ``x <- Phi x + Gamma u~``, ``P <- Phi P Phi^T + diag(q)``."""
    n = a.shape[0]
    m = g.shape[1]
    # Constant sizes for the filters' shapes, as in zoh_discretize.
    if n == 4 and m == 2:
        _predict_sized(xhat, cov, a, g, inputs, dt, q, work, 4, 2)
    elif n == 4 and m == 1:
        _predict_sized(xhat, cov, a, g, inputs, dt, q, work, 4, 1)
    else:
        _predict_sized(xhat, cov, a, g, inputs, dt, q, work, n, m)


@njit(cache=True, inline="always")
def _predict_sized(
    xhat: np.ndarray,
    cov: np.ndarray,
    a: np.ndarray,
    g: np.ndarray,
    inputs: np.ndarray,
    dt: float,
    q: np.ndarray,
    work: np.ndarray,
    n: int,
    m: int,
) -> None:
    _zoh_sized(a, g, dt, work, n, m)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += work[_W_PHI + 4 * i + j] * xhat[j]
        for j in range(m):
            acc += work[_W_GAM + 4 * i + j] * inputs[j]
        work[_W_XN + i] = acc
    for i in range(n):
        xhat[i] = work[_W_XN + i]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for r in range(n):
                acc += work[_W_PHI + 4 * i + r] * cov[r, j]
            work[_W_PTMP + 4 * i + j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for r in range(n):
                acc += work[_W_PTMP + 4 * i + r] * work[_W_PHI + 4 * j + r]
            cov[i, j] = acc
            cov[j, i] = acc
        cov[i, i] += q[i]


@njit(cache=True)
def kf_update(
    xhat: np.ndarray, cov: np.ndarray, y: np.ndarray, hm: np.ndarray, r: np.ndarray, work: np.ndarray
) -> None:
    """Measurement update in place for a two-channel measurement ``y = H x + v``, ``R = diag(r)``."""
    n = hm.shape[1]
    if n == 4:  # constant size, as in zoh_discretize
        _update_sized(xhat, cov, y, hm, r, work, 4)
    else:
        _update_sized(xhat, cov, y, hm, r, work, n)


@njit(cache=True, inline="always")
def _update_sized(
    xhat: np.ndarray, cov: np.ndarray, y: np.ndarray, hm: np.ndarray, r: np.ndarray, work: np.ndarray, n: int
) -> None:
    # Flat scratch, as in _zoh_sized: P H^T and the gain K (stride 2), I - K H, a product.
    for i in range(n):
        for j in range(2):
            acc = 0.0
            for c in range(n):
                acc += cov[i, c] * hm[j, c]
            work[_W_PH + 2 * i + j] = acc
    s00 = r[0]
    s01 = 0.0
    s11 = r[1]
    for c in range(n):
        s00 += hm[0, c] * work[_W_PH + 2 * c + 0]
        s01 += hm[0, c] * work[_W_PH + 2 * c + 1]
        s11 += hm[1, c] * work[_W_PH + 2 * c + 1]
    det = s00 * s11 - s01 * s01
    i00 = s11 / det
    i01 = -s01 / det
    i11 = s00 / det
    for i in range(n):
        work[_W_KG + 2 * i + 0] = work[_W_PH + 2 * i + 0] * i00 + work[_W_PH + 2 * i + 1] * i01
        work[_W_KG + 2 * i + 1] = work[_W_PH + 2 * i + 0] * i01 + work[_W_PH + 2 * i + 1] * i11
    e0 = y[0]
    e1 = y[1]
    for c in range(n):
        e0 -= hm[0, c] * xhat[c]
        e1 -= hm[1, c] * xhat[c]
    for i in range(n):
        xhat[i] += work[_W_KG + 2 * i + 0] * e0 + work[_W_KG + 2 * i + 1] * e1
    for i in range(n):
        for j in range(n):
            work[_W_IKH + 4 * i + j] = -(work[_W_KG + 2 * i + 0] * hm[0, j] + work[_W_KG + 2 * i + 1] * hm[1, j])
        work[_W_IKH + 4 * i + i] += 1.0
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for c in range(n):
                acc += work[_W_IKH + 4 * i + c] * cov[c, j]
            work[_W_UTMP + 4 * i + j] = acc
    for i in range(n):
        for j in range(i, n):
            ki0 = work[_W_KG + 2 * i + 0]
            ki1 = work[_W_KG + 2 * i + 1]
            acc = ki0 * work[_W_KG + 2 * j + 0] * r[0] + ki1 * work[_W_KG + 2 * j + 1] * r[1]
            for c in range(n):
                acc += work[_W_UTMP + 4 * i + c] * work[_W_IKH + 4 * j + c]
            cov[i, j] = acc
            cov[j, i] = acc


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
    work: np.ndarray,
) -> None:
    """One cycle of the paper's known-road filter: predict with the last ``[u, z_r]``, update with ``y``.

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
        work: Scratch of at least ``N_WORK + 64`` floats.
    """
    a = work[128:144].reshape((4, 4))
    g = work[144:152].reshape((4, 2))
    inputs = work[152:154]
    fill_model(xhat, p, a, g)
    inputs[0] = u_prev
    inputs[1] = zr_prev
    # The sizes are fixed here (A 4x4, G 4x2, H 2x4): call the constant-size
    # kernels directly, so that only one variant of each is compiled.
    _predict_sized(xhat, cov, a, g, inputs, dt, q, work, 4, 2)
    _update_sized(xhat, cov, y, hm, r, work, 4)


KF_WORK_SIZE = 160


# --------------------------------------------------------------------------- #
# Road-free filter in relative coordinates (DOMAIN.md section 2)
# --------------------------------------------------------------------------- #
H_RELATIVE = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, -1.0]])
"""The two sensors of eq. (17) in the relative state ``[z_s - z_u, z_s', z_u - z_r, z_u']``."""

RELATIVE_STATE_NAMES: tuple[str, ...] = ("deflection", "z_s_dot", "tire_deflection", "z_u_dot")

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
    d = xr[0]
    v = xr[1] - xr[3]
    k, b = secant_coefficients(d, v, p)
    ms = p[P_MS]
    mu = p[P_MU]
    kt = p[P_KT]
    for i in range(4):
        for j in range(4):
            a[i, j] = 0.0
    a[0, 1] = 1.0
    a[0, 3] = -1.0
    a[1, 0] = -k / ms
    a[1, 1] = -b / ms
    a[1, 3] = b / ms
    a[2, 3] = 1.0
    a[3, 0] = k / mu
    a[3, 1] = b / mu
    a[3, 2] = -kt / mu
    a[3, 3] = -b / mu
    for i in range(4):
        g[i, 0] = 0.0
    g[1, 0] = 1.0 / ms
    g[3, 0] = -1.0 / mu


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
    work: np.ndarray,
) -> None:
    """One cycle of the road-free filter on ``x_r = [z_s - z_u, z_s', z_u - z_r, z_u']``.

    Same predictor and update as :func:`kf_step` (:func:`kf_predict`,
    :func:`kf_update`), on the relative model of :func:`fill_model_relative`
    with the force as the only known input; the unknown road velocity is
    covered by ``q`` (see :func:`road_free_q`).

    Args:
        xhat: (4,) relative estimate, updated in place.
        cov: (4, 4) covariance, updated in place.
        u_prev: Force applied over the last period, N.
        y: (2,) measurement (deflection, relative velocity) at the end of the period.
        dt: Sample time, s.
        p: Packed parameters of the filter's (nominal) model.
        q: (4,) diagonal of the discrete process-noise covariance.
        r: (2,) diagonal of the measurement-noise covariance.
        work: Scratch of at least ``KF_WORK_SIZE`` floats.
    """
    a = work[128:144].reshape((4, 4))
    g = work[144:148].reshape((4, 1))
    inputs = work[152:153]
    fill_model_relative(xhat, p, a, g)
    inputs[0] = u_prev
    # The sized kernels directly, as kf_step does: one variant to compile.
    _predict_sized(xhat, cov, a, g, inputs, dt, q, work, 4, 1)
    _update_sized(xhat, cov, y, H_RELATIVE, r, work, 4)


@njit(cache=True)
def kf_update_accelerometer(
    xhat: np.ndarray,
    cov: np.ndarray,
    y_acc: float,
    u: float,
    r_acc: float,
    p: np.ndarray,
    relative: bool,
    work: np.ndarray,
) -> None:
    """Scalar measurement update with a body accelerometer, ``y = z_s'' + v``, ``var(v) = r_acc``.

    ``z_s'' = (u - f_s(d) - f_d(v)) / m_s`` (eq. 1) is predicted with the nonlinear
    spring and damper at the estimate; the gain uses its Jacobian (an extended
    Kalman update). Applied after the two-channel update of :func:`kf_step` or
    :func:`kf_step_road_free` (independent noises: sequential updates are exact).

    Args:
        xhat: (4,) estimate, absolute (``relative=False``) or relative coordinates.
        cov: (4, 4) covariance, updated in place (Joseph form).
        y_acc: Accelerometer reading, m/s^2.
        u: Force command over the period, N.
        r_acc: Accelerometer noise variance, (m/s^2)^2.
        p: Packed parameters of the filter's (nominal) model.
        relative: The estimate is ``[z_s - z_u, z_s', z_u - z_r, z_u']``.
        work: Scratch of at least ``KF_WORK_SIZE`` floats.
    """
    d = xhat[0] if relative else xhat[0] - xhat[2]
    v = xhat[1] - xhat[3]
    odd = p[P_ODD] > 0.5
    quad = v * abs(v) if odd else v * v
    ms = p[P_MS]
    pred = (u - p[P_KS] * d - p[P_KSN] * d * d * d - p[P_BS] * v - p[P_BSN] * quad) / ms
    dk = -(p[P_KS] + 3.0 * p[P_KSN] * d * d) / ms  # d pred / d deflection
    db = -(p[P_BS] + 2.0 * p[P_BSN] * (abs(v) if odd else v)) / ms  # d pred / d relative velocity
    hrow = work[64:68]
    hrow[0] = dk
    hrow[1] = db
    hrow[2] = 0.0 if relative else -dk
    hrow[3] = -db
    ph = work[68:72]
    s = r_acc
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += cov[i, j] * hrow[j]
        ph[i] = acc
    for i in range(4):
        s += hrow[i] * ph[i]
    innov = y_acc - pred
    kg = work[72:76]
    for i in range(4):
        kg[i] = ph[i] / s
        xhat[i] += kg[i] * innov
    ikh = work[80:96].reshape((4, 4))
    tmp = work[96:112].reshape((4, 4))
    for i in range(4):
        for j in range(4):
            ikh[i, j] = -kg[i] * hrow[j]
        ikh[i, i] += 1.0
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for c in range(4):
                acc += ikh[i, c] * cov[c, j]
            tmp[i, j] = acc
    for i in range(4):
        for j in range(i, 4):
            acc = kg[i] * kg[j] * r_acc
            for c in range(4):
                acc += tmp[i, c] * ikh[j, c]
            cov[i, j] = acc
            cov[j, i] = acc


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
    zoh_discretize(a, np.array([[0.0], [0.0], [-1.0], [0.0]]), float(dt), phi, gam, np.zeros(N_WORK))
    return np.asarray(floor, dtype=np.float64).reshape(4) + road_velocity_std**2 * gam[:, 0] ** 2


def to_relative(x: np.ndarray, z_r: np.ndarray | float) -> np.ndarray:
    """Absolute state(s) ``(..., 4)`` and road height(s) to ``[z_s - z_u, z_s', z_u - z_r, z_u']``."""
    x = np.asarray(x, dtype=np.float64)
    out = x.copy()
    out[..., 0] = x[..., 0] - x[..., 2]
    out[..., 2] = x[..., 2] - np.asarray(z_r, dtype=np.float64)
    return out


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
        self._work = np.zeros(KF_WORK_SIZE)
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
            self._work,
        )
        return self.x.copy()


def discretize(params: QuarterCarParams, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma_u)`` of eq. (16) at state ``x``, for inspection and tests."""
    a = np.empty((4, 4))
    g = np.empty((4, 2))
    fill_model(np.asarray(x, dtype=np.float64), params.as_array(), a, g)
    phi = np.empty((4, 4))
    gam = np.empty((4, 2))
    zoh_discretize(a, g, float(dt), phi, gam, np.zeros(N_WORK))
    return phi, gam

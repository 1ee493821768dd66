"""One control step of the whole simulated loop, for one car or a batch.

``step_kernel`` chains the pieces in the order a real loop runs them:

1. the commanded force ``u`` (held) goes through the actuator (ideal by default;
   optionally a first-order lag and a rate limit, resolved at every physics
   sub-step), and the actuator force and the road drive the plant over one
   control period (:func:`susp_gym.plant.integrate_period`, RK4 sub-steps);
2. the sensors read ``y = H x + v`` at the end of the period (:mod:`susp_gym.sensors`),
   plus the body acceleration when the accelerometer is on;
3. the Kalman filter predicts with ``[u, z_r]`` (known road, the paper's) or ``u``
   alone (road-free, relative coordinates) and updates with ``y`` (:mod:`susp_gym.kalman`);
4. RSD, RTF, the reward (:mod:`susp_gym.reward`) and the end-of-episode flags.

The single env calls it once per step; the batched env calls the very same
function for each car in a parallel loop. Everything a car carries between steps
lives in one float vector (layout ``S_*``) and everything fixed for an episode in
another (layout ``C_*``), which keeps the kernel's call cheap.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numba import njit, prange

from susp_gym.jit_cache import key_on_sources
from susp_gym.kalman import KF_WORK_SIZE, kf_step, kf_step_road_free, kf_update_accelerometer
from susp_gym.params import N_PARAMS, P_G, P_KT, P_MS, P_MU, P_XR
from susp_gym.plant import integrate_period
from susp_gym.reward import reward
from susp_gym.sensors import H_MATRIX, measure

# numba's threading layer for step_batch, unless the user chose one (NUMBA_THREADING_LAYER):
# numba's own "workqueue". With GNU OpenMP (numba's first choice here) the batched
# step ran 2-4x slower on a shared 2-core machine, its idle workers spinning against
# the main thread (docs/PERFORMANCE.md), and OpenMP is not fork-safe (AsyncVectorEnv
# forks). workqueue must not run parallel kernels from two Python threads at once.
if numba.config.THREADING_LAYER == "default" and "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

# Per-car state vector.
S_X = 0  # true state x (4)
S_XHAT = 4  # estimate x_hat (4)
S_COV = 8  # covariance P (16, row-major)
S_K = 24  # control steps taken
S_FORCE = 25  # actuator force at the end of the last period, N (the lag's and rate limit's memory)
S_SIZE = 26

# Per-episode configuration vector.
C_NSUB = 0  # physics sub-steps per control period
C_H = 1  # physics step, s
C_DT = 2  # control period, s
C_FMAX = 3  # force at action 1, N
C_TRAVEL = 4  # 1.0: end the episode when |RSD| >= 1
C_SENSOR_STD = 5  # (2) sensor noise standard deviations
C_PROC_STD = 7  # (2) process-noise accelerations on body and wheel, m/s^2
C_KF_Q = 9  # (4) filter Q diagonal
C_KF_R = 13  # (2) filter R diagonal
C_RW = 15  # (4) reward weights
C_P_TRUE = 19  # (N_PARAMS) the plant's parameters
C_P_NOM = C_P_TRUE + N_PARAMS  # (N_PARAMS) the filter's nominal parameters
C_BOUND_POS = C_P_NOM + N_PARAMS  # |z| beyond this (m) counts as divergence
C_BOUND_VEL = C_BOUND_POS + 1  # |z'| beyond this (m/s) counts as divergence
C_FILTER = C_BOUND_VEL + 1  # one of the FILTER_* codes
C_ACT_DECAY = C_FILTER + 1  # actuator lag exp(-h / tau) per physics step; 0: no lag
C_ACT_RATE = C_ACT_DECAY + 1  # largest force change per physics step, N; 0: no rate limit
C_ACC_STD = C_ACT_RATE + 1  # body accelerometer noise std, m/s^2 (0 with noise off)
C_ACC_R = C_ACC_STD + 1  # the filter's accelerometer variance, (m/s^2)^2; 0: no accelerometer
C_SIZE = C_ACC_R + 1

FILTER_KNOWN_ROAD = 0  # eq. (18): the road is a known input; x_hat = [z_s, z_s', z_u, z_u']
FILTER_ROAD_FREE = 1  # relative coordinates, no road knowledge; x_hat = [z_s - z_u, z_s', z_u - z_r, z_u']

# Per-step outputs.
O_ACC = 0  # body acceleration z_s'', m/s^2
O_ZR = 1  # road height at the end of the step, m
O_RSD = 2
O_RTF = 3
O_Y = 4  # (2) measurement
O_REWARD = 6
O_STATUS = 7  # one of the STATUS_* codes
O_FORCE = 8  # actuator force at the end of the step, N (the command when the actuator is ideal)
O_Y_ACC = 9  # body accelerometer reading, m/s^2 (0 when off)
O_SIZE = 10

STATUS_OK = 0
STATUS_TRAVEL = 1  # suspension travel used up: |RSD| >= 1
STATUS_DIVERGED = 2  # non-finite or out-of-bounds state or estimate
STATUS_PAST_END = 3  # the road has no samples for this step: the episode is over
STATUS_BAD_ACTION = 4  # NaN or infinite action

N_NOISE = 4  # standard normals per step: two sensor channels, two process-noise channels
N_NOISE_ACC = 5  # with the accelerometer: one more channel, last (so the first four keep their streams)
WORK_SIZE = KF_WORK_SIZE


@njit(cache=True, inline="always")
def _out_of_bounds(v: np.ndarray, offset: int, bpos: float, bvel: float) -> bool:
    # Written so that NaN compares as out of bounds.
    return not (
        abs(v[offset]) <= bpos
        and abs(v[offset + 1]) <= bvel
        and abs(v[offset + 2]) <= bpos
        and abs(v[offset + 3]) <= bvel
    )


@njit(cache=True)
def reset_kernel(st: np.ndarray, x0: np.ndarray, xhat0: np.ndarray, p0: np.ndarray) -> None:
    """Initialise a car's state vector: true state, estimate and covariance diagonal."""
    for i in range(S_SIZE):
        st[i] = 0.0
    for i in range(4):
        st[S_X + i] = x0[i]
        st[S_XHAT + i] = xhat0[i]
        st[S_COV + 5 * i] = p0[i]


@njit(cache=True)
def _actuated_period(
    x: np.ndarray,
    u: float,
    f0: float,
    decay: float,
    rate: float,
    road: np.ndarray,
    i0: int,
    n_sub: int,
    h: float,
    w_s: float,
    w_u: float,
    p: np.ndarray,
) -> tuple[float, float]:
    """One control period with the actuator resolved at every physics step.

    The actuator force ``f`` follows the command ``u`` through a first-order lag
    ``tau f' = u - f`` (``decay = exp(-h / tau)``), then a rate limit
    ``|f'| <= rate / h``. Over each physics step the plant gets the step's mean
    force (exact for the lag's exponential, and for the rate limit's ramp), so
    the impulse the body receives does not depend on the step size.

    Returns:
        ``(acc, f)``: the body acceleration at the end of the period with the
        force then acting, and that force.
    """
    f = f0
    acc = 0.0
    mean = f0
    for j in range(n_sub):
        if decay > 0.0:
            target = u + (f - u) * decay
            # Mean of u + (f - u) exp(-t / tau) over the step: 1 - decay = h / tau to first order.
            c = (1.0 - decay) / -np.log(decay)
            mean_lag = u + (f - u) * c
        else:
            target = u
            mean_lag = u
        step = target - f
        if rate > 0.0 and abs(step) > rate:
            step = rate if step > 0.0 else -rate
            target = f + step
            mean = f + 0.5 * step  # a ramp over the whole step: its mean is its midpoint
        elif decay > 0.0:
            mean = mean_lag
        elif rate > 0.0:
            mean = target - step * abs(step) / (2.0 * rate)  # a ramp that reaches u within the step
        else:
            mean = target
        acc = integrate_period(x, mean, road, i0 + 2 * j, 1, h, w_s, w_u, p)
        f = target
    # integrate_period's acceleration uses the force held over the last step; the body feels f now.
    return acc + (f - mean) / p[P_MS], f


@njit(cache=True)
def step_kernel(
    st: np.ndarray,
    cfg: np.ndarray,
    road: np.ndarray,
    z: np.ndarray,
    action: float,
    out: np.ndarray,
    work: np.ndarray,
) -> None:
    """Advance one car by one control period (see the module docstring).

    Args:
        st: Car state (S_SIZE,), updated in place.
        cfg: Episode configuration (C_SIZE,).
        road: Road heights every ``h / 2`` s from t = 0.
        z: Standard-normal draws for this step (N_NOISE, or N_NOISE_ACC with the accelerometer).
        action: Normalised force; clipped to [-1, 1] and scaled by ``cfg[C_FMAX]``.
        out: Outputs (O_SIZE,), overwritten.
        work: Scratch (WORK_SIZE,).
    """
    n_sub = int(cfg[C_NSUB])
    k = int(st[S_K])
    i0 = 2 * n_sub * k
    if not np.isfinite(action):
        out[O_STATUS] = STATUS_BAD_ACTION
        return
    if i0 + 2 * n_sub >= road.shape[0]:
        out[O_STATUS] = STATUS_PAST_END
        return
    a = min(1.0, max(-1.0, action))
    u = a * cfg[C_FMAX]
    x = st[S_X : S_X + 4]
    xhat = st[S_XHAT : S_XHAT + 4]
    cov = st[S_COV : S_COV + 16].reshape((4, 4))
    p_true = cfg[C_P_TRUE : C_P_TRUE + N_PARAMS]
    zr0 = road[i0]
    w_s = cfg[C_PROC_STD] * z[2]
    w_u = cfg[C_PROC_STD + 1] * z[3]
    decay = cfg[C_ACT_DECAY]
    rate = cfg[C_ACT_RATE]
    if decay <= 0.0 and rate <= 0.0:
        # Ideal actuator: the command acts over the whole period.
        acc = integrate_period(x, u, road, i0, n_sub, cfg[C_H], w_s, w_u, p_true)
        force = u
    else:
        acc, force = _actuated_period(x, u, st[S_FORCE], decay, rate, road, i0, n_sub, cfg[C_H], w_s, w_u, p_true)
    st[S_FORCE] = force
    zr1 = road[i0 + 2 * n_sub]
    st[S_K] = k + 1
    out[O_ACC] = acc
    out[O_ZR] = zr1
    out[O_FORCE] = force
    bpos = cfg[C_BOUND_POS]
    bvel = cfg[C_BOUND_VEL]
    y = out[O_Y : O_Y + 2]
    measure(x, H_MATRIX, cfg[C_SENSOR_STD : C_SENSOR_STD + 2], z, y)
    r_acc = cfg[C_ACC_R]
    y_acc = acc + cfg[C_ACC_STD] * z[4] if r_acc > 0.0 else 0.0
    out[O_Y_ACC] = y_acc
    status = STATUS_OK
    if _out_of_bounds(st, S_X, bpos, bvel) or not np.isfinite(acc):
        status = STATUS_DIVERGED
    else:
        # The filter knows the command u, not the actuator's force: a lag is unmodelled dynamics.
        p_nom = cfg[C_P_NOM : C_P_NOM + N_PARAMS]
        road_free = cfg[C_FILTER] > 0.5
        if road_free:
            kf_step_road_free(
                xhat, cov, u, y, cfg[C_DT], p_nom, cfg[C_KF_Q : C_KF_Q + 4], cfg[C_KF_R : C_KF_R + 2], work
            )
        else:
            kf_step(
                xhat,
                cov,
                u,
                zr0,
                y,
                cfg[C_DT],
                p_nom,
                cfg[C_KF_Q : C_KF_Q + 4],
                cfg[C_KF_R : C_KF_R + 2],
                H_MATRIX,
                work,
            )
        if r_acc > 0.0:
            kf_update_accelerometer(xhat, cov, y_acc, u, r_acc, p_nom, road_free, work)
        if _out_of_bounds(st, S_XHAT, bpos, bvel):
            status = STATUS_DIVERGED
    rsd = (x[0] - x[2]) / p_true[P_XR]
    rtf = p_true[P_KT] * (x[2] - zr1) / ((p_true[P_MS] + p_true[P_MU]) * p_true[P_G])
    out[O_RSD] = rsd
    out[O_RTF] = rtf
    out[O_REWARD] = reward(acc, rsd, rtf, a, cfg[C_RW : C_RW + 4])
    if status == STATUS_OK and cfg[C_TRAVEL] > 0.5 and abs(rsd) >= 1.0:
        status = STATUS_TRAVEL
    out[O_STATUS] = status


@njit(cache=True)
def step_kernel_block(
    st: np.ndarray,
    cfg: np.ndarray,
    road: np.ndarray,
    noise: np.ndarray,
    j: int,
    action: float,
    out: np.ndarray,
    work: np.ndarray,
) -> None:
    """:func:`step_kernel` with the noise taken from row ``j`` of a pre-drawn block (saves a Python slice)."""
    step_kernel(st, cfg, road, noise[j], action, out, work)


@njit(cache=True, parallel=True)
def step_batch(
    st: np.ndarray,
    cfg: np.ndarray,
    roads: np.ndarray,
    road_index: np.ndarray,
    noise: np.ndarray,
    noise_j: np.ndarray,
    actions: np.ndarray,
    active: np.ndarray,
    out: np.ndarray,
    work: np.ndarray,
) -> None:
    """:func:`step_kernel` for every active car of a batch, in parallel.

    Each car draws its noise from its own pre-drawn block, exactly as the single
    env does, so that car ``i`` of a batch seeded ``s`` and a single env seeded
    ``s + i`` see the same noise.

    Args:
        st: (N, S_SIZE) car states.
        cfg: (N, C_SIZE) configurations.
        roads: (R, L) road bank; car i drives ``roads[road_index[i]]``.
        road_index: (N,) int.
        noise: (N, B, N_NOISE) blocks of standard normals, one block per car.
        noise_j: (N,) int, the next row of each car's block; advanced for every car stepped.
        actions: (N,) normalised forces.
        active: (N,) bool; a car with ``False`` is left untouched (its ``out`` row too).
        out: (N, O_SIZE) outputs.
        work: (N, WORK_SIZE) scratch.
    """
    for i in prange(st.shape[0]):
        _step_car(st, cfg, roads, road_index, noise, noise_j, actions, active, out, work, i)


@njit(cache=True)
def step_batch_serial(
    st: np.ndarray,
    cfg: np.ndarray,
    roads: np.ndarray,
    road_index: np.ndarray,
    noise: np.ndarray,
    noise_j: np.ndarray,
    actions: np.ndarray,
    active: np.ndarray,
    out: np.ndarray,
    work: np.ndarray,
) -> None:
    """:func:`step_batch` on one thread: faster for small batches, where starting threads costs more than it saves."""
    for i in range(st.shape[0]):
        _step_car(st, cfg, roads, road_index, noise, noise_j, actions, active, out, work, i)


@njit(cache=True, inline="always")
def _step_car(
    st: np.ndarray,
    cfg: np.ndarray,
    roads: np.ndarray,
    road_index: np.ndarray,
    noise: np.ndarray,
    noise_j: np.ndarray,
    actions: np.ndarray,
    active: np.ndarray,
    out: np.ndarray,
    work: np.ndarray,
    i: int,
) -> None:
    if active[i]:
        step_kernel(st[i], cfg[i], roads[road_index[i]], noise[i, noise_j[i]], actions[i], out[i], work[i])
        noise_j[i] += 1


@njit(cache=True)
def reset_batch(st: np.ndarray, index: np.ndarray, x0: np.ndarray, xhat0: np.ndarray, p0: np.ndarray) -> None:
    """:func:`reset_kernel` for the cars ``index`` of a batch (N, S_SIZE), all from the same start."""
    for i in index:
        reset_kernel(st[i], x0, xhat0, p0)


# A cached kernel here embeds the functions it calls from the physics modules;
# key every cached kernel on all their sources so that an edit anywhere recompiles.
PHYSICS_MODULES = ("susp_gym.params", "susp_gym.sensors", "susp_gym.reward", "susp_gym.plant", "susp_gym.kalman")
key_on_sources((*PHYSICS_MODULES, __name__))

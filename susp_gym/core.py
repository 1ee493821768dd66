"""One control step of the whole simulated loop, for one car or a batch.

``step_kernel`` chains the pieces in the order a real loop runs them:

1. the force ``u`` (held) and the road drive the plant over one control period
   (:func:`susp_gym.plant.integrate_period`, RK4 sub-steps);
2. the sensors read ``y = H x + v`` at the end of the period (:mod:`susp_gym.sensors`);
3. the Kalman filter predicts with ``[u, z_r]`` and updates with ``y`` (:mod:`susp_gym.kalman`);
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
from susp_gym.kalman import KF_WORK_SIZE, kf_step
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
S_SIZE = 25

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
C_SIZE = C_BOUND_VEL + 1

# Per-step outputs.
O_ACC = 0  # body acceleration z_s'', m/s^2
O_ZR = 1  # road height at the end of the step, m
O_RSD = 2
O_RTF = 3
O_Y = 4  # (2) measurement
O_REWARD = 6
O_STATUS = 7  # one of the STATUS_* codes
O_FORCE = 8  # applied force, N
O_SIZE = 9

STATUS_OK = 0
STATUS_TRAVEL = 1  # suspension travel used up: |RSD| >= 1
STATUS_DIVERGED = 2  # non-finite or out-of-bounds state or estimate
STATUS_PAST_END = 3  # the road has no samples for this step: the episode is over
STATUS_BAD_ACTION = 4  # NaN or infinite action

N_NOISE = 4  # standard normals per step: two sensor channels, two process-noise channels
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
        z: Standard-normal draws for this step (N_NOISE,).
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
    acc = integrate_period(x, u, road, i0, n_sub, cfg[C_H], cfg[C_PROC_STD] * z[2], cfg[C_PROC_STD + 1] * z[3], p_true)
    zr1 = road[i0 + 2 * n_sub]
    st[S_K] = k + 1
    out[O_ACC] = acc
    out[O_ZR] = zr1
    out[O_FORCE] = u
    bpos = cfg[C_BOUND_POS]
    bvel = cfg[C_BOUND_VEL]
    y = out[O_Y : O_Y + 2]
    measure(x, H_MATRIX, cfg[C_SENSOR_STD : C_SENSOR_STD + 2], z, y)
    status = STATUS_OK
    if _out_of_bounds(st, S_X, bpos, bvel) or not np.isfinite(acc):
        status = STATUS_DIVERGED
    else:
        kf_step(
            xhat,
            cov,
            u,
            zr0,
            y,
            cfg[C_DT],
            cfg[C_P_NOM : C_P_NOM + N_PARAMS],
            cfg[C_KF_Q : C_KF_Q + 4],
            cfg[C_KF_R : C_KF_R + 2],
            H_MATRIX,
            work,
        )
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

"""One control step of the whole simulated loop, for one car or a batch.

:func:`step_block` chains the pieces in the order a real loop runs them:

1. the commanded force ``u`` (held) goes through the actuator (ideal by default;
   optionally a first-order lag and a rate limit, resolved at every physics
   sub-step), and the actuator force and the road drive the plant over one
   control period (RK4 sub-steps: :func:`susp_gym.plant.integrate_lanes` for a
   block of cars at once, :func:`susp_gym.plant.integrate_period` for one);
2. the sensors read ``y = H x + v`` at the end of the period (:mod:`susp_gym.sensors`),
   plus the body acceleration when the accelerometer is on;
3. the Kalman filter predicts with ``[u, z_r]`` (known road, the paper's), ``u``
   alone (road-free, relative coordinates) or ``[u, z_r']`` (road preview: relative
   coordinates, the road velocity from the preview) and updates with ``y`` (:mod:`susp_gym.kalman`);
4. RSD, RTF, the reward (:mod:`susp_gym.reward`) and the end-of-episode flags.

The single env calls it for its one car (a batch of one, through
:func:`step_batch_serial`); the batched env calls the very same function for
blocks of :data:`LANES` cars, in parallel (:func:`step_batch`). Everything a car
carries between steps lives in one row of floats (layout :data:`S`) and everything
fixed for an episode in another (layout :data:`C`); its outputs in a third
(:data:`O`, read by name through :data:`STEP_RECORD`). The per-car code reads them as
scalars, because every numba array view it would create costs a reference count
(about 12 ns, measured), which once took as long as the filter.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numba import njit, prange

from susp_gym.jit_cache import key_on_sources
from susp_gym.kalman import H_RELATIVE, accelerometer_update, kf_cycle, model_known_road, model_relative
from susp_gym.models import QUARTER_CAR
from susp_gym.models.base import record_layout
from susp_gym.models.quarter_car import P, limit_values
from susp_gym.plant import FASTMATH, N_PARAMS, F, L, integrate_lanes, integrate_period, lane_fine_row, lane_rows
from susp_gym.reward import WEIGHT_ORDER, reward
from susp_gym.sensors import H_MATRIX, measure

# numba's threading layer for step_batch, unless the user chose one (NUMBA_THREADING_LAYER):
# "forksafe": TBB when the tbb package is installed (a dependency on x86-64), else on Linux
# numba's own workqueue (never GNU OpenMP, which is not fork-safe: AsyncVectorEnv forks), on
# macOS and Windows their fork-safe OpenMP or workqueue. Measured at N = 1024 on the 2-core
# machine (docs/PERFORMANCE.md): TBB's work stealing runs the batched step on both cores and
# falls back to about the one-thread speed when the other core is busy; workqueue gained
# little over one thread (its sleeping workers wake late on this virtual machine), and must
# not run parallel kernels from two Python threads at once; GNU OpenMP's statically split
# loop ran at half the one-thread speed or less with one core busy.
if numba.config.THREADING_LAYER == "default" and "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "forksafe"

# Everything a car carries between steps: true state x, estimate x_hat, covariance P
# (row-major), control steps taken, the actuator force at the end of the last
# period (N; the lag's and rate limit's memory); with the road-preview filter, the road's
# mean velocity over the coming period as the preview measures it (m/s; the env writes it).
S, S_SIZE = record_layout((("x", 4), ("xhat", 4), ("cov", 16), ("k", 1), ("force", 1), ("road_rate", 1)), "CarState")

# Everything fixed for a car's episode.
C, C_SIZE = record_layout(
    (
        ("n_sub", 1),  # physics sub-steps per control period
        ("h", 1),  # physics step, s
        ("dt", 1),  # control period, s
        ("max_force", 1),  # force at action 1, N
        ("travel", 1),  # 1.0: end the episode when |RSD| >= 1
        ("tire", 1),  # 1.0: end the episode when RTF >= 1 (the wheel unloads)
        ("sensor_std", 2),  # sensor noise standard deviations
        ("process_std", 2),  # process-noise accelerations on body and wheel, m/s^2
        ("kf_q", 4),  # filter Q diagonal
        ("kf_r", 2),  # filter R diagonal
        ("reward_weights", len(WEIGHT_ORDER)),
        ("p_true", N_PARAMS),  # the plant's parameters
        ("p_nom", N_PARAMS),  # the filter's nominal parameters
        ("bound_pos", 1),  # |z| beyond this (m) counts as divergence
        ("bound_vel", 1),  # |z'| beyond this (m/s) counts as divergence
        ("filter", 1),  # one of the FILTER_* codes
        ("act_decay", 1),  # actuator lag exp(-h / tau) per physics step; 0: no lag
        ("act_rate", 1),  # largest force change per physics step, N; 0: no rate limit
        ("acc_std", 1),  # body accelerometer noise std, m/s^2 (0 with noise off)
        ("acc_r", 1),  # the filter's accelerometer variance, (m/s^2)^2; 0: no accelerometer
    ),
    "CarConfig",
)

FILTER_KNOWN_ROAD = 0  # eq. (18): the road is a known input; x_hat = [z_s, z_s', z_u, z_u']
FILTER_ROAD_FREE = 1  # relative coordinates, no road knowledge; x_hat = [z_s - z_u, z_s', z_u - z_r, z_u']
FILTER_ROAD_PREVIEW = 2  # as FILTER_ROAD_FREE, with the previewed road velocity (S.road_rate) a known input

# What a step reports, one row of floats per car: the record every consumer reads by
# name (``out.view(STEP_RECORD)``), from the env's info to the scored Trajectory.
_STEP_FIELDS = (
    ("body_acc", 1),  # z_s'', m/s^2
    ("road", 1),  # road height at the end of the step, m
    ("rsd", 1),
    ("rtf", 1),
    ("measurement", 2),  # the sensors' readings
    ("reward", 1),
    ("status", 1),  # one of the STATUS_* codes
    ("force", 1),  # actuator force at the end of the step, N (the command when the actuator is ideal)
    ("accelerometer", 1),  # body accelerometer reading, m/s^2 (0 when off)
)
O, O_SIZE = record_layout(_STEP_FIELDS, "StepRecord")
STEP_RECORD = np.dtype([(name, np.float64) if w == 1 else (name, np.float64, (w,)) for name, w in _STEP_FIELDS])
"""The structured dtype of one step's outputs; ``out.view(STEP_RECORD)`` reads a (N, O_SIZE) row block by name."""

STATUS_OK = 0
STATUS_TRAVEL = 1  # suspension travel used up: |RSD| >= 1
STATUS_DIVERGED = 2  # non-finite or out-of-bounds state or estimate
STATUS_TIRE = 3  # the wheel unloads: RTF >= 1, where the tire model (a spring that can pull) stops holding
STATUS_PAST_END = 4  # the road has no samples for this step: the episode is over (codes from here on are errors)
STATUS_BAD_ACTION = 5  # NaN or infinite action

N_NOISE = 4  # standard normals per step: two sensor channels, two process-noise channels
N_NOISE_ACC = 5  # with the accelerometer: one more channel, last (so the first four keep their streams)
# The filters' output matrices as the row-major 8-tuples kf_cycle takes.
_H_KNOWN = tuple(float(v) for v in H_MATRIX.ravel())
_H_RELATIVE = tuple(float(v) for v in H_RELATIVE.ravel())
# The road velocity's column in the relative model (x_rel = T x + D z_r, so x_rel' gains D z_r').
_ROAD_RATE = tuple(float(v) for v in QUARTER_CAR.relative_transform()[1].ravel())

# Cars per block of step_block: the RK4 loop over a block's cars vectorises from
# about 16 (4 doubles per AVX2 register); a larger block adds little (a prototype took
# 53 ns per car-period at 16 and 32, 70 at 64, 190 at 8, 340 one car at a time).
LANES = 32


@njit(cache=True, inline="always")
def _params_row(cfg: np.ndarray, i: int, start: int) -> tuple[float, ...]:
    # Car i's packed parameters from its configuration row, as scalars (no array view).
    if N_PARAMS != 10:
        raise ValueError("_params_row reads 10 packed parameters")
    return (
        cfg[i, start], cfg[i, start + 1], cfg[i, start + 2], cfg[i, start + 3], cfg[i, start + 4],
        cfg[i, start + 5], cfg[i, start + 6], cfg[i, start + 7], cfg[i, start + 8], cfg[i, start + 9],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _out_of_bounds(x0: float, x1: float, x2: float, x3: float, bpos: float, bvel: float) -> bool:
    # Written so that NaN compares as out of bounds.
    return not (abs(x0) <= bpos and abs(x1) <= bvel and abs(x2) <= bpos and abs(x3) <= bvel)


@njit(cache=True)
def reset_kernel(st: np.ndarray, x0: np.ndarray, xhat0: np.ndarray, p0: np.ndarray) -> None:
    """Initialise a car's state vector: true state, estimate and covariance diagonal."""
    for i in range(S_SIZE):
        st[i] = 0.0
    for i in range(4):
        st[S.x + i] = x0[i]
        st[S.xhat + i] = xhat0[i]
        st[S.cov + 5 * i] = p0[i]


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
    fine: np.ndarray,
) -> tuple[float, float]:
    """One control period with the actuator resolved at every physics step.

    The actuator force ``f`` follows the command ``u`` through a first-order lag
    ``tau f' = u - f`` (``decay = exp(-h / tau)``), then a rate limit
    ``|f'| <= rate / h``. Over each physics step the plant gets the step's mean
    force (exact for the lag's exponential, and for the rate limit's ramp), so
    the impulse the body receives does not depend on the step size.

    ``fine`` gets the physics samples as from :func:`susp_gym.plant.integrate_period`,
    the body acceleration with the actuator's force at the end of each step.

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
        acc = integrate_period(x, mean, road, i0 + 2 * j, 1, h, w_s, w_u, p, fine[j:])
        f = target
        # integrate_period's acceleration uses the force held over the step; the body feels f now.
        acc += (f - mean) / p[P.m_s]
        fine[j, F.body_acc] = acc
    return acc, f


@njit(cache=True, fastmath=FASTMATH)
def _finish_step(
    st: np.ndarray,
    cfg: np.ndarray,
    roads: np.ndarray,
    noise: np.ndarray,
    i: int,
    ri: int,
    jn: int,
    a: float,
    acc: float,
    force: float,
    out: np.ndarray,
    fine: np.ndarray,
) -> None:
    # Steps 2-4 of the module docstring for car i (road row ri, noise row jn), once its plant has
    # moved over the period. Scalars and tuples rather than array views: a view costs a reference
    # count, and this runs for every car at every step.
    n_sub = int(cfg[i, C.n_sub])
    k = int(st[i, S.k])
    i0 = 2 * n_sub * k
    u = a * cfg[i, C.max_force]
    x0, x1, x2, x3 = st[i, S.x], st[i, S.x + 1], st[i, S.x + 2], st[i, S.x + 3]
    zr0 = roads[ri, i0]
    zr1 = roads[ri, i0 + 2 * n_sub]
    st[i, S.force] = force
    st[i, S.k] = k + 1
    out[i, O.body_acc] = acc
    out[i, O.road] = zr1
    out[i, O.force] = force
    bpos = cfg[i, C.bound_pos]
    bvel = cfg[i, C.bound_vel]
    y0, y1 = measure(x0, x1, x2, x3, cfg[i, C.sensor_std], cfg[i, C.sensor_std + 1], noise[i, jn, 0], noise[i, jn, 1])
    out[i, O.measurement] = y0
    out[i, O.measurement + 1] = y1
    r_acc = cfg[i, C.acc_r]
    y_acc = acc + cfg[i, C.acc_std] * noise[i, jn, 4] if r_acc > 0.0 else 0.0
    out[i, O.accelerometer] = y_acc
    status = STATUS_OK
    if _out_of_bounds(x0, x1, x2, x3, bpos, bvel) or not np.isfinite(acc):
        status = STATUS_DIVERGED
    else:
        # The filter knows the command u, not the actuator's force: a lag is unmodelled dynamics.
        p_nom = cfg[i, C.p_nom : C.p_nom + N_PARAMS]
        road_free = cfg[i, C.filter] > 0.5
        e0, e1, e2, e3 = st[i, S.xhat], st[i, S.xhat + 1], st[i, S.xhat + 2], st[i, S.xhat + 3]
        if road_free:
            am, g0, g1 = model_relative(e0, e1, e2, e3, p_nom)
            hm = _H_RELATIVE
            u1 = 0.0
            if cfg[i, C.filter] > 1.5:  # the road-preview filter: the road velocity is a known input
                g1 = _ROAD_RATE
                u1 = st[i, S.road_rate]
        else:
            am, g0, g1 = model_known_road(e0, e1, e2, e3, p_nom)
            hm = _H_KNOWN
            u1 = zr0
        pc = (
            st[i, S.cov], st[i, S.cov + 1], st[i, S.cov + 2], st[i, S.cov + 3],
            st[i, S.cov + 4], st[i, S.cov + 5], st[i, S.cov + 6], st[i, S.cov + 7],
            st[i, S.cov + 8], st[i, S.cov + 9], st[i, S.cov + 10], st[i, S.cov + 11],
            st[i, S.cov + 12], st[i, S.cov + 13], st[i, S.cov + 14], st[i, S.cov + 15],
        )  # fmt: skip
        q = (cfg[i, C.kf_q], cfg[i, C.kf_q + 1], cfg[i, C.kf_q + 2], cfg[i, C.kf_q + 3])
        xn, pn = kf_cycle(
            (e0, e1, e2, e3), pc, am, g0, g1, u, u1, y0, y1, hm, cfg[i, C.dt], q, cfg[i, C.kf_r], cfg[i, C.kf_r + 1]
        )
        if r_acc > 0.0:
            xn, pn = accelerometer_update(xn, pn, y_acc, u, r_acc, p_nom, road_free)
        for r in range(4):
            st[i, S.xhat + r] = xn[r]
        for r in range(16):
            st[i, S.cov + r] = pn[r]
        if _out_of_bounds(xn[0], xn[1], xn[2], xn[3], bpos, bvel):
            status = STATUS_DIVERGED
    rsd, rtf = limit_values((x0, x1, x2, x3), (zr1,), _params_row(cfg, i, C.p_true))
    out[i, O.rsd] = rsd
    out[i, O.rtf] = rtf
    w = (
        cfg[i, C.reward_weights],
        cfg[i, C.reward_weights + 1],
        cfg[i, C.reward_weights + 2],
        cfg[i, C.reward_weights + 3],
    )
    out[i, O.reward] = reward(acc, rsd, rtf, a, w)
    if status == STATUS_OK and cfg[i, C.travel] > 0.5:
        # The travel limit on the physics grid: the deflection may peak between control samples.
        peak = abs(rsd)
        for j in range(n_sub):
            peak = max(peak, abs(fine[i, j, F.rsd]))
        if peak >= 1.0:
            status = STATUS_TRAVEL
    if status == STATUS_OK and cfg[i, C.tire] > 0.5:
        # One-sided: RTF = +1 is the wheel unloading; RTF <= -1 (twice the static load) is still contact.
        peak = rtf
        for j in range(n_sub):
            peak = max(peak, fine[i, j, F.rtf])
        if peak >= 1.0:
            status = STATUS_TIRE
    out[i, O.status] = status


@njit(cache=True)
def step_block(
    st: np.ndarray,
    cfg: np.ndarray,
    roads: np.ndarray,
    road_index: np.ndarray,
    noise: np.ndarray,
    noise_j: np.ndarray,
    actions: np.ndarray,
    active: np.ndarray,
    out: np.ndarray,
    fine: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Advance the active cars ``start .. stop - 1`` of a batch by one control period.

    The one step kernel: the single env calls it for its one car, the batched
    env for blocks of :data:`LANES` cars. Each car goes through the steps of the
    module docstring. The plant's RK4 runs for all the block's cars at once
    (:func:`susp_gym.plant.integrate_lanes`, vectorised across cars); a car
    whose actuator has a lag or rate limit, or whose timing differs from the
    block's first car, is integrated on its own (:func:`_actuated_period`,
    :func:`susp_gym.plant.integrate_period`), with the same RK4 step.

    Args: as :func:`step_batch`, plus the block's car range ``start:stop``.
    """
    first = start
    while first < stop and not active[first]:
        first += 1
    if first == stop:
        return
    n_sub = int(cfg[first, C.n_sub])
    h = cfg[first, C.h]
    lanes = np.empty((lane_rows(n_sub), stop - start))
    lane_car = np.empty(stop - start, dtype=np.int64)
    n = 0
    for i in range(start, stop):
        if not active[i]:
            continue
        jn = noise_j[i]
        ri = road_index[i]
        action = actions[i]
        ns = int(cfg[i, C.n_sub])
        k = int(st[i, S.k])
        if not np.isfinite(action):
            out[i, O.status] = STATUS_BAD_ACTION
            continue
        if 2 * ns * (k + 1) >= roads.shape[1]:
            out[i, O.status] = STATUS_PAST_END
            continue
        noise_j[i] = jn + 1  # after the checks: a refused step takes no noise
        a = min(1.0, max(-1.0, action))
        u = a * cfg[i, C.max_force]
        w_s = cfg[i, C.process_std] * noise[i, jn, 2]
        w_u = cfg[i, C.process_std + 1] * noise[i, jn, 3]
        i0 = 2 * ns * k
        decay = cfg[i, C.act_decay]
        rate = cfg[i, C.act_rate]
        ideal = decay <= 0.0 and rate <= 0.0
        if ideal and ns == n_sub and cfg[i, C.h] == h:
            # Ideal actuator: the command acts over the whole period. Into the lane block.
            for r in range(4):
                lanes[L.x + r, n] = st[i, S.x + r]
            lanes[L.u, n] = u
            lanes[L.w, n] = w_s
            lanes[L.w + 1, n] = w_u
            for r in range(N_PARAMS):
                lanes[L.params + r, n] = cfg[i, C.p_true + r]
            for r in range(2 * n_sub + 1):
                lanes[L.road + r, n] = roads[ri, i0 + r]
            lane_car[n] = i
            n += 1
            continue
        x = st[i, S.x : S.x + 4]
        p_true = cfg[i, C.p_true : C.p_true + N_PARAMS]
        if ideal:
            acc = integrate_period(x, u, roads[ri], i0, ns, cfg[i, C.h], w_s, w_u, p_true, fine[i])
            force = u
        else:
            acc, force = _actuated_period(
                x, u, st[i, S.force], decay, rate, roads[ri], i0, ns, cfg[i, C.h], w_s, w_u, p_true, fine[i]
            )
        _finish_step(st, cfg, roads, noise, i, ri, jn, a, acc, force, out, fine)
    integrate_lanes(lanes, n, n_sub, h)
    f0 = lane_fine_row(n_sub)
    for j in range(n):
        i = lane_car[j]
        for r in range(4):
            st[i, S.x + r] = lanes[L.x + r, j]
        a = min(1.0, max(-1.0, actions[i]))
        u = a * cfg[i, C.max_force]
        for r in range(n_sub):
            for e in range(3):
                fine[i, r, e] = lanes[f0 + 3 * r + e, j]
        _finish_step(st, cfg, roads, noise, i, road_index[i], noise_j[i] - 1, a, lanes[L.acc, j], u, out, fine)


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
    fine: np.ndarray,
) -> None:
    """:func:`step_block` over every car of a batch, blocks of :data:`LANES` cars in parallel.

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
        actions: (N,) normalised forces; clipped to [-1, 1] and scaled by ``cfg[:, C.max_force]``.
        active: (N,) bool; a car with ``False`` is left untouched (its ``out`` row too).
        out: (N, O_SIZE) outputs.
        fine: (N, n_sub, 3) outputs: each car's physics samples over the period
            (``susp_gym.plant.F`` per sub-step; ``susp_gym.plant.PHYSICS_RECORD`` by name).
    """
    n = st.shape[0]
    for b in prange((n + LANES - 1) // LANES):
        step_block(
            st, cfg, roads, road_index, noise, noise_j, actions, active, out, fine, b * LANES, min(n, (b + 1) * LANES)
        )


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
    fine: np.ndarray,
) -> None:
    """:func:`step_batch` on one thread: faster for small batches, where starting threads costs more than it saves."""
    n = st.shape[0]
    for b in range((n + LANES - 1) // LANES):
        step_block(
            st, cfg, roads, road_index, noise, noise_j, actions, active, out, fine, b * LANES, min(n, (b + 1) * LANES)
        )


# The single env's car in one float array and one int array, so that its step unboxes
# three arrays instead of step_batch_serial's ten: numba unboxes every array argument
# (about 0.1 us each), most of what a one-car call costs around the kernel. Floats:
# state, configuration, outputs, action, physics samples (n_sub, 3), noise block
# (rows, channels); ints: ONE_ROAD_INDEX .. ONE_NOISE_COLS.
ONE_ST = 0
ONE_CFG = ONE_ST + S_SIZE
ONE_OUT = ONE_CFG + C_SIZE
ONE_ACTION = ONE_OUT + O_SIZE
ONE_FINE = ONE_ACTION + 1
ONE_ROAD_INDEX = 0  # the car's row of the road bank
ONE_NOISE_J = 1  # the next row of the noise block
ONE_NOISE_ROWS = 2
ONE_NOISE_COLS = 3


def one_car_arrays(n_sub: int, noise_rows: int, noise_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Zeroed ``(floats, ints)`` for :func:`step_one`; the noise block starts used up (next row = ``noise_rows``)."""
    floats = np.zeros(ONE_FINE + 3 * n_sub + noise_rows * noise_cols)
    ints = np.array([0, noise_rows, noise_rows, noise_cols], dtype=np.int64)
    return floats, ints


def one_car_views(floats: np.ndarray, ints: np.ndarray, n_sub: int) -> dict[str, np.ndarray]:
    """Views of :func:`one_car_arrays` shaped as :func:`step_batch` takes a batch of one.

    Keys ``st`` (1, S_SIZE), ``cfg`` (1, C_SIZE), ``out`` (1, O_SIZE), ``action`` (1,),
    ``fine`` (1, n_sub, 3), ``noise`` (1, rows, channels), ``road_index`` and ``noise_j`` (1,).
    """
    rows, cols = int(ints[ONE_NOISE_ROWS]), int(ints[ONE_NOISE_COLS])
    f1 = ONE_FINE + 3 * n_sub
    return {
        "st": floats[ONE_ST:ONE_CFG].reshape(1, S_SIZE),
        "cfg": floats[ONE_CFG:ONE_OUT].reshape(1, C_SIZE),
        "out": floats[ONE_OUT:ONE_ACTION].reshape(1, O_SIZE),
        "action": floats[ONE_ACTION:ONE_FINE],
        "fine": floats[ONE_FINE:f1].reshape(1, n_sub, 3),
        "noise": floats[f1 : f1 + rows * cols].reshape(1, rows, cols),
        "road_index": ints[ONE_ROAD_INDEX : ONE_ROAD_INDEX + 1],
        "noise_j": ints[ONE_NOISE_J : ONE_NOISE_J + 1],
    }


@njit(cache=True)
def step_one(floats: np.ndarray, ints: np.ndarray, roads: np.ndarray) -> None:
    """:func:`step_block` for one car held in :func:`one_car_arrays` (the single env's step)."""
    n_sub = int(floats[ONE_CFG + C.n_sub])
    rows = ints[ONE_NOISE_ROWS]
    cols = ints[ONE_NOISE_COLS]
    f1 = ONE_FINE + 3 * n_sub
    step_block(
        floats[ONE_ST:ONE_CFG].reshape(1, S_SIZE),
        floats[ONE_CFG:ONE_OUT].reshape(1, C_SIZE),
        roads,
        ints[ONE_ROAD_INDEX : ONE_ROAD_INDEX + 1],
        floats[f1 : f1 + rows * cols].reshape(1, rows, cols),
        ints[ONE_NOISE_J : ONE_NOISE_J + 1],
        floats[ONE_ACTION:ONE_FINE],
        np.ones(1, dtype=np.bool_),
        floats[ONE_OUT:ONE_ACTION].reshape(1, O_SIZE),
        floats[ONE_FINE:f1].reshape(1, n_sub, 3),
        0,
        1,
    )


@njit(cache=True)
def reset_batch(st: np.ndarray, index: np.ndarray, x0: np.ndarray, xhat0: np.ndarray, p0: np.ndarray) -> None:
    """:func:`reset_kernel` for the cars ``index`` of a batch (N, S_SIZE), all from the same start."""
    for i in index:
        reset_kernel(st[i], x0, xhat0, p0)


# A cached kernel here embeds the functions it calls from the physics modules;
# key every cached kernel on all their sources so that an edit anywhere recompiles.
PHYSICS_MODULES = (
    "susp_gym.params",
    "susp_gym.models.base",
    "susp_gym.models.quarter_car",
    "susp_gym.sensors",
    "susp_gym.reward",
    "susp_gym.plant",
    "susp_gym.kalman",
)
key_on_sources((*PHYSICS_MODULES, __name__))

"""The road-free Kalman filter in relative coordinates (DOMAIN.md section 2)."""

from __future__ import annotations

import numpy as np

from susp_gym.envs.config import DEFAULT_KF_P0, EnvConfig
from susp_gym.kalman import (
    DEFAULT_ROAD_FREE_Q_FLOOR,
    DEFAULT_ROAD_VELOCITY_STD,
    H_RELATIVE,
    KF_WORK_SIZE,
    fill_model,
    fill_model_relative,
    kf_step_road_free,
    road_free_q,
    to_relative,
)
from susp_gym.paper import TABLE2
from susp_gym.params import QuarterCarParams
from susp_gym.plant import simulate
from susp_gym.sensors import H_MATRIX


def _passive_run(params: QuarterCarParams, road_offset: float = 0.0):
    cfg = EnvConfig(params=params)
    road = cfg.sample_road(np.random.default_rng(0)) + road_offset
    n = cfg.n_steps
    x0 = np.array([road_offset, 0.0, road_offset, 0.0])  # at rest on the (shifted) road
    states, _ = simulate(params, road, np.zeros(n), cfg.n_sub, cfg.h, x0=x0)
    zr = road[:: 2 * cfg.n_sub][: n + 1]
    return cfg, states[1:], zr[1:]


def _filter(params, cfg, y, u=None):
    n = y.shape[0]
    u = np.zeros(n) if u is None else u
    q = road_free_q(params, cfg.dt, DEFAULT_ROAD_VELOCITY_STD, np.array(DEFAULT_ROAD_FREE_Q_FLOOR))
    xh = np.zeros(4)
    cov = np.diag(DEFAULT_KF_P0).astype(np.float64)
    work = np.zeros(KF_WORK_SIZE)
    est = np.empty((n, 4))
    for k in range(n):
        kf_step_road_free(xh, cov, u[k], y[k], cfg.dt, params.as_array(), q, cfg.sensor_std**2, work)
        est[k] = xh
    return est


def test_relative_model_is_the_absolute_model_in_new_coordinates(params: QuarterCarParams) -> None:
    # x_r = T x - [0, 0, z_r, 0]; with a constant road, x_r' = T x' must equal A_r x_r + B_r u.
    rng = np.random.default_rng(0)
    t = np.array([[1.0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    for damper in ("printed", "odd"):
        p = params.replace(damper=damper)
        for _ in range(5):
            x = rng.normal(scale=[0.05, 0.3, 0.01, 0.5])
            zr, u = rng.normal(scale=0.02), rng.normal(scale=1000.0)
            a, g = np.empty((4, 4)), np.empty((4, 2))
            fill_model(x, p.as_array(), a, g)
            xdot = a @ x + g @ np.array([u, zr])
            ar, br = np.empty((4, 4)), np.empty((4, 1))
            xr = to_relative(x, zr)
            fill_model_relative(xr, p.as_array(), ar, br)
            np.testing.assert_allclose(ar @ xr + br[:, 0] * u, t @ xdot, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(H_RELATIVE @ xr, H_MATRIX @ x, atol=1e-15)


def test_road_free_error_on_paper_road_is_of_the_order_of_table2(params: QuarterCarParams) -> None:
    cfg, x, zr = _passive_run(params)
    rng = np.random.default_rng(7)
    y = x @ H_MATRIX.T + cfg.sensor_std * rng.standard_normal((x.shape[0], 2))
    est = _filter(params, cfg, y)
    truth = to_relative(x, zr)
    err = truth - est
    rms = np.sqrt(np.mean(err**2, axis=0))
    peak = np.max(np.abs(err), axis=0)
    # Table 2 is for absolute z_s, z_u; the relative channels are compared with them as orders of magnitude.
    for i, name in enumerate(("z_s", "z_s_dot", "z_u", "z_u_dot")):
        assert rms[i] < 4 * TABLE2["rms"][name], (name, rms[i])
        assert peak[i] < 4 * TABLE2["peak"][name], (name, peak[i])
    # A real estimate: the velocity errors are well below the velocities themselves.
    state_rms = np.sqrt(np.mean(truth**2, axis=0))
    assert rms[1] < 0.5 * state_rms[1] and rms[3] < 0.5 * state_rms[3]


def test_road_free_estimate_does_not_depend_on_the_road_level(params: QuarterCarParams) -> None:
    # Lifting the whole road by 5 cm lifts body and wheel alike; the sensors and the road-free
    # estimate do not change, and the tire-deflection estimate still tracks z_u - z_r.
    cfg, x0, zr0 = _passive_run(params)
    cfg, x1, zr1 = _passive_run(params, road_offset=0.05)
    noise = cfg.sensor_std * np.random.default_rng(3).standard_normal((x0.shape[0], 2))
    est0 = _filter(params, cfg, x0 @ H_MATRIX.T + noise)
    est1 = _filter(params, cfg, x1 @ H_MATRIX.T + noise)
    np.testing.assert_allclose(est1, est0, atol=1e-9)
    np.testing.assert_allclose(to_relative(x1, zr1), to_relative(x0, zr0), atol=1e-9)

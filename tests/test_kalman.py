"""The Kalman filter: discretisation, tracking, noise rejection, stability."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import expm

from susp_gym.kalman import discretize, fill_model, fill_model_relative, zoh_discretize
from susp_gym.params import QuarterCarParams
from susp_gym.plant import state_matrix


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.01, 0.05])
def test_zoh_matches_block_matrix_exponential(params, dt):
    x = np.array([0.03, -0.4, 0.005, 0.8])
    a = state_matrix(x, params)
    g = np.array([[0, 0], [1 / params.m_s, 0], [0, 0], [-1 / params.m_u, params.k_t / params.m_u]])
    block = np.zeros((6, 6))
    block[:4, :4] = a
    block[:4, 4:] = g
    ref = expm(block * dt)
    phi, gam = discretize(params, x, dt)
    np.testing.assert_allclose(phi, ref[:4, :4], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(gam, ref[:4, 4:], rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("relative", [False, True])
@pytest.mark.parametrize("damper", ["printed", "odd"])
def test_balanced_zoh_matches_expm_over_the_state_range(relative, damper):
    # The filters' ZOH balances A (powers of two), scales to ||A h|| <= 0.5 and squares: check it
    # over states from rest to the travel limit and beyond, for both filters' models.
    p = QuarterCarParams(damper=damper).as_array()
    rng = np.random.default_rng(3)
    states = rng.normal(0, 1, (40, 4)) * np.array([0.08, 1.5, 0.02, 3.0])
    m = 1 if relative else 2
    for x in states:
        a, g = np.empty((4, 4)), np.empty((4, m))
        (fill_model_relative if relative else fill_model)(x, p, a, g)
        block = np.zeros((4 + m, 4 + m))
        block[:4, :4], block[:4, 4:] = a, g
        for dt in (0.002, 0.01, 0.1):
            ref = expm(block * dt)
            phi, gam = np.empty((4, 4)), np.empty((4, m))
            zoh_discretize(a, g, dt, phi, gam)
            # Normwise: entries of Phi range over six orders of magnitude.
            assert np.max(np.abs(phi - ref[:4, :4])) <= 1e-12 * np.max(np.abs(ref[:4, :4]))
            assert np.all(np.max(np.abs(gam - ref[:4, 4:]), axis=0) <= 1e-12 * np.max(np.abs(ref[:4, 4:]), axis=0))


def test_zoh_of_a_diverged_model_is_not_finite_and_returns():
    a = np.full((4, 4), np.inf)
    phi, gam = np.empty((4, 4)), np.empty((4, 2))
    zoh_discretize(a, np.ones((4, 2)), 0.01, phi, gam)
    assert not np.all(np.isfinite(phi))


def run(noise: bool, seed: int = 0, **kwargs):
    env = gym.make("QuarterCarActive-v0", noise=noise, **kwargs)
    env.reset(seed=seed)
    xs, xh = [], []
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
        xs.append(info["state"])
        xh.append(obs)
        done = term or trunc
    return np.array(xs), np.array(xh, dtype=np.float64)


def test_noise_free_estimate_tracks_the_true_state():
    x, xh = run(noise=False)
    err = np.max(np.abs(x - xh), axis=0)
    peak = np.max(np.abs(x), axis=0)
    # Without noise the filter's only error is its model: mostly the road held
    # constant over each 10 ms period (eq. 18's ZOH input), plus the secant
    # linearisation. Measured: 0.8 % (z_s), 3 % (z_s'), 0.7 % (z_u), 3.9 % (z_u')
    # of each signal's peak.
    assert np.all(err / peak < np.array([0.02, 0.05, 0.02, 0.06])), err / peak
    assert np.all(np.sqrt(np.mean((x - xh) ** 2, axis=0)) < np.array([1e-3, 5e-3, 1e-3, 5e-3]))


def test_filter_rejects_sensor_noise():
    # The estimated deflection is closer to the truth than the raw measurement.
    env = gym.make("QuarterCarActive-v0")
    env.reset(seed=3)
    meas_err, est_err = [], []
    for _ in range(1500):
        obs, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
        true_d = info["state"][0] - info["state"][2]
        meas_err.append(info["measurement"][0] - true_d)
        est_err.append(float(obs[0] - obs[2]) - true_d)
    assert np.std(est_err) < 0.7 * np.std(meas_err)


@pytest.mark.parametrize("noise", [True, False])
def test_filter_does_not_diverge_on_paper_road(noise):
    x, xh = run(noise=noise, seed=11)
    assert len(x) == 1500
    rms_err = np.sqrt(np.mean((x - xh) ** 2, axis=0))
    # Table 2 order of magnitude (paper: 1.7e-3, 1.1e-2, 2.1e-4, 1.6e-2).
    assert np.all(rms_err < np.array([5e-3, 5e-2, 1e-3, 5e-2]))


def test_large_sensor_noise_still_stable():
    x, xh = run(noise=True, seed=5, sensor_std=(0.02, 0.2))
    assert np.all(np.isfinite(xh)) and len(x) == 1500
    assert np.max(np.abs(xh[:, 0] - x[:, 0])) < 0.05

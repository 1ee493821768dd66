"""dlqr's body-height design (known-road filter): the augmented model, its gain, the law, bad weights."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

import susp_gym  # noqa: F401  (registers the env)
from baselines import DLQR
from baselines.dlqr import (
    BODY,
    BODY_VELOCITY_RELATIVE,
    DEFAULT_WEIGHTS,
    TIRE_DEFLECTION,
    TO_RELATIVE,
    SampledRideWeights,
    body_height_model,
    design_body_height_dlqr,
    design_dlqr,
    sampled_ride_model,
)
from susp_gym.params import PAPER_PARAMS

P = PAPER_PARAMS
DT = 0.01
MAX_FORCE = 3000.0
BODY_WEIGHTS = SampledRideWeights(acc=300.0, body=1e4, body_cutoff=0.2)


def test_body_height_model_extends_the_four_state_model_without_changing_it():
    four = sampled_ride_model(P, DT, BODY_WEIGHTS)
    five = body_height_model(P, DT, BODY_WEIGHTS)
    np.testing.assert_allclose(five.ad[:BODY, :BODY], four.ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(five.bd[:BODY], four.bd, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(five.ed[:BODY], four.ed, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(five.ad[:BODY, BODY])) < 1e-12  # h does not act on the car
    # h' = z_s' - 2 pi f h; the road velocity does not enter h.
    assert five.a[BODY, BODY_VELOCITY_RELATIVE] == 1.0
    assert five.a[BODY, BODY] == pytest.approx(-2 * math.pi * 0.2)
    assert five.e[BODY, 0] == 0.0
    assert five.ad[BODY, BODY] == pytest.approx(math.exp(-2 * math.pi * 0.2 * DT))
    assert five.limits.shape == (2, BODY + 1) and np.all(five.limits[:, BODY] == 0)


def test_body_gain_tends_to_the_four_state_gain_as_the_body_weight_goes_to_zero():
    k4 = design_dlqr(P, DT, SampledRideWeights(acc=300.0))[0].reshape(4)
    errors, body_gains = [], []
    for qb in (1e4, 1e2, 1e0, 1e-2):
        k5 = design_body_height_dlqr(P, DT, SampledRideWeights(acc=300.0, body=qb))[0].reshape(BODY + 1)
        errors.append(np.linalg.norm(k5[:BODY] - k4) / np.linalg.norm(k4))
        body_gains.append(k5[BODY])
    assert errors[-1] < 1e-7 and abs(body_gains[-1]) < 1e-2
    assert all(a > b for a, b in itertools.pairwise(errors))
    assert all(a > b > 0 for a, b in itertools.pairwise(body_gains))
    k0 = design_body_height_dlqr(P, DT, SampledRideWeights(acc=300.0, body=0.0))[0].reshape(BODY + 1)
    np.testing.assert_allclose(k0[:BODY], k4, rtol=1e-8)
    assert abs(k0[BODY]) < 1e-6


@pytest.mark.parametrize("qb", [1e3, 1e4, 1e5])
def test_the_body_gain_is_a_spring_to_the_ground(qb):
    # u = -K_h h: the body above its washed-out height gets a force pulling it down (u pushes the body up).
    c = DLQR(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0, body=qb))
    assert c.body_model.b[BODY_VELOCITY_RELATIVE, 0] > 0  # a positive force accelerates the body upwards
    assert c.gain_body[BODY] > 0
    gains = [DLQR(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0, body=q)).gain_body[BODY] for q in (qb, 10 * qb)]
    assert gains[1] > gains[0]  # a stiffer spring for a larger weight


@pytest.mark.parametrize("acc", DLQR.front_values)
@pytest.mark.parametrize("qb", [1e3, 1e4, 1e5])
def test_body_height_closed_loop_is_stable_with_and_without_the_tire_feedback(acc, qb):
    c = DLQR(P, DT, MAX_FORCE, SampledRideWeights(acc=acc, body=qb, body_cutoff=0.2))
    m = c.body_model
    assert np.max(np.abs(np.linalg.eigvals(m.ad - m.bd @ c.gain_body[None, :]))) < 1.0
    k = c.gain_body.copy()
    k[TIRE_DEFLECTION] = 0.0  # the known-road law
    assert np.max(np.abs(np.linalg.eigvals(m.ad - m.bd @ k[None, :]))) < 1.0


def test_known_road_law_feeds_back_the_washed_out_body_height():
    c = DLQR.from_env(gym.make("QuarterCarActive-v0"), weights=BODY_WEIGHTS)
    assert c.uses_body_height and c.state_size == 1
    k = c.gain_body
    decay = 1 - math.exp(-2 * math.pi * 0.2 * DT)

    def expected(x_abs, h):
        x_rel = TO_RELATIVE @ x_abs
        x_rel[TIRE_DEFLECTION] = 0.0
        return -(x_rel @ k[:BODY] + h * k[BODY]) / MAX_FORCE

    x1 = np.array([0.05, 0.2, 0.04, -0.3])
    a1, s1 = c.predict(x1, episode_start=np.array([True]))
    assert a1[0] == pytest.approx(expected(x1, 0.0), rel=1e-6)  # the first z_s is the reference: h = 0
    assert s1[0, 0] == pytest.approx(0.05)
    x2 = np.array([0.07, 0.1, 0.05, 0.2])
    a2, s2 = c.predict(x2, state=s1, episode_start=np.array([False]))
    assert a2[0] == pytest.approx(expected(x2, 0.02), rel=1e-6)
    assert s2[0, 0] == pytest.approx(0.05 + decay * 0.02)
    a3, _ = c.predict(x2, state=s2, episode_start=np.array([True]))  # a new episode: h = 0 again
    assert a3[0] == pytest.approx(expected(x2, 0.0), rel=1e-6)


def test_batched_memory_is_per_env():
    c = DLQR.from_env(gym.make("QuarterCarActive-v0"), weights=BODY_WEIGHTS)
    x = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, 0.0, 0.01, 0.0]])
    _, s = c.predict(x, episode_start=np.array([True, True]))
    np.testing.assert_allclose(s[:, 0], [0.0, 0.01])
    y = x + np.array([[0.01, 0, 0.01, 0], [0, 0, 0, 0]])
    a, _ = c.predict(y, state=s, episode_start=np.array([False, False]))
    assert a[0, 0] == pytest.approx(-(0.01 * c.gain_body[BODY]) / MAX_FORCE, rel=1e-6)  # only h moved
    assert a[1, 0] == pytest.approx(0.0, abs=1e-9)


def test_road_free_filter_keeps_the_four_state_law():
    c = DLQR.from_env(gym.make("QuarterCarActive-v0", filter="road_free"), weights=BODY_WEIGHTS)
    assert not c.uses_body_height and c.state_size == 0
    x_rel = np.array([0.01, 0.2, 0.002, -0.3], dtype=np.float32)
    action, state = c.predict(x_rel)
    assert state is None
    assert action[0] == pytest.approx(-(x_rel @ c.gain_relative) / MAX_FORCE, rel=1e-5)


def test_zero_body_weight_is_the_four_state_law():
    c = DLQR.from_env(gym.make("QuarterCarActive-v0"), weights=SampledRideWeights(acc=300.0, body=0.0))
    assert c.gain_body is None and not c.uses_body_height and c.state_size == 0


def test_default_weights_use_the_body_height_term():
    assert DEFAULT_WEIGHTS.body > 0
    assert DLQR(P, DT, MAX_FORCE).uses_body_height


def test_mpc_keeps_its_four_state_prediction():
    pytest.importorskip("osqp")
    from baselines.mpc import MPC

    c = MPC.from_env(gym.make("QuarterCarActive-v0"), weights=BODY_WEIGHTS)
    assert c.gain_body is None and not c.uses_body_height
    assert c.state_size == 1 + c.n_var + c.n_con + 1  # flag, primal, dual, the force applied last


@pytest.mark.parametrize("value", [-1.0, np.nan, np.inf, "1e4", True])
def test_bad_body_weight_is_refused(value):
    with pytest.raises(ValueError, match="body weight must be"):
        SampledRideWeights(body=value)


@pytest.mark.parametrize("value", [0.0, -0.1, np.nan, np.inf])
def test_bad_body_cutoff_is_refused(value):
    with pytest.raises(ValueError, match="body_cutoff must be finite and > 0"):
        SampledRideWeights(body_cutoff=value)

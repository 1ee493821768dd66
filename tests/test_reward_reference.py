"""``reward_reference="passive"``: the comfort term in units of the passive car's RMS on the episode's road and car."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import susp_gym  # noqa: F401  (registers the envs)
from baselines import Passive
from susp_gym.envs.config import EnvConfig
from susp_gym.evaluation import run_episodes
from susp_gym.metrics import episode_metrics
from susp_gym.plant import PASSIVE_RMS_FLOOR, passive_rms_acc
from susp_gym.reward import A_REF

ZERO = np.zeros(1, dtype=np.float32)
# Only the comfort term, so that the cost of a step is w_acc (z_s'' / unit)^2 exactly.
ACC_ONLY = {"acc": 0.25, "rtf": 0.0, "force": 0.0, "limit": 0.0}
MIX = {"classes": ["A", "C"], "speed": [10, 25], "events": [0, 2]}


def passive_episode(env, seed):
    """Costs and body accelerations of a passive episode, without the step that ended it early (if one did)."""
    env.reset(seed=seed)
    costs, accs = [], []
    while True:
        _, r, term, trunc, info = env.step(ZERO)
        if term:
            break
        costs.append(1.0 - r)
        accs.append(info["body_acc"])
        if trunc:
            break
    return np.array(costs), np.array(accs)


def test_the_reference_is_the_passive_episode_rms_acc():
    # The env's own passive episode, scored by the metrics, against the reference's simulation.
    kwargs = {"noise": False, "road": "iso8608-C", "speed": 20.0, "randomize": True}
    env = gym.make("QuarterCarActive-v0", **kwargs)
    traj = list(run_episodes(Passive.from_env, [3], kwargs))
    env.reset(seed=3)
    base = env.unwrapped
    cfg = base.config
    a_p = passive_rms_acc(base._true_params, base._road, cfg.n_steps, cfg.n_sub, cfg.h)
    assert a_p == pytest.approx(episode_metrics(traj[0])["rms_acc"], rel=1e-12)
    assert base._true_params != cfg.params  # a randomised car: the reference is that car's


def test_the_comfort_cost_is_in_units_of_the_passive_rms():
    kwargs = {"noise": False, "road": "mix", "road_options": MIX, "reward_weights": ACC_ONLY}
    plain = gym.make("QuarterCarActive-v0", **kwargs)
    scaled = gym.make("QuarterCarActive-v0", reward_reference="passive", **kwargs)
    units = []
    for seed in range(6):
        cost, acc = passive_episode(scaled, seed)
        base = scaled.unwrapped
        a_p = passive_rms_acc(base._true_params, base._road, base.config.n_steps, base.config.n_sub, base.config.h)
        units.append(a_p)
        unit = A_REF if a_p is None else a_p  # a road the passive car does not complete keeps A_REF
        np.testing.assert_allclose(cost, np.minimum(0.25 * (acc / unit) ** 2, 2.0), rtol=1e-12, atol=1e-15)
        plain_cost, plain_acc = passive_episode(plain, seed)
        np.testing.assert_array_equal(plain_acc, acc)  # the option changes the reward only
        np.testing.assert_allclose(plain_cost, np.minimum(0.25 * (acc / A_REF) ** 2, 2.0), rtol=1e-12, atol=1e-15)
    assert sum(u is None for u in units) >= 1 and sum(u is not None for u in units) >= 3  # both kinds of road


def test_the_passive_car_costs_w_acc_on_every_iso_road():
    # Without events the cap (2, at 2.8 times the unit) takes only rare peaks: the passive car's
    # mean comfort cost is then w_acc on classes A and C at 10-25 m/s alike, a little less: for a
    # Gaussian acceleration E[min(z^2, 8)] = 0.99, and the reward samples once per period where the
    # reference takes every physics step (0.98 +- 3 % holds both). In units of A_REF it follows each
    # road's roughness.
    kwargs = {"noise": False, "road": "mix", "road_options": {**MIX, "events": [0, 0]}, "reward_weights": ACC_ONLY}
    scaled = gym.make("QuarterCarActive-v0", reward_reference="passive", **kwargs)
    plain = gym.make("QuarterCarActive-v0", **kwargs)
    means = [passive_episode(scaled, seed)[0].mean() for seed in range(6)]
    plain_means = [passive_episode(plain, seed)[0].mean() for seed in range(6)]
    np.testing.assert_allclose(means, 0.25 * 0.98, rtol=0.03)
    assert max(plain_means) > 5 * min(plain_means)


def test_a_road_the_passive_car_does_not_complete_keeps_the_a_ref_unit():
    # Heights to 12 cm over 1-100 m: on reset seed 9 the passive car uses up its travel, its acceleration
    # growing by orders of magnitude before it does (the printed damper): no unit of comfort there.
    options = {"classes": ["A", "B", "C"], "speed": [10, 25], "height": [0.02, 0.12], "length": [1.0, 100.0],
               "length_scale": "log"}  # fmt: skip
    kwargs = {"noise": False, "road": "mix", "road_options": options, "reward_weights": ACC_ONLY}
    scaled = gym.make("QuarterCarActive-v0", reward_reference="passive", **kwargs)
    cost, acc = passive_episode(scaled, 9)
    base = scaled.unwrapped
    assert cost.size < base.config.n_steps - 1  # the episode ended early
    assert passive_rms_acc(base._true_params, base._road, base.config.n_steps, base.config.n_sub, base.config.h) is None
    np.testing.assert_allclose(cost, np.minimum(0.25 * (acc / A_REF) ** 2, 2.0), rtol=1e-12, atol=1e-15)
    # A road it completes (seed 0) gets its own unit, not A_REF.
    cost, acc = passive_episode(scaled, 0)
    a_p = passive_rms_acc(base._true_params, base._road, base.config.n_steps, base.config.n_sub, base.config.h)
    assert a_p is not None and abs(a_p - A_REF) > 0.1
    np.testing.assert_allclose(cost, np.minimum(0.25 * (acc / a_p) ** 2, 2.0), rtol=1e-12, atol=1e-15)


def test_a_car_of_the_batch_has_the_single_env_reward():
    kwargs = {"road": "mix", "road_options": MIX, "reward_reference": "passive", "randomize": True}
    n = 3
    vec = gym.make_vec("QuarterCarActive-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    vec.reset(seed=10)
    singles = [gym.make("QuarterCarActive-v0", **kwargs) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=10 + i)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-0.2, 0.2, size=(n, 1)).astype(np.float32)
        _, r, _, _, _ = vec.step(a)
        expect = [env.step(a[i])[1] for i, env in enumerate(singles)]
        np.testing.assert_allclose(r, expect, rtol=1e-9)


def test_a_flat_road_keeps_a_finite_unit():
    cfg = EnvConfig(road=np.array([[0.0, 0.0], [20.0, 0.0]]), episode_seconds=2.0, noise=False)
    road = cfg.fixed_road()
    assert passive_rms_acc(cfg.params, road, cfg.n_steps, cfg.n_sub, cfg.h) == PASSIVE_RMS_FLOOR


def test_a_bad_reference_is_refused():
    with pytest.raises(ValueError, match=r"reward_reference must be None .* or one of \['passive'\], got 'suite'"):
        EnvConfig(reward_reference="suite")
    with pytest.raises(ValueError, match=r"unknown keyword argument\(s\) \['reward_reference'\]"):
        gym.make("HalfCarActive-v0", reward_reference="passive")

"""Model mismatch (randomised plant parameters), actuator realism and the robustness suite."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from susp_gym.params import QuarterCarParams
from susp_gym.plant import simulate
from susp_gym.randomization import DEFAULT_RANGES, parse_ranges, sample_params


def _short_env(**kwargs):
    return gym.make("QuarterCarActive-v0", episode_seconds=0.5, **kwargs)


# --------------------------------------------------------------------------- #
# Randomisation
# --------------------------------------------------------------------------- #
def test_default_ranges_bounds(params: QuarterCarParams, rng: np.random.Generator) -> None:
    ranges = parse_ranges(True, params)
    assert set(ranges) == set(DEFAULT_RANGES)
    draws = [sample_params(params, ranges, rng) for _ in range(400)]
    for name, f in DEFAULT_RANGES.items():
        vals = np.array([getattr(d, name) for d in draws]) / getattr(params, name)
        assert vals.min() >= 1 - f and vals.max() <= 1 + f
        # Uniform over the full interval: both ends are reached within a few percent.
        assert vals.min() < 1 - 0.9 * f and vals.max() > 1 + 0.9 * f
    # Parameters without a range are the centre's exactly.
    assert all(d.m_u == params.m_u and d.k_t == params.k_t and d.damper == params.damper for d in draws)


def test_absolute_interval_and_errors(params: QuarterCarParams, rng: np.random.Generator) -> None:
    ranges = parse_ranges({"m_s": (300.0, 310.0), "k_t": 0.0}, params)
    d = sample_params(params, ranges, rng)
    assert 300.0 <= d.m_s <= 310.0 and d.k_t == params.k_t
    assert parse_ranges(False, params) is None
    assert sample_params(params, None, rng) is params
    with pytest.raises(ValueError, match="unknown parameter"):
        parse_ranges({"mass": 0.1}, params)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        parse_ranges({"m_s": 1.5}, params)
    with pytest.raises(ValueError, match="low <= high"):
        parse_ranges({"m_s": (310.0, 300.0)}, params)
    with pytest.raises(ValueError, match="m_s must be > 0"):
        parse_ranges({"m_s": (-1.0, 300.0)}, params)
    with pytest.raises(ValueError, match="randomize must be"):
        gym.make("QuarterCarActive-v0", randomize="yes")


def test_randomize_seeded_and_reproducible() -> None:
    env = _short_env(randomize=True)
    _, a = env.reset(seed=3)
    _, b = env.reset(seed=4)
    _, c = env.reset(seed=3)
    assert a["params"] == c["params"]
    assert a["params"] != b["params"]
    assert a["params"].m_s != QuarterCarParams().m_s


def test_randomize_off_is_exactly_nominal() -> None:
    env = _short_env()
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info["params"] == QuarterCarParams()
    # Off by default is bit-identical to an explicit False.
    e1, e2 = _short_env(), _short_env(randomize=False)
    o1, _ = e1.reset(seed=5)
    o2, _ = e2.reset(seed=5)
    for _ in range(20):
        o1, *_ = e1.step(np.array([0.3], dtype=np.float32))
        o2, *_ = e2.step(np.array([0.3], dtype=np.float32))
    np.testing.assert_array_equal(o1, o2)


def test_nominal_stays_nominal_and_truth_is_integrated() -> None:
    env = _short_env(randomize={"m_s": 0.2}, noise=False)
    base = env.unwrapped
    cfg = base.config
    road = cfg.sample_road(np.random.default_rng(0))  # the paper road is deterministic
    nominal = base.nominal_params
    heavy_seen = light_seen = False
    for seed in range(6):
        _, info = env.reset(seed=seed)
        assert base.nominal_params == nominal == QuarterCarParams()
        *_, step_info = env.step(np.array([1.0], dtype=np.float32))
        drawn = info["params"]
        _, acc_truth = simulate(drawn, road, np.array([base.max_force]), cfg.n_sub, cfg.h)
        _, acc_nominal = simulate(nominal, road, np.array([base.max_force]), cfg.n_sub, cfg.h)
        # The plant integrates the drawn truth, not the nominal car.
        assert step_info["body_acc"] == pytest.approx(acc_truth[0], rel=1e-12)
        assert abs(step_info["body_acc"] - acc_nominal[0]) > 1e-3 * abs(acc_nominal[0])
        heavy_seen |= drawn.m_s > nominal.m_s
        light_seen |= drawn.m_s < nominal.m_s
    assert heavy_seen and light_seen


def test_exact_params_reach_the_plant_not_the_filter() -> None:
    truth = QuarterCarParams().replace(m_s=400.0)
    env = _short_env(params=truth, nominal_params=QuarterCarParams(), noise=False)
    _, info = env.reset(seed=0)
    assert info["params"] == truth
    assert env.unwrapped.nominal_params == QuarterCarParams()

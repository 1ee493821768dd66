"""The road-preview filter: the road-free filter told the road velocity the preview measures (docs/CONTROL.md)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg

from susp_gym import core
from susp_gym.envs.config import EnvConfig
from susp_gym.kalman import (
    DEFAULT_ROAD_FREE_Q_FLOOR,
    DEFAULT_ROAD_VELOCITY_STD,
    H_RELATIVE,
    PREVIEW_RATE_FLOOR,
    fill_model_relative,
    preview_rate_weights,
    road_free_q,
)
from susp_gym.models import QUARTER_CAR

PREVIEW = {"filter": "road_preview", "preview_seconds": 0.5}


def test_the_rate_weights_fit_a_quadratic_exactly_and_average_the_noise() -> None:
    dt = 0.01
    c, std = preview_rate_weights(50, dt, 0.002)
    assert c.size == 10  # 0.1 s of the preview
    tau = dt * np.arange(1, c.size + 1)
    for a, b in [(0.3, 0.0), (-0.1, 4.0)]:
        # p(tau) = a tau + b tau^2: the mean velocity over the next period is (a dt + b dt^2) / dt.
        assert c @ (a * tau + b * tau**2) == pytest.approx(a + b * dt, rel=1e-12)
    assert std == pytest.approx(0.002 * np.linalg.norm(c), rel=1e-12)
    assert std < 0.2 * 0.002 / dt  # under a fifth of the noise of the first sample alone, p_1 / dt
    exact, zero = preview_rate_weights(50, dt, 0.0)
    np.testing.assert_array_equal(exact, [1.0 / dt])  # p_1 / dt: the mean velocity itself
    assert zero == 0.0
    assert preview_rate_weights(3, dt, 0.002)[0].size == 3  # a short preview: what there is
    with pytest.raises(ValueError, match="needs preview_steps >= 1"):
        preview_rate_weights(0, dt, 0.002)


def test_the_option_needs_a_preview_and_derives_its_road_velocity_std() -> None:
    with pytest.raises(ValueError, match=r"filter='road_preview' .* give preview_seconds > 0"):
        gym.make("QuarterCarActive-v0", filter="road_preview")
    cfg = EnvConfig(**PREVIEW)
    noise = preview_rate_weights(cfg.preview_steps, cfg.dt, cfg.preview_std)[1]
    assert cfg.road_velocity_std == pytest.approx(math.hypot(noise, PREVIEW_RATE_FLOOR))
    # Its Q is the road-free filter's design with that std: the road velocity's error, not the velocity itself.
    floor = np.array(DEFAULT_ROAD_FREE_Q_FLOOR)
    np.testing.assert_allclose(cfg.kf_q, road_free_q(cfg.nominal_params, cfg.dt, cfg.road_velocity_std, floor))
    assert np.all(cfg.kf_q < EnvConfig(filter="road_free").kf_q)
    assert EnvConfig(**PREVIEW, noise=False).road_velocity_std == pytest.approx(PREVIEW_RATE_FLOOR)
    assert EnvConfig(**PREVIEW, road_velocity_std=0.2).road_velocity_std == 0.2  # the user's value stands
    assert EnvConfig(filter="road_free").road_velocity_std == DEFAULT_ROAD_VELOCITY_STD
    env = gym.make("QuarterCarActive-v0", **PREVIEW).unwrapped
    assert (env.filter, env.filter_mode) == ("road_preview", "road_free")  # relative coordinates, as road_free's
    with pytest.raises(ValueError, match="no road preview for 'road_preview'"):
        gym.make("HalfCarActive-v0", filter="road_preview")


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = scipy.linalg.expm(big * dt)
    return e[:n, :n], e[:n, n:]


@pytest.mark.parametrize("dt", [0.01, 0.02])
def test_the_env_filter_is_a_kalman_filter_with_the_previewed_road_velocity_as_input(dt: float) -> None:
    # An independent filter (scipy's expm, dense matrices) fed the env's measurements, forces and previews.
    env = gym.make("QuarterCarActive-v0", road="iso8608-C", speed=20.0, episode_seconds=4.0, dt=dt, **PREVIEW)
    base = env.unwrapped
    cfg = base.config
    _, info = env.reset(seed=3)
    x = base._st[core.S.xhat : core.S.xhat + 4].copy()
    p = base._st[core.S.cov : core.S.cov + 16].reshape(4, 4).copy()
    c, _ = preview_rate_weights(cfg.preview_steps, cfg.dt, cfg.preview_noise_std)
    road_column = QUARTER_CAR.relative_transform()[1]
    h, q, r = np.asarray(H_RELATIVE), np.diag(cfg.kf_q), np.diag(cfg.kf_r)
    preview = info["preview"]
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(150):
        action = rng.uniform(-0.3, 0.3, 1).astype(np.float32)
        _, _, term, trunc, info = env.step(action)
        a = np.empty((4, 4))
        g = np.empty((4, 1))
        fill_model_relative(x, cfg.nominal_params.as_array(), a, g)
        phi, gam = _zoh(a, np.hstack([g, road_column]), cfg.dt)
        w = c @ preview[: c.size]  # the road velocity over the period, from the preview at its start
        xp = phi @ x + gam @ np.array([float(action[0]) * cfg.max_force, w])
        pp = phi @ p @ phi.T + q
        k = pp @ h.T @ np.linalg.inv(h @ pp @ h.T + r)
        x = xp + k @ (info["measurement"] - h @ xp)
        ikh = np.eye(4) - k @ h
        p = ikh @ pp @ ikh.T + k @ r @ k.T
        worst = max(worst, np.max(np.abs(base._st[core.S.xhat : core.S.xhat + 4] - x) / (np.abs(x) + 1e-6)))
        preview = info["preview"]
        assert not (term or trunc)
    assert worst < 1e-7


def test_an_exact_preview_and_exact_sensors_give_the_relative_state(benchmark_script) -> None:
    # Noise off: the preview is exact and so is its road velocity; the road-free filter must guess it.
    errors = benchmark_script("filter_errors").estimation_errors
    told = errors(0, {**PREVIEW, "noise": False})
    guessed = errors(0, {"filter": "road_free", "preview_seconds": 0.5, "noise": False})
    assert np.all(told[1:] < 0.1 * guessed[1:]), (told, guessed)  # velocities and the tire deflection
    assert told[2] < 2e-5  # m of tire deflection


def test_on_training_roads_the_road_preview_estimate_is_better_than_the_road_free_one(benchmark_script) -> None:
    script = benchmark_script("filter_errors")
    free = {**script.TRAINING_MIX, "filter": "road_free", "preview_seconds": 0.5}
    told = {**script.TRAINING_MIX, **PREVIEW}
    ratios = [script.estimation_errors(s, told) / script.estimation_errors(s, free) for s in range(1000, 1004)]
    mean = np.mean(ratios, axis=0)
    assert np.all(mean < 0.95), mean
    assert mean.mean() < 0.9, mean


def test_filter_errors_script_prints_each_filter_and_refuses_bad_input(benchmark_script, capsys, monkeypatch) -> None:
    script = benchmark_script("filter_errors")
    argv = ["filter_errors.py", "--road", "iso8608-C", "--episodes", "1", "--road-velocity-std", "0.2"]
    monkeypatch.setattr("sys.argv", [*argv, "--env-kwargs", '{"episode_seconds": 0.5}'])
    script.main()
    out = capsys.readouterr().out.splitlines()
    rows = {line.split("  ")[0].strip(): line.split() for line in out[2:]}
    assert set(rows) == {"road_free", "road_preview (default)", "road_preview 0.2"}
    assert rows["road_free"][-5:] == ["1.000"] * 5  # the reference's ratios to itself
    for bad, match in [(["--episodes", "0"], "--episodes must be >= 1"), (["--env-kwargs", "[1]"], "JSON object")]:
        monkeypatch.setattr("sys.argv", ["filter_errors.py", *bad])
        with pytest.raises(SystemExit):
            script.main()
        assert match in capsys.readouterr().err

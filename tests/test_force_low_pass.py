"""baselines.ForceLowPass: a first-order low-pass between any policy and the actuator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.agent import Agent
from agents.features import MemorySpec
from baselines import CONTROLLERS, ForceLowPass
from baselines.base import low_pass_gain
from baselines.dlqr import SampledRideWeights
from susp_gym.evaluation import evaluate


class _Sequence:
    """A stateless policy that returns the next row of ``values`` (n, 1) at every call."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = values
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        out = self.values[self.k]
        self.k += 1
        n = 1 if np.ndim(observation) == 1 else len(observation)
        return np.full((n, 1), out, dtype=np.float32), state


def test_gain_is_the_exact_discretisation_of_the_first_order_lag() -> None:
    # A step passes as 1 - exp(-t / tau) at the samples, tau = 1 / (2 pi f).
    f, dt = 15.0, 0.01
    g = low_pass_gain(f, dt)
    steps = np.arange(1, 30)
    response = 1.0 - (1.0 - g) ** steps
    np.testing.assert_allclose(response, 1.0 - np.exp(-steps * dt * 2 * math.pi * f), rtol=1e-12)
    with pytest.raises(ValueError, match="cutoff must be a number > 0"):
        low_pass_gain(0.0, dt)
    with pytest.raises(ValueError, match="cutoff must be a number > 0"):
        low_pass_gain(True, dt)
    with pytest.raises(ValueError, match="dt must be a number > 0"):
        low_pass_gain(5.0, -0.01)
    with pytest.raises(ValueError, match="dt must be a number > 0"):
        low_pass_gain(5.0, True)


def test_sinusoid_at_the_cutoff_is_attenuated_to_the_filters_own_gain() -> None:
    # The steady-state gain of a_k = a_{k-1} + g (u_k - a_{k-1}) at frequency w is |g / (1 - (1 - g) e^{-jw dt})|;
    # at a cut-off well below the sampling rate it is close to the continuous 1 / sqrt(2).
    f, dt = 2.0, 0.001
    lp = ForceLowPass(_Sequence(0.5 * np.sin(2 * math.pi * f * dt * np.arange(20000))), f, dt)
    obs = np.zeros(4, dtype=np.float32)
    state, out = None, []
    for _ in range(20000):
        a, state = lp.predict(obs, state)
        out.append(float(a[0]))
    tail = np.array(out[10000:])
    g = low_pass_gain(f, dt)
    exact = abs(g / (1 - (1 - g) * np.exp(-1j * 2 * math.pi * f * dt)))
    assert np.max(np.abs(tail)) / 0.5 == pytest.approx(exact, rel=2e-3)
    assert exact == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_it_is_the_agents_action_filter() -> None:
    # The same raw actions, some beyond [-1, 1], through the agent's action_filter_hz and through ForceLowPass
    # give the same actions; both clip before they filter.
    rng = np.random.default_rng(3)
    raw = rng.uniform(-2.5, 2.5, size=60)
    spec = MemorySpec(action_filter_hz=15.0, dt=0.01)
    agent = Agent(_Sequence(raw), memory=spec)
    lp = ForceLowPass(_Sequence(raw), 15.0, 0.01)
    obs = np.zeros((2, 4), dtype=np.float32)
    s_agent = s_lp = None
    g = low_pass_gain(15.0, 0.01)
    for k in range(60):
        start = np.array([k == 0, k in (0, 30)])  # car 1 starts a new episode at step 30, car 0 does not
        a1, s_agent = agent.predict(obs, state=s_agent, episode_start=start)
        a2, s_lp = lp.predict(obs, state=s_lp, episode_start=start)
        np.testing.assert_allclose(a2, a1, atol=1e-6)
        assert np.all(np.abs(a2) <= 1.0)
        if k == 30:
            # The restarted car's filter begins from zero force; the other's goes on from where it was.
            assert a2[1, 0] == pytest.approx(g * np.clip(raw[30], -1, 1), abs=1e-6)
            assert abs(a2[0, 0] - a2[1, 0]) > 1e-3


def test_episode_start_resets_only_its_own_rows() -> None:
    lp = ForceLowPass(_Sequence(np.ones(3)), 5.0, 0.01)
    obs = np.zeros((2, 4), dtype=np.float32)
    a0, s = lp.predict(obs)
    a1, s = lp.predict(obs, s, episode_start=np.array([True, False]))
    g = low_pass_gain(5.0, 0.01)
    np.testing.assert_allclose(a0[:, 0], [g, g], rtol=1e-6)
    np.testing.assert_allclose(a1[:, 0], [g, g + g * (1 - g)], rtol=1e-6)


def test_low_pass_preview_law_has_a_smoother_force_and_keeps_the_ride() -> None:
    # On the paper road with the env's sensor and scanner noise, the filter removes the chatter the noise puts
    # into the force (lower force rate) and the law still rides far below passive.
    pytest.importorskip("osqp")
    w = SampledRideWeights(acc=30.0, tire=1e6)
    kw = {"filter": "road_preview", "preview_seconds": 0.5}

    def law(env):
        return CONTROLLERS["mpc-preview"].from_env(env, weights=w)

    raw = evaluate("raw", law, kw, episodes=2)
    smooth = evaluate("lp", lambda env: ForceLowPass(law(env), 15.0, env.unwrapped.dt), kw, episodes=2)
    passive = evaluate("passive", CONTROLLERS["passive"].from_env, kw, episodes=2)
    assert smooth.summary["rms_force_rate"] < 0.8 * raw.summary["rms_force_rate"]
    assert smooth.summary["rms_acc"] < 0.6 * passive.summary["rms_acc"]
    assert smooth.summary["peak_acc"] < raw.summary["peak_acc"]


def test_control_fronts_scores_a_law_through_the_low_pass(benchmark_script, capsys) -> None:
    # --force-cutoff wraps each member: the printed force rate falls, and the header says the law was filtered.
    pytest.importorskip("osqp")
    fronts = benchmark_script("control_fronts")
    argv = ["--family", "mpc-preview", "--values", "30", "--weights", '{"tire": 1e6}', "--episodes", "1"]
    argv += ["--env-kwargs", '{"filter": "road_preview", "preview_seconds": 0.5, "episode_seconds": 6.0}']
    fronts.main(argv)
    raw = capsys.readouterr().out.strip().splitlines()
    fronts.main([*argv, "--force-cutoff", "15"])
    smooth = capsys.readouterr().out.strip().splitlines()
    assert "force low-pass 15 Hz" in smooth[0] and "low-pass" not in raw[0]
    assert raw[1].split()[-1] == "rate"  # the last column is the force rate
    rate_raw, rate_smooth = float(raw[-1].split()[-1]), float(smooth[-1].split()[-1])
    assert rate_smooth < 0.8 * rate_raw
    # --rate-weight puts the penalty in the MPC's cost instead: the force rate falls too.
    fronts.main([*argv, "--rate-weight", "1e-7"])
    moved = capsys.readouterr().out.strip().splitlines()
    assert "rate weight 1e-07" in moved[0] and float(moved[-1].split()[-1]) < 0.8 * rate_raw
    with pytest.raises(SystemExit):
        fronts.main(["--family", "dlqr", "--rate-weight", "1e-7"])
    assert "--rate-weight is an option of the MPC families (mpc, mpc-preview, mpc-preview-smooth), not dlqr's" in (
        capsys.readouterr().err
    )


def test_control_fronts_robustness_runs_the_member_in_the_suite(benchmark_script, capsys) -> None:
    # dlqr's member at its default weight is the default dlqr: its suite row must equal the dlqr row.
    fronts = benchmark_script("control_fronts")
    fronts.main(["--family", "dlqr", "--values", "50", "--episodes", "1", "--robustness", "2"])
    out = capsys.readouterr().out
    assert "robustness: 2 episodes" in out
    rows = [line.split() for line in out.splitlines() if line.startswith(("dlqr ", "dlqr  "))]
    default = next(r for r in rows if r[0] == "dlqr" and not r[1].replace(".", "").isdigit())
    member = next(r for r in rows if r[:2] == ["dlqr", "50"] and "±" in r[2])
    assert member[2:] == default[1:]


def test_mpc_preview_smooth_is_the_tire_aware_preview_law_through_the_low_pass() -> None:
    """The named law's actions are ForceLowPass(mpc-preview at q1 30, q3 1e6) on every step, reset per episode."""
    import gymnasium as gym

    from baselines import MPCPreviewSmooth
    from baselines.mpc import SMOOTH_CUTOFF_HZ, SMOOTH_WEIGHTS

    env = gym.make("QuarterCarActive-v0", filter="road_preview", preview_seconds=0.5, episode_seconds=1.0)
    smooth = MPCPreviewSmooth.from_env(env)
    assert smooth.weights == SampledRideWeights(acc=30.0, tire=1e6) == SMOOTH_WEIGHTS
    wrapped = ForceLowPass(CONTROLLERS["mpc-preview"].from_env(env, weights=SMOOTH_WEIGHTS), SMOOTH_CUTOFF_HZ, 0.01)
    obs, _ = env.reset(seed=3)
    s_state = w_state = None
    applied = []
    for k in range(100):
        start = np.array([k == 0])
        a, s_state = smooth.predict(obs[None], s_state, start)
        b, w_state = wrapped.predict(obs[None], w_state, start)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
        applied.append(float(b[0, 0]))
        obs, *_ = env.step(a[0])
    assert np.ptp(applied) > 0.01  # the law did act: the comparison can fail
    # A new episode starts from zero force: the first action is g times the law's.
    obs, _ = env.reset(seed=4)
    first, _ = smooth.predict(obs[None], s_state, np.array([True]))
    law, _ = CONTROLLERS["mpc-preview"].from_env(env, weights=SMOOTH_WEIGHTS).predict(obs[None])
    np.testing.assert_allclose(first, low_pass_gain(15.0, 0.01) * law, rtol=1e-5)
    member = MPCPreviewSmooth.front_member(100.0)(env)
    assert member.weights.acc == 100.0 and member.weights.tire == 1e6 and member.cutoff_hz == 15.0
    with pytest.raises(ValueError, match="cutoff must be a number > 0"):
        MPCPreviewSmooth.from_env(env, cutoff_hz=0.0)
    free = gym.make("QuarterCarActive-v0", filter="road_free", preview_seconds=0.5)
    with pytest.raises(ValueError, match="observes the 'road_preview' filter's estimate; the env's filter is"):
        MPCPreviewSmooth.from_env(free)


@pytest.mark.parametrize("rate_weight", [0.0, 1e-7])
def test_mpc_preview_smooth_keeps_the_mpcs_warm_start_and_each_cars_filter_in_a_batch(rate_weight: float) -> None:
    """With OSQP solving every step, the sliced state must carry the MPC's warm start (and, with move
    suppression, its last force); per-car episode starts."""
    import gymnasium as gym

    from baselines import MPCPreviewSmooth
    from baselines.mpc import SMOOTH_WEIGHTS

    env = gym.make("QuarterCarActive-v0", filter="road_preview", preview_seconds=0.5, episode_seconds=1.0)
    kw = {"unconstrained_first": False, "rate_weight": rate_weight}
    smooth = MPCPreviewSmooth.from_env(env, **kw)
    inner = CONTROLLERS["mpc-preview"].from_env(env, weights=SMOOTH_WEIGHTS, **kw)
    wrapped = ForceLowPass(inner, 15.0, 0.01)
    obs = []
    for seed in (5, 6):
        o, _ = env.reset(seed=seed)
        obs.append(o)
    batch = np.array(obs)
    s_state = w_state = None
    for k in range(60):
        start = np.array([k == 0, k in (0, 30)])  # car 1 starts a new episode at step 30
        a, s_state = smooth.predict(batch, s_state, start)
        b, w_state = wrapped.predict(batch, w_state, start)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
        batch = batch + 0.001 * np.sin(k + np.arange(batch.shape[1]))  # observations that move
    assert smooth.qp_solves > 0  # OSQP ran, warm-started from the state


def test_evaluate_gives_mpc_preview_smooth_its_filter_and_refuses_another() -> None:
    from susp_gym.cli import evaluate as cli

    assert cli.observation_options("mpc-preview-smooth", {}) == {"preview_seconds": 0.5, "filter": "road_preview"}
    assert cli.observation_options("mpc-preview-smooth", {"filter": "road_preview", "preview_seconds": 0.3}) == {}
    assert cli.observation_options("mpc-preview", {}) == {"preview_seconds": 0.5}  # no filter of its own
    with pytest.raises(ValueError, match="give filter 'road_preview' in --env-kwargs \\(got 'road_free'\\)"):
        cli.observation_options("mpc-preview-smooth", {"filter": "road_free"})

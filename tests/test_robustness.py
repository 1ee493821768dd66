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


# --------------------------------------------------------------------------- #
# Robustness suite
# --------------------------------------------------------------------------- #
class _Gain:
    """A minimal SB3-style policy: action = clip(gain . obs + bias)."""

    def __init__(self, gain, bias: float = 0.0) -> None:
        self.gain = np.asarray(gain, dtype=np.float64)
        self.bias = bias

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        a = np.clip(obs @ self.gain + self.bias, -1, 1).astype(np.float32)
        return a[..., None], state


def _suite_policies():
    return {
        "passive": lambda env: _Gain(np.zeros(4)),
        "passive_twin": lambda env: _Gain(np.zeros(4)),
        "skyhook_like": lambda env: _Gain([0.0, -1.0, 0.0, 0.0]),  # -3 kN s/m on z_s' at 3 kN
        "always_up": lambda env: _Gain(np.zeros(4), bias=1.0),  # 3 kN uses up the 0.15 m travel
    }


def test_cvar_is_the_mean_of_the_worst_tail() -> None:
    from susp_gym.robustness import cvar

    assert cvar(np.arange(1.0, 101.0), 0.05) == pytest.approx(98.0)  # mean of 96..100
    assert cvar(np.array([3.0, 1.0, 2.0]), 0.05) == 3.0  # at least one value
    assert np.isnan(cvar(np.array([])))


def test_small_suite_writes_complete_output(tmp_path) -> None:
    import json

    from susp_gym.robustness import DEFAULT_ROADS, SUITE_METRICS, RobustnessResult, format_table, run_suite, write

    kwargs = {"episode_seconds": 2.0}
    res = run_suite(_suite_policies(), episodes=4, seed=11, roads=("paper",), env_kwargs=kwargs)
    json_path, png = write(res, tmp_path)
    data = json.loads(json_path.read_text())
    assert set(data) == {"config", "summary", "by_road", "episodes"}
    assert list(data["by_road"]) == ["paper"] and data["by_road"]["paper"] == data["summary"]
    assert set(data["config"]["policy_seconds"]) == set(_suite_policies())
    assert data["config"]["episodes"] == 4 and len(data["episodes"]) == 4
    assert [ep["seed"] for ep in data["episodes"]] == [11, 12, 13, 14]
    assert set(data["summary"]) == set(_suite_policies())
    for name, row in data["summary"].items():
        assert set(row) == {"failure_rate", "failures", "completed", "relative", "absolute", "sensitivity"}
        assert set(row["relative"]) == set(SUITE_METRICS)
        for m in SUITE_METRICS:
            assert set(row["relative"][m]) == {"mean", "std", "cvar", "median"}, name
    # Pairing: a second passive car on the same draw, road and noise is exactly passive.
    for m in SUITE_METRICS:
        twin = data["summary"]["passive_twin"]["relative"][m]
        assert twin["mean"] == 1.0 and twin["std"] == 0.0 and twin["cvar"] == 1.0
    # Body-velocity feedback lowers the body acceleration on every draw.
    assert data["summary"]["skyhook_like"]["relative"]["rms_acc"]["cvar"] < 1.0
    assert data["summary"]["skyhook_like"]["failure_rate"] == 0.0
    sens = data["summary"]["skyhook_like"]["sensitivity"]["rms_acc"]
    assert set(sens) == set(DEFAULT_RANGES) and all(-1.0 <= c <= 1.0 for c in sens.values())
    # A policy that fails every episode: failure rate 1, no ratios (null in JSON, not NaN).
    up = data["summary"]["always_up"]
    assert up["failure_rate"] == 1.0 and up["completed"] == 0
    assert up["relative"]["rms_acc"]["mean"] is None
    # The draws differ between episodes and lie in the default ranges.
    devs = [ep["params"]["m_s"] for ep in data["episodes"]]
    assert len(set(devs)) == 4 and all(abs(d) <= 0.2 for d in devs)
    assert png.stat().st_size > 10_000
    table = format_table(res)
    assert "skyhook_like" in table and "CVaR5%" in table
    assert format_table(RobustnessResult.from_json(data)) == table  # the JSON holds the whole table
    # Seeded: the same call gives the same numbers.
    again = run_suite(_suite_policies(), episodes=4, seed=11, roads=("paper",), env_kwargs=kwargs)
    assert again.to_json()["episodes"] == data["episodes"]
    assert DEFAULT_ROADS[0] == "paper"


def test_suite_rejects_bad_input() -> None:
    from susp_gym.robustness import run_suite

    with pytest.raises(ValueError, match="must include 'passive'"):
        run_suite({"x": lambda env: _Gain(np.zeros(4))}, episodes=1)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        run_suite(_suite_policies(), episodes=0)
    with pytest.raises(ValueError, match="must not set 'road'"):
        run_suite(_suite_policies(), episodes=1, env_kwargs={"road": "paper"})


def test_batched_suite_equals_single_env_suite() -> None:
    from susp_gym.robustness import run_suite

    kwargs = {"episode_seconds": 1.0}
    pols = _suite_policies()
    single = run_suite(pols, episodes=5, seed=2, roads=("paper", "sine"), env_kwargs=kwargs, batch_size=None)
    batched = run_suite(pols, episodes=5, seed=2, roads=("paper", "sine"), env_kwargs=kwargs, batch_size=2)
    assert single.config["batched"] is False and batched.config["batched"] is True
    assert [ep["road"] for ep in batched.episodes] == ["paper", "sine", "paper", "sine", "paper"]
    assert batched.to_json()["episodes"] == single.to_json()["episodes"]


def test_a_policy_given_its_own_env_options_drives_the_same_draws_roads_and_noise() -> None:
    from baselines import CONTROLLERS
    from susp_gym.robustness import run_suite

    kwargs = {"episode_seconds": 1.0}
    seer = {"preview_seconds": 0.5, "filter": "road_free"}
    pols = {"passive": CONTROLLERS["passive"].from_env, "dlqr": CONTROLLERS["dlqr"].from_env}
    own = run_suite(pols, episodes=3, seed=5, roads=("paper", "iso8608-C"), env_kwargs=kwargs,
                    policy_env_kwargs={"dlqr": seer})  # fmt: skip
    whole = run_suite(pols, episodes=3, seed=5, roads=("paper", "iso8608-C"), env_kwargs={**kwargs, **seer})
    plain = run_suite(pols, episodes=3, seed=5, roads=("paper", "iso8608-C"), env_kwargs=kwargs)
    assert own.config["policy_env_kwargs"] == {"dlqr": seer}
    for ep_own, ep_whole, ep_plain in zip(own.episodes, whole.episodes, plain.episodes, strict=True):
        assert ep_own["dlqr"] == ep_whole["dlqr"]  # the options reach that policy's env
        assert ep_own["passive"] == ep_plain["passive"] == ep_whole["passive"]  # passive ignores the observation
        assert ep_own["params"] == ep_plain["params"]
        assert ep_own["dlqr"] != ep_plain["dlqr"]  # and they change what dlqr does
    with pytest.raises(ValueError, match="filter must be one of"):
        run_suite(pols, episodes=1, env_kwargs=kwargs, policy_env_kwargs={"dlqr": {"filter": "none"}})


def test_suite_episodes_run_to_the_end_of_a_road_longer_than_the_time_limit() -> None:
    # 16 s at 100 Hz is 1600 steps, past the registered TimeLimit of 1500: the suite must run the
    # whole road, as evaluate() does (it once stopped every episode at 1500 steps).
    from susp_gym.evaluation import evaluate
    from susp_gym.robustness import run_suite

    kwargs = {"episode_seconds": 16.0}
    res = run_suite({"passive": lambda env: _Gain(np.zeros(4))}, episodes=1, seed=3, roads=("sine",), env_kwargs=kwargs)
    ref = evaluate(
        "passive", lambda env: _Gain(np.zeros(4)), {"road": "sine", "randomize": True, **kwargs}, episodes=1, seed=3
    )
    assert ref.trajectory.body_acc.size == 1600
    assert res.episodes[0]["passive"]["rms_acc"] == pytest.approx(ref.episodes[0]["rms_acc"], rel=1e-12)


# --------------------------------------------------------------------------- #
# Actuator realism
# --------------------------------------------------------------------------- #
def _forces(actions, **kwargs):
    env = gym.make("QuarterCarActive-v0", noise=False, episode_seconds=1.0, **kwargs)
    env.reset(seed=0)
    out = []
    for a in actions:
        *_, info = env.step(np.array([a], dtype=np.float32))
        out.append((info["force"], info["state"]))
    return np.array([f for f, _ in out]), np.array([s for _, s in out])


def test_actuator_ideal_by_default_and_force_limit_on() -> None:
    forces, _ = _forces([0.5, -2.0, 1.0])
    np.testing.assert_array_equal(forces, [1500.0, -3000.0, 3000.0])


@pytest.mark.parametrize("bandwidth", [2.0, 10.0])
def test_actuator_lag_step_response_matches_its_bandwidth(bandwidth: float) -> None:
    forces, _ = _forces(np.full(40, 0.3), actuator_bandwidth=bandwidth)  # a 900 N step
    t = 0.01 * np.arange(1, 41)
    tau = 1.0 / (2.0 * np.pi * bandwidth)  # first-order lag, -3 dB at the bandwidth
    step = 3000.0 * float(np.float32(0.3))  # the action is float32
    np.testing.assert_allclose(forces, step * (1.0 - np.exp(-t / tau)), rtol=1e-10, atol=1e-9)


def test_actuator_rate_limit_holds() -> None:
    rate = 1.0e5  # N/s: 1 kN per 10 ms step
    actions = np.r_[np.ones(6), -np.ones(8), np.full(4, 0.5)]
    forces, _ = _forces(actions, actuator_rate_limit=rate)
    steps = np.diff(np.r_[0.0, forces])
    assert np.all(np.abs(steps) <= rate * 0.01 * (1 + 1e-12))
    np.testing.assert_allclose(forces[:6], [1000, 2000, 3000, 3000, 3000, 3000])
    np.testing.assert_allclose(forces[6:14], [2000, 1000, 0, -1000, -2000, -3000, -3000, -3000])
    np.testing.assert_allclose(forces[14:], [-2000, -1000, 0, 1000])


def test_actuator_lag_does_not_depend_on_the_physics_step() -> None:
    # The plant gets each physics step's mean actuator force, so halving the step changes little.
    actions = np.sin(0.3 * np.arange(60))
    _, coarse = _forces(actions, actuator_bandwidth=8.0, actuator_rate_limit=2e5)
    _, fine = _forces(actions, actuator_bandwidth=8.0, actuator_rate_limit=2e5, physics_dt=0.00025)
    _, ideal = _forces(actions)
    scale = np.abs(ideal).max(axis=0)
    assert np.all(np.abs(coarse - fine).max(axis=0) < 2e-3 * scale)
    # ... while the lag itself matters: it is a real change of the loop.
    assert np.all(np.abs(coarse - ideal).max(axis=0) > 0.05 * scale)


def test_actuator_options_are_validated() -> None:
    with pytest.raises(ValueError, match="actuator_bandwidth must be a finite number > 0 Hz"):
        gym.make("QuarterCarActive-v0", actuator_bandwidth=-1.0)
    with pytest.raises(ValueError, match="half the physics rate"):
        gym.make("QuarterCarActive-v0", actuator_bandwidth=2000.0)
    with pytest.raises(ValueError, match="actuator_rate_limit must be a finite number > 0 N/s"):
        gym.make("QuarterCarActive-v0", actuator_rate_limit=0.0)


def test_realism_options_batched_equal_single() -> None:
    from susp_gym.evaluation import rollout, rollout_batch
    from susp_gym.metrics import episode_metrics

    kwargs = {
        "episode_seconds": 1.0,
        "randomize": True,
        "filter": "road_free",
        "accelerometer_std": 0.1,
        "actuator_bandwidth": 8.0,
        "actuator_rate_limit": 2e5,
    }
    policy = _Gain([0.0, -1.0, 0.0, 0.0])  # one term: no summation-order rounding between batch and single
    envs = gym.make_vec("QuarterCarActive-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    env = gym.make("QuarterCarActive-v0", **kwargs)
    batched = rollout_batch(envs, policy, seed=4)
    for i, traj in enumerate(batched):
        single = rollout(env, policy, seed=4 + i)
        np.testing.assert_array_equal(traj.state, single.state)
        np.testing.assert_array_equal(traj.estimate, single.estimate)
        assert episode_metrics(traj)["rms_acc"] == episode_metrics(single)["rms_acc"]

"""QuarterCarActive-v0: API conformance, seeding, noise, episode end, bad input."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import susp_gym
from susp_gym.params import QuarterCarParams

ZERO = np.zeros(1, dtype=np.float32)


def rollout(env, actions=None, seed=0, n=None):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    infos = []
    rewards = []
    i = 0
    while True:
        a = ZERO if actions is None else actions[i]
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        infos.append(info)
        rewards.append(r)
        i += 1
        if term or trunc or (n is not None and i >= n):
            break
    return np.array(out), np.array(rewards), infos


class TestApi:
    def test_gymnasium_check_env_without_warnings(self):
        from gymnasium.utils.env_checker import check_env

        env = gym.make("QuarterCarActive-v0")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped, skip_render_check=True)

    def test_sb3_check_env_without_warnings(self):
        from stable_baselines3.common.env_checker import check_env

        env = gym.make("QuarterCarActive-v0")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, warn=True)

    def test_make_with_module_prefix(self):
        env = gym.make("susp_gym:QuarterCarActive-v0")
        assert env.spec.max_episode_steps == susp_gym.EPISODE_STEPS == 1500

    def test_spaces(self):
        env = gym.make("QuarterCarActive-v0")
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        assert env.observation_space.shape == (4,) and env.observation_space.dtype == np.float32
        assert np.all(np.isfinite(env.observation_space.high))

    def test_info_keys_and_units(self):
        env = gym.make("QuarterCarActive-v0", noise=False)
        _, info0 = env.reset(seed=0)
        assert {"state", "road", "params"} <= set(info0)
        _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
        keys = {"state", "road", "body_acc", "force", "rsd", "rtf", "measurement", "diverged", "travel_exceeded"}
        keys |= {"tire_lifted"}
        assert keys <= set(info)
        p = env.unwrapped.config.params
        x = info["state"]
        assert info["force"] == pytest.approx(0.5 * env.unwrapped.max_force)
        assert info["rsd"] == pytest.approx((x[0] - x[2]) / p.x_r)
        assert info["rtf"] == pytest.approx(p.k_t * (x[2] - info["road"]) / p.static_tire_load)
        np.testing.assert_allclose(info["measurement"], [x[0] - x[2], x[1] - x[3]])  # noise off

    def test_full_episode_truncates_at_end_of_road(self):
        env = gym.make("QuarterCarActive-v0")
        obs, rewards, _infos = rollout(env)
        assert len(rewards) == 1500
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
        assert np.all(np.abs(rewards) <= 1.0)

    def test_episode_follows_episode_seconds_and_dt(self):
        env = gym.make("QuarterCarActive-v0", episode_seconds=2.0, dt=0.005, max_episode_steps=10_000)
        _, rewards, _ = rollout(env)
        assert len(rewards) == 400

    def test_step_after_end_raises(self):
        env = gym.make("QuarterCarActive-v0", episode_seconds=0.05)
        rollout(env)
        with pytest.raises(RuntimeError, match="reset"):
            env.unwrapped.step(ZERO)


class TestSeeding:
    def test_same_seed_same_numbers(self):
        a, ra, _ = rollout(gym.make("QuarterCarActive-v0"), seed=42, n=300)
        b, rb, _ = rollout(gym.make("QuarterCarActive-v0"), seed=42, n=300)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ra, rb)

    def test_different_seeds_different_noise(self):
        a, _, ia = rollout(gym.make("QuarterCarActive-v0"), seed=1, n=100)
        b, _, ib = rollout(gym.make("QuarterCarActive-v0"), seed=2, n=100)
        assert not np.allclose(a, b)
        assert not np.allclose([i["measurement"] for i in ia], [i["measurement"] for i in ib])

    def test_noise_reaches_the_observation(self):
        noisy, _, infos = rollout(gym.make("QuarterCarActive-v0"), seed=0, n=200)
        clean, _, _ = rollout(gym.make("QuarterCarActive-v0", noise=False), seed=0, n=200)
        diff = noisy - clean
        assert np.std(diff[:, 0] - diff[:, 2]) > 1e-4  # the estimated deflection moves with the noise
        meas = np.array([i["measurement"] for i in infos])
        true = np.array([[i["state"][0] - i["state"][2], i["state"][1] - i["state"][3]] for i in infos])
        np.testing.assert_allclose(np.std(meas - true, axis=0), [2e-3, 2e-2], rtol=0.2)

    def test_noise_off_is_deterministic_whatever_the_seed(self):
        a, ra, _ = rollout(gym.make("QuarterCarActive-v0", noise=False), seed=1)
        b, rb, _ = rollout(gym.make("QuarterCarActive-v0", noise=False), seed=999)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ra, rb)

    def test_pickle_round_trip_continues_identically(self):
        env = gym.make("QuarterCarActive-v0")
        env.reset(seed=5)
        for _ in range(300):  # past a noise block boundary
            env.step(ZERO)
        clone = pickle.loads(pickle.dumps(env))
        for _ in range(300):
            a = env.step(np.array([0.3], dtype=np.float32))
            b = clone.step(np.array([0.3], dtype=np.float32))
            np.testing.assert_array_equal(a[0], b[0])
            assert a[1] == b[1]


class TestEpisodeEnd:
    def test_travel_limit_terminates(self):
        env = gym.make("QuarterCarActive-v0", max_force=20000.0)
        _, _, infos = rollout(env, actions=[np.ones(1, dtype=np.float32)] * 1500)
        assert infos[-1]["travel_exceeded"] and not infos[-1]["diverged"]
        assert abs(infos[-1]["rsd"]) >= 1.0 and len(infos) < 1500

    def test_tire_lift_terminates_only_when_asked(self):
        # The passive car on ISO 8608 D at 20 m/s, road seed 0: the tire is first overloaded
        # (RTF <= -1, twice the static load, still in contact), then the wheel unloads (RTF >= 1).
        # With the option the episode ends at the first period whose physics samples reach
        # RTF = +1, and every step before is the run without the option's, to the bit.
        from susp_gym.plant import F

        def run(**extra):
            env = gym.make("QuarterCarActive-v0", road="iso8608-D", speed=20.0, **extra)
            env.reset(seed=0)
            steps = []
            while True:
                _, r, term, trunc, info = env.step(ZERO)
                rtf = info["physics"][:, F.rtf]
                steps.append((r, rtf.max(), rtf.min(), info["tire_lifted"], term))
                if term or trunc:
                    return steps

        free, ended = run(), run(terminate_on_tire_lift=True)
        first = next(k for k, s in enumerate(free) if s[1] >= 1.0)
        assert min(s[2] for s in free[:first]) <= -1.0  # an overload came first and did not end it
        assert len(ended) == first + 1 < len(free)
        assert ended[:-1] == free[:first] and not any(s[3] for s in free)
        assert ended[-1][3] and ended[-1][4] and ended[-1][1] >= 1.0
        with pytest.raises(ValueError, match="terminate_on_tire_lift must be True or False"):
            gym.make("QuarterCarActive-v0", terminate_on_tire_lift="yes")

    def test_diverging_controller_ends_cleanly(self):
        # A destabilising feedback (positive feedback on the body velocity) with
        # the travel limit off: the state grows until the env calls it diverged.
        env = gym.make("QuarterCarActive-v0", max_force=1e6, terminate_on_travel=False)
        obs, _ = env.reset(seed=0)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for _ in range(1500):
                a = np.array([np.clip(obs[1] * 100.0 + 0.01, -1, 1)], dtype=np.float32)
                obs, r, term, trunc, info = env.step(a)
                assert np.all(np.isfinite(obs)) and np.isfinite(r)
                assert env.observation_space.contains(obs)
                if term or trunc:
                    break
        assert term and info["diverged"]
        assert np.all(np.isfinite(info["state"]))


class TestBadInput:
    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_action_raises(self, bad):
        env = gym.make("QuarterCarActive-v0")
        env.reset(seed=0)
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([bad], dtype=np.float32))

    def test_action_outside_box_is_clipped(self):
        env = gym.make("QuarterCarActive-v0", noise=False)
        env.reset(seed=0)
        _, _, _, _, info = env.unwrapped.step(np.array([5.0]))
        assert info["force"] == pytest.approx(env.unwrapped.max_force)
        _, _, _, _, info = env.unwrapped.step(-7.0)
        assert info["force"] == pytest.approx(-env.unwrapped.max_force)

    def test_wrong_action_size_raises(self):
        env = gym.make("QuarterCarActive-v0")
        env.reset(seed=0)
        with pytest.raises(ValueError, match="exactly one value"):
            env.unwrapped.step(np.zeros(3))

    def test_step_before_reset_raises(self):
        env = gym.make("QuarterCarActive-v0").unwrapped
        with pytest.raises(RuntimeError, match="reset"):
            env.step(ZERO)

    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"max_forse": 10.0}, "unknown keyword argument.*max_forse"),
            ({"max_force": -1.0}, "max_force must be"),
            ({"max_force": float("nan")}, "max_force must be"),
            ({"dt": 0.0}, "dt must be"),
            ({"dt": 1.0}, "dt must be <= 0.1"),
            ({"physics_dt": 0.01}, "physics_dt must be <= 0.001"),
            ({"episode_seconds": -2}, "episode_seconds must be"),
            ({"damper": "linear"}, "damper must be one of"),
            ({"params": {"m_s": 300}}, "params must be a susp_gym.QuarterCarParams"),
            ({"noise": "yes"}, "noise must be True or False"),
            ({"road": "cobblestones"}, "road must be"),
            ({"sensor_std": (1e-3,) * 3}, "sensor_std must be"),
            ({"sensor_std": (0.0, 1e-2)}, "sensor_std must be finite and > 0"),
            ({"process_std": -1.0}, "process_std must be"),
            ({"reward_weights": {"comfort": 1.0}}, "unknown reward weight"),
        ],
    )
    def test_invalid_keyword_raises_value_error(self, kwargs, message):
        with pytest.raises(ValueError, match=message):
            gym.make("QuarterCarActive-v0", **kwargs)

    def test_render_mode_is_refused(self):
        from susp_gym.envs.quarter_car import QuarterCarActiveEnv

        with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
            QuarterCarActiveEnv(render_mode="human")


class TestRender:
    def test_frames_show_the_car_moving(self):
        env = gym.make("QuarterCarActive-v0", render_mode="rgb_array", noise=False)
        env.reset(seed=0)
        first = env.render()
        assert first.shape == (240, 320, 3) and first.dtype == np.uint8
        for _ in range(500):  # onto the bump
            env.step(ZERO)
        on_bump = env.render()
        body = np.array([52, 101, 164], dtype=np.uint8)
        rows_first = np.where(np.all(first == body, axis=-1).any(axis=1))[0]
        rows_bump = np.where(np.all(on_bump == body, axis=-1).any(axis=1))[0]
        # The body rides about 0.1 m (40 px) higher on top of the bump.
        assert rows_first.mean() - rows_bump.mean() == pytest.approx(400 * 0.1, abs=8)

    def test_gymnasium_render_check_and_sb3_make_vec_env(self):
        from gymnasium.utils.env_checker import check_env
        from stable_baselines3.common.env_util import make_vec_env

        check_env(gym.make("QuarterCarActive-v0", render_mode="rgb_array").unwrapped)
        venv = make_vec_env("QuarterCarActive-v0", n_envs=2, seed=0)
        obs = venv.reset()
        assert obs.shape == (2, 4)
        venv.step(np.zeros((2, 1), dtype=np.float32))
        venv.close()


class TestOptions:
    def test_damper_option_changes_the_plant(self):
        _, _, a = rollout(gym.make("QuarterCarActive-v0", noise=False, damper="printed"), n=700)
        _, _, b = rollout(gym.make("QuarterCarActive-v0", noise=False, damper="odd"), n=700)
        assert not np.isclose(a[-1]["body_acc"], b[-1]["body_acc"])

    def test_params_option_reaches_the_plant(self):
        heavy = QuarterCarParams(m_s=500.0)
        env = gym.make("QuarterCarActive-v0", noise=False, params=heavy)
        _, info = env.reset(seed=0)
        assert info["params"].m_s == 500.0
        assert env.unwrapped.nominal_params.m_s == 500.0

    def test_process_noise_moves_the_true_state(self):
        _, _, a = rollout(gym.make("QuarterCarActive-v0", process_std=(0.5, 5.0)), seed=0, n=200)
        _, _, b = rollout(gym.make("QuarterCarActive-v0", process_std=(0.0, 0.0)), seed=0, n=200)
        assert not np.allclose(a[-1]["state"], b[-1]["state"])
        _, _, c = rollout(gym.make("QuarterCarActive-v0", noise=False, process_std=(0.5, 5.0)), seed=0, n=200)
        _, _, d = rollout(gym.make("QuarterCarActive-v0", noise=False), seed=0, n=200)
        np.testing.assert_array_equal(c[-1]["state"], d[-1]["state"])  # noise=False turns it off too


def test_episode_steps_gives_the_full_road_at_another_dt():
    kw = {"dt": 0.005, "noise": False}
    n = susp_gym.episode_steps(**kw)
    assert n == 3000
    env = gym.make("QuarterCarActive-v0", max_episode_steps=n, **kw)
    _, rewards, _ = rollout(env)
    assert len(rewards) == 3000


def test_reward_cap_benchmark_counts_the_capped_steps(benchmark_script):
    """benchmarks/reward_cap.py: none at zero weights, more with larger weights, nearly all with huge ones."""
    module = benchmark_script("reward_cap")
    road = {"road": "iso8608-C", "speed": 20.0, "episode_seconds": 3.0}
    zero = {"acc": 0.0, "rtf": 0.0, "force": 0.0, "limit": 0.0}
    share, mean = module.capped_share("passive", {**road, "reward_weights": zero}, range(1000, 1001))
    assert share == 0.0 and mean == 1.0  # no cost at all: every reward is exactly 1
    shares = [
        module.capped_share("passive", {**road, "reward_weights": {"acc": w, "rtf": w}}, range(1000, 1001))[0]
        for w in (0.25, 1.0, 1e6)
    ]
    assert 0.0 < shares[0] < shares[1] < shares[2]
    assert shares[2] > 0.9  # a huge comfort weight caps every step the body moves

"""agents/: the observation map, the Agent policy wrapper, loading, and the shipped agents."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from agents import FEATURE_SCALE, features, load_agent, shipped_agents
from agents.agent import TRAINED_DIR, Agent
from agents.algos import ALGOS, default_hyperparams, split_hyperparams
from agents.features import feature_space
from agents.vec_env import FeatureVecEnv
from susp_gym.params import PAPER_PARAMS

SHIPPED_RECORD_KEYS = ("algo", "command", "seed", "total_timesteps", "timesteps_done", "wall_time_s", "steps_per_s")


def test_features_are_body_motion_rsd_and_relative_velocity() -> None:
    obs = np.array([0.05, -0.1, 0.02, 0.4], dtype=np.float32)
    f = features(obs)
    assert f.dtype == np.float32 and f.shape == (4,)
    np.testing.assert_allclose(f, [0.05 / 0.1, -0.1 / 0.2, 0.03 / 0.15, -0.5 / 0.5], rtol=1e-6)
    assert FEATURE_SCALE[2] == PAPER_PARAMS.x_r  # f[2] is the RSD of eq. 23 on the paper's car
    batch = np.stack([obs, 2 * obs])
    np.testing.assert_allclose(features(batch)[1], 2 * f, rtol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        features(np.zeros(3))


def test_relative_features_leave_out_the_absolute_positions() -> None:
    obs = np.array([0.05, -0.1, 0.02, 0.4], dtype=np.float32)
    np.testing.assert_allclose(features(obs, "relative"), features(obs)[1:], rtol=1e-6)
    shifted = obs + np.array([0.3, 0.0, 0.3, 0.0], dtype=np.float32)  # body and wheel lifted together
    np.testing.assert_allclose(features(shifted, "relative"), features(obs, "relative"), rtol=1e-5)
    with pytest.raises(ValueError, match="features must be one of"):
        features(obs, "raw")


@pytest.mark.parametrize("kind", ["full", "relative"])
def test_feature_space_contains_the_features_of_every_observation(kind: str) -> None:
    env = gym.make("QuarterCarActive-v0")
    space = feature_space(env.observation_space, kind)
    corners = np.array(np.meshgrid(*[[-1, 1]] * 4)).reshape(4, -1).T * env.observation_space.high
    assert all(space.contains(features(c.astype(np.float32), kind)) for c in corners)


def test_feature_vec_env_maps_observations_and_terminal_observations() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0", episode_seconds=0.05)]))
    venv.seed(0)
    venv.reset()
    raw = gym.make("QuarterCarActive-v0", episode_seconds=0.05)
    raw_obs, _ = raw.reset(seed=0)
    infos = None
    for _ in range(5):
        _, _, dones, infos = venv.step(np.full((1, 1), 0.3, dtype=np.float32))
        raw_obs, *_ = raw.step(np.array([0.3], dtype=np.float32))
    assert dones[0]  # 5 steps of 10 ms: truncated
    np.testing.assert_allclose(infos[0]["terminal_observation"], features(raw_obs), rtol=1e-6)


def test_agent_applies_vecnormalize_statistics_as_vecnormalize_does() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0")])), norm_reward=False)
    venv.seed(0)
    venv.reset()
    for _ in range(50):
        venv.step(np.full((1, 1), 0.5, dtype=np.float32))
    obs = np.random.default_rng(1).normal(scale=0.05, size=(8, 4)).astype(np.float32)

    class Echo:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return observation, state

    agent = Agent(Echo(), obs_rms=venv.obs_rms, clip_obs=venv.clip_obs, epsilon=venv.epsilon)
    np.testing.assert_allclose(agent.transform(obs), venv.normalize_obs(features(obs)), rtol=1e-5, atol=1e-6)


def test_every_algorithm_has_committed_defaults() -> None:
    for algo in ALGOS:
        hp = default_hyperparams(algo)
        train_opts, model_kw = split_hyperparams(hp)
        assert model_kw["policy"] == "MlpPolicy", algo
        assert train_opts["n_envs"] >= 1
        assert not any(k.startswith("_") for k in hp)


def test_load_agent_rejects_unknown_names_and_missing_files(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown agent"):
        load_agent("no-such-agent")
    with pytest.raises(FileNotFoundError):
        load_agent(tmp_path / "missing.zip")


def test_sac_and_ppo_are_shipped_with_their_records() -> None:
    assert {"sac", "ppo"} <= set(shipped_agents())
    for name in shipped_agents():
        record = json.loads((TRAINED_DIR / f"{name}.json").read_text())
        for key in SHIPPED_RECORD_KEYS:
            assert key in record, f"{name}.json lacks {key}"
        # Ran to the end (PPO rounds up to whole rollouts: 102400 steps for 100000).
        assert record["total_timesteps"] <= record["timesteps_done"] < record["total_timesteps"] + 10_000
        assert "evaluation" in record and "rms_acc" in record["evaluation"]
        assert (TRAINED_DIR / f"{name}.zip").stat().st_size < 5_000_000  # small files in git


@pytest.mark.parametrize("name", shipped_agents())
def test_shipped_agent_loads_and_acts_within_bounds(name: str) -> None:
    agent = load_agent(name)
    obs = np.random.default_rng(2).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(32, 4)).astype(np.float32)
    actions, _ = agent.predict(obs, deterministic=True)
    assert actions.shape == (32, 1)
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1)
    again, _ = agent.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, again)
    single, _ = agent.predict(obs[0], deterministic=True)
    np.testing.assert_allclose(single, actions[0], rtol=1e-6)

    env = gym.make("QuarterCarActive-v0")
    o, _ = env.reset(seed=7)
    for _ in range(300):  # 3 s: up to the bump
        a, _ = agent.predict(o, deterministic=True)
        assert env.action_space.contains(a)
        o, _, terminated, _, info = env.step(a)
        assert not terminated
        assert abs(info["force"]) <= env.unwrapped.max_force

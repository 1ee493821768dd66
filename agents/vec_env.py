"""The training side of :mod:`agents.features`: a VecEnv wrapper (needs stable-baselines3)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents.features import feature_space, features


class FeatureVecEnv(VecEnvWrapper):
    """VecEnv wrapper applying :func:`features` (works on DummyVecEnv and the native batched env)."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv, observation_space=feature_space(venv.observation_space))

    def reset(self) -> np.ndarray:
        return features(self.venv.reset())

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            # SB3 bootstraps truncated episodes from this observation: map it too.
            if "terminal_observation" in info:
                info["terminal_observation"] = features(info["terminal_observation"])
        return features(obs), rewards, dones, infos

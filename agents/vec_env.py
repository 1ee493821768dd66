"""The training side of :mod:`agents.features`: a VecEnv wrapper (needs stable-baselines3)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents.features import DEFAULT_FEATURES, feature_space, features


class FeatureVecEnv(VecEnvWrapper):
    """VecEnv wrapper applying :func:`features` (works on DummyVecEnv and the native batched env)."""

    def __init__(self, venv: VecEnv, kind: str = DEFAULT_FEATURES) -> None:
        super().__init__(venv, observation_space=feature_space(venv.observation_space, kind))
        self.kind = kind

    def reset(self) -> np.ndarray:
        return features(self.venv.reset(), self.kind)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            # SB3 bootstraps truncated episodes from this observation: map it too.
            if "terminal_observation" in info:
                info["terminal_observation"] = features(info["terminal_observation"], self.kind)
        return features(obs, self.kind), rewards, dones, infos

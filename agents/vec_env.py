"""The training side of :mod:`agents.features`: a VecEnv wrapper (needs stable-baselines3)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents.features import (
    DEFAULT_FEATURES,
    AgentMemory,
    MemorySpec,
    feature_space,
    features,
    memory_space,
    observation_preview,
)


class FeatureVecEnv(VecEnvWrapper):
    """VecEnv wrapper applying :func:`features` (works on DummyVecEnv and the native batched env).

    With a stateful :class:`~agents.features.MemorySpec` it also keeps one
    :class:`~agents.features.AgentMemory` row per env: the observation is the
    stacked history (and previous action), the action the model takes is
    filtered before the env gets it, and each env's row is cleared when its
    episode ends (SB3 resets it within the same step), exactly as
    :class:`agents.agent.Agent` does at evaluation.

    Args:
        venv: The env's VecEnv.
        kind: The feature set.
        memory: What the agent remembers (None: nothing, the stateless map).
        force_rate_penalty: Weight ``w`` of a training-only reward term
            ``-w ((a_k - a_{k-1}))^2`` on the applied action (a fraction of
            ``max_force``; ``a_{-1} = 0``); 0: the env's reward unchanged.
        base: A residual agent's base law (:func:`agents.features.base_law`), None otherwise.
    """

    def __init__(
        self,
        venv: VecEnv,
        kind: str = DEFAULT_FEATURES,
        memory: MemorySpec | None = None,
        force_rate_penalty: float = 0.0,
        base: Any = None,
    ) -> None:
        spec = memory or MemorySpec()
        if observation_preview(venv.observation_space) != spec.preview:
            raise ValueError(
                f"the env gives {observation_preview(venv.observation_space)} road-preview samples per "
                f"observation, the agent's memory spec says {spec.preview} (MemorySpec.preview)"
            )
        space = memory_space(venv.observation_space, spec, kind) if spec.stateful else None
        super().__init__(venv, observation_space=space or feature_space(venv.observation_space, kind))
        self.kind = kind
        self.spec = spec
        self.force_rate_penalty = float(force_rate_penalty)
        if not (np.isfinite(self.force_rate_penalty) and self.force_rate_penalty >= 0):
            raise ValueError(f"force_rate_penalty must be a number >= 0, got {force_rate_penalty!r}")
        # The memory also holds the last applied action that the penalty differences against.
        self._stateful = spec.stateful or self.force_rate_penalty > 0
        self.memory = AgentMemory(spec, venv.num_envs, spec.n_features(kind), base)
        self._rate = np.zeros(venv.num_envs, dtype=np.float32)
        self._obs: np.ndarray | None = None  # the env's last observations, which a base law acts on

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        f = self._features(self._obs)
        if not self._stateful:
            return f
        self.memory.reset()
        return self._inputs(f)

    def _features(self, obs: np.ndarray) -> np.ndarray:
        return features(obs, self.kind, self.spec.preview)

    def _inputs(self, f: np.ndarray) -> np.ndarray:
        return self.memory.observe(f) if self.spec.stateful else f

    def step_async(self, actions: np.ndarray) -> None:
        if not self._stateful:
            self.venv.step_async(actions)
            return
        previous = self.memory.action.copy()
        applied = self.memory.apply(actions, self._obs)
        self._rate = (applied - previous)[:, 0]
        self.venv.step_async(applied)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        if not self._stateful:
            for info in infos:
                # SB3 bootstraps truncated episodes from this observation: map it too.
                if "terminal_observation" in info:
                    info["terminal_observation"] = self._features(info["terminal_observation"])
            return self._features(obs), rewards, dones, infos
        if self.force_rate_penalty > 0:
            rewards = (rewards - self.force_rate_penalty * self._rate * self._rate).astype(rewards.dtype)
        for i, info in enumerate(infos):
            if "terminal_observation" in info:
                f = self._features(info["terminal_observation"])
                info["terminal_observation"] = self.memory.peek(f, i) if self.spec.stateful else f
        done = np.asarray(dones, dtype=bool)
        if done.any():  # obs[done] already starts the next episode
            self.memory.reset(done)
        return self._inputs(self._features(obs)), rewards, dones, infos

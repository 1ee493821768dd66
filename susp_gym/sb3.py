"""stable-baselines3 on the native batched env: an SB3 ``VecEnv`` over :class:`QuarterCarVectorEnv`.

    from stable_baselines3 import PPO
    from susp_gym.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(n_envs=16, seed=0)  # any QuarterCarActive-v0 option as a keyword
    model = PPO("MlpPolicy", venv, seed=0).learn(100_000)

SB3 resets a finished environment inside the step that finished it (its
``VecEnv`` contract), while Gymnasium's native vector env resets it on the next
step. The adapter therefore drives the batched env's two primitives itself, one
parallel step for all cars, then a reset of the cars that finished, and reports
the last observation of a finished episode in ``info["terminal_observation"]``
and truncation in ``info["TimeLimit.truncated"]``, exactly as SB3's
``DummyVecEnv`` over ``gym.make`` envs would; the physics, seeds and numbers are
the single env's. Requires the ``train`` extra (stable-baselines3).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from susp_gym import EPISODE_STEPS, core
from susp_gym.envs.quarter_car_vector import QuarterCarVectorEnv, step_columns

# The scalar keys of quarter_car_vector.step_columns.
INFO_KEYS: tuple[str, ...] = (
    "body_acc", "force", "rsd", "rtf", "road", "diverged", "travel_exceeded", "tire_lifted",
)  # fmt: skip
"""Per-step quantities :class:`QuarterCarSB3VecEnv` can copy into each env's info dict (``info_keys``)."""


class QuarterCarSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` quarter cars, stepped by one parallel kernel call.

    Args:
        num_envs: Number of cars.
        max_episode_steps: Time limit in control steps, as ``gym.make`` applies
            (1500 by default; ``None``: the end of the road).
        info_keys: Per-step quantities (from :data:`INFO_KEYS`) to copy into
            each env's ``info`` dict, for callbacks; empty by default because
            building ``num_envs`` dicts every step costs more than the physics.
        **env_kwargs: Options of ``QuarterCarActive-v0`` (see its docstring).
    """

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None = EPISODE_STEPS,
        info_keys: Iterable[str] = (),
        **env_kwargs: Any,
    ) -> None:
        self.venv = QuarterCarVectorEnv(num_envs=num_envs, max_episode_steps=max_episode_steps, **env_kwargs)
        self.info_keys = tuple(info_keys)
        unknown = sorted(set(self.info_keys) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"unknown info key(s) {unknown}; allowed: {list(INFO_KEYS)}")
        self.render_mode = None
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions = np.zeros(num_envs)
        self._all = np.ones(num_envs, dtype=bool)

    def reset(self) -> VecEnvObs:
        obs, _ = self.venv.reset(seed=list(self._seeds))  # None: each car continues (or starts) its generator
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self.venv.check_actions(actions, self._all)

    def step_wait(self) -> VecEnvStepReturn:
        obs, _, out, terminated, truncated, diverged = self.venv.advance(self._actions, self._all)
        rewards = out[:, core.O.reward].astype(np.float32)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if self.info_keys:
            columns = step_columns(out, diverged)
            for key in self.info_keys:
                values = columns[key].tolist()
                for i in range(self.num_envs):
                    infos[i][key] = values[i]
        done_index = np.flatnonzero(dones)
        if done_index.size:
            for i in done_index:
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            self.venv.reset_cars(done_index)
            obs[done_index] = self.venv.observations(done_index)
        return obs, rewards, dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: VecEnvIndices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute (shared by all cars: ``dt``, ``max_force``, ``nominal_params``...)."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if indices is not None and len(self._indices(indices)) != self.num_envs:
            raise ValueError("set_attr applies to all cars of the batched env at once; pass indices=None")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any):
        if indices is not None and len(self._indices(indices)) != self.num_envs:
            raise ValueError("env_method applies to all cars of the batched env at once; pass indices=None")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]


def make_sb3_vec_env(
    n_envs: int,
    seed: int | None = None,
    monitor: bool = True,
    max_episode_steps: int | None = EPISODE_STEPS,
    info_keys: Iterable[str] = (),
    **env_kwargs: Any,
) -> VecEnv:
    """``n_envs`` quarter cars as one SB3 ``VecEnv`` on the native batched env (for PPO, A2C, ...).

    Car ``i`` is seeded ``seed + i`` at the first reset, as SB3's ``make_vec_env``
    seeds its envs, and reproduces ``gym.make("QuarterCarActive-v0", **env_kwargs)``
    seeded the same way.

    Args:
        n_envs: Number of cars (parallel environments).
        seed: Seed of car 0; ``None`` for fresh entropy.
        monitor: Wrap in ``VecMonitor`` so that SB3 logs episode returns and lengths.
        max_episode_steps: Time limit in control steps (1500 as registered; ``None``: the end of the road).
        info_keys: Per-step quantities to put in each env's info dict (see :data:`INFO_KEYS`).
        **env_kwargs: Options of ``QuarterCarActive-v0``.

    Returns:
        The ``VecEnv`` (a ``VecMonitor`` around :class:`QuarterCarSB3VecEnv` when ``monitor``).
    """
    venv: VecEnv = QuarterCarSB3VecEnv(n_envs, max_episode_steps=max_episode_steps, info_keys=info_keys, **env_kwargs)
    if seed is not None:
        venv.seed(seed)
    if monitor:
        venv = VecMonitor(venv)
    return venv

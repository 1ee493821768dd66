"""``QuarterCarActive-v0`` as a native batched env: N cars stepped by one parallel kernel call."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from susp_gym import core
from susp_gym.envs.config import DEFAULT_KF_P0, ControllerInterface, EnvConfig
from susp_gym.envs.episode import (
    NOISE_BLOCK,
    RoadPreview,
    car_generators,
    check_vector_options,
    draw_episode,
    numeric_action,
    observation_high,
    sanitize_diverged,
    sanitize_physics,
)
from susp_gym.params import QuarterCarParams

# Below this many cars one thread is faster: a parallel step costs about 10 us more
# to start (TBB layer, 2 cores: at N = 32 one thread took 16 us, two 19 us; at N = 64, 31 and 23 us).
PARALLEL_MIN_ENVS = 64


# Memory one batched env may allocate for its cars (state, noise blocks, per-car roads).
MAX_BATCH_BYTES = 2 * 2**30


def step_columns(out: np.ndarray, diverged: np.ndarray) -> dict[str, np.ndarray]:
    """The per-car step quantities of an ``info`` dict, as views of the kernel's outputs ``out`` (N, O_SIZE)."""
    rec = np.ascontiguousarray(out).view(core.STEP_RECORD)[:, 0]
    return {
        **{key: rec[key] for key in ("road", "body_acc", "force", "rsd", "rtf", "measurement")},
        "diverged": diverged,
        "travel_exceeded": rec["status"] == core.STATUS_TRAVEL,
        "tire_lifted": rec["status"] == core.STATUS_TIRE,
    }


class QuarterCarVectorEnv(ControllerInterface, VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of :class:`~susp_gym.envs.quarter_car.QuarterCarActiveEnv`
    (same car, road, sensors, filter and reward; see its docstring for the
    physics) advanced together: one call of the parallel kernel
    :func:`susp_gym.core.step_batch` steps every car, blocks of cars on all
    cores, and it runs the very :func:`susp_gym.core.step_block` the single env
    runs. Car ``i`` of a batch
    seeded ``s`` reproduces a single env seeded ``s + i`` step for step: same
    noise, same states, estimates, rewards and flags.

    ## Action Space

    ``Box(-1, 1, (num_envs, 1), float32)``: one normalised force per car (a
    ``(num_envs,)`` array is accepted too). A non-finite action for a car that
    is being stepped raises ``ValueError`` before any car moves.

    ## Observation Space

    ``Box(-high, high, (num_envs, 4), float32)``: each car's Kalman estimate
    ``[z_s, z_s', z_u, z_u']`` (m, m/s), as in the single env; with the road
    preview on, ``(num_envs, 4 + preview_steps)``, each row laid out as the
    single env's (the estimate, then the road ahead).

    ## Rewards

    As in the single env; ``float64`` array of shape ``(num_envs,)``.

    ## Starting State

    As in the single env. Every random draw of car ``i`` (road realisation,
    plant parameters when randomised, sensor and process noise) comes from
    that car's own generator, seeded by :meth:`reset`.

    ## Episode End

    Per car, as in the single env: termination on the travel limit, the
    wheel unloading (with ``terminate_on_tire_lift``) or divergence, truncation at the end of the road or after
    ``max_episode_steps`` (the registered limit, 1500, when made with
    ``gym.make_vec``). Autoreset is ``AutoresetMode.NEXT_STEP``: the step after
    a car's episode ended resets that car, ignores its action and returns its
    first observation with reward 0 and both flags ``False``.

    ## Information

    ``info`` holds arrays over the cars, each key ``k`` with its mask ``_k``
    (Gymnasium's vector convention): ``"state"`` (N, 4) and ``"road"`` (N,) for
    every car; ``"body_acc"``, ``"force"``, ``"rsd"``, ``"rtf"``,
    ``"measurement"`` (N, 2), ``"physics"`` (N, n_sub, 3), ``"diverged"``,
    ``"travel_exceeded"`` and ``"tire_lifted"`` for the cars that stepped; ``"params"``
    (object array of ``QuarterCarParams``) for the cars that were (auto)reset, and so
    ``"road_draw"`` with ``road="mix"``; with the preview on, ``"preview"`` (N,
    preview_steps) for every car (the preview in its observation, float64).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import susp_gym
    >>> envs = gym.make_vec("QuarterCarActive-v0", num_envs=1024, vectorization_mode="vector_entry_point")
    >>> envs
    QuarterCarVectorEnv(QuarterCarActive-v0, num_envs=1024)

    ```

    ``num_envs``, ``max_episode_steps`` (``None``: the end of the road), and
    every keyword argument of the single env (see its Arguments table).

    A deterministic road (the paper's) is sampled once and shared by all cars;
    a random road keeps one realisation per car, ``num_envs`` rows of
    ``2 * physics steps per episode + 1`` floats (240 MB at N = 1024 for the
    default 15 s at 1 kHz).

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": [], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        check_vector_options(num_envs, max_episode_steps, render_mode)
        self.render_mode = render_mode
        self.num_envs = n = int(num_envs)
        self.config = cfg = EnvConfig.from_kwargs(kwargs)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.dt)}
        self.max_episode_steps = cfg.n_steps if max_episode_steps is None else min(cfg.n_steps, int(max_episode_steps))
        per_car = 8 * (core.S_SIZE + core.O_SIZE + core.C_SIZE + NOISE_BLOCK * cfg.n_noise + 3 * cfg.n_sub)
        per_car += 0 if not cfg.road.is_random else 8 * cfg.road_samples
        per_car += RoadPreview.bytes_per_car(cfg)
        if n * per_car > MAX_BATCH_BYTES:
            raise ValueError(
                f"num_envs = {n} needs {n * per_car / 2**30:.3g} GiB of car state and roads, more than the cap of "
                f"{MAX_BATCH_BYTES / 2**30:g} GiB: use at most {MAX_BATCH_BYTES // per_car} cars (or shorter episodes)"
            )
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = observation_high(cfg.preview_steps)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)

        self._cfg = np.tile(cfg.vector(), (n, 1))
        self._st = np.zeros((n, core.S_SIZE))
        self._out = np.zeros((n, core.O_SIZE))
        self._fine = np.zeros((n, cfg.n_sub, 3))
        self._noise = np.zeros((n, NOISE_BLOCK, cfg.n_noise))
        self._noise_j = np.full(n, NOISE_BLOCK, dtype=np.int64)
        self._fixed_road = cfg.fixed_road()
        if self._fixed_road is not None:
            self._roads = self._fixed_road.reshape(1, -1)
            self._road_index = np.zeros(n, dtype=np.int64)
        else:
            self._roads = np.zeros((n, cfg.road_samples))
            self._road_index = np.arange(n, dtype=np.int64)
        self._p0 = np.array(DEFAULT_KF_P0)
        self._zeros = np.zeros(4)
        self._true_params: list[QuarterCarParams] = [cfg.params] * n
        self._road_draws: list[dict[str, Any] | None] = [None] * n  # what each car's road drew (road="mix")
        self._rngs: list[np.random.Generator] | None = None
        self._prev_done = np.zeros(n, dtype=bool)
        self._preview = RoadPreview(cfg, n) if cfg.preview_steps else None

    @property
    def true_params(self) -> list[QuarterCarParams]:
        """The plant's parameters of each car's current episode."""
        return list(self._true_params)

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every car.

        Args:
            seed: ``None`` (continue each car's generator; fresh entropy the
                first time), an int ``s`` (car ``i`` gets seed ``s + i``), or a
                sequence of ``num_envs`` ints or ``None``.
            options: Not supported; must be empty.
        """
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        n = self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        self._rngs = car_generators(self._rngs, seed, n)
        index = np.arange(n)
        self.reset_cars(index)
        self._prev_done[:] = False
        obs = self.observations()
        info = {
            "state": self._st[:, core.S.x : core.S.x + 4].copy(),
            "_state": np.ones(n, dtype=bool),
            "road": self._roads[self._road_index, 0].copy(),
            "_road": np.ones(n, dtype=bool),
            "params": self._params_array(index),
            "_params": np.ones(n, dtype=bool),
        }
        if self._road_draws[0] is not None:
            info["road_draw"] = self._draws_array(index)
            info["_road_draw"] = np.ones(n, dtype=bool)
        if self._preview is not None:
            info["preview"] = self._preview.values.copy()
            info["_preview"] = np.ones(n, dtype=bool)
        return obs, info

    def estimates(self, index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The filter estimates of the cars ``index``, float32 (len(index), 4)."""
        return self._st[index, core.S.xhat : core.S.xhat + 4].astype(np.float32)

    def observations(self, index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The current observations of the cars ``index``: the estimates, then the preview when on, float32."""
        obs = self.estimates(index)
        return obs if self._preview is None else self._preview.observe(obs, index)

    def _params_array(self, index: np.ndarray) -> np.ndarray:
        arr = np.full(self.num_envs, None, dtype=object)
        for i in index:
            arr[i] = self._true_params[i]
        return arr

    def _draws_array(self, index: np.ndarray) -> np.ndarray:
        arr = np.full(self.num_envs, None, dtype=object)
        for i in index:
            arr[i] = self._road_draws[i]
        return arr

    def reset_cars(self, index: np.ndarray) -> None:
        """Start a new episode for the cars ``index``, drawing from each car's generator (no autoreset bookkeeping).

        With :meth:`advance`, the primitives of :meth:`step` for a driver with
        its own reset convention (stable-baselines3's, :mod:`susp_gym.sb3`).
        """
        assert self._rngs is not None
        if self._preview is not None:
            self._preview.restart(index, [self._rngs[i] for i in index])  # before the draws, as the single env
        for i in index:
            road, params = draw_episode(self.config, self._rngs[i], self._fixed_road)
            if self._fixed_road is None:
                self._roads[i] = road
            self.config.pack_episode(self._cfg[i], road, params)
            self._true_params[i] = params
            self._road_draws[i] = self.config.road.draw_info()
        self._noise_j[index] = NOISE_BLOCK
        rows = np.asarray(index, dtype=np.int64)
        core.reset_batch(self._st, rows, self._zeros, self._zeros, self._p0)
        if self._preview is not None:
            self._preview.update(rows, self._st, self._roads, self._road_index)

    def check_actions(self, actions: Any, active: np.ndarray) -> np.ndarray:
        """``actions`` as a (num_envs,) float array; a non-finite action of an ``active`` car raises ``ValueError``."""
        a = numeric_action(actions, "actions")
        if a.shape not in ((self.num_envs, 1), (self.num_envs,)):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 1) or ({self.num_envs},), got {np.shape(actions)}"
            )
        a = a.reshape(self.num_envs)
        finite = np.isfinite(a)
        if not finite.all() and (active & ~finite).any():
            bad = np.flatnonzero(active & ~finite)
            raise ValueError(f"actions must be finite, got {a[bad[:5]]} for car(s) {bad[:5].tolist()}")
        return a

    def advance(
        self, a: np.ndarray, active: np.ndarray, physics: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step the ``active`` cars once, without autoreset (``a`` from :meth:`check_actions`).

        The step's physics samples go to ``physics`` ((num_envs, n_sub, 3), rows of the
        active cars written) when given, else to a buffer the next step overwrites.

        Returns:
            ``(obs, state, out, terminated, truncated, diverged)``; rows of inactive cars
            hold their current observation and state, zero outputs and ``False`` flags.
        """
        if self._rngs is None:
            raise RuntimeError("call reset() before step()")
        refill = np.flatnonzero(active & (self._noise_j >= NOISE_BLOCK))
        if refill.size:
            if self.config.noise:
                # Drawn in place: the same numbers as standard_normal((NOISE_BLOCK, n_noise)), without a copy.
                for i in refill:
                    self._rngs[i].standard_normal(out=self._noise[i])
            self._noise_j[refill] = 0
        step = core.step_batch if self.num_envs >= PARALLEL_MIN_ENVS else core.step_batch_serial
        step(
            self._st,
            self._cfg,
            self._roads,
            self._road_index,
            self._noise,
            self._noise_j,
            a,
            active,
            self._out,
            self._fine if physics is None else physics,
        )
        st = self._st
        out = self._out.copy()
        if not active.all():
            out[~active] = 0.0
        status = out[:, core.O.status]
        if (status >= core.STATUS_PAST_END).any():
            # Unreachable through step(): episodes are cut at the end of the road.
            raise RuntimeError("a car drove past the end of its road; call reset()")
        obs = st[:, core.S.xhat : core.S.xhat + 4].astype(np.float32)
        state = st[:, core.S.x : core.S.x + 4].copy()
        diverged = status == core.STATUS_DIVERGED
        terminated = diverged | (status == core.STATUS_TRAVEL) | (status == core.STATUS_TIRE)
        truncated = (st[:, core.S.k] >= self.max_episode_steps) & ~terminated & active
        if diverged.any():
            rows = np.flatnonzero(diverged)
            obs[rows], state[rows], out[rows] = sanitize_diverged(obs[rows], state[rows], out[rows])
        if self._preview is not None:
            rows = np.flatnonzero(active)
            self._preview.update(rows, st, self._roads, self._road_index)
            obs = self._preview.observe(obs)
        return obs, state, out, terminated, truncated, diverged

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        reset_mask = self._prev_done
        active = ~reset_mask
        a = self.check_actions(actions, active)
        reset_index = np.flatnonzero(reset_mask)
        if reset_index.size:
            self.reset_cars(reset_index)
        # A new array for the kernel to write the physics samples into: info keeps it, no copy.
        fine = np.empty_like(self._fine)
        obs, state, out, terminated, truncated, diverged = self.advance(a, active, fine)
        if reset_index.size:
            out[reset_index, core.O.road] = self._roads[self._road_index[reset_index], 0]
        self._prev_done = terminated | truncated
        every = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {"state": state, "_state": every}
        for key, value in step_columns(out, diverged).items():
            info[key] = value
            info["_" + key] = active
        info["_road"] = every  # a car that was reset reports its road at the start
        if self.config.accelerometer_std is not None:
            info["accelerometer"] = out[:, core.O.accelerometer]
            info["_accelerometer"] = active
        if not active.all():
            fine[~active] = 0.0
        if diverged.any():
            fine[diverged] = sanitize_physics(fine[diverged])
        info["physics"] = fine
        info["_physics"] = active
        if self._preview is not None:
            info["preview"] = self._preview.values.copy()
            info["_preview"] = every  # a car that was reset previews from its start
        if reset_index.size:
            info["params"] = self._params_array(reset_index)
            info["_params"] = reset_mask
            if self._road_draws[0] is not None:
                info["road_draw"] = self._draws_array(reset_index)
                info["_road_draw"] = reset_mask
        return obs, out[:, core.O.reward], terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        self.closed = True

    def __repr__(self) -> str:
        name = self.spec.id if self.spec is not None else type(self).__name__
        return f"QuarterCarVectorEnv({name}, num_envs={self.num_envs})"

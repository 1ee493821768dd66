"""The policy interface every classical controller speaks.

A controller is built from what a real one would be given, a nominal model of
the car, the control period and the actuator's force limit, and sees only
observations (the Kalman estimate). It answers stable-baselines3's
``predict(observation, state=None, episode_start=None, deterministic=True)``
for one observation or a batch, so that ``evaluate_policy`` and our own
evaluation score it exactly like a trained agent.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from susp_gym.params import QuarterCarParams


def road_referenced(x_rel: np.ndarray) -> np.ndarray:
    """``[z_s - z_u, z_s', z_u - z_r, z_u']`` to ``[z_s - z_r, z_s', z_u - z_r, z_u']`` (n, 4).

    The absolute state with the road as its reference (``z_r = 0``): exact on a
    flat road, and what a controller without road knowledge can have.
    """
    out = np.array(x_rel, dtype=np.float64)
    out[:, 0] = x_rel[:, 0] + x_rel[:, 2]
    return out


class Controller:
    """Base class: subclasses implement :meth:`force`.

    Args:
        params: The nominal model of the car (never the plant's true parameters).
        dt: Control period, s.
        max_force: Actuator force at action 1, N; actions are ``u / max_force``
            clipped to [-1, 1].

    Stateful controllers (an integral term) keep their state in the ``state``
    that :meth:`predict` takes and returns, one row per environment, and reset
    a row where ``episode_start`` is true. ``state=None`` starts fresh.

    Filter modes: :meth:`force` is written for the absolute state
    ``[z_s, z_s', z_u, z_u']`` of the known-road filter. With the env's
    road-free filter the observation is ``[z_s - z_u, z_s', z_u - z_r, z_u']``;
    :meth:`from_env` reads the env's ``filter_mode`` and :meth:`predict` then
    hands :meth:`force` the state seen from the road, ``[z_s - z_r, z_s',
    z_u - z_r, z_u']`` (``z_r = 0`` in the absolute state). A law that depends
    on relative positions only (skyhook, the ride LQR) is the same law in both
    modes; one that uses absolute positions (PI-SMC's sliding surface) changes.
    ``filter_modes`` says which modes a controller was designed for.
    """

    name: str = "controller"
    state_size: int = 0  # floats of memory per environment
    filter_modes: tuple[str, ...] = ("known_road", "road_free")  # modes the law is designed for
    filter_mode: str = "known_road"  # what the observations are; set by from_env
    params_type: type = QuarterCarParams  # the model's parameter class
    # Comfort-travel fronts (``evaluate.py --front``): the tuning knob swept and its default values.
    # A family is any controller with a ``front_knob``; :meth:`front_member` builds one member of it.
    front_knob: str | None = None  # e.g. "acceleration weight q1"; None: not a family
    front_values: tuple[float, ...] = ()
    # Road preview: observations are ``[x_hat (4), p_1 .. p_n]`` with ``n = preview_steps`` (set by from_env);
    # a controller with ``uses_preview`` gets the ``p_k`` through :meth:`force_preview`, the others never see them.
    preview_steps: int = 0
    uses_preview: bool = False
    # The env's ``filter`` the law is designed on, if one (evaluate.py adds it, as it adds a preview); None: any.
    required_filter: str | None = None
    filters_force: bool = False  # its predict low-passes its own force (MPCPreviewSmooth)

    def __init__(self, params: QuarterCarParams, dt: float, max_force: float) -> None:
        if not isinstance(params, self.params_type):
            raise ValueError(f"params must be a {self.params_type.__name__}, got {type(params).__name__}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 s, got {dt}")
        if not (np.isfinite(max_force) and max_force > 0):
            raise ValueError(f"max_force must be > 0 N, got {max_force}")
        self.params = params
        self.dt = float(dt)
        self.max_force = float(max_force)

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> Controller:
        """Build from an env's public description: its nominal model, ``dt`` and ``max_force``."""
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        if cls.required_filter is not None and getattr(base, "filter", cls.required_filter) != cls.required_filter:
            raise ValueError(
                f"{cls.name} observes the {cls.required_filter!r} filter's estimate; the env's filter is "
                f"{base.filter!r}: make it with filter={cls.required_filter!r}"
            )
        controller = cls(base.nominal_params, base.dt, base.max_force, **kwargs)
        controller.set_filter_mode(getattr(base, "filter_mode", "known_road"))
        controller.set_preview(getattr(base, "preview_steps", 0))
        return controller

    @classmethod
    def front_member(cls, value: float) -> Callable[[Any], Controller]:
        """The factory ``env -> controller`` of the family member at knob ``value`` (subclasses define it)."""
        raise NotImplementedError(f"{cls.name} is not a front family (no front_knob)")

    def set_filter_mode(self, mode: str) -> None:
        """Declare what the observations are: ``"known_road"`` (absolute) or ``"road_free"`` (relative)."""
        if mode not in ("known_road", "road_free"):
            raise ValueError(f"filter mode must be 'known_road' or 'road_free', got {mode!r}")
        if mode not in self.filter_modes:
            warnings.warn(
                f"{self.name} is designed for filter modes {list(self.filter_modes)}; its observations are {mode!r}",
                stacklevel=2,
            )
        self.filter_mode = mode

    def set_preview(self, steps: int) -> None:
        """Declare how many road-preview samples follow the estimate in each observation (0: none)."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"preview steps must be an integer >= 0, got {steps!r}")
        self.preview_steps = int(steps)

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Memory of ``n_envs`` fresh episodes, shape (n_envs, state_size)."""
        return np.zeros((n_envs, self.state_size))

    def force(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force in N for a batch of observations (n, 4) and memories (n, state_size).

        Returns the forces (n,) before saturation and the new memories.
        """
        raise NotImplementedError

    def force_preview(self, obs: np.ndarray, preview: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`force` with the road preview (n, preview_steps): ``p_k = z_r(t + k dt) - z_r(t)``, m."""
        raise NotImplementedError

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """stable-baselines3's ``predict``: normalised actions in [-1, 1] and the new state."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        width = 4 + self.preview_steps
        if obs.shape[-1] != width or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({width},) or (n, {width}), got {obs.shape}")
        rows = obs.reshape(-1, width)
        batch = rows[:, :4]
        if self.filter_mode == "road_free":
            batch = road_referenced(batch)
        n = batch.shape[0]
        if self.state_size == 0:
            mem = np.zeros((n, 0))
        else:
            mem = self.initial_state(n) if state is None else np.array(state, dtype=np.float64).reshape(n, -1)
            if episode_start is not None:
                starts = np.asarray(episode_start, dtype=bool).reshape(-1)
                if starts.any():
                    mem[starts] = self.initial_state(int(starts.sum()))
        if self.uses_preview:
            u, mem = self.force_preview(batch, rows[:, 4:], mem)
        else:
            u, mem = self.force(batch, mem)
        action = np.clip(np.asarray(u, dtype=np.float64) / self.max_force, -1.0, 1.0).astype(np.float32)
        action = action.reshape(n, 1)
        new_state = None if self.state_size == 0 else mem
        if single:
            return action[0], new_state
        return action, new_state

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt}, max_force={self.max_force})"


def low_pass_gain(cutoff_hz: float, dt: float) -> float:
    """Gain ``g = 1 - exp(-2 pi f dt)`` of the first-order low-pass ``a_k = a_{k-1} + g (u_k - a_{k-1})``."""
    ok = not isinstance(cutoff_hz, bool) and isinstance(cutoff_hz, (int, float, np.integer, np.floating))
    if not ok or not 0 < cutoff_hz < np.inf:
        raise ValueError(f"cutoff must be a number > 0 (Hz), got {cutoff_hz!r}")
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)) or not 0 < dt < np.inf:
        raise ValueError(f"dt must be a number > 0 (s), got {dt!r}")
    return float(-np.expm1(-2.0 * np.pi * float(cutoff_hz) * float(dt)))


def low_pass_step(last: np.ndarray, u: np.ndarray, gain: float) -> np.ndarray:
    """One step of the first-order low-pass: ``a_k = a_{k-1} + g (u_k - a_{k-1})``, ``u_k`` clipped to [-1, 1]."""
    return last + gain * (np.clip(u, -1.0, 1.0) - last)


class ForceLowPass:
    """A policy whose actions pass a first-order low-pass filter before they reach the actuator.

    ``a_k = a_{k-1} + g (u_k - a_{k-1})`` with ``g`` of :func:`low_pass_gain`,
    ``u_k`` the inner policy's action clipped to [-1, 1] and ``a = 0`` at every
    episode start: the filter of an agent's ``action_filter_hz``
    (``agents.features.MemorySpec``), here around any policy with
    stable-baselines3's ``predict``. The inner policy does not model the filter.

    ``state`` is ``(last applied actions (n, 1), the inner policy's state)``.

    Args:
        policy: The filtered policy.
        cutoff_hz: Half-power frequency of the filter, Hz.
        dt: Control period, s.
    """

    def __init__(self, policy: Any, cutoff_hz: float, dt: float) -> None:
        self.policy = policy
        self.cutoff_hz = float(cutoff_hz)
        self.gain = low_pass_gain(cutoff_hz, dt)

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, Any] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, Any]]:
        """stable-baselines3's ``predict``: the filtered actions in [-1, 1] and the new state."""
        obs = np.asarray(observation)
        single = obs.ndim == 1
        n = 1 if single else obs.shape[0]
        last, inner = (np.zeros((n, 1)), None) if state is None else state
        raw, inner = self.policy.predict(observation, inner, episode_start, deterministic)
        last = np.array(last, dtype=np.float64).reshape(n, 1)
        if episode_start is not None:
            last[np.asarray(episode_start, dtype=bool).reshape(-1)] = 0.0
        applied = low_pass_step(last, np.asarray(raw, dtype=np.float64).reshape(n, 1), self.gain)
        action = applied.astype(np.float32)
        return (action[0] if single else action), (applied, inner)

    def __repr__(self) -> str:
        return f"ForceLowPass({self.policy!r}, cutoff_hz={self.cutoff_hz:g})"

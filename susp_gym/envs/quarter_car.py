"""``QuarterCarActive-v0``: active suspension of the nonlinear quarter car."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from susp_gym import core
from susp_gym.envs.config import DEFAULT_KF_P0, ControllerInterface, EnvConfig
from susp_gym.envs.episode import (
    NOISE_BLOCK,
    RoadPreview,
    draw_episode,
    numeric_action,
    observation_high,
    sanitize_diverged,
    sanitize_physics,
)

# Indices read at every step, bound once (an attribute lookup costs as much as the read).
_K = core.S.k
_STATUS, _REWARD, _ROAD, _BODY_ACC = core.O.status, core.O.reward, core.O.road, core.O.body_acc
_FORCE, _RSD, _RTF, _ACCELEROMETER = core.O.force, core.O.rsd, core.O.rtf, core.O.accelerometer


class QuarterCarActiveEnv(ControllerInterface, gym.Env):
    """
    ## Description

    Active suspension of the nonlinear quarter car of Chen, Han, Luo and Guo,
    "Investigation of sliding mode control for nonlinear suspension systems with
    state estimation", Mechanics & Industry 21, 611 (2020). A body (sprung mass
    ``m_s``) rides on a wheel (unsprung mass ``m_u``) through a cubic spring and a
    nonlinear damper; the wheel rides on the road through a linear tire spring
    (eq. 1-3, Table 1). An actuator between body and wheel applies the force
    ``u``. By default the car drives over the paper's road (eq. 25): a 0.1 m bump
    peaking at 5 s and a 0.1 m pothole at 10 s, on a small periodic disturbance.
    Other roads (``road``): ISO 8608 random roads of class A to H at ``speed``, a
    single cosine bump or pothole, a sine, or a road given by the user; see
    :mod:`susp_gym.road` and ``docs/ROADS_AND_COMFORT.md``. For training,
    ``road="mix"`` draws a new road at every reset (an ISO 8608 class A-D at a
    random speed, with random bumps and potholes; ``docs/ROADS_AND_COMFORT.md``,
    "Training distribution").

    Two noisy sensors measure the suspension deflection ``z_s - z_u`` and the
    relative velocity ``z_s' - z_u'`` (eq. 17). A Kalman filter on the
    state-dependent model (eq. 18-20), with the force and the road as known
    inputs as in the paper, turns them into the state estimate the agent sees.
    With ``filter="road_free"`` the filter needs no road: it estimates the
    relative state ``[z_s - z_u, z_s', z_u - z_r, z_u']`` with the road velocity
    as process noise (docs/ROBUSTNESS.md). ``filter="road_preview"`` is the
    road-free filter told the road velocity over each period, as fitted to the
    first 0.1 s of the road preview (it needs ``preview_seconds > 0``;
    docs/CONTROL.md). An optional body accelerometer
    (``accelerometer_std``) adds a third channel to either filter.

    The goal is ride comfort (small body acceleration) without using up the
    suspension travel or unloading the tire.

    Each step holds the force for one control period ``dt`` (10 ms by default)
    and integrates the plant with RK4 sub-steps of at most ``physics_dt`` (1 ms);
    the road is evaluated at every sub-step.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``, the force as a fraction of ``max_force``.
    Actions outside [-1, 1] are clipped; a NaN or infinite action raises ``ValueError``.
    The actuator is ideal by default (the commanded force acts at once); with
    ``actuator_bandwidth`` (first-order lag, -3 dB at that frequency) and/or
    ``actuator_rate_limit`` the force follows the command, resolved at every
    physics step; ``info["force"]`` is then the actuator's force at the end of
    the step. The filter knows the command only.

    | Num | Action                        | Min | Max | Unit                  |
    |-----|-------------------------------|-----|-----|-----------------------|
    | 0   | actuator force u / max_force  | -1  | 1   | - (u in N, + lifts body) |

    ## Observation Space

    ``Box(-high, high, (4,), float32)``: the Kalman estimate ``x_hat``, with
    ``high = [1, 10, 1, 10]``. Displacements are from static equilibrium.

    | Num | Observation                       | Min | Max | Unit |
    |-----|-----------------------------------|-----|-----|------|
    | 0   | body displacement z_s (estimate)  | -1  | 1   | m    |
    | 1   | body velocity z_s' (estimate)     | -10 | 10  | m/s  |
    | 2   | wheel displacement z_u (estimate) | -1  | 1   | m    |
    | 3   | wheel velocity z_u' (estimate)    | -10 | 10  | m/s  |

    With ``filter="road_free"`` or ``"road_preview"`` the same box holds the
    relative estimate (``env.unwrapped.filter_mode`` says which; ``filter``, which filter):

    | Num | Observation                                  | Min | Max | Unit |
    |-----|----------------------------------------------|-----|-----|------|
    | 0   | suspension deflection z_s - z_u (estimate)   | -1  | 1   | m    |
    | 1   | body velocity z_s' (estimate)                | -10 | 10  | m/s  |
    | 2   | tire deflection z_u - z_r (estimate)         | -1  | 1   | m    |
    | 3   | wheel velocity z_u' (estimate)               | -10 | 10  | m/s  |

    With a road preview (``preview_seconds`` > 0) the box is ``(4 + n,)``,
    ``n = env.unwrapped.preview_steps``: the four entries above, unchanged, then
    the road ahead as a road scanner would see it,

    | Num   | Observation                                        | Min | Max | Unit |
    |-------|----------------------------------------------------|-----|-----|------|
    | 3 + k | p_k = z_r(t + k dt) - z_r(t) + noise, k = 1 .. n   | -1  | 1   | m    |

    where ``t`` is the time of the observation (0 after ``reset``, the new time
    after a step) and the noise is Gaussian, independent per sample, of std
    ``preview_std`` (m; none with ``noise=False``). ``n`` is
    ``preview_seconds / dt`` rounded to the nearest whole number (halves up),
    and ``env.unwrapped.preview_seconds`` is ``n dt``. Past the end of the
    episode the road is held at its last height (as a user road is held past
    its last sample). The preview is taken from the road samples the plant
    drives on, so with ``preview_std=0`` it is exact; values beyond +-1 m are
    clipped to the box. Its noise has a stream of its own (from ``np_random``'s
    bit generator, jumped ahead): with the same seed, turning the preview on
    changes no other number.

    ## Rewards

    ``r = 1 - min(cost, 2)`` with

    ``cost = (z_s''/0.5)^2 + (RTF/0.25)^2 + 0.01 (u/max_force)^2 + 5 [b(|RSD|) + b(|RTF|)]``,
    ``b(z) = max(0, (z - 0.7) / 0.3)^2``,

    where ``RSD = (z_s - z_u)/x_r`` and ``RTF = K_t (z_u - z_r)/((m_s + m_u) g)``
    (eq. 23-24). The barrier ``b`` grows as |RSD| or |RTF| approach 1; with
    its weight 5 it alone reaches the cap at 89 % of a limit. The
    weights can be changed with ``reward_weights``; see :mod:`susp_gym.reward`.
    With ``reward_reference="passive"`` the comfort term is ``w_acc (z_s''/a_p)^2``
    instead, ``a_p`` the passive car's RMS body acceleration on the episode's
    own road and car (no process noise; computed at reset): every road then
    weighs alike, as in the robustness suite's ratio, and the passive car's
    mean comfort cost per step, before the cap, is about ``w_acc`` on any road
    it completes. On a road where the passive car uses up its travel the unit
    stays 0.5 m/s^2 (the suite's ratio leaves such episodes out).
    The reward is for training; policies are scored by :mod:`susp_gym.metrics`.

    ## Starting State

    At rest at static equilibrium, ``x(0) = 0`` as in the paper; the filter
    starts at ``x_hat(0) = 0`` with a small covariance. Randomness comes only from
    the sensor (and optional process) noise, drawn from ``np_random``, and, with
    ``randomize``, from the plant's parameters, drawn at reset from ``np_random``
    and reported in ``info["params"]``. The filter and ``nominal_params`` stay
    on the nominal model: randomisation is a model mismatch.

    ## Episode End

    - Termination: the suspension travel is used up (|RSD| >= 1 at any physics
      step, if ``terminate_on_travel``; ``info["travel_exceeded"]``), the wheel
      unloads (RTF >= 1 at any physics step, if ``terminate_on_tire_lift``, off
      by default; ``info["tire_lifted"]``: beyond it the tire model, a spring that
      can pull the wheel down, no longer describes the car), or the state or
      estimate is non-finite or leaves the observation bounds
      (``info["diverged"]``). The observation stays finite and inside its bounds.
    - Truncation: at the end of the road, ``episode_seconds`` (15 s, 1500 steps
      by default), also enforced by the registered ``TimeLimit`` of 1500 steps.
      An episode longer than 1500 steps (a shorter ``dt``, a longer road) needs
      ``gym.make(..., max_episode_steps=susp_gym.episode_steps(**kwargs))``,
      or the ``TimeLimit`` cuts it at 1500 steps. Each road
      knows its length (a bump at 20 m/s: 5.25 s); ``episode_seconds`` sets the
      length of a paper, ISO or sine road. An ISO road draws a new realisation
      from ``np_random`` at every reset unless ``road_options={"seed": ...}``.

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns a 240 x 320 RGB frame of
    the car (body, spring, damper, wheel) over one second of road either side,
    displacements magnified 400 px/m, and a bar for the actuator force. Drawn
    with numpy alone (:mod:`susp_gym.rendering`).

    ## Information

    Every step's ``info`` holds: ``"state"`` (true x, m and m/s), ``"road"``
    (z_r, m), ``"body_acc"`` (z_s'', m/s^2), ``"force"`` (applied u, N),
    ``"rsd"``, ``"rtf"``, ``"measurement"`` (y: m, m/s), ``"diverged"``,
    ``"travel_exceeded"`` and ``"tire_lifted"`` (the episode's end, above),
    ``"accelerometer"`` (m/s^2) when it is on, and
    ``"physics"``: an ``(n_sub, 3)`` array of the body acceleration, RSD and RTF
    at the end of every physics sub-step of the period (columns
    ``susp_gym.plant.F``), on which the scores and the travel limit are taken.
    ``reset`` returns ``"state"``, ``"road"`` and ``"params"`` (the plant's
    parameters for the episode), and with ``road="mix"`` ``"road_draw"``, what the
    road drew (``class``, ``speed``, ``events``). With the preview on, ``reset`` and ``step``
    also return ``"preview"``: the ``n`` preview values of the observation, float64.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import susp_gym
    >>> env = gym.make("QuarterCarActive-v0", noise=True, max_force=3000.0, dt=0.01)
    >>> env
    <TimeLimit<OrderEnforcing<PassiveEnvChecker<QuarterCarActiveEnv<QuarterCarActive-v0>>>>>

    ```

    | Argument              | Default              | Meaning                                                        |
    |-----------------------|----------------------|----------------------------------------------------------------|
    | `noise`               | `True`               | `False` turns sensor and process noise off: a deterministic run |
    | `max_force`           | `3000.0`             | force at action 1, N                                           |
    | `dt`                  | `0.01`               | control period, s                                              |
    | `physics_dt`          | `0.001`              | largest RK4 step, s; the step used divides `dt`                |
    | `episode_seconds`     | `None` (road's, 15)  | episode length, s                                              |
    | `damper`              | `None` (`"printed"`) | `"printed"` (`B_sn v^2`, eq. 2) or `"odd"` (`B_sn v|v|`)       |
    | `params`              | Table 1              | the plant's `QuarterCarParams`                                 |
    | `nominal_params`      | `params`             | the filter's (and controllers') model of the car               |
    | `randomize`           | `False`              | `True`: draw the plant's parameters at every reset (m_s +/-20 %, |
    |                       |                      | k_s, k_sn, b_s, b_sn +/-15 % around `params`); or a dict        |
    |                       |                      | `{name: half-width or (low, high)}`, see `susp_gym.randomization` |
    | `road`                | `"paper"`            | `"paper"`, `"iso8608-A"` .. `"iso8608-H"`, `"bump"`, `"pothole"`, |
    |                       |                      | `"sine"`, `"mix"` (training: a new road per reset);            |
    |                       |                      | an (n, 2) array of (time s, height m) or a 1-D array           |
    |                       |                      | with `road_options={"dt": s}`; a CSV path (time, height);      |
    |                       |                      | or a `susp_gym.road.Road`. Arrays and CSVs: linear interpolation |
    | `speed`               | `20.0`               | driving speed, m/s (ISO roads, bump, pothole; <= 60)            |
    | `road_options`        | `None`               | dict for the named road: ISO `seed` (fix the realisation),     |
    |                       |                      | `method` (`"sinusoids"`, `"filtered_noise"`), `n_min`, `n_max`, |
    |                       |                      | `dx`, `fade_in` (s, 1.0); bump/pothole `height` (m, 0.1),       |
    |                       |                      | `length` (m, 5), `start` (s, 1), `duration`; sine `amplitude`   |
    |                       |                      | (m, 0.01), `frequency` (Hz, 1)                                 |
    | `sensor_std`          | `(2e-3, 2e-2)`       | sensor noise std: deflection (m), relative velocity (m/s)      |
    | `process_std`         | `(0, 0)`             | process-noise accelerations on body and wheel, m/s^2           |
    | `kf_q`, `kf_r`        | derived              | filter covariance diagonals (Q: 4, R: 2)                       |
    | `filter`              | `"known_road"`       | `"known_road"` (eq. 18, the paper's), `"road_free"` (relative  |
    |                       |                      | coordinates, no road knowledge) or `"road_preview"` (relative  |
    |                       |                      | coordinates, the road velocity from the preview); see          |
    |                       |                      | Observation Space                                              |
    | `road_velocity_std`   | `0.3`; derived       | road-free filter: scale of the unknown road velocity, m/s;     |
    |                       |                      | road-preview filter: std of its error, from `preview_std`      |
    |                       |                      | (0.106 at the defaults)                                        |
    | `accelerometer_std`   | `None` (off)         | body accelerometer noise std, m/s^2; feeds the filter          |
    | `actuator_bandwidth`  | `None` (ideal)       | first-order actuator lag, -3 dB frequency in Hz                |
    | `actuator_rate_limit` | `None` (none)        | largest rate of change of the actuator force, N/s              |
    | `terminate_on_travel` | `True`               | end the episode when |RSD| >= 1                                |
    | `terminate_on_tire_lift` | `False`           | end the episode when RTF >= 1, the wheel unloading (training)  |
    | `reward_weights`      | see Rewards          | dict with keys `acc`, `rtf`, `force`, `limit`                  |
    | `reward_reference`    | `None`               | `"passive"`: the comfort term in units of the passive car's    |
    |                       |                      | RMS on the episode's road and car; see Rewards                 |
    | `preview_seconds`     | `0.0` (off)          | road preview horizon, s (<= 10), rounded to whole `dt`s; see   |
    |                       |                      | Observation Space                                              |
    | `preview_std`         | `0.002`              | preview noise std per sample, m (a default chosen for the      |
    |                       |                      | benchmark: a few mm, as from a road scanner)                   |

    An unknown or invalid argument raises ``ValueError`` naming it.

    Many cars at once: ``gym.make_vec("QuarterCarActive-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` returns the native batched env
    (:class:`~susp_gym.envs.quarter_car_vector.QuarterCarVectorEnv`, same kernel,
    car ``i`` equal to this env seeded ``seed + i``); for stable-baselines3,
    :func:`susp_gym.sb3.make_sb3_vec_env`. Speeds: ``docs/PERFORMANCE.md``.

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.config = EnvConfig.from_kwargs(kwargs)
        cfg = self.config
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.dt)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = observation_high(cfg.preview_steps)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._preview = RoadPreview(cfg, 1) if cfg.preview_steps else None
        self._car = np.zeros(1, dtype=np.int64)  # the preview's index of this env's one car
        # The one car in two arrays for core.step_one (the batched env's step_block on a
        # batch of one); the names below are views of them (_bind).
        self._one, self._one_i = core.one_car_arrays(cfg.n_sub, NOISE_BLOCK, cfg.n_noise)
        self._bind()
        self._cfg[:] = cfg.vector()
        self._accelerometer = cfg.accelerometer_std is not None
        self._fixed_road = cfg.fixed_road()
        self._road = self._fixed_road
        self._roads = None if self._road is None else self._road.reshape(1, -1)
        self._p0 = np.array(DEFAULT_KF_P0)
        self._zeros = np.zeros(4)
        self._n_steps = cfg.n_steps
        self._ready = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        if self._preview is not None:
            self._preview.restart(self._car, [self.np_random])  # before the draws, as the batched env
        # Model mismatch: a new truth for the plant; the nominal block of the config never changes.
        self._road, self._true_params = draw_episode(self.config, self.np_random, self._fixed_road)
        self.config.pack_episode(self._cfg, self._road, self._true_params)
        self._roads = self._road.reshape(1, -1)
        core.reset_kernel(self._st, self._zeros, self._zeros, self._p0)
        self._noise_j[0] = NOISE_BLOCK
        self._ready = True
        obs = self._st[core.S.xhat : core.S.xhat + 4].astype(np.float32)
        info = {
            "state": self._st[core.S.x : core.S.x + 4].copy(),
            "road": float(self._road[0]),
            "params": self._true_params,
        }
        road_draw = self.config.road.draw_info()  # the road just drawn (a distribution of roads: "mix")
        if road_draw is not None:
            info["road_draw"] = road_draw
        if self._preview is not None:
            obs = self._observe_preview(obs, info)
        return obs, info

    def _observe_preview(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        # The preview at the observation's time (the control steps taken), into obs and info.
        preview = self._preview
        preview.update(self._car, self._st2, self._roads, self._road_index)
        info["preview"] = preview.values[0].copy()
        return preview.observe(obs, 0)

    def _bind(self) -> None:
        # The names the env reads and writes, as views of the one car's arrays.
        v = core.one_car_views(self._one, self._one_i, self.config.n_sub)
        self._st2, self._road_index = v["st"], v["road_index"]
        self._st, self._cfg, self._out = v["st"][0], v["cfg"][0], v["out"][0]
        self._noise, self._noise_j, self._action, self._fine = v["noise"], v["noise_j"], v["action"], v["fine"][0]
        self._x = self._st[core.S.x : core.S.x + 4]
        self._xhat = self._st[core.S.xhat : core.S.xhat + 4]
        self._y = self._out[core.O.measurement : core.O.measurement + 2]

    def __setstate__(self, state: dict[str, Any]) -> None:
        # Pickle copies each array on its own: make the names views of the one car's arrays again.
        self.__dict__.update(state)
        self._bind()
        self._roads = None if self._road is None else self._road.reshape(1, -1)

    def render(self) -> np.ndarray | None:
        """An RGB frame of the car (``render_mode="rgb_array"``), displacements magnified 400 px/m."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._road is None:
            raise RuntimeError("call reset() before render()")
        from susp_gym.rendering import render_frame

        t = self._st[core.S.k] * self.dt
        grid = self.config.road_grid()
        return render_frame(
            self._st[core.S.x : core.S.x + 4], t, grid, self._road, self._out[core.O.force] / self.max_force
        )

    def _refill_noise(self) -> None:
        if self.config.noise:
            # In place: the same numbers as standard_normal((NOISE_BLOCK, n_noise)).
            self.np_random.standard_normal(out=self._noise[0])
        self._noise_j[0] = 0

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
            a = action[0]
        else:
            arr = numeric_action(action)
            if arr.size != 1:
                raise ValueError(f"action must hold exactly one value, got shape {arr.shape}")
            a = arr.reshape(-1)[0]
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        if not math.isfinite(a):  # refused before the noise block is refilled or the kernel takes a row
            raise ValueError(f"action must be finite, got {action!r}")
        if self._noise_j[0] >= NOISE_BLOCK:
            self._refill_noise()
        self._action[0] = a
        core.step_one(self._one, self._one_i, self._roads)
        v = self._out.tolist()
        status = v[_STATUS]
        if status >= core.STATUS_PAST_END:
            if status == core.STATUS_BAD_ACTION:
                raise ValueError(f"action must be finite, got {action!r}")
            raise RuntimeError("the episode is over (end of road); call reset()")
        obs = self._xhat.astype(np.float32)
        state = self._x.copy()
        diverged = status == core.STATUS_DIVERGED
        travel = status == core.STATUS_TRAVEL
        tire = status == core.STATUS_TIRE
        terminated = diverged or travel or tire
        if diverged:
            obs, state, out = sanitize_diverged(obs, state, self._out)
            v = out.tolist()
            physics = sanitize_physics(self._fine)
        else:
            physics = self._fine.copy()  # the user may keep info; the kernel reuses _fine
        if terminated:
            self._ready = False
        truncated = self._st.item(_K) >= self._n_steps and not terminated
        info = {
            "state": state,
            "road": v[_ROAD],
            "body_acc": v[_BODY_ACC],
            "force": v[_FORCE],
            "rsd": v[_RSD],
            "rtf": v[_RTF],
            "measurement": self._y.copy(),
        }
        if self._accelerometer:
            info["accelerometer"] = v[_ACCELEROMETER]
        info["diverged"] = diverged
        info["travel_exceeded"] = travel
        info["tire_lifted"] = tire
        info["physics"] = physics
        if self._preview is not None:
            obs = self._observe_preview(obs, info)
        return obs, v[_REWARD], terminated, truncated, info

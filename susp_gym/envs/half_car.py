"""``HalfCarActive-v0``: active suspension of the nonlinear half car, single and natively batched.

Both envs run the same :class:`HalfCarBatch` (a batch of one car for the single
env), whose step is one numba kernel built from the model's declaration
(:mod:`susp_gym.models.kernels`): the generic RK4, the sensors, the Kalman
filter and the limits, for any :class:`~susp_gym.models.base.VehicleModel` with
one actuator, one body acceleration and one (RSD, RTF) pair per corner.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from susp_gym.core import STATUS_BAD_ACTION, STATUS_DIVERGED, STATUS_OK, STATUS_PAST_END, STATUS_TRAVEL
from susp_gym.envs.config import (
    DEFAULT_DT,
    DEFAULT_KF_P0,
    DEFAULT_KF_Q_FLOOR,
    DEFAULT_MAX_FORCE,
    DEFAULT_PHYSICS_DT,
    FILTER_MODES,
    OBS_BOUND_POS,
    OBS_BOUND_VEL,
    ControllerInterface,
    EnvConfig,
    _vector,
)
from susp_gym.envs.episode import car_generators, check_vector_options
from susp_gym.kalman import DEFAULT_ROAD_FREE_Q_FLOOR, DEFAULT_ROAD_VELOCITY_STD
from susp_gym.models.base import VehicleModel
from susp_gym.models.half_car import HALF_CAR, HalfCarParams, heave_pitch
from susp_gym.models.kernels import compile_model, kf_cycle, road_velocity_q
from susp_gym.reward import reward
from susp_gym.road import DEFAULT_SPEED
from susp_gym.sensors import DEFAULT_SENSOR_STD

HALF_CAR_FILTER_MODES = tuple(m for m in FILTER_MODES if m != "road_preview")  # no preview on the half car
NOISE_BLOCK = 256  # steps of noise drawn from a car's generator at once
_BIG = 1e300  # diverged scalars are clipped here: finite, and still obviously absurd
_FLOAT_MAX = np.finfo(np.float64).max
# Divergence bounds and observation box by the unit of each state.
_BOUNDS = {"m": OBS_BOUND_POS, "m/s": OBS_BOUND_VEL, "rad": OBS_BOUND_POS, "rad/s": OBS_BOUND_VEL}


def state_bounds(model: VehicleModel) -> np.ndarray:
    """The observation box's half-widths (and divergence bounds) of a model's states, by their units."""
    return np.array([_BOUNDS[s.unit] for s in model.states])


def _per_corner(name: str, value: Any, unit: str, allow_zero: bool) -> np.ndarray:
    # One number, one per quantity (applied at both corners), or one per quantity and corner in the model's order.
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size == 2:
        arr = np.repeat(arr, 2) if name == "process_std" else np.tile(arr, 2)
    return _vector(name, arr, 4, unit, allow_zero=allow_zero)


@dataclass
class HalfCarConfig:
    """All options of ``HalfCarActive-v0`` (see the env docstring for their meaning)."""

    noise: bool = True
    max_force: float = DEFAULT_MAX_FORCE
    dt: float = DEFAULT_DT
    physics_dt: float = DEFAULT_PHYSICS_DT
    episode_seconds: float | None = None
    damper: str | None = None
    params: HalfCarParams = field(default_factory=HalfCarParams)
    nominal_params: HalfCarParams | None = None
    road: Any = "paper"
    speed: float = DEFAULT_SPEED
    road_options: dict[str, Any] | None = None
    sensor_std: Any = DEFAULT_SENSOR_STD
    process_std: Any = (0.0, 0.0)
    kf_q: Any = None
    kf_r: Any = None
    filter: str = "known_road"
    road_velocity_std: float = DEFAULT_ROAD_VELOCITY_STD
    terminate_on_travel: bool = True
    reward_weights: dict[str, float] | None = None

    # Timing and road sampling are the quarter car's (they read dt, physics_dt, episode_seconds and road only).
    n_sub = EnvConfig.n_sub
    h = EnvConfig.h
    duration = EnvConfig.duration
    n_steps = EnvConfig.n_steps
    road_grid = EnvConfig.road_grid
    road_samples = EnvConfig.road_samples
    sample_road = EnvConfig.sample_road
    # No road preview on the half car (yet): ControllerInterface reads these.
    preview_steps = 0
    preview_seconds = 0.0

    def __post_init__(self) -> None:
        # The options the quarter car has too are checked by its EnvConfig, with the same errors (the filter
        # here: EnvConfig would design the quarter car's road-free Q).
        if self.filter not in HALF_CAR_FILTER_MODES:
            why = " (the half car has no road preview for 'road_preview')" if self.filter == "road_preview" else ""
            raise ValueError(f"filter must be one of {list(HALF_CAR_FILTER_MODES)}{why}, got {self.filter!r}")
        shared = ("noise", "max_force", "dt", "physics_dt", "episode_seconds", "road", "speed", "road_options",
                  "road_velocity_std", "terminate_on_travel", "reward_weights")  # fmt: skip
        checked = EnvConfig(**{name: getattr(self, name) for name in shared}, damper=self.damper)
        for name in shared:
            setattr(self, name, getattr(checked, name))
        self.reward_weights_array = checked.reward_weights_array
        for name in ("params", "nominal_params"):
            value = getattr(self, name)
            if not isinstance(value, HalfCarParams) and not (name == "nominal_params" and value is None):
                raise ValueError(f"{name} must be a susp_gym.models.half_car.HalfCarParams, got {type(value).__name__}")
        if self.damper is not None:
            self.params = self.params.replace(damper=self.damper)
            if self.nominal_params is not None:
                self.nominal_params = self.nominal_params.replace(damper=self.damper)
        if self.nominal_params is None:
            self.nominal_params = self.params
        self.sensor_std = _per_corner("sensor_std", self.sensor_std, "m and m/s", allow_zero=False)
        self.process_std = _per_corner("process_std", self.process_std, "m/s^2", allow_zero=True)
        self.kf_r = self.sensor_std**2 if self.kf_r is None else self.kf_r
        self.kf_r = _per_corner("kf_r", self.kf_r, "m^2 and (m/s)^2", allow_zero=False)
        if self.kf_q is None:
            self.kf_q = self._default_q()
        self.kf_q = _vector("kf_q", self.kf_q, HALF_CAR.n_states, "state units squared")

    def _default_q(self) -> np.ndarray:
        # Per corner as the quarter car's EnvConfig: the model-error floor plus the process noise held over dt.
        dt = self.dt
        s_body, s_wheel = self.process_std[:2], self.process_std[2:]
        blocks = []
        for s_b, s_w in zip(s_body, s_wheel, strict=True):
            disp = (s_b**2 + s_w**2 if self.filter == "road_free" else s_b**2) * (dt * dt / 2) ** 2
            held = np.array([disp, (s_b * dt) ** 2, (s_w * dt * dt / 2) ** 2, (s_w * dt) ** 2])
            floor = DEFAULT_ROAD_FREE_Q_FLOOR if self.filter == "road_free" else DEFAULT_KF_Q_FLOOR
            blocks.append(np.array(floor) + held)
        q = np.concatenate(blocks)
        if self.filter == "road_free":
            q = q + road_velocity_q(HALF_CAR, self.nominal_params, dt, self.road_velocity_std)
        return q

    @property
    def wheelbase_delay(self) -> float:
        """Time from the front wheel to the rear wheel over the same point of the road, s.

        At the road's own speed when it has one (a ``Road`` object, or ``road="mix"``, which draws it).
        """
        return self.params.wheelbase / getattr(self.road, "speed", self.speed)

    def sample_roads(self, rng: np.random.Generator) -> np.ndarray:
        """The episode's road under the front and the rear wheel, (2, road_samples), every ``h / 2`` s.

        The rear wheel sees ``height(t - wheelbase / speed)``; before it reaches the start of
        the road, the road's height at its start.
        """
        front = self.sample_road(rng)
        t = np.maximum(self.road_grid() - self.wheelbase_delay, 0.0)
        rear = np.asarray(self.road.height(t), dtype=np.float64)
        if not np.all(np.isfinite(rear)):
            raise ValueError(f"road {self.road!r} returned non-finite heights")
        return np.stack([front, rear])

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> HalfCarConfig:
        """Build from ``gym.make`` keyword arguments; an unknown name raises ``ValueError``."""
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - allowed)
        if unknown:
            raise ValueError(f"unknown keyword argument(s) {unknown}; allowed: {sorted(allowed)}")
        return cls(**kwargs)


def _build_step(model: VehicleModel) -> Any:
    # The batched step kernel of a model with one actuator, acceleration and (RSD, RTF) pair per corner.
    kern = compile_model(model)
    n, m, nr, nw, ns = model.n_states, len(model.inputs), len(model.roads), len(model.noises), len(model.sensors)
    na, nl = len(model.accelerations), len(model.limits)
    if not (na == m and nl == 2 * m):
        raise ValueError(f"{model.name}: the env needs one acceleration and two limits per actuator")
    integrate, secant, relative = kern.integrate_period, kern.secant_model, kern.relative_model
    measure, limits = kern.measure, kern.limits

    @njit(error_model="numpy")
    def out_of_bounds(x, bounds):
        for j in range(n):  # noqa: SIM110 (numba has no any() over a generator)
            if not abs(x[j]) <= bounds[j]:  # NaN too
                return True
        return False

    @njit(error_model="numpy")
    def step(
        x, xhat, cov, steps, p_true, p_nom, roads, road_index, noise, noise_j, actions, active,
        n_sub, h, dt, max_force, sensor_std, process_std, q, r, hm, t, t_inv, bounds, road_free, travel, weights,
        out_acc, out_lim, out_y, out_force, out_road, out_reward, out_status,
    ):  # fmt: skip
        a = np.empty(m)
        u = np.empty(m)
        w = np.empty(nw)
        v = np.empty(m + nr)
        r_end = np.empty(nr)
        for i in range(x.shape[0]):
            if not active[i]:
                continue
            jn = noise_j[i]
            noise_j[i] = jn + 1
            finite = True
            for c in range(m):
                if not np.isfinite(actions[i, c]):
                    finite = False
                a[c] = min(1.0, max(-1.0, actions[i, c]))
                u[c] = a[c] * max_force
            if not finite:
                out_status[i] = STATUS_BAD_ACTION
                continue
            k = steps[i]
            i0 = 2 * n_sub * k
            if i0 + 2 * n_sub >= roads.shape[2]:
                out_status[i] = STATUS_PAST_END
                continue
            road = roads[road_index[i]]
            for c in range(nw):
                w[c] = process_std[c] * noise[i, jn, ns + c]
            acc = out_acc[i]
            integrate(x[i], u, w, road, i0, n_sub, h, p_true[i], acc)
            steps[i] = k + 1
            for c in range(nr):
                r_end[c] = road[c, i0 + 2 * n_sub]
                out_road[i, c] = r_end[c]
            for c in range(m):
                out_force[i, c] = u[c]
            y = out_y[i]
            measure(x[i], y)
            for c in range(ns):
                y[c] += sensor_std[c] * noise[i, jn, c]
            status = STATUS_OK
            finite_acc = True
            for c in range(na):
                finite_acc = finite_acc and np.isfinite(acc[c])
            if out_of_bounds(x[i], bounds) or not finite_acc:
                status = STATUS_DIVERGED
            else:
                # The filter knows the command and, with the known road, the road at the period's start (eq. 18).
                for c in range(m):
                    v[c] = u[c]
                if road_free:
                    am, g = relative(xhat[i], p_nom, t, t_inv)
                    kf_cycle(xhat[i], cov[i], am, g, v[:m].copy(), y, hm, dt, q, r)
                else:
                    for c in range(nr):
                        v[m + c] = road[c, i0]
                    am, g = secant(xhat[i], p_nom)
                    kf_cycle(xhat[i], cov[i], am, g, v, y, hm, dt, q, r)
                if out_of_bounds(xhat[i], bounds):
                    status = STATUS_DIVERGED
            lim = out_lim[i]
            limits(x[i], r_end, p_true[i], lim)
            # Reward: the quarter car's per corner (its body acceleration, RSD, RTF and force), averaged.
            total = 0.0
            exceeded = False
            for c in range(m):
                total += reward(acc[c], lim[c], lim[m + c], a[c], weights)
                exceeded = exceeded or abs(lim[c]) >= 1.0
            out_reward[i] = total / m
            if status == STATUS_OK and travel and exceeded:
                status = STATUS_TRAVEL
            out_status[i] = status

    return step


_STEPS: dict[int, Any] = {}


def _step_kernel(model: VehicleModel) -> Any:
    if id(model) not in _STEPS:
        _STEPS[id(model)] = _build_step(model)
    return _STEPS[id(model)]


class HalfCarBatch:
    """``n`` half cars with their filters, stepped together; the single env is a batch of one.

    Args:
        config: The env's options.
        n: Number of cars.
    """

    model = HALF_CAR

    def __init__(self, config: HalfCarConfig, n: int) -> None:
        model = self.model
        self.config = cfg = config
        self.n = n
        self.n_states = model.n_states
        self.n_inputs = len(model.inputs)
        self._step = _step_kernel(model)
        self.bounds = state_bounds(model)
        self.x = np.zeros((n, model.n_states))
        self.xhat = np.zeros((n, model.n_states))
        self.cov = np.zeros((n, model.n_states, model.n_states))
        self.steps = np.zeros(n, dtype=np.int64)
        self.p_true = np.tile(cfg.params.as_array(), (n, 1))
        self.p_nom = cfg.nominal_params.as_array()
        n_noise = len(model.sensors) + len(model.noises)
        self.noise = np.zeros((n, NOISE_BLOCK, n_noise))
        self.noise_j = np.full(n, NOISE_BLOCK, dtype=np.int64)
        self._fixed = None if cfg.road.is_random else cfg.sample_roads(np.random.default_rng(0))
        if self._fixed is not None:
            self.roads = self._fixed[None]
            self.road_index = np.zeros(n, dtype=np.int64)
        else:
            self.roads = np.zeros((n, len(model.roads), cfg.road_samples))
            self.road_index = np.arange(n, dtype=np.int64)
        t, _ = model.relative_transform()
        self._t, self._t_inv = t, np.linalg.inv(t)
        road_free = cfg.filter == "road_free"
        self._hm = model.output_matrix_relative() if road_free else model.output_matrix()
        self._p0 = np.diag(np.tile(DEFAULT_KF_P0, model.n_states // 4))
        self._sensor_std = cfg.sensor_std if cfg.noise else np.zeros_like(cfg.sensor_std)
        self._process_std = cfg.process_std if cfg.noise else np.zeros_like(cfg.process_std)
        self._weights = tuple(float(v) for v in cfg.reward_weights_array)
        self.acc = np.zeros((n, len(model.accelerations)))
        self.lim = np.zeros((n, len(model.limits)))
        self.y = np.zeros((n, len(model.sensors)))
        self.force = np.zeros((n, self.n_inputs))
        self.road = np.zeros((n, len(model.roads)))
        self.reward = np.zeros(n)
        self.status = np.zeros(n, dtype=np.int64)

    def reset_cars(self, index: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """Start new episodes for the cars ``index`` (at rest, estimate 0), drawing each road from its generator."""
        for i, rng in zip(index, rngs, strict=True):
            if self._fixed is None:
                self.roads[i] = self.config.sample_roads(rng)
            self.x[i] = 0.0
            self.xhat[i] = 0.0
            self.cov[i] = self._p0
            self.steps[i] = 0
            self.noise_j[i] = NOISE_BLOCK
            self.road[i] = self.roads[self.road_index[i], :, 0]

    def step(self, actions: np.ndarray, active: np.ndarray, rngs: Sequence[np.random.Generator]) -> None:
        """Advance the ``active`` cars by one control period; outputs in the arrays of the batch."""
        for i in np.flatnonzero(active & (self.noise_j >= NOISE_BLOCK)):
            if self.config.noise:
                rngs[i].standard_normal(out=self.noise[i])
            self.noise_j[i] = 0
        cfg = self.config
        self._step(
            self.x, self.xhat, self.cov, self.steps, self.p_true, self.p_nom, self.roads, self.road_index,
            self.noise, self.noise_j, np.ascontiguousarray(actions, dtype=np.float64), active,
            cfg.n_sub, cfg.h, cfg.dt, cfg.max_force, self._sensor_std, self._process_std, cfg.kf_q, cfg.kf_r,
            self._hm, self._t, self._t_inv, self.bounds, cfg.filter == "road_free", cfg.terminate_on_travel,
            self._weights, self.acc, self.lim, self.y, self.force, self.road, self.reward, self.status,
        )  # fmt: skip

    def observations(self, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The estimates of the cars ``rows``, clipped into the observation box (NaN as 0), float32."""
        return np.clip(np.nan_to_num(self.xhat[rows]), -self.bounds, self.bounds).astype(np.float32)

    def step_info(self, rows: np.ndarray | slice = slice(None)) -> dict[str, np.ndarray]:
        """The per-car quantities of the last step (finite: a diverged car's are clipped to +-1e300)."""

        def finite(a: np.ndarray) -> np.ndarray:
            return np.clip(np.nan_to_num(a[rows]), -_BIG, _BIG)

        acc = finite(self.acc)
        m = self.n_inputs
        heave, pitch = heave_pitch(acc, self.config.params)
        return {
            "state": np.nan_to_num(self.x[rows], posinf=_FLOAT_MAX, neginf=-_FLOAT_MAX),
            "road": self.road[rows].copy(),
            "body_acc": acc,
            "heave_acc": np.clip(heave, -_BIG, _BIG),
            "pitch_acc": np.clip(pitch, -_BIG, _BIG),
            "force": self.force[rows].copy(),
            "rsd": finite(self.lim)[..., :m],
            "rtf": finite(self.lim)[..., m:],
            "measurement": finite(self.y),
            "diverged": self.status[rows] == STATUS_DIVERGED,
            "travel_exceeded": self.status[rows] == STATUS_TRAVEL,
        }


OBS_HIGH = state_bounds(HALF_CAR).astype(np.float32)


class HalfCarActiveEnv(ControllerInterface, gym.Env):
    """
    ## Description

    Active suspension of a nonlinear half car: a body with heave and pitch on a
    front and a rear wheel (:mod:`susp_gym.models.half_car`), each corner with
    the quarter car's cubic spring, nonlinear damper, linear tire and an
    actuator between body and wheel. Parameters: the half car of Du and Zhang
    (Proc. IMechE D 222, 2008), with Chen et al.'s (2020) nonlinear ratios
    (``docs/MODELS.md``). Both wheels run on the same road, the rear one
    ``wheelbase / speed`` seconds later; the roads are the quarter car's
    (:mod:`susp_gym.road`).

    Four noisy sensors measure the deflection and the relative velocity at each
    corner. A Kalman filter on the state-dependent model (the paper's eq. 15-20,
    derived from the model's declaration) turns them into the estimate the agent
    sees, with the forces and the road heights as known inputs
    (``filter="known_road"``) or, with ``filter="road_free"``, in relative
    coordinates with the road velocities as process noise.

    Each step holds the forces for ``dt`` and integrates with RK4 sub-steps of
    at most ``physics_dt``, the roads sampled at every half step.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the front and the rear force as fractions of
    ``max_force`` (+ lifts the body). Clipped to [-1, 1]; a NaN or infinite action raises ``ValueError``.

    ## Observation Space

    ``Box(-high, high, (8,), float32)``, ``high = [1, 10, 1, 10, 1, 10, 1, 10]``: the
    filter's estimate. Known road (absolute, from static equilibrium):

    | Num | Observation                                            | Unit |
    |-----|--------------------------------------------------------|------|
    | 0   | body height above the front axle z_bf = z + a θ        | m    |
    | 1   | its velocity                                           | m/s  |
    | 2   | front wheel displacement z_uf                          | m    |
    | 3   | front wheel velocity                                   | m/s  |
    | 4   | body height above the rear axle z_br = z - b θ         | m    |
    | 5   | its velocity                                           | m/s  |
    | 6   | rear wheel displacement z_ur                           | m    |
    | 7   | rear wheel velocity                                    | m/s  |

    Road-free: per axle ``[z_b - z_u, z_b', z_u - z_r, z_u']`` (the quarter car's
    relative coordinates), front then rear; ``env.unwrapped.filter_mode`` says which.

    ## Rewards

    The quarter car's reward (:mod:`susp_gym.reward`) at each corner, with that
    corner's body acceleration (the body above the axle), RSD, RTF and force,
    averaged over the two corners: ``r = (r_front + r_rear) / 2``, in [-1, 1].
    Policies are scored by :func:`susp_gym.half_car_evaluation.half_car_metrics`.

    ## Starting State

    At rest at static equilibrium, the filter at 0 with a small covariance.
    Randomness: the sensor (and optional process) noise, and a random road's
    realisation, all from ``np_random``.

    ## Episode End

    - Termination: a suspension's travel is used up (|RSD| >= 1 at either
      corner, if ``terminate_on_travel``), or the state or the estimate is
      non-finite or leaves the observation box (``info["diverged"]``; the
      observation and the info stay finite).
    - Truncation: at the end of the road (15 s, 1500 steps on the paper road),
      also by the registered ``TimeLimit`` of 1500 steps.

    ## Information

    ``step``: ``"state"`` (8), ``"road"`` (front, rear; m), ``"body_acc"``
    (front, rear body points; m/s^2), ``"heave_acc"`` (m/s^2), ``"pitch_acc"``
    (rad/s^2), ``"force"`` (2, N), ``"rsd"`` (2), ``"rtf"`` (2),
    ``"measurement"`` (4), ``"diverged"``, ``"travel_exceeded"``. ``reset``:
    ``"state"``, ``"road"`` and ``"params"``.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import susp_gym
    >>> env = gym.make("HalfCarActive-v0", filter="road_free", speed=15.0)
    >>> env.action_space
    Box(-1.0, 1.0, (2,), float32)

    ```

    | Argument              | Default              | Meaning                                                        |
    |-----------------------|----------------------|----------------------------------------------------------------|
    | `noise`               | `True`               | `False` turns sensor and process noise off                     |
    | `max_force`           | `3000.0`             | force at action 1 at each corner, N                            |
    | `dt`, `physics_dt`    | `0.01`, `0.001`      | control period and largest RK4 step, s                         |
    | `episode_seconds`     | `None` (road's)      | episode length, s                                              |
    | `damper`              | `None` (`"printed"`) | `"printed"` or `"odd"` at both corners                         |
    | `params`              | Du & Zhang (2008)    | the plant's `HalfCarParams`                                    |
    | `nominal_params`      | `params`             | the filter's (and controllers') model                          |
    | `road`, `road_options`| `"paper"`            | as for `QuarterCarActive-v0`                                   |
    | `speed`               | `20.0`               | driving speed, m/s: the roads' and the wheelbase delay's       |
    | `sensor_std`          | `(2e-3, 2e-2)`       | deflection (m), relative velocity (m/s): 2 values for both     |
    |                       |                      | corners or 4 in sensor order                                   |
    | `process_std`         | `(0, 0)`             | body and wheel accelerations, m/s^2: 2 values or 4 in noise    |
    |                       |                      | order (body front, body rear, wheel front, wheel rear)         |
    | `kf_q`, `kf_r`        | derived              | filter covariance diagonals (Q: 8, R: 4)                       |
    | `filter`              | `"known_road"`       | `"known_road"` or `"road_free"`                                |
    | `road_velocity_std`   | `0.3`                | road-free filter: scale of the unknown road velocities, m/s    |
    | `terminate_on_travel` | `True`               | end the episode when |RSD| >= 1 at a corner                    |
    | `reward_weights`      | see Rewards          | dict with keys `acc`, `rtf`, `force`, `limit`                  |

    An unknown or invalid argument raises ``ValueError`` naming it. Many cars at
    once: ``gym.make_vec("HalfCarActive-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` (:class:`HalfCarVectorEnv`; car
    ``i`` equals this env seeded ``seed + i``).

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": [], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.render_mode = render_mode
        self.config = cfg = HalfCarConfig.from_kwargs(kwargs)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.dt)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float32)
        self._batch = HalfCarBatch(cfg, 1)
        self._active = np.ones(1, dtype=bool)
        self._ready = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        self._batch.reset_cars([0], [self.np_random])
        self._ready = True
        info = {"state": self._batch.x[0].copy(), "road": self._batch.road[0].copy(), "params": self.config.params}
        return self._batch.observations(0), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.size != 2:
            raise ValueError(f"action must hold exactly two values (front, rear), got shape {a.shape}")
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        batch = self._batch
        batch.step(a.reshape(1, 2), self._active, [self.np_random])
        status = int(batch.status[0])
        if status == STATUS_BAD_ACTION:
            raise ValueError(f"action must be finite, got {action!r}")
        if status == STATUS_PAST_END:
            raise RuntimeError("the episode is over (end of road); call reset()")
        terminated = status in (STATUS_DIVERGED, STATUS_TRAVEL)
        truncated = bool(batch.steps[0] >= self.config.n_steps) and not terminated
        if terminated:
            self._ready = False
        info = batch.step_info(0)
        info["diverged"], info["travel_exceeded"] = bool(info["diverged"]), bool(info["travel_exceeded"])
        info["heave_acc"], info["pitch_acc"] = float(info["heave_acc"]), float(info["pitch_acc"])
        return batch.observations(0), float(np.clip(batch.reward[0], -1.0, 1.0)), terminated, truncated, info


class HalfCarVectorEnv(ControllerInterface, VectorEnv):
    """
    ## Description

    ``num_envs`` copies of :class:`HalfCarActiveEnv` stepped by one kernel call
    (the same :class:`HalfCarBatch`). Car ``i`` of a batch seeded ``s``
    reproduces a single env seeded ``s + i`` step for step.

    ## Action Space

    ``Box(-1, 1, (num_envs, 2), float32)``.

    ## Observation Space

    ``Box(-high, high, (num_envs, 8), float32)``, as in the single env.

    ## Rewards

    As in the single env, ``(num_envs,)``.

    ## Starting State

    As in the single env; each car draws from its own generator, seeded by :meth:`reset`.

    ## Episode End

    Per car, as in the single env, or after ``max_episode_steps``. Autoreset
    is ``AutoresetMode.NEXT_STEP``: the step after a car's episode ended resets
    it, ignores its action and returns its first observation with reward 0.

    ## Information

    Arrays over the cars with their masks ``_k``: the single env's keys.

    ## Arguments

    ``num_envs``, ``max_episode_steps`` and every keyword argument of the single env.

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": [], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        check_vector_options(num_envs, max_episode_steps, render_mode)
        self.render_mode = render_mode
        self.num_envs = n = int(num_envs)
        self.config = cfg = HalfCarConfig.from_kwargs(kwargs)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.dt)}
        self.max_episode_steps = cfg.n_steps if max_episode_steps is None else min(cfg.n_steps, int(max_episode_steps))
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._batch = HalfCarBatch(cfg, n)
        self._rngs: list[np.random.Generator] | None = None
        self._prev_done = np.zeros(n, dtype=bool)

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every car; ``seed``: ``None``, an int ``s`` (car ``i`` gets ``s + i``) or one per car."""
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        n = self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        self._rngs = car_generators(self._rngs, seed, n)
        self._batch.reset_cars(range(n), self._rngs)
        self._prev_done[:] = False
        every = np.ones(n, dtype=bool)
        params = np.full(n, None, dtype=object)
        params[:] = [self.config.params] * n
        info = {
            "state": self._batch.x.copy(),
            "_state": every,
            "road": self._batch.road.copy(),
            "_road": every,
            "params": params,
            "_params": every.copy(),
        }
        return self._batch.observations(), info

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._rngs is None:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        a = np.asarray(actions, dtype=np.float64)
        if a.size != 2 * n or a.ndim != 2:
            raise ValueError(f"actions must have shape ({n}, 2), got {np.shape(actions)}")
        reset_mask = self._prev_done
        active = ~reset_mask
        bad = np.flatnonzero(active & ~np.isfinite(a).all(axis=1))
        if bad.size:
            raise ValueError(f"actions must be finite, got {a[bad[:5]].tolist()} for car(s) {bad[:5].tolist()}")
        batch = self._batch
        reset_index = np.flatnonzero(reset_mask)
        if reset_index.size:
            batch.reset_cars(reset_index, [self._rngs[i] for i in reset_index])
        batch.step(a, active, self._rngs)
        status = np.where(active, batch.status, STATUS_OK)
        if (status >= STATUS_PAST_END).any():
            raise RuntimeError("a car drove past the end of its road; call reset()")
        terminated = active & ((status == STATUS_DIVERGED) | (status == STATUS_TRAVEL))
        truncated = active & (batch.steps >= self.max_episode_steps) & ~terminated
        rewards = np.where(active, np.clip(batch.reward, -1.0, 1.0), 0.0)
        self._prev_done = terminated | truncated
        info: dict[str, Any] = {}
        every = np.ones(n, dtype=bool)
        for key, value in batch.step_info().items():
            if key in ("diverged", "travel_exceeded"):
                value = value & active
            info[key] = value
            info["_" + key] = every if key in ("state", "road") else active
        if reset_index.size:
            params = np.full(n, None, dtype=object)
            for i in reset_index:
                params[i] = self.config.params
            info["params"] = params
            info["_params"] = reset_mask.copy()
        return batch.observations(), rewards, terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        self.closed = True

    def __repr__(self) -> str:
        name = self.spec.id if self.spec is not None else type(self).__name__
        return f"HalfCarVectorEnv({name}, num_envs={self.num_envs})"

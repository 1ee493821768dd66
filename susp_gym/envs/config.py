"""Validated environment options, shared by the single and the batched env.

:class:`EnvConfig` turns the keyword arguments of ``gym.make`` into the packed
configuration vector of :mod:`susp_gym.core`, the road object and the episode
length. Every option is checked here, once, with an error that names it and says
what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from susp_gym import core
from susp_gym.kalman import DEFAULT_ROAD_FREE_Q_FLOOR, DEFAULT_ROAD_VELOCITY_STD, preview_rate_std, road_free_q
from susp_gym.params import DAMPER_FORMS, QuarterCarParams
from susp_gym.plant import N_PARAMS, passive_rms_acc
from susp_gym.randomization import parse_ranges, sample_params
from susp_gym.reward import A_REF, REWARD_REFERENCES, WEIGHT_ORDER, weights_array
from susp_gym.road import DEFAULT_SPEED, MixRoad, build_road
from susp_gym.sensors import DEFAULT_SENSOR_STD
from susp_gym.validation import check_nonnegative, check_positive

DEFAULT_DT = 0.01  # s: 100 Hz control, about 9 samples per wheel-hop period (11.4 Hz)
DEFAULT_PHYSICS_DT = 0.001  # s: 1 kHz RK4, 88 steps per wheel-hop period (11.4 Hz)
DEFAULT_MAX_FORCE = 3000.0  # N: holding the body over the 0.1 m bump takes about 2 kN
DEFAULT_PROCESS_STD = (0.0, 0.0)  # m/s^2 on body and wheel: off unless asked for
# Filter process-noise floor (discrete Q diagonal, state units squared per step).
# It covers what the filter's model gets wrong even without process noise: the
# road held constant over a period (eq. 18) and the secant linearisation.
DEFAULT_KF_Q_FLOOR = (1e-8, 1e-5, 1e-8, 1e-3)
DEFAULT_KF_P0 = (1e-6, 1e-4, 1e-6, 1e-4)
OBS_BOUND_POS = 1.0  # m: far beyond the 0.15 m travel; past it the run has diverged
OBS_BOUND_VEL = 10.0  # m/s
FILTER_MODES: tuple[str, ...] = ("known_road", "road_free", "road_preview")
# The filters whose estimate is the relative state [z_s - z_u, z_s', z_u - z_r, z_u'].
RELATIVE_FILTERS: tuple[str, ...] = ("road_free", "road_preview")
# m/s (216 km/h): at 2.83 cycles/m, ISO 8608's shortest wave, that is 170 Hz, which 1 ms RK4 still resolves
MAX_SPEED = 60.0
# Road samples one car's episode may need (8 bytes each: 80 MB); an episode of 1500 control steps needs 30 001.
MAX_ROAD_SAMPLES = 10_000_000
# Below this the lag's time constant (16 s) outlasts an episode and exp(-h / tau) rounds towards 1.
MIN_ACTUATOR_BANDWIDTH = 0.01  # Hz
# Road preview: the noise of a road scanner ahead of the wheel, per sample. A default
# chosen for the benchmark (a few millimetres), not a measured sensor's figure.
DEFAULT_PREVIEW_STD = 0.002  # m
# 200 m ahead at 20 m/s: longer than any road scanner sees; it bounds the observation's size.
MAX_PREVIEW_SECONDS = 10.0


def _vector(name: str, value: Any, n: int, unit: str, allow_zero: bool = True) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, n)
    if arr.size != n:
        raise ValueError(f"{name} must be a number or {n} numbers ({unit}), got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound} ({unit}), got {value!r}")
    return arr


@dataclass
class EnvConfig:
    """All options of ``QuarterCarActive-v0`` (see the env docstring for their meaning)."""

    noise: bool = True
    max_force: float = DEFAULT_MAX_FORCE
    dt: float = DEFAULT_DT
    physics_dt: float = DEFAULT_PHYSICS_DT
    episode_seconds: float | None = None
    damper: str | None = None
    params: QuarterCarParams = field(default_factory=QuarterCarParams)
    nominal_params: QuarterCarParams | None = None
    randomize: Any = False
    road: Any = "paper"
    speed: float = DEFAULT_SPEED
    road_options: dict[str, Any] | None = None
    sensor_std: Any = DEFAULT_SENSOR_STD
    process_std: Any = DEFAULT_PROCESS_STD
    kf_q: Any = None
    kf_r: Any = None
    filter: str = "known_road"
    road_velocity_std: float | None = None
    accelerometer_std: float | None = None
    actuator_bandwidth: float | None = None
    actuator_rate_limit: float | None = None
    terminate_on_travel: bool = True
    terminate_on_tire_lift: bool = False
    reward_weights: dict[str, float] | None = None
    reward_reference: str | None = None
    preview_seconds: float = 0.0
    preview_std: float = DEFAULT_PREVIEW_STD

    def __post_init__(self) -> None:
        if not isinstance(self.noise, (bool, np.bool_)):
            raise ValueError(f"noise must be True or False, got {self.noise!r}")
        for name in ("terminate_on_travel", "terminate_on_tire_lift"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        self.max_force = check_positive("max_force", self.max_force, "N")
        self.dt = check_positive("dt", self.dt, "s")
        self.physics_dt = check_positive("physics_dt", self.physics_dt, "s")
        if self.physics_dt > 0.001 + 1e-15:
            raise ValueError(f"physics_dt must be <= 0.001 s (1 kHz or faster), got {self.physics_dt}")
        if self.dt > 0.1:
            raise ValueError(f"dt must be <= 0.1 s (10 Hz control or faster), got {self.dt}")
        if not isinstance(self.params, QuarterCarParams):
            raise ValueError(f"params must be a susp_gym.QuarterCarParams, got {type(self.params).__name__}")
        if self.nominal_params is not None and not isinstance(self.nominal_params, QuarterCarParams):
            raise ValueError(
                f"nominal_params must be a susp_gym.QuarterCarParams or None, got {type(self.nominal_params).__name__}"
            )
        if self.damper is not None:
            if self.damper not in DAMPER_FORMS:
                raise ValueError(f"damper must be one of {DAMPER_FORMS}, got {self.damper!r}")
            self.params = self.params.replace(damper=self.damper)
            if self.nominal_params is not None:
                self.nominal_params = self.nominal_params.replace(damper=self.damper)
        if self.nominal_params is None:
            self.nominal_params = self.params
        # Absolute intervals around `params`; None when off (then reset draws nothing).
        self.param_ranges = parse_ranges(self.randomize, self.params)
        if self.episode_seconds is not None:
            self.episode_seconds = check_positive("episode_seconds", self.episode_seconds, "s")
        self.speed = check_positive("speed", self.speed, "m/s")
        if self.speed > MAX_SPEED:
            raise ValueError(f"speed must be <= {MAX_SPEED} m/s, got {self.speed}")
        # A Road, a name of road.ROAD_NAMES, (time, height) samples or a CSV path (road.build_road).
        self.road = build_road(
            self.road, speed=self.speed, episode_seconds=self.episode_seconds, options=self.road_options
        )
        if isinstance(self.road, MixRoad) and self.road.speed_range[1] > MAX_SPEED:
            raise ValueError(f"road_options['speed'] must be <= {MAX_SPEED} m/s, got {self.road.speed_range}")
        self.road.check_grid(self.h)
        if self.duration < self.dt:
            source = "episode_seconds" if self.episode_seconds is not None else f"the road's duration ({self.road!r})"
            raise ValueError(f"{source} = {self.duration:g} s is shorter than one control step (dt = {self.dt:g} s)")
        if self.road_samples > MAX_ROAD_SAMPLES:
            raise ValueError(
                f"an episode of {self.duration:g} s (episode_seconds or the road's duration) at physics_dt "
                f"{self.h:g} s needs {self.road_samples:.3g} road samples per car, more than the cap of "
                f"{MAX_ROAD_SAMPLES:.0e} ({MAX_ROAD_SAMPLES * 8 / 2**20:.0f} MiB): shorten the episode or raise "
                "physics_dt"
            )
        self.sensor_std = _vector("sensor_std", self.sensor_std, 2, "m and m/s", allow_zero=False)
        self.process_std = _vector("process_std", self.process_std, 2, "m/s^2")
        if self.kf_r is None:
            # The filter's R from the sensor noise: a problem with it is a problem with sensor_std.
            with np.errstate(over="ignore", under="ignore"):  # reported below, naming sensor_std
                self.kf_r = self.sensor_std**2
            if not np.all(np.isfinite(self.kf_r) & (self.kf_r > 0)):
                raise ValueError(
                    f"sensor_std = {self.sensor_std.tolist()} squares to {self.kf_r.tolist()}, the filter's R: "
                    "give standard deviations whose squares are finite and > 0 (or set kf_r)"
                )
        self.kf_r = _vector("kf_r", self.kf_r, 2, "m^2 and (m/s)^2", allow_zero=False)
        if self.filter not in FILTER_MODES:
            raise ValueError(f"filter must be one of {list(FILTER_MODES)}, got {self.filter!r}")
        self._check_preview()
        if self.filter == "road_preview" and self.preview_steps == 0:
            raise ValueError(
                "filter='road_preview' takes the road velocity from the road preview: give preview_seconds > 0 "
                "(e.g. 0.5), or use filter='road_free'"
            )
        if self.road_velocity_std is None:
            # The road-preview filter's road velocity is measured: its error is the fit's (kalman.preview_rate_std).
            self.road_velocity_std = (
                preview_rate_std(self.preview_steps, self.dt, self.preview_noise_std)
                if self.filter == "road_preview"
                else DEFAULT_ROAD_VELOCITY_STD
            )
        self.road_velocity_std = check_positive("road_velocity_std", self.road_velocity_std, "m/s")
        if self.kf_q is None:
            self.kf_q = self._default_kf_q()
        self.kf_q = _vector("kf_q", self.kf_q, 4, "state units squared")
        if self.accelerometer_std is not None:
            self.accelerometer_std = check_positive("accelerometer_std", self.accelerometer_std, "m/s^2")
        if self.actuator_bandwidth is not None:
            self.actuator_bandwidth = check_positive("actuator_bandwidth", self.actuator_bandwidth, "Hz")
            if self.actuator_bandwidth < MIN_ACTUATOR_BANDWIDTH:
                raise ValueError(
                    f"actuator_bandwidth must be >= {MIN_ACTUATOR_BANDWIDTH} Hz (slower, the actuator does not move "
                    f"within an episode), got {self.actuator_bandwidth}"
                )
            if self.actuator_bandwidth > 0.5 / self.h:
                raise ValueError(
                    f"actuator_bandwidth must be <= {0.5 / self.h:g} Hz (half the physics rate), "
                    f"got {self.actuator_bandwidth}"
                )
        if self.actuator_rate_limit is not None:
            self.actuator_rate_limit = check_positive("actuator_rate_limit", self.actuator_rate_limit, "N/s")
        self.reward_weights_array = weights_array(self.reward_weights)
        if self.reward_reference is not None and self.reward_reference not in REWARD_REFERENCES:
            raise ValueError(
                f"reward_reference must be None (the comfort term in units of A_REF) or one of "
                f"{list(REWARD_REFERENCES)}, got {self.reward_reference!r}"
            )

    def _check_preview(self) -> None:
        """Validate the preview options; ``preview_seconds`` becomes the rounded horizon ``preview_steps * dt``."""
        seconds = check_nonnegative("preview_seconds", self.preview_seconds, "s (0 turns the preview off)")
        self.preview_std = check_nonnegative("preview_std", self.preview_std, "m (0: an exact preview)")
        if seconds > MAX_PREVIEW_SECONDS:
            raise ValueError(f"preview_seconds must be <= {MAX_PREVIEW_SECONDS:g} s, got {seconds:g}")
        # The nearest whole number of control periods, halves up (floor(x + 0.5), not Python's round-half-even).
        self.preview_steps = math.floor(seconds / self.dt + 0.5)
        if seconds > 0 and self.preview_steps == 0:
            raise ValueError(
                f"preview_seconds = {seconds:g} s is less than half a control period (dt = {self.dt:g} s) and "
                "rounds to no sample: give 0 (off) or at least dt / 2"
            )
        self.preview_seconds = self.preview_steps * self.dt

    @property
    def preview_noise_std(self) -> float:
        """The preview's noise std in force, m: ``preview_std``, 0 with ``noise=False``."""
        return self.preview_std if self.noise else 0.0

    def _default_kf_q(self) -> np.ndarray:
        """The filter's Q from the process noise; a value that overflows is reported naming process_std."""
        # Process noise held over a period dt: velocity variance (sigma dt)^2,
        # displacement (sigma dt^2 / 2)^2, on top of the model-error floor.
        with np.errstate(over="ignore", under="ignore"):
            s_b, s_w = self.process_std
            dt = self.dt
            if self.filter == "known_road":
                kf_q = np.array(DEFAULT_KF_Q_FLOOR) + np.array(
                    [(s_b * dt * dt / 2) ** 2, (s_b * dt) ** 2, (s_w * dt * dt / 2) ** 2, (s_w * dt) ** 2]
                )
            else:
                # Relative coordinates: the deflection sees both accelerations; the road enters
                # through its velocity (kalman.road_free_q).
                held = np.array(
                    [(s_b**2 + s_w**2) * (dt * dt / 2) ** 2, (s_b * dt) ** 2, (s_w * dt * dt / 2) ** 2, (s_w * dt) ** 2]
                )
                floor = np.array(DEFAULT_ROAD_FREE_Q_FLOOR) + held
                kf_q = road_free_q(self.nominal_params, dt, self.road_velocity_std, floor)
        # Derived from process_std (and road_velocity_std): name those when it overflows.
        if not np.all(np.isfinite(kf_q)):
            raise ValueError(
                f"process_std = {self.process_std.tolist()} (with road_velocity_std {self.road_velocity_std:g}) "
                f"gives the filter a non-finite Q {np.asarray(kf_q).tolist()}: give smaller values (or set kf_q)"
            )
        return kf_q

    @property
    def n_sub(self) -> int:
        """Physics sub-steps per control period: the fewest with a step <= ``physics_dt``."""
        return max(1, math.ceil(self.dt / self.physics_dt - 1e-9))

    @property
    def h(self) -> float:
        """Physics step, s (``dt / n_sub``)."""
        return self.dt / self.n_sub

    @property
    def duration(self) -> float:
        """Episode length in seconds."""
        return self.episode_seconds if self.episode_seconds is not None else float(self.road.duration)

    @property
    def n_steps(self) -> int:
        """Control steps in an episode."""
        return max(1, round(self.duration / self.dt))

    def road_grid(self) -> np.ndarray:
        """Times (s) at which the road is sampled: every ``h / 2`` over the episode."""
        return np.arange(self.road_samples) * (self.h / 2.0)

    @property
    def road_samples(self) -> int:
        """Road samples per episode: every ``h / 2`` s, both ends included."""
        return 2 * self.n_sub * self.n_steps + 1

    def sample_road(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the road's realisation for an episode and sample it on :meth:`road_grid`."""
        self.road.reset(rng)
        z = np.asarray(self.road.height(self.road_grid()), dtype=np.float64)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"road {self.road!r} returned non-finite heights")
        return z

    def fixed_road(self) -> np.ndarray | None:
        """The samples of a road that is the same every episode (:attr:`Road.is_random` false), else ``None``.

        The envs sample such a road once instead of at every reset, and a batch
        shares it (sampling on the physics grid takes milliseconds).
        """
        return None if self.road.is_random else self.sample_road(np.random.default_rng(0))

    def draw_params(self, rng: np.random.Generator) -> QuarterCarParams:
        """The plant's parameters for an episode: ``params``, or a draw from the ranges when randomising."""
        return sample_params(self.params, self.param_ranges, rng)

    def pack_episode(self, cfg: np.ndarray, road: np.ndarray, params: QuarterCarParams) -> None:
        """Write what an episode drew into a packed configuration: the plant's parameters and the reward's unit.

        With ``reward_reference="passive"`` the comfort weight is rescaled so that the
        term reads ``w_acc (z_s'' / a_p)^2``, ``a_p`` the passive car's RMS body
        acceleration on this episode's road and car (:func:`susp_gym.plant.passive_rms_acc`);
        on a road the passive car does not complete, the unit stays ``A_REF``.
        """
        self.pack_true_params(cfg, params)
        if self.reward_reference == "passive":
            a_p = passive_rms_acc(params, road, self.n_steps, self.n_sub, self.h)
            scale = 1.0 if a_p is None else (A_REF / a_p) ** 2
            cfg[core.C.reward_weights] = self.reward_weights_array[0] * scale

    @staticmethod
    def pack_true_params(cfg: np.ndarray, params: QuarterCarParams) -> None:
        """Write the plant's parameters into a packed configuration; the nominal block is left alone."""
        cfg[core.C.p_true : core.C.p_true + N_PARAMS] = params.as_array()

    def vector(self) -> np.ndarray:
        """The packed configuration (layout ``core.C``)."""
        c = np.zeros(core.C_SIZE)
        c[core.C.n_sub] = self.n_sub
        c[core.C.h] = self.h
        c[core.C.dt] = self.dt
        c[core.C.max_force] = self.max_force
        c[core.C.travel] = 1.0 if self.terminate_on_travel else 0.0
        c[core.C.tire] = 1.0 if self.terminate_on_tire_lift else 0.0
        c[core.C.sensor_std : core.C.sensor_std + 2] = self.sensor_std if self.noise else 0.0
        c[core.C.process_std : core.C.process_std + 2] = self.process_std if self.noise else 0.0
        c[core.C.kf_q : core.C.kf_q + 4] = self.kf_q
        c[core.C.kf_r : core.C.kf_r + 2] = self.kf_r
        c[core.C.reward_weights : core.C.reward_weights + len(WEIGHT_ORDER)] = self.reward_weights_array
        self.pack_true_params(c, self.params)
        c[core.C.p_nom : core.C.p_nom + N_PARAMS] = self.nominal_params.as_array()
        c[core.C.bound_pos] = OBS_BOUND_POS
        c[core.C.bound_vel] = OBS_BOUND_VEL
        c[core.C.filter] = {
            "known_road": core.FILTER_KNOWN_ROAD,
            "road_free": core.FILTER_ROAD_FREE,
            "road_preview": core.FILTER_ROAD_PREVIEW,
        }[self.filter]
        if self.actuator_bandwidth is not None:
            # First-order lag with its -3 dB point at the bandwidth: tau = 1 / (2 pi f).
            c[core.C.act_decay] = math.exp(-2.0 * math.pi * self.actuator_bandwidth * self.h)
        if self.actuator_rate_limit is not None:
            c[core.C.act_rate] = self.actuator_rate_limit * self.h
        if self.accelerometer_std is not None:
            c[core.C.acc_std] = self.accelerometer_std if self.noise else 0.0
            c[core.C.acc_r] = self.accelerometer_std**2
        return c

    @property
    def n_noise(self) -> int:
        """Standard normals drawn per step: four, five with the accelerometer."""
        return core.N_NOISE if self.accelerometer_std is None else core.N_NOISE_ACC

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> EnvConfig:
        """Build from ``gym.make`` keyword arguments; an unknown name raises ``ValueError``."""
        allowed = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(kwargs) - allowed)
        if unknown:
            raise ValueError(f"unknown keyword argument(s) {unknown}; allowed: {sorted(allowed)}")
        return cls(**kwargs)


class ControllerInterface:
    """What an env tells a controller about itself, shared by the single and the batched env.

    A controller may read these, never the plant's state or true parameters.
    """

    config: EnvConfig

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.config.dt

    @property
    def max_force(self) -> float:
        """Actuator force at action 1, N."""
        return self.config.max_force

    @property
    def filter_mode(self) -> str:
        """What the observation is: ``"known_road"`` (absolute state) or ``"road_free"`` (relative state).

        The road-preview filter's estimate is the relative state too: its mode is ``"road_free"``.
        """
        return "road_free" if self.config.filter in RELATIVE_FILTERS else "known_road"

    @property
    def filter(self) -> str:
        """Which filter makes the estimate: one of :data:`FILTER_MODES` (the ``filter`` option)."""
        return self.config.filter

    @property
    def nominal_params(self) -> QuarterCarParams:
        """The model a controller may be designed on (not the plant's true parameters)."""
        return self.config.nominal_params

    @property
    def preview_steps(self) -> int:
        """Road samples ahead at the end of each observation, ``n = round(preview_seconds / dt)``; 0 when off."""
        return self.config.preview_steps

    @property
    def preview_seconds(self) -> float:
        """The preview's horizon after rounding, ``preview_steps * dt`` (s); 0 when off."""
        return self.config.preview_seconds

"""The agents' view of the observation: a fixed, documented linear map of the Kalman estimate.

The env observes ``x_hat = [z_s, z_s', z_u, z_u']`` in m and m/s. On the paper
road the passive car's body and wheel displacements reach about 0.1 m, while
their difference, the suspension deflection that the spring and damper act on,
stays near 0.01 m: a network fed the raw estimate has to subtract two nearly
equal inputs to see it. The agents therefore see

    f = [z_s / 0.1 m, z_s' / 0.2 m/s, (z_s - z_u) / x_r, (z_s' - z_u') / 0.5 m/s]

(``x_r = 0.15 m``, Table 1, so ``f[2]`` is the estimated RSD of eq. 23). The map
is invertible and fixed, so it needs no statistics file and is applied
identically in training (:class:`agents.vec_env.FeatureVecEnv`) and in evaluation
(:class:`agents.agent.Agent`). This module needs neither torch nor stable-baselines3.
VecNormalize (``"normalize": true`` in a config) can be layered on top.

A config's ``"features"`` picks the map: ``"full"`` (above, the default) or
``"relative"``, ``[z_s' / 0.2 m/s, (z_s - z_u) / x_r, (z_s' - z_u') / 0.5 m/s]``,
which leaves out the absolute body position: with the two relative sensors it is
seen only through the Kalman filter's known road model, and a policy that feeds
it back can hold the body level over the bump until the travel runs out.

Beyond the one feature vector, a config can give the agent a memory
(:class:`MemorySpec`, kept per car in an :class:`AgentMemory`): ``"history": H``
stacks the last H feature vectors, oldest first; ``"previous_action": true``
appends the last action applied to the car; ``"action_filter_hz": f`` passes the
network's action through a first-order low-pass filter before it is applied.
The agent then sees

    x_k = [f_{k-H+1}, ..., f_k, a_{k-1}]     (a_{k-1} only with previous_action)

and applies ``a_k = a_{k-1} + g (clip(raw_k, -1, 1) - a_{k-1})`` with
``g = 1 - exp(-2 pi f dt)``: the exact sampling, at the control period ``dt``,
of ``tau a' + a = raw`` with ``tau = 1 / (2 pi f)`` under a zero-order hold, so
a step in the raw action becomes ``1 - exp(-k dt / tau)``. Without a filter
``a_k = clip(raw_k, -1, 1)``. At an episode's start the history is zeros (as
stable-baselines3's ``VecFrameStack`` pads) and the last applied action is 0 (no
force). The defaults (H = 1, no previous action, no filter) are the stateless
map above, computed by the same code as before these options existed.

A residual agent (``"residual": "dlqr"``, ``"residual_scale": s``) acts on top
of a classical law built from the nominal model the env hands out
(:meth:`baselines.base.Controller.from_env`, a name of
``baselines.CONTROLLERS``): the command is ``clip(a_base + s raw_k, -1, 1)``,
then the filter if any. The network's raw action spans ``+-s`` of full force
around the base law's (residual policy learning: Silver et al. 2018,
arXiv:1812.06298; Johannink et al. 2019, ICRA). The base law's own memory is
kept in the same :class:`AgentMemory`, so training and acting cannot disagree.

With the env's road preview on (``preview_seconds``), each observation ends
with ``P = preview_seconds / dt`` samples ``p_j = z_r(t + j dt) - z_r(t)``. The
agent's ``MemorySpec.preview`` is ``P`` (train.py takes it from the env) and its
feature vector is ``[f, p_1 / 0.1 m, ..., p_P / 0.1 m]``: still one fixed linear
map of the observation (:func:`feature_matrix`), stacked by ``history`` like the
rest. An agent with a preview runs only on envs that give the preview it was
trained with; one without ignores a preview the env gives (:func:`own_columns`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from baselines.base import low_pass_gain, low_pass_step  # the one filter (baselines.ForceLowPass uses it too)

# Scales, each about the passive car's peak of that quantity on the paper road
# (measured: |z_s| 0.11 m, |z_s'| 0.15 m/s), rounded; x_r = 0.15 m is Table 1.
FEATURE_SCALE = np.array([0.1, 0.2, 0.15, 0.5])
_Z_S = np.array([1.0, 0.0, 0.0, 0.0]) / FEATURE_SCALE[0]
_Z_S_DOT = np.array([0.0, 1.0, 0.0, 0.0]) / FEATURE_SCALE[1]
_RSD = np.array([1.0, 0.0, -1.0, 0.0]) / FEATURE_SCALE[2]
_REL_VEL = np.array([0.0, 1.0, 0.0, -1.0]) / FEATURE_SCALE[3]
# Each map is a matrix M: features = M @ x_hat.
FEATURE_SETS: dict[str, np.ndarray] = {
    "full": np.stack([_Z_S, _Z_S_DOT, _RSD, _REL_VEL]),
    "relative": np.stack([_Z_S_DOT, _RSD, _REL_VEL]),
}
DEFAULT_FEATURES = "full"
# The road preview's scale, m: the paper road's bump and pothole height (0.1 m, eq. 25), so that a
# preview sample p_j = z_r(t + j dt) - z_r(t) across the paper road's events is of order 1.
PREVIEW_SCALE = 0.1


def feature_matrix(kind: str = DEFAULT_FEATURES, preview: int = 0) -> np.ndarray:
    """The matrix of a feature set, for observations with ``preview`` road-preview samples after the estimate.

    The preview's rows are ``p_j / PREVIEW_SCALE``, the block beside the
    estimate's map. An unknown name raises ``ValueError``.
    """
    if kind not in FEATURE_SETS:
        raise ValueError(f"features must be one of {list(FEATURE_SETS)}, got {kind!r}")
    m = FEATURE_SETS[kind]
    if preview == 0:
        return m
    out = np.zeros((m.shape[0] + preview, 4 + preview))
    out[: m.shape[0], :4] = m
    out[m.shape[0] :, 4:] = np.eye(preview) / PREVIEW_SCALE
    return out


def features(obs: np.ndarray, kind: str = DEFAULT_FEATURES, preview: int = 0) -> np.ndarray:
    """Map env observations, shape (4 + preview,) or (n, 4 + preview), to agent features, float32."""
    o = np.asarray(obs, dtype=np.float64)
    width = 4 + preview
    if o.shape[-1] != width or o.ndim not in (1, 2):
        why = ""
        if preview or o.shape[-1] > 4:  # an env and an agent that disagree on the road preview
            why = (
                f" (the 4-state estimate, then the {preview} road-preview samples the agent was trained with: "
                "the env's preview_seconds / dt must match)"
            )
        raise ValueError(f"observation must have shape ({width},) or (n, {width}){why}, got {o.shape}")
    return (o @ feature_matrix(kind, preview).T).astype(np.float32)


def own_columns(obs: np.ndarray, preview: int) -> np.ndarray:
    """The columns of env observations an agent with ``preview`` samples reads.

    All of them for an agent with a preview; the 4-state estimate for one without, which ignores the road
    ahead on an env that gives it, as the classical laws without preview do.
    """
    o = np.asarray(obs)
    return o[..., :4] if preview == 0 and o.ndim in (1, 2) and o.shape[-1] > 4 else o


def observation_preview(obs_space: spaces.Box) -> int:
    """Road-preview samples in each observation of ``obs_space``: its width beyond the 4-state estimate."""
    width = int(obs_space.shape[-1])
    if width < 4:
        raise ValueError(f"the observation must start with the 4-state estimate, got width {width}")
    return width - 4


def feature_space(obs_space: spaces.Box, kind: str = DEFAULT_FEATURES) -> spaces.Box:
    """Box of the features: bounds mapped from the env's observation bounds (a preview's samples included)."""
    m = feature_matrix(kind, observation_preview(obs_space))
    bound = np.abs(m) @ np.asarray(obs_space.high, dtype=np.float64)
    return spaces.Box(-bound.astype(np.float32), bound.astype(np.float32), dtype=np.float32)


# The env's default control period, s (susp_gym.envs.config.DEFAULT_DT; not imported: this module stays light).
DEFAULT_DT = 0.01
# The env's filter modes, the paper's first (susp_gym.envs.config.FILTER_MODES; likewise not imported).
FILTER_MODES = ("known_road", "road_free", "road_preview")


@dataclass(frozen=True)
class MemorySpec:
    """What an agent remembers within an episode, and how its action is applied (see the module docstring).

    Args:
        history: Feature vectors stacked, the current one included (>= 1; 1: none remembered).
        previous_action: Append the last applied action (in [-1, 1]) to the observation.
        action_filter_hz: Cut-off of the first-order low-pass filter on the action, Hz; None: no filter.
        dt: Control period the filter is discretised at, s (the training env's ``dt``).
        residual: Name of the classical law the network's action is added to (None: the network acts alone).
        residual_scale: Fraction of full force the network's action in [-1, 1] spans around the base law's.
        residual_weights: The base law's ride weights (``baselines.dlqr.SampledRideWeights`` fields, the
            others at their defaults), for a base of the ``dlqr`` family (``dlqr``, ``mpc``,
            ``mpc-preview``); None: the law's own defaults.
        preview: Road-preview samples after the estimate in each observation (the env's ``preview_steps``;
            0: none). The network sees them as ``p_j / PREVIEW_SCALE`` after the estimate's features.
        filter: The filter whose estimate the observation is (the training env's ``filter``): the agent
            drives only envs with the same one (:meth:`observation_kwargs`).
    """

    history: int = 1
    previous_action: bool = False
    action_filter_hz: float | None = None
    dt: float = DEFAULT_DT
    residual: str | None = None
    residual_scale: float = 0.25
    residual_weights: dict[str, float] | None = None
    preview: int = 0
    filter: str = FILTER_MODES[0]

    def __post_init__(self) -> None:
        if isinstance(self.history, bool) or not isinstance(self.history, (int, np.integer)) or self.history < 1:
            raise ValueError(f"history must be an integer >= 1, got {self.history!r}")
        object.__setattr__(self, "history", int(self.history))
        if not isinstance(self.previous_action, (bool, np.bool_)):
            raise ValueError(f"previous_action must be true or false, got {self.previous_action!r}")
        object.__setattr__(self, "previous_action", bool(self.previous_action))
        f = self.action_filter_hz
        if f is not None:
            if isinstance(f, bool) or not isinstance(f, (int, float, np.integer, np.floating)) or not 0 < f < math.inf:
                raise ValueError(f"action_filter_hz must be null (no filter) or a number > 0 (Hz), got {f!r}")
            object.__setattr__(self, "action_filter_hz", float(f))
        dt = self.dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)) or not 0 < dt < math.inf:
            raise ValueError(f"dt must be a number > 0 (s), got {dt!r}")
        object.__setattr__(self, "dt", float(dt))
        if self.residual is not None and (not isinstance(self.residual, str) or not self.residual):
            raise ValueError(f"residual must be null or the name of a classical controller, got {self.residual!r}")
        scale = self.residual_scale
        number = isinstance(scale, (int, float, np.integer, np.floating)) and not isinstance(scale, bool)
        if not number or not 0 < scale <= 2:
            raise ValueError(f"residual_scale must be a number in (0, 2] (a fraction of full force), got {scale!r}")
        object.__setattr__(self, "residual_scale", float(scale))
        if self.residual_weights is not None:
            if self.residual is None:
                raise ValueError("residual_weights are the base law's: give residual too (e.g. residual=dlqr)")
            from baselines.dlqr import DLQR

            if not issubclass(residual_class(self), DLQR):
                raise ValueError(
                    f"residual_weights set the ride weights of a dlqr-family base (dlqr, mpc, mpc-preview), "
                    f"not of {self.residual!r}"
                )
            ride_weights(self.residual_weights)  # a clear error for a bad key or value
            object.__setattr__(self, "residual_weights", {k: float(v) for k, v in self.residual_weights.items()})
        p = self.preview
        if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 0:
            raise ValueError(f"preview must be an integer >= 0 (road-preview samples), got {p!r}")
        object.__setattr__(self, "preview", int(p))
        if self.filter not in FILTER_MODES:
            raise ValueError(f"filter must be one of {list(FILTER_MODES)}, got {self.filter!r}")

    def observation_kwargs(self) -> dict[str, Any]:
        """The env options the agent's observation needs beyond the env's defaults: its preview, its filter."""
        return observation_needs(self, FILTER_MODES[0], 0, DEFAULT_DT)

    @property
    def stateful(self) -> bool:
        """Whether the agent needs a memory at all (False for the defaults: the stateless feature map)."""
        filtered = self.action_filter_hz is not None or self.residual is not None
        return self.history > 1 or self.previous_action or filtered

    @property
    def filter_gain(self) -> float:
        """``g = 1 - exp(-2 pi f dt)`` of the action filter; 1.0 (the raw action applied) without one."""
        if self.action_filter_hz is None:
            return 1.0
        return low_pass_gain(self.action_filter_hz, self.dt)

    def n_inputs(self, kind: str = DEFAULT_FEATURES) -> int:
        """Length of the vector the network sees."""
        return self.history * self.n_features(kind) + int(self.previous_action)

    def n_features(self, kind: str = DEFAULT_FEATURES) -> int:
        """Length of one feature vector: the estimate's features, then the preview's samples."""
        return feature_matrix(kind).shape[0] + self.preview

    def to_json(self) -> dict[str, Any]:
        """The spec as a JSON-ready dict (what policy files and ``config.json`` record)."""
        return asdict(self)

    @classmethod
    def from_json(
        cls, data: Any, dt: float | None = None, preview: int | None = None, filter: str | None = None
    ) -> MemorySpec:
        """From :meth:`to_json`'s dict or a config's hyperparameters (other keys ignored; missing: defaults).

        Args:
            data: A dict, or None for the defaults.
            dt: The control period, if ``data`` does not say it (a config's hyperparameters do not).
            preview: The env's road-preview samples, if ``data`` does not say them (likewise).
            filter: The env's filter, if ``data`` does not say it (likewise; records before it was kept).
        """
        data = data or {}
        if not isinstance(data, dict):
            raise ValueError(f"an agent memory spec must be a JSON object, got {type(data).__name__}")
        return cls(
            history=data.get("history", 1),
            previous_action=data.get("previous_action", False),
            action_filter_hz=data.get("action_filter_hz"),
            dt=data.get("dt", DEFAULT_DT if dt is None else dt),
            residual=data.get("residual"),
            residual_scale=data.get("residual_scale", 0.25),
            residual_weights=data.get("residual_weights"),
            preview=data.get("preview", 0 if preview is None else preview),
            filter=data.get("filter", FILTER_MODES[0] if filter is None else filter),
        )


def residual_class(spec: MemorySpec) -> Any:
    """The controller class of a residual agent's base law (None if ``spec`` is not residual); unknown names raise."""
    if spec.residual is None:
        return None
    from baselines import CONTROLLERS

    if spec.residual not in CONTROLLERS:
        raise ValueError(f"residual must be null or one of {sorted(CONTROLLERS)}, got {spec.residual!r}")
    return CONTROLLERS[spec.residual]


def ride_weights(weights: Any) -> Any:
    """``baselines.dlqr.SampledRideWeights`` from a JSON object of its fields; a bad key or value raises."""
    from dataclasses import fields

    from baselines.dlqr import SampledRideWeights

    allowed = [f.name for f in fields(SampledRideWeights)]
    if not isinstance(weights, dict) or not weights:
        raise ValueError(f"residual_weights must be a non-empty JSON object with keys from {allowed}, got {weights!r}")
    unknown = sorted(set(weights) - set(allowed))
    if unknown:
        raise ValueError(f"unknown residual_weights key(s) {unknown}; allowed: {allowed}")
    return SampledRideWeights(**weights)


def observation_needs(spec: MemorySpec, filter_mode: str, preview_steps: int, dt: float) -> dict[str, Any]:
    """The env options to set for an env with this filter, preview and ``dt`` to give the agent's observation.

    ``{}`` when the env gives it. A preview's samples are per control period, so an agent with a preview
    needs its ``dt`` too; one without ignores a preview the env gives (:func:`own_columns`).
    """
    need: dict[str, Any] = {}
    if spec.preview and (preview_steps != spec.preview or not math.isclose(dt, spec.dt)):
        need["preview_seconds"] = spec.preview * spec.dt
        if not math.isclose(dt, spec.dt):
            need["dt"] = spec.dt
    if filter_mode != spec.filter:
        need["filter"] = spec.filter
    return need


def describe_observation(options: dict[str, Any]) -> str:
    """Env options of an observation in words: ``a 0.5 s road preview and the 'road_free' filter's estimate``."""
    parts = []
    if "preview_seconds" in options:
        at = f" at dt = {options['dt']:g} s" if "dt" in options else ""
        parts.append(f"a {options['preview_seconds']:g} s road preview{at}")
    if "filter" in options:
        parts.append(f"the {options['filter']!r} filter's estimate")
    return " and ".join(parts)


def check_observation(spec: MemorySpec, env: Any, name: str = "the agent") -> None:
    """``ValueError`` if ``env``'s observation is not the one the agent was trained on (its filter, its preview).

    An estimate of the other filter has the same shape and bounds, so without this check the agent would
    act on the wrong quantities without any error.
    """
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    # The filter, not the estimate's coordinates (filter_mode): road_free and road_preview share those.
    mode = getattr(base, "filter", FILTER_MODES[0])
    need = observation_needs(spec, mode, getattr(base, "preview_steps", 0), getattr(base, "dt", spec.dt))
    if need:
        kwargs = ", ".join(f"{k}={v!r}" for k, v in need.items())
        raise ValueError(
            f"{name} observes {describe_observation(need)}; this env's differs (filter {mode!r}, "
            f"{getattr(base, 'preview_steps', 0)} preview samples): make the env with {kwargs}"
        )


def base_law(spec: MemorySpec, env: Any) -> Any:
    """The residual agent's base law built from ``env``'s nominal model (None if ``spec`` is not residual)."""
    cls = residual_class(spec)
    if cls is None:
        return None
    if env is None:
        raise ValueError(f"a residual agent needs the env to build its base law {spec.residual!r} from")
    if spec.residual_weights is None:
        return cls.from_env(env)
    return cls.from_env(env, weights=ride_weights(spec.residual_weights))


def memory_space(obs_space: spaces.Box, spec: MemorySpec, kind: str = DEFAULT_FEATURES) -> spaces.Box:
    """Box of the stacked features (and previous action, in [-1, 1])."""
    one = feature_space(obs_space, kind)
    high = np.concatenate([np.tile(one.high, spec.history), np.ones(int(spec.previous_action), dtype=np.float32)])
    return spaces.Box(-high, high, dtype=np.float32)


class AgentMemory:
    """The per-car state of a stateful agent: its last ``H`` feature vectors and the last applied action.

    The one implementation behind training (:class:`agents.vec_env.FeatureVecEnv`)
    and acting (:class:`agents.agent.Agent`, :class:`agents.export.OnnxAgent`):
    row ``i`` is car ``i``. :meth:`reset` clears rows at an episode's start,
    :meth:`observe` pushes a feature vector and returns what the network sees,
    :meth:`apply` turns the network's raw action into the applied one.

    Args:
        spec: What is remembered.
        n: Number of cars (rows).
        n_features: Length of one feature vector.
        base: The residual agent's base law (a :class:`baselines.base.Controller`);
            required exactly when ``spec.residual`` is set.
    """

    def __init__(self, spec: MemorySpec, n: int, n_features: int, base: Any = None) -> None:
        if (base is None) != (spec.residual is None):
            raise ValueError(
                f"a residual agent needs its base law {spec.residual!r} built from the env"
                if base is None
                else "a base law was given to an agent that is not residual"
            )
        self.spec = spec
        self.base = base
        self.history = np.zeros((n, spec.history, n_features), dtype=np.float32)  # oldest first
        self.action = np.zeros((n, 1), dtype=np.float32)  # the last applied action
        self.gain = spec.filter_gain  # once: apply runs every step
        self.base_state = None if base is None or base.state_size == 0 else base.initial_state(n)

    @property
    def n(self) -> int:
        """Number of cars."""
        return self.history.shape[0]

    def copy(self) -> AgentMemory:
        """An independent copy (``predict`` returns a new state and leaves the one passed in untouched)."""
        out = AgentMemory(self.spec, 0, self.history.shape[2], self.base)
        out.history = self.history.copy()
        out.action = self.action.copy()
        out.base_state = None if self.base_state is None else self.base_state.copy()
        return out

    def reset(self, rows: Any = slice(None)) -> None:
        """Start new episodes in ``rows`` (a boolean mask, indices or a slice): zero history, no force."""
        self.history[rows] = 0.0
        self.action[rows] = 0.0
        if self.base_state is not None:
            fresh = self.base.initial_state(self.n)
            self.base_state[rows] = fresh[rows]

    def _stack(self, history: np.ndarray, action: np.ndarray) -> np.ndarray:
        parts = [history.reshape(history.shape[0], -1)]
        if self.spec.previous_action:
            parts.append(action)
        return np.concatenate(parts, axis=1).astype(np.float32, copy=False)

    def observe(self, f: np.ndarray) -> np.ndarray:
        """Push feature vectors ``f`` (one row per car) and return the stacked inputs, shape (n, n_inputs)."""
        self.history[:, :-1] = self.history[:, 1:]
        self.history[:, -1] = f
        return self._stack(self.history, self.action)

    def peek(self, f: np.ndarray, row: int) -> np.ndarray:
        """What car ``row`` would see after observing ``f``, without changing the memory (a terminal observation)."""
        history = np.concatenate([self.history[row : row + 1, 1:], np.asarray(f, np.float32).reshape(1, 1, -1)], 1)
        return self._stack(history, self.action[row : row + 1])[0]

    def apply(self, raw: np.ndarray, observation: np.ndarray | None = None) -> np.ndarray:
        """The applied actions for raw network actions (n, 1): clipped to [-1, 1], then filtered; remembered.

        A residual agent adds them, times ``residual_scale``, to its base law's
        actions for the raw env ``observation`` (n, 4 + preview) and clips the sum.
        """
        raw = np.clip(np.asarray(raw, dtype=np.float32).reshape(self.n, 1), -1.0, 1.0)
        if self.base is not None:
            if observation is None:
                raise ValueError("a residual agent's action needs the env observation its base law acts on")
            base, self.base_state = self.base.predict(np.asarray(observation).reshape(self.n, -1), self.base_state)
            raw = np.clip(base.reshape(self.n, 1) + self.spec.residual_scale * raw, -1.0, 1.0).astype(np.float32)
        if self.spec.action_filter_hz is None:
            applied = raw
        else:
            applied = low_pass_step(self.action.astype(np.float64), raw, self.gain).astype(np.float32)
        self.action = applied.copy()
        return applied

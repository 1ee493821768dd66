"""A trained agent as a policy for the one evaluation path.

:class:`Agent` wraps a stable-baselines3 model with the observation map it was
trained on (:func:`agents.features.features`, then VecNormalize statistics if
the run used them) and answers SB3's ``predict`` for raw env observations, so
:func:`susp_gym.evaluation.evaluate` scores it exactly like a controller.

An agent trained with a memory (``history``, ``previous_action``,
``action_filter_hz``; :class:`agents.features.MemorySpec`) keeps it in SB3's
``state``: ``predict`` returns an :class:`agents.features.AgentMemory` (one row
per observation) that the caller passes back with the next observation, and
``episode_start`` clears the rows whose episodes begin, as
:func:`susp_gym.evaluation.rollout` and ``rollout_batch`` do. ``state=None``
starts every row afresh. The state passed in is never modified.

A residual agent (``MemorySpec.residual``) adds its action to a classical law
built from the nominal model of the env it drives: :meth:`Agent.with_env`
binds it to an env (``load_agent(name, env)`` does), and the evaluation
factories pass each env.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.algos import ALGOS, algo_class
from agents.features import (
    DEFAULT_FEATURES,
    AgentMemory,
    MemorySpec,
    base_law,
    check_observation,
    feature_matrix,
    features,
    own_columns,
)
from agents.policy_file import (
    NORMALIZE_JSON,
    TRUST_HINT,
    UntrustedModelError,
    build_policy,
    is_policy_file,
    normalization_from_json,
    read_policy_file,
    read_sb3_weights,
)

TRAINED_DIR = Path(__file__).resolve().parent / "trained"
CONFIG_NAME = "config.json"  # written by train.py in the run directory
EVALUATED_DIR = "evaluated"  # train.py --keep-evaluated: RUN_DIR/evaluated/<steps>.zip, every evaluated model
NORMALIZE_NAME = "vecnormalize.pkl"  # VecNormalize's own pickle: read only when trusted


class Agent:
    """A trained SB3 model that takes raw ``QuarterCarActive-v0`` observations.

    Args:
        model: The SB3 model (its observation space is the feature space).
        obs_rms: VecNormalize's observation statistics, or None.
        clip_obs: VecNormalize's clipping of normalised observations.
        epsilon: VecNormalize's epsilon.
        name: Label in tables.
        feature_set: The observation map the model was trained on (see :mod:`agents.features`).
        memory: What the agent remembers and how its action is filtered (None: nothing, the stateless map).
        base: A residual agent's base law for the env it drives (:func:`agents.features.base_law`).
    """

    def __init__(
        self,
        model: Any,
        obs_rms: Any = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        name: str = "agent",
        feature_set: str = DEFAULT_FEATURES,
        memory: MemorySpec | None = None,
        base: Any = None,
    ) -> None:
        feature_matrix(feature_set)  # validates the name
        self.feature_set = feature_set
        self.memory = memory or MemorySpec()
        if base is not None and self.memory.residual is None:
            raise ValueError("a base law was given to an agent that is not residual")
        self.base = base
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.name = name

    def with_env(self, env: Any) -> Agent:
        """This agent for ``env``: a residual agent's base law built from its nominal model; others: itself.

        An env whose observation is not the agent's (another filter, another preview) raises ``ValueError``.
        """
        check_observation(self.memory, env, self.name)
        if self.memory.residual is None:
            return self
        out = copy.copy(self)
        out.base = base_law(self.memory, env)
        return out

    def transform(self, observation: np.ndarray) -> np.ndarray:
        """Raw observation(s) to what the network sees: features, then normalisation if any (stateless agents)."""
        return self.normalize(self._features(observation))

    def _features(self, observation: np.ndarray) -> np.ndarray:
        """The feature vector(s) of raw observation(s): the columns this agent reads, mapped."""
        return features(own_columns(observation, self.memory.preview), self.feature_set, self.memory.preview)

    def normalize(self, f: np.ndarray) -> np.ndarray:
        """The network's input(s) normalised by VecNormalize's statistics, if the run used them."""
        if self.obs_rms is not None:
            f = np.clip(
                (f - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon), -self.clip_obs, self.clip_obs
            )
            f = f.astype(np.float32)
        return f

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """stable-baselines3's ``predict`` on raw observations, shape (4 + P,) or (n, 4 + P); actions in [-1, 1].

        ``P`` is the road preview the agent was trained with (``memory.preview``); an agent without one
        reads the first 4 columns of a wider observation (:func:`agents.features.own_columns`).

        For a stateful agent the returned state is its :class:`~agents.features.AgentMemory`
        (see the module docstring) and the action is the applied (filtered) one.
        """
        if not self.memory.stateful:
            action, state = self.model.predict(
                self.transform(observation), state=state, episode_start=episode_start, deterministic=deterministic
            )
            return np.clip(action, -1.0, 1.0), state
        if self.memory.residual is not None and self.base is None:
            raise ValueError(
                f"{self.name} is a residual agent on {self.memory.residual!r}: bind it to the env it drives "
                "with agent.with_env(env) or load_agent(name, env)"
            )
        f = self._features(observation)
        single = f.ndim == 1
        f = f.reshape(-1, f.shape[-1])
        memory = start_memory(self.memory, f.shape[0], f.shape[1], state, episode_start, self.base)
        raw, _ = self.model.predict(self.normalize(memory.observe(f)), deterministic=deterministic)
        action = memory.apply(raw, np.asarray(observation, dtype=np.float64).reshape(f.shape[0], -1))
        return (action[0] if single else action), memory

    def __repr__(self) -> str:
        return f"Agent({self.name!r}, {type(self.model).__name__}, normalized={self.obs_rms is not None})"


def start_memory(
    spec: MemorySpec, n: int, n_features: int, state: Any, episode_start: Any, base: Any = None
) -> AgentMemory:
    """The memory a stateful ``predict`` continues from: a copy of ``state``, rows in ``episode_start`` cleared.

    ``state=None`` gives a fresh memory (with the residual agent's ``base`` law).
    Anything else must be the memory of the same agent for the same number of
    cars, else ``ValueError``.
    """
    if state is None:
        return AgentMemory(spec, n, n_features, base)
    if not isinstance(state, AgentMemory) or state.spec != spec or state.history.shape[2] != n_features:
        raise ValueError("state must be None or the AgentMemory this agent's predict returned")
    if state.n != n:
        raise ValueError(f"state holds {state.n} car(s) but {n} observation(s) were given")
    memory = state.copy()
    if episode_start is not None:
        start = np.asarray(episode_start, dtype=bool).reshape(-1)
        if start.shape != (n,):
            raise ValueError(f"episode_start must hold one flag per observation ({n}), got shape {start.shape}")
        memory.reset(start)
    return memory


def shipped_agents() -> list[str]:
    """Names of the agents committed under ``agents/trained/`` (``<name>.zip``)."""
    return sorted(p.stem for p in TRAINED_DIR.glob("*.zip"))


def read_training_record(model_path: Path) -> dict[str, Any]:
    """The run configuration next to a model: ``<model>.json`` (shipped) or the run's ``config.json``.

    A model kept by ``train.py --keep-evaluated`` (``RUN_DIR/evaluated/<steps>.zip``) has its run's one level up.
    """
    cands = [model_path.with_suffix(".json"), model_path.parent / CONFIG_NAME]
    if model_path.parent.name == EVALUATED_DIR:
        cands.append(model_path.parent.parent / CONFIG_NAME)
    for cand in cands:
        if cand.is_file():
            return json.loads(cand.read_text())
    return {}


def model_label(path: str | Path) -> str:
    """A table label for a model file: its run's name, and ``@steps`` for a model kept by ``--keep-evaluated``."""
    path = Path(path)
    if path.parent.name == EVALUATED_DIR and path.stem.isdigit():
        return f"{path.parent.parent.name}@{int(path.stem)}"
    return path.parent.name


def resolve_model_path(name_or_path: str | Path) -> Path:
    """The file of a shipped agent's name, or the path given; unknown names and missing files raise."""
    path = Path(name_or_path)
    if path.suffix not in (".zip", ".onnx") and not path.exists():
        shipped = shipped_agents()
        if str(name_or_path) not in shipped:
            raise ValueError(f"unknown agent {str(name_or_path)!r}: give a path to a .zip or .onnx or one of {shipped}")
        path = TRAINED_DIR / f"{name_or_path}.zip"
    if not path.is_file():
        raise FileNotFoundError(f"no saved model at {path}")
    return path


def _normalization_beside(path: Path, trust: bool) -> tuple[Any, float, float]:
    """VecNormalize statistics beside a train.py model: JSON, or (trusted only) VecNormalize's pickle."""
    stem = path.with_suffix("")
    for cand in (stem.with_name(stem.name + ".vecnormalize.json"), path.parent / NORMALIZE_JSON):
        if cand.is_file():
            try:
                data = json.loads(cand.read_text())
            except ValueError as exc:
                raise ValueError(f"{cand} is not JSON: {exc}") from exc
            return normalization_from_json(data, str(cand))
    for cand in (path.with_suffix(".vecnormalize.pkl"), path.parent / NORMALIZE_NAME):
        if cand.is_file():
            if not trust:
                raise UntrustedModelError(f"the normalisation statistics {cand} are a pickle; {TRUST_HINT}")
            import pickle

            with cand.open("rb") as fh:
                vn = pickle.load(fh)
            return vn.obs_rms, vn.clip_obs, vn.epsilon
    return None, 10.0, 1e-8


def _load_sb3_in_full(path: Path, candidates: list[str], device: str) -> Any:
    """Full stable-baselines3 loading (cloudpickle: runs code from the file), trying each algorithm."""
    errors = []
    for cand in candidates:
        try:
            return algo_class(cand).load(path, device=device)
        except Exception as exc:  # the wrong class for this file: try the next
            errors.append(f"{cand}: {exc}")
    raise ValueError(f"could not load {path} with any of {candidates}: {errors}")


def load_agent(name_or_path: str | Path, env: Any = None, device: str = "cpu", trust: bool = False) -> Any:
    """Load a shipped agent by name (``"sac"``) or a saved model by path (policy file, train.py model, ONNX).

    By default only tensors and JSON are read (:mod:`agents.policy_file`): a
    policy file, or a train.py model with its run's ``config.json`` (and
    ``vecnormalize.json``); an ``.onnx`` file runs in onnxruntime. A model that
    needs stable-baselines3's full loading (cloudpickle) or a pickled
    ``vecnormalize.pkl`` raises :class:`~agents.policy_file.UntrustedModelError`
    unless ``trust`` is set.

    Args:
        name_or_path: A name from :func:`shipped_agents` or a path to a ``.zip`` or ``.onnx``.
        env: The env the agent drives: a residual agent builds its base law from
            its nominal model (:meth:`Agent.with_env`; without it, bind later);
            others need none. ``lambda env: load_agent(name, env)`` is an
            evaluation factory.
        device: Torch device.
        trust: Allow full loading, which runs code the files carry.
    """
    path = resolve_model_path(name_or_path)
    if path.suffix == ".onnx":
        from agents.export import OnnxAgent

        return OnnxAgent(path)

    import torch

    torch.set_num_threads(1)  # acting needs no threads; avoid oversubscribing a shared machine
    if is_policy_file(path):
        meta, state = read_policy_file(path)
        feature_set = str(meta.get("features", DEFAULT_FEATURES))
        feature_matrix(feature_set)  # a readable error for an unknown set
        # A policy file written before the memory kept the filter: its record's training env says it.
        trained_filter = (read_training_record(path).get("env_kwargs") or {}).get("filter")
        memory = MemorySpec.from_json(meta.get("memory"), filter=trained_filter)
        policy = build_policy(
            str(meta.get("algo")),
            str(meta.get("policy", "MlpPolicy")),
            meta.get("policy_kwargs"),
            memory.n_inputs(feature_set),
            state,
            device,
        )
        obs_rms, clip_obs, eps = None, 10.0, 1e-8
        if meta.get("normalization") is not None:
            obs_rms, clip_obs, eps = normalization_from_json(meta["normalization"], f"{path} normalization")
        name = str(meta.get("name", path.stem))
        agent = Agent(
            policy, obs_rms=obs_rms, clip_obs=clip_obs, epsilon=eps, name=name, feature_set=feature_set, memory=memory
        )
        return agent if env is None else agent.with_env(env)

    meta = read_training_record(path)
    algo = meta.get("algo")
    hp = meta.get("hyperparams") if isinstance(meta.get("hyperparams"), dict) else None
    feature_set = str((hp or {}).get("features", DEFAULT_FEATURES))
    memory = record_memory(meta)
    name = str(meta.get("name", path.stem))
    if algo in ALGOS and hp is not None:  # a train.py model: weights from the zip, the rest from the JSON record
        try:
            state = read_sb3_weights(path)
            policy = build_policy(
                algo,
                str(hp.get("policy", "MlpPolicy")),
                hp.get("policy_kwargs"),
                memory.n_inputs(feature_set),
                state,
                device,
            )
        except (UntrustedModelError, ValueError):
            if not trust:
                raise
            policy = _load_sb3_in_full(path, [algo], device)
    elif not trust:
        raise UntrustedModelError(
            f"{path} has no training record beside it (config.json or {path.with_suffix('.json').name}) "
            f"naming its algorithm and policy_kwargs, so its architecture is known only from the pickled "
            f"data in the zip; {TRUST_HINT}"
        )
    else:
        candidates = [algo] if algo in ALGOS else [a for a in ALGOS if a in path.stem.lower()] or list(ALGOS)
        policy = _load_sb3_in_full(path, candidates, device)
    obs_rms, clip_obs, eps = _normalization_beside(path, trust)
    agent = Agent(
        policy, obs_rms=obs_rms, clip_obs=clip_obs, epsilon=eps, name=name, feature_set=feature_set, memory=memory
    )
    return agent if env is None else agent.with_env(env)


def record_memory(record: dict[str, Any]) -> MemorySpec:
    """The agent memory of a training record: its ``memory`` entry, else its hyperparameters and env ``dt``.

    The filter, which records before it was kept in ``memory`` lack, is the training env's.
    """
    env_kwargs = record.get("env_kwargs") if isinstance(record.get("env_kwargs"), dict) else {}
    filter_mode = env_kwargs.get("filter")
    if isinstance(record.get("memory"), dict):
        return MemorySpec.from_json(record["memory"], filter=filter_mode)
    hp = record.get("hyperparams") if isinstance(record.get("hyperparams"), dict) else {}
    return MemorySpec.from_json(hp, dt=env_kwargs.get("dt"), filter=filter_mode)

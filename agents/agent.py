"""A trained agent as a policy for the one evaluation path.

:class:`Agent` wraps a stable-baselines3 model with the observation map it was
trained on (:func:`agents.features.features`, then VecNormalize statistics if
the run used them) and answers SB3's ``predict`` for raw env observations, so
:func:`susp_gym.evaluation.evaluate` scores it exactly like a controller.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.algos import ALGOS, algo_class
from agents.features import DEFAULT_FEATURES, feature_matrix, features

TRAINED_DIR = Path(__file__).resolve().parent / "trained"
CONFIG_NAME = "config.json"  # written by train.py in the run directory
NORMALIZE_NAME = "vecnormalize.pkl"


class Agent:
    """A trained SB3 model that takes raw ``QuarterCarActive-v0`` observations.

    Args:
        model: The SB3 model (its observation space is the feature space).
        obs_rms: VecNormalize's observation statistics, or None.
        clip_obs: VecNormalize's clipping of normalised observations.
        epsilon: VecNormalize's epsilon.
        name: Label in tables.
        feature_set: The observation map the model was trained on (see :mod:`agents.features`).
    """

    def __init__(
        self,
        model: Any,
        obs_rms: Any = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        name: str = "agent",
        feature_set: str = DEFAULT_FEATURES,
    ) -> None:
        feature_matrix(feature_set)  # validates the name
        self.feature_set = feature_set
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.name = name

    def transform(self, observation: np.ndarray) -> np.ndarray:
        """Raw observation(s) to what the network sees: features, then normalisation if any."""
        f = features(observation, self.feature_set)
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
        """stable-baselines3's ``predict`` on raw observations, shape (4,) or (n, 4); actions in [-1, 1]."""
        action, state = self.model.predict(
            self.transform(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        return np.clip(action, -1.0, 1.0), state

    def __repr__(self) -> str:
        return f"Agent({self.name!r}, {type(self.model).__name__}, normalized={self.obs_rms is not None})"


def shipped_agents() -> list[str]:
    """Names of the agents committed under ``agents/trained/`` (``<name>.zip``)."""
    return sorted(p.stem for p in TRAINED_DIR.glob("*.zip"))


def read_training_record(model_path: Path) -> dict[str, Any]:
    """The run configuration next to a model: ``<model>.json`` (shipped) or the run's ``config.json``."""
    for cand in (model_path.with_suffix(".json"), model_path.parent / CONFIG_NAME):
        if cand.is_file():
            return json.loads(cand.read_text())
    return {}


def load_agent(name_or_path: str | Path, env: Any = None, device: str = "cpu") -> Agent:
    """Load a shipped agent by name (``"sac"``) or any saved model by path (``runs/.../best_model.zip``).

    The algorithm is read from the JSON beside the model (``algo``), else from the
    name of a shipped agent, else tried in turn. VecNormalize statistics are
    applied if ``vecnormalize.pkl`` (or ``<model>.vecnormalize.pkl``) lies beside it.

    Args:
        name_or_path: A name from :func:`shipped_agents` or a path to a ``.zip``.
        env: Unused (agents need no model of the car); accepted so that
            ``lambda env: load_agent(name, env)`` is an evaluation factory.
        device: Torch device.
    """
    path = Path(name_or_path)
    if path.suffix != ".zip" and not path.exists():
        shipped = shipped_agents()
        if str(name_or_path) not in shipped:
            raise ValueError(f"unknown agent {str(name_or_path)!r}: give a path to a .zip or one of {shipped}")
        path = TRAINED_DIR / f"{name_or_path}.zip"
    if not path.is_file():
        raise FileNotFoundError(f"no saved model at {path}")
    meta = read_training_record(path)
    algo = meta.get("algo")
    candidates = [algo] if algo in ALGOS else [a for a in ALGOS if a in path.stem.lower()] or list(ALGOS)

    import torch

    torch.set_num_threads(1)  # acting needs no threads; avoid oversubscribing a shared machine
    model = None
    errors = []
    for cand in candidates:
        try:
            model = algo_class(cand).load(path, device=device)
            break
        except Exception as exc:  # the wrong class for this file: try the next
            errors.append(f"{cand}: {exc}")
    if model is None:
        raise ValueError(f"could not load {path} with any of {candidates}: {errors}")
    obs_rms, clip_obs, eps = None, 10.0, 1e-8
    for cand in (path.with_suffix(".vecnormalize.pkl"), path.parent / NORMALIZE_NAME):
        if cand.is_file():
            import pickle

            with cand.open("rb") as fh:
                vn = pickle.load(fh)
            obs_rms, clip_obs, eps = vn.obs_rms, vn.clip_obs, vn.epsilon
            break
    feature_set = (meta.get("hyperparams") or {}).get("features", DEFAULT_FEATURES)
    name = meta.get("name", path.stem)
    return Agent(model, obs_rms=obs_rms, clip_obs=clip_obs, epsilon=eps, name=name, feature_set=feature_set)

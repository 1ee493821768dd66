"""The algorithms ``train.py`` offers and their committed default hyperparameters.

Defaults live in ``agents/configs/<algo>.json``: keyword arguments of the
stable-baselines3 constructor, plus the training options in :data:`TRAIN_KEYS`.
Keys starting with ``_`` are notes, ignored.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import numpy as np

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
ALGOS: tuple[str, ...] = ("sac", "td3", "ppo", "a2c", "ddpg", "tqc")
OFF_POLICY: tuple[str, ...] = ("sac", "td3", "ddpg", "tqc")
# Options read by train.py, not passed to the model constructor. history, previous_action and
# action_filter_hz are the agent's memory (agents.features.MemorySpec), residual, residual_scale and
# residual_weights the classical law it acts on top of; force_rate_penalty is a training-only reward term
# (agents.vec_env.FeatureVecEnv). Their defaults are the stateless agent acting alone.
TRAIN_KEYS: dict[str, Any] = {
    "n_envs": 1,
    "normalize": False,
    "action_noise_std": 0.0,
    "features": "full",
    "history": 1,
    "previous_action": False,
    "action_filter_hz": None,
    "force_rate_penalty": 0.0,
    "residual": None,
    "residual_scale": 0.25,
    "residual_weights": None,
}


def algo_class(algo: str) -> type:
    """The stable-baselines3 (or sb3-contrib, for TQC) class of ``algo``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC
    import stable_baselines3 as sb3

    return getattr(sb3, algo.upper())


def default_hyperparams(algo: str) -> dict[str, Any]:
    """The committed defaults of ``algo`` (notes stripped)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    return load_hyperparams_file(CONFIG_DIR / f"{algo}.json")


def load_hyperparams_file(path: str | Path) -> dict[str, Any]:
    """Read a hyperparameter JSON object; keys starting with ``_`` are dropped. Bad files raise ``ValueError``."""
    try:
        value = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read the hyperparameters file {path}: {exc.strerror or exc}") from exc
    except ValueError as exc:
        raise ValueError(f"the hyperparameters file {path} is not JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise ValueError(f"{path} must hold a JSON object of hyperparameters, got {type(value).__name__}")
    return {k: v for k, v in value.items() if not k.startswith("_")}


def split_hyperparams(hp: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split merged hyperparameters into (train options with defaults, model kwargs)."""
    train = {k: hp.get(k, v) for k, v in TRAIN_KEYS.items()}
    model = {k: v for k, v in hp.items() if k not in TRAIN_KEYS}
    return train, model


def model_kwargs(algo: str, kwargs: dict[str, Any], action_noise_std: float, n_actions: int = 1) -> dict[str, Any]:
    """Turn JSON-friendly kwargs into constructor kwargs (activation names, action noise)."""
    from agents.policy_file import policy_kwargs_from_json

    out = dict(kwargs)
    pk = policy_kwargs_from_json(out.get("policy_kwargs"))
    if pk:
        out["policy_kwargs"] = pk
    if action_noise_std > 0:
        if algo not in OFF_POLICY:
            raise ValueError(f"action_noise_std applies to off-policy algorithms only, not {algo!r}")
        from stable_baselines3.common.noise import NormalActionNoise

        out["action_noise"] = NormalActionNoise(np.zeros(n_actions), action_noise_std * np.ones(n_actions))
    return out


# Constructor arguments train.py sets itself: not hyperparameters.
SET_BY_TRAIN = ("env", "seed", "device", "tensorboard_log", "verbose", "_init_setup_model", "action_noise")


def _fits(value: Any, hint: Any) -> bool:
    """Whether a JSON value can be an argument annotated ``hint`` (unknown or unresolved hints accept it)."""
    import collections.abc
    import types
    import typing

    if hint is inspect.Parameter.empty or hint is Any or isinstance(hint, (str, typing.ForwardRef)):
        return True
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, h) for h in typing.get_args(hint))
    if origin is collections.abc.Callable or origin is type:
        return False  # a function or a class: JSON cannot give one
    if origin is not None:
        hint = origin
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint in (tuple, list):
        return isinstance(value, list)
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def _describe(hint: Any) -> str:
    if isinstance(hint, type):
        return hint.__name__
    return str(hint).replace("typing.", "").replace("collections.abc.", "")


def check_hyperparams(algo: str, hp: dict[str, Any]) -> None:
    """Check merged hyperparameters against the algorithm's constructor: names, then JSON types.

    Raises:
        ValueError: naming the first unknown key (with the allowed ones) or ill-typed value.
    """
    from agents.features import FEATURE_SETS, MemorySpec

    params = inspect.signature(algo_class(algo).__init__).parameters
    allowed = hyperparam_names(algo)
    for key, value in hp.items():
        if key not in allowed:
            raise ValueError(f"unknown hyperparameter {key!r} for {algo}; allowed: {allowed}")
        if key in TRAIN_KEYS:
            continue
        if not _fits(value, params[key].annotation):
            raise ValueError(
                f"hyperparameter {key} of {algo} must be {_describe(params[key].annotation)}, got {value!r}"
            )
    if not isinstance(hp.get("n_envs", 1), int) or isinstance(hp.get("n_envs", 1), bool) or hp.get("n_envs", 1) < 1:
        raise ValueError(f"hyperparameter n_envs must be an integer >= 1, got {hp.get('n_envs')!r}")
    if not isinstance(hp.get("normalize", False), bool):
        raise ValueError(f"hyperparameter normalize must be true or false, got {hp.get('normalize')!r}")
    noise = hp.get("action_noise_std", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not noise >= 0:
        raise ValueError(f"hyperparameter action_noise_std must be a number >= 0, got {noise!r}")
    if hp.get("features", "full") not in FEATURE_SETS:
        raise ValueError(f"hyperparameter features must be one of {list(FEATURE_SETS)}, got {hp.get('features')!r}")
    try:
        MemorySpec.from_json(hp)
    except ValueError as exc:
        raise ValueError(f"hyperparameter {exc}") from None
    rate = hp.get("force_rate_penalty", 0.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 <= rate < float("inf"):
        raise ValueError(f"hyperparameter force_rate_penalty must be a number >= 0, got {rate!r}")
    if hp.get("policy", "MlpPolicy") != "MlpPolicy":
        raise ValueError(f"hyperparameter policy must be 'MlpPolicy' (observations are vectors), got {hp['policy']!r}")
    pk = hp.get("policy_kwargs")
    if pk is not None:
        from agents.policy_file import policy_kwargs_from_json

        policy_kwargs_from_json(pk)  # the activation name


def hyperparam_names(algo: str) -> list[str]:
    """Every key ``-p`` accepts for ``algo``: its constructor's arguments but ``SET_BY_TRAIN``, and ``TRAIN_KEYS``."""
    params = inspect.signature(algo_class(algo).__init__).parameters
    return sorted({k for k in params if k not in ("self", *SET_BY_TRAIN)} | set(TRAIN_KEYS))

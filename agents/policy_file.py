"""Model files read without running code from them: weights as tensors, everything else as JSON.

A stable-baselines3 ``.zip`` keeps its spaces, schedules and class references
as cloudpickle inside its ``data`` entry, and VecNormalize saves a pickle:
loading either runs whatever the file's author put there. For scoring, an
agent needs only the policy's weights and a few plain facts, so this module
reads only those:

* the **policy file** (what ``python -m agents.ship`` writes, the shipped
  agents' format): a zip holding ``policy.pth`` (the policy's ``state_dict``,
  read with ``torch.load(weights_only=True)``) and ``susp_gym_policy.json``
  (algorithm, policy keyword arguments as JSON, feature set, normalisation
  statistics as numbers);
* a **train.py model** (``best_model.zip``, ``last_model.zip``): the zip's
  ``policy.pth`` (weights only) with the algorithm and policy keyword arguments
  from the run's ``config.json``; the ``data`` entry is never read.
  Normalisation statistics come from ``vecnormalize.json``.

Anything else (a model from elsewhere, statistics only as a pickle) needs full
loading, which the caller must ask for explicitly (``trust=True``,
``--trust-model``).
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "susp-gym-policy"
FORMAT_VERSION = 1
META_NAME = "susp_gym_policy.json"
WEIGHTS_NAME = "policy.pth"  # the same entry name as in a stable-baselines3 zip
NORMALIZE_JSON = "vecnormalize.json"
# The activation functions a JSON config may name (policy_kwargs.activation_fn).
ACTIVATIONS = ("relu", "tanh", "elu", "leaky_relu")
TRUST_HINT = (
    "loading it in full runs any code the file carries; if you trust its author, pass --trust-model "
    "(load_agent(..., trust=True))"
)


class UntrustedModelError(ValueError):
    """A model that can only be loaded by running code from its files (cloudpickle, pickle)."""


class RunningStats:
    """VecNormalize's observation statistics as plain arrays (what :class:`agents.agent.Agent` applies)."""

    def __init__(self, mean: Any, var: Any) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        if self.mean.shape != self.var.shape or self.mean.ndim != 1 or not np.all(np.isfinite(self.var)):
            raise ValueError(f"normalisation statistics need equal 1-D mean and var, got {self.mean.shape}")


def normalization_to_json(vec_normalize: Any) -> dict[str, Any]:
    """The observation statistics of a ``VecNormalize`` as a JSON-ready dict."""
    rms = vec_normalize.obs_rms
    return {
        "mean": np.asarray(rms.mean, dtype=float).tolist(),
        "var": np.asarray(rms.var, dtype=float).tolist(),
        "count": float(rms.count),
        "clip_obs": float(vec_normalize.clip_obs),
        "epsilon": float(vec_normalize.epsilon),
    }


def normalization_from_json(data: Any, where: str) -> tuple[RunningStats, float, float]:
    """``(stats, clip_obs, epsilon)`` from :func:`normalization_to_json`'s dict; bad content raises ``ValueError``."""
    try:
        return RunningStats(data["mean"], data["var"]), float(data["clip_obs"]), float(data["epsilon"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: not normalisation statistics ({exc})") from exc


def _open_zip(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{path} is not a model file (a zip): {exc}") from exc


def _read_weights(archive: zipfile.ZipFile, path: Path) -> dict[str, Any]:
    import torch

    if WEIGHTS_NAME not in archive.namelist():
        raise UntrustedModelError(f"{path} holds no {WEIGHTS_NAME}: it cannot be read as weights; {TRUST_HINT}")
    try:
        state = torch.load(io.BytesIO(archive.read(WEIGHTS_NAME)), map_location="cpu", weights_only=True)
    except Exception as exc:  # the restricted unpickler refuses anything but tensors and plain containers
        raise UntrustedModelError(f"{path}: {WEIGHTS_NAME} is not plain weights ({exc}); {TRUST_HINT}") from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{path}: {WEIGHTS_NAME} is not a state_dict of tensors")
    return state


def is_policy_file(path: Path) -> bool:
    """Whether ``path`` is a zip in this module's policy-file format."""
    try:
        with zipfile.ZipFile(path) as archive:
            return META_NAME in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def read_policy_file(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(meta, state_dict)`` of a policy file."""
    with _open_zip(path) as archive:
        try:
            meta = json.loads(archive.read(META_NAME))
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{path}: {META_NAME} is missing or not JSON ({exc})") from exc
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{path}: {META_NAME} is not a {FORMAT} description")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"{path}: {FORMAT} version {meta.get('version')!r}; this code reads {FORMAT_VERSION}")
        return meta, _read_weights(archive, path)


def read_sb3_weights(path: Path) -> dict[str, Any]:
    """The policy ``state_dict`` of a stable-baselines3 zip, without reading its (cloudpickled) ``data``."""
    with _open_zip(path) as archive:
        return _read_weights(archive, path)


def write_policy_file(path: Path, policy: Any, meta: dict[str, Any]) -> None:
    """Write ``policy``'s weights and ``meta`` (JSON-ready) as a policy file, atomically."""
    import torch

    buf = io.BytesIO()
    torch.save({k: v.detach().cpu() for k, v in policy.state_dict().items()}, buf)
    full = {"format": FORMAT, "version": FORMAT_VERSION, **meta}
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(META_NAME, json.dumps(full, indent=2))
        archive.writestr(WEIGHTS_NAME, buf.getvalue())
    tmp.replace(path)


def policy_kwargs_from_json(policy_kwargs: Any) -> dict[str, Any]:
    """A config's JSON ``policy_kwargs`` as constructor arguments (``activation_fn`` by name)."""
    import torch.nn as nn

    if policy_kwargs is None:
        return {}
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a JSON object, got {type(policy_kwargs).__name__}")
    out = dict(policy_kwargs)
    act = out.get("activation_fn")
    if act is not None:
        table = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        if act not in table:
            raise ValueError(f"policy_kwargs.activation_fn must be one of {list(ACTIVATIONS)}, got {act!r}")
        out["activation_fn"] = table[act]
    return out


# What the algorithm's constructor adds to policy_kwargs before it builds the policy (SB3's DDPG is TD3 with
# one critic: ``DDPG.__init__`` sets ``n_critics=1`` unless given), so that the saved weights fit.
ALGO_POLICY_DEFAULTS: dict[str, dict[str, Any]] = {"ddpg": {"n_critics": 1}}


def build_policy(
    algo: str, policy: str, policy_kwargs: Any, n_features: int, state_dict: dict[str, Any], device: str = "cpu"
) -> Any:
    """An SB3 policy of ``algo`` built from plain arguments, with ``state_dict`` loaded (shapes must match)."""
    import torch
    from gymnasium import spaces

    from agents.algos import algo_class

    aliases = getattr(algo_class(algo), "policy_aliases", {})
    if policy not in aliases:
        raise ValueError(f"policy must be one of {list(aliases)} for {algo}, got {policy!r}")
    obs_space = spaces.Box(-np.inf, np.inf, shape=(int(n_features),), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    try:
        kwargs = {**ALGO_POLICY_DEFAULTS.get(algo, {}), **policy_kwargs_from_json(policy_kwargs)}
        net = aliases[policy](obs_space, action_space, lambda _: 0.0, **kwargs)
        net.load_state_dict(state_dict, strict=True)
    except (TypeError, RuntimeError, KeyError) as exc:
        raise ValueError(f"the weights do not fit a {algo} {policy} with policy_kwargs {policy_kwargs}: {exc}") from exc
    net.set_training_mode(False)
    return net.to(torch.device(device))

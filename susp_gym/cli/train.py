"""Train a stable-baselines3 agent on ``QuarterCarActive-v0`` (``susp-train``, or ``python train.py`` in a checkout).

    python train.py --algo sac                       # the shipped SAC agent's command
    python train.py --algo ppo --n-envs 8 --seed 1
    python train.py --algo td3 -p learning_rate=3e-4 -p 'policy_kwargs={"net_arch": [64, 64]}'
    python train.py --algo sac --env-kwargs '{"noise": false}' --total-timesteps 20000
    python train.py --algo sac -p history=3 -p previous_action=true -p action_filter_hz=5
    python train.py --algo sac --env-kwargs '{"road": "mix"}' --eval-env-kwargs '{"road": "mix"}'
    python train.py --resume runs/QuarterCarActive-v0__sac__s0__20261213-213000

Defaults come from ``agents/configs/<algo>.json``; ``--hyperparams FILE`` and
``-p key=value`` (value in JSON) override them. A run directory holds
``config.json`` (everything used, plus the training cost when done), TensorBoard
logs (``tb/``), ``evaluations.jsonl`` (the shared metrics of
:mod:`susp_gym.metrics` on held-out seeds of the selection env, ``--eval-env-kwargs``,
by default the training env, every ``--eval-freq`` steps),
``best_model.zip``, ``last_model.zip``, the replay buffer (off-policy) and, if
used, ``vecnormalize.json`` (the normalisation statistics as JSON). With
``--keep-evaluated``, ``evaluated/<steps>.zip`` keeps the model of every
evaluation, so that the models of a run, and of several runs, can be ranked on
one set of episodes after training (``benchmarks/selection_check.py --evaluated``).

Nothing is lost: the run directory is created exclusively (an existing one is
refused; without ``--out`` a name taken in the same second gets a suffix), and
at every evaluation the model, replay buffer, statistics and evaluations are
written as a checkpoint (each file to a temporary name, then renamed). Ctrl-C
saves a checkpoint too; after a crash or SIGKILL ``--resume RUN_DIR`` continues
from the last checkpoint to the run's ``--total-timesteps``, dropping evaluation
rows newer than it. Every option is checked before the run directory is created;
a start that fails leaves no directory behind. ``--resume`` loads the model and
replay buffer with stable-baselines3's pickle-based loading, which runs code the
files carry: a run directory not created by this user on this machine is
refused unless ``--trust-model`` is given.
"""

from __future__ import annotations

import argparse
import getpass
import json
import math
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

ENV_ID = "QuarterCarActive-v0"
# Reset seeds (the noise and, on a drawn road such as road="mix", the road): scoring
# (evaluate.py, benchmarks, sweeps) uses 0, 1, ...; the periodic evaluation that selects
# the best model uses EVAL_SEED_BASE, ...; training env i of run seed s is seeded
# TRAIN_SEED_BASE + SEED_STRIDE * s + i once and draws its later episodes from that
# generator. The three sets never overlap while scoring uses fewer than EVAL_SEED_BASE
# seeds, selection fewer than TRAIN_SEED_BASE - EVAL_SEED_BASE and a run fewer than
# SEED_STRIDE envs (the last two are checked here).
EVAL_SEED_BASE = 1000
TRAIN_SEED_BASE = 100_000
SEED_STRIDE = 1000
# Means over the evaluation episodes logged to TensorBoard and evaluations.jsonl (names of susp_gym.metrics).
EVAL_KEYS = ("rms_acc", "peak_acc", "peak_rsd", "peak_rtf", "rms_rtf", "rms_force", "return", "steps", "failure_rate")


@dataclass
class TrainConfig:
    """Everything a run depends on; written to ``RUN_DIR/config.json``."""

    algo: str = "sac"
    total_timesteps: int = 100_000
    seed: int = 0
    n_envs: int | None = None  # None: the algorithm's default
    device: str = "cpu"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    eval_env_kwargs: dict[str, Any] | None = None  # the selection env; None (older runs): env_kwargs
    hyperparams: dict[str, Any] = field(default_factory=dict)  # merged: defaults, file, -p overrides
    eval_freq: int = 10_000  # env steps between evaluations
    eval_episodes: int = 5
    select_by: str = "rms_acc"  # the selection key's third term (susp_gym.metrics.SELECT_BY)
    torch_threads: int = 1
    checkpoint_freq: int = 0  # env steps between extra checkpoints (0: at the evaluations, the end and Ctrl-C only)
    keep_evaluated: bool = False  # keep the model of every evaluation in RUN_DIR/evaluated/
    out: str = ""
    command: str = ""


def parse_value(text: str) -> Any:
    """A ``-p`` value: JSON if it parses (numbers, lists, objects, true/null), else the string itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def build_parser() -> argparse.ArgumentParser:
    from agents.algos import ALGOS

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=ALGOS, default="sac")
    p.add_argument("--total-timesteps", type=int, default=None, help="env steps in total (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="seeds the networks, the exploration and the training noise")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: the algorithm's config)")
    p.add_argument("--device", default="cpu", help="torch device (cpu by default)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<env>__<algo>__s<seed>__<time>)")
    p.add_argument("--env-kwargs", default=None, help="JSON object passed to gym.make, e.g. '{\"noise\": false}'")
    p.add_argument(
        "--eval-env-kwargs",
        default=None,
        help='JSON object for the env that selects the best model (default: --env-kwargs), e.g. \'{"road": "mix"}\'',
    )
    p.add_argument("--hyperparams", type=Path, default=None, help="JSON file overriding the algorithm's defaults")
    p.add_argument("-p", "--param", action="append", default=[], metavar="KEY=VALUE", help="override one default")
    p.add_argument("--eval-freq", type=int, default=10_000, help="env steps between evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=5, help="held-out noise seeds per evaluation")
    p.add_argument(
        "--select-by",
        default=None,
        help="the best model's last criterion: rms_acc (mean over the selection episodes, the default) or "
        "rms_ratio (mean per-episode ratio to passive on the same episode, the robustness suite's statistic)",
    )
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads (1: the machine is shared)")
    p.add_argument(
        "--checkpoint-freq", type=int, default=0, help="env steps between checkpoints besides the evaluations (0: none)"
    )
    p.add_argument(
        "--keep-evaluated",
        action="store_true",
        help="keep the model of every evaluation as RUN_DIR/evaluated/<steps>.zip (for ranking after training)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--resume", type=Path, default=None, help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument(
        "--trust-model",
        action="store_true",
        help="with --resume: allow a run directory made by another user or machine (its pickles RUN CODE when loaded)",
    )
    return p


def config_from_args(args: argparse.Namespace, argv: list[str]) -> TrainConfig:
    """Merge defaults, ``--hyperparams`` and ``-p`` into a :class:`TrainConfig`; bad input raises ``ValueError``.

    Everything is checked here, before any directory is created: the
    hyperparameters against the algorithm, the env options against the env,
    the device against this machine.
    """
    from agents.algos import check_hyperparams, default_hyperparams, load_hyperparams_file
    from susp_gym.validation import parse_json_object

    hp = default_hyperparams(args.algo)
    if args.hyperparams is not None:
        hp.update(load_hyperparams_file(args.hyperparams))
    for item in args.param:
        if "=" not in item:
            raise ValueError(f"-p takes KEY=VALUE (value in JSON), got {item!r}")
        key, value = item.split("=", 1)
        hp[key.strip()] = parse_value(value)
    env_kwargs = parse_json_object("--env-kwargs", args.env_kwargs, '{"noise": false}')
    check_env_kwargs("--env-kwargs", env_kwargs)
    if args.eval_env_kwargs is None:
        eval_env_kwargs = json.loads(json.dumps(env_kwargs))  # a copy: selection on the training env
    else:
        eval_env_kwargs = parse_json_object("--eval-env-kwargs", args.eval_env_kwargs, '{"road": "mix"}')
        check_env_kwargs("--eval-env-kwargs", eval_env_kwargs)
    if args.n_envs is not None:
        hp["n_envs"] = args.n_envs
    check_hyperparams(args.algo, hp)
    check_residual(hp, env_kwargs)
    check_same_observation(env_kwargs, eval_env_kwargs)
    total = 100_000 if args.total_timesteps is None else args.total_timesteps
    for name, value, low in (
        ("--total-timesteps", total, 1),
        ("--n-envs", hp.get("n_envs", 1), 1),
        ("--eval-freq", args.eval_freq, 0),
        ("--eval-episodes", args.eval_episodes, 1),
        ("--torch-threads", args.torch_threads, 1),
        ("--checkpoint-freq", args.checkpoint_freq, 0),
    ):
        if not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    # Beyond these the seed sets would overlap (see EVAL_SEED_BASE).
    if hp.get("n_envs", 1) > SEED_STRIDE:
        raise ValueError(f"--n-envs must be at most {SEED_STRIDE} (training seeds of runs would overlap)")
    if args.eval_episodes > TRAIN_SEED_BASE - EVAL_SEED_BASE:
        raise ValueError(f"--eval-episodes must be at most {TRAIN_SEED_BASE - EVAL_SEED_BASE} (seeds would overlap)")
    check_device(args.device)
    select_by = "rms_acc" if args.select_by is None else args.select_by
    check_select_by(select_by)
    return TrainConfig(
        algo=args.algo,
        total_timesteps=total,
        seed=args.seed,
        n_envs=hp.get("n_envs", 1),
        device=args.device,
        env_kwargs=env_kwargs,
        eval_env_kwargs=eval_env_kwargs,
        hyperparams=hp,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        select_by=select_by,
        torch_threads=args.torch_threads,
        checkpoint_freq=args.checkpoint_freq,
        keep_evaluated=args.keep_evaluated,
        command=" ".join(["python", "train.py", *argv]),
    )


def check_select_by(select_by: str) -> None:
    """``--select-by`` names a selection criterion of :data:`susp_gym.metrics.SELECT_BY`."""
    from susp_gym.metrics import SELECT_BY

    if select_by not in SELECT_BY:
        raise ValueError(f"--select-by must be one of {list(SELECT_BY)}, got {select_by!r}")


def check_residual(hp: dict[str, Any], env_kwargs: dict[str, Any] | None = None) -> None:
    """A residual agent's base law must be a classical controller name (``-p residual=dlqr``) whose observation
    the training env gives (``env_kwargs``): the road preview of ``mpc-preview``, the filter of ``mpc-preview-smooth``.
    """
    from agents.features import MemorySpec, residual_class

    spec = MemorySpec.from_json(hp)
    cls = residual_class(spec)
    if cls is None:
        return
    if cls.filters_force and spec.action_filter_hz is not None:
        raise ValueError(
            f"-p residual={cls.name} low-passes its own force, and action_filter_hz would filter it a second "
            "time; use residual=mpc-preview with its weights and action_filter_hz (the shipped smooth agents' "
            "configuration), or drop action_filter_hz"
        )
    if env_kwargs is None:
        return
    from susp_gym.cli.evaluate import observation_options  # what evaluate.py would add to the env for the law
    from susp_gym.envs.config import EnvConfig

    try:
        need = observation_options(cls.name, env_kwargs)
    except ValueError as exc:
        raise ValueError(f"-p residual={cls.name}: {exc}") from None
    if "preview_seconds" in need:
        raise ValueError(
            f"-p residual={cls.name}: the base law needs the road preview; give preview_seconds > 0 "
            "(e.g. 0.5) in --env-kwargs"
        )
    if "filter" in need:
        got = EnvConfig.from_kwargs(dict(env_kwargs)).filter
        raise ValueError(
            f"-p residual={cls.name}: the base law observes the {need['filter']!r} filter's estimate; give "
            f'"filter": "{need["filter"]}" in --env-kwargs (got {got!r})'
        )


def check_same_observation(env_kwargs: dict[str, Any], eval_env_kwargs: dict[str, Any]) -> None:
    """The selection env must give the agent the observation it trains on: the same preview and filter."""
    from susp_gym.envs.config import EnvConfig

    train, select = (EnvConfig.from_kwargs(dict(kw)) for kw in (env_kwargs, eval_env_kwargs))
    if train.preview_steps != select.preview_steps:
        raise ValueError(
            f"--eval-env-kwargs: the selection env gives {select.preview_steps} road-preview samples per "
            f"observation, the training env {train.preview_steps}; an agent sees the preview it trains with, "
            "so give both the same preview_seconds (and dt)"
        )
    if train.filter != select.filter:
        raise ValueError(
            f"--eval-env-kwargs: the selection env's filter is {select.filter!r}, the training env's "
            f"{train.filter!r}; an agent observes the estimate of the filter it trains with, so give both the same"
        )


def check_env_kwargs(option: str, env_kwargs: dict[str, Any]) -> None:
    """The env's own checks of ``gym.make`` kwargs, as one ``ValueError`` naming ``option``."""
    from susp_gym.envs.config import EnvConfig

    try:
        EnvConfig.from_kwargs(dict(env_kwargs))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{option}: {exc}") from None


def memory_spec(cfg: TrainConfig) -> Any:
    """The agent's memory (:class:`agents.features.MemorySpec`): the hyperparameters; the env's dt, preview, filter."""
    from agents.features import MemorySpec
    from susp_gym.envs.config import EnvConfig

    env = EnvConfig.from_kwargs(dict(cfg.env_kwargs))
    return MemorySpec.from_json(cfg.hyperparams, dt=env.dt, preview=env.preview_steps, filter=env.filter)


def selection_env_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The kwargs of the env that selects the best model: ``eval_env_kwargs``, else the training env's."""
    return dict(cfg.env_kwargs if cfg.eval_env_kwargs is None else cfg.eval_env_kwargs)


def check_device(device: str) -> None:
    """A torch device this machine has (``cuda`` without CUDA, or a misspelt name, raises ``ValueError``)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"--device must be a torch device such as cpu or cuda, got {device!r}") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: CUDA is not available on this machine (torch {torch.__version__})")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"--device {device}: MPS is not available on this machine")
    if dev.type not in ("cpu", "cuda", "mps"):
        raise ValueError(f"--device must be cpu, cuda or mps, got {device!r}")


def make_train_env(cfg: TrainConfig, normalize: bool, run_dir: Path | None = None, feature_set: str = "full") -> Any:
    """The training VecEnv: the native batched env when available, else DummyVecEnv; then features."""
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import susp_gym  # noqa: F401  (registers the env)
    from agents.features import base_law
    from agents.policy_file import NORMALIZE_JSON
    from agents.vec_env import FeatureVecEnv

    n_envs = int(cfg.n_envs or 1)
    base_seed = TRAIN_SEED_BASE + SEED_STRIDE * cfg.seed
    from susp_gym.sb3 import make_sb3_vec_env

    if n_envs > 1:  # the native batched env: one parallel kernel call for all cars
        # Same seeds (car i: base_seed + i) and numbers as make_vec_env below; VecMonitor included.
        venv = make_sb3_vec_env(n_envs, seed=base_seed, **cfg.env_kwargs)
    else:
        venv = make_vec_env(lambda: gym.make(ENV_ID, **cfg.env_kwargs), n_envs=n_envs, seed=base_seed)
    rate = float(cfg.hyperparams.get("force_rate_penalty", 0.0))
    spec = memory_spec(cfg)
    # A residual agent's base law, from the nominal model of the training env (the same for every car).
    base = base_law(spec, gym.make(ENV_ID, **cfg.env_kwargs)) if spec.residual is not None else None
    venv = FeatureVecEnv(venv, feature_set, memory=spec, force_rate_penalty=rate, base=base)
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
        stats = run_dir / NORMALIZE_JSON if run_dir is not None else None
        if stats is not None and stats.is_file():  # resumed: the statistics as saved (JSON, not VecNormalize's pickle)
            data = json.loads(stats.read_text())
            venv.obs_rms.mean = np.asarray(data["mean"], dtype=np.float64)
            venv.obs_rms.var = np.asarray(data["var"], dtype=np.float64)
            venv.obs_rms.count = float(data["count"])
    return venv


def make_callbacks(cfg: TrainConfig, run_dir: Path, progress: bool) -> list[Any]:
    """Periodic held-out evaluation (shared metrics, best model) and the progress bar."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.agent import Agent
    from susp_gym.evaluation import run_episodes
    from susp_gym.metrics import aggregate, episode_metrics, selection_key, selection_row

    class EvalMetricsCallback(BaseCallback):
        """Every ``eval_freq`` env steps: score the deterministic policy on held-out seeds of the selection env.

        The best model is the one with the fewest episodes that ended early, then
        the fewest outside the limits (ended early, or |RSD| >= 1, or |RTF| >= 1:
        the benchmark's criterion), then the lowest mean RMS body acceleration over
        the episodes that ran to the end, or with ``--select-by rms_ratio`` the lowest
        mean ratio to passive's on the same episode (:func:`susp_gym.metrics.selection_key`),
        on seeds the benchmark never uses, on the env of ``--eval-env-kwargs`` (by
        default the training env). On roads where every
        model leaves the limits sometimes (the passive car lifts the tire on the
        rough draws of ``road="mix"``) it is still the one that leaves them least.
        A residual agent is also evaluated before its first update.
        """

        def __init__(self) -> None:
            super().__init__()
            self.memory = memory_spec(cfg)
            self.last_eval = 0
            self.best = (math.inf, math.inf, math.inf)  # the best model's selection_key
            self.log_path = run_dir / "evaluations.jsonl"
            self.reference: list[dict[str, Any]] | None = None  # passive on the selection episodes (rms_ratio)

        def _on_training_start(self) -> None:
            self.last_eval = (self.num_timesteps // cfg.eval_freq) * cfg.eval_freq if cfg.eval_freq else 0
            # Resumed: the rows up to the checkpoint (trim_evaluations dropped later ones); keep the best so far.
            for row in read_evaluations(self.log_path):
                self.best = min(self.best, selection_key(row))
            if cfg.eval_freq and self.num_timesteps == 0 and self.memory.residual is not None:
                self.evaluate()  # untrained, a residual agent is its base law (zeroed action layer): a candidate too

        def _on_step(self) -> bool:
            if cfg.eval_freq and self.num_timesteps - self.last_eval >= cfg.eval_freq:
                self.last_eval = self.num_timesteps
                self.evaluate()
            return True

        def evaluate(self) -> dict[str, Any]:
            venv = self.model.get_env()
            vn = venv if isinstance(venv, VecNormalize) else None
            agent = Agent(
                self.model,
                obs_rms=vn.obs_rms if vn else None,
                clip_obs=vn.clip_obs if vn else 10.0,
                feature_set=str(cfg.hyperparams.get("features", "full")),
                memory=self.memory,
            )
            seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + cfg.eval_episodes)
            # The cars of the batched env, as evaluate() runs them: the same numbers as one env per episode.
            rows = [
                episode_metrics(t)
                for t in run_episodes(agent.with_env, seeds, selection_env_kwargs(cfg), env_id=ENV_ID)
            ]
            if cfg.select_by == "rms_ratio" and self.reference is None:  # passive is deterministic: run it once
                from baselines import Passive

                self.reference = [
                    episode_metrics(t)
                    for t in run_episodes(Passive.from_env, seeds, selection_env_kwargs(cfg), env_id=ENV_ID)
                ]
            s = aggregate(rows)
            keys = (*EVAL_KEYS, "max_peak_rsd", "max_peak_rtf")
            for k in keys:
                self.logger.record(f"eval/{k}", s[k])
            row = {"timesteps": self.num_timesteps, **{k: s[k] for k in keys}, **selection_row(rows, self.reference)}
            if "rms_ratio_completed" in row:
                self.logger.record("eval/rms_ratio", row["rms_ratio_completed"])
                if row["ratio_episodes"] == 0:
                    print(
                        "warning: --select-by rms_ratio: no selection episode that both this model and passive "
                        "completed (with RMS > 0); the ratio is infinite and ranks nothing",
                        file=sys.stderr,
                    )
            rows = [r for r in read_evaluations(self.log_path) if r["timesteps"] < self.num_timesteps]
            atomic_write_text(self.log_path, "".join(json.dumps(r) + "\n" for r in [*rows, row]))
            best = selection_key(row) < self.best
            if best:
                self.best = selection_key(row)
                save_model(self.model, run_dir / "best_model.zip", vn, run_dir / "best_model.vecnormalize.json")
            if cfg.keep_evaluated:
                keep = evaluated_path(run_dir, self.num_timesteps)
                keep.parent.mkdir(exist_ok=True)
                save_model(self.model, keep, vn, keep.with_name(f"{keep.stem}.vecnormalize.json"))
            save_last(self.model, run_dir)  # the checkpoint --resume continues from
            print(
                f"eval @ {self.num_timesteps}: rms_acc {s['rms_acc']:.4f} peak_acc {s['peak_acc']:.3f} "
                f"peak_rsd {s['peak_rsd']:.3f} peak_rtf {s['peak_rtf']:.3f} failures {s['failure_rate']:.0%}"
                + (f" ratio to passive {row['rms_ratio_completed']:.4f}" if "rms_ratio_completed" in row else "")
                + ("  (best)" if best else ""),
                flush=True,
            )
            return row

    class TqdmCallback(BaseCallback):
        def _on_training_start(self) -> None:
            from tqdm import tqdm

            self.bar = tqdm(total=cfg.total_timesteps, initial=self.num_timesteps, unit="step", mininterval=5.0)

        def _on_step(self) -> bool:
            self.bar.update(self.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    class CheckpointCallback(BaseCallback):
        # A checkpoint every cfg.checkpoint_freq env steps, so that a killed run (a sweep's trial) loses little.
        def _on_training_start(self) -> None:
            self.last_save = (self.num_timesteps // cfg.checkpoint_freq) * cfg.checkpoint_freq

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last_save >= cfg.checkpoint_freq:
                self.last_save = self.num_timesteps
                save_last(self.model, run_dir)
            return True

    callbacks: list[Any] = [EvalMetricsCallback()]
    if cfg.checkpoint_freq:
        callbacks.append(CheckpointCallback())
    if progress:
        callbacks.append(TqdmCallback())
    return callbacks


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename: a crash leaves the old file or the new."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _atomic_save(save: Any, path: Path) -> None:
    """``save(tmp)`` then rename to ``path`` (SB3's savers take the file name to write)."""
    tmp = path.with_name(f".tmp.{path.name}")  # SB3 adds .zip to names without it: keep the suffix last
    save(tmp)
    os.replace(tmp, path)


def read_evaluations(path: Path) -> list[dict[str, Any]]:
    """The rows of ``evaluations.jsonl`` (none if absent); a torn last line is dropped."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


def save_model(model: Any, path: Path, vec_normalize: Any = None, stats_path: Path | None = None) -> None:
    """Save a model (and its normalisation statistics as JSON), each file atomically."""
    from agents.policy_file import normalization_to_json

    if vec_normalize is not None and stats_path is not None:
        atomic_write_text(stats_path, json.dumps(normalization_to_json(vec_normalize)))
    _atomic_save(model.save, path)


def save_last(model: Any, run_dir: Path) -> None:
    """The checkpoint: replay buffer (off-policy), normalisation statistics, then the model, each atomically."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.policy_file import NORMALIZE_JSON

    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        _atomic_save(model.save_replay_buffer, run_dir / "replay_buffer.pkl")
    venv = model.get_env()
    vn = venv if isinstance(venv, VecNormalize) else None
    save_model(model, run_dir / "last_model.zip", vn, run_dir / NORMALIZE_JSON)


def evaluated_path(run_dir: Path, timesteps: int) -> Path:
    """Where ``--keep-evaluated`` keeps the model evaluated at ``timesteps`` (zero-padded: names sort as steps)."""
    from agents.agent import EVALUATED_DIR

    return run_dir / EVALUATED_DIR / f"{timesteps:010d}.zip"


def trim_evaluations(run_dir: Path, timesteps: int) -> int:
    """Drop evaluation rows after ``timesteps`` (the checkpoint resumed from) and repeated rows; returns how many.

    Models kept by ``--keep-evaluated`` after ``timesteps`` go too: the resumed run evaluates those steps again.
    """
    from agents.agent import EVALUATED_DIR

    for kept_model in sorted((run_dir / EVALUATED_DIR).glob("*.zip")):
        if kept_model.stem.isdigit() and int(kept_model.stem) > timesteps:
            kept_model.unlink()
            kept_model.with_name(f"{kept_model.stem}.vecnormalize.json").unlink(missing_ok=True)
    path = run_dir / "evaluations.jsonl"
    rows = read_evaluations(path)
    kept: dict[int, dict[str, Any]] = {}
    for row in rows:
        if row.get("timesteps", timesteps + 1) <= timesteps:
            kept.setdefault(row["timesteps"], row)
    if len(kept) != len(rows) or (path.is_file() and len(path.read_text().splitlines()) != len(rows)):
        atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in kept.values()))
    return len(rows) - len(kept)


def creator() -> dict[str, Any]:
    """Who made a run directory: recorded in config.json and checked by ``--resume``."""
    return {
        "user": getpass.getuser(),
        "uid": os.getuid() if hasattr(os, "getuid") else None,
        "host": socket.gethostname(),
    }


def foreign_run(run_dir: Path, record: dict[str, Any]) -> str | None:
    """Why ``run_dir`` may not be this user's own (a reason), or None when it was made here by this user."""
    me = creator()
    made = record.get("created_by")
    if not isinstance(made, dict):
        return "its config.json does not say who created it"
    if made.get("uid") != me["uid"] or made.get("host") != me["host"]:
        return f"it was created by {made.get('user')!r} on {made.get('host')!r}, not {me['user']!r} on {me['host']!r}"
    if me["uid"] is not None:
        for path in (run_dir, run_dir / "config.json", run_dir / "last_model.zip", run_dir / "replay_buffer.pkl"):
            if path.exists() and path.stat().st_uid != me["uid"]:
                return f"{path} belongs to another user (uid {path.stat().st_uid})"
    return None


def create_run_dir(path: Path | None, cfg: TrainConfig) -> Path:
    """Create the run directory exclusively: ``path`` must not exist; the default name gets a suffix if taken."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.mkdir()  # FileExistsError if another run took it meanwhile
        return path
    base = Path("runs") / run_name(cfg)
    base.parent.mkdir(parents=True, exist_ok=True)
    for i in range(1, 1000):
        cand = base if i == 1 else base.with_name(f"{base.name}-{i}")
        try:
            cand.mkdir()
        except FileExistsError:
            continue
        return cand
    raise ValueError(f"cannot find a free run directory name next to {base}")


def git_commit() -> str | None:
    """The repository's HEAD commit (with ``+dirty`` if train.py, agents/ or susp_gym/ differ from it), or None."""
    root = Path(__file__).resolve().parents[2]  # the checkout holding susp_gym/cli/train.py
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "train.py", "agents", "susp_gym"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def run_name(cfg: TrainConfig) -> str:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{ENV_ID}__{cfg.algo}__s{cfg.seed}__{stamp}"


def build_model(cfg: TrainConfig, run_dir: Path, resume: bool) -> Any:
    """The training env and the model (new, or the run's last checkpoint); options errors raise ``ValueError``."""
    import torch

    import susp_gym  # noqa: F401  (registers the env)
    from agents.algos import algo_class, model_kwargs, split_hyperparams

    torch.set_num_threads(cfg.torch_threads)
    train_opts, kwargs = split_hyperparams(cfg.hyperparams)
    feature_set = str(train_opts["features"])
    venv = make_train_env(cfg, bool(train_opts["normalize"]), run_dir if resume else None, feature_set)
    cls = algo_class(cfg.algo)
    if resume:
        model = cls.load(run_dir / "last_model.zip", env=venv, device=cfg.device, tensorboard_log=str(run_dir / "tb"))
        buf = run_dir / "replay_buffer.pkl"
        if buf.is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buf)
        return model
    kw = model_kwargs(cfg.algo, kwargs, float(train_opts["action_noise_std"]))
    policy = kw.pop("policy", "MlpPolicy")
    try:
        tb = str(run_dir / "tb")
        model = cls(policy, venv, seed=cfg.seed, device=cfg.device, tensorboard_log=tb, verbose=0, **kw)
    except (TypeError, ValueError, AssertionError, RuntimeError) as exc:  # SB3's and torch's checks (a layer < 1)
        raise ValueError(f"the hyperparameters do not make a {cfg.algo} model: {exc}") from exc
    # SB3's set_random_seed re-seeds the env with the model's seed (env i: cfg.seed + i), which would put
    # runs s and s + 1 on 7 of the same 8 streams and on the scoring seeds: restore the run's own seeds.
    venv.seed(TRAIN_SEED_BASE + SEED_STRIDE * cfg.seed)
    if train_opts["residual"] is not None:
        zero_action_layer(model)
    return model


def zero_action_layer(model: Any) -> None:
    """Zero the last layer of the policy's action output, so that a new residual agent starts as its base law.

    SAC and TQC: the actor's ``mu`` (its mean, before the tanh); TD3 and DDPG: the
    last linear layer of ``mu`` (actor and target); PPO and A2C: ``action_net``
    (its mean; the log std is the config's). The layers before stay random, so the
    gradient is not zero (residual policy learning, Silver et al. 2018, zero-initialise
    the residual likewise).
    """
    import torch

    policy = model.policy
    layers = []
    if hasattr(policy, "action_net"):
        layers.append(policy.action_net)
    for actor in (getattr(policy, "actor", None), getattr(policy, "actor_target", None)):
        if actor is not None:
            layers.append([m for m in actor.mu.modules() if isinstance(m, torch.nn.Linear)][-1])
    if not layers:
        raise ValueError(f"no action layer found in {type(policy).__name__} to start the residual agent from zero")
    with torch.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()


def train(
    cfg: TrainConfig, run_dir: Path, resume: bool = False, progress: bool = True, model: Any = None
) -> dict[str, Any]:
    """Train (or continue) a run; returns the training record written into ``config.json``.

    ``model`` is the one :func:`build_model` made (built here when None).
    """
    import stable_baselines3 as sb3
    import torch

    if model is None:
        model = build_model(cfg, run_dir, resume)
    record_path = run_dir / "config.json"
    record: dict[str, Any] = json.loads(record_path.read_text()) if resume else {"created_by": creator()}
    record.update(asdict(cfg))
    record["memory"] = memory_spec(cfg).to_json()  # what agents.load_agent rebuilds the agent's memory from
    record["versions"] = {
        "python": platform.python_version(),
        "stable_baselines3": sb3.__version__,
        "torch": torch.__version__,
        "git_commit": git_commit(),
    }
    if resume:
        dropped = trim_evaluations(run_dir, model.num_timesteps)
        if dropped:
            print(f"dropped {dropped} evaluation row(s) after the checkpoint at {model.num_timesteps} steps")
    atomic_write_text(record_path, json.dumps(record, indent=2, default=str))

    remaining = cfg.total_timesteps - model.num_timesteps
    callbacks = make_callbacks(cfg, run_dir, progress)
    start_steps = model.num_timesteps
    t0 = time.perf_counter()
    interrupted = False
    print(f"training {cfg.algo} in {run_dir} ({model.num_timesteps} -> {cfg.total_timesteps} steps)", flush=True)
    try:
        if remaining > 0:
            model.learn(remaining, callback=callbacks, reset_num_timesteps=not resume, tb_log_name="run")
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: saving the model", flush=True)
    wall = time.perf_counter() - t0
    save_last(model, run_dir)
    steps = model.num_timesteps - start_steps
    sessions = record.get("sessions", [])
    sessions.append({"steps": steps, "wall_time_s": round(wall, 1), "interrupted": interrupted})
    record["sessions"] = sessions
    record["timesteps_done"] = int(model.num_timesteps)
    record["wall_time_s"] = round(sum(s["wall_time_s"] for s in sessions), 1)
    record["steps_per_s"] = round(sum(s["steps"] for s in sessions) / max(record["wall_time_s"], 1e-9), 1)
    record["interrupted"] = interrupted
    record["cpu"] = platform.processor() or platform.machine()
    if not (run_dir / "best_model.zip").is_file():
        # No evaluation yet (--eval-freq 0 or a run shorter than it): the last model is the best there is.
        shutil.copyfile(run_dir / "last_model.zip", run_dir / ".tmp.best_model.zip")
        os.replace(run_dir / ".tmp.best_model.zip", run_dir / "best_model.zip")
        if (run_dir / "vecnormalize.json").is_file():
            shutil.copyfile(run_dir / "vecnormalize.json", run_dir / "best_model.vecnormalize.json")
    atomic_write_text(record_path, json.dumps(record, indent=2, default=str))
    print(
        f"{'stopped' if interrupted else 'done'}: {model.num_timesteps} steps, {wall:.0f} s this session "
        f"({steps / max(wall, 1e-9):.0f} steps/s); models in {run_dir}",
        flush=True,
    )
    return record


def resume_config(args: argparse.Namespace, argv: list[str]) -> TrainConfig:
    """The saved configuration of ``--resume RUN_DIR``, checked; a bad or foreign directory raises ``ValueError``."""
    run_dir = args.resume
    cfg_path = run_dir / "config.json"
    if not run_dir.is_dir():
        raise ValueError(f"--resume {run_dir}: no such run directory")
    if not cfg_path.is_file():
        raise ValueError(f"--resume {run_dir}: not a run directory (no config.json)")
    if not (run_dir / "last_model.zip").is_file():
        raise ValueError(f"--resume {run_dir}: no checkpoint yet (last_model.zip is written at the first evaluation)")
    try:
        saved = json.loads(cfg_path.read_text())
        if not isinstance(saved, dict):
            raise ValueError("not a JSON object")
        fields = TrainConfig.__dataclass_fields__
        cfg = TrainConfig(**{k: v for k, v in saved.items() if k in fields})
        if cfg.eval_env_kwargs is None:  # a run from before --eval-env-kwargs: it selected on its training env
            cfg.eval_env_kwargs = dict(cfg.env_kwargs)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--resume {run_dir}: config.json is not a train.py record ({exc})") from exc
    reason = foreign_run(run_dir, saved)
    if reason is not None:
        if not args.trust_model:
            raise ValueError(
                f"--resume {run_dir}: {reason}; resuming unpickles its model and replay buffer, which runs any "
                "code they carry; pass --trust-model if you trust whoever made it"
            )
        print(f"warning: --resume {run_dir}: {reason}; loading it anyway (--trust-model)", file=sys.stderr)
    if args.select_by is not None and args.select_by != cfg.select_by:
        raise ValueError(
            f"--resume {run_dir}: the run selects its best model by {cfg.select_by}; a resumed run keeps its "
            f"criterion (got --select-by {args.select_by})"
        )
    if args.total_timesteps is not None:
        if args.total_timesteps < 1:
            raise ValueError(f"--total-timesteps must be an integer >= 1, got {args.total_timesteps}")
        cfg.total_timesteps = args.total_timesteps
    check_device(cfg.device)
    cfg.command = saved.get("command", "") + " | python train.py " + " ".join(argv)
    return cfg


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    # A SIGINT from another process (or Ctrl-C) must reach learn() as KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from susp_gym.validation import check_output_dir

    if args.resume is not None:
        try:
            cfg = resume_config(args, argv)
            model = build_model(cfg, args.resume, resume=True)
        except ValueError as exc:
            parser.error(str(exc))
        train(cfg, args.resume, resume=True, progress=not args.no_progress, model=model)
        return 0
    try:
        cfg = config_from_args(args, argv)
        if args.out is not None:
            check_output_dir("--out", args.out, must_not_exist=True)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        run_dir = create_run_dir(args.out, cfg)
    except (OSError, ValueError) as exc:
        parser.error(f"--out: cannot create the run directory: {exc}")
    cfg.out = str(run_dir)
    try:
        model = build_model(cfg, run_dir, resume=False)
    except BaseException as exc:
        shutil.rmtree(run_dir, ignore_errors=True)  # a failed start leaves nothing behind
        if isinstance(exc, ValueError):
            parser.error(str(exc))
        raise
    try:
        train(cfg, run_dir, progress=not args.no_progress, model=model)
    except BaseException:
        if not (run_dir / "last_model.zip").is_file():  # failed before its first checkpoint: nothing to keep
            shutil.rmtree(run_dir, ignore_errors=True)
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())

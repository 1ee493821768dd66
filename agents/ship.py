"""Copy a trained model into ``agents/trained/`` as a small file, with its record beside it.

    python -m agents.ship runs/QuarterCarActive-v0__sac__s0__20261213-212230 --name sac

Writes ``agents/trained/<name>.zip`` as a policy file (:mod:`agents.policy_file`:
the policy's weights and JSON, no pickle; the run's ``best_model.zip`` by default,
read the same safe way, its VecNormalize statistics included), and ``<name>.json``:
the training command, seed, steps, wall time and steps per second from the run's
``config.json``, and the evaluation figures of
:func:`susp_gym.evaluation.evaluate` over ``--episodes`` seeds from 0 on
``--env-kwargs`` (default: the paper road, the benchmark's scoring road, whatever
the run trained on).
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from agents.agent import CONFIG_NAME, TRAINED_DIR, Agent, load_agent
from agents.policy_file import write_policy_file

REPORT_KEYS = (
    "rms_acc", "peak_acc", "peak_rsd", "peak_rtf", "rms_rtf", "rms_force", "return", "failure_rate",
    "max_peak_rsd", "max_peak_rtf",
)  # fmt: skip


def write_agent_file(agent: Agent, dst: Path, algo: str, hyperparams: dict[str, Any], name: str) -> None:
    """Write a loaded agent as a policy file: weights; policy arguments, features, memory and normalisation as JSON."""
    normalization = None
    if agent.obs_rms is not None:
        normalization = {
            "mean": np.asarray(agent.obs_rms.mean, dtype=float).tolist(),
            "var": np.asarray(agent.obs_rms.var, dtype=float).tolist(),
            "clip_obs": agent.clip_obs,
            "epsilon": agent.epsilon,
        }
    policy = getattr(agent.model, "policy", agent.model)  # an SB3 model (trusted load) or its policy
    meta = {
        "name": name,
        "algo": algo,
        "policy": hyperparams.get("policy", "MlpPolicy"),
        "policy_kwargs": hyperparams.get("policy_kwargs") or {},
        "features": agent.feature_set,
        "memory": agent.memory.to_json(),  # history, previous action, action filter (agents.features.MemorySpec)
        "normalization": normalization,
    }
    write_policy_file(dst, policy, meta)


def ship(
    run_dir: Path,
    name: str,
    model_file: str = "best_model.zip",
    episodes: int = 5,
    machine: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Ship ``run_dir/model_file`` as agent ``name``; returns the record written to ``<name>.json``.

    ``env_kwargs`` is the env of the recorded evaluation (None: the paper road), to which the preview
    and filter the agent observes are added where it does not set them.
    """
    import gymnasium as gym

    from agents.features import check_observation
    from susp_gym.evaluation import evaluate
    from susp_gym.metrics import best_checkpoint

    record = json.loads((run_dir / CONFIG_NAME).read_text())
    agent = load_agent(run_dir / model_file)  # weights and JSON only
    score_kwargs = {**agent.memory.observation_kwargs(), **(env_kwargs or {})}  # the preview and filter it observes
    check_observation(agent.memory, gym.make("QuarterCarActive-v0", **score_kwargs), name)  # before writing
    TRAINED_DIR.mkdir(parents=True, exist_ok=True)
    dst = TRAINED_DIR / f"{name}.zip"
    write_agent_file(agent, dst, record["algo"], record["hyperparams"], name)

    evals = []
    log = run_dir / "evaluations.jsonl"
    if log.is_file():
        evals = [json.loads(line) for line in log.read_text().splitlines()]
    res = evaluate(name, lambda env: load_agent(dst, env), env_kwargs=score_kwargs, episodes=episodes, seed=0)
    evaluation = {k: res.summary[k] for k in REPORT_KEYS}
    evaluation.update({f"{k}_std": res.summary[f"{k}_std"] for k in REPORT_KEYS if f"{k}_std" in res.summary})
    evaluation["episodes"] = episodes
    evaluation["env_kwargs"] = score_kwargs
    evaluation["seeds"] = f"0..{episodes - 1}"
    best_at = best_checkpoint(evals) if model_file == "best_model.zip" else None  # train.py's rule
    out = {
        "name": name,
        "algo": record["algo"],
        "command": record["command"],
        "seed": record["seed"],
        "total_timesteps": record["total_timesteps"],
        "timesteps_done": record["timesteps_done"],
        "model": model_file,
        "model_saved_at_timesteps": best_at if model_file == "best_model.zip" else record["timesteps_done"],
        "wall_time_s": record["wall_time_s"],
        "steps_per_s": record["steps_per_s"],
        "cpu": record.get("cpu"),
        "machine": machine,
        "torch_threads": record.get("torch_threads"),
        "env_kwargs": record["env_kwargs"],
        "eval_env_kwargs": record.get("eval_env_kwargs"),
        "select_by": record.get("select_by", "rms_acc"),  # absent: a run from before --select-by
        "hyperparams": record["hyperparams"],
        "versions": record.get("versions"),
        "evaluation": evaluation,
        "training_evaluations": evals,
        "shipped": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    (TRAINED_DIR / f"{name}.json").write_text(json.dumps(out, indent=2) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a train.py run directory")
    parser.add_argument("--name", required=True, help="shipped name, e.g. sac")
    parser.add_argument("--model", default="best_model.zip", help="model file in the run (best_model.zip)")
    parser.add_argument("--episodes", type=int, default=5, help="evaluation noise seeds (0, 1, ...)")
    parser.add_argument("--machine", default=None, help="what the run shared its machine with, for the record")
    parser.add_argument("--env-kwargs", default=None, help="JSON env kwargs of the recorded evaluation (paper road)")
    args = parser.parse_args(argv)
    if not (args.run_dir / CONFIG_NAME).is_file():
        parser.error(f"{args.run_dir} is not a run directory (no {CONFIG_NAME})")
    from susp_gym.validation import parse_json_object

    env_kwargs = parse_json_object("--env-kwargs", args.env_kwargs, '{"road": "iso8608-C"}')
    try:
        out = ship(args.run_dir, args.name, args.model, args.episodes, args.machine, env_kwargs)
    except ValueError as exc:  # an env that is not the agent's observation, a bad option: nothing written
        parser.error(str(exc))
    ev = out["evaluation"]
    print(
        f"shipped {TRAINED_DIR / (args.name + '.zip')}: rms_acc {ev['rms_acc']:.4f}, peak_acc {ev['peak_acc']:.4f}, "
        f"max peak_rsd {ev['max_peak_rsd']:.3f}, max peak_rtf {ev['max_peak_rtf']:.3f}, "
        f"failures {ev['failure_rate']:.0%} over {args.episodes} seeds"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

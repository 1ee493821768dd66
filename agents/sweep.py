"""Sweeps over seeds and settings: every trial a ``train.py`` run, executed by Ray Tune.

    python sweep.py --algo sac --seeds 0-4                       # 5 seeds, this machine's cores
    python sweep.py --algo sac,td3 --seeds 0-2 -p learning_rate=1e-3,3e-4 --total-timesteps 20000
    python sweep.py --algo sac --seeds 0-4 -r acc=1,3 -e speed=15,25 --out sweeps/weights
    python sweep.py --algo sac --seeds 0-4 --env-kwargs '{"road": "mix"}' --eval-env-kwargs '{"road": "mix"}'
    python sweep.py --algo sac --seeds 0-4 --address auto        # an existing Ray cluster
    python sweep.py --resume sweeps/weights                      # continue an interrupted sweep

The grid is the product of every ``-p`` (hyperparameters), ``-r`` (reward
weights) and ``-e`` (env kwargs) list, for each ``--algo``; each point of it (a
*configuration*) runs once per seed. A sweep directory holds ``spec.json`` (the
trials and settings), ``runs/<trial>/`` (each a normal ``train.py`` run
directory), ``trials/<trial>/`` (``train.log`` and ``result.json``: the held-out
score of the selected model, or the error), ``sweep.json`` and
``learning_curves.png`` (statistics over seeds, :mod:`agents.sweep_stats`).
``docs/SWEEPS.md`` explains the statistics.

Each trial runs ``python -m susp_gym.cli.train`` (train.py) in a subprocess of its Ray worker rather
than calling train.py's functions in-process: the trial is then exactly a
train.py run (same command line in ``config.json``, same Ctrl-C save), the
thread limits of numba and torch are set before either is imported, and a
crash in one trial fails that trial only, with its log.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

SPEC_NAME = "spec.json"
RESULT_NAME = "result.json"
# Ray's object store holds only the small result dicts of the trials.
OBJECT_STORE_BYTES = 100 * 1024**2
CONNECT_TIMEOUT_S = 25.0
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


class SweepError(ValueError):
    """Bad sweep input or an unusable Ray cluster, found before any trial starts."""


# ---------------------------------------------------------------- the grid


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,2,5"`` or ``"0-2,7"`` as a list of distinct seeds (>= 0), in order."""
    seeds: list[int] = []
    try:
        for part in filter(None, (x.strip() for x in text.split(","))):
            lo, dash, hi = part.partition("-")
            seeds.extend(range(int(lo), int(hi) + 1) if dash else [int(lo)])
    except ValueError:
        raise SweepError(f"--seeds takes seeds >= 0 and ranges such as 0-4 or 0,2,5, got {text!r}") from None
    if not seeds:
        raise SweepError(f"--seeds names no seed: {text!r}")
    return list(dict.fromkeys(seeds))


def parse_axis(item: str, flag: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2`` as ``(KEY, [V1, V2])``; values in JSON (``1e-3,3e-4``, ``{"a": 1},{"a": 2}``) or bare strings."""
    from susp_gym.cli.train import parse_value

    if "=" not in item:
        raise SweepError(f"{flag} takes KEY=V1,V2,... (values in JSON), got {item!r}")
    key, text = (s.strip() for s in item.split("=", 1))
    try:  # the whole list as JSON keeps commas inside objects and lists
        values = json.loads(f"[{text}]")
    except json.JSONDecodeError:
        values = [parse_value(v.strip()) for v in text.split(",")]
    if not key or not values:
        raise SweepError(f"{flag} takes KEY=V1,V2,... with at least one value, got {item!r}")
    return key, values


def _label(algo: str, point: dict[str, Any]) -> str:
    return " ".join([algo, *(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in point.items())])


def build_trials(
    algos: list[str],
    seeds: list[int],
    hyperparams: list[tuple[str, list[Any]]],
    reward_weights: list[tuple[str, list[Any]]],
    env_grid: list[tuple[str, list[Any]]],
    env_kwargs: dict[str, Any],
) -> list[dict[str, Any]]:
    """The trials of the grid: one per algorithm x hyperparameters x reward weights x env kwargs x seed.

    Args:
        algos: Algorithms (names of :data:`agents.algos.ALGOS`).
        seeds: Training seeds of every configuration.
        hyperparams: ``(key, values)`` axes of ``-p``.
        reward_weights: ``(weight, values)`` axes of ``-r`` (keys of ``reward_weights``).
        env_grid: ``(kwarg, values)`` axes of ``-e``.
        env_kwargs: Env kwargs shared by all trials (``--env-kwargs``).

    Returns:
        JSON-ready dicts with ``trial_id``, ``config_id``, ``label``, ``algo``, ``seed``,
        ``hyperparams`` (the grid's values only) and ``env_kwargs`` (merged).
    """
    axes = [("p", k, v) for k, v in hyperparams] + [("r", k, v) for k, v in reward_weights]
    axes += [("e", k, v) for k, v in env_grid]
    trials = []
    n_config = 0
    for algo in algos:
        for values in itertools.product(*(vals for _, _, vals in axes)):
            hp: dict[str, Any] = {}
            env = json.loads(json.dumps(env_kwargs))
            point: dict[str, Any] = {}
            for (kind, key, _), value in zip(axes, values, strict=True):
                if kind == "p":
                    hp[key] = value
                    point[key] = value
                elif kind == "r":
                    env["reward_weights"] = {**(env.get("reward_weights") or {}), key: value}
                    point[f"reward.{key}"] = value
                else:
                    env[key] = value
                    point[key] = value
            config_id = f"{algo}-c{n_config:02d}"
            n_config += 1
            for seed in seeds:
                trials.append(
                    {
                        "trial_id": f"{config_id}-s{seed}",
                        "config_id": config_id,
                        "label": _label(algo, point),
                        "algo": algo,
                        "seed": seed,
                        "hyperparams": hp,
                        "env_kwargs": env,
                    }
                )
    return trials


def train_argv(trial: dict[str, Any], settings: dict[str, Any], run_dir: Path) -> list[str]:
    """The ``train.py`` command line of a trial (a fresh run)."""
    argv = ["--algo", trial["algo"], "--seed", str(trial["seed"]), "--out", str(run_dir), "--no-progress"]
    for name in ("total_timesteps", "eval_freq", "eval_episodes", "torch_threads", "checkpoint_freq"):
        argv += [f"--{name.replace('_', '-')}", str(settings[name])]
    if trial["env_kwargs"]:
        argv += ["--env-kwargs", json.dumps(trial["env_kwargs"])]
    if settings.get("eval_env_kwargs") is not None:  # the selection env; absent (older sweeps): the training env
        argv += ["--eval-env-kwargs", json.dumps(settings["eval_env_kwargs"])]
    if settings.get("keep_evaluated"):
        argv.append("--keep-evaluated")
    if settings.get("select_by", "rms_acc") != "rms_acc":  # absent (older sweeps): train.py's default
        argv += ["--select-by", settings["select_by"]]
    for key, value in trial["hyperparams"].items():
        argv += ["-p", f"{key}={json.dumps(value)}"]
    return argv


def validate(trials: list[dict[str, Any]], settings: dict[str, Any]) -> None:
    """Check every trial as train.py and the env would, before any starts; the first problem raises SweepError."""
    from agents.algos import ALGOS, hyperparam_names
    from susp_gym.cli import train
    from susp_gym.envs.config import EnvConfig
    from susp_gym.reward import WEIGHT_ORDER

    checked_env: set[str] = set()
    parser = train.build_parser()
    for trial in trials:
        algo = trial["algo"]
        if algo not in ALGOS:
            raise SweepError(f"unknown algorithm {algo!r}; allowed: {list(ALGOS)}")
        allowed = hyperparam_names(algo)
        for key in trial["hyperparams"]:
            if key not in allowed:
                raise SweepError(f"unknown hyperparameter {key!r} for {algo} in -p; allowed: {allowed}")
        env_text = json.dumps(trial["env_kwargs"], sort_keys=True)
        if env_text not in checked_env:
            checked_env.add(env_text)
            weights = trial["env_kwargs"].get("reward_weights") or {}
            unknown = sorted(set(weights) - set(WEIGHT_ORDER))
            if unknown:
                raise SweepError(f"unknown reward weight(s) {unknown} in -r; allowed: {list(WEIGHT_ORDER)}")
            try:
                EnvConfig.from_kwargs(trial["env_kwargs"])
            except (TypeError, ValueError) as exc:
                raise SweepError(f"bad env kwargs {env_text} (-e / --env-kwargs): {exc}") from exc
        argv = train_argv(trial, settings, Path("run"))
        try:
            train.config_from_args(parser.parse_args(argv), argv)
        except ValueError as exc:
            raise SweepError(f"trial {trial['trial_id']}: {exc}") from exc


# ---------------------------------------------------------------- one trial (on a Ray worker)


def training_state(run_dir: Path, total_timesteps: int) -> str:
    """``"done"``, ``"resumable"`` (a checkpoint to continue from) or ``"new"`` for a trial's run directory."""
    record_path = run_dir / "config.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {}
    if record.get("timesteps_done", 0) >= total_timesteps and not record.get("interrupted", True):
        return "done"
    return "resumable" if (run_dir / "last_model.zip").is_file() and record else "new"


def _die_with_parent() -> None:
    # The trial's worker may be killed (driver gone, trial stopped): SIGINT makes train.py save and exit.
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGINT)  # PR_SET_PDEATHSIG


def _run_logged(cmd: list[str], log_path: Path, env: dict[str, str]) -> tuple[int, float]:
    """Run ``cmd`` with its output appended to ``log_path``; its exit code and CPU seconds (user + system)."""
    with log_path.open("a") as log:
        log.write(f"$ {' '.join(cmd)}\n")
        log.flush()
        preexec = _die_with_parent if sys.platform.startswith("linux") else None
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=preexec)
        try:
            _, status, usage = os.wait4(proc.pid, 0)  # wait4: this child's own CPU time
        except BaseException:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=120)
            raise
        proc.returncode = os.waitstatus_to_exitcode(status)
        return proc.returncode, usage.ru_utime + usage.ru_stime


def _tail(path: Path, lines: int = 25) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])


def score_run(run_dir: Path, env_kwargs: dict[str, Any], episodes: int) -> dict[str, Any]:
    """Held-out score of the run's selected model (``best_model.zip``) on the scoring seeds ``0..episodes-1``."""
    from agents.agent import load_agent
    from susp_gym.evaluation import evaluate
    from susp_gym.metrics import within_limits

    path = run_dir / "best_model.zip"
    res = evaluate("trial", lambda env: load_agent(path, env), env_kwargs=env_kwargs, episodes=episodes, seed=0)
    summary = {k: v for k, v in res.summary.items() if isinstance(v, (int, float))}
    summary["within_limits"] = within_limits(res.episodes)
    return summary


def run_trial(trial: dict[str, Any], settings: dict[str, Any], sweep_dir: Path, env: dict[str, str]) -> dict[str, Any]:
    """Train (or continue) one trial with train.py, score its selected model, write ``trials/<id>/result.json``.

    Args:
        trial: One of :func:`build_trials`.
        settings: The sweep's settings (``spec.json``).
        sweep_dir: The sweep directory.
        env: Environment overrides of the train.py process (:func:`trial_env`).

    Raises:
        RuntimeError: train.py failed; the message holds the end of its log.
    """
    t0 = time.perf_counter()
    run_dir = sweep_dir / "runs" / trial["trial_id"]
    trial_dir = sweep_dir / "trials" / trial["trial_id"]
    trial_dir.mkdir(parents=True, exist_ok=True)
    log_path = trial_dir / "train.log"
    result: dict[str, Any] = {"trial_id": trial["trial_id"], "started": _now()}
    try:
        state = training_state(run_dir, settings["total_timesteps"])
        result["start_state"] = state
        if state != "done":
            if state == "new" and run_dir.exists():  # a start that left no checkpoint: begin again
                for path in sorted(run_dir.rglob("*"), reverse=True):
                    path.rmdir() if path.is_dir() else path.unlink()
            argv = (
                ["--resume", str(run_dir), "--no-progress"]
                if state == "resumable"
                else train_argv(trial, settings, run_dir)
            )
            t_train = time.perf_counter()
            code, cpu_s = _run_logged(
                [sys.executable, "-m", "susp_gym.cli.train", *argv], log_path, {**os.environ, **env}
            )
            result["train_process_s"] = round(time.perf_counter() - t_train, 2)
            result["train_cpu_s"] = round(cpu_s, 2)
            if code != 0:
                raise RuntimeError(f"train.py exited with code {code}; end of {log_path}:\n{_tail(log_path)}")
        record = json.loads((run_dir / "config.json").read_text())
        result.update(
            timesteps=record["timesteps_done"],
            train_wall_s=record["wall_time_s"],
            steps_per_s=record["steps_per_s"],
            sessions=record["sessions"],
        )
        t_score = time.perf_counter()
        result["heldout"] = score_run(run_dir, trial["env_kwargs"], settings["score_episodes"])
        result["score_s"] = round(time.perf_counter() - t_score, 2)
        result["status"] = "done"
    except BaseException as exc:
        result.update(status="error", error=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        result["trial_wall_s"] = round(time.perf_counter() - t0, 2)
        result["finished"] = _now()
        (trial_dir / RESULT_NAME).write_text(json.dumps(result, indent=2))
    return result


def _tune_trainable(config: dict[str, Any], settings: dict[str, Any], sweep_dir: str, env: dict[str, str]) -> None:
    """Ray Tune's entry: one trial, its result reported to Tune."""
    from ray import tune

    result = run_trial(config["trial"], settings, Path(sweep_dir), env)
    tune.report({k: v for k, v in result.items() if isinstance(v, (int, float, str))})


def _trial_name(tune_trial: Any) -> str:
    return str(tune_trial.config["trial"]["trial_id"])


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------- Ray


def code_root() -> Path:
    """The directory holding the packages this sweep runs (a checkout or site-packages)."""
    import susp_gym

    return Path(susp_gym.__file__).resolve().parent.parent


def trial_env(cpus_per_trial: int) -> dict[str, str]:
    """What the trial processes' environment overrides: this code first on the path, thread pools sized to the trial.

    A directory missing on another node of a cluster is skipped by Python, which then imports the installed package.
    """
    path = [str(code_root()), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    return {"PYTHONPATH": os.pathsep.join(dict.fromkeys(path)), **{var: str(cpus_per_trial) for var in THREAD_VARS}}


def _address_host_port(address: str) -> tuple[str, int] | None:
    """Host and port of ``--address`` (``auto``: of the running cluster on this machine, None if there is none)."""
    if address == "auto":
        from ray._private.services import canonicalize_bootstrap_address

        try:
            found = canonicalize_bootstrap_address("auto")
        except ConnectionError:
            return None
        address = found or ""
        if not address:
            return None
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SweepError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    return host.strip("[]"), int(port)


def _is_loopback(host: str) -> bool:
    return host in ("localhost", "::1") or host.startswith("127.")


def connect(address: str | None, num_cpus: int | None, env_vars: dict[str, str]) -> float:
    """Start a local Ray instance (``address`` None) or connect to a cluster; returns the seconds it took.

    Raises:
        SweepError: The cluster cannot be reached, or gives no answer within ``CONNECT_TIMEOUT_S``.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    target = None
    if address is not None and address != "auto":
        target = _address_host_port(address)
    if address is None or (target is not None and _is_loopback(target[0])):
        # Ray rewrites a loopback address to this machine's network address, where a head started with
        # --node-ip-address 127.0.0.1 does not listen; a local instance then also stays on loopback.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if address == "auto":
        target = _address_host_port(address)
        if target is None:
            raise SweepError("--address auto: no running Ray cluster on this machine (start one: ray start --head)")
    if target is not None:
        try:
            socket.create_connection(target, timeout=5).close()
        except OSError as exc:
            raise SweepError(f"cannot reach a Ray cluster at {address} ({target[0]}:{target[1]}): {exc}") from None
    kwargs: dict[str, Any] = {
        "runtime_env": {"env_vars": env_vars},
        "log_to_driver": False,
        "logging_level": "WARNING",
    }
    if address is None:
        kwargs.update(num_cpus=num_cpus, include_dashboard=False, object_store_memory=OBJECT_STORE_BYTES)
    else:
        kwargs["address"] = address
    t0 = time.perf_counter()
    if address is None:
        # Ray runs its workers at niceness 15, so a trial yields to every other process of the machine and a
        # sweep runs far slower than train.py alone on a shared machine; trials are the work here.
        os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(**kwargs)
        return time.perf_counter() - t0
    # ray.init retries a silent cluster for minutes: give it a deadline from another thread.
    outcome: dict[str, Any] = {}

    def init() -> None:
        try:
            ray.init(**kwargs)
            outcome["ok"] = True
        except Exception as exc:  # reported below, in the caller's thread
            outcome["error"] = exc

    thread = threading.Thread(target=init, daemon=True)
    thread.start()
    thread.join(CONNECT_TIMEOUT_S)
    if "error" in outcome:
        raise SweepError(f"could not connect to the Ray cluster at {address}: {outcome['error']}")
    if "ok" not in outcome:
        raise SweepError(f"no answer from a Ray cluster at {address} within {CONNECT_TIMEOUT_S:.0f} s")
    return time.perf_counter() - t0


def run_tune(
    trials: list[dict[str, Any]], settings: dict[str, Any], sweep_dir: Path, env: dict[str, str], max_concurrent: int
) -> float:
    """Run the trials with Ray Tune, each on ``cpus_per_trial`` CPUs; a failing trial does not stop the others."""
    from ray import tune

    trainable = tune.with_resources(
        tune.with_parameters(_tune_trainable, settings=settings, sweep_dir=str(sweep_dir.resolve()), env=env),
        {"cpu": settings["cpus_per_trial"]},
    )
    tuner = tune.Tuner(
        trainable,
        param_space={"trial": tune.grid_search(trials)},
        tune_config=tune.TuneConfig(
            max_concurrent_trials=max_concurrent or None,
            reuse_actors=False,
            trial_name_creator=_trial_name,
            trial_dirname_creator=_trial_name,
        ),
        run_config=tune.RunConfig(
            storage_path=str((sweep_dir / "ray").resolve()),
            name=f"tune-{datetime.now(timezone.utc).strftime('%Y%m%d-%H%M%S')}",
            failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
            verbose=0,
        ),
    )
    t0 = time.perf_counter()
    tuner.fit()
    return time.perf_counter() - t0


# ---------------------------------------------------------------- the driver


def read_results(sweep_dir: Path, trials: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``trials/<id>/result.json`` of every trial that has one, by trial id."""
    out = {}
    for trial in trials:
        path = sweep_dir / "trials" / trial["trial_id"] / RESULT_NAME
        if path.is_file():
            out[trial["trial_id"]] = json.loads(path.read_text())
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="sac", help="algorithm(s), comma-separated (default sac)")
    p.add_argument("--seeds", default="0-4", help="training seeds: 0-4, 0,2,5 or 0-2,7 (default 0-4)")
    p.add_argument("-p", "--param", action="append", default=[], metavar="KEY=V1,V2", help="hyperparameter axis")
    p.add_argument("-r", "--reward", action="append", default=[], metavar="W=V1,V2", help="reward weight axis")
    p.add_argument("-e", "--env", action="append", default=[], metavar="KEY=V1,V2", help="env kwarg axis")
    p.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs shared by every trial")
    p.add_argument(
        "--eval-env-kwargs",
        default=None,
        help="JSON object: train.py's selection env for every trial (default: each trial's training env)",
    )
    p.add_argument("--total-timesteps", type=int, default=100_000, help="env steps per trial (default 100000)")
    p.add_argument("--eval-freq", type=int, default=10_000, help="train.py's evaluation interval (default 10000)")
    p.add_argument("--eval-episodes", type=int, default=5, help="train.py's selection episodes (default 5)")
    p.add_argument(
        "--select-by", default="rms_acc", help="train.py --select-by: rms_acc (default) or rms_ratio (to passive)"
    )
    p.add_argument("--score-episodes", type=int, default=10, help="held-out episodes per selected model (default 10)")
    p.add_argument("--checkpoint-freq", type=int, default=None, help="steps between checkpoints (default eval-freq)")
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads per trial (default 1)")
    p.add_argument(
        "--keep-evaluated", action="store_true", help="train.py --keep-evaluated: keep every evaluated model"
    )
    p.add_argument("--cpus-per-trial", type=int, default=None, help="CPUs Ray reserves per trial (default: threads)")
    p.add_argument("--max-concurrent", type=int, default=0, help="most trials at once (default: as CPUs allow)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--address", default=None, help="Ray cluster: auto, HOST:PORT or ray://HOST:PORT (default: local)")
    p.add_argument("--out", type=Path, default=None, help="sweep directory (default sweeps/<time>)")
    p.add_argument("--resume", type=Path, default=None, metavar="SWEEP_DIR", help="continue the sweep in SWEEP_DIR")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples of the CIs (default 2000)")
    return p


def plan(args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """The sweep directory and its spec: read back with ``--resume``, else built from the grid and validated."""
    if args.resume is not None:
        spec_path = args.resume / SPEC_NAME
        if not spec_path.is_file():
            raise SweepError(f"--resume needs a sweep directory with {SPEC_NAME}, got {args.resume}")
        return args.resume, json.loads(spec_path.read_text())
    from susp_gym.cli.evaluate import parse_env_kwargs
    from susp_gym.validation import parse_json_object

    try:
        env_kwargs = parse_env_kwargs(args.env_kwargs)
        eval_env_kwargs = None
        if args.eval_env_kwargs is not None:
            eval_env_kwargs = parse_json_object("--eval-env-kwargs", args.eval_env_kwargs, '{"road": "mix"}')
    except ValueError as exc:
        raise SweepError(str(exc)) from exc
    algos = [a.strip() for a in args.algo.split(",") if a.strip()]
    trials = build_trials(
        algos,
        parse_seeds(args.seeds),
        [parse_axis(x, "-p") for x in args.param],
        [parse_axis(x, "-r") for x in args.reward],
        [parse_axis(x, "-e") for x in args.env],
        env_kwargs,
    )
    for name in ("torch_threads", "cpus_per_trial", "score_episodes", "reps"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise SweepError(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    settings = {
        "total_timesteps": args.total_timesteps,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "score_episodes": args.score_episodes,
        "checkpoint_freq": args.eval_freq if args.checkpoint_freq is None else args.checkpoint_freq,
        "torch_threads": args.torch_threads,
        "cpus_per_trial": args.cpus_per_trial or args.torch_threads,
        "eval_env_kwargs": eval_env_kwargs,
        "keep_evaluated": args.keep_evaluated,
        "select_by": args.select_by,
    }
    validate(trials, settings)
    out = args.out or Path("sweeps") / datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    if (out / SPEC_NAME).is_file():
        raise SweepError(f"{out} already holds a sweep: continue it with --resume {out}, or choose another --out")
    spec = {"trials": trials, "settings": settings, "command": " ".join(["python", "sweep.py", *sys.argv[1:]])}
    out.mkdir(parents=True, exist_ok=True)
    (out / SPEC_NAME).write_text(json.dumps(spec, indent=2))
    return out, spec


def main(argv: list[str] | None = None) -> int:
    """``python sweep.py``: run (or continue) a sweep, then write and print its statistics."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        sweep_dir, spec = plan(args)
    except SweepError as exc:
        parser.error(str(exc))
    trials, settings = spec["trials"], spec["settings"]
    done = {tid for tid, r in read_results(sweep_dir, trials).items() if r.get("status") == "done"}
    todo = [t for t in trials if t["trial_id"] not in done]
    print(f"sweep {sweep_dir}: {len(trials)} trial(s), {len(done)} done, {len(todo)} to run", flush=True)
    timing: dict[str, float] = {}
    if todo:
        env = trial_env(settings["cpus_per_trial"])
        try:
            timing["ray_init_s"] = connect(args.address, args.num_cpus, env)
        except SweepError as exc:
            print(f"sweep.py: error: {exc}", file=sys.stderr, flush=True)
            os._exit(2)  # a Ray client stuck in its connection loop would keep the process alive
        import ray

        try:
            timing["tune_fit_s"] = run_tune(todo, settings, sweep_dir, env, args.max_concurrent)
        except Exception as exc:  # e.g. Ray's memory monitor killed a worker: the finished trials still count
            print(f"sweep.py: Ray Tune stopped: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        finally:
            ray.shutdown()
    from agents.sweep_stats import write_statistics

    results = read_results(sweep_dir, trials)
    stats = write_statistics(sweep_dir, trials, results, reps=args.reps, timing=timing)
    failed = [t for t, r in results.items() if r.get("status") != "done"]
    unfinished = [t["trial_id"] for t in trials if t["trial_id"] not in results]
    for tid in failed:
        print(f"trial {tid} failed: {results[tid].get('error', 'no error recorded')}", file=sys.stderr)
    for tid in unfinished:
        print(f"trial {tid} not finished: continue with --resume {sweep_dir}", file=sys.stderr)
    print(stats["table"])
    print(f"\nwrote {sweep_dir / 'sweep.json'} and {sweep_dir / 'learning_curves.png'}")
    return 1 if failed or unfinished else 0


if __name__ == "__main__":
    sys.exit(main())

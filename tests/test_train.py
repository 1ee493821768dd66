"""train.py: every algorithm trains and saves a loadable model; Ctrl-C saves; --resume continues."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

# A few hundred steps, with each algorithm's first update early enough to happen.
SHORT = {
    "sac": ["-p", "learning_starts=100", "-p", "batch_size=32"],
    "tqc": ["-p", "learning_starts=100", "-p", "batch_size=32"],
    "td3": ["-p", "learning_starts=100", "-p", "batch_size=32"],
    "ddpg": ["-p", "learning_starts=100", "-p", "batch_size=32"],
    "ppo": ["--n-envs", "2", "-p", "n_steps=64", "-p", "batch_size=64", "-p", "n_epochs=2"],
    "a2c": ["--n-envs", "2", "-p", "n_steps=16"],
}
FAST_ALGOS = ("sac", "ppo")  # the others train the same way: marked slow


def run_train(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def short_run(algo: str, out: Path, steps: int = 300, eval_freq: int = 200) -> subprocess.CompletedProcess:
    args = ["--algo", algo, "--total-timesteps", str(steps), "--out", str(out), "--no-progress"]
    args += ["--eval-freq", str(eval_freq), "--eval-episodes", "1", *SHORT[algo]]
    proc = run_train(args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sac_run") / "run"
    short_run("sac", out)
    return out


@pytest.mark.parametrize("algo", [a if a in FAST_ALGOS else pytest.param(a, marks=pytest.mark.slow) for a in SHORT])
def test_every_algorithm_trains_and_saves_a_loadable_model(algo: str, tmp_path: Path) -> None:
    run = tmp_path / "run"  # train.py creates it: an existing directory is refused
    from agents import load_agent

    short_run(algo, run, eval_freq=0)
    for name in ("config.json", "last_model.zip", "best_model.zip"):
        assert (run / name).is_file(), name
    assert any((run / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    record = json.loads((run / "config.json").read_text())
    assert record["algo"] == algo
    assert record["timesteps_done"] >= 300
    assert record["hyperparams"]["policy"] == "MlpPolicy"
    agent = load_agent(run / "last_model.zip")
    action, _ = agent.predict(np.zeros(4, dtype=np.float32))
    assert action.shape == (1,)
    assert np.all(np.abs(action) <= 1)


def test_run_directory_holds_config_and_shared_metric_evaluations(sac_run: Path) -> None:
    record = json.loads((sac_run / "config.json").read_text())
    assert record["command"].startswith("python train.py --algo sac")
    assert record["env_kwargs"] == {}
    assert record["hyperparams"]["learning_starts"] == 100  # the -p override was applied
    assert record["hyperparams"]["gamma"] == 0.98  # the committed default was kept
    assert record["wall_time_s"] > 0 and record["steps_per_s"] > 0
    rows = [json.loads(line) for line in (sac_run / "evaluations.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["timesteps"] == 200
    for key in ("rms_acc", "peak_acc", "peak_rsd", "peak_rtf", "rms_rtf", "failure_rate"):
        assert np.isfinite(rows[0][key]), key
    assert not (sac_run / "vecnormalize.json").exists()  # SAC's default: the fixed feature map only
    assert not list(sac_run.glob("*vecnormalize.pkl"))  # statistics are never pickled


def test_env_kwargs_reach_the_training_and_evaluation_envs(tmp_path: Path) -> None:
    run = tmp_path / "run"  # train.py creates it: an existing directory is refused
    args = ["--algo", "sac", "--total-timesteps", "150", "--out", str(run), "--no-progress"]
    args += ["--eval-freq", "100", "--eval-episodes", "1", "-p", "learning_starts=50", "-p", "batch_size=16"]
    args += ["--env-kwargs", '{"noise": false, "episode_seconds": 2.0}']
    proc = run_train(args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    assert rows[0]["rms_acc"] > 0
    assert rows[0]["steps"] == 200  # a 2 s episode, not the default 15 s
    assert json.loads((run / "config.json").read_text())["env_kwargs"]["episode_seconds"] == 2.0


def test_bad_options_are_rejected_with_a_message(tmp_path: Path) -> None:
    proc = run_train(["--algo", "sac", "-p", "nonsense", "--out", str(tmp_path)])
    assert proc.returncode != 0
    assert "KEY=VALUE" in proc.stderr
    proc = run_train(["--algo", "sac", "--env-kwargs", "[1]", "--out", str(tmp_path)])
    assert proc.returncode != 0
    assert "JSON object" in proc.stderr
    proc = run_train(["--algo", "sac", "--total-timesteps", "0", "--out", str(tmp_path)])
    assert proc.returncode != 0
    assert "--total-timesteps" in proc.stderr


def test_ctrl_c_saves_the_model_and_resume_continues(tmp_path: Path) -> None:
    run = tmp_path / "run"  # train.py creates it: an existing directory is refused
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, str(ROOT / "train.py"), "--algo", "sac", "--total-timesteps", "100000"]
    cmd += ["--out", str(run), "--no-progress", "--eval-freq", "0", "-p", "learning_starts=50"]
    cmd += ["-p", "batch_size=16"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("training sac"), line + proc.stderr.read()
        time.sleep(4.0)  # into the update loop (learning_starts is 50 steps)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert "interrupted: saving the model" in out
    record = json.loads((run / "config.json").read_text())
    assert record["interrupted"] is True
    done = record["timesteps_done"]
    assert 50 < done < 100000
    assert (run / "replay_buffer.pkl").is_file()

    from agents import load_agent

    load_agent(run / "last_model.zip")
    target = done + 100
    res = run_train(["--resume", str(run), "--total-timesteps", str(target), "--no-progress"])
    assert res.returncode == 0, res.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    assert record["timesteps_done"] == target
    assert record["interrupted"] is False
    assert len(record["sessions"]) == 2
    assert record["hyperparams"]["batch_size"] == 16  # the run's own settings, not the defaults


def test_save_load_round_trip_gives_identical_deterministic_actions(tmp_path: Path) -> None:
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents import load_agent
    from agents.agent import Agent
    from agents.vec_env import FeatureVecEnv

    venv = FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0")]))
    model = SAC("MlpPolicy", venv, seed=3, learning_starts=10, batch_size=8, policy_kwargs={"net_arch": [16]})
    model.learn(40)
    obs = np.random.default_rng(0).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(64, 4)).astype(np.float32)
    before, _ = Agent(model).predict(obs, deterministic=True)
    model.save(tmp_path / "sac_model.zip")
    # No training record beside it: only full (trusted) loading knows its architecture.
    after, _ = load_agent(tmp_path / "sac_model.zip", trust=True).predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)
    assert np.ptp(before) > 0  # not a constant policy: the comparison can fail


def test_evaluation_path_scores_a_freshly_trained_model(sac_run: Path) -> None:
    from agents import load_agent
    from susp_gym.evaluation import evaluate

    res = evaluate("fresh", lambda env: load_agent(sac_run / "best_model.zip", env), episodes=2, seed=0)
    assert len(res.episodes) == 2
    assert res.summary["rms_acc"] > 0
    assert res.trajectory.force.shape[0] == res.summary["steps"] or res.summary["failure_rate"] > 0


def test_evaluate_py_scores_a_freshly_trained_model_and_the_shipped_agents(sac_run: Path, capsys) -> None:
    from susp_gym.cli import evaluate

    assert {"sac", "ppo"} <= set(evaluate.policy_names())
    model = str(sac_run / "best_model.zip")
    assert evaluate.main(["--policy", f"passive,{model}", "--episodes", "1", "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert model in table and "passive" in table
    with pytest.raises(ValueError, match="no saved agent"):
        evaluate.resolve_policy(str(sac_run / "missing.zip"))
    policy = evaluate.resolve_policy("sac")(None)
    action, _ = policy.predict(np.zeros(4, dtype=np.float32))
    assert action.shape == (1,) and abs(float(action[0])) <= 1


def assert_one_line_error(proc: subprocess.CompletedProcess, *expected: str) -> None:
    """argparse's exit (status 2) with a single ``error:`` line naming what was wrong, no traceback."""
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, proc.stderr
    for text in expected:
        assert text in errors[0], errors[0]


def main_in_process(args: list[str], capsys: pytest.CaptureFixture) -> subprocess.CompletedProcess:
    """train.py's main in this process (an exception escaping it fails the test: that would be a traceback)."""
    from susp_gym.cli import train

    try:
        code = train.main(args)
    except SystemExit as exc:
        code = exc.code
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, captured.out, captured.err)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["-p", "no_such_key=1"], ["unknown hyperparameter 'no_such_key'", "allowed"]),
        (["-p", "batch_size=abc"], ["batch_size", "int", "'abc'"]),
        (["-p", "gamma=true"], ["gamma", "float"]),
        (["-p", "features=raw"], ["features must be one of"]),
        (["--hyperparams", "/nonexistent/hp.json"], ["cannot read the hyperparameters file"]),
        (["--env-kwargs", '{"sensor_std": -1}'], ["sensor_std"]),
        (["--env-kwargs", '{"no_such_option": 1}'], ["unknown keyword argument"]),
        (["--env-kwargs", "{bad json"], ["--env-kwargs must be a JSON object"]),
        (["--eval-env-kwargs", "[1]"], ["--eval-env-kwargs must be a JSON object"]),
        (["--eval-env-kwargs", '{"no_such_option": 1}'], ["--eval-env-kwargs:", "unknown keyword argument"]),
        (["--eval-env-kwargs", '{"speed": -3}'], ["--eval-env-kwargs:", "speed"]),
        (["--eval-episodes", "99001"], ["--eval-episodes must be at most 99000"]),
        (["-p", "history=0"], ["history must be an integer >= 1"]),
        (["-p", "previous_action=1"], ["previous_action must be true or false"]),
        (["-p", "action_filter_hz=-5"], ["action_filter_hz must be null"]),
        (["-p", "force_rate_penalty=-1"], ["force_rate_penalty must be a number >= 0"]),
        (["-p", 'policy_kwargs={"net_arch": [-1]}'], ["do not make a sac model", "negative dimension"]),
        (["-p", 'ent_coef="auto_bogus"'], ["do not make a sac model", "'bogus'"]),
        (["--select-by", "rms"], ["--select-by must be one of ['rms_acc', 'rms_ratio'], got 'rms'"]),
        (["--device", "cuda"], ["--device cuda", "CUDA is not available"]),
        (["--device", "tpu9"], ["--device"]),
    ],
)
def test_bad_options_give_one_line_errors_and_create_nothing(
    args: list[str], expected: list[str], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "run"
    proc = main_in_process(
        ["--algo", "sac", "--total-timesteps", "100", "--out", str(out), "--no-progress", *args], capsys
    )
    assert_one_line_error(proc, *expected)
    assert not out.exists()


def test_out_and_resume_directories_are_checked_before_work(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    def run_train(args: list[str]) -> subprocess.CompletedProcess:
        return main_in_process(args, capsys)

    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert_one_line_error(run_train(["--out", str(a_file)]), "--out", "is a file")
    assert_one_line_error(run_train(["--out", str(a_file / "run")]), "--out", "is a file")
    existing = tmp_path / "existing"
    existing.mkdir()
    assert_one_line_error(run_train(["--out", str(existing)]), "exists already")
    assert_one_line_error(run_train(["--resume", str(tmp_path / "missing")]), "--resume", "no such run directory")
    assert_one_line_error(run_train(["--resume", str(existing)]), "--resume", "no config.json")
    (existing / "config.json").write_text("{not json")
    (existing / "last_model.zip").write_text("")
    assert_one_line_error(run_train(["--resume", str(existing)]), "--resume", "config.json is not a train.py record")


def test_a_start_that_fails_leaves_no_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    args = ["--algo", "sac", "--out", str(out), "-p", 'policy_kwargs={"net_arch": {"pi": "x"}}']
    proc = main_in_process(args, capsys)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert not out.exists()


def _train_in_background(out: Path, extra: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, str(ROOT / "train.py"), "--algo", "sac", "--total-timesteps", "100000"]
    cmd += [
        "--out",
        str(out),
        "--no-progress",
        "--eval-episodes",
        "1",
        "-p",
        "learning_starts=50",
        "-p",
        "batch_size=16",
    ]
    cmd += ["--env-kwargs", '{"episode_seconds": 0.5}', *extra]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_resume_after_sigkill_continues_from_the_last_checkpoint_without_duplicate_rows(tmp_path: Path) -> None:
    run = tmp_path / "run"  # train.py creates it: an existing directory is refused
    proc = _train_in_background(run, ["--eval-freq", "60"])
    log = run / "evaluations.jsonl"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and len(log.read_text().splitlines()) >= 2:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        proc.send_signal(signal.SIGKILL)  # no handler runs: only the checkpoints are on disk
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (run / "last_model.zip").is_file() and (run / "replay_buffer.pkl").is_file()
    from stable_baselines3 import SAC

    checkpoint = SAC.load(run / "last_model.zip").num_timesteps
    rows_before = [json.loads(line)["timesteps"] for line in log.read_text().splitlines()]
    assert checkpoint in rows_before  # the checkpoint is the state of the last evaluation (or the one before)
    target = checkpoint + 130
    res = run_train(["--resume", str(run), "--total-timesteps", str(target), "--no-progress"])
    assert res.returncode == 0, res.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    assert record["timesteps_done"] == target
    assert record["sessions"][-1]["steps"] == target - checkpoint  # continued from the checkpoint, not from 0
    steps = [json.loads(line)["timesteps"] for line in log.read_text().splitlines()]
    assert len(steps) == len(set(steps)), steps
    assert steps == sorted(steps) and steps[-1] > checkpoint


def test_resume_refuses_a_run_directory_made_by_someone_else(
    tmp_path: Path, sac_run: Path, capsys: pytest.CaptureFixture
) -> None:
    import shutil

    run = tmp_path / "theirs"
    shutil.copytree(sac_run, run)
    record = json.loads((run / "config.json").read_text())
    record["created_by"] = {"user": "mallory", "uid": 12345, "host": "elsewhere"}
    (run / "config.json").write_text(json.dumps(record))
    proc = main_in_process(["--resume", str(run), "--total-timesteps", str(record["timesteps_done"])], capsys)
    assert_one_line_error(proc, "mallory", "--trust-model")
    proc = run_train(["--resume", str(run), "--total-timesteps", str(record["timesteps_done"]), "--trust-model"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "warning:" in proc.stderr and "mallory" in proc.stderr


def test_two_runs_started_in_the_same_second_get_different_directories(tmp_path: Path, monkeypatch) -> None:
    from susp_gym.cli import train

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(train, "run_name", lambda cfg: "QuarterCarActive-v0__sac__s0__20261216-120000")  # one second
    cfg = train.TrainConfig()
    first, second = train.create_run_dir(None, cfg), train.create_run_dir(None, cfg)
    assert first != second and first.is_dir() and second.is_dir()
    assert second.name == first.name + "-2"  # same stamp, a suffix: the names still sort by time
    with pytest.raises(FileExistsError):
        train.create_run_dir(first, cfg)


def test_memory_options_and_a_selection_env_train_select_record_and_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from agents import load_agent
    from agents.features import MemorySpec
    from susp_gym.evaluation import evaluate

    run = tmp_path / "run"
    memory = ["-p", "history=3", "-p", "previous_action=true", "-p", "action_filter_hz=5", "-p", "force_rate_penalty=1"]
    args = ["--algo", "sac", "--total-timesteps", "100", "--out", str(run), "--no-progress", "--eval-freq", "50"]
    args += ["--eval-episodes", "1", "-p", "learning_starts=30", "-p", "batch_size=16", *memory]
    selection = '{"episode_seconds": 1.0, "noise": false}'
    args += ["--env-kwargs", '{"episode_seconds": 0.5}', "--eval-env-kwargs", selection]
    proc = main_in_process(args, capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    assert record["env_kwargs"] == {"episode_seconds": 0.5}
    assert record["eval_env_kwargs"] == {"episode_seconds": 1.0, "noise": False}
    spec = MemorySpec(history=3, previous_action=True, action_filter_hz=5.0, dt=0.01)
    assert MemorySpec.from_json(record["memory"]) == spec
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [r["steps"] for r in rows] == [100, 100]  # selected on the 1 s selection env, not the 0.5 s training env
    agent = load_agent(run / "best_model.zip")
    assert agent.memory == spec
    res = evaluate("mem", lambda env: agent, env_kwargs={"episode_seconds": 0.5}, episodes=2)
    assert res.summary["steps"] == 50

    proc = main_in_process(["--resume", str(run), "--total-timesteps", "150", "--no-progress"], capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    assert record["timesteps_done"] == 150 and len(record["sessions"]) == 2
    assert record["eval_env_kwargs"] == {"episode_seconds": 1.0, "noise": False}
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [r["steps"] for r in rows] == [100, 100, 100]


def test_selection_defaults_to_the_training_env_and_seed_sets_are_disjoint() -> None:
    from susp_gym.cli import train

    parser = train.build_parser()
    argv = ["--env-kwargs", '{"noise": false}']
    cfg = train.config_from_args(parser.parse_args(argv), argv)
    assert cfg.eval_env_kwargs == {"noise": False} and cfg.eval_env_kwargs is not cfg.env_kwargs
    old = train.TrainConfig(env_kwargs={"speed": 15.0})  # a run recorded before --eval-env-kwargs
    assert train.selection_env_kwargs(old) == {"speed": 15.0}
    scoring = set(range(train.EVAL_SEED_BASE))  # evaluate.py --episodes up to 1000
    selection = set(range(train.EVAL_SEED_BASE, train.TRAIN_SEED_BASE))
    training = {train.TRAIN_SEED_BASE + train.SEED_STRIDE * s + i for s in range(5) for i in range(train.SEED_STRIDE)}
    assert not (scoring & selection) and not (selection & training) and not (scoring & training)


@pytest.mark.parametrize("algo, n_envs", [("ppo", 2), ("sac", 1)])
def test_training_envs_start_from_the_runs_own_seeds_not_the_models(algo: str, n_envs: int, tmp_path: Path) -> None:
    # SB3 re-seeds the env with the model's seed (env i: seed + i); train.py must put back 100000 + 1000 s + i.
    import gymnasium as gym

    from agents.features import features
    from susp_gym.cli import train

    argv = ["--algo", algo, "--seed", "2", "--n-envs", str(n_envs), "--env-kwargs", '{"road": "mix"}']
    cfg = train.config_from_args(train.build_parser().parse_args(argv), argv)
    venv = train.build_model(cfg, tmp_path, resume=False).get_env()
    venv.reset()
    for _ in range(30):  # the estimate starts at zero: drive a little so that the noise and road show
        x, *_ = venv.step(np.zeros((n_envs, 1), dtype=np.float32))

    def driven(seed: int) -> np.ndarray:
        env = gym.make("QuarterCarActive-v0", road="mix")
        env.reset(seed=seed)
        for _ in range(30):
            obs, *_ = env.step(np.zeros(1, dtype=np.float32))
        return features(obs)

    for i in range(n_envs):
        own = train.TRAIN_SEED_BASE + train.SEED_STRIDE * 2 + i
        np.testing.assert_allclose(x[i], driven(own), rtol=1e-5, atol=1e-7)
        assert not np.allclose(x[i], driven(2 + i))  # SB3's seeds give other roads and noise: the test can fail


def test_a_residual_agent_trains_on_its_base_law_is_evaluated_before_its_first_update_and_loads(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from agents import load_agent
    from agents.features import MemorySpec
    from baselines import DLQR
    from susp_gym.evaluation import evaluate

    run = tmp_path / "run"
    args = ["--algo", "ppo", "--total-timesteps", "256", "--out", str(run), "--no-progress", "--eval-freq", "128"]
    args += ["--eval-episodes", "1", *SHORT["ppo"], "-p", "residual=dlqr", "-p", "residual_scale=0.1"]
    args += ["-p", 'residual_weights={"acc": 30}', "--env-kwargs", '{"episode_seconds": 0.5, "noise": false}']
    proc = main_in_process(args, capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    spec = MemorySpec(residual="dlqr", residual_scale=0.1, residual_weights={"acc": 30.0})
    assert MemorySpec.from_json(record["memory"]) == spec
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [r["timesteps"] for r in rows] == [0, 128, 256] and all("outside_limits" in r for r in rows)
    # Before any update the action layer is zero: the agent is its base law (dlqr at q1 = 30), to the last digit.
    from baselines.dlqr import SampledRideWeights

    env_kwargs = {"episode_seconds": 0.5, "noise": False}
    q30 = SampledRideWeights(acc=30.0)
    base = evaluate("dlqr", lambda env: DLQR.from_env(env, weights=q30), env_kwargs, episodes=1, seed=1000)
    base = base.summary["rms_acc"]
    default = evaluate("dlqr", DLQR.from_env, env_kwargs=env_kwargs, episodes=1, seed=1000).summary["rms_acc"]
    assert abs(default - base) > 1e-4  # the weights reached the base law
    assert rows[0]["rms_acc"] == pytest.approx(base, rel=1e-12)
    assert rows[2]["rms_acc"] != rows[0]["rms_acc"]  # after PPO's first update (at 128 steps) the residual moved
    agent = load_agent(run / "best_model.zip")  # unbound: the evaluation binds it to each env
    res = evaluate("res", lambda env: agent.with_env(env), env_kwargs=env_kwargs, episodes=1)
    assert res.summary["steps"] == 50
    from susp_gym.cli import train

    with pytest.raises(ValueError, match="residual must be null or one of"):
        train.config_from_args(train.build_parser().parse_args(["-p", "residual=nope"]), [])
    # A base law's observation must be the training env's: checked before any directory is made.
    with pytest.raises(ValueError, match="residual=mpc-preview: the base law needs the road preview"):
        train.config_from_args(train.build_parser().parse_args(["-p", "residual=mpc-preview"]), [])
    argv = ["-p", "residual=mpc-preview-smooth", "--env-kwargs", '{"preview_seconds": 0.5}']
    with pytest.raises(ValueError, match=r"observes the 'road_preview' filter's estimate.*got 'known_road'"):
        train.config_from_args(train.build_parser().parse_args(argv), argv)
    argv[-1] = '{"preview_seconds": 0.5, "filter": "road_preview"}'
    with pytest.raises(ValueError, match="low-passes its own force, and action_filter_hz would filter it a second"):
        twice = [*argv, "-p", "action_filter_hz=15"]
        train.config_from_args(train.build_parser().parse_args(twice), twice)
    assert train.config_from_args(train.build_parser().parse_args(argv), argv).hyperparams["residual"] == (
        "mpc-preview-smooth"
    )


def test_an_agent_trained_with_the_road_preview_sees_it_and_is_selected_on_an_env_with_it(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from agents import load_agent
    from agents.features import MemorySpec
    from susp_gym.cli import train
    from susp_gym.evaluation import evaluate

    env_kwargs = {"episode_seconds": 0.5, "preview_seconds": 0.1}
    run = tmp_path / "run"
    args = ["--algo", "ppo", "--total-timesteps", "128", "--out", str(run), "--no-progress", "--eval-freq", "128"]
    args += ["--eval-episodes", "1", *SHORT["ppo"], "-p", "residual=dlqr", "--env-kwargs", json.dumps(env_kwargs)]
    proc = main_in_process(args, capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())
    assert MemorySpec.from_json(record["memory"]) == MemorySpec(residual="dlqr", preview=10)
    agent = load_agent(run / "best_model.zip")
    assert agent.model.observation_space.shape == (14,)  # 4 state features and 10 preview samples
    res = evaluate("preview", agent.with_env, env_kwargs=env_kwargs, episodes=1)
    assert res.summary["steps"] == 50
    with pytest.raises(ValueError, match="the selection env gives 0 road-preview samples"):
        argv = ["--env-kwargs", json.dumps(env_kwargs), "--eval-env-kwargs", '{"episode_seconds": 0.5}']
        train.config_from_args(train.build_parser().parse_args(argv), argv)
    free = {**env_kwargs, "filter": "road_free"}
    with pytest.raises(ValueError, match="the selection env's filter is 'known_road', the training env's 'road_free'"):
        argv = ["--env-kwargs", json.dumps(free), "--eval-env-kwargs", json.dumps(env_kwargs)]
        train.config_from_args(train.build_parser().parse_args(argv), argv)
    cfg = train.config_from_args(train.build_parser().parse_args(["--env-kwargs", json.dumps(free)]), [])
    assert train.memory_spec(cfg).filter == "road_free"


def test_the_best_model_ends_fewest_episodes_early_then_leaves_the_limits_least_then_has_the_lowest_rms() -> None:
    from susp_gym.metrics import selection_key

    rows = [
        {"rms_acc": 0.9, "outside_limits": 2, "within_limits": False},
        {"rms_acc": 1.1, "outside_limits": 1, "within_limits": False},
        {"rms_acc": 1.0, "outside_limits": 1, "within_limits": False},
        {"rms_acc": 0.5, "within_limits": False},  # a row from before outside_limits: never preferred
    ]
    assert min(rows, key=selection_key) is rows[2]
    # A diverged episode's figures do not decide between models with as many episodes outside the limits.
    diverged = {"rms_acc": 4e4, "rms_acc_completed": 0.8, "outside_limits": 1}
    assert min([*rows, diverged], key=selection_key) is diverged
    assert selection_key({"rms_acc": 0.3, "within_limits": True}) == (0.0, 0.0, 0.3)
    # Saving a rough episode from ending early adds it to the completed mean: that must not count against it.
    ends_early = {"rms_acc": 0.70, "rms_acc_completed": 0.481, "outside_limits": 2, "failure_rate": 0.2}
    completes = {"rms_acc": 0.59, "rms_acc_completed": 0.516, "outside_limits": 2, "failure_rate": 0.1}
    assert min([ends_early, completes], key=selection_key) is completes


def test_selection_by_the_ratio_to_passive_weighs_every_selection_road_alike() -> None:
    """--select-by rms_ratio: the mean per-episode ratio to passive over the episodes both completed."""
    from susp_gym.metrics import selection_key, selection_row

    passive = [_episode(0.1), _episode(1.0), _episode(2.0, failed=True), _episode(1.0)]
    # Model a gains on the rough road and loses on the smooth one; b the other way round.
    a = [_episode(0.09), _episode(0.60), _episode(1.0), _episode(0.70, failed=True)]
    b = [_episode(0.05), _episode(0.75), _episode(1.0), _episode(0.75)]
    ra, rb = selection_row(a, passive), selection_row(b, passive)
    # a: only episodes 0 and 1 count (passive ended 2 early, a ended 3 early).
    assert ra["rms_ratio_completed"] == pytest.approx((0.9 + 0.6) / 2) and ra["ratio_episodes"] == 2
    assert rb["rms_ratio_completed"] == pytest.approx((0.5 + 0.75 + 0.75) / 3) and rb["ratio_episodes"] == 3
    ra["failure_rate"] = rb["failure_rate"] = 0.0  # as many ended early: the third term decides
    assert rb["rms_acc_completed"] > ra["rms_acc_completed"]  # the mean RMS prefers a (its rough-road gain) ...
    assert selection_key(rb) < selection_key(ra)  # ... the mean ratio b (half the smooth road's RMS)
    assert selection_key(ra)[2] == ra["rms_ratio_completed"]
    assert "rms_ratio_completed" not in selection_row(a)  # without a reference: the default key, as before
    assert selection_row([_episode(1.0, failed=True)], [_episode(1.0)])["rms_ratio_completed"] == math.inf
    with pytest.raises(ValueError, match="one row per selection episode: 1 for 2"):
        selection_row(a[:2], passive[:1])


def test_select_by_rms_ratio_logs_the_ratio_to_passive_the_best_model_minimises(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from baselines import DLQR, Passive
    from susp_gym.cli import train
    from susp_gym.evaluation import evaluate

    run = tmp_path / "run"
    env_kwargs = {"episode_seconds": 0.5, "road": "iso8608-C"}
    args = ["--algo", "ppo", "--total-timesteps", "128", "--out", str(run), "--no-progress", "--eval-freq", "128"]
    args += ["--eval-episodes", "2", *SHORT["ppo"], "-p", "residual=dlqr", "--select-by", "rms_ratio"]
    args += ["--env-kwargs", json.dumps(env_kwargs)]
    proc = main_in_process(args, capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ratio to passive" in proc.stdout
    assert json.loads((run / "config.json").read_text())["select_by"] == "rms_ratio"
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    # Step 0 is the base law: its ratio is dlqr's over passive's on the two selection seeds, run independently.
    per_seed = []
    for seed in (1000, 1001):
        law, ref = (
            evaluate(n, m, env_kwargs, episodes=1, seed=seed)
            for n, m in (("d", DLQR.from_env), ("p", Passive.from_env))
        )
        per_seed.append(law.summary["rms_acc"] / ref.summary["rms_acc"])
    assert rows[0]["rms_ratio_completed"] == pytest.approx(np.mean(per_seed), rel=1e-9)
    assert per_seed[0] != pytest.approx(per_seed[1], rel=1e-3)  # two roads: a mean of ratios, not one ratio
    assert rows[0]["ratio_episodes"] == 2
    with pytest.raises(ValueError, match=r"--select-by must be one of \['rms_acc', 'rms_ratio'\], got 'ratio'"):
        train.config_from_args(train.build_parser().parse_args(["--select-by", "ratio"]), [])
    # A resumed run keeps its criterion: another one is refused, the same one (or none) accepted.
    again = ["--resume", str(run), "--select-by", "rms_acc"]
    with pytest.raises(ValueError, match="selects its best model by rms_ratio; a resumed run keeps its criterion"):
        train.resume_config(train.build_parser().parse_args(again), again)
    assert train.resume_config(train.build_parser().parse_args(again[:2]), again[:2]).select_by == "rms_ratio"
    # Rows of one run share a criterion; a mixed log is refused rather than read with two keys.
    from susp_gym.metrics import best_checkpoint

    with pytest.raises(ValueError, match="mix selection criteria"):
        best_checkpoint([rows[0], {"timesteps": 5, "rms_acc": 0.1, "outside_limits": 0}])


def test_json_ready_writes_a_missing_value_as_null() -> None:
    from susp_gym.metrics import json_ready

    out = json_ready({"gap": math.nan, "rows": [math.inf, 1.5, (np.float64(-math.inf), "x")], "n": 3})
    assert out == {"gap": None, "rows": [None, 1.5, [None, "x"]], "n": 3}
    json.dumps(out, allow_nan=False)  # strict JSON


def test_the_benchmark_scripts_write_strict_json_and_print_a_null_figure(benchmark_script) -> None:
    from susp_gym.metrics import dump_json

    def refuse(name: str) -> None:
        raise ValueError(f"not strict JSON: {name}")

    text = dump_json({"rows": {"model": {"rms_acc": math.inf, "vs_front": math.nan, "peak_acc": 0.4}}})
    assert json.loads(text, parse_constant=refuse) == {
        "rows": {"model": {"rms_acc": None, "vs_front": None, "peak_acc": 0.4}}
    }
    heldout = benchmark_script("heldout")
    assert heldout._opt({"vs_front": None}, "vs_front", ".3f") == "-"  # a reference file's null
    assert heldout._opt({"vs_front": 0.5}, "vs_front", ".3f") == "0.500"
    assert heldout._opt({}, "vs_front", ".3f") == "?"  # a key the reference run did not have


def _episode(rms: float, failed: bool = False, peak_rtf: float = 0.5) -> dict[str, float]:
    return {"rms_acc": rms, "failed": failed, "peak_rsd": 0.2, "peak_rtf": peak_rtf}


def test_selection_check_compares_models_on_the_episodes_all_of_them_completed(benchmark_script, tmp_path) -> None:
    """benchmarks/selection_check.py: train.py's selection figures, the common-episode mean, and the rank test."""
    from susp_gym.metrics import selection_key

    check = benchmark_script("selection_check")
    episodes = {
        "a": [_episode(1.0), _episode(9.0, failed=True), _episode(2.0)],
        "b": [_episode(3.0), _episode(1.0), _episode(9.0, failed=True)],
        "c": [_episode(2.0, peak_rtf=1.2), _episode(2.0), _episode(2.0)],
    }
    rows = check.figures(episodes)
    # Only episode 0 was completed by every model: the common mean is that episode's rms_acc.
    assert [rows[m]["rms_acc_common"] for m in "abc"] == [1.0, 3.0, 2.0]
    assert [rows[m]["rms_acc_completed"] for m in "abc"] == [1.5, 2.0, 2.0]
    assert [rows[m]["outside_limits"] for m in "abc"] == [1, 1, 1]  # c's tire lifted on one episode
    assert rows["c"]["key"] == [0.0, 1.0, 2.0] == list(selection_key(rows["c"]))
    # Held-out scores in the common mean's order: rank correlation +1 for it.
    corr = check.rank_correlations(rows, {"a": {"r": 0.8}, "b": {"r": 1.2}, "c": {"r": 1.0}})
    assert corr["rms_acc_common / r"]["rho"] == pytest.approx(1.0)
    assert corr["outside_limits / r"] is None  # the same for every model: it ranks nothing
    assert check.rank_key(rows["a"], "common") == (pytest.approx(1 / 3), 1.0)
    assert check.rank_key(rows["b"], "key") == tuple(selection_key(rows["b"]))
    with pytest.raises(ValueError, match="same selection episodes"):
        check.figures({"a": episodes["a"], "b": episodes["b"][:2]})
    passive = [_episode(2.0), _episode(2.0), _episode(4.0)]
    by_ratio = check.figures(episodes, passive, "rms_ratio")
    assert by_ratio["a"]["rms_ratio"] == pytest.approx((0.5 + 0.5) / 2)  # a ended episode 1 early
    assert by_ratio["c"]["key"] == [0.0, 1.0, pytest.approx((1 + 1 + 0.5) / 3)]
    assert check.figures(episodes, passive)["c"]["key"] == rows["c"]["key"]  # the figure, not the key
    with pytest.raises(ValueError, match="needs the passive car's rows"):
        check.figures(episodes, None, "rms_ratio")
    out = tmp_path / "sel.json"
    argv = ["ppo-residual", "sac-residual", "--episodes", "2", "--env-kwargs", '{"road": "mix"}', "--out", str(out)]
    assert check.main(argv) == 0
    written = json.loads(out.read_text())
    assert written["seeds"] == [1000, 1001] and set(written["models"]) == {"ppo-residual", "sac-residual"}
    with pytest.raises(SystemExit):
        check.main(["--sweep", str(tmp_path), "--heldout", "a.json", "--heldout", "b.json", "--env-kwargs", "{}"])
    run = tmp_path / "sweep" / "runs" / "r0"
    run.mkdir(parents=True)
    (run / "best_model.zip").write_bytes(b"")
    (tmp_path / "h.json").write_text(json.dumps({"roads": {"paper": {"models": {"other": {"vs_front": 1.0}}}}}))
    with pytest.raises(SystemExit, match=r"no rows for run\(s\) \['r0'\]"):
        check.main(["--sweep", str(tmp_path / "sweep"), "--heldout", str(tmp_path / "h.json"), "--env-kwargs", "{}"])
    (tmp_path / "h.json").write_text("[1]")
    with pytest.raises(SystemExit, match=r"not a readable heldout\.py"):
        check.main(["--sweep", str(tmp_path / "sweep"), "--heldout", str(tmp_path / "h.json"), "--env-kwargs", "{}"])


def test_keep_evaluated_keeps_the_model_each_evaluation_scored(
    tmp_path: Path, capsys: pytest.CaptureFixture, benchmark_script
) -> None:
    """--keep-evaluated: evaluated/<steps>.zip is the model each evaluations.jsonl row scored; a resume trims them."""
    from agents import load_agent
    from susp_gym.cli import train
    from susp_gym.evaluation import evaluate

    env_kwargs = {"episode_seconds": 0.5}
    run = tmp_path / "sweep" / "runs" / "r0"
    args = ["--algo", "ppo", "--total-timesteps", "256", "--out", str(run), "--no-progress", "--eval-freq", "128"]
    args += ["--eval-episodes", "2", *SHORT["ppo"], "-p", "residual=dlqr", "--env-kwargs", json.dumps(env_kwargs)]
    proc = main_in_process([*args, "--keep-evaluated"], capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    kept = sorted((run / "evaluated").glob("*.zip"))
    assert [int(p.stem) for p in kept] == [r["timesteps"] for r in rows] == [0, 128, 256]
    for path, row in zip(kept, rows, strict=True):
        agent = load_agent(path)
        res = evaluate("kept", agent.with_env, env_kwargs=env_kwargs, episodes=2, seed=train.EVAL_SEED_BASE)
        assert res.summary["rms_acc"] == pytest.approx(row["rms_acc"], rel=1e-12)
    assert rows[2]["rms_acc"] != rows[0]["rms_acc"]  # the models differ: each file is its own step's
    # selection_check ranks them all on one set of episodes.
    check = benchmark_script("selection_check")
    out = tmp_path / "sel.json"
    argv = ["--sweep", str(tmp_path / "sweep"), "--evaluated", "--episodes", "2", "--seed", str(train.EVAL_SEED_BASE)]
    assert check.main([*argv, "--env-kwargs", json.dumps(env_kwargs), "--out", str(out)]) == 0
    scored = json.loads(out.read_text())["models"]
    assert set(scored) == {"sweep/r0", "sweep/r0@0", "sweep/r0@128", "sweep/r0@256"}
    assert scored["sweep/r0@256"]["rms_acc_completed"] == pytest.approx(rows[2]["rms_acc"], rel=1e-12)
    # Tables name a kept model by its run and steps, a best model by its run.
    from agents.agent import model_label

    assert (model_label(kept[1]), model_label(run / "best_model.zip")) == ("r0@128", "r0")
    # Resuming from 128 steps drops the later rows and the models kept for them.
    assert train.trim_evaluations(run, 128) == 1
    assert [int(p.stem) for p in sorted((run / "evaluated").glob("*.zip"))] == [0, 128]
    assert not (run / "evaluated" / f"{256:010d}.vecnormalize.json").exists()


def test_a_road_free_agent_records_its_filter_and_ships_only_onto_its_own_observation(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import agents.agent
    import agents.ship
    from agents import load_agent
    from agents.features import MemorySpec

    env_kwargs = {"episode_seconds": 0.5, "filter": "road_free"}
    run = tmp_path / "run"
    args = ["--algo", "ppo", "--total-timesteps", "128", "--out", str(run), "--no-progress", "--eval-freq", "128"]
    args += ["--eval-episodes", "1", *SHORT["ppo"], "-p", "residual=dlqr", "--env-kwargs", json.dumps(env_kwargs)]
    proc = main_in_process(args, capsys)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert MemorySpec.from_json(json.loads((run / "config.json").read_text())["memory"]).filter == "road_free"
    assert load_agent(run / "best_model.zip").memory.observation_kwargs() == {"filter": "road_free"}
    trained = tmp_path / "trained"
    monkeypatch.setattr(agents.agent, "TRAINED_DIR", trained)
    monkeypatch.setattr(agents.ship, "TRAINED_DIR", trained)
    with pytest.raises(SystemExit):  # scored on the known-road filter: refused before anything is written
        agents.ship.main([str(run), "--name", "free", "--episodes", "1", "--env-kwargs", '{"filter": "known_road"}'])
    assert "observes the 'road_free' filter's estimate" in capsys.readouterr().err
    assert not trained.exists() or not list(trained.iterdir())
    ship_args = [str(run), "--name", "free", "--episodes", "1", "--env-kwargs", '{"episode_seconds": 1}']
    assert agents.ship.main(ship_args) == 0
    record = json.loads((trained / "free.json").read_text())
    assert record["evaluation"]["env_kwargs"] == {"filter": "road_free", "episode_seconds": 1}
    assert record["select_by"] == "rms_acc"  # train.py's default, as the run's config.json says
    assert load_agent(trained / "free.zip").memory.filter == "road_free"


def _rows(values, failed=()):
    return [{"rms_acc": v, "failed": i in failed, "peak_rsd": 0.1, "peak_rtf": 0.1} for i, v in enumerate(values)]


def test_the_one_standard_error_pick_is_the_earliest_model_within_one_se(benchmark_script) -> None:
    """benchmarks/selection_episodes.py: the paired one-SE rule, and the per-class means, on analytic cases."""
    se = benchmark_script("selection_episodes")
    passive = _rows([1.0] * 6)
    # Step 10k is lowest; 5k is 0.01 worse on every episode but one (SE 0.0017 < mean 0.0083): not within.
    # 0k is worse by a mean of 0.002 with an SE of about 0.006: within one SE, and earliest.
    best = [0.70, 0.72, 0.74, 0.76, 0.78, 0.80]
    models = {
        0: _rows([b + d for b, d in zip(best, [0.02, -0.02, 0.01, -0.01, 0.012, 0.0], strict=True)]),
        5000: _rows([b + 0.01 for b in best[:5]] + [best[5]]),
        10000: _rows(best),
    }
    assert se.one_se_pick(models, passive) == (10000, 0)
    # Clearly worse (every episode by 0.02 or more): 0k is not within one SE, 10k is kept.
    models[0] = _rows([b + 0.02 + 0.001 * i for i, b in enumerate(best)])
    assert se.one_se_pick(models, passive) == (10000, 10000)
    # A model that ends an episode early has another key's first term: never the pick.
    models[0] = _rows(best, failed={2})
    assert se.one_se_pick(models, passive) == (10000, 10000)
    by_class = se.class_means(models[10000], models[5000], passive, ["A", "A", "B", "B", "C", "C"])
    assert by_class["A"] == {"episodes": 2, "ratio": pytest.approx(0.71), "base_ratio": pytest.approx(0.72)}
    assert by_class["C"]["base_ratio"] == pytest.approx(0.795)
    by_class = se.class_means(models[10000], models[0], passive, ["A", "A", "B", "B", "C", "C"])
    assert by_class["B"]["episodes"] == 1  # the episode the other model did not complete is left out

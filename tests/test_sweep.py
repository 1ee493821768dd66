"""sweep.py: the grid, bad input, statistics over seeds, and real sweeps on local Ray and on a Ray head."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agents import sweep
from agents.sweep_stats import config_statistics, front_points, interval_estimates, learning_curves, write_statistics

ROOT = Path(__file__).resolve().parents[1]
# 300 steps of SAC with an early first update, one evaluation episode, a short held-out score.
SMALL = ["--algo", "sac", "--seeds", "0-1", "--total-timesteps", "300", "--eval-freq", "150", "--eval-episodes", "1"]
SMALL += ["--score-episodes", "2", "-p", "learning_starts=100", "-p", "batch_size=32", "--reps", "200"]
RAY_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_worker_niceness": "0"}


def run_sweep(args: list[str], timeout: float = 480) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **RAY_ENV}
    return subprocess.run(
        [sys.executable, str(ROOT / "sweep.py"), *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- the grid and bad input (no Ray)


def test_axes_and_seeds_parse_json_lists_and_ranges() -> None:
    assert sweep.parse_seeds("0-2,7") == [0, 1, 2, 7]
    assert sweep.parse_axis("learning_rate=1e-3,3e-4", "-p") == ("learning_rate", [1e-3, 3e-4])
    _, values = sweep.parse_axis('policy_kwargs={"net_arch": [64, 64]},{"net_arch": [256]}', "-p")
    assert values == [{"net_arch": [64, 64]}, {"net_arch": [256]}]
    assert sweep.parse_axis("features=full,minimal", "-p") == ("features", ["full", "minimal"])
    with pytest.raises(sweep.SweepError, match="--seeds"):
        sweep.parse_seeds("a-b")
    with pytest.raises(sweep.SweepError, match="KEY=V1,V2"):
        sweep.parse_axis("learning_rate", "-p")


def test_grid_is_the_product_of_the_axes_for_each_algorithm_and_seed() -> None:
    trials = sweep.build_trials(
        ["sac", "td3"], [0, 1], [("gamma", [0.98, 0.99])], [("acc", [1, 3])], [("speed", [15.0])], {"noise": False}
    )
    assert len(trials) == 2 * 2 * 2 * 2
    assert len({t["trial_id"] for t in trials}) == len(trials)
    assert len({t["config_id"] for t in trials}) == 8
    t = next(t for t in trials if t["algo"] == "td3" and t["hyperparams"]["gamma"] == 0.99 and t["seed"] == 1)
    assert t["env_kwargs"]["noise"] is False and t["env_kwargs"]["speed"] == 15.0
    assert t["env_kwargs"]["reward_weights"]["acc"] in (1, 3)
    argv = sweep.train_argv(t, {"total_timesteps": 10, "eval_freq": 5, "eval_episodes": 1, "torch_threads": 1,
                                "checkpoint_freq": 5}, Path("r"))  # fmt: skip
    assert argv[:4] == ["--algo", "td3", "--seed", "1"] and "gamma=0.99" in argv
    assert "--eval-env-kwargs" not in argv  # selection on each trial's training env, as train.py defaults
    settings = {"total_timesteps": 10, "eval_freq": 5, "eval_episodes": 1, "torch_threads": 1, "checkpoint_freq": 5}
    argv = sweep.train_argv(t, {**settings, "eval_env_kwargs": {"road": "paper", "speed": 20.0}}, Path("r"))
    i = argv.index("--eval-env-kwargs")
    assert json.loads(argv[i + 1]) == {"road": "paper", "speed": 20.0}
    assert "--keep-evaluated" not in argv
    argv = sweep.train_argv(t, {**settings, "keep_evaluated": True}, Path("r"))
    from susp_gym.cli import train

    assert train.config_from_args(train.build_parser().parse_args(argv), argv).keep_evaluated
    assert "--select-by" not in argv  # absent (older sweeps) or rms_acc: train.py's default
    argv = sweep.train_argv(t, {**settings, "select_by": "rms_ratio"}, Path("r"))
    assert train.config_from_args(train.build_parser().parse_args(argv), argv).select_by == "rms_ratio"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "sac,nosuch"], "unknown algorithm 'nosuch'"),
        (["-p", "learning_rate=1e-3", "-p", "nosuch_rate=1,2"], "unknown hyperparameter 'nosuch_rate' for sac"),
        (["-e", "nosuch=1,2"], "unknown keyword argument(s) ['nosuch']"),
        (["-r", "acc=1", "-r", "comfort=2"], "unknown reward weight(s) ['comfort']"),
        (["-e", "speed=-3"], "speed"),
        (["--total-timesteps", "0"], "--total-timesteps"),
        (["--env-kwargs", "[1]"], "--env-kwargs must be a JSON object"),
        (["--eval-env-kwargs", "[1]"], "--eval-env-kwargs must be a JSON object"),
        (["--eval-env-kwargs", '{"nosuch": 1}'], "--eval-env-kwargs: unknown keyword argument(s) ['nosuch']"),
        (["-p", "history=0"], "history must be an integer >= 1"),
        (["--select-by", "rms"], "--select-by must be one of ['rms_acc', 'rms_ratio'], got 'rms'"),
    ],
)
def test_bad_input_is_one_clear_error_before_any_trial(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exc:
        sweep.main([*args, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    assert "allowed" in err or not message.startswith("unknown")
    assert not out.exists()  # nothing written, nothing started


def test_unreachable_address_is_a_clear_error_within_30_s(tmp_path: Path) -> None:
    port = free_port()  # nothing listens there
    t0 = time.perf_counter()
    proc = run_sweep([*SMALL, "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "s")], timeout=60)
    assert time.perf_counter() - t0 < 30
    assert proc.returncode == 2
    assert f"cannot reach a Ray cluster at 127.0.0.1:{port}" in proc.stderr
    assert not (tmp_path / "s" / "runs").exists()


# ---------------------------------------------------------------- statistics (no Ray)


def fake_results(values: dict[int, float], failed_seed: int | None = None) -> tuple[list, dict]:
    trials = sweep.build_trials(["sac"], list(values), [], [], [], {})
    results = {}
    for t in trials:
        s = t["seed"]
        if s == failed_seed:
            results[t["trial_id"]] = {"status": "error", "error": "RuntimeError: boom"}
            continue
        h = {k: values[s] for k in ("rms_acc", "peak_acc", "peak_rsd", "max_peak_rsd", "peak_rtf", "max_peak_rtf")}
        results[t["trial_id"]] = {"status": "done", "steps_per_s": 100.0, "heldout": {**h, "within_limits": s != 1}}
    return trials, results


def test_statistics_over_seeds_iqm_ci_worst_and_failures() -> None:
    values = {0: 0.10, 1: 0.20, 2: 0.30, 3: 0.40, 4: 5.0, 5: 0.0}
    trials, results = fake_results(values, failed_seed=5)
    (cfg,) = config_statistics(trials, results, reps=500)
    m = cfg["metrics"]["rms_acc"]
    ok = np.array([0.1, 0.2, 0.3, 0.4, 5.0])
    assert m["mean"] == pytest.approx(ok.mean())
    # IQM of 5 values: the middle 50 %, i.e. 0.2, 0.3 and 0.4 weighted as scipy's trim_mean(0.25) does.
    from scipy.stats import trim_mean

    assert m["iqm"] == pytest.approx(trim_mean(ok, 0.25))
    assert m["iqm"] < m["mean"]  # the outlier seed moves the mean, not the IQM
    lo, hi = m["iqm_ci95"]
    assert lo <= m["iqm"] <= hi and lo >= ok.min() and hi <= ok.max()
    assert m["worst"] == 5.0 and m["worst_seed"] == 4
    assert cfg["failed_seeds"] == [1, 5]  # 1 left the limits, 5 errored
    assert cfg["failure_rate"] == pytest.approx(2 / 6)
    assert "boom" in next(iter(cfg["errors"].values()))
    points = front_points(trials, results, [cfg])
    assert len(points) == 5 + 1 and points[-1]["seed"] is None


def test_confidence_intervals_depend_on_their_seed_only() -> None:
    """The bootstrap draws from its own seeded generator: numpy's global state (which rliable's uses) is ignored."""
    vals = np.array([0.3, 1.2, 0.7, 2.5, 0.9, 1.6, 0.4, 1.1])
    np.random.seed(1)
    first = interval_estimates(vals, reps=200)
    np.random.seed(2)
    assert interval_estimates(vals, reps=200) == first
    assert interval_estimates(vals, reps=200, seed=1) != first  # another seed, other resamples
    lo, hi = first["iqm_ci95"]
    assert vals.min() <= lo <= first["iqm"] <= hi <= vals.max()
    # Two values: the resamples' IQM (nothing trimmed) spans both, so the 95 % interval is the pair itself.
    assert interval_estimates(np.array([1.0, 2.0]), reps=2000)["iqm_ci95"] == [1.0, 2.0]


def test_an_interrupted_sweeps_missing_trials_are_unfinished_not_failed() -> None:
    trials, results = fake_results({0: 0.1, 2: 0.3, 3: 0.4})
    del results[trials[2]["trial_id"]]  # seed 3 never wrote its result (the sweep was interrupted)
    (cfg,) = config_statistics(trials, results, reps=100)
    assert cfg["unfinished_seeds"] == [3] and cfg["failed_seeds"] == []
    assert cfg["failure_rate"] == 0.0  # over the two finished seeds
    assert "--resume" in cfg["errors"][trials[2]["trial_id"]]
    assert cfg["seeds_done"] == [0, 2]


def test_learning_curves_use_common_evaluations_and_last_row_of_a_repeated_step(tmp_path: Path) -> None:
    trials, results = fake_results({0: 0.1, 1: 0.2})
    evaluations = ([(100, 0.5), (200, 0.4), (200, 0.3)], [(100, 0.7), (200, 0.5), (300, 0.1)])
    for t, rows in zip(trials, evaluations, strict=True):
        run = tmp_path / "runs" / t["trial_id"]
        run.mkdir(parents=True)
        lines = [json.dumps({"timesteps": s, "rms_acc": v, "max_peak_rsd": 0.5}) for s, v in rows]
        (run / "evaluations.jsonl").write_text("\n".join(lines) + "\n")
    (curve,) = learning_curves(tmp_path, trials, reps=200).values()
    assert curve["timesteps"] == [100, 200]
    assert curve["rms_acc"]["iqm"] == pytest.approx([0.6, 0.4])  # 200: the resumed row 0.3, with 0.5
    stats = write_statistics(tmp_path, trials, results, reps=200)
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    assert json.loads((tmp_path / "sweep.json").read_text())["configs"][0]["config_id"] == "sac-c00"
    assert "sac" in stats["table"]


def test_training_state_tells_done_resumable_and_new(tmp_path: Path) -> None:
    assert sweep.training_state(tmp_path, 300) == "new"
    (tmp_path / "config.json").write_text(json.dumps({"algo": "sac"}))
    (tmp_path / "last_model.zip").write_bytes(b"")
    assert sweep.training_state(tmp_path, 300) == "resumable"  # a checkpoint, no finished record
    (tmp_path / "config.json").write_text(json.dumps({"timesteps_done": 300, "interrupted": False}))
    assert sweep.training_state(tmp_path, 300) == "done"
    (tmp_path / "config.json").write_text(json.dumps({"timesteps_done": 120, "interrupted": True}))
    assert sweep.training_state(tmp_path, 300) == "resumable"


# ---------------------------------------------------------------- real sweeps


def check_small_sweep(out: Path) -> dict:
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == ["sac-c00-s0", "sac-c00-s1"]
    for run in runs:
        for name in ("config.json", "evaluations.jsonl", "best_model.zip", "last_model.zip"):
            assert (out / "runs" / run / name).is_file(), (run, name)
        record = json.loads((out / "runs" / run / "config.json").read_text())
        assert record["timesteps_done"] == 300 and record["command"].startswith("python train.py --algo sac")
    stats = json.loads((out / "sweep.json").read_text())
    (cfg,) = stats["configs"]
    assert cfg["seeds_done"] == [0, 1]
    m = cfg["metrics"]["rms_acc"]
    per_seed = [r["heldout"]["rms_acc"] for r in stats["trials"]]
    assert m["mean"] == pytest.approx(np.mean(per_seed))
    assert m["worst"] == pytest.approx(max(per_seed))
    assert (out / "learning_curves.png").is_file()
    return stats


@pytest.mark.slow
def test_small_sweep_on_local_ray_writes_run_directories_and_statistics(tmp_path: Path) -> None:
    proc = run_sweep([*SMALL, "--out", str(tmp_path), "--num-cpus", "2"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    check_small_sweep(tmp_path)
    assert "rms_acc IQM [95% CI]" in proc.stdout


def descendants(pid: int) -> list[int]:
    """Process ids below ``pid`` (from /proc), so that a head's processes can be stopped by their own ids."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


@pytest.fixture
def ray_head() -> Iterator[dict[str, str]]:
    """A Ray head on 127.0.0.1 only (dashboard off), stopped by its own process id, also when the test fails."""
    ray_exe = shutil.which("ray") or str(Path(sys.executable).parent / "ray")
    port = free_port()
    temp = tempfile.mkdtemp(prefix="rayt", dir="/tmp")  # short: Ray's socket paths have a length limit
    cmd = [ray_exe, "start", "--head", "--block", "--port", str(port), "--node-ip-address", "127.0.0.1"]
    cmd += ["--include-dashboard=false", "--disable-usage-stats", "--num-cpus", "2", "--temp-dir", temp]
    client_port = free_port()
    cmd += ["--object-store-memory", str(100 * 1024**2), "--ray-client-server-port", str(client_port)]
    cmd += ["--dashboard-agent-listen-port", str(free_port())]
    log = open(Path(temp) / "head.log", "w")  # noqa: SIM115 (closed in finally)
    head = subprocess.Popen(cmd, env={**os.environ, **RAY_ENV}, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while True:
            assert head.poll() is None, (Path(temp) / "head.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the Ray head did not listen within 120 s"
            try:
                socket.create_connection(("127.0.0.1", port), timeout=2).close()
                break
            except OSError:
                time.sleep(1)
        time.sleep(3)  # the raylet registers after the GCS listens
        yield {"host_port": f"127.0.0.1:{port}", "client": f"ray://127.0.0.1:{client_port}"}
    finally:
        below = descendants(head.pid)
        head.send_signal(signal.SIGTERM)  # ray start --block stops its processes on SIGTERM
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait(timeout=10)
        for pid in below:
            if Path(f"/proc/{pid}").exists():
                os.kill(pid, signal.SIGKILL)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["host_port", "client"])
def test_small_sweep_on_a_ray_head_with_address(ray_head: dict[str, str], kind: str, tmp_path: Path) -> None:
    # HOST:PORT joins the cluster as a driver; ray://HOST:PORT goes through the head's Ray Client server.
    proc = run_sweep([*SMALL, "--out", str(tmp_path), "--address", ray_head[kind]])
    assert proc.returncode == 0, proc.stderr[-3000:]
    check_small_sweep(tmp_path)


@pytest.mark.slow
def test_killed_sweep_resumes_running_only_the_unfinished_trial(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **RAY_ENV}
    cmd = [sys.executable, str(ROOT / "sweep.py"), *SMALL, "--out", str(tmp_path), "--max-concurrent", "1"]
    driver = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = tmp_path / "trials" / "sac-c00-s0" / "result.json"
    try:
        deadline = time.monotonic() + 400
        while not first.is_file():
            assert driver.poll() is None and time.monotonic() < deadline, "the first trial did not finish"
            time.sleep(0.5)
        driver.kill()  # the driver killed, not asked to stop
        driver.wait(timeout=30)
    finally:
        if driver.poll() is None:
            driver.kill()
    time.sleep(5)  # the second trial's worker and train.py go down with the local Ray instance
    before = json.loads(first.read_text())
    assert before["status"] == "done"
    second = tmp_path / "trials" / "sac-c00-s1" / "result.json"
    assert not second.is_file() or json.loads(second.read_text())["status"] != "done"

    proc = run_sweep(["--resume", str(tmp_path)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 trial(s), 1 done, 1 to run" in proc.stdout
    assert json.loads(first.read_text()) == before  # not rerun
    assert json.loads(second.read_text())["status"] == "done"
    check_small_sweep(tmp_path)


@pytest.mark.slow
def test_a_failing_trial_is_reported_with_its_error_and_the_others_finish(tmp_path: Path) -> None:
    # A value the sweep's checks pass (they do not build the model) and SB3 refuses when train.py builds it.
    args = [*SMALL[:3], "0", *SMALL[4:], "-p", 'ent_coef="auto","auto_bogus"']
    proc = run_sweep([*args, "--out", str(tmp_path)])
    assert proc.returncode == 1
    good = json.loads((tmp_path / "trials" / "sac-c00-s0" / "result.json").read_text())
    bad = json.loads((tmp_path / "trials" / "sac-c01-s0" / "result.json").read_text())
    assert good["status"] == "done"
    assert bad["status"] == "error" and "train.py exited with code" in bad["error"]
    assert "trial sac-c01-s0 failed: RuntimeError: train.py exited" in proc.stderr
    configs = {c["config_id"]: c for c in json.loads((tmp_path / "sweep.json").read_text())["configs"]}
    assert configs["sac-c01"]["failure_rate"] == 1.0 and "sac-c01-s0" in configs["sac-c01"]["errors"]
    assert configs["sac-c00"]["seeds_done"] == [0]

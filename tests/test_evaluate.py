"""evaluate.py: every policy, mean and spread over seeds, the files it writes."""

from __future__ import annotations

import csv
import json

import pytest

from baselines import CONTROLLERS
from susp_gym.cli import evaluate
from susp_gym.figures import FIGURE_FILES
from susp_gym.metrics import TABLE3_KEYS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_policy_all_out_dir_writes_every_file(tmp_path, capsys):
    out = tmp_path / "run"
    code = evaluate.main(
        [
            "--policy",
            "all",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--env-kwargs",
            '{"episode_seconds": 2.0}',
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    # 'all' is every policy: those whose observation needs a road preview drive the same env with one added.
    expected = evaluate.policy_names()
    seers = {n for n in expected if getattr(CONTROLLERS.get(n), "requires_preview", False)} | {"ppo-preview"}
    shipped = {"ppo-preview-tire", "sac-preview-tire", "ppo-preview-smooth", "sac-preview-smooth", "sac-preview-5k"}
    assert shipped <= set(expected)
    assert seers <= set(expected) and "mpc-preview" in seers
    for name in expected:
        if name in CONTROLLERS:
            assert name in printed
    assert "paper pismc" in printed and "paper lqr" in printed and "paper passive" in printed
    assert 'mpc-preview, ppo-preview: on the same road, car and noise seeds with {"preview_seconds": 0.5}' in printed
    assert 'ppo-preview-tire, sac-preview-tire: on the same road, car and noise seeds with {"filter"' in printed
    assert (
        "mpc-preview-smooth, ppo-preview-smooth, sac-preview-5k, sac-preview-smooth: on the same road, car and noise "
        "seeds with "
        '{"filter": "road_preview"' in printed
    )

    rows = json.loads((out / "metrics.json").read_text())
    assert [r["policy"] for r in rows] == expected  # controllers, then shipped agents
    for row in rows:
        added = {"preview_seconds": 0.5} if row["policy"] in seers else {}
        if row["policy"].endswith("-preview-tire"):  # the shipped agents trained on the road-free filter
            added = {"preview_seconds": 0.5, "filter": "road_free"}
        if row["policy"].endswith(("-preview-smooth", "-preview-5k")):  # trained on the road-preview filter
            added = {"preview_seconds": 0.5, "filter": "road_preview"}
        assert row["env_kwargs"] == {"episode_seconds": 2.0, **added}, row["policy"]
    for row in rows:
        assert row["episodes"] == 2
        for key in (*TABLE3_KEYS, "peak_force", "failure_rate"):
            assert key in row
        for key in TABLE3_KEYS:
            assert f"{key}_std" in row and row[f"{key}_std"] >= 0.0
    by_name = {r["policy"]: r for r in rows}
    assert by_name["lqr"]["rms_acc_std"] > 0.0  # two noise seeds really differ
    assert by_name["pismc-paper"]["failure_rate"] == 1.0
    assert by_name["passive"]["failure_rate"] == 0.0 and by_name["passive"]["peak_force"] == 0.0

    with (out / "metrics.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [r["policy"] for r in table] == expected
    assert float(table[0]["rms_acc"]) == pytest.approx(rows[0]["rms_acc"])

    for fname in FIGURE_FILES:
        data = (out / fname).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000


def test_seeds_make_runs_repeatable(tmp_path):
    args = ["--policy", "lqr", "--episodes", "1", "--env-kwargs", '{"episode_seconds": 1.0}', "--no-progress"]
    evaluate.main([*args, "--seed", "5", "--out", str(tmp_path / "a"), "--no-figures"])
    evaluate.main([*args, "--seed", "5", "--out", str(tmp_path / "b"), "--no-figures"])
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a == b
    assert not (tmp_path / "a" / FIGURE_FILES[0]).exists()


def test_resolve_policy_and_errors():
    for name in CONTROLLERS:
        assert callable(evaluate.resolve_policy(name))
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        evaluate.resolve_policy("nope")
    assert evaluate.parse_policies("lqr, pismc,lqr") == ["lqr", "pismc"]
    assert evaluate.parse_policies("all") == evaluate.policy_names()
    with pytest.raises(SystemExit):
        evaluate.main(["--policy", "nope", "--no-progress"])
    with pytest.raises(SystemExit):
        evaluate.main(["--episodes", "0", "--no-progress"])
    with pytest.raises(SystemExit):
        evaluate.main(["--env-kwargs", "[1]", "--no-progress"])


def test_a_shipped_agent_gets_the_preview_and_filter_it_observes_and_a_clash_is_refused(tmp_path, monkeypatch, capsys):
    import shutil

    import agents.agent

    # The shipped agents under other names: what each observes is in its policy file's memory spec.
    for name, src in (("seer", "ppo-preview"), ("free", "ppo-preview-tire"), ("blind", "ppo-residual")):
        for ext in (".zip", ".json"):
            shutil.copy(agents.agent.TRAINED_DIR / f"{src}{ext}", tmp_path / f"{name}{ext}")
    (tmp_path / "alone.zip").write_bytes((tmp_path / "free.zip").read_bytes())  # a policy file without its record
    monkeypatch.setattr(agents.agent, "TRAINED_DIR", tmp_path)
    assert evaluate.observation_options("alone", {}) == {"preview_seconds": 0.5, "filter": "road_free"}
    assert evaluate.observation_options("blind", {}) == {}
    assert evaluate.observation_options("seer", {}) == {"preview_seconds": 0.5}
    assert evaluate.observation_options("free", {}) == {"preview_seconds": 0.5, "filter": "road_free"}
    assert evaluate.observation_options("free", {"preview_seconds": 0.5}) == {"filter": "road_free"}
    assert evaluate.observation_options("mpc-preview", {}) == {"preview_seconds": 0.5}
    assert evaluate.observation_options("mpc-preview", {"preview_seconds": 0.3}) == {}
    assert evaluate.observation_options("dlqr", {"filter": "road_free"}) == {}
    assert {"blind", "seer", "free", "mpc-preview"} <= set(evaluate.parse_policies("all", {}))
    # An env that sets the option otherwise: 'all' leaves the agent out with a note, a named one is an error.
    assert "seer" not in evaluate.parse_policies("all", {"preview_seconds": 0.3})
    assert "seer: seer observes a 0.5 s road preview" in capsys.readouterr().err
    assert "free" not in evaluate.parse_policies("all", {"filter": "known_road"})
    with pytest.raises(SystemExit):
        evaluate.main(
            ["--policy", "free", "--episodes", "1", "--no-progress", "--env-kwargs", '{"filter": "known_road"}']
        )
    err = capsys.readouterr().err
    want = '\'{"preview_seconds": 0.5, "filter": "road_free"}\' in --env-kwargs'
    assert f"free observes a 0.5 s road preview and the 'road_free' filter's estimate: give {want}" in err
    with pytest.raises(SystemExit):
        evaluate.main(["--policy", "seer", "--episodes", "1", "--no-progress", "--env-kwargs", '{"dt": 0.02}'])
    err = capsys.readouterr().err  # 25 samples at 20 ms, not its 50
    assert 'seer observes a 0.5 s road preview at dt = 0.01 s: give \'{"preview_seconds": 0.5, "dt": 0.01}\'' in err
    with pytest.raises(SystemExit):  # a front's members share one env: a needed option is an error there
        evaluate.main(["--front", "dlqr,seer", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert "seer observes a 0.5 s road preview: a front's members share one env" in err


def test_evaluation_covers_the_whole_road_at_a_shorter_control_period():
    from baselines import Passive
    from susp_gym.evaluation import evaluate

    res = evaluate("passive", Passive.from_env, env_kwargs={"dt": 0.005, "noise": False}, episodes=1)
    assert res.summary["steps"] == 3000 and res.summary["duration"] == pytest.approx(15.0)


def _main_error(args, capsys) -> str:
    """evaluate.py's one-line error for ``args`` (exit status 2, no traceback)."""
    with pytest.raises(SystemExit) as exc:
        evaluate.main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("suite", [[], ["--suite", "robustness", "--roads", "paper"]])
def test_out_is_checked_before_any_episode_runs(tmp_path, capsys, monkeypatch, suite):
    from susp_gym import robustness

    ran = []
    monkeypatch.setattr(evaluate, "evaluate", lambda *a, **k: ran.append(a))
    monkeypatch.setattr(robustness, "run_suite", lambda *a, **k: ran.append(a))
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out, text in ((a_file, "is a file"), (a_file / "sub", "cannot be created")):
        line = _main_error(["--policy", "passive,lqr", "--out", str(out), "--no-progress", *suite], capsys)
        assert "--out" in line and text in line
    assert not ran


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--roads", "nonsense"], "road must be"),
        (["--roads", ","], "at least one road"),
        (["--env-kwargs", '{"sensor_std": -1}'], "sensor_std"),
        (["--env-kwargs", '{"randomize": true}'], "randomize"),
        (["--env-kwargs", "[1]"], "--env-kwargs must be a JSON object"),
        (["--policy", "nope"], "unknown policy"),
    ],
)
def test_robustness_suite_gives_one_line_errors_before_work(tmp_path, capsys, args, text):
    line = _main_error(["--suite", "robustness", "--episodes", "2", "--out", str(tmp_path / "o"), *args], capsys)
    assert text in line
    assert not (tmp_path / "o").exists()


def test_robustness_suite_prints_progress_when_stderr_is_not_a_terminal(tmp_path, capsys):
    args = ["--suite", "robustness", "--episodes", "2", "--policy", "lqr", "--roads", "paper"]
    args += ["--out", str(tmp_path), "--env-kwargs", '{"episode_seconds": 0.3}']
    assert evaluate.main(args) == 0
    err = capsys.readouterr().err  # captured: not a terminal
    assert "robustness" in err and "4/4" in err


def test_all_leaves_out_what_needs_a_missing_package_and_a_named_one_says_what_to_install(monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "osqp" else real(name, *a))
    names = evaluate.parse_policies("all", {})
    # mpc's QP, and the agents whose base law is an MPC, need osqp; the dlqr-based agents do not.
    needs_osqp = {"mpc", "mpc-preview", "mpc-preview-smooth", "ppo-preview-tire", "sac-preview-tire"}
    assert not (needs_osqp | {"ppo-preview-smooth", "sac-preview-smooth", "sac-preview-5k"}) & set(names)
    assert {"dlqr", "ppo-preview", "ppo-residual"} <= set(names)
    assert "note: skipping ppo-preview-tire: needs osqp" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate.main(["--policy", "sac-preview-tire", "--episodes", "1", "--no-progress"])
    assert "sac-preview-tire needs osqp: pip install -e '.[mpc]'" in capsys.readouterr().err


def test_all_says_why_it_leaves_out_a_controller_whose_observation_clashes(capsys):
    names = evaluate.parse_policies("all", {"filter": "road_free", "preview_seconds": 0.5})
    assert "mpc-preview-smooth" not in names and "mpc-preview" in names
    err = capsys.readouterr().err
    assert "note: skipping mpc-preview-smooth: mpc-preview-smooth observes the 'road_preview' filter's estimate" in err

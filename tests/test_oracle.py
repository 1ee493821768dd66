"""The clairvoyant oracle: known answers, the replay against the NLP, the bounds, the cache, bad input, the CLI."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

pytest.importorskip("casadi")

from susp_gym import oracle
from susp_gym.cli import evaluate
from susp_gym.envs.config import EnvConfig
from susp_gym.metrics import episode_metrics
from susp_gym.params import QuarterCarParams
from susp_gym.plant import simulate

# A 1 s road with one 0.1 m bump: 100 control periods, both bounds active at max_rsd = 0.2.
BUMP = {"road": "bump", "speed": 20.0, "road_options": {"start": 0.2, "duration": 1.0}}
RTOL = oracle.CONSTRAINT_RTOL


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    # Nothing of these tests goes to the user's cache.
    monkeypatch.setenv(oracle.CACHE_ENV, str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def bump_solution() -> oracle.OracleResult:
    return oracle.solve(BUMP, max_rsd=0.2)


def test_replay_matches_the_nlp_and_keeps_both_bounds(bump_solution):
    res = bump_solution
    m = res.metrics
    assert res.converged and res.status == "Solve_Succeeded"
    assert res.forces.shape == (100,) and np.all(np.abs(res.forces) <= 3000.0)
    # The transcription is the env's plant: same RK4, same road samples, to rounding.
    assert res.replay_error < 1e-9
    assert res.objective == pytest.approx(m["rms_acc"] ** 2, rel=1e-6)
    # Both bounds hold on the physics grid of the replay, and bind: without them the RMS would be lower.
    assert m["peak_rsd"] <= 0.2 * (1 + RTOL) and m["peak_rtf"] <= 0.95 * (1 + RTOL)
    assert m["peak_rsd"] >= 0.2 * (1 - RTOL) and m["peak_rtf"] >= 0.95 * (1 - RTOL)
    loose = oracle.solve(BUMP, max_rsd=1.0, max_rtf=1.0)
    assert loose.converged and loose.metrics["rms_acc"] < 0.5 * m["rms_acc"]
    assert set(m) == set(episode_metrics(res.trajectory))  # the same keys as every table row


def test_oracle_beats_a_controller_within_that_controllers_own_peaks():
    # The controller's force sequence is a feasible point of the oracle's problem with its own peaks as bounds.
    from baselines import LQR
    from susp_gym.evaluation import evaluate as run

    kwargs = {**BUMP, "road_options": {**BUMP["road_options"], "height": 0.05}}
    row = run("lqr", LQR.from_env, env_kwargs={**kwargs, "noise": False}).summary
    assert row["peak_rsd"] < 1.0 and row["peak_rtf"] < 1.0
    res = oracle.solve(kwargs, max_rsd=row["peak_rsd"], max_rtf=row["peak_rtf"])
    assert res.converged
    assert res.metrics["rms_acc"] < row["rms_acc"]


def test_zero_road_gives_zero_force():
    res = oracle.solve({"road": [[0.0, 0.0], [0.5, 0.0]]}, max_rsd=0.1)
    assert res.converged
    assert np.max(np.abs(res.forces)) < 1e-3  # N
    assert res.metrics["rms_acc"] < 1e-6 and res.metrics["peak_rsd"] < 1e-6


def test_unconstrained_linear_car_is_the_least_squares_solution():
    """Linear spring and damper, bounds inactive: the body acceleration is affine in the forces.

    The least-squares forces come from the plant kernel's impulse responses (numpy, no CasADi).
    """
    params = QuarterCarParams(k_sn=0.0, b_sn=0.0)
    kwargs = {"params": params, "road": "sine", "road_options": {"amplitude": 0.005, "frequency": 2.0},
              "episode_seconds": 0.5, "max_force": 1e5}  # fmt: skip
    config = EnvConfig.from_kwargs(kwargs)
    road, n, n_sub, h = config.fixed_road(), config.n_steps, config.n_sub, config.h
    _, _, free = simulate(params, road, np.zeros(n), n_sub, h, fine=True)
    unit = 1000.0  # N: any force works, the map is linear
    cols = [simulate(params, road, unit * np.eye(n)[k], n_sub, h, fine=True)[2][:, 0] - free[:, 0] for k in range(n)]
    G = np.array(cols).T / unit  # (n n_sub, n): body acceleration per newton of each period's force
    expected, *_ = np.linalg.lstsq(G, -free[:, 0], rcond=None)
    res = oracle.solve(kwargs, max_rsd=1.0, max_rtf=1.0)
    assert res.converged
    assert res.metrics["peak_rsd"] < 0.9 and res.metrics["peak_rtf"] < 0.9  # the bounds are inactive
    assert np.max(np.abs(expected)) < 0.5 * 1e5  # and so is the force limit
    np.testing.assert_allclose(res.forces, expected, rtol=0, atol=1e-5 * np.max(np.abs(expected)))
    assert res.objective == pytest.approx(np.mean((G @ expected + free[:, 0]) ** 2), rel=1e-6)


def test_odd_damper_and_another_control_period_replay_exactly():
    kwargs = {**BUMP, "damper": "odd", "dt": 0.005, "physics_dt": 0.0005, "max_force": 2500.0}
    res = oracle.solve(kwargs, max_rsd=0.3)
    assert res.converged and res.forces.shape == (200,)
    assert res.replay_error < 1e-9
    assert res.metrics["peak_rsd"] <= 0.3 * (1 + RTOL) and np.all(np.abs(res.forces) <= 2500.0)


def test_block_derivatives_equal_casadis_own():
    import casadi as ca

    for kwargs in ({"episode_seconds": 0.05}, {"episode_seconds": 0.03, "damper": "odd", "dt": 0.005}):
        problem = oracle._build(kwargs, oracle.check_problem(kwargs))
        solver = problem.solver
        w = ca.MX.sym("w", solver.size_in("x0")[0])
        f = solver.get_function("nlp_f")(w, ca.MX(0, 0))
        g = solver.get_function("nlp_g")(w, ca.MX(0, 0))
        ref = ca.nlpsol("ref", "ipopt", {"x": w, "f": f, "g": g}, {"ipopt.print_level": 0, "print_time": False})
        rng = np.random.default_rng(3)
        x, lam_g = 0.1 * rng.normal(size=w.numel()), rng.normal(size=g.numel())
        for name, args in (("nlp_grad_f", [x, []]), ("nlp_jac_g", [x, []]), ("nlp_hess_l", [x, [], 0.7, lam_g])):
            ours, theirs = solver.get_function(name)(*args), ref.get_function(name)(*args)
            ours = ours if isinstance(ours, (list, tuple)) else [ours]
            theirs = theirs if isinstance(theirs, (list, tuple)) else [theirs]
            for a, b in zip(ours, theirs, strict=True):
                assert a.sparsity() == b.sparsity(), name
                np.testing.assert_allclose(np.array(ca.densify(a)), np.array(ca.densify(b)), rtol=1e-9, atol=1e-9)


def test_replay_policy_is_open_loop_in_batches(bump_solution):
    from susp_gym.evaluation import evaluate as run

    # Sensor noise on, two episodes in the batched env: the forces, hence the physics, do not change.
    res = run("oracle", lambda env: oracle.ReplayPolicy(bump_solution.forces, 3000.0), env_kwargs=BUMP, episodes=2)
    for row in res.episodes:
        assert row["rms_acc"] == pytest.approx(bump_solution.metrics["rms_acc"], rel=1e-12)
        assert row["peak_force"] == pytest.approx(bump_solution.metrics["peak_force"], rel=1e-12)


def test_result_round_trips_through_json(bump_solution):
    data = json.loads(json.dumps(bump_solution.to_dict(), allow_nan=False))
    back = oracle.OracleResult.from_dict(data)
    assert np.array_equal(back.forces, bump_solution.forces)
    assert back.metrics == bump_solution.metrics and back.status == bump_solution.status
    assert back.to_dict() == bump_solution.to_dict()
    for broken in (
        {**data, "forces": []},
        {**data, "iterations": 1.5},
        {k: v for k, v in data.items() if k != "status"},
    ):
        with pytest.raises(ValueError):
            oracle.OracleResult.from_dict(broken)


def test_frontier_is_cached_as_json_and_a_bad_file_is_ignored(tmp_path, monkeypatch):
    kwargs = {**BUMP, "road_options": {"start": 0.1, "duration": 0.5}}
    cache = tmp_path / "frontier"
    first = oracle.frontier(kwargs, rsd_values=(0.3, 0.5), cache_dir=cache)
    assert [r.max_rsd for r in first] == [0.3, 0.5] and all(r.converged and not r.from_cache for r in first)
    assert first[0].metrics["rms_acc"] >= first[1].metrics["rms_acc"] * (1 - 1e-6)  # less travel, less comfort
    files = sorted(cache.glob("*.json"))
    assert len(files) == 2
    for f in files:
        doc = json.loads(f.read_text())
        assert doc["key"]["road_sha256"] and doc["key"]["max_rtf"] == 0.95

    solved = []
    real_solve = oracle._solve
    monkeypatch.setattr(oracle, "_solve", lambda *a: solved.append(a[1]) or real_solve(*a))
    again = oracle.frontier(kwargs, rsd_values=(0.3, 0.5), cache_dir=cache)
    assert solved == [] and all(r.from_cache for r in again)
    for a, b in zip(first, again, strict=True):
        assert np.array_equal(a.forces, b.forces) and a.metrics["rms_acc"] == b.metrics["rms_acc"]

    # A file that does not parse, and one whose forces were changed: both ignored, solved again, rewritten.
    by_rsd = {json.loads(f.read_text())["key"]["max_rsd"]: f for f in files}
    by_rsd[0.3].write_text("{not json")
    doc = json.loads(by_rsd[0.5].read_text())
    doc["result"]["forces"][10] += 100.0
    by_rsd[0.5].write_text(json.dumps(doc))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        third = oracle.frontier(kwargs, rsd_values=(0.3, 0.5), cache_dir=cache)
    assert sorted(solved) == [0.3, 0.5] and not any(r.from_cache for r in third)
    assert sum("ignoring the oracle cache file" in str(w.message) for w in caught) == 2
    assert oracle.load_cached(kwargs, 0.5, 0.95, cache) is not None  # rewritten

    # Another road, car or bound is another key.
    assert oracle.load_cached({**kwargs, "max_force": 2900.0}, 0.5, 0.95, cache) is None
    assert oracle.load_cached(kwargs, 0.5, 0.9, cache) is None


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(oracle.CACHE_ENV, str(tmp_path / "c"))
    assert oracle.default_cache_dir() == tmp_path / "c" / "oracle"
    monkeypatch.delenv(oracle.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert oracle.default_cache_dir() == tmp_path / "x" / "susp-gym" / "oracle"


@pytest.mark.parametrize(
    ("kwargs", "max_rsd", "max_rtf", "text"),
    [
        ({}, 0.0, 0.95, "max_rsd must be a finite number in (0, 1]"),
        ({}, -0.1, 0.95, "max_rsd must be a finite number in (0, 1]"),
        ({}, math.nan, 0.95, "max_rsd must be a finite number in (0, 1]"),
        ({}, math.inf, 0.95, "max_rsd must be a finite number in (0, 1]"),
        ({}, 1.5, 0.95, "max_rsd must be a finite number in (0, 1]"),
        ({}, True, 0.95, "max_rsd must be a number"),
        ({}, "0.2", 0.95, "max_rsd must be a number"),
        ({}, 0.2, 0.0, "max_rtf must be a finite number in (0, 1]"),
        ({}, 0.2, math.nan, "max_rtf must be a finite number in (0, 1]"),
        ({}, 0.2, 2.0, "max_rtf must be a finite number in (0, 1]"),
        ({"road": "iso8608-C"}, 0.2, 0.95, "road_options={'seed': <int>}"),
        ({"randomize": True}, 0.2, 0.95, "randomize must be False"),
        ({"process_std": 0.5}, 0.2, 0.95, "process_std must be 0"),
        ({"actuator_bandwidth": 5.0}, 0.2, 0.95, "actuator_bandwidth and actuator_rate_limit must be None"),
        ({"actuator_rate_limit": 1e5}, 0.2, 0.95, "actuator_bandwidth and actuator_rate_limit must be None"),
        ({"nominal_params": QuarterCarParams(m_s=300.0)}, 0.2, 0.95, "leave nominal_params unset"),
        ({"speed": -1.0}, 0.2, 0.95, "speed must be"),
    ],
)
def test_bad_input_is_one_clear_error_before_solving(monkeypatch, kwargs, max_rsd, max_rtf, text):
    monkeypatch.setattr(oracle, "_build", lambda *a: pytest.fail("solved despite bad input"))
    with pytest.raises(ValueError) as err:
        oracle.solve(kwargs, max_rsd=max_rsd, max_rtf=max_rtf)
    assert text in str(err.value)
    with pytest.raises(ValueError):
        oracle.frontier(kwargs, rsd_values=(max_rsd,), max_rtf=max_rtf)


def test_noise_off_allows_process_std_and_sensor_noise_is_allowed():
    oracle.check_problem({"noise": False, "process_std": 0.5})
    oracle.check_problem({"noise": True, "sensor_std": (1e-3, 1e-2), "filter": "road_free", "accelerometer_std": 0.1})
    oracle.check_problem({"road": "iso8608-C", "road_options": {"seed": 3}})


def test_missing_casadi_and_bad_frontier_values_are_value_errors(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "casadi" else real(name, *a))
    with pytest.raises(ValueError, match=r"pip install -e '\.\[oracle\]'"):
        oracle.solve({})
    with pytest.raises(ValueError, match="needs CasADi"):
        oracle.frontier({}, cache_dir=None, use_cache=False)
    monkeypatch.setattr(importlib.util, "find_spec", real)
    for values, text in (((), "at least one"), ("0.1", "sequence of numbers"), ((0.1, 0.0), "max_rsd")):
        with pytest.raises(ValueError, match=text):
            oracle.frontier({}, rsd_values=values)


def test_cli_adds_a_labelled_oracle_row(capsys):
    code = evaluate.main(
        ["--policy", "passive,oracle", "--oracle-rsd", "0.3", "--env-kwargs", json.dumps(BUMP), "--no-oracle",
         "--no-progress"]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "oracle(rsd<=0.3)" in out
    assert "oracle(rsd<=0.3): clairvoyant, not a controller" in out and "Solve_Succeeded" in out


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--policy", "oracle", "--oracle-rsd", "0"], "max_rsd must be a finite number in (0, 1]"),
        (["--policy", "oracle", "--oracle-rsd", "nan"], "max_rsd must be a finite number in (0, 1]"),
        (["--policy", "lqr", "--oracle-rsd", "0.2"], "--oracle-rsd is the bound of --policy oracle"),
        (["--policy", "oracle", "--road", "iso8608-C"], "road_options={'seed': <int>}"),
        (["--policy", "oracle", "--env-kwargs", '{"randomize": true}'], "randomize must be False"),
        (["--policy", "oracle", "--suite", "robustness"], "the suite draws them"),
    ],
)
def test_cli_bad_oracle_input_is_a_parser_error(capsys, args, text):
    with pytest.raises(SystemExit):
        evaluate.main([*args, "--no-oracle", "--no-progress"])
    assert text in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kwargs", "max_rsd"),
    [
        ({}, 0.10),
        ({}, 0.172),
        ({}, 0.30),
        ({}, 0.80),
        ({"road": "iso8608-C", "speed": 20, "road_options": {"seed": 0}}, 0.172),
    ],
)
def test_full_roads_converge_and_keep_the_bounds(kwargs, max_rsd):
    res = oracle.solve(kwargs, max_rsd=max_rsd)
    assert res.converged, res.status
    assert res.forces.shape == (1500,) and res.replay_error < 1e-9
    assert res.metrics["peak_rsd"] <= max_rsd * (1 + RTOL) and res.metrics["peak_rtf"] <= 0.95 * (1 + RTOL)


def test_the_cache_key_names_the_road_not_the_machine_that_sampled_it() -> None:
    # numpy's sines may differ in their last bits between processors: the key must not.
    road = EnvConfig().fixed_road()
    assert oracle.road_digest(np.nextafter(road, np.inf)) == oracle.road_digest(road)
    assert oracle.road_digest(np.nextafter(road, -np.inf)) == oracle.road_digest(road)
    assert oracle.road_digest(-np.zeros(3)) == oracle.road_digest(np.zeros(3))
    moved = road.copy()
    moved[len(road) // 2] += 1e-6  # a micrometre at one sample is another road
    assert oracle.road_digest(moved) != oracle.road_digest(road)

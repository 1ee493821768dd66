"""Sampled-data LQR and MPC: the discretisation, the gains, the QP's answers, preview, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal

import susp_gym  # noqa: F401  (registers the env)
from baselines import CONTROLLERS, DLQR, LQR
from baselines.dlqr import (
    TIRE_DEFLECTION,
    TO_RELATIVE,
    SampledRideWeights,
    design_dlqr,
    sampled_ride_model,
    van_loan,
)
from baselines.lqr import RideWeights, design_lqr
from susp_gym.models import QUARTER_CAR
from susp_gym.params import PAPER_PARAMS

P = PAPER_PARAMS
DT = 0.01
MAX_FORCE = 3000.0

osqp = pytest.importorskip("osqp")
from baselines.mpc import MPC, MPCPreview  # noqa: E402  (needs osqp)


# --------------------------------------------------------------------------- #
# Van Loan discretisation
# --------------------------------------------------------------------------- #
def test_van_loan_model_matches_cont2discrete():
    m = sampled_ride_model(P, DT)
    c = np.zeros((1, 4))
    ad, bd, *_ = scipy.signal.cont2discrete((m.a, np.hstack([m.b, m.e]), c, np.zeros((1, 2))), DT, method="zoh")
    np.testing.assert_allclose(m.ad, ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.hstack([m.bd, m.ed]), bd, rtol=1e-10, atol=1e-14)


def test_van_loan_cost_matches_simpson_quadrature_over_the_period():
    # z(t) = expm(F t) z0 with the force and road velocity held; int_0^dt z^T M z dt by composite Simpson.
    m = sampled_ride_model(P, DT, SampledRideWeights(acc=200.0))
    f = np.zeros((6, 6))
    f[:4, :4], f[:4, 4:5], f[:4, 5:] = m.a, m.b, m.e
    a_abs, b_abs, _ = QUARTER_CAR.linear_matrices(P)
    w = SampledRideWeights(acc=200.0)
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, DT, 401)
    step = scipy.linalg.expm(f * (t[1] - t[0]))
    for _ in range(3):
        z = [np.concatenate([rng.normal(size=4) * [0.02, 0.3, 0.003, 0.5], [rng.normal() * 800], [rng.normal()]])]
        for _ in t[1:]:
            z.append(step @ z[-1])
        z = np.array(z)
        # The integrand from the declaration's linear model in absolute coordinates (z_r = 0 at t = 0 is
        # immaterial: z_s'' depends on relative positions only), independently of the design's Q, N, R.
        x_abs = z[:, :4] @ np.linalg.inv(TO_RELATIVE).T
        acc = x_abs @ a_abs[1] + z[:, 4] * b_abs[1, 0]
        integrand = w.acc * acc**2 + w.deflection * z[:, 0] ** 2 + w.tire * z[:, 2] ** 2 + w.force * z[:, 4] ** 2
        simpson = scipy.integrate.simpson(integrand, x=t)
        assert z[0] @ m.md @ z[0] == pytest.approx(simpson, rel=1e-9)


def test_van_loan_scalar_case_closed_form():
    # x' = a x + b v, cost q x^2: M_d[0, 0] = q (e^{2 a dt} - 1) / (2 a).
    a, b, q, dt = -3.0, 2.0, 5.0, 0.1
    ad, bd, md = van_loan([[a]], [[b]], np.diag([q, 0.0]), dt)
    assert ad[0, 0] == pytest.approx(np.exp(a * dt), rel=1e-13)
    assert bd[0, 0] == pytest.approx(b * (np.exp(a * dt) - 1) / a, rel=1e-12)
    assert md[0, 0] == pytest.approx(q * (np.exp(2 * a * dt) - 1) / (2 * a), rel=1e-12)


# --------------------------------------------------------------------------- #
# dlqr
# --------------------------------------------------------------------------- #
def test_dlqr_gain_tends_to_the_continuous_lqr_gain_as_dt_goes_to_zero():
    k_c = design_lqr(P, RideWeights(acc=20.0))[1].reshape(4)
    errors = []
    for dt in (1e-3, 1e-4, 1e-5):
        k_d = design_dlqr(P, dt, SampledRideWeights(acc=20.0))[0].reshape(4)
        errors.append(np.linalg.norm(k_d - k_c) / np.linalg.norm(k_c))
    assert errors[-1] < 5e-3
    assert errors[0] > errors[1] > errors[2]  # converging


@pytest.mark.parametrize("acc", DLQR.front_values)
def test_dlqr_closed_loop_is_stable_with_and_without_the_tire_feedback(acc):
    c = DLQR(P, DT, MAX_FORCE, SampledRideWeights(acc=acc))
    assert np.max(np.abs(c.closed_loop_eigenvalues)) < 1.0
    k = c.gain_relative.copy()
    k[TIRE_DEFLECTION] = 0.0  # the known-road law
    assert np.max(np.abs(np.linalg.eigvals(c.model.ad - c.model.bd @ k[None, :]))) < 1.0


def test_dlqr_lowers_its_sampled_cost_below_the_continuous_gain_held():
    # The design objective: expected cost-to-go from a spread of states, sum x^T Q_d x + 2 x^T N_d u + u^T R_d u.
    k_d, _, m = design_dlqr(P, DT, SampledRideWeights(acc=300.0))
    k_c = design_lqr(P, RideWeights(acc=300.0))[1]
    sigma = np.diag([1e-4, 1e-2, 1e-5, 1e-2])

    def cost(k):
        a_cl = m.ad - m.bd @ k
        q = m.qd - m.nd @ k - k.T @ m.nd.T + k.T @ m.rd @ k
        return np.trace(scipy.linalg.solve_discrete_lyapunov(a_cl.T, q) @ sigma)

    assert cost(k_d) < cost(k_c)


def test_dlqr_uses_the_road_free_estimate_and_drops_the_unknown_tire_deflection_otherwise():
    env = gym.make("QuarterCarActive-v0", filter="road_free")
    c = DLQR.from_env(env)
    x_rel = np.array([0.01, 0.2, 0.002, -0.3], dtype=np.float32)
    action, _ = c.predict(x_rel)
    assert action[0] == pytest.approx(-(x_rel @ c.gain_relative) / MAX_FORCE, rel=1e-5)
    known = DLQR.from_env(gym.make("QuarterCarActive-v0"), weights=SampledRideWeights(body=0.0))  # 4-state law
    x_abs = np.array([0.05, 0.2, 0.04, -0.3])
    expected = -(np.array([0.01, 0.2, 0.0, -0.3]) @ known.gain_relative) / MAX_FORCE
    assert known.predict(x_abs)[0][0] == pytest.approx(expected, rel=1e-5)


# --------------------------------------------------------------------------- #
# MPC
# --------------------------------------------------------------------------- #
def test_unconstrained_mpc_with_the_dlqr_terminal_cost_gives_the_dlqr_action():
    # With P the Riccati solution, the finite-horizon optimum's first move is -K x (Bellman), any N.
    weights = SampledRideWeights(acc=100.0)
    dl = DLQR(P, DT, MAX_FORCE, weights)
    for horizon in (0.05, 0.4):
        mpc = MPC(P, DT, MAX_FORCE, weights, horizon=horizon, tolerance=1e-9, max_iter=200000)
        x = np.array([0.005, 0.05, 0.0005, -0.05])
        assert np.max(np.abs(mpc.predicted_limits(x, -np.ones(mpc.horizon_steps) * 0))) < 0.9
        sol, ok = mpc.solve(x, np.zeros(mpc.horizon_steps))
        assert ok
        assert mpc.first_move(sol) * MAX_FORCE == pytest.approx(-(x @ dl.gain_relative), rel=1e-5, abs=1e-3)


def test_the_unconstrained_shortcut_is_the_qp_solution_where_no_limit_binds():
    # Where the unconstrained minimiser keeps every limit it is the QP's optimum: OSQP, asked the same QP
    # at a tight tolerance, finds the same forces; where a limit binds, the shortcut is not taken.
    rng = np.random.default_rng(0)
    for preview in (False, True):
        mpc = MPC(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0), tolerance=1e-9, max_iter=200000, preview=preview)
        n = mpc.horizon_steps
        taken = 0
        for _ in range(20):
            x = rng.normal(0.0, [0.01, 0.1, 0.001, 0.1])
            w = rng.normal(0.0, 0.05, n) if preview else np.zeros(n)
            before = mpc.qp_solves
            sol, ok = mpc.solve(x, w)
            assert ok
            if mpc.qp_solves == before:
                taken += 1
                ref, ok_ref = mpc._solve_qp(x, w, bool(w.any()), None)
                assert ok_ref
                np.testing.assert_allclose(mpc.planned_forces(sol), mpc.planned_forces(ref), atol=1e-5)
        assert taken >= 10
    x = np.array([0.12, 1.0, 0.001, -0.5])  # RSD 0.8 and opening: the travel bound binds
    before = mpc.qp_solves
    sol, ok = mpc.solve(x, np.zeros(mpc.horizon_steps))
    assert ok and mpc.qp_solves == before + 1
    unconstrained = mpc._vx @ x
    peak = np.max(np.abs(mpc.predicted_limits(x, np.clip(unconstrained, -1, 1))[:, 0]))
    assert peak > 0.9
    assert np.max(np.abs(mpc.predicted_limits(x, mpc.planned_forces(sol))[:, 0])) < peak - 0.05


def test_move_suppression_is_the_closed_form_minimiser_and_the_qps_answer():
    """rate_weight adds r/dt (u_k - u_{k-1})^2: the shortcut's minimiser, OSQP's and a dense solve agree."""
    r = 1e-7
    mpc = MPC(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0), tolerance=1e-9, max_iter=200000, rate_weight=r)
    plain = MPC(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0), tolerance=1e-9, max_iter=200000)
    n = mpc.horizon_steps
    x = np.array([0.002, 0.02, 0.0002, 0.02])
    for v_prev in (0.0, 0.03, -0.05):
        sol, ok = mpc.solve(x, np.zeros(n), v_prev=v_prev)
        assert ok
        ref, ok_ref = mpc._solve_qp(x, np.zeros(n), False, None, v_prev)
        assert ok_ref
        np.testing.assert_allclose(mpc.planned_forces(sol), mpc.planned_forces(ref), atol=1e-5)
    assert mpc.qp_solves == 0  # the shortcut answered every solve above (_solve_qp, called directly, is OSQP)
    # Independent check: the cost written out by simulating the model forward, in newtons, its gradient at the
    # shortcut's forces by central differences (exact for a quadratic): zero at the minimiser.
    m = mpc.model
    v_prev = 0.03

    def cost(v: np.ndarray) -> float:
        xk, total, u_last = x.copy(), 0.0, v_prev * MAX_FORCE
        for k in range(n):
            u = v[k] * MAX_FORCE
            z = np.concatenate([xk, [u, 0.0]])
            total += z @ m.md @ z + r / DT * (u - u_last) ** 2
            xk, u_last = m.ad @ xk + m.bd[:, 0] * u, u
        return total + xk @ mpc.riccati @ xk

    def gradient(v: np.ndarray, step: float = 1e-4) -> np.ndarray:
        return np.array([(cost(v + step * e) - cost(v - step * e)) / (2 * step) for e in np.eye(n)])

    sol, _ = mpc.solve(x, np.zeros(n), v_prev=v_prev)
    v_star = mpc.planned_forces(sol)
    assert np.max(np.abs(gradient(v_star))) < 1e-6 * np.max(np.abs(gradient(np.zeros(n))))
    plain_star = plain.planned_forces(plain.solve(x, np.zeros(n))[0])
    assert np.max(np.abs(gradient(plain_star))) > 1e-3 * np.max(np.abs(gradient(np.zeros(n))))  # the term matters
    # A very heavy rate weight holds the last force; 0 is the plain law.
    stiff = MPC(P, DT, MAX_FORCE, SampledRideWeights(acc=300.0), rate_weight=1e3)
    assert abs(stiff.first_move(stiff.solve(x, np.zeros(n), v_prev=0.2)[0]) - 0.2) < 1e-3
    np.testing.assert_allclose(
        MPC(P, DT, MAX_FORCE, rate_weight=0.0).solve(x, np.zeros(n), v_prev=0.2)[0][:n],
        MPC(P, DT, MAX_FORCE).solve(x, np.zeros(n))[0][:n],
    )
    for bad in (-1.0, float("nan"), True, "1e-7"):
        with pytest.raises(ValueError, match="rate_weight must be a finite number >= 0"):
            MPC(P, DT, MAX_FORCE, rate_weight=bad)


def test_move_suppression_remembers_the_applied_force_per_env_and_forgets_it_at_episode_start():
    env = gym.make("QuarterCarActive-v0", episode_seconds=0.5)
    mpc = MPC.from_env(env, rate_weight=1e-6)
    obs = np.tile(np.array([0.01, 0.1, 0.001, 0.1], dtype=np.float32), (2, 1))
    a0, s = mpc.predict(obs)
    assert np.allclose(s[:, -1], a0[:, 0])  # the last column is the force applied, normalised
    a1, _ = mpc.predict(obs, s, episode_start=np.array([True, False]))
    np.testing.assert_allclose(a1[0], a0[0], rtol=1e-6)  # a new episode starts from zero force, as the first call
    assert abs(a1[1, 0] - a0[1, 0]) > 1e-4  # the other car remembers its force: the penalty pulls towards it
    plain = MPC.from_env(env)
    b0, t = plain.predict(obs)
    b1, _ = plain.predict(obs, t, episode_start=np.array([True, False]))
    np.testing.assert_allclose(b1, b0, rtol=1e-6)  # without the term the same observation gives the same force


def test_mpc_respects_the_force_limit_and_its_soft_travel_bound_when_feasible():
    mpc = MPC(P, DT, MAX_FORCE, SampledRideWeights(acc=3000.0), rsd_limit=0.3, tolerance=1e-6, max_iter=100000)
    dl = DLQR(P, DT, MAX_FORCE, SampledRideWeights(acc=3000.0))
    x = np.array([0.03, 0.5, 0.0, 0.0])  # 0.2 of the travel, opening at 0.5 m/s
    n = mpc.horizon_steps
    # The saturated dlqr law would break the bound: the constraint is active.
    xs, us = x.copy(), []
    for _ in range(n):
        us.append(np.clip(-(xs @ dl.gain_relative), -MAX_FORCE, MAX_FORCE) / MAX_FORCE)
        xs = dl.model.ad @ xs + dl.model.bd[:, 0] * us[-1] * MAX_FORCE
    assert np.max(np.abs(mpc.predicted_limits(x, np.array(us))[:, 0])) > 0.3
    sol, ok = mpc.solve(x, np.zeros(n))
    assert ok
    v = mpc.planned_forces(sol)
    assert np.all(np.abs(v) <= 1.0 + 1e-5)
    rsd = mpc.predicted_limits(x, v)[:, 0]
    assert np.max(np.abs(rsd)) <= 0.3 + 1e-3
    assert abs(mpc.predict(x.astype(np.float32))[0][0]) <= 1.0


def test_infeasible_start_returns_a_finite_force():
    mpc = MPC(P, DT, MAX_FORCE)
    for x in (np.array([0.3, 2.0, 0.05, -3.0]), np.array([-0.2, -1.0, -0.04, 4.0])):  # |RSD| 2, |RTF| 2.5
        action, state = mpc.predict(x.astype(np.float32))
        assert np.all(np.isfinite(action)) and abs(action[0]) <= 1.0
        assert np.all(np.isfinite(state))


def test_mpc_keeps_one_warm_start_per_env_and_resets_it_at_episode_start():
    mpc = MPC(P, DT, MAX_FORCE)
    obs = np.array([[0.01, 0.1, 0.001, 0.0], [-0.01, -0.1, 0.0, 0.2]], dtype=np.float32)
    a1, s1 = mpc.predict(obs)
    assert s1.shape == (2, mpc.state_size) and np.all(s1[:, 0] == 1.0)
    a2, _ = mpc.predict(obs, state=s1, episode_start=np.array([True, False]))
    np.testing.assert_allclose(a2, a1, atol=2e-3)
    assert mpc.fallbacks == 0


def test_mpc_falls_back_to_the_saturated_dlqr_law_and_counts_it():
    mpc = MPC(P, DT, MAX_FORCE, max_iter=1, osqp_settings={"check_termination": 1})
    x = np.array([0.12, 1.0, 0.001, -0.5])  # RSD 0.8 and opening: the limit binds, one iteration is not enough
    action, _ = mpc.predict(x.astype(np.float32))
    assert mpc.fallbacks == 1
    x_rel = mpc.relative_state(x[None, :])[0]  # known-road filter: the tire deflection taken as 0
    assert action[0] == pytest.approx(np.clip(-(x_rel @ mpc.gain_relative) / MAX_FORCE, -1, 1), rel=1e-5)
    # With move suppression the fallback's force is the one remembered, and no solution is kept to warm-start from.
    suppressed = MPC(P, DT, MAX_FORCE, max_iter=1, osqp_settings={"check_termination": 1}, rate_weight=1e-7)
    action, state = suppressed.predict(x.astype(np.float32))
    assert suppressed.fallbacks == 1 and state[0, 0] == 0.0
    assert state[0, -1] == pytest.approx(float(action[0]), rel=1e-6)


# --------------------------------------------------------------------------- #
# Preview
# --------------------------------------------------------------------------- #
class ExactPreview:
    """Appends ``p_k = z_r(t + k dt) - z_r(t)`` of a known road to a single env's observation."""

    def __init__(self, controller, road, dt: float) -> None:
        self.controller, self.road, self.dt, self.k = controller, road, dt, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and np.asarray(episode_start).any():
            self.k = 0
        t = self.k * self.dt
        n = self.controller.preview_steps
        p = self.road(t + self.dt * np.arange(1, n + 1)) - self.road(np.array([t]))
        self.k += 1
        return self.controller.predict(np.concatenate([obs, p]), state, episode_start, deterministic)


def test_exact_preview_of_a_step_beats_no_preview():
    from susp_gym.evaluation import rollout
    from susp_gym.metrics import episode_metrics

    t = np.array([0.0, 0.5, 0.55, 2.0])
    z = np.array([0.0, 0.0, 0.03, 0.03])  # a 3 cm step over 50 ms at 0.5 s

    def road(tt):
        return np.interp(tt, t, z)

    env_kwargs = {"road": np.column_stack([t, z]), "noise": False, "filter": "road_free", "episode_seconds": 2.0}
    scores = {}
    for label in ("mpc", "mpc-preview"):
        env = gym.make("QuarterCarActive-v0", **env_kwargs)
        if label == "mpc":
            policy = MPC.from_env(env)
        else:
            c = MPCPreview(P, DT, MAX_FORCE, preview_cutoff=None)  # exact preview: no smoothing
            c.set_filter_mode("road_free")
            c.set_preview(40)
            policy = ExactPreview(c, road, DT)
        scores[label] = episode_metrics(rollout(env, policy, seed=0))
    assert scores["mpc-preview"]["rms_acc"] < 0.8 * scores["mpc"]["rms_acc"]
    assert scores["mpc-preview"]["peak_rtf"] <= scores["mpc"]["peak_rtf"]


def test_road_forecast_is_the_velocity_between_preview_samples_then_zero():
    mpc = MPC(P, DT, MAX_FORCE, horizon=0.05, preview_cutoff=None)
    w = mpc.road_forecast(np.array([0.001, 0.003, 0.006]))
    np.testing.assert_allclose(w, [0.1, 0.2, 0.3, 0.0, 0.0])
    np.testing.assert_allclose(mpc.road_forecast(np.arange(1, 9) * 0.001), [0.1] * 5)


def test_preview_smoother_keeps_a_ramp_and_damps_scanner_noise():
    mpc = MPC(P, DT, MAX_FORCE, horizon=0.5)  # default cutoff
    ramp = np.arange(1, 51) * 0.002  # 0.2 m/s, anchored at p_0 = 0: second differences vanish
    np.testing.assert_allclose(mpc.road_forecast(ramp), [0.2] * 50, rtol=1e-9)
    noise = np.random.default_rng(0).normal(scale=0.002, size=(200, 50))
    raw = MPC(P, DT, MAX_FORCE, horizon=0.5, preview_cutoff=None)
    w_raw = np.array([raw.road_forecast(p) for p in noise])
    w_smooth = np.array([mpc.road_forecast(p) for p in noise])
    assert np.std(w_smooth) < 0.2 * np.std(w_raw)


def test_predict_takes_the_preview_columns_and_plain_controllers_ignore_them():
    c = LQR(P, DT, MAX_FORCE)
    obs = np.array([0.01, 0.1, 0.002, -0.2], dtype=np.float32)
    plain = c.predict(obs)[0]
    c.set_preview(3)
    np.testing.assert_array_equal(c.predict(np.concatenate([obs, [0.1, 0.2, 0.3]]))[0], plain)
    with pytest.raises(ValueError, match=r"shape \(7,\) or \(n, 7\)"):
        c.predict(obs)


# --------------------------------------------------------------------------- #
# Bad input, registration
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("name", ["acc", "deflection", "tire", "force"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_weights_must_be_finite_and_positive(name, value):
    with pytest.raises(ValueError, match=f"{name} weight must be finite and > 0"):
        SampledRideWeights(**{name: value})


def test_preview_cutoff_must_be_below_nyquist():
    with pytest.raises(ValueError, match="preview_cutoff must be None or in"):
        MPC(P, DT, MAX_FORCE, preview_cutoff=60.0)


def test_horizon_below_one_period_is_refused():
    with pytest.raises(ValueError, match="horizon must be at least one control period"):
        MPC(P, DT, MAX_FORCE, horizon=0.004)
    assert MPC(P, DT, MAX_FORCE, horizon=0.006).horizon_steps == 1


def test_negative_preview_is_refused():
    with pytest.raises(ValueError, match="preview steps must be an integer >= 0"):
        DLQR(P, DT, MAX_FORCE).set_preview(-1)


def test_mpc_preview_on_an_env_without_preview_is_refused():
    env = gym.make("QuarterCarActive-v0", episode_seconds=0.1)
    with pytest.raises(ValueError, match="mpc-preview uses road preview but the env has none"):
        MPCPreview.from_env(env)
    MPC.from_env(env)  # without preview: fine


def test_families_are_registered_and_build():
    env = gym.make("QuarterCarActive-v0", filter="road_free")
    for name in ("dlqr", "mpc", "mpc-preview"):
        assert name in CONTROLLERS
    for cls in (DLQR, MPC):
        assert cls.front_knob and len(cls.front_values) >= 4
        member = cls.front_member(cls.front_values[0])(env)
        assert member.weights.acc == cls.front_values[0]


def test_cli_gives_mpc_preview_a_preview_and_refuses_an_env_that_sets_none(capsys, tmp_path):
    import json

    from susp_gym.cli import evaluate

    assert {"mpc", "mpc-preview"} <= set(evaluate.parse_policies("all", {}))
    assert "mpc-preview" not in evaluate.parse_policies("all", {"preview_seconds": 0})
    assert evaluate.observation_options("mpc-preview", {}) == {"preview_seconds": 0.5}
    args = ["--policy", "passive,mpc-preview", "--episodes", "1", "--no-progress", "--no-oracle", "--no-figures"]
    args += ["--env-kwargs", '{"episode_seconds": 1.0}', "--out", str(tmp_path)]
    assert evaluate.main(args) == 0
    assert 'mpc-preview: on the same road, car and noise seeds with {"preview_seconds": 0.5}' in capsys.readouterr().out
    rows = {r["policy"]: r for r in json.loads((tmp_path / "metrics.json").read_text())}
    assert rows["passive"]["env_kwargs"] == {"episode_seconds": 1.0}
    assert rows["mpc-preview"]["env_kwargs"] == {"episode_seconds": 1.0, "preview_seconds": 0.5}
    assert rows["mpc-preview"]["peak_force"] > 0
    with pytest.raises(SystemExit):
        evaluate.main(["--policy", "mpc-preview", "--episodes", "1", "--env-kwargs", '{"preview_seconds": 0}'])
    assert "mpc-preview needs road preview" in capsys.readouterr().err

"""Classical baselines: gains against independent computations, stability, the policy interface."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import susp_gym  # noqa: F401  (registers the env)
from baselines import CONTROLLERS, LQR, PISMC, SDRELQR, PaperPISMC, Skyhook
from baselines.lqr import (
    FROM_RELATIVE,
    PAPER_WEIGHTS,
    TO_RELATIVE,
    RideWeights,
    design_lqr,
    lqr,
    lqr_newton,
    ride_cost_matrices,
)
from baselines.pismc import PAPER_GAINS, closed_loop_matrix, design_pismc
from baselines.skyhook import skyhook_gain
from susp_gym.params import PAPER_PARAMS
from susp_gym.plant import delta_f, linear_matrices, state_matrix

P = PAPER_PARAMS
SHORT = {"episode_seconds": 1.0}  # 100 steps: enough for the interface tests
# Controllers that run on an env without road preview (mpc-preview needs one: tests/test_dlqr_mpc.py).
WITHOUT_PREVIEW = [n for n, cls in CONTROLLERS.items() if not getattr(cls, "requires_preview", False)]


def hamiltonian_lqr(a, b, q, r, n):
    """LQR gain from the stable invariant subspace of the Hamiltonian (no Riccati solver)."""
    r_inv = np.linalg.inv(r)
    a_t = a - b @ r_inv @ n.T
    q_t = q - n @ r_inv @ n.T
    ham = np.block([[a_t, -b @ r_inv @ b.T], [-q_t, -a_t.T]])
    w, v = np.linalg.eig(ham)
    stable = v[:, w.real < 0]
    nx = a.shape[0]
    p = np.real(stable[nx:] @ np.linalg.inv(stable[:nx]))
    return r_inv @ (b.T @ p + n.T)


# --------------------------------------------------------------------------- #
# LQR
# --------------------------------------------------------------------------- #
def test_lqr_scalar_case_with_cross_term_matches_closed_form():
    # x' = a x + b u, cost q x^2 + 2 n x u + r u^2: with a~ = a - b n / r and
    # q~ = q - n^2 / r, P = r (a~ + sqrt(a~^2 + b^2 q~ / r)) / b^2 and K = (b P + n) / r.
    a, b, q, r, n = 0.7, 2.0, 3.0, 0.5, 0.4
    a_t, q_t = a - b * n / r, q - n * n / r
    p_exact = r * (a_t + np.sqrt(a_t**2 + b * b * q_t / r)) / b**2
    k, p, eig = lqr([[a]], [[b]], [[q]], [[r]], [[n]])
    assert p[0, 0] == pytest.approx(p_exact, rel=1e-12)
    assert k[0, 0] == pytest.approx((b * p_exact + n) / r, rel=1e-12)
    assert eig[0].real == pytest.approx(a - b * k[0, 0], rel=1e-12)
    assert eig[0].real < 0


def test_ride_lqr_gain_matches_hamiltonian_eigenvector_method():
    a_f, b_f, _ = linear_matrices(P)
    a_rel = TO_RELATIVE @ a_f @ FROM_RELATIVE
    q, n, r = ride_cost_matrices(a_rel, P.m_s, PAPER_WEIGHTS)
    k_ref = hamiltonian_lqr(a_rel, TO_RELATIVE @ b_f, q, r, n)
    k_abs, k_rel, eig = design_lqr(P)
    np.testing.assert_allclose(k_rel, k_ref, rtol=1e-8)
    np.testing.assert_allclose(k_abs, k_ref @ TO_RELATIVE, rtol=1e-8)
    assert np.all(eig.real < 0)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.linalg.eigvals(a_f - b_f @ k_abs)), rtol=1e-9)


def test_ride_cost_is_the_papers_weighted_outputs():
    # x^T Q x + 2 x^T N u + R u^2 must equal q1 z_s''^2 + q2 (z_s - z_u)^2 + q3 (z_u - z_r)^2 + r u^2.
    a_f, _, _ = linear_matrices(P)
    a_rel = TO_RELATIVE @ a_f @ FROM_RELATIVE
    q, n, r = ride_cost_matrices(a_rel, P.m_s, PAPER_WEIGHTS)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(size=4) * [0.05, 0.3, 0.05, 0.5]  # absolute, z_r = 0
        u = rng.normal() * 500
        xr = TO_RELATIVE @ x
        acc = (a_f @ x)[1] + u / P.m_s
        w = PAPER_WEIGHTS
        expected = w.acc * acc**2 + w.deflection * (x[0] - x[2]) ** 2 + w.tire * x[2] ** 2 + w.force * u**2
        got = xr @ q @ xr + 2 * xr @ n[:, 0] * u + r[0, 0] * u * u
        assert got == pytest.approx(expected, rel=1e-10)


def test_newton_kleinman_matches_schur_solver_on_a_nonlinear_state():
    x = np.array([0.06, 0.4, -0.02, -0.8])
    a_rel = TO_RELATIVE @ state_matrix(x, P) @ FROM_RELATIVE
    _, b_f, _ = linear_matrices(P)
    b_rel = TO_RELATIVE @ b_f
    q, n, r = ride_cost_matrices(a_rel, P.m_s, PAPER_WEIGHTS)
    k_schur = lqr(a_rel, b_rel, q, r, n)[0]
    k0 = design_lqr(P)[1]
    k_newton = lqr_newton(a_rel, b_rel, q, r, n, k0)
    assert k_newton is not None
    np.testing.assert_allclose(k_newton, k_schur, rtol=1e-8)
    assert not np.allclose(k_newton, k0, rtol=1e-3)  # the state really changes the gain
    assert lqr_newton(a_rel, b_rel, q, r, n, np.zeros((1, 4)) - 1e6) is None  # destabilising start


def test_sdre_gain_is_the_lqr_gain_at_equilibrium_and_resolved_elsewhere():
    sdre = SDRELQR(P, 0.01, 3000.0)
    fixed = LQR(P, 0.01, 3000.0)
    np.testing.assert_allclose(sdre.gain_at(np.zeros(4)), fixed.gain, rtol=1e-8)
    x = np.array([0.05, 0.3, 0.0, -0.5])
    np.testing.assert_allclose(sdre.gain_at(x), design_lqr(P, a_f=state_matrix(x, P))[0].reshape(4), rtol=1e-8)


def test_lqr_weights_are_validated():
    with pytest.raises(ValueError, match="force weight"):
        RideWeights(force=0.0)
    with pytest.raises(ValueError, match="acc weight"):
        RideWeights(acc=-1.0)


# --------------------------------------------------------------------------- #
# PI-SMC
# --------------------------------------------------------------------------- #
def test_paper_pismc_gains_give_an_unstable_sliding_loop():
    eig = PAPER_GAINS.closed_loop_eigenvalues(P)
    unstable = np.sort_complex(eig[eig.real > 0])
    assert unstable.size == 3
    np.testing.assert_allclose(unstable.real, [2.974, 14.313, 14.313], atol=1e-3)
    np.testing.assert_allclose(np.abs(unstable.imag), [0.0, 65.934, 65.934], atol=1e-3)


def test_designed_pismc_is_hurwitz_decoupled_and_equals_the_requested_loop():
    a_f, b_f, e_road = linear_matrices(P)
    for kwargs in ({}, {"poles": [-3 + 5j, -3 - 5j, -15 + 60j, -15 - 60j]}):
        gains = design_pismc(P, **kwargs)
        a_cl = closed_loop_matrix(a_f, b_f, gains.c, gains.e)
        assert np.max(np.linalg.eigvals(a_cl).real) < 0
        assert abs(gains.c @ e_road[:, 0]) == 0.0  # C E_road = 0: the road is decoupled
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(a_cl)), np.sort_complex([-3 + 5j, -3 - 5j, -15 + 60j, -15 - 60j]), rtol=1e-8
    )
    k_lqr = design_lqr(P)[0]
    a_cl = closed_loop_matrix(a_f, b_f, design_pismc(P).c, design_pismc(P).e)
    np.testing.assert_allclose(a_cl, a_f - b_f @ k_lqr, rtol=1e-9, atol=1e-9)


def test_pismc_design_rejects_a_road_coupled_surface():
    with pytest.raises(ValueError, match="C E_road = 0"):
        design_pismc(P, c=np.array([-300.0, 300.0, 1000.0, 1.0]))
    with pytest.raises(ValueError, match="negative real parts"):
        design_pismc(P, poles=[1.0, -2.0, -3.0, -4.0])


def test_pismc_equivalent_control_cancels_the_nonlinear_force():
    # On s = 0 the closed loop is A_f x - B K x + (I - B (CB)^-1 C) Δf(x): the last term must vanish.
    ctrl = PISMC(P, 0.01, 3000.0, gains=design_pismc(P, reaching_force=0.0))
    a_f, b_f, _ = linear_matrices(P)
    k = design_lqr(P)[0]
    x = np.array([[0.05, 0.4, -0.03, -0.9]])
    integral = -(x @ ctrl.gains.c)[:, None]  # puts the estimate on s = 0
    u, _ = ctrl.force(x, integral)
    x_dot = a_f @ x[0] + b_f[:, 0] * u[0] + delta_f(x[0], P)
    np.testing.assert_allclose(x_dot, (a_f - b_f @ k) @ x[0], rtol=1e-9, atol=1e-9)


def _run(env, ctrl):
    obs, _ = env.reset(seed=0)
    state, start = None, np.ones(1, dtype=bool)
    s_values, cx_values, infos = [], [], []
    while True:
        mem = ctrl.initial_state(1) if state is None else state
        if isinstance(ctrl, PISMC):
            s_values.append(ctrl.sliding_variable(obs[None].astype(np.float64), mem)[0])
            cx_values.append(float(obs @ ctrl.gains.c))
        action, state = ctrl.predict(obs, state, start)
        start[:] = False
        obs, reward, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return np.array(s_values), np.array(cx_values), infos, terminated, obs, reward


def test_designed_pismc_keeps_s_small_on_the_noise_free_nominal_plant():
    env = gym.make("QuarterCarActive-v0", noise=False)
    ctrl = PISMC.from_env(env)
    s, cx, infos, terminated, _, _ = _run(env, ctrl)
    assert not terminated and len(infos) == 1500
    # |s| stays a few percent of the surface's proportional part over the bump and the pothole.
    assert np.max(np.abs(s)) < 0.05 * np.max(np.abs(cx))
    assert max(abs(i["rsd"]) for i in infos) < 1.0


def test_paper_pismc_diverges_and_the_env_ends_cleanly():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("QuarterCarActive-v0", noise=False, terminate_on_travel=False)
        _, _, infos, terminated, obs, reward = _run(env, PaperPISMC.from_env(env))
        assert terminated and infos[-1]["diverged"]
        assert len(infos) < 100  # within the first second, long before the bump
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert np.isfinite(reward)
        # With the default travel limit it stops earlier, when |RSD| reaches 1.
        env = gym.make("QuarterCarActive-v0")
        _, _, infos, terminated, obs, _ = _run(env, PaperPISMC.from_env(env))
        assert terminated and infos[-1]["travel_exceeded"] and len(infos) < 100
        assert np.all(np.isfinite(obs))


# --------------------------------------------------------------------------- #
# Skyhook and the policy interface
# --------------------------------------------------------------------------- #
def test_skyhook_gain_is_documented_value():
    assert skyhook_gain(P) == pytest.approx(2 * 0.7 * np.sqrt(14500.0 * 343.0))
    assert 3000.0 < Skyhook(P, 0.01, 3000.0).c_sky < 3200.0  # 2 * 0.7 * sqrt(14500 * 343) = 3122 N s/m
    action, _ = Skyhook(P, 0.01, 3000.0).predict(np.array([0.0, 0.1, 0.0, 0.0]))
    assert action[0] == pytest.approx(-skyhook_gain(P) * 0.1 / 3000.0, rel=1e-6)


@pytest.mark.parametrize("name", WITHOUT_PREVIEW)
def test_actions_stay_in_bounds_batched_and_unbatched(name):
    env = gym.make("QuarterCarActive-v0", **SHORT)
    ctrl = CONTROLLERS[name].from_env(env)
    rng = np.random.default_rng(1)
    batch = (rng.normal(size=(7, 4)) * [0.2, 3.0, 0.2, 5.0]).astype(np.float32)
    batch[0] = env.observation_space.high
    batch[1] = env.observation_space.low
    actions, state = ctrl.predict(batch, episode_start=np.ones(7, dtype=bool))
    assert actions.shape == (7, 1) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    single, state1 = ctrl.predict(batch[2])
    assert single.shape == (1,) and env.action_space.contains(single)
    # mpc: each OSQP solve stops at its tolerance (1e-5, ~0.1 % of the first move), from its own iterate history.
    tol = 1e-4 if name.startswith("mpc") else 1e-7
    assert single[0] == pytest.approx(actions[2, 0], rel=1e-6, abs=tol)
    if ctrl.state_size:
        assert state.shape == (7, ctrl.state_size) and state1.shape == (1, ctrl.state_size)
    else:
        assert state is None and state1 is None


def test_stateful_controller_resets_its_integral_at_episode_start():
    ctrl = PISMC(P, 0.01, 3000.0)
    obs = np.array([[0.01, 0.1, 0.0, 0.0], [0.01, 0.1, 0.0, 0.0]])
    _, state = ctrl.predict(obs, state=np.array([[500.0], [500.0]]), episode_start=np.array([True, False]))
    fresh = ctrl.predict(obs[:1], state=None)[1]
    np.testing.assert_allclose(state[0], fresh[0])
    assert state[1, 0] != pytest.approx(fresh[0, 0])


@pytest.mark.parametrize("name", WITHOUT_PREVIEW)
def test_evaluate_policy_accepts_every_baseline(name):
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gym.make("QuarterCarActive-v0", **SHORT)
    ctrl = CONTROLLERS[name].from_env(env)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # SB3 asks for a Monitor wrapper; not needed here
        rewards, lengths = evaluate_policy(ctrl, env, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and all(np.isfinite(rewards))
    if name == "pismc-paper":
        assert all(n < 100 for n in lengths)  # ends early: unstable
    else:
        assert all(n == 100 for n in lengths)


def test_controllers_are_built_from_the_nominal_model_only():
    heavy = P.replace(m_s=400.0)
    env = gym.make("QuarterCarActive-v0", params=heavy, nominal_params=P, **SHORT)
    for name in WITHOUT_PREVIEW:
        ctrl = CONTROLLERS[name].from_env(env)
        assert ctrl.params is P and ctrl.dt == env.unwrapped.dt and ctrl.max_force == env.unwrapped.max_force

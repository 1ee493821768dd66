"""The clairvoyant oracle: the best force sequence on a road known in advance.

For one road whose profile is known before the episode (the paper road, a
seeded ISO 8608 road, an event, a user profile), the nominal car, zero initial
state and the env's timing, the oracle solves

    minimise    mean of z_s''^2 over every physics step (force term included)
    subject to  the nonlinear plant, RK4 at the env's physics step, force held over each control period
                |u_k| <= max_force               for every control period k
                |RSD| <= max_rsd, |RTF| <= max_rtf at every physics step

with CasADi and IPOPT, on the exact nonlinear model (no linearisation, no
noise, the exact state), and replays the optimal forces open loop through the
env's own plant (:func:`susp_gym.evaluation.evaluate`, noise off) to score them
with :func:`susp_gym.metrics.episode_metrics`. Every force sequence a policy can
apply on that road is a feasible point of the problem, so the oracle's optimum
is the least RMS body acceleration any controller, causal or not, can reach
within those limits (``docs/FRONTS.md``, "The oracle": the method, the
transcription and the limits).

The dynamics come from the model's declaration (:data:`susp_gym.models.quarter_car.QUARTER_CAR`):
its scalar functions are traced with CasADi symbols, and the RK4 steps repeat
the stages of :func:`susp_gym.plant.integrate_period` with the same road
samples, so the replay reproduces the solver's prediction to rounding.

CasADi is an optional dependency (``pip install -e '.[oracle]'``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from susp_gym.envs.config import EnvConfig
from susp_gym.models.quarter_car import QUARTER_CAR
from susp_gym.plant import simulate

DEFAULT_MAX_RSD = 1.0  # |RSD| = 1: the suspension travel x_r is used up (eq. 23)
DEFAULT_MAX_RTF = 0.95  # |RTF| = 1: the tire's dynamic load equals its static load (eq. 24), it is about to lift
# Peak-RSD bounds of the frontier, up to the whole travel; 0.172 is the paper's PI-SMC peak RSD (Table 3),
# 0.070 the passive car's on the paper road, and 0.05 and 0.065 reach below it, where preview control rides.
DEFAULT_FRONTIER_RSD: tuple[float, ...] = (0.05, 0.065, 0.08, 0.10, 0.13, 0.172, 0.25, 0.40, 0.60, 1.0)
CONSTRAINT_RTOL = 1e-3  # a replay keeps a bound when its peak is within this fraction above it
CACHE_ENV = "SUSP_GYM_CACHE"  # the susp-gym cache directory; the oracle's results go to its "oracle" subdirectory
CACHE_FORMAT = "susp-gym-oracle/2"  # 2: the road hashed to 1 nm (road_digest)
ORACLE_NEED = "the oracle needs CasADi with IPOPT: pip install -e '.[oracle]' (or pip install casadi)"
# IPOPT's settings. The exact Hessian: in the measurements of docs/FRONTS.md it converged in about 25
# iterations where the limited-memory approximation took over 200 and over twenty times as long.
IPOPT_OPTIONS: dict[str, Any] = {
    "linear_solver": "mumps",
    "hessian_approximation": "exact",
    "tol": 1e-8,
    "max_iter": 500,
    "print_level": 0,
    "sb": "yes",
}
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# The modules whose code decides the solution: a change in any of them invalidates the cache.
_CODE_MODULES = ("susp_gym.oracle", "susp_gym.params", "susp_gym.models.base", "susp_gym.models.quarter_car")


# --------------------------------------------------------------------------- #
# The result
# --------------------------------------------------------------------------- #
@dataclass
class OracleResult:
    """One solution of the oracle and the scores of its replay.

    Attributes:
        max_rsd: The peak |RSD| bound.
        max_rtf: The peak |RTF| bound.
        forces: The optimal force per control period, N, shape (N,).
        metrics: :func:`susp_gym.metrics.episode_metrics` of the replay through the env's plant (noise off).
        status: IPOPT's return status, e.g. ``"Solve_Succeeded"``, ``"Infeasible_Problem_Detected"``.
        converged: IPOPT reported success and the replay keeps both bounds (within :data:`CONSTRAINT_RTOL`).
        iterations: IPOPT's iterations.
        objective: The solver's mean square body acceleration, (m/s^2)^2 (``metrics["rms_acc"]`` squared).
        solve_time: Wall time of IPOPT, s.
        cpu_time: CPU time of this process during IPOPT, s.
        build_time: Wall time of building the NLP, s (once per :func:`frontier` call, shared by its points).
        replay_error: Largest |difference| between the physics samples (body acceleration m/s^2, RSD, RTF)
            the NLP's transcription predicts for ``forces`` from ``x(0) = 0`` and the replay's.
        road: The road's description.
        from_cache: Loaded from the disk cache (then the times are those of the original solve).
        trajectory: The replay (``None`` after :meth:`from_dict`).
    """

    max_rsd: float
    max_rtf: float
    forces: np.ndarray
    metrics: dict[str, float]
    status: str
    converged: bool
    iterations: int
    objective: float
    solve_time: float
    cpu_time: float
    build_time: float
    replay_error: float
    road: str
    from_cache: bool = False
    trajectory: Any = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of everything but the trajectory."""
        return {
            "max_rsd": float(self.max_rsd),
            "max_rtf": float(self.max_rtf),
            "forces": [float(f) for f in self.forces],
            "metrics": {k: (v if isinstance(v, (bool, int)) else float(v)) for k, v in self.metrics.items()},
            "status": str(self.status),
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "objective": float(self.objective),
            "solve_time": float(self.solve_time),
            "cpu_time": float(self.cpu_time),
            "build_time": float(self.build_time),
            "replay_error": float(self.replay_error),
            "road": str(self.road),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OracleResult:
        """The inverse of :meth:`to_dict`; a missing or mistyped field raises ``ValueError`` naming it."""
        if not isinstance(data, Mapping):
            raise ValueError(f"an oracle result must be a JSON object, got {type(data).__name__}")
        missing = sorted({f.name for f in dataclasses.fields(cls)} - {"from_cache", "trajectory"} - set(data))
        if missing:
            raise ValueError(f"an oracle result lacks {missing}")
        forces = data["forces"]
        if not isinstance(forces, list) or not forces or not all(_is_real(f) for f in forces):
            raise ValueError("an oracle result's forces must be a non-empty list of finite numbers")
        metrics = data["metrics"]
        if not isinstance(metrics, Mapping) or not all(
            isinstance(k, str) and (isinstance(v, bool) or _is_real(v)) for k, v in metrics.items()
        ):
            raise ValueError("an oracle result's metrics must map names to finite numbers")
        reals = ("max_rsd", "max_rtf", "objective", "solve_time", "cpu_time", "build_time", "replay_error")
        for name in reals:
            if not _is_real(data[name]):
                raise ValueError(f"an oracle result's {name} must be a finite number, got {data[name]!r}")
        for name, kind in (("status", str), ("road", str), ("converged", bool)):
            if not isinstance(data[name], kind):
                raise ValueError(f"an oracle result's {name} must be a {kind.__name__}, got {data[name]!r}")
        if isinstance(data["iterations"], bool) or not isinstance(data["iterations"], int) or data["iterations"] < 0:
            raise ValueError(f"an oracle result's iterations must be an integer >= 0, got {data['iterations']!r}")
        return cls(
            max_rsd=float(data["max_rsd"]),
            max_rtf=float(data["max_rtf"]),
            forces=np.array(forces, dtype=np.float64),
            metrics=dict(metrics),
            status=data["status"],
            converged=data["converged"],
            iterations=data["iterations"],
            objective=float(data["objective"]),
            solve_time=float(data["solve_time"]),
            cpu_time=float(data["cpu_time"]),
            build_time=float(data["build_time"]),
            replay_error=float(data["replay_error"]),
            road=data["road"],
        )


def _is_real(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


# --------------------------------------------------------------------------- #
# Checks, before any work
# --------------------------------------------------------------------------- #
def _check_bound(name: str, value: Any, meaning: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number in (0, 1] ({meaning}), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v <= 1.0):
        raise ValueError(f"{name} must be a finite number in (0, 1] ({meaning}), got {value!r}")
    return v


def check_problem(
    env_kwargs: Mapping[str, Any] | None = None,
    max_rsd: float | Sequence[float] = DEFAULT_MAX_RSD,
    max_rtf: float = DEFAULT_MAX_RTF,
    solver: bool = True,
) -> EnvConfig:
    """Check that the oracle is defined for these options; ``ValueError`` saying what is wrong and what is allowed.

    The oracle needs a plant that is the nominal model, noise-free and ideal:
    it refuses parameter randomisation, ``nominal_params`` different from
    ``params``, process noise (with ``noise`` on), an actuator lag or rate limit,
    and a road without a profile known in advance (a random road without a
    ``seed``). Sensor noise, the filter's settings, the accelerometer, the
    reward and the terminations (``terminate_on_travel``, ``terminate_on_tire_lift``)
    do not change the plant's response to a force sequence; the replay runs with
    noise off and without them.

    Args:
        env_kwargs: The env's keyword arguments (``gym.make``).
        max_rsd: The peak |RSD| bound, or several (a frontier's), each in (0, 1].
        max_rtf: The peak |RTF| bound, in (0, 1].
        solver: Also require CasADi (not needed to read cached results).

    Returns:
        The validated env configuration.
    """
    values = [max_rsd] if not isinstance(max_rsd, (Sequence, np.ndarray)) or isinstance(max_rsd, str) else max_rsd
    if len(values) == 0:
        raise ValueError("give at least one max_rsd value")
    for v in values:
        _check_bound("max_rsd", v, "the peak |RSD| allowed; |RSD| = 1 uses up the suspension travel")
    _check_bound("max_rtf", max_rtf, "the peak |RTF| allowed; |RTF| = 1 lifts the tire, which the model does not know")
    if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
        raise ValueError(f"env_kwargs must be a dict of gym.make keyword arguments or None, got {env_kwargs!r}")
    config = EnvConfig.from_kwargs(dict(env_kwargs or {}))
    if config.param_ranges is not None:
        raise ValueError(
            "the oracle solves for one known car: randomize must be False (a drawn plant is not known in advance)"
        )
    if config.nominal_params != config.params:
        raise ValueError(
            "the oracle plans on the nominal model and needs the plant to be it: leave nominal_params unset "
            "(or equal to params)"
        )
    if config.noise and np.any(config.process_std > 0):
        raise ValueError(
            f"the oracle needs a noise-free plant: process_std must be 0 (got {config.process_std.tolist()}), "
            "or set noise=False; sensor noise is allowed (an open-loop force sequence ignores the sensors)"
        )
    if config.actuator_bandwidth is not None or config.actuator_rate_limit is not None:
        raise ValueError(
            "the oracle needs the ideal actuator (the force held over each control period): "
            "actuator_bandwidth and actuator_rate_limit must be None"
        )
    if config.road.is_random:
        raise ValueError(
            f"the oracle needs a road whose profile is known in advance; {config.road.describe()} draws a new "
            "realisation every episode: fix it with road_options={'seed': <int>}, or use the paper road, an event, "
            "a sine or a user profile"
        )
    if solver and importlib.util.find_spec("casadi") is None:
        raise ValueError(ORACLE_NEED)
    return config


# --------------------------------------------------------------------------- #
# The NLP
# --------------------------------------------------------------------------- #
@dataclass
class _Problem:
    """One road's NLP, built once and solved for any bounds (only they change between frontier points)."""

    kwargs: dict[str, Any]
    config: EnvConfig
    road: np.ndarray  # the env's road samples, every h / 2
    solver: Any  # casadi nlpsol
    rollout: Any  # casadi Function: normalised forces (1, N) -> (body acc (n_sub, N), limits (2 n_sub, N))
    scale: float  # the objective's reference: the passive car's mean square acceleration
    build_time: float


def _model_functions() -> tuple[Callable, Callable, Callable]:
    # The declaration's Python sources (numba's py_func): plain arithmetic that CasADi symbols pass through.
    # `abs` becomes casadi's fabs; the one branch (the damper form) is on a numeric parameter.
    py = [getattr(f, "py_func", f) for f in (QUARTER_CAR.coefficients, QUARTER_CAR.dynamics, QUARTER_CAR.limit_values)]
    return py[0], py[1], py[2]


def _period_function(config: EnvConfig) -> Any:
    """One control period as a CasADi function ``(x, a, road) -> (x_next, acc, limits)``.

    ``a`` is the normalised force (``u = a max_force``, as the env applies an
    action), ``road`` the period's ``2 n_sub + 1`` road samples every ``h / 2``;
    ``acc`` (n_sub) and ``limits`` (RSD, then RTF, n_sub each) are the physics
    samples of :func:`susp_gym.plant.integrate_period`: at the end of every
    sub-step, with the held force acting.
    """
    import casadi as ca

    coefficients, dynamics, limit_values = _model_functions()
    model = QUARTER_CAR
    p = tuple(float(v) for v in config.nominal_params.as_array())
    n, n_sub, h = model.n_states, config.n_sub, config.h
    w = (0.0,) * len(model.noises)
    acc_index = model.acceleration_states[0]
    names = [s.name for s in model.limits]
    i_rsd, i_rtf = names.index("rsd"), names.index("rtf")
    x = ca.SX.sym("x", n)
    a = ca.SX.sym("a")
    r = ca.SX.sym("r", 2 * n_sub + 1)
    u = (a * config.max_force,)

    def rhs(s: Sequence[Any], z_r: Any) -> tuple:
        return dynamics(tuple(s), u, (z_r,), w, coefficients(tuple(s), p), p)

    # The stages of plant._rk4_from: k1 is the previous sub-step's end, road at start, middle, end.
    s = [x[i] for i in range(n)]
    k1 = rhs(s, r[0])
    hh = 0.5 * h
    acc, rsd, rtf = [], [], []
    for j in range(n_sub):
        r1, r2 = r[2 * j + 1], r[2 * j + 2]
        k2 = rhs([s[i] + hh * k1[i] for i in range(n)], r1)
        k3 = rhs([s[i] + hh * k2[i] for i in range(n)], r1)
        k4 = rhs([s[i] + h * k3[i] for i in range(n)], r2)
        s = [s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(n)]
        k1 = rhs(s, r2)
        acc.append(k1[acc_index])
        lim = limit_values(tuple(s), (r2,), p)
        rsd.append(lim[i_rsd])
        rtf.append(lim[i_rtf])
    return ca.Function("period", [x, a, r], [ca.vertcat(*s), ca.vertcat(*acc), ca.vertcat(*rsd, *rtf)])


def _sparse(ca: Any, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray, src: np.ndarray, values: Any) -> Any:
    """The sparse MX matrix with ``values[src[t]]`` at ``(rows[t], cols[t])`` (no repeated positions)."""
    sp, mapping = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist(), True)
    order = np.empty(sp.nnz(), dtype=np.int64)
    order[np.asarray(mapping, dtype=np.int64)] = src
    return ca.MX(sp, values[order.tolist()])


def _build(env_kwargs: Mapping[str, Any], config: EnvConfig) -> _Problem:
    """Multiple shooting on the control grid: the state at each period's end and one force per period.

    The decision vector is ``[a_0 .. a_{N-1}, x_1, .., x_N]`` (normalised
    forces, then the state at the end of each period; ``x_0 = 0``). Period k
    depends on ``z_k = (x_k, a_k)`` alone: its end state enters the continuity
    constraint ``x_end(z_k) - x_{k+1} = 0``, its physics samples the objective
    and the bounds. So the constraint Jacobian has one block per period and the
    Hessian of the Lagrangian is block diagonal in the ``z_k``; both are given
    to IPOPT assembled from per-period CasADi functions mapped over the periods
    (half the time of CasADi's generic derivatives of the mapped NLP, measured
    in docs/FRONTS.md).
    """
    import casadi as ca

    t0 = time.perf_counter()
    road = config.fixed_road()
    assert road is not None  # check_problem refused random roads
    N, n_sub, n = config.n_steps, config.n_sub, QUARTER_CAR.n_states
    q = n + 1  # z_k = (x_k, a_k)
    # Column k: the road samples of period k, as integrate_period reads them (start index 2 n_sub k).
    roads = ca.DM(road[2 * n_sub * np.arange(N)[None, :] + np.arange(2 * n_sub + 1)[:, None]])
    one = _period_function(config)
    # The objective relative to the passive car's, so that IPOPT's tolerances mean the same on every road.
    _, _, passive = simulate(config.nominal_params, road, np.zeros(N), n_sub, config.h, fine=True)
    ms = float(np.mean(passive[:, 0] ** 2))
    scale = ms if ms > 0 else 1.0
    weight = 1.0 / (N * n_sub * scale)

    # One period: outputs y = (x_end, RSD and RTF samples), objective term o = sum of squared accelerations.
    z = ca.SX.sym("z", q)
    r = ca.SX.sym("r", 2 * n_sub + 1)
    x_end, acc, lim = one(z[:n], z[n], r)
    y = ca.vertcat(x_end, lim)
    o = ca.sumsqr(acc)
    m = y.numel()
    sigma = ca.SX.sym("sigma")
    lam = ca.SX.sym("lam", m)
    cse = {"cse": True}  # common subexpressions: about 10 % fewer instructions in the derivatives
    values = ca.Function("values", [z, r], [y, o], cse).map(N)
    gradient = ca.Function("gradient", [z, r], [o, ca.gradient(o, z)], cse).map(N)
    jacobian = ca.Function("jacobian", [z, r], [y, ca.densify(ca.jacobian(y, z))], cse).map(N)
    lagrangian = sigma * o + ca.dot(lam, y)
    hessian = ca.Function("hessian", [z, r, sigma, lam], [ca.densify(ca.hessian(lagrangian, z)[0])], cse).map(N)

    nw, ng = q * N, m * N
    w = ca.MX.sym("w", nw)
    p = ca.MX.sym("p", 0, 0)
    X = ca.reshape(w[N:], n, N)
    Z = ca.vertcat(ca.horzcat(ca.DM.zeros(n, 1), X[:, : N - 1]), w[:N].T)

    def constraints(Y: Any) -> Any:
        # Continuity of every period, then the bounds' samples of every period.
        return ca.vertcat(ca.vec(Y[:n, :] - X), ca.vec(Y[n:, :]))

    Y, O = values(Z, roads)
    nlp = {"x": w, "f": ca.sum2(O) * weight, "g": constraints(Y)}

    # Global index of z_k's entries: x_k is w[N + n (k - 1) + i] (k >= 1; x_0 is fixed), a_k is w[k].
    k = np.arange(N)
    zcol = np.concatenate([N + n * (k[:, None] - 1) + np.arange(n)[None, :], k[:, None]], axis=1)  # (N, q)
    free = np.ones((N, q), dtype=bool)
    free[0, :n] = False

    O2, G = gradient(Z, roads)
    grad = ca.vertcat(ca.vec(G[n, :]), ca.vec(ca.horzcat(G[:n, 1:], ca.DM.zeros(n, 1)))) * weight
    grad_f = ca.Function("grad_f", [w, p], [ca.sum2(O2) * weight, grad], ["x", "p"], ["f", "grad_f_x"])

    # Jacobian: block k is dy_k/dz_k (rows of period k), and -I of the continuity in x_{k+1}.
    Y3, J = jacobian(Z, roads)
    i = np.arange(m)
    # Row of output i of period k: its continuity row, or its bound samples' row after all continuity rows.
    grow = np.where(i[None, :] < n, n * k[:, None] + i[None, :], n * N + (m - n) * k[:, None] + i[None, :] - n)
    rows = np.broadcast_to(grow[:, :, None], (N, m, q))
    cols = np.broadcast_to(zcol[:, None, :], (N, m, q))
    src = (q * k[:, None, None] + np.arange(q)[None, None, :]) * m + i[None, :, None]  # vec(J): J is m x (q N)
    keep = np.broadcast_to(free[:, None, :], (N, m, q))
    eye_rows = (n * k[:, None] + np.arange(n)[None, :]).ravel()
    eye_cols = (N + n * k[:, None] + np.arange(n)[None, :]).ravel()
    jac = _sparse(
        ca,
        (ng, nw),
        np.concatenate([rows[keep], eye_rows]),
        np.concatenate([cols[keep], eye_cols]),
        np.concatenate([src[keep], np.full(eye_rows.size, m * q * N)]),  # the last value: -1
        ca.vertcat(ca.vec(J), ca.MX(-1.0)),
    )
    jac_g = ca.Function("jac_g", [w, p], [constraints(Y3), jac], ["x", "p"], ["g", "jac_g_x"])

    # Hessian of the Lagrangian lam_f f + lam_g' g: block diagonal in the z_k, its upper triangle.
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    LAM = ca.vertcat(ca.reshape(lam_g[: n * N], n, N), ca.reshape(lam_g[n * N :], m - n, N))
    H = hessian(Z, roads, lam_f * weight, LAM)  # q x (q N)
    rows = np.broadcast_to(zcol[:, :, None], (N, q, q))
    cols = np.broadcast_to(zcol[:, None, :], (N, q, q))
    src = (q * k[:, None, None] + np.arange(q)[None, None, :]) * q + np.arange(q)[None, :, None]
    keep = free[:, :, None] & free[:, None, :] & (rows <= cols)
    hess = _sparse(ca, (nw, nw), rows[keep], cols[keep], src[keep], ca.vec(H))
    hess_lag = ca.Function(
        "hess_lag", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
    )

    opts = {"ipopt." + key: v for key, v in IPOPT_OPTIONS.items()}
    opts.update({"print_time": False, "calc_lam_p": False, "grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag})
    solver = ca.nlpsol("oracle", "ipopt", nlp, opts)
    # The transcription run as a simulation from x(0) = 0: what the NLP predicts for a force sequence.
    a_in = ca.MX.sym("a", 1, N)
    _, acc_sim, lim_sim = one.mapaccum(N)(ca.DM.zeros(n, 1), a_in, roads)
    rollout = ca.Function("rollout", [a_in], [acc_sim, lim_sim])
    return _Problem(
        kwargs=dict(env_kwargs),
        config=config,
        road=road,
        solver=solver,
        rollout=rollout,
        scale=scale,
        build_time=time.perf_counter() - t0,
    )


def _initial_guess(problem: _Problem, forces: np.ndarray | None) -> np.ndarray:
    """The decision vector of a force sequence (zero: the passive car) with its simulated states."""
    config = problem.config
    f = np.zeros(config.n_steps) if forces is None else np.clip(forces, -config.max_force, config.max_force)
    states, _ = simulate(config.nominal_params, problem.road, f, config.n_sub, config.h)
    return np.concatenate([f / config.max_force, states[1:].reshape(-1)])


def _solve(problem: _Problem, max_rsd: float, max_rtf: float, warm: np.ndarray | None) -> OracleResult:
    """Solve the built NLP for one pair of bounds and replay the solution."""
    config = problem.config
    N, n_sub, n = config.n_steps, config.n_sub, QUARTER_CAR.n_states
    limits = np.concatenate([np.full(n_sub, max_rsd), np.full(n_sub, max_rtf)])
    ubg = np.concatenate([np.zeros(n * N), np.tile(limits, N)])
    lbg = np.concatenate([np.zeros(n * N), -np.tile(limits, N)])
    lbx = np.concatenate([-np.ones(N), np.full(n * N, -np.inf)])
    ubx = -lbx
    t0, c0 = time.perf_counter(), time.process_time()
    sol = problem.solver(x0=_initial_guess(problem, warm), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_time, solve_cpu = time.perf_counter() - t0, time.process_time() - c0
    stats = problem.solver.stats()
    dec = np.asarray(sol["x"]).reshape(-1)
    a = np.clip(dec[:N], -1.0, 1.0)
    forces = a * config.max_force
    acc, lim = (np.asarray(v) for v in problem.rollout(a[None, :]))
    # Physics-sample order: period by period, sub-step by sub-step (column-major of the (n_sub, N) blocks).
    predicted = np.stack([acc.T.reshape(-1), lim[:n_sub].T.reshape(-1), lim[n_sub:].T.reshape(-1)], axis=1)
    metrics, traj = _replay(problem.kwargs, forces, config.max_force)
    replayed = np.stack([traj.physics[k] for k in ("body_acc", "rsd", "rtf")], axis=1)
    status = str(stats.get("return_status", "unknown"))
    return OracleResult(
        max_rsd=max_rsd,
        max_rtf=max_rtf,
        forces=forces,
        metrics=metrics,
        status=status,
        converged=status in SUCCESS_STATUSES and _within(metrics, max_rsd, max_rtf),
        iterations=int(stats.get("iter_count", -1)),
        objective=float(sol["f"]) * problem.scale,
        solve_time=solve_time,
        cpu_time=solve_cpu,
        build_time=problem.build_time,
        replay_error=float(np.max(np.abs(predicted - replayed))),
        road=config.road.describe(),
        trajectory=traj,
    )


def _within(metrics: Mapping[str, float], max_rsd: float, max_rtf: float) -> bool:
    return (
        not metrics["failed"]
        and metrics["peak_rsd"] <= max_rsd * (1.0 + CONSTRAINT_RTOL)
        and metrics["peak_rtf"] <= max_rtf * (1.0 + CONSTRAINT_RTOL)
    )


# --------------------------------------------------------------------------- #
# The replay
# --------------------------------------------------------------------------- #
class ReplayPolicy:
    """An open-loop policy: the k-th action of an episode is ``forces[k] / max_force``, whatever it observes.

    It answers stable-baselines3's ``predict`` for one observation or a batch
    (every car at its own step, counted in the policy state).
    """

    def __init__(self, forces: np.ndarray, max_force: float) -> None:
        self.actions = np.asarray(forces, dtype=np.float64).reshape(-1) / float(max_force)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The next action of each episode (float64, so that the force reaches the plant unrounded)."""
        obs = np.asarray(observation)
        single = obs.ndim == 1
        n = 1 if single else obs.shape[0]
        k = np.zeros(n, dtype=np.int64) if state is None else np.array(state, dtype=np.int64).reshape(n)
        if episode_start is not None:
            k[np.asarray(episode_start, dtype=bool).reshape(-1)] = 0
        if np.any(k >= self.actions.size):
            raise RuntimeError(f"the episode is longer than the oracle's {self.actions.size} control periods")
        action = self.actions[k].reshape(n, 1)
        return (action[0] if single else action), k + 1


def _replay(env_kwargs: Mapping[str, Any], forces: np.ndarray, max_force: float) -> tuple[dict[str, float], Any]:
    """Score a force sequence through the env's own plant and the one evaluation path, noise off."""
    from susp_gym.evaluation import evaluate

    # Noise off: a deterministic plant; no travel termination: a peak on the bound (within IPOPT's
    # tolerance) of |RSD| = 1 must not end the episode the oracle solved for.
    kwargs = {**dict(env_kwargs), "noise": False, "terminate_on_travel": False, "terminate_on_tire_lift": False}
    res = evaluate("oracle", lambda env: ReplayPolicy(forces, max_force), env_kwargs=kwargs, batch_size=None)
    return res.episodes[0], res.trajectory


# --------------------------------------------------------------------------- #
# The cache
# --------------------------------------------------------------------------- #
def default_cache_dir() -> Path:
    """``$SUSP_GYM_CACHE/oracle``, else ``$XDG_CACHE_HOME/susp-gym/oracle``, else ``~/.cache/susp-gym/oracle``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root).expanduser() / "oracle"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "susp-gym" / "oracle"


def _code_version() -> str:
    digest = hashlib.sha256()
    for name in _CODE_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin is not None:
            digest.update(Path(spec.origin).read_bytes())
    return digest.hexdigest()[:16]


# Road samples are hashed rounded to this (m): the last bits of numpy's sines differ between processors,
# and a key must name the road, not the machine that sampled it. 1 nm is far below any road's detail.
ROAD_DIGEST_RESOLUTION = 1e-9


def road_digest(samples: np.ndarray) -> str:
    """SHA-256 of road heights rounded to :data:`ROAD_DIGEST_RESOLUTION` (``-0.0`` counted as ``0.0``)."""
    decimals = round(-math.log10(ROAD_DIGEST_RESOLUTION))
    rounded = np.round(np.asarray(samples, dtype=np.float64), decimals) + 0.0
    return hashlib.sha256(np.ascontiguousarray(rounded).tobytes()).hexdigest()


def cache_key(config: EnvConfig, max_rsd: float, max_rtf: float) -> dict[str, Any]:
    """Everything a solution depends on: the road (its samples' hash), timing, force limit, car, bounds, code."""
    road = config.fixed_road()
    if road is None:
        raise ValueError("a random road without a seed has no cache key")
    return {
        "format": CACHE_FORMAT,
        "road": config.road.describe(),
        "road_repr": repr(config.road),
        "road_sha256": road_digest(road),
        "speed": float(config.speed),
        "dt": float(config.dt),
        "physics_dt": float(config.physics_dt),
        "n_steps": int(config.n_steps),
        "max_force": float(config.max_force),
        "params": dataclasses.asdict(config.nominal_params),
        "max_rsd": float(max_rsd),
        "max_rtf": float(max_rtf),
        "code": _code_version(),
    }


def _cache_path(cache_dir: Path, key: Mapping[str, Any]) -> Path:
    text = json.dumps(key, sort_keys=True)
    return Path(cache_dir) / f"{hashlib.sha256(text.encode()).hexdigest()[:32]}.json"


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number a cache file may hold")


def load_cached(
    env_kwargs: Mapping[str, Any] | None, max_rsd: float, max_rtf: float, cache_dir: Path | None = None
) -> OracleResult | None:
    """The cached solution for these options, replayed and checked; ``None`` if absent or not valid.

    A file that does not parse, holds another key, or whose forces do not
    replay to its own metrics within the bounds is ignored with a warning (and
    overwritten by the next solve). The metrics returned are the fresh replay's.
    """
    config = check_problem(env_kwargs, max_rsd, max_rtf, solver=False)
    return _load(dict(env_kwargs or {}), config, float(max_rsd), float(max_rtf), _dir(cache_dir))


# Frontiers shipped with the package (the paper road at the env's defaults), read when the user's cache lacks
# a point; the same files as the cache writes, checked the same way. `python benchmarks/oracle.py --part ship`
# writes them; a change to the oracle's code changes the key, and tests/test_oracle.py then fails until they
# are written again.
SHIPPED_CACHE = Path(__file__).resolve().parent / "data" / "oracle"


def is_cached(
    env_kwargs: Mapping[str, Any] | None,
    max_rsd: float,
    max_rtf: float = DEFAULT_MAX_RTF,
    cache_dir: Path | None = None,
) -> bool:
    """Whether a solution for these options lies in the cache or among the shipped frontiers (not yet checked)."""
    config = check_problem(env_kwargs, max_rsd, max_rtf, solver=False)
    key = cache_key(config, float(max_rsd), float(max_rtf))
    return any(_cache_path(d, key).is_file() for d in (_dir(cache_dir), SHIPPED_CACHE))


def _dir(cache_dir: Path | None) -> Path:
    return default_cache_dir() if cache_dir is None else Path(cache_dir)


def _load(kwargs: dict[str, Any], config: EnvConfig, max_rsd: float, max_rtf: float, cache_dir: Path) -> Any:
    key = cache_key(config, max_rsd, max_rtf)
    path = _cache_path(cache_dir, key)
    if not path.is_file():
        path = _cache_path(SHIPPED_CACHE, key)
        if not path.is_file():
            return None
    try:
        doc = json.loads(path.read_text(), parse_constant=_reject_constant)
        if not isinstance(doc, dict) or doc.get("key") != key:
            raise ValueError("it holds another problem's key")
        res = OracleResult.from_dict(doc.get("result"))
        if res.forces.size != config.n_steps or np.any(np.abs(res.forces) > config.max_force):
            raise ValueError(f"its forces are not {config.n_steps} values within +-{config.max_force:g} N")
        if (res.max_rsd, res.max_rtf) != (max_rsd, max_rtf):
            raise ValueError("its bounds differ from its key's")
        metrics, traj = _replay(kwargs, res.forces, config.max_force)
        stored = float(res.metrics.get("rms_acc", math.nan))
        if not math.isclose(metrics["rms_acc"], stored, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(f"its forces replay to RMS {metrics['rms_acc']:.6g}, not its stored {stored:.6g}")
        if res.converged and not _within(metrics, max_rsd, max_rtf):
            raise ValueError("its forces break the bounds it claims to keep")
    except (OSError, ValueError, TypeError, KeyError) as exc:
        warnings.warn(f"ignoring the oracle cache file {path}: {exc}", UserWarning, stacklevel=3)
        return None
    res.metrics = metrics
    res.trajectory = traj
    res.from_cache = True
    return res


def _store(config: EnvConfig, res: OracleResult, cache_dir: Path) -> None:
    # Written to a temporary file and renamed, so that a reader never sees half a file.
    key = cache_key(config, res.max_rsd, res.max_rtf)
    path = _cache_path(cache_dir, key)
    try:
        text = json.dumps({"key": key, "result": res.to_dict()}, allow_nan=False, indent=1)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".oracle-", suffix=".json")
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)
    except (OSError, ValueError) as exc:
        warnings.warn(f"could not write the oracle cache file {path}: {exc}", UserWarning, stacklevel=3)


def _cacheable(res: OracleResult) -> bool:
    # A converged solution, or IPOPT's proof of infeasibility; not a run cut short (iterations, time, errors).
    return res.converged or res.status == "Infeasible_Problem_Detected"


# --------------------------------------------------------------------------- #
# The public entry points
# --------------------------------------------------------------------------- #
def solve(
    env_kwargs: Mapping[str, Any] | None = None,
    max_rsd: float = DEFAULT_MAX_RSD,
    max_rtf: float = DEFAULT_MAX_RTF,
    *,
    warm_start: np.ndarray | None = None,
    use_cache: bool = False,
    cache_dir: Path | None = None,
) -> OracleResult:
    """The oracle for one road and one pair of bounds (module docstring).

    Args:
        env_kwargs: The env's keyword arguments; they fix the road, timing,
            force limit and car (see :func:`check_problem` for what is refused).
        max_rsd: Peak |RSD| allowed at every physics step, in (0, 1].
        max_rtf: Peak |RTF| allowed at every physics step, in (0, 1].
        warm_start: Forces to start from, N, one per control period; the
            passive car's zero force when ``None``.
        use_cache: Read and write the disk cache (:func:`frontier`'s).
        cache_dir: The cache directory; :func:`default_cache_dir` when ``None``.

    Returns:
        The solution and the metrics of its replay. A problem IPOPT cannot
        solve (infeasible bounds, say) returns with ``converged`` false and its
        status.

    Raises:
        ValueError: Options the oracle cannot honour or CasADi missing (:func:`check_problem`), before any solving.
    """
    config = check_problem(env_kwargs, max_rsd, max_rtf, solver=not use_cache)
    kwargs, max_rsd, max_rtf = dict(env_kwargs or {}), float(max_rsd), float(max_rtf)
    if use_cache:
        cached = _load(kwargs, config, max_rsd, max_rtf, _dir(cache_dir))
        if cached is not None:
            return cached
        check_problem(env_kwargs, max_rsd, max_rtf, solver=True)
    if warm_start is not None:
        warm_start = np.asarray(warm_start, dtype=np.float64).reshape(-1)
        if warm_start.size != config.n_steps or not np.all(np.isfinite(warm_start)):
            raise ValueError(f"warm_start must be {config.n_steps} finite forces (N), got shape {warm_start.shape}")
    res = _solve(_build(kwargs, config), max_rsd, max_rtf, warm_start)
    if use_cache and _cacheable(res):
        _store(config, res, _dir(cache_dir))
    return res


def frontier(
    env_kwargs: Mapping[str, Any] | None = None,
    rsd_values: Sequence[float] = DEFAULT_FRONTIER_RSD,
    max_rtf: float = DEFAULT_MAX_RTF,
    cache_dir: Path | None = None,
    *,
    use_cache: bool = True,
    progress: bool = False,
) -> list[OracleResult]:
    """The oracle at each peak-RSD bound: the least RMS body acceleration against the travel allowed.

    The NLP is built once and solved from the loosest bound to the tightest,
    each point warm-started from its neighbour's solution (a cached one
    included); each solution is cached on disk as JSON, keyed on the road,
    timing, force limit, car, bounds and code (:func:`cache_key`), so a rerun
    replays instead of solving.

    Args:
        env_kwargs: The env's keyword arguments (:func:`solve`).
        rsd_values: The peak |RSD| bounds, each in (0, 1].
        max_rtf: The peak |RTF| bound of every point.
        cache_dir: The cache directory; :func:`default_cache_dir` when ``None``.
        use_cache: ``False`` solves every point afresh and writes nothing.
        progress: Report each point on stderr as it is solved.

    Returns:
        One result per value of ``rsd_values``, in its order.

    Raises:
        ValueError: As :func:`solve`, before any solving; CasADi is needed only for points not cached.
    """
    if isinstance(rsd_values, str) or not isinstance(rsd_values, (Sequence, np.ndarray)):
        raise ValueError(f"rsd_values must be a sequence of numbers in (0, 1], got {rsd_values!r}")
    config = check_problem(env_kwargs, list(rsd_values), max_rtf, solver=not use_cache)
    values, kwargs, max_rtf = [float(v) for v in rsd_values], dict(env_kwargs or {}), float(max_rtf)
    where = _dir(cache_dir)
    done: dict[float, OracleResult] = {}
    if use_cache:
        for v in dict.fromkeys(values):
            cached = _load(kwargs, config, v, max_rtf, where)
            if cached is not None:
                done[v] = cached
    todo = sorted(set(values) - set(done), reverse=True)
    if todo:
        check_problem(env_kwargs, todo, max_rtf, solver=True)
        problem = _build(kwargs, config)
        for v in todo:
            res = _solve(problem, v, max_rtf, _neighbour(done, v))
            done[v] = res
            if use_cache and _cacheable(res):
                _store(config, res, where)
            if progress:
                print(
                    f"oracle rsd<={v:g}: {res.status}, {res.iterations} iterations, {res.solve_time:.1f} s, "
                    f"RMS {res.metrics['rms_acc']:.4f} m/s^2",
                    file=sys.stderr,
                )
    return [done[v] for v in values]


def _neighbour(done: Mapping[float, OracleResult], v: float) -> np.ndarray | None:
    """The forces of the solved point nearest to ``v`` (the looser one on a tie), or ``None``."""
    ok = [r for r in done.values() if r.converged]
    if not ok:
        return None
    best = min(ok, key=lambda r: (abs(r.max_rsd - v), -r.max_rsd))
    return best.forces


class OracleFactory:
    """``env -> policy`` for ``evaluate.py --policy oracle``: solves (or loads) once, then replays open loop.

    Args:
        env_kwargs: The env's keyword arguments; checked now (:func:`check_problem`).
        max_rsd: The peak |RSD| bound.
        max_rtf: The peak |RTF| bound.

    Attributes:
        result: The :class:`OracleResult` once the factory has been called.
    """

    def __init__(
        self, env_kwargs: Mapping[str, Any] | None, max_rsd: float = DEFAULT_MAX_RSD, max_rtf: float = DEFAULT_MAX_RTF
    ) -> None:
        check_problem(env_kwargs, max_rsd, max_rtf, solver=False)
        self.env_kwargs = dict(env_kwargs or {})
        self.max_rsd = float(max_rsd)
        self.max_rtf = float(max_rtf)
        self.result: OracleResult | None = load_cached(self.env_kwargs, self.max_rsd, self.max_rtf)
        if self.result is None:
            check_problem(env_kwargs, max_rsd, max_rtf, solver=True)  # not cached: CasADi is needed

    def __call__(self, env: gym.Env) -> ReplayPolicy:
        if self.result is None:
            self.result = solve(self.env_kwargs, self.max_rsd, self.max_rtf, use_cache=True)
        base = env.unwrapped
        if self.result.forces.size != base.config.n_steps:
            raise ValueError(
                f"the oracle solved {self.result.forces.size} control periods, the env runs {base.config.n_steps}"
            )
        return ReplayPolicy(self.result.forces, base.max_force)

    def note(self, label: str) -> str:
        """The line printed under a table that has this oracle's row."""
        res = self.result
        how = ""
        if res is not None:
            how = f"; {res.status}, {res.iterations} iterations, {res.solve_time:.0f} s"
            how += " (cached)" if res.from_cache else ""
        return (
            f"{label}: clairvoyant, not a controller: it knows the whole road in advance and the exact state; "
            f"open-loop optimal forces (CasADi/IPOPT{how}) replayed through the plant, so noise does not reach "
            "them; a bound on what any controller can do (docs/FRONTS.md)"
        )

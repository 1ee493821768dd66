"""Constrained linear MPC on the sampled ride model, solved with OSQP.

At every step the controller solves, for the ``N`` periods ahead,

    min  sum_{k<N} [x_k; u_k; w_k]^T M_d [x_k; u_k; w_k] + x_N^T P x_N + slack penalty
         (+ sum_{k<N} r_rate / dt (u_k - u_{k-1})^2 with ``rate_weight`` r_rate > 0)
    s.t. x_{k+1} = A_d x_k + B_d u_k + E_d w_k,   |u_k| <= max_force,
         |RSD(x_k)| <= rsd_limit + e,   |RTF(x_k)| <= rtf_limit + e,   k = 1..N,

on the model of :mod:`baselines.dlqr` (relative coordinates, zero-order hold):
``M_d`` is the sampled ride cost, ``P`` the sampled-data LQR's Riccati
solution (so that without active constraints the first move is the dlqr
action), ``w_k`` the road velocity over period ``k``. The travel and tire
limits are soft: each has one slack ``e >= 0`` over the horizon, which costs
``rho_1 e + rho_2 e^2``: an exact penalty of the largest violation plus an L2
term (Kerrigan and Maciejowski, "Soft constraints and exact penalty functions in
model predictive control", 2000), so every step has a solution; the force limit is hard. Only the first move is applied.

The QP is condensed (the states eliminated; ``N`` forces and one slack per
limit) and set up once. Each step first takes the unconstrained minimiser of
the forces, a precomputed linear map of the state and the forecast (and of the
law's last force, with move suppression): if it keeps
every limit (forces, travel, tire) it is the QP's exact solution (the KKT
conditions hold with only ``e >= 0`` active), and OSQP is not called. Otherwise
OSQP solves the QP, its linear term and bounds updated, warm-started from the
previous solution shifted by one period (per environment, in the ``state`` of
:meth:`~baselines.base.Controller.predict`). If OSQP does not return a solution
the saturated dlqr law is applied and ``fallbacks`` counts it.

**Road forecast.** Without preview the road velocity is forecast as zero.
With preview (:class:`MPCPreview`) the observation carries ``p_j = z_r(t + j
dt) - z_r(t)``; the model holds the road velocity over each period, so the
forecast consistent with it is the road linear between the previewed samples,
``w_k = (p_{k+1} - p_k) / dt`` with ``p_0 = 0``, and zero beyond the preview.
Differencing amplifies the scanner's noise (a per-sample std ``sigma`` becomes
``sqrt(2) sigma / dt`` of road velocity), so the previewed heights are first
smoothed, zero-phase over the preview window (:meth:`MPC.preview_smoother`).

**Filter modes.** As :class:`baselines.dlqr.DLQR`: with the known-road filter
the tire deflection is unknown and the prediction starts from 0 there. The
body-height term of dlqr's known-road design (``SampledRideWeights.body``) is
not used: the prediction is the 4-state model, in both modes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from baselines.base import low_pass_gain, low_pass_step
from baselines.dlqr import DLQR, SampledRideWeights
from susp_gym.params import QuarterCarParams

DEFAULT_HORIZON = 0.3  # s: 30 periods at 100 Hz; the Riccati terminal cost carries the cost beyond it, and a
# longer horizon costs time (docs/PERFORMANCE.md)
DEFAULT_PREVIEW_HORIZON = 0.5  # s: MPCPreview looks as far ahead as a 0.5 s preview reaches
# MPCPreviewSmooth (docs/CONTROL.md): the largest q1 of the grid that keeps the ISO C tire down on every road seed
# with q3 = 1e6, and a cut-off above the wheel hop (about 11 Hz for Table 1's car) that removes the force's chatter.
SMOOTH_WEIGHTS = SampledRideWeights(acc=30.0, tire=1e6)
SMOOTH_CUTOFF_HZ = 15.0
DEFAULT_RSD_LIMIT = 0.9  # a margin below the travel limit (|RSD| = 1 ends the episode)
DEFAULT_RTF_LIMIT = 0.95  # below lift-off (|RTF| = 1: the tire unloads fully)
DEFAULT_SLACK_WEIGHTS = (1e3, 1e4)  # (rho_1, rho_2) per unit of normalised violation, in the scaled QP cost
# With the road ahead the same comfort weight spends a fraction of the travel (q1 = 300: peak RSD 0.10 against
# dlqr's 0.24 on the paper road, docs/CONTROL.md), so mpc-preview keeps the stiffer comfort weight.
DEFAULT_PREVIEW_WEIGHTS = SampledRideWeights(acc=300.0)
DEFAULT_PREVIEW_CUTOFF = 5.0  # Hz: the preview smoother's half-power point (docs/CONTROL.md: best at 2 mm noise)


class MPC(DLQR):
    """Soft-constrained linear MPC of the ride cost (module docstring).

    Args:
        params, dt, max_force: See :class:`~baselines.base.Controller`.
        weights: Ride-cost weights (as :class:`~baselines.dlqr.DLQR`); the front varies ``acc``.
        horizon: Prediction horizon, s; rounded to whole periods, at least one.
        rsd_limit: Soft bound on ``|RSD|`` in the prediction, in (0, 1].
        rtf_limit: Soft bound on ``|RTF|`` in the prediction, in (0, 1].
        slack_weights: ``(rho_1, rho_2)`` of the slack penalty, > 0.
        preview: Use the road preview in the observation (the env must have one).
        tolerance: OSQP's absolute and relative tolerance (1e-4 left the first move off the
            unconstrained optimum by 14 % RMS; 1e-5 by 0.1 %).
        max_iter: OSQP's iteration limit per step.
        osqp_settings: Further OSQP settings, over the defaults.
        preview_cutoff: Half-power frequency (Hz) of the smoother applied to the previewed
            heights before they are differenced (module docstring); None: no smoothing.
        unconstrained_first: Take the unconstrained minimiser where it keeps every limit (the
            exact solution there); False: OSQP solves every step (for comparisons).
        rate_weight: ``r_rate`` (N^-2 s^2 >= 0) of a move-suppression term ``r_rate * integral of
            u'^2 dt``, taken as ``r_rate / dt * (u_k - u_{k-1})^2`` per period over the horizon,
            ``u_{-1}`` the law's own last output, clipped (0 at an episode start; a filter after
            the law does not change it). 0: none, the first move is dlqr's where no limit
            binds. The terminal cost does not see it.

    Attributes:
        fallbacks: Steps on which OSQP returned no solution and the dlqr law was applied.
        qp_solves: Steps on which a limit would bind and OSQP solved the QP (the others took
            the unconstrained minimiser, the exact solution there).
        horizon_steps: ``N``.
    """

    name = "mpc"
    requires_modules = ("osqp",)  # the optional extra .[mpc]
    # Soft to stiff on the paper road (docs/CONTROL.md).
    front_values = (3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0)
    # The prediction is the 4-state model: the body-height term of the weights (dlqr's known-road
    # design) is not used here, so the first move is the 4-state dlqr law's where no limit binds.
    body_height_feedback = False

    def __init__(
        self,
        params: QuarterCarParams,
        dt: float,
        max_force: float,
        weights: SampledRideWeights | None = None,
        horizon: float = DEFAULT_HORIZON,
        rsd_limit: float = DEFAULT_RSD_LIMIT,
        rtf_limit: float = DEFAULT_RTF_LIMIT,
        slack_weights: tuple[float, float] = DEFAULT_SLACK_WEIGHTS,
        preview: bool = False,
        tolerance: float = 1e-5,
        max_iter: int = 4000,
        osqp_settings: dict[str, Any] | None = None,
        preview_cutoff: float | None = DEFAULT_PREVIEW_CUTOFF,
        unconstrained_first: bool = True,
        rate_weight: float = 0.0,
    ) -> None:
        import osqp  # the optional extra .[mpc]

        super().__init__(params, dt, max_force, weights)
        if not (isinstance(horizon, (int, float)) and math.isfinite(horizon)) or round(horizon / self.dt) < 1:
            raise ValueError(f"horizon must be at least one control period ({self.dt} s), got {horizon!r} s")
        for label, value in (("rsd_limit", rsd_limit), ("rtf_limit", rtf_limit)):
            if not (math.isfinite(value) and 0 < value <= 1):
                raise ValueError(f"{label} must be in (0, 1], got {value}")
        if len(slack_weights) != 2 or not all(math.isfinite(w) and w > 0 for w in slack_weights):
            raise ValueError(f"slack_weights must be two finite numbers > 0, got {slack_weights!r}")
        ok_rate = not isinstance(rate_weight, bool) and isinstance(rate_weight, (int, float, np.integer, np.floating))
        if not (ok_rate and math.isfinite(rate_weight) and rate_weight >= 0):
            raise ValueError(f"rate_weight must be a finite number >= 0 (N^-2 s^2), got {rate_weight!r}")
        self.rate_weight = float(rate_weight)
        if preview_cutoff is not None and not (math.isfinite(preview_cutoff) and 0 < preview_cutoff < 0.5 / dt):
            raise ValueError(f"preview_cutoff must be None or in (0, {0.5 / dt:g}) Hz, got {preview_cutoff}")
        self.preview_cutoff = preview_cutoff
        self._smoother: np.ndarray | None = None
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be > 0, got {tolerance}")
        self.horizon_steps = n = round(horizon / self.dt)
        self.horizon = n * self.dt
        self.rsd_limit, self.rtf_limit = float(rsd_limit), float(rtf_limit)
        self.preview = bool(preview)
        self.uses_preview = self.preview
        self.fallbacks = 0
        self.qp_solves = 0
        self.unconstrained_first = bool(unconstrained_first)
        self._build(slack_weights)
        self._osqp_status = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        self._solver = osqp.OSQP()
        settings = {
            "adaptive_rho_interval": 25,  # iteration-based (the default is timed): reproducible runs
            "check_termination": 10,
            "eps_abs": tolerance,
            "eps_rel": tolerance,
            "max_iter": int(max_iter),
            "polishing": False,
            "warm_starting": True,
            "verbose": False,
            **(osqp_settings or {}),
        }
        self._solver.setup(self._p, self._q0, self._a, self._l0, self._u0, **settings)
        self.n_var, self.n_con = self._a.shape[1], self._a.shape[0]
        # Memory per env: a flag (1: a previous solution is stored), the primal and the dual solution, and
        # the normalised force applied last (the move-suppression term's u_{-1}).
        self.state_size = 1 + self.n_var + self.n_con + 1

    # ----------------------------------------------------------------- setup
    def _build(self, slack_weights: tuple[float, float]) -> None:
        # Condensed form: the states are eliminated, the decision is [v_0 .. v_{N-1}, e_rsd, e_rtf] with
        # v = u / max_force and one slack per limit over the whole horizon (an infinity-norm exact
        # penalty). Fewer variables made it faster here than the sparse form or one slack per row.
        m, n = self.model, self.horizon_steps
        nx = m.ad.shape[0]
        bv = m.bd * self.max_force
        scale = np.diag([1.0] * nx + [self.max_force, 1.0])
        md = scale @ m.md @ scale  # weight of [x; v; w]
        # Prediction x_k = Sx_k x0 + Su_k v + Sw_k w, k = 0..N.
        sx = np.zeros((n + 1, nx, nx))
        su = np.zeros((n + 1, nx, n))
        sw = np.zeros((n + 1, nx, n))
        sx[0] = np.eye(nx)
        for k in range(n):
            sx[k + 1] = m.ad @ sx[k]
            su[k + 1] = m.ad @ su[k]
            sw[k + 1] = m.ad @ sw[k]
            su[k + 1][:, k] += bv[:, 0]
            sw[k + 1][:, k] += m.ed[:, 0]
        self._pred = (sx, su, sw)
        # Stage k: z_k = [x_k; v_k; w_k] = Zx x0 + Zu v + Zw w; cost sum z_k^T M z_k + x_N^T P x_N.
        h = su[n].T @ self.riccati @ su[n]
        fx = su[n].T @ self.riccati @ sx[n]
        fw = su[n].T @ self.riccati @ sw[n]
        eye = np.eye(n)
        for k in range(n):
            zx = np.vstack([sx[k], np.zeros((2, nx))])
            zu = np.vstack([su[k], eye[k], np.zeros(n)])
            zw = np.vstack([sw[k], np.zeros(n), eye[k]])
            h += zu.T @ md @ zu
            fx += zu.T @ md @ zx
            fw += zu.T @ md @ zw
        # The QP's scale, from the ride cost alone: the slack weights and OSQP's tolerances then mean the same
        # with and without the move-suppression term.
        c = 1.0 / np.mean(np.diag(h))
        # Move suppression: r (D v - e_0 v_prev)^T (D v - e_0 v_prev), D the first differences of v_0 .. v_{N-1}.
        r_move = self.rate_weight * self.max_force**2 / self.dt
        diff = eye - np.eye(n, k=-1)
        h += r_move * diff.T @ diff
        fp = -r_move * diff.T @ eye[0]
        # OSQP minimises 1/2 z^T P z + q^T z: P = 2 h, q = 2 (fx x0 + fw w + fp v_prev), scaled by c.
        self._fx, self._fw, self._fp = 2.0 * c * fx, 2.0 * c * fw, 2.0 * c * fp
        # The unconstrained minimiser v* = -h^-1 (fx x0 + fw w + fp v_prev) and, for the limit check, the soft rows.
        self._vx, self._vw = -np.linalg.solve(h, fx), -np.linalg.solve(h, fw)
        self._vp = -np.linalg.solve(h, fp)
        # Soft rows, the limits over their bounds at k = 1..N: y = G v + Gx x0 + Gw w, |y_j| <= 1 + e_j.
        lim = m.limits / np.array([[self.rsd_limit], [self.rtf_limit]])
        g = np.einsum("ij,kjl->kil", lim, su[1:]).reshape(2 * n, n)
        self._gx = np.einsum("ij,kjl->kil", lim, sx[1:]).reshape(2 * n, nx)
        self._gw = np.einsum("ij,kjl->kil", lim, sw[1:]).reshape(2 * n, n)
        self._yx, self._yw = g @ self._vx + self._gx, g @ self._vw + self._gw
        self._yp = g @ self._vp
        rho1, rho2 = slack_weights
        self._p = sp.triu(sp.block_diag([2.0 * c * h, 2.0 * rho2 * np.eye(2)]), format="csc")
        which = np.tile(np.eye(2), (n, 1))  # soft row (k, j) belongs to slack j
        a_upper = np.hstack([g, -which])  # y - e <= 1
        a_lower = np.hstack([g, which])  # y + e >= -1
        a_u = np.hstack([eye, np.zeros((n, 2))])
        a_e = np.hstack([np.zeros((2, n)), np.eye(2)])
        self._a = sp.csc_matrix(np.vstack([a_upper, a_lower, a_u, a_e]))
        self._n_soft = ns = 2 * n
        self._q0 = np.concatenate([np.zeros(n), [rho1, rho1]])
        # The duals of an inactive-limit optimum: only e >= 0 binds, with multiplier -rho_1 (P z + q + A^T y = 0).
        self._cold_dual = np.concatenate([np.zeros(2 * ns + n), [-rho1, -rho1]])
        inf = np.inf
        self._l0 = np.concatenate([np.full(ns, -inf), -np.ones(ns), -np.ones(n), np.zeros(2)])
        self._u0 = np.concatenate([np.ones(ns), np.full(ns, inf), np.ones(n), np.full(2, inf)])
        # Warm start: every per-period block moved one period earlier, its last entry repeated.
        index, start = [], 0
        for width, shifted in ((1, True), (2, False), (2, True), (2, True), (1, True), (2, False)):
            block = start + np.arange((n if shifted else 1) * width).reshape(-1, width)
            index.append((np.vstack([block[1:], block[-1:]]) if shifted else block).reshape(-1))
            start += block.size
        self._shift_index = np.concatenate(index)

    # ------------------------------------------------------------------ run
    def set_preview(self, steps: int) -> None:
        super().set_preview(steps)
        if getattr(self, "preview", False) and self.preview_steps == 0:
            raise ValueError(
                f"{self.name} uses road preview but the env has none: make the env with preview_seconds > 0"
            )

    def road_forecast(self, preview: np.ndarray | None) -> np.ndarray:
        """Road velocities ``w`` (N,) over the horizon from one row of preview ``p_1 .. p_n`` (None: zeros)."""
        n = self.horizon_steps
        w = np.zeros(n)
        if preview is None or preview.size == 0:
            return w
        p = np.asarray(preview, dtype=np.float64)
        if self.preview_cutoff is not None:
            p = self.preview_smoother(p.size) @ p
        p = np.concatenate([[0.0], p])
        k = min(n, p.size - 1)
        w[:k] = np.diff(p[: k + 1]) / self.dt
        return w

    def preview_smoother(self, steps: int) -> np.ndarray:
        """The Whittaker smoother (steps, steps) of the previewed heights, anchored at ``p_0 = 0``.

        ``s = argmin |s - p|^2 + lambda |D2 [0, s]|^2`` (Whittaker 1923; Eilers, "A perfect
        smoother", Anal. Chem. 75, 2003), with ``lambda = 1 / (16 sin^4(pi f_c dt))``, where the
        gain of the unbounded smoother on a sampled sine is 1/2 at ``f_c = preview_cutoff``.
        """
        if self._smoother is None or self._smoother.shape[0] != steps:
            lam = 1.0 / (16.0 * math.sin(math.pi * self.preview_cutoff * self.dt) ** 4)
            d2 = np.diff(np.eye(steps + 1), n=2, axis=0)[:, 1:]  # second differences of [0, s]
            self._smoother = np.linalg.inv(np.eye(steps) + lam * d2.T @ d2)
        return self._smoother

    def solve(
        self, x_rel: np.ndarray, w: np.ndarray, warm: np.ndarray | None = None, v_prev: float = 0.0
    ) -> tuple[np.ndarray, bool]:
        """Solve the QP for one state ``x_rel`` (4,) and forecast ``w`` (N,).

        Args:
            x_rel: Relative state.
            w: Road velocity over each period of the horizon, m/s.
            warm: A previous ``(primal, dual)`` solution, concatenated, already shifted; None: cold start.
            v_prev: The normalised force applied last (the move-suppression term's; unused at ``rate_weight`` 0).

        Returns:
            ``(solution, ok)``: the primal and dual solution concatenated and whether it was
            solved (by the unconstrained minimiser or by OSQP); :meth:`first_move` reads the
            force from it.
        """
        forecast = bool(w.any())  # a road forecast (preview)
        if self.unconstrained_first:
            v = self._vx @ x_rel
            y = self._yx @ x_rel
            if forecast:
                v += self._vw @ w
                y += self._yw @ w
            if v_prev and self.rate_weight:
                v += self._vp * v_prev
                y += self._yp * v_prev
            if np.max(np.abs(v)) <= 1.0 and np.max(np.abs(y)) <= 1.0:
                # No limit binds at the unconstrained minimiser: it is the QP's solution, with no slack.
                return np.concatenate([v, [0.0, 0.0], self._cold_dual]), True
        self.qp_solves += 1
        return self._solve_qp(x_rel, w, forecast, warm, v_prev)

    def _solve_qp(
        self, x_rel: np.ndarray, w: np.ndarray, forecast: bool, warm: np.ndarray | None, v_prev: float = 0.0
    ) -> tuple[np.ndarray, bool]:
        n, ns = self.horizon_steps, self._n_soft
        q = self._q0.copy()
        q[:n] = self._fx @ x_rel
        offset = self._gx @ x_rel
        if forecast:
            q[:n] += self._fw @ w
            offset += self._gw @ w
        if v_prev and self.rate_weight:
            q[:n] += self._fp * v_prev
        lo, hi = self._l0.copy(), self._u0.copy()
        hi[:ns] -= offset
        lo[ns : 2 * ns] -= offset
        self._solver.update(q=q, l=lo, u=hi)
        if warm is None:
            self._solver.warm_start(x=self._dlqr_plan(x_rel, w), y=self._cold_dual)
        else:
            self._solver.warm_start(x=warm[: self.n_var], y=warm[self.n_var :])
        res = self._solver.solve(raise_error=False)
        ok = res.info.status_val in self._osqp_status and bool(np.all(np.isfinite(res.x)))
        return np.concatenate([res.x, res.y]), ok

    def predicted_limits(self, x_rel: np.ndarray, v: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """``(RSD, RTF)`` at k = 1..N (N, 2) of the model for inputs ``v = u / max_force`` (N,)."""
        w = np.zeros(self.horizon_steps) if w is None else w
        sx, su, sw = self._pred
        x = sx[1:] @ x_rel + su[1:] @ v + sw[1:] @ w
        return x @ self.model.limits.T

    def _dlqr_plan(self, x_rel: np.ndarray, w: np.ndarray) -> np.ndarray:
        # A cold start: the saturated dlqr law's moves over the horizon, no slack.
        m, x = self.model, np.array(x_rel, dtype=np.float64)
        plan = np.zeros(self.n_var)
        for k in range(self.horizon_steps):
            u = min(self.max_force, max(-self.max_force, -float(x @ self.gain_relative)))
            plan[k] = u / self.max_force
            x = m.ad @ x + m.bd[:, 0] * u + m.ed[:, 0] * w[k]
        return plan

    def planned_forces(self, solution: np.ndarray) -> np.ndarray:
        """The normalised forces ``v_0 .. v_{N-1}`` (N,) of a :meth:`solve` solution."""
        return solution[: self.horizon_steps]

    def first_move(self, solution: np.ndarray) -> float:
        """The normalised force ``v_0`` of a :meth:`solve` solution."""
        return float(solution[0])

    def _control(self, obs: np.ndarray, preview: np.ndarray | None, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x_rel = self.relative_state(obs)
        u = np.empty(obs.shape[0])
        new = np.zeros_like(state)
        for i, x in enumerate(x_rel):
            w = self.road_forecast(None if preview is None else preview[i])
            warm = state[i, 1:-1][self._shift_index] if state[i, 0] > 0.5 else None
            sol, ok = self.solve(x, w, warm, float(state[i, -1]))
            if ok:
                u[i] = min(1.0, max(-1.0, self.first_move(sol))) * self.max_force
                new[i, 0], new[i, 1:-1] = 1.0, sol
            else:
                self.fallbacks += 1
                u[i] = float(np.clip(-(x @ self.gain_relative), -self.max_force, self.max_force))
            new[i, -1] = u[i] / self.max_force
        return u, new

    def force(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._control(obs, None, state)

    def force_preview(self, obs: np.ndarray, preview: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._control(obs, preview, state)

    def __repr__(self) -> str:
        rate = f", rate_weight={self.rate_weight:g}" if self.rate_weight else ""
        return (
            f"{type(self).__name__}(dt={self.dt}, max_force={self.max_force}, horizon={self.horizon}, "
            f"weights={self.weights}{rate})"
        )


class MPCPreview(MPC):
    """:class:`MPC` with the road preview of the observation (``preview_seconds > 0`` on the env).

    Args:
        params, dt, max_force, **kwargs: See :class:`MPC` (``preview`` is always on; the horizon
            is 0.5 s and the acceleration weight 300 by default). Beyond the preview the road
            velocity is forecast as zero.
    """

    name = "mpc-preview"
    default_weights = DEFAULT_PREVIEW_WEIGHTS
    requires_preview = True  # evaluate.py adds a 0.5 s preview to an env without one (observation_options)

    def __init__(self, params: QuarterCarParams, dt: float, max_force: float, **kwargs: Any) -> None:
        if not kwargs.pop("preview", True):
            raise ValueError("mpc-preview always uses the preview; use mpc without it")
        kwargs.setdefault("horizon", DEFAULT_PREVIEW_HORIZON)
        super().__init__(params, dt, max_force, preview=True, **kwargs)


class MPCPreviewSmooth(MPCPreview):
    """The tire-aware :class:`MPCPreview` on the road-preview filter, its force through a first-order low-pass.

    The law that the ``*-preview-smooth`` agents correct (docs/CONTROL.md, *A low-pass on
    the force*): acceleration weight 30 and tire weight 1e6 by default, the estimate of
    ``filter="road_preview"`` (evaluate.py adds it, with a 0.5 s preview, to an env
    without them), and each action ``u_k`` clipped to [-1, 1] and filtered,
    ``a_k = a_{k-1} + g (u_k - a_{k-1})`` with ``g`` of
    :func:`baselines.base.low_pass_gain` and ``a = 0`` at each episode start: the
    actions of ``ForceLowPass(MPCPreview(...), cutoff_hz, dt)``. The MPC does not
    model the filter. The last column of the ``state`` is ``a``.

    Args:
        params, dt, max_force, **kwargs: See :class:`MPCPreview` (``weights`` defaults to
            :data:`SMOOTH_WEIGHTS`).
        cutoff_hz: The low-pass's half-power frequency, Hz.
    """

    name = "mpc-preview-smooth"
    required_filter = "road_preview"  # evaluate.py adds it to an env without it (observation_options)
    filter_modes = ("road_free",)  # the road-preview filter's estimate is the relative state
    filter_mode = "road_free"
    filters_force = True
    default_weights = SMOOTH_WEIGHTS

    def __init__(
        self, params: QuarterCarParams, dt: float, max_force: float, cutoff_hz: float = SMOOTH_CUTOFF_HZ, **kwargs: Any
    ) -> None:
        super().__init__(params, dt, max_force, **kwargs)
        self.cutoff_hz = float(cutoff_hz)
        self.gain = low_pass_gain(cutoff_hz, self.dt)
        self.state_size += 1  # the action last applied

    def force_preview(self, obs: np.ndarray, preview: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, inner = super().force_preview(obs, preview, state[:, :-1])
        applied = low_pass_step(state[:, -1], np.asarray(u, dtype=np.float64) / self.max_force, self.gain)
        return applied * self.max_force, np.column_stack([inner, applied])

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, cutoff_hz={self.cutoff_hz:g})"

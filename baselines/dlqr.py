"""Sampled-data LQR: the ride cost of Section 6 designed for the env's zero-order hold.

The env holds each force for one control period ``dt``. Designing the regulator
for that hold, instead of applying a continuous-time gain through it, is the
sampled-data LQR of Franklin, Powell and Workman (Digital Control of Dynamic
Systems, 3rd ed., 1998, section 9.4.4): the continuous cost

    J = int ( q1 z_s''^2 + q2 (z_s - z_u)^2 + q3 (z_u - z_r)^2 + r u^2 ) dt

is integrated exactly over each period with the force held, which gives a
discrete cost ``sum x_k^T Q_d x_k + 2 x_k^T N_d u_k + u_k^T R_d u_k`` with a
cross term, on the discrete model ``x_{k+1} = A_d x_k + B_d u_k``. One matrix
exponential gives ``A_d``, ``B_d`` and the three weights (Van Loan, "Computing
integrals involving the matrix exponential", IEEE TAC 23(3), 1978). The gain
solves the discrete Riccati equation with the cross term:

    K = (R_d + B_d^T P B_d)^-1 (B_d^T P A_d + N_d^T),   u_k = -K x_k.

The design model is the linear part of the car in the road-free filter's
coordinates ``x_rel = [z_s - z_u, z_s', z_u - z_r, z_u']``, where the road enters
only through its velocity (an unmodelled disturbance here; the MPC of
:mod:`baselines.mpc` uses it when it has preview). Everything comes from the
model's declaration (:data:`susp_gym.models.QUARTER_CAR`).

**Filter modes.** With the road-free filter (``filter="road_free"``) the
observation is ``x_rel`` itself and the law is the designed one: use it. The
known-road filter's observation is the absolute ``[z_s, z_s', z_u, z_u']``
without the road height, so ``z_u - z_r`` is not known to the controller. The
continuous :class:`baselines.lqr.LQR` puts ``z_r = 0`` there and so feeds back
the wheel's absolute height; the sampled-data gain on the tire deflection is
large and of the other sign (it damps the wheel-hop mode through the hold), and
fed the wheel's height it turns a road offset into a large force. In that mode
the controller therefore takes the tire deflection at its static value, 0: it
forms ``x_rel = [z_s - z_u, z_s', 0, z_u']`` (:meth:`DLQR.relative_state`), and
the closed loop of the design model without that feedback is checked stable.

**Body height (known-road filter).** That observation has what the road-free one
lacks, the body's absolute height. The continuous LQR fed the wheel's absolute
height acts as a spring from the body to the ground, and on a road that returns
to its level (the paper road) holding the body near its static height pays. The
sampled design gets that term from the Riccati equation instead of by hand: the
design state is augmented with the body height ``h`` and the cost with
``q_b h^2`` (``SampledRideWeights.body``). A cost on ``z_s`` itself is not
admissible: a road offset is a mode the force cannot move, and holding the body
away from it would cost forever (no stabilising Riccati solution). So ``h`` is
the body height washed out below ``f_b`` (``body_cutoff``, first order):
``h' = z_s' - 2 pi f_b h``, i.e. ``h = z_s - m`` with ``m`` the low-pass of
``z_s``, which the controller keeps (one float per env, started at the episode's
first ``z_s``). The road still enters the model only through its velocity, and
not into ``h``. As ``q_b -> 0`` the gain tends to the 4-state one (tested); the
gain on ``h`` is a spring to the ground (> 0). The road-free filter has no
absolute height, so there the 4-state law is used whatever ``q_b``; so does
:class:`baselines.mpc.MPC`, whose prediction is the 4-state model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg

from baselines.base import Controller
from susp_gym.models import QUARTER_CAR
from susp_gym.params import QuarterCarParams

# x_rel = T x + D z_r from the declaration (T: the state part, D: the road part).
TO_RELATIVE, ROAD_IN_RELATIVE = QUARTER_CAR.relative_transform()
FROM_RELATIVE = np.linalg.inv(TO_RELATIVE)
_RELATIVE_NAMES = tuple(s.name for s in QUARTER_CAR.relative_states)
DEFLECTION = _RELATIVE_NAMES.index("deflection")  # z_s - z_u in x_rel
TIRE_DEFLECTION = _RELATIVE_NAMES.index("tire_deflection")  # z_u - z_r in x_rel
BODY_VELOCITY = QUARTER_CAR.acceleration_states[0]  # the absolute state whose derivative is z_s''
BODY_HEIGHT = tuple(s.name for s in QUARTER_CAR.states).index("z_s")  # absolute; its derivative is BODY_VELOCITY
BODY_VELOCITY_RELATIVE = _RELATIVE_NAMES.index("z_s_dot")  # z_s' in x_rel
BODY = len(_RELATIVE_NAMES)  # the washed-out body height h, appended to x_rel in the body-height design


@dataclass(frozen=True)
class SampledRideWeights:
    """Weights of the ride cost; ``acc``, ``deflection``, ``tire``, ``force`` strictly positive.

    Attributes:
        acc: q1 on z_s'' ((m/s^2)^-2): the comfort knob of the front.
        deflection: q2 on z_s - z_u (m^-2).
        tire: q3 on z_u - z_r (m^-2).
        force: r on u (N^-2).
        body: q_b (m^-2, >= 0) on the body's absolute height ``h``, washed out below
            ``body_cutoff``: the known-road design's body-to-ground spring (module docstring).
            0 gives the 4-state law; the road-free filter has no absolute height and ignores it.
        body_cutoff: Corner of the first-order washout of ``h`` (Hz, > 0): ``h' = z_s' - 2 pi f h``.
    """

    acc: float = 50.0  # 0 failures in the 1000-episode robustness suite, with margin (docs/CONTROL.md)
    deflection: float = 1e4  # Section 6 of the paper: q2
    tire: float = 1e4  # Section 6: q3
    force: float = 1e-4  # Section 6: R
    body: float = 1e4  # as q2: the body's height costs what the suspension deflection costs (docs/CONTROL.md)
    body_cutoff: float = 0.2  # Hz: the lowest ISO 8608 frequency at 20 m/s, 0.011 cycles/m x 20 m/s = 0.22 Hz

    def __post_init__(self) -> None:
        for name in ("acc", "deflection", "tire", "force", "body", "body_cutoff"):
            value = getattr(self, name)
            label = "body_cutoff" if name == "body_cutoff" else f"{name} weight"
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{label} must be a real number, got {value!r}")
            if name == "body":
                if not (math.isfinite(value) and value >= 0):
                    raise ValueError(f"body weight must be finite and >= 0 (0: no body-height term), got {value}")
            elif not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value}")

    def output_weights(self) -> np.ndarray:
        """``diag(q1, q2, q3)`` of the outputs ``(z_s'', z_s - z_u, z_u - z_r)``."""
        return np.diag([self.acc, self.deflection, self.tire])


DEFAULT_WEIGHTS = SampledRideWeights()


def van_loan(a: np.ndarray, b: np.ndarray, m: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``x' = A x + B v`` and of a quadratic cost, exactly.

    With the input ``v`` held over ``[0, dt]`` and ``z(t) = [x(t); v]``, the cost
    ``int_0^dt z^T M z dt`` equals ``z(0)^T M_d z(0)``. Van Loan (1978): with
    ``F = [[A, B], [0, 0]]``, ``expm([[-F^T, M], [0, F]] dt) = [[., G], [0, Phi]]``
    gives ``Phi = expm(F dt) = [[A_d, B_d], [0, I]]`` and ``M_d = Phi^T G``.

    Args:
        a: (n, n) state matrix.
        b: (n, m) input matrix (all held inputs: forces, disturbances).
        m: (n + m, n + m) symmetric weight of ``[x; v]``.
        dt: Hold period, s.

    Returns:
        ``(A_d, B_d, M_d)``, ``M_d`` symmetric.
    """
    a, b, m = (np.atleast_2d(np.asarray(v, dtype=np.float64)) for v in (a, b, m))
    n, nv = a.shape[0], b.shape[1]
    nz = n + nv
    f = np.zeros((nz, nz))
    f[:n, :n], f[:n, n:] = a, b
    block = np.zeros((2 * nz, 2 * nz))
    block[:nz, :nz], block[:nz, nz:], block[nz:, nz:] = -f.T, m, f
    e = scipy.linalg.expm(block * dt)
    phi, g = e[nz:, nz:], e[:nz, nz:]
    m_d = phi.T @ g
    return phi[:n, :n], phi[:n, n:], 0.5 * (m_d + m_d.T)


@dataclass(frozen=True)
class SampledRideModel:
    """The quarter car's linear part in ``x_rel`` and its ride cost, sampled with a zero-order hold.

    Inputs are ``v = [u, w]``: the force (N) and the road velocity ``w = z_r'`` (m/s),
    both held over the period.

    Attributes:
        dt: Period, s.
        a, b, e: Continuous ``x_rel' = A x_rel + B u + E w``.
        ad, bd, ed: Their discrete counterparts.
        q, n, r: Continuous weights of ``x^T Q x + 2 x^T N u + u^T R u`` (force only).
        qd, nd, rd: The sampled weights of ``[x; u]``.
        md: The sampled weight of ``[x; u; w]`` (6 x 6); its ``[x; u]`` block is ``qd, nd, rd``.
        limits: ``(RSD, RTF) = limits @ x_rel`` (2, 4), from the declaration's ``limit_values``.
    """

    dt: float
    a: np.ndarray
    b: np.ndarray
    e: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    ed: np.ndarray
    q: np.ndarray
    n: np.ndarray
    r: np.ndarray
    qd: np.ndarray
    nd: np.ndarray
    rd: np.ndarray
    md: np.ndarray
    limits: np.ndarray


def relative_limit_matrix(params: QuarterCarParams) -> np.ndarray:
    """``L`` with ``(RSD, RTF) = L x_rel`` (2, 4): the declaration's ``limit_values`` in relative coordinates."""
    n = QUARTER_CAR.n_states
    nr = len(QUARTER_CAR.roads)
    # limit_values depends on relative positions only: evaluated at r = 0 on x = T^-1 x_rel it is exact.
    return QUARTER_CAR.limits_array(FROM_RELATIVE.T, np.zeros((n, nr)), params).T


def _continuous_ride_cost(
    params: QuarterCarParams, weights: SampledRideWeights
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, E, M)``: ``x_rel' = A x_rel + B u + E w`` and the weight ``M`` of ``[x_rel; u; w]`` (6, 6)."""
    n = QUARTER_CAR.n_states
    a, b = QUARTER_CAR.relative_model(np.zeros(n), params)
    e = ROAD_IN_RELATIVE  # x_rel = T x + D z_r: the road velocity enters x_rel' through D
    # The outputs y = C [x; u; w]: z_s'' (the body-velocity row of x' = T^-1 (x_rel' - D w)), deflections.
    acc_row = (FROM_RELATIVE @ np.hstack([a, b, e - ROAD_IN_RELATIVE]))[BODY_VELOCITY]
    c = np.zeros((3, n + 2))
    c[0] = acc_row
    c[1, DEFLECTION] = 1.0
    c[2, TIRE_DEFLECTION] = 1.0
    m = c.T @ weights.output_weights() @ c
    m[n, n] += weights.force
    return a, b, e, m


def _sampled(
    a: np.ndarray, b: np.ndarray, e: np.ndarray, m: np.ndarray, dt: float, limits: np.ndarray
) -> SampledRideModel:
    n = a.shape[0]
    ad, bed, md = van_loan(a, np.hstack([b, e]), m, dt)
    return SampledRideModel(
        dt=float(dt),
        a=a,
        b=b,
        e=e,
        ad=ad,
        bd=bed[:, :1],
        ed=bed[:, 1:],
        q=m[:n, :n],
        n=m[:n, n : n + 1],
        r=m[n : n + 1, n : n + 1],
        qd=md[:n, :n],
        nd=md[:n, n : n + 1],
        rd=md[n : n + 1, n : n + 1],
        md=md,
        limits=limits,
    )


def sampled_ride_model(
    params: QuarterCarParams, dt: float, weights: SampledRideWeights = DEFAULT_WEIGHTS
) -> SampledRideModel:
    """The design model and cost of :mod:`baselines.dlqr` for period ``dt`` (module docstring)."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt}")
    a, b, e, m = _continuous_ride_cost(params, weights)
    return _sampled(a, b, e, m, dt, relative_limit_matrix(params))


def body_height_model(
    params: QuarterCarParams, dt: float, weights: SampledRideWeights = DEFAULT_WEIGHTS
) -> SampledRideModel:
    """The known-road design model: ``x_a = [x_rel; h]`` (5 states) with ``h' = z_s' - 2 pi f_b h``.

    ``h`` is the body's absolute height washed out below ``f_b = weights.body_cutoff``
    (``h = z_s - m`` with ``m' = 2 pi f_b (z_s - m)``, a low-pass of the body height);
    the cost adds ``q_b h^2`` (``weights.body``) to the ride cost. The road still
    enters only through its velocity, and not into ``h``. The washout keeps the
    design well posed: a cost on ``z_s`` itself would make a road offset (a mode the
    force cannot move) cost forever, and the Riccati equation would have no
    stabilising solution.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt}")
    a4, b4, e4, m4 = _continuous_ride_cost(params, weights)
    n = a4.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = a4
    a[BODY, BODY_VELOCITY_RELATIVE] = 1.0
    a[BODY, BODY] = -2.0 * math.pi * weights.body_cutoff
    b = np.vstack([b4, [[0.0]]])
    e = np.vstack([e4, [[0.0]]])
    m = np.zeros((n + 3, n + 3))  # [x_rel; h; u; w]
    keep = [*range(n), n + 1, n + 2]  # x_rel, u, w of the 4-state weight
    m[np.ix_(keep, keep)] = m4
    m[BODY, BODY] = weights.body
    limits = np.hstack([relative_limit_matrix(params), np.zeros((2, 1))])
    return _sampled(a, b, e, m, dt, limits)


def dlqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, n: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR with a cross term.

    Minimises ``sum x_k^T Q x_k + 2 x_k^T N u_k + u_k^T R u_k`` for ``x_{k+1} = A x_k + B u_k``.

    Returns:
        ``(K, P, eig)``: the gain of ``u = -K x``, the Riccati solution and the
        closed-loop eigenvalues of ``A - B K`` (inside the unit circle).
    """
    a, b, q, r = (np.atleast_2d(np.asarray(v, dtype=np.float64)) for v in (a, b, q, r))
    n = np.zeros((a.shape[0], b.shape[1])) if n is None else np.atleast_2d(np.asarray(n, dtype=np.float64))
    p = scipy.linalg.solve_discrete_are(a, b, q, r, s=n)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a + n.T)
    return k, p, np.linalg.eigvals(a - b @ k)


def design_dlqr(
    params: QuarterCarParams, dt: float, weights: SampledRideWeights = DEFAULT_WEIGHTS
) -> tuple[np.ndarray, np.ndarray, SampledRideModel]:
    """The sampled-data ride LQR.

    Returns:
        ``(K, P, model)``: the gain (1, 4) on ``x_rel``, the Riccati solution (the
        cost-to-go ``x_rel^T P x_rel``) and the sampled model.
    """
    model = sampled_ride_model(params, dt, weights)
    k, p, _ = dlqr(model.ad, model.bd, model.qd, model.rd, model.nd)
    return k, p, model


def design_body_height_dlqr(
    params: QuarterCarParams, dt: float, weights: SampledRideWeights = DEFAULT_WEIGHTS
) -> tuple[np.ndarray, np.ndarray, SampledRideModel]:
    """The sampled-data ride LQR with the body-height term (:func:`body_height_model`).

    Returns:
        ``(K, P, model)``: the gain (1, 5) on ``[x_rel; h]``, the Riccati solution and the model.
    """
    model = body_height_model(params, dt, weights)
    k, p, _ = dlqr(model.ad, model.bd, model.qd, model.rd, model.nd)
    return k, p, model


class DLQR(Controller):
    """Sampled-data ride LQR ``u_k = -K x_rel,k`` (module docstring).

    With the known-road filter and ``weights.body > 0`` the law is the body-height
    design's, ``u_k = -K_a [x_rel,k; h_k]`` (tire deflection taken as 0 as below), with
    ``h_k = z_s,k - m_k`` and ``m`` the low-pass of the body height, one float of memory
    per env, started at the episode's first ``z_s``.

    Args:
        params, dt, max_force: See :class:`Controller`.
        weights: Cost weights; the front varies ``acc``.

    Attributes:
        gain_relative, riccati, model, closed_loop_eigenvalues: The 4-state design (the
            road-free law; the known-road law when ``weights.body == 0``).
        gain_body, body_model: The body-height design's gain (5,) on ``[x_rel; h]`` and
            its model; ``None`` when ``weights.body == 0``.
    """

    name = "dlqr"
    front_knob = "acceleration weight q1"
    # Soft to stiff on the paper road: peak RSD from about 0.10 to 0.37 (docs/CONTROL.md).
    front_values = (3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0)
    body_height_feedback = True  # False: the 4-state law in both modes (MPC, whose prediction is 4-state)
    default_weights = DEFAULT_WEIGHTS  # the weights when none are given; the front varies their acc

    def __init__(
        self, params: QuarterCarParams, dt: float, max_force: float, weights: SampledRideWeights | None = None
    ) -> None:
        super().__init__(params, dt, max_force)
        weights = self.default_weights if weights is None else weights
        if not isinstance(weights, SampledRideWeights):
            raise ValueError(f"weights must be a SampledRideWeights, got {type(weights).__name__}")
        self.weights = weights
        k, self.riccati, self.model = design_dlqr(params, self.dt, weights)
        self.gain_relative = k.reshape(4)
        self.closed_loop_eigenvalues = np.linalg.eigvals(self.model.ad - self.model.bd @ k)
        self.gain_body: np.ndarray | None = None
        self.body_model: SampledRideModel | None = None
        if self.body_height_feedback and weights.body > 0:
            k_a, _, self.body_model = design_body_height_dlqr(params, self.dt, weights)
            self.gain_body = k_a.reshape(BODY + 1)
        self._body_decay = 1.0 - math.exp(-2.0 * math.pi * weights.body_cutoff * self.dt)
        self.set_filter_mode(self.filter_mode)

    @property
    def uses_body_height(self) -> bool:
        """Whether the law feeds back the washed-out body height (known-road filter, ``body > 0``)."""
        return self.gain_body is not None and self.filter_mode == "known_road"

    def set_filter_mode(self, mode: str) -> None:
        super().set_filter_mode(mode)
        if self.body_height_feedback:
            self.state_size = 1 if self.uses_body_height else 0
        if mode == "known_road":
            if self.uses_body_height:
                k, model, what = self.gain_body.copy(), self.body_model, "the body-height design's"
            else:
                k, model, what = self.gain_relative.copy(), self.model, "the design model's"
            k[TIRE_DEFLECTION] = 0.0
            radius = np.max(np.abs(np.linalg.eigvals(model.ad - model.bd @ k[None, :])))
            if radius >= 1.0:
                raise ValueError(
                    f"{self.name}: without the tire-deflection feedback (known-road filter) {what} closed loop "
                    f"is unstable (spectral radius {radius:.4f}); use filter='road_free'"
                )

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Fresh memories; with the body-height law ``m = NaN``: the first ``z_s`` seen starts it."""
        if self.uses_body_height:
            return np.full((n_envs, 1), np.nan)
        return super().initial_state(n_envs)

    def relative_state(self, obs: np.ndarray) -> np.ndarray:
        """``x_rel`` (n, 4) from the observations :meth:`force` gets (the state seen from the road).

        With the known-road filter the tire deflection is unknown and taken as 0 (module docstring).
        """
        x_rel = obs @ TO_RELATIVE.T
        if self.filter_mode == "known_road":
            x_rel[:, TIRE_DEFLECTION] = 0.0
        return x_rel

    @classmethod
    def front_member(cls, value: float) -> Callable[[Any], Controller]:
        """The family member with acceleration weight ``value`` (the class's other default weights kept)."""
        weights = replace(cls.default_weights, acc=value)
        return lambda env: cls.from_env(env, weights=weights)

    def force(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.uses_body_height:
            return -(self.relative_state(obs) @ self.gain_relative), state
        z_s = obs[:, BODY_HEIGHT]
        low = np.where(np.isnan(state[:, 0]), z_s, state[:, 0])  # m_k, the body height's low-pass
        h = z_s - low
        u = -(self.relative_state(obs) @ self.gain_body[:BODY] + h * self.gain_body[BODY])
        return u, (low + self._body_decay * h)[:, None]

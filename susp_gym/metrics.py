"""Scoring of a recorded episode: the paper's Table 3 and Table 2, and more.

One function, :func:`episode_metrics`, turns a :class:`Trajectory` into a flat
dict; every policy, classical or learned, is scored by it. Names:

==============  =====================================================  =======
key             meaning                                                unit
==============  =====================================================  =======
peak_acc        max |z_s''| (Table 3, "Peak x2'")                      m/s^2
rms_acc         RMS of z_s'' (Table 3, "RMS x2'")                      m/s^2
peak_rsd        max |RSD|, RSD = (z_s - z_u) / x_r (eq. 23)            -
peak_rtf        max |RTF|, RTF = K_t (z_u - z_r) / ((m_s+m_u) g) (24)  -
rms_rtf         RMS of RTF                                             -
rms_rsd         RMS of RSD                                             -
peak_force      max |u|                                                N
rms_force       RMS of u                                               N
rms_jerk        RMS of the body jerk d z_s''/dt (finite differences)   m/s^3
rms_force_rate  RMS of du/dt (finite differences per control period)   N/s
wk_rms_acc      ISO 2631-1 Wk-weighted RMS of z_s''                    m/s^2
vdv             ISO 2631-1 vibration dose value of Wk-weighted z_s''   m/s^1.75
comfort_band    ISO 2631-1 Annex C band of wk_rms_acc, 0..5            -
peak_err_<s>    max |x - x_hat| per state (Table 2, "Peak")            SI
rms_err_<s>     RMS of x - x_hat per state (Table 2, "RMS")            SI
steps           recorded control steps                                 -
duration        simulated time                                         s
failed          the episode ended by the travel limit or divergence    bool
==============  =====================================================  =======

``<s>`` is one of ``z_s``, ``z_s_dot``, ``z_u``, ``z_u_dot`` (the paper's x1..x4).

The acceleration, RSD and RTF scores are taken on the physics grid: the samples
the kernels record at the end of every RK4 sub-step (1 kHz by default), with the
force then acting, so that what happens inside a control period counts; the
travel limit is checked there too. The force scores and the estimation errors are
at the control rate, where the force is held and the estimate exists. A
:class:`Trajectory` without physics samples is scored at the control rate.

The smoothness metrics are finite differences of consecutive recorded samples
(the rest state before the first step is not a sample): ``rms_jerk`` of the body
acceleration on the physics grid, ``(a[i+1] - a[i]) / physics_dt``;
``rms_force_rate`` of the force recorded per control period, ``(u[k+1] - u[k]) / dt``.
With an ideal actuator the force steps at every control period, so the jerk has
a spike of ``du / (m_s physics_dt)`` there: the metric sees a jumpy force.

The comfort metrics come from :mod:`susp_gym.comfort`: the physics-grid body
acceleration is weighted with Wk at its own rate (a control-rate record is first
upsampled to 1 kHz). ``comfort_band`` indexes
``susp_gym.comfort.COMFORT_LABELS`` (0 "not uncomfortable" .. 5 "extremely
uncomfortable"); :func:`aggregate` gives the band of the mean ``wk_rms_acc``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from susp_gym.comfort import comfort_band, rms, vdv, wk_weight
from susp_gym.kalman import to_relative
from susp_gym.plant import STATE_NAMES

TABLE3_KEYS: tuple[str, ...] = ("peak_acc", "rms_acc", "peak_rsd", "peak_rtf", "rms_rtf")


@dataclass
class Trajectory:
    """One recorded episode at the control rate; row k is the state after step k.

    Attributes:
        dt: Control period, s.
        state: True state x, (n, 4).
        estimate: Filter estimate x_hat, (n, 4).
        road: Road height z_r, (n,), m.
        body_acc: z_s'', (n,), m/s^2.
        force: Applied actuator force, (n,), N.
        rsd: Relative suspension deflection, (n,).
        rtf: Relative tire force, (n,).
        reward: Env reward per step, (n,).
        failed: The episode ended by termination (travel limit or divergence).
        relative_estimate: The estimate is the road-free filter's, in relative coordinates
            ``[z_s - z_u, z_s', z_u - z_r, z_u']``; errors are taken against the truth in them.
        physics: The physics samples (``susp_gym.plant.PHYSICS_RECORD``: body acceleration,
            RSD, RTF) at the end of every RK4 sub-step, (n * n_sub,); ``None`` scores the
            control-rate record instead.
        physics_dt: Their spacing, s (the physics step).
        extra: Anything else a caller wants to keep (not scored).
    """

    dt: float
    state: np.ndarray
    estimate: np.ndarray
    road: np.ndarray
    body_acc: np.ndarray
    force: np.ndarray
    rsd: np.ndarray
    rtf: np.ndarray
    reward: np.ndarray
    failed: bool = False
    relative_estimate: bool = False
    physics: np.ndarray | None = None
    physics_dt: float | None = None
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_steps(
        cls,
        dt: float,
        state: np.ndarray,
        estimate: np.ndarray,
        steps: np.ndarray,
        failed: bool = False,
        relative_estimate: bool = False,
        physics: np.ndarray | None = None,
        physics_dt: float | None = None,
        extra: dict | None = None,
    ) -> Trajectory:
        """The record of an episode from the envs' step records (``susp_gym.core.STEP_RECORD``, (n,)).

        The step quantities are views of the record's fields, read by name; the
        record itself stays in ``extra["steps"]`` (the measurements, status and
        accelerometer with it).
        """
        return cls(
            dt=dt,
            state=state,
            estimate=estimate,
            road=steps["road"],
            body_acc=steps["body_acc"],
            force=steps["force"],
            rsd=steps["rsd"],
            rtf=steps["rtf"],
            reward=steps["reward"],
            failed=bool(failed),
            relative_estimate=relative_estimate,
            physics=physics,
            physics_dt=physics_dt,
            extra={**(extra or {}), "steps": steps},
        )

    @property
    def truth(self) -> np.ndarray:
        """The true state in the estimate's coordinates (absolute, or relative to body, wheel and road)."""
        return to_relative(self.state, self.road) if self.relative_estimate else np.asarray(self.state)

    @property
    def time(self) -> np.ndarray:
        """Time at the end of each recorded step, s."""
        return self.dt * np.arange(1, len(self.body_acc) + 1)


def _peak(a: np.ndarray) -> float:
    return float(np.max(np.abs(a))) if a.size else float("nan")


def episode_metrics(traj: Trajectory) -> dict[str, float]:
    """All scalar metrics of one episode (see the module docstring for the keys)."""
    if traj.physics is not None:
        if traj.physics_dt is None or not traj.physics_dt > 0:
            raise ValueError(f"a trajectory with physics samples needs physics_dt > 0, got {traj.physics_dt!r}")
        acc, rsd, rtf = (np.asarray(traj.physics[k], dtype=np.float64) for k in ("body_acc", "rsd", "rtf"))
        fs = 1.0 / traj.physics_dt
    else:
        acc, rsd, rtf, fs = np.asarray(traj.body_acc, dtype=np.float64), traj.rsd, traj.rtf, 1.0 / traj.dt
    out: dict[str, float] = {
        "peak_acc": _peak(acc),
        "rms_acc": rms(acc),
        "peak_rsd": _peak(rsd),
        "peak_rtf": _peak(rtf),
        "rms_rtf": rms(rtf),
        "rms_rsd": rms(rsd),
        # The force is held over each control period (and, with an actuator model, its end value is recorded).
        "peak_force": _peak(traj.force),
        "rms_force": rms(traj.force),
        "rms_force_rate": rms(np.diff(np.asarray(traj.force, dtype=np.float64)) / traj.dt),
    }
    # A diverged episode records accelerations up to 1e300: its dose overflows to inf, as it should.
    with np.errstate(over="ignore", invalid="ignore"):
        a_w, fs_w = wk_weight(acc, fs)
        out["wk_rms_acc"] = rms(a_w)
        out["vdv"] = vdv(a_w, fs_w)
        out["rms_jerk"] = rms(np.diff(acc) * fs)
    out["comfort_band"] = comfort_band(out["wk_rms_acc"])
    err = traj.truth - np.asarray(traj.estimate)
    for i, name in enumerate(STATE_NAMES):
        out[f"peak_err_{name}"] = _peak(err[:, i]) if err.size else float("nan")
        out[f"rms_err_{name}"] = rms(err[:, i]) if err.size else float("nan")
    out["return"] = float(np.sum(traj.reward))
    out["steps"] = len(traj.body_acc)
    out["duration"] = float(len(traj.body_acc) * traj.dt)
    out["failed"] = bool(traj.failed)
    return out


def within_limits(rows: Sequence[dict[str, float]]) -> bool:
    """No episode failed and every one kept ``|RSD| < 1`` and ``|RTF| < 1``: the admissibility rule of docs/RL.md."""
    return all(not r["failed"] and r["peak_rsd"] < 1 and r["peak_rtf"] < 1 for r in rows)


def tire_lifted(rows: Sequence[dict[str, float]]) -> int:
    """Episodes whose peak |RTF| reached 1, the paper's road-holding limit (eq. 24): +1 unloads the wheel."""
    return sum(r["peak_rtf"] >= 1.0 for r in rows)


SELECT_BY = ("rms_acc", "rms_ratio")  # train.py --select-by: the selection key's third term (selection_key)


def selection_row(
    rows: Sequence[dict[str, float]], reference: Sequence[dict[str, float]] | None = None
) -> dict[str, Any]:
    """The selection figures of one model's selection episodes (``episode_metrics`` rows), as train.py logs them.

    ``failure_rate`` (the share that ended early, as :func:`aggregate` gives it), ``within_limits`` (all of
    them within), ``outside_limits`` (how many not) and ``rms_acc_completed``, the mean rms_acc over the
    episodes that ran to the end (infinity if none did): a failed episode's figures include the step it
    diverged in. Given ``reference``, the passive car's rows on the same episodes, also ``rms_ratio_completed``:
    the mean over the episodes both completed of rms_acc / passive's rms_acc, the robustness suite's
    statistic (infinity if there are none), and ``ratio_episodes``, how many that is. They are what
    :func:`selection_key` reads.
    """
    completed = [r["rms_acc"] for r in rows if not r["failed"]]
    out: dict[str, Any] = {
        "failure_rate": float(np.mean([bool(r["failed"]) for r in rows])),
        "within_limits": within_limits(rows),
        "outside_limits": sum(not within_limits([r]) for r in rows),
        "rms_acc_completed": float(np.mean(completed)) if completed else math.inf,
    }
    if reference is not None:
        ratios = episode_ratios(rows, reference)
        ratios = ratios[np.isfinite(ratios)]
        out["rms_ratio_completed"] = float(np.mean(ratios)) if ratios.size else math.inf
        out["ratio_episodes"] = int(ratios.size)
    return out


def episode_ratios(rows: Sequence[dict[str, float]], reference: Sequence[dict[str, float]]) -> np.ndarray:
    """Per episode, ``rms_acc`` over the reference's (the passive car's) on the same episode; NaN where either
    ended early or the reference has no RMS: the episodes the robustness suite's ratio leaves out too."""
    if len(reference) != len(rows):
        raise ValueError(f"reference needs one row per selection episode: {len(reference)} for {len(rows)}")
    return np.array(
        [
            r["rms_acc"] / p["rms_acc"] if not r["failed"] and not p["failed"] and p["rms_acc"] > 0 else math.nan
            for r, p in zip(rows, reference, strict=True)
        ],
        dtype=np.float64,
    )


def selection_key(row: dict[str, Any]) -> tuple[float, float, float]:
    """What train.py's best model minimises, in order: the share of selection episodes that ended early, the
    episodes outside the limits, and the mean rms_acc over the episodes that ran to the end, or, in a run
    with ``--select-by rms_ratio`` (rows holding ``rms_ratio_completed``), the mean ratio to passive.

    Ending early comes first: it is the worst outcome, and a mean over completed episodes compares like with
    like only between models that completed as many (a model that saves a rough episode from ending early
    adds it to its mean). The mean rms_acc weighs the selection roads by their roughness (a rough draw's RMS
    is many times a smooth one's), the mean ratio weighs each alike. ``row`` is a line of a run's
    ``evaluations.jsonl``. Rows from before ``outside_limits`` was recorded count 0 if all were within the
    limits, else infinity.
    """
    outside = row.get("outside_limits", 0 if row.get("within_limits") else math.inf)
    if "rms_ratio_completed" in row:
        third = row["rms_ratio_completed"]
    else:
        third = row["rms_acc_completed"] if "rms_acc_completed" in row else row["rms_acc"]
    return float(row.get("failure_rate", 0.0)), float(outside), float(third)


def json_ready(obj: Any) -> Any:
    """``obj`` with every non-finite float (a gap where the oracle has no point, say) as ``None``: strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    return obj


def dump_json(obj: Any) -> str:
    """``obj`` as strict JSON text (:func:`json_ready`: no NaN or Infinity, a missing value is null), indented."""
    return json.dumps(json_ready(obj), indent=2, allow_nan=False) + "\n"


def best_checkpoint(rows: list[dict[str, Any]]) -> int | None:
    """Steps of the evaluation a run's ``best_model.zip`` holds (lowest :func:`selection_key`); None without rows.

    The rows must be of one criterion: all with ``rms_ratio_completed`` (``--select-by rms_ratio``) or none.
    """
    if len({"rms_ratio_completed" in r for r in rows}) > 1:
        raise ValueError("evaluation rows mix selection criteria (some have rms_ratio_completed, some not)")
    return int(min(rows, key=selection_key)["timesteps"]) if rows else None


def aggregate(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean over episodes of every numeric metric, plus ``<key>_std`` and ``episodes``.

    ``failed`` becomes ``failure_rate``; every ``peak_<x>`` also gets ``max_peak_<x>``, its largest value over
    the episodes (the worst episode's peak: a limit is kept only if it is kept on every episode).
    """
    if not rows:
        raise ValueError("aggregate needs at least one episode")
    out: dict[str, float] = {}
    for key in rows[0]:
        vals = np.array([float(r[key]) for r in rows])
        if key == "failed":
            out["failure_rate"] = float(vals.mean())
            continue
        # A diverged episode's figures reach 1e300 (episode_metrics): their mean and spread overflow to inf.
        with np.errstate(over="ignore", invalid="ignore"):
            out[key] = float(vals.mean())
            out[f"{key}_std"] = float(vals.std(ddof=1)) if len(rows) > 1 else 0.0
        if key.startswith("peak_"):
            out[f"max_{key}"] = float(vals.max())
    if "comfort_band" in out and "wk_rms_acc" in out:
        out["comfort_band"] = comfort_band(out["wk_rms_acc"])  # a band of the mean, not a mean of bands
    out["episodes"] = len(rows)
    return out

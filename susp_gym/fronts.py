"""Comfort-travel fronts: RMS body acceleration against peak suspension travel, and the gap to the limit.

A single operating point says little: comfort can always be bought with
suspension travel. A *family* of controllers has one tuning knob (an LQR's
acceleration weight, a skyhook's damping ratio); sweeping it traces a curve of
RMS body acceleration against peak |RSD|, its *front*. Fronts are compared at
equal peak RSD, and every point is measured against the clairvoyant oracle's
frontier (:mod:`susp_gym.oracle`): the least RMS any force sequence can reach
on that road within that travel, the tire-force limit held.

Every point comes from :func:`susp_gym.evaluation.evaluate`, the one evaluation
path: the same env, seeds and metrics as a table row. A point is *admissible*
when no episode failed and every episode kept peak |RSD| < 1 and peak |RTF| < 1
(:func:`susp_gym.metrics.within_limits`); others are drawn but marked.

The gap of a policy is its RMS divided by the oracle's RMS at the policy's own
(mean) peak RSD, interpolated linearly on the frontier; it is defined on roads
whose profile is the same in every episode (the paper road, a seeded random
road, events, a CSV) and for peak RSD inside the frontier's range. At a peak RSD
beyond the frontier's largest bound the oracle's last point is used, which gives
a lower bound of the gap; below its smallest bound the gap is not defined (NaN).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from susp_gym.evaluation import EvaluationResult, Policy, evaluate
from susp_gym.metrics import dump_json, within_limits

FRONT_KEYS: tuple[str, ...] = ("rms_acc", "peak_acc", "peak_rsd", "peak_rtf", "peak_force", "wk_rms_acc")
ORACLE = "oracle"


@dataclass
class FrontPoint:
    """One operating point: a family member at one knob value, an agent, passive, or an oracle solution.

    Attributes:
        label: Name in tables and legends, e.g. ``"lqr q1=100"``.
        knob: The knob's value (``None`` for a single point).
        summary: Means (and ``<key>_std``) over episodes, as in a table row, with ``max_peak_rsd`` and
            ``max_peak_rtf`` (the largest over episodes, :func:`susp_gym.metrics.aggregate`), plus ``admissible``.
    """

    label: str
    knob: float | None
    summary: dict[str, float]

    @property
    def rms(self) -> float:
        return float(self.summary["rms_acc"])

    @property
    def rsd(self) -> float:
        return float(self.summary["peak_rsd"])

    @property
    def admissible(self) -> bool:
        return bool(self.summary.get("admissible", True))


@dataclass
class Front:
    """A family's points in knob order (or single points of one kind: ``kind`` is ``"family"``, ``"point"``,
    ``"oracle"``)."""

    name: str
    kind: str
    knob_name: str | None = None
    points: list[FrontPoint] = field(default_factory=list)
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "knob": self.knob_name,
            "note": self.note,
            "points": [{"label": p.label, "knob": p.knob, **p.summary} for p in self.points],
        }


def point_from_result(result: EvaluationResult, knob: float | None = None) -> FrontPoint:
    """A point from an evaluation: its summary, the worst episode's peaks and whether it is admissible."""
    summary = {k: float(v) for k, v in result.summary.items() if isinstance(v, (int, float))}
    summary["admissible"] = within_limits(result.episodes)
    return FrontPoint(label=result.name, knob=knob, summary=summary)


def family_front(
    family: str,
    cls: Any,
    env_kwargs: Mapping[str, Any] | None = None,
    episodes: int = 10,
    seed: int = 0,
    values: Sequence[float] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Front:
    """Sweep a controller family's knob: one :func:`evaluate` per value.

    Args:
        family: The family's name (the controller's ``name``).
        cls: A :class:`baselines.base.Controller` subclass with a ``front_knob``.
        env_kwargs: Passed to ``gym.make``.
        episodes: Episodes per point (seeds ``seed, seed + 1, ...``).
        seed: Seed of the first episode.
        values: Knob values; the class's ``front_values`` by default.
        progress: Called with the number of episodes just finished.
    """
    if getattr(cls, "front_knob", None) is None:
        raise ValueError(f"{family!r} is not a front family (it has no tuning knob)")
    values = tuple(cls.front_values if values is None else values)
    if not values:
        raise ValueError(f"{family!r} has no knob values to sweep")
    factories = [(float(v), cls.front_member(float(v))) for v in values]  # a bad value fails here, before work
    front = Front(name=family, kind="family", knob_name=cls.front_knob)
    kwargs = dict(env_kwargs or {})
    for value, factory in factories:
        label = f"{family} {_short(value)}"
        res = evaluate(label, factory, env_kwargs=kwargs, episodes=episodes, seed=seed, progress=progress)
        front.points.append(point_from_result(res, knob=value))
    return front


def single_points(
    name: str,
    factories: Mapping[str, Callable[[Any], Policy]],
    env_kwargs: Mapping[str, Any] | None = None,
    episodes: int = 10,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> Front:
    """Policies without a knob (passive, trained agents), each one point."""
    front = Front(name=name, kind="point")
    kwargs = dict(env_kwargs or {})
    for label, factory in factories.items():
        res = evaluate(label, factory, env_kwargs=kwargs, episodes=episodes, seed=seed, progress=progress)
        front.points.append(point_from_result(res))
    return front


def oracle_front(results: Sequence[Any], note: str = "") -> Front:
    """The oracle's frontier as a front, from :func:`susp_gym.oracle.frontier`'s results (in bound order)."""
    front = Front(name=ORACLE, kind="oracle", knob_name="peak RSD bound", note=note)
    for res in sorted(results, key=lambda r: r.max_rsd):
        summary = {k: float(v) for k, v in res.metrics.items() if isinstance(v, (int, float, bool))}
        summary["max_peak_rsd"] = summary["peak_rsd"]  # one deterministic episode
        summary["max_peak_rtf"] = summary["peak_rtf"]
        summary["admissible"] = bool(res.converged)
        summary["solve_seconds"] = float(res.solve_time)
        front.points.append(
            FrontPoint(label=f"oracle rsd<={_short(res.max_rsd)}", knob=float(res.max_rsd), summary=summary)
        )
    return front


GAP_NOTE = "gap: RMS over the clairvoyant oracle's RMS at the same peak RSD (1 = the limit; docs/FRONTS.md)"


def _all_cached(env_kwargs: Mapping[str, Any] | None) -> bool:
    from susp_gym import oracle

    return all(oracle.is_cached(env_kwargs, v) for v in oracle.DEFAULT_FRONTIER_RSD)


def check_oracle(env_kwargs: Mapping[str, Any] | None) -> None:
    """Raise ``ValueError`` if the oracle's frontier cannot be had for these env options.

    The options must define the oracle's problem (a road known in advance, the nominal noise-free plant:
    :func:`susp_gym.oracle.check_problem`), and CasADi must be installed unless every point is cached.
    """
    from susp_gym import oracle

    oracle.check_problem(dict(env_kwargs or {}), solver=False)
    if importlib.util.find_spec("casadi") is None and not _all_cached(env_kwargs):
        raise ValueError(oracle.ORACLE_NEED)


def oracle_front_for(env_kwargs: Mapping[str, Any] | None, progress: bool = False) -> Front:
    """The oracle's frontier for these env options (:func:`susp_gym.oracle.frontier`: cached points are replayed)."""
    from susp_gym import oracle

    results = oracle.frontier(dict(env_kwargs or {}), progress=progress)
    return oracle_front(results)


def oracle_for_gaps(env_kwargs: Mapping[str, Any] | None, solve: bool = False) -> tuple[Front | None, str]:
    """The frontier for a table's gap column, or ``None`` and the reason it is not available.

    Without ``solve`` only a cached frontier is used (the paper road at the defaults ships with the package), so
    that a table never starts minutes of solving unasked.
    """
    try:
        check_oracle(env_kwargs)
    except ValueError as exc:
        return None, f"gap: not available here ({exc})"
    if not solve and not _all_cached(env_kwargs):
        return None, (
            "gap: the oracle's frontier for this road and these settings is not cached; --solve-oracle computes "
            "it (a few minutes for a 15 s road) and caches it"
        )
    return oracle_front_for(env_kwargs, progress=solve), GAP_NOTE


def oracle_rms_at(front: Front, peak_rsd: float) -> float:
    """The oracle's RMS at ``peak_rsd``, interpolated linearly on its converged points.

    Beyond the largest bound: the last point (so a gap from it is a lower bound); below the smallest: NaN.
    """
    pts = [p for p in front.points if p.admissible and math.isfinite(p.rms)]
    if not pts or not math.isfinite(peak_rsd):
        return math.nan
    bounds = np.array([p.knob for p in pts], dtype=np.float64)
    rms = np.array([p.rms for p in pts], dtype=np.float64)
    order = np.argsort(bounds)
    bounds, rms = bounds[order], rms[order]
    if peak_rsd < bounds[0]:
        return math.nan
    # A point's constraint is its bound; its achieved peak RSD may be below it (the bound inactive): either way
    # the least RMS within travel ``b`` is rms(b), a non-increasing function of b.
    return float(np.interp(peak_rsd, bounds, rms))


def gap(rms_acc: float, peak_rsd: float, oracle: Front) -> float:
    """RMS over the oracle's RMS at the same peak RSD (>= 1 up to the oracle's convergence tolerance)."""
    ref = oracle_rms_at(oracle, peak_rsd)
    if not (math.isfinite(ref) and ref > 0 and math.isfinite(rms_acc)):
        return math.nan
    return float(rms_acc / ref)


def add_gaps(fronts: Sequence[Front], oracle: Front | None) -> None:
    """Put ``gap`` into every non-oracle point's summary (NaN without an oracle)."""
    for front in fronts:
        if front.kind == "oracle":
            continue
        for p in front.points:
            p.summary["gap"] = gap(p.rms, p.rsd, oracle) if oracle is not None else math.nan


def lower_envelope(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """``(peak_rsd, rms_acc)`` points in order of peak RSD, each kept only if it improves on every one to its left.

    So a knob which costs comfort and travel at once does not bend a front.
    """
    env: list[tuple[float, float]] = []
    for rsd, rms in sorted(points):
        if not env or rms < env[-1][1]:
            env.append((rsd, rms))
    return env


def rms_at(front: Front, peak_rsd: float) -> float:
    """A family's RMS at ``peak_rsd``, interpolated on the lower envelope of its admissible points.

    NaN outside their range (:func:`lower_envelope`).
    """
    env = lower_envelope([(p.rsd, p.rms) for p in front.points if p.admissible])
    if not env or not (env[0][0] <= peak_rsd <= env[-1][0]):
        return math.nan
    return float(np.interp(peak_rsd, [x for x, _ in env], [y for _, y in env]))


def format_fronts(fronts: Sequence[Front]) -> str:
    """Each front's points: knob, RMS, peak acc, peak RSD, peak RTF, peak force, gap; marks inadmissible points."""
    head = (
        f"{'point':<26}{'RMS z_s″':>10}{'peak z_s″':>11}{'peak RSD':>10}{'worst RSD':>11}{'peak RTF':>10}"
        f"{'peak |u| N':>12}{'gap':>8}"
    )
    lines: list[str] = []
    for front in fronts:
        title = front.name + (f" (knob: {front.knob_name})" if front.knob_name else "")
        lines += ["", title, head, "-" * len(head)]
        for p in front.points:
            s = p.summary
            g = s.get("gap", math.nan)
            mark = "" if p.admissible else "  ✗ " + _why(s)
            lines.append(
                f"{p.label:<26}{s['rms_acc']:>10.4f}{s['peak_acc']:>11.4f}{s['peak_rsd']:>10.3f}"
                f"{s['max_peak_rsd']:>11.3f}{s['peak_rtf']:>10.3f}{s.get('peak_force', math.nan):>12.0f}"
                f"{('-' if not math.isfinite(g) else f'{g:.2f}'):>8}{mark}"
            )
            if front.kind == "oracle" and "solve_seconds" in s:
                lines[-1] += f"  ({s['solve_seconds']:.0f} s)"
        if front.note:
            lines.append(front.note)
    return "\n".join(lines[1:])


def _why(s: Mapping[str, float]) -> str:
    if s.get("failure_rate", 0.0) > 0:
        return f"failed in {s['failure_rate']:.0%} of episodes"
    if s.get("max_peak_rtf", 0.0) >= 1:
        return "tire lifts (RTF >= 1)"
    if s.get("max_peak_rsd", 0.0) >= 1:
        return "travel used up (RSD >= 1)"
    return "not converged"


def write_fronts(
    fronts: Sequence[Front], out_dir: Path, meta: Mapping[str, Any] | None = None, figure: bool = True
) -> list[Path]:
    """Write ``fronts.json`` (every point of every front, with ``meta``) and ``front.png``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "fronts.json"
    doc = {**dict(meta or {}), "fronts": [f.to_dict() for f in fronts]}
    path.write_text(dump_json(doc))  # no value: null
    written = [path]
    if figure:
        written.append(plot_fronts(fronts, out_dir / "front.png", title=str((meta or {}).get("road", ""))))
    return written


def plot_fronts(fronts: Sequence[Front], path: Path, title: str = "", dpi: int = 100) -> Path:
    """RMS body acceleration against peak RSD: a curve per family, the oracle's frontier as the limit, points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    markers = iter("osD^v<>phH*")
    for front in fronts:
        xs = np.array([p.rsd for p in front.points])
        ys = np.array([p.rms for p in front.points])
        ok = np.array([p.admissible for p in front.points], dtype=bool)
        if front.kind == "oracle":
            ax.plot(xs[ok], ys[ok], "k-", lw=2.2, label="oracle (clairvoyant limit)", zorder=5)
            if ok.any():
                ax.fill_between(xs[ok], 0, ys[ok], color="0.85", zorder=0, label="unreachable")
            continue
        if front.kind == "family":
            ax.plot(xs, ys, "-", marker=next(markers), ms=4, lw=1.3, label=front.name)
            ax.plot(xs[~ok], ys[~ok], "x", color="red", ms=8, mew=1.8, zorder=6)
            continue
        for p in front.points:
            ax.plot(p.rsd, p.rms, marker=next(markers), ms=8, ls="none", mfc="none", mew=1.6, label=p.label)
            if not p.admissible:
                ax.plot(p.rsd, p.rms, "x", color="red", ms=10, mew=1.8, zorder=6)
    if any((not p.admissible) and f.kind != "oracle" for f in fronts for p in f.points):
        ax.plot([], [], "x", color="red", ms=8, mew=1.8, ls="none", label="failed / RTF >= 1 / RSD >= 1")
    ax.set_xlabel("peak |RSD| (share of the suspension travel)")
    ax.set_ylabel("RMS body acceleration, m/s²")
    ax.set_ylim(bottom=0)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"Comfort-travel fronts{': ' + title if title else ''}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def _short(value: float) -> str:
    return f"{value:g}"

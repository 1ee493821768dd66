"""The paper's Figures 2-6 from recorded episodes, one PNG each.

* Figure 2: the Kalman estimate against the true state (one policy, four panels);
* Figure 3: body displacement ``z_s`` (and the road);
* Figure 4: body acceleration ``z_s''``;
* Figure 5: relative suspension deflection (RSD);
* Figure 6: relative tire force (RTF);

Figures 3-6 overlay every policy. A policy whose episode ended early (travel used
up or divergence) is drawn up to its end, and the vertical range is set by the
policies that finished, so that a diverging run does not flatten the others.
matplotlib is imported inside :func:`save_figures` (an optional heavy import).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from susp_gym.evaluation import EvaluationResult
from susp_gym.kalman import RELATIVE_STATE_NAMES
from susp_gym.plant import STATE_NAMES, STATE_UNITS

FIGURE_FILES: tuple[str, ...] = (
    "fig2_estimation.png",
    "fig3_body_displacement.png",
    "fig4_body_acceleration.png",
    "fig5_rsd.png",
    "fig6_rtf.png",
)
STATE_LABELS: tuple[str, ...] = ("z_s", "z_s'", "z_u", "z_u'")


def _limits(series: Sequence[np.ndarray], margin: float = 0.08) -> tuple[float, float] | None:
    values = [s[np.isfinite(s)] for s in series if s.size]
    values = [v for v in values if v.size]
    if not values:
        return None
    lo = min(float(v.min()) for v in values)
    hi = max(float(v.max()) for v in values)
    pad = margin * (hi - lo) if hi > lo else 1.0
    return lo - pad, hi + pad


def save_figures(
    results: Sequence[EvaluationResult],
    out_dir: Path,
    estimation_policy: str | None = None,
    dpi: int = 80,
    road_label: str = "paper road",
) -> list[Path]:
    """Draw Figures 2-6 from the first episode of each result and save them as PNG.

    Args:
        results: Evaluated policies (their first episode's trajectory is drawn).
        out_dir: Directory to write into (created if missing).
        estimation_policy: Policy shown in Figure 2; ``"pismc"`` if present, else the first.
        dpi: Resolution of the PNG files.
        road_label: The road, for the titles (``Road.describe()``).

    Returns:
        The paths written, in the order of :data:`FIGURE_FILES`.
    """
    from matplotlib.figure import Figure  # optional heavy import, only when drawing

    if not results:
        raise ValueError("save_figures needs at least one result")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [r.name for r in results]
    if estimation_policy is None:
        estimation_policy = "pismc" if "pismc" in names else names[0]
    if estimation_policy not in names:
        raise ValueError(f"estimation_policy must be one of {names}, got {estimation_policy!r}")
    paths: list[Path] = []

    # Figure 2: estimate against truth.
    traj = results[names.index(estimation_policy)].trajectory
    fig = Figure(figsize=(9, 5.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for i, ax in enumerate(axes.flat):
        ax.plot(traj.time, traj.truth[:, i], lw=1.2, label="true")
        ax.plot(traj.time, traj.estimate[:, i], lw=0.8, ls="--", label="Kalman estimate")
        ax.set_ylabel(f"{STATE_LABELS[i]} ({STATE_UNITS[i]})")
        ax.set_title(f"{(RELATIVE_STATE_NAMES if traj.relative_estimate else STATE_NAMES)[i]}", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Fig. 2: state estimation ({estimation_policy}, {road_label})")
    paths.append(out_dir / FIGURE_FILES[0])
    fig.savefig(paths[-1], dpi=dpi)

    finished = [r for r in results if r.summary.get("failure_rate", 0.0) == 0.0] or list(results)
    panels = (
        ("body displacement z_s (m)", lambda t: t.state[:, 0], "Fig. 3: body displacement"),
        ("body acceleration z_s'' (m/s²)", lambda t: t.body_acc, "Fig. 4: body acceleration"),
        ("RSD (-)", lambda t: t.rsd, "Fig. 5: relative suspension deflection"),
        ("RTF (-)", lambda t: t.rtf, "Fig. 6: relative tire force"),
    )
    for (ylabel, get, title), fname in zip(panels, FIGURE_FILES[1:], strict=True):
        fig = Figure(figsize=(10, 3.6), layout="constrained")
        ax = fig.subplots()
        if fname == FIGURE_FILES[1]:
            ax.plot(traj.time, traj.road, color="0.6", lw=1.0, ls=":", label="road z_r")
        for res in results:
            t = res.trajectory
            label = res.name
            if res.summary.get("failure_rate", 0.0) > 0.0 and len(t.time):
                label += f" (ended at {t.time[-1]:.2f} s)"
            ax.plot(t.time, get(t), lw=0.9, label=label)
        lim = _limits([get(r.trajectory) for r in finished])
        if lim is not None:
            ax.set_ylim(*lim)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{title} ({road_label})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))  # outside: the traces fill the axes
        paths.append(out_dir / fname)
        fig.savefig(paths[-1], dpi=dpi)
    return paths

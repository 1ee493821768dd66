"""The robustness suite: every policy over many parameter draws and roads, relative to passive.

The paper claims its sliding-mode controller is robust to parameter
perturbation and disturbance but never tests it; this makes the claim
measurable for any policy. Episode ``i`` uses seed ``seed + i`` and road
``roads[i % len(roads)]``; with ``randomize`` on, the seed fixes the plant's
parameter draw, the road realisation and the sensor noise. Every policy,
passive included, drives the same ``N`` seeded episodes, so each episode gives
a paired ratio

    ratio = metric(policy) / metric(passive)     (lower is better, 1 = passive)

per metric. For each policy and metric the suite reports the mean and standard
deviation of the ratio, its worst 5 % (CVaR: the mean of the largest
``ceil(0.05 N)`` ratios) and the median; per policy, the failure rate (episodes
ended by divergence or the travel limit). Ratios are taken over the episodes
that both the policy and passive completed, since a shortened episode's
metrics are not comparable: read them next to the failure rate.

Episodes are run through :func:`susp_gym.evaluation.rollout`, the one
evaluation path, and scored by :func:`susp_gym.metrics.episode_metrics`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from susp_gym.envs.config import EnvConfig
from susp_gym.evaluation import Policy, run_episodes
from susp_gym.metrics import episode_metrics
from susp_gym.randomization import relative_deviation

SUITE_METRICS: tuple[str, ...] = ("rms_acc", "peak_acc", "wk_rms_acc", "peak_rsd", "peak_rtf", "rms_rtf")
HEADLINE_METRICS: tuple[str, ...] = ("rms_acc", "peak_rsd", "peak_rtf")
DEFAULT_ROADS: tuple[str, ...] = ("paper", "iso8608-C")
DEFAULT_BATCH = 250  # cars per batched env: a random road keeps 240 kB per car
CVAR_ALPHA = 0.05  # worst 5 % (robustness issue)
REFERENCE = "passive"

PolicyFactory = Callable[[gym.Env], Policy]


@dataclass
class RobustnessResult:
    """Per-episode records and their statistics.

    Attributes:
        config: What was run (episodes, seed, roads, randomisation ranges, env kwargs).
        episodes: One dict per episode: ``seed``, ``road``, ``params`` (relative
            deviation from nominal), and per policy its metrics and ``failed``.
        summary: ``{policy: {"failure_rate", "failures", "completed",
            "relative": {metric: {"mean", "std", "cvar", "median"}},
            "absolute": {metric: {"mean", "std"}},
            "sensitivity": {metric: {parameter: correlation of the ratio with its deviation}}}}``.
        by_road: The same statistics per road, ``{road: summary}``.
    """

    config: dict[str, Any]
    episodes: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, dict[str, Any]] = field(default_factory=dict)
    by_road: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON-safe dict (non-finite numbers become ``None``)."""
        return _json_safe(
            {"config": self.config, "summary": self.summary, "by_road": self.by_road, "episodes": self.episodes}
        )

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RobustnessResult:
        """Rebuild from :meth:`to_json` output (``None`` stays ``None``)."""
        return cls(
            config=dict(data["config"]),
            episodes=list(data["episodes"]),
            summary=dict(data["summary"]),
            by_road=dict(data.get("by_road", {})),
        )


def cvar(values: np.ndarray, alpha: float = CVAR_ALPHA) -> float:
    """Mean of the worst (largest) ``ceil(alpha n)`` values; NaN for an empty array."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan")
    k = max(1, math.ceil(alpha * values.size - 1e-9))
    return float(np.mean(np.sort(values)[-k:]))


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        nan = float("nan")
        return {"mean": nan, "std": nan, "cvar": nan, "median": nan}
    return {
        "mean": float(np.mean(values)),
        "std": float(np.std(values, ddof=1)) if values.size > 1 else 0.0,
        "cvar": cvar(values),
        "median": float(np.median(values)),
    }


def _sensitivity(episodes: Sequence[Mapping[str, Any]], ratio: np.ndarray) -> dict[str, float]:
    """Pearson correlation of the ratio with each drawn parameter's deviation (randomised ones only)."""
    out: dict[str, float] = {}
    if len(episodes) < 3 or "params" not in episodes[0] or not np.all(np.isfinite(ratio)) or np.std(ratio) == 0:
        return out
    for name in episodes[0]["params"]:
        dev = np.array([float(ep["params"][name]) for ep in episodes])
        if np.std(dev) > 0:
            out[name] = float(np.corrcoef(dev, ratio)[0, 1])
    return out


def summarize(
    episodes: Sequence[Mapping[str, Any]], policies: Sequence[str], metrics: Sequence[str] = SUITE_METRICS
) -> dict[str, dict[str, Any]]:
    """Statistics of the paired ratios to passive (see the module docstring)."""
    ref_ok = np.array([not ep[REFERENCE]["failed"] for ep in episodes], dtype=bool)
    out: dict[str, dict[str, Any]] = {}
    for name in policies:
        failed = np.array([bool(ep[name]["failed"]) for ep in episodes])
        both = ref_ok & ~failed
        row: dict[str, Any] = {
            "failure_rate": float(failed.mean()),
            "failures": int(failed.sum()),
            "completed": int(both.sum()),
            "relative": {},
            "absolute": {},
            "sensitivity": {},
        }
        for m in metrics:
            val = np.array([float(ep[name][m]) for ep in episodes])
            ref = np.array([float(ep[REFERENCE][m]) for ep in episodes])
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = val[both] / ref[both]
            row["relative"][m] = _stats(ratio[np.isfinite(ratio)])
            row["sensitivity"][m] = _sensitivity([ep for ep, ok in zip(episodes, both, strict=True) if ok], ratio)
            done = val[~failed]
            row["absolute"][m] = {
                "mean": float(np.mean(done)) if done.size else float("nan"),
                "std": float(np.std(done, ddof=1)) if done.size > 1 else 0.0,
            }
        out[name] = row
    return out


def check_suite_options(
    roads: Sequence[Any], env_kwargs: Mapping[str, Any] | None, randomize: Any = True
) -> dict[str, Any]:
    """Check the suite's roads and env options as the env will (before any episode runs); returns the options.

    Raises:
        ValueError: no road, a reserved key in ``env_kwargs``, or an option the env refuses (its message).
    """
    if not roads:
        raise ValueError("roads must name at least one road")
    kwargs = dict(env_kwargs or {})
    for reserved in ("road", "randomize"):
        if reserved in kwargs:
            raise ValueError(f"env_kwargs must not set {reserved!r}: the suite sets it (use its own argument)")
    for road in roads:
        EnvConfig.from_kwargs({"road": road, "randomize": randomize, **kwargs})
    return kwargs


def run_suite(
    policies: Mapping[str, PolicyFactory],
    episodes: int = 100,
    seed: int = 0,
    roads: Sequence[Any] = DEFAULT_ROADS,
    randomize: Any = True,
    env_kwargs: Mapping[str, Any] | None = None,
    env_id: str = "QuarterCarActive-v0",
    progress: Callable[[int], None] | None = None,
    batch_size: int | None = DEFAULT_BATCH,
    policy_env_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
) -> RobustnessResult:
    """Run every policy on the same ``episodes`` seeded draws and roads.

    Args:
        policies: Name to factory ``env -> policy`` (as in :func:`susp_gym.evaluation.evaluate`).
            Must include ``"passive"``, the reference.
        episodes: Number of episodes, >= 1 (one parameter draw, road realisation and noise each).
        seed: Seed of episode 0; episode ``i`` uses ``seed + i``.
        roads: Road names (or ``Road`` objects) cycled over the episodes.
        randomize: The env's ``randomize`` option (``True``: the default ranges).
        env_kwargs: Further ``gym.make`` options shared by all runs.
        env_id: Registered env id.
        progress: Called with the number of policy-episodes just finished.
        batch_size: Cars per batched env (the env's ``vector_entry_point``), which gives the
            same episodes as the single env, faster; ``None`` runs the single env episode by episode.
        policy_env_kwargs: Options added to one policy's env (what its observation needs: a road
            preview, another filter); the draws, roads and noise stay the same.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    kwargs = check_suite_options(roads, env_kwargs, randomize)
    extra = {n: dict(v) for n, v in (policy_env_kwargs or {}).items() if v}
    for added in extra.values():
        check_suite_options(roads, {**kwargs, **added}, randomize)
    if REFERENCE not in policies:
        raise ValueError(f"policies must include {REFERENCE!r}, the reference; got {sorted(policies)}")
    names = [REFERENCE, *(n for n in policies if n != REFERENCE)]
    records: list[dict[str, Any]] = [
        {"seed": seed + i, "road": _road_label(roads[i % len(roads)])} for i in range(episodes)
    ]
    ranges = None
    used_vector = False
    seconds = dict.fromkeys(names, 0.0)
    for j, road in enumerate(roads):
        index = list(range(j, episodes, len(roads)))
        if not index:
            continue
        env_kwargs_j = {"road": road, "randomize": randomize, **kwargs}
        cfg = EnvConfig.from_kwargs(dict(env_kwargs_j))
        ranges = cfg.param_ranges
        used_vector |= batch_size is not None and len(index) > 1 and gym.spec(env_id).vector_entry_point is not None
        for name in names:
            t0 = time.perf_counter()
            run_kwargs = {**env_kwargs_j, **extra.get(name, {})}
            trajs = run_episodes(policies[name], [seed + i for i in index], run_kwargs, env_id, progress, batch_size)
            for i, traj in zip(index, trajs, strict=True):
                m = episode_metrics(traj)
                rec = records[i]
                rec[name] = {k: m[k] for k in SUITE_METRICS}
                rec[name]["failed"] = bool(m["failed"])
                rec[name]["diverged"] = bool(traj.extra.get("diverged", False))
                if name == REFERENCE and traj.extra.get("params") is not None:
                    rec["params"] = relative_deviation(traj.extra["params"], cfg.nominal_params)
            seconds[name] += time.perf_counter() - t0
    config = {
        "suite": "robustness",
        "episodes": episodes,
        "seed": seed,
        "roads": [_road_label(r) for r in roads],
        "randomize": _ranges_label(ranges),
        "batched": used_vector,
        "env_kwargs": {
            k: repr(v) if not isinstance(v, (int, float, str, bool, list)) else v for k, v in kwargs.items()
        },
        "policy_env_kwargs": extra,
        "metrics": list(SUITE_METRICS),
        "cvar_alpha": CVAR_ALPHA,
        "reference": REFERENCE,
        "policies": names,
        "policy_seconds": {n: round(t, 2) for n, t in seconds.items()},
    }
    by_road = {}
    for label in dict.fromkeys(rec["road"] for rec in records):
        by_road[label] = summarize([rec for rec in records if rec["road"] == label], names)
    return RobustnessResult(config=config, episodes=records, summary=summarize(records, names), by_road=by_road)


def _road_label(road: Any) -> str:
    return road if isinstance(road, str) else getattr(road, "name", type(road).__name__)


def _ranges_label(ranges: Mapping[str, tuple[float, float]] | None) -> dict[str, list[float]] | None:
    return None if ranges is None else {k: [float(lo), float(hi)] for k, (lo, hi) in ranges.items()}


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _rows(summary: Mapping[str, Mapping[str, Any]], metrics: Sequence[str]) -> list[str]:
    lines = []
    for name, row in summary.items():
        cells = ""
        for m in metrics:
            s = row["relative"][m]
            if not row["completed"] or s["mean"] is None:  # every episode failed: no ratio to report
                cells += f"{'-':>12} {'':<7}{'-':>8}"
            else:
                cells += f"{s['mean']:>12.3f}±{s['std']:<7.3f}{s['cvar']:>8.3f}"
        lines.append(f"{name:<16}{cells}{row['failure_rate']:>7.1%}")
    return lines


def format_table(result: RobustnessResult, metrics: Sequence[str] = HEADLINE_METRICS) -> str:
    """The suite's table: per policy and metric, ratio to passive ``mean±std`` and CVaR 5 %, and the failure rate.

    All episodes first, then one block per road.
    """
    cfg = result.config
    head = f"{'policy':<16}" + "".join(f"{m + ' mean±std':>20}{'CVaR5%':>8}" for m in metrics) + f"{'fail':>7}"
    lines = [
        f"robustness: {cfg['episodes']} episodes, seed {cfg['seed']}, roads {cfg['roads']}, "
        f"randomize {cfg['randomize']}",
        "ratios to passive on the same parameter draw, road and noise (1 = passive, lower is better);",
        "CVaR5% = mean of the worst 5 % of episodes; ratios over episodes both completed",
        "",
        f"all roads ({cfg['episodes']} episodes)",
        head,
        "-" * len(head),
        *_rows(result.summary, metrics),
    ]
    ref = result.summary.get(REFERENCE)
    if ref is not None:
        absolute = ", ".join(f"{m} {ref['absolute'][m]['mean']:.4g}±{ref['absolute'][m]['std']:.2g}" for m in metrics)
        lines.append(f"passive, absolute: {absolute}")
    if len(result.by_road) > 1:
        for road, summary in result.by_road.items():
            n = sum(1 for ep in result.episodes if ep["road"] == road)
            lines += ["", f"road {road} ({n} episodes)", head, "-" * len(head), *_rows(summary, metrics)]
    return "\n".join(lines)


def plot(result: RobustnessResult, path: str | Path, metrics: Sequence[str] = HEADLINE_METRICS) -> Path:
    """Box plot per policy of the ratio to passive, one panel per metric; returns the written path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in result.config["policies"] if n != REFERENCE]
    roads = list(dict.fromkeys(ep["road"] for ep in result.episodes))
    width = 0.8 / len(roads)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.6 * len(metrics), 4.0), squeeze=False)
    for ax, m in zip(axes[0], metrics, strict=True):
        # One box per policy and road: the roads differ too much to share a box.
        for r, road in enumerate(roads):
            data = []
            for name in names:
                vals = [
                    ep[name][m] / ep[REFERENCE][m]
                    for ep in result.episodes
                    if ep["road"] == road
                    and not ep[name]["failed"]
                    and not ep[REFERENCE]["failed"]
                    and ep[REFERENCE][m]
                ]
                data.append(vals if vals else [np.nan])
            pos = np.arange(1, len(names) + 1) + (r - (len(roads) - 1) / 2) * width
            box = ax.boxplot(
                data,
                positions=pos,
                widths=0.9 * width,
                whis=(5, 95),
                patch_artist=True,
                flierprops={"markersize": 1.5},
                medianprops={"color": "k"},
            )
            for patch in box["boxes"]:
                patch.set_facecolor(colors[r % len(colors)])
                patch.set_alpha(0.6)
            ax.plot([], [], "s", color=colors[r % len(colors)], alpha=0.6, label=road)
        # A box hides how many episodes it lost: the failure rate goes under the name.
        labels = [f"{n}\nfail {result.summary[n]['failure_rate']:.0%}" for n in names]
        ax.set_xticks(range(1, len(names) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.axhline(1.0, color="0.4", lw=0.8, ls="--")
        ax.set_title(f"{m} / passive")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="best")
    fig.suptitle(
        f"Robustness: {result.config['episodes']} episodes, roads {', '.join(result.config['roads'])} "
        "(whiskers 5-95 %)",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write(result: RobustnessResult, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``robustness.json`` and ``robustness.png`` into ``out_dir``."""
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "robustness.json"
    json_path.write_text(json.dumps(result.to_json(), indent=1, allow_nan=False))
    png = plot(result, out / "robustness.png")
    return json_path, png


def run_cli(
    policies: Mapping[str, PolicyFactory],
    episodes: int,
    seed: int,
    roads: Sequence[str],
    env_kwargs: Mapping[str, Any] | None,
    out_dir: str | Path,
    progress: bool = True,
    policy_env_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
) -> RobustnessResult:
    """What ``python evaluate.py --suite robustness`` does: run, print the table, write json and plot."""
    from tqdm import tqdm

    names = list(policies)
    start = time.perf_counter()
    # Progress also when stderr is a log file or a pipe (a long suite in the background), a line every 30 s there.
    interactive = sys.stderr.isatty()
    with tqdm(
        total=episodes * len(names),
        desc="robustness",
        unit="episode",
        leave=not interactive,  # in a log, the last line says how far it got
        disable=not progress,
        mininterval=0.1 if interactive else 30.0,
    ) as bar:
        result = run_suite(
            policies,
            episodes=episodes,
            seed=seed,
            roads=roads,
            env_kwargs=env_kwargs,
            progress=bar.update,
            policy_env_kwargs=policy_env_kwargs,
        )
    result.config["wall_seconds"] = round(time.perf_counter() - start, 1)
    print(format_table(result))
    json_path, png = write(result, out_dir)
    print(f"\n{episodes} episodes x {len(names)} policies in {result.config['wall_seconds']} s")
    print("seconds per policy: " + ", ".join(f"{n} {t:.1f}" for n, t in result.config["policy_seconds"].items()))
    print(f"wrote {json_path} and {png}")
    return result

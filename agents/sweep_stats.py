"""Statistics of a sweep over seeds: ``sweep.json``, the printed table and ``learning_curves.png``.

For each configuration, over its seeds, each held-out metric of the selected
models gets its mean, its interquartile mean (IQM) with a 95 % bootstrap
confidence interval (the IQM is ``rliable``'s), and its worst seed. A seed *fails* when its
trial errored or its selected model left the limits on a held-out episode
(:func:`susp_gym.metrics.within_limits`). ``docs/SWEEPS.md`` says how to read them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

# Held-out metrics summarised over seeds; lower is better for every one, so the worst seed is the largest.
METRICS = ("rms_acc", "peak_acc", "peak_rsd", "max_peak_rsd", "peak_rtf", "max_peak_rtf", "wk_rms_acc", "failure_rate")


def interval_estimates(values: np.ndarray, reps: int, seed: int = 0) -> dict[str, Any]:
    """IQM and mean of per-seed values with 95 % percentile-bootstrap CIs over the seeds, reproducible from ``seed``.

    The IQM is rliable's ``aggregate_iqm``, the 25 % trimmed mean. The resampling is done here with a seeded
    generator because rliable's ``StratifiedBootstrap`` draws its indices from numpy's global random state
    whatever ``random_state`` it is given, so its intervals changed from one process to the next. With one
    task the stratified bootstrap is this one: ``reps`` resamples of the seeds with replacement, and the 2.5
    and 97.5 percentiles of each statistic over them.
    """
    from rliable import metrics as rm
    from scipy.stats import trim_mean

    scores = np.asarray(values, dtype=float).ravel()
    boot = scores[np.random.default_rng(seed).integers(0, scores.size, size=(reps, scores.size))]
    iqm = trim_mean(boot, 0.25, axis=1)  # aggregate_iqm of each resample
    mean = boot.mean(axis=1)
    lo, hi = 2.5, 97.5
    return {
        "iqm": float(rm.aggregate_iqm(scores)),
        "iqm_ci95": [float(np.percentile(iqm, lo)), float(np.percentile(iqm, hi))],
        "mean": float(scores.mean()),
        "mean_ci95": [float(np.percentile(mean, lo)), float(np.percentile(mean, hi))],
    }


UNFINISHED = "not finished (continue the sweep with --resume)"


def seed_failed(result: dict[str, Any] | None) -> bool:
    """A trial that errored, or whose selected model left the limits on a held-out episode.

    A trial without a result has not finished (an interrupted sweep): it is unfinished, not failed.
    """
    if result is None:
        return False
    return result.get("status") != "done" or not result["heldout"]["within_limits"]


def config_statistics(
    trials: list[dict[str, Any]], results: dict[str, dict[str, Any]], reps: int
) -> list[dict[str, Any]]:
    """One entry per configuration: its settings, per-seed values and the statistics of each metric over seeds."""
    configs: dict[str, list[dict[str, Any]]] = {}
    for trial in trials:
        configs.setdefault(trial["config_id"], []).append(trial)
    out = []
    for config_id, members in configs.items():
        first = members[0]
        done = [t for t in members if results.get(t["trial_id"], {}).get("status") == "done"]
        entry: dict[str, Any] = {
            "config_id": config_id,
            "label": first["label"],
            "algo": first["algo"],
            "hyperparams": first["hyperparams"],
            "env_kwargs": first["env_kwargs"],
            "seeds": [t["seed"] for t in members],
            "seeds_done": [t["seed"] for t in done],
            "failed_seeds": [t["seed"] for t in members if seed_failed(results.get(t["trial_id"]))],
            "unfinished_seeds": [t["seed"] for t in members if t["trial_id"] not in results],
            "errors": {
                t["trial_id"]: results.get(t["trial_id"], {}).get("error", UNFINISHED)
                for t in members
                if results.get(t["trial_id"], {}).get("status") != "done"
            },
            "metrics": {},
        }
        finished = len(members) - len(entry["unfinished_seeds"])
        entry["failure_rate"] = len(entry["failed_seeds"]) / finished if finished else float("nan")
        for key in METRICS:
            per_seed = {t["seed"]: results[t["trial_id"]]["heldout"].get(key) for t in done}
            vals = np.array([v for v in per_seed.values() if v is not None], dtype=float)
            if vals.size == 0:
                continue
            worst_seed = max((s for s, v in per_seed.items() if v is not None), key=lambda s: per_seed[s])
            entry["metrics"][key] = {
                **interval_estimates(vals, reps),
                "worst": float(per_seed[worst_seed]),
                "worst_seed": worst_seed,
                "per_seed": per_seed,
            }
        steps = [results[t["trial_id"]]["steps_per_s"] for t in done]
        entry["steps_per_s"] = float(np.mean(steps)) if steps else None
        out.append(entry)
    return out


def front_points(
    trials: list[dict[str, Any]], results: dict[str, dict[str, Any]], configs: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """Points for a comfort-travel front (RMS body acceleration against peak RSD): each seed, and each config's IQM."""
    points = []
    for trial in trials:
        res = results.get(trial["trial_id"])
        if res is None or res.get("status") != "done":
            continue
        h = res["heldout"]
        points.append(
            {
                "config_id": trial["config_id"],
                "label": trial["label"],
                "seed": trial["seed"],
                **{k: h[k] for k in ("rms_acc", "peak_rsd", "max_peak_rsd", "peak_rtf", "max_peak_rtf")},
                "failed": seed_failed(res),
            }
        )
    for cfg in configs:
        m = cfg["metrics"]
        if "rms_acc" in m:
            points.append(
                {
                    "config_id": cfg["config_id"],
                    "label": cfg["label"],
                    "seed": None,  # the configuration's IQM over its seeds
                    **{k: m[k]["iqm"] for k in ("rms_acc", "peak_rsd", "max_peak_rsd", "peak_rtf", "max_peak_rtf")},
                    "rms_acc_ci95": m["rms_acc"]["iqm_ci95"],
                    "failed": cfg["failure_rate"] > 0,
                }
            )
    return points


def read_evaluations(run_dir: Path) -> dict[int, dict[str, Any]]:
    """A run's ``evaluations.jsonl`` by timestep; a row repeated after a resume from an earlier checkpoint wins."""
    path = run_dir / "evaluations.jsonl"
    if not path.is_file():
        return {}
    rows = (json.loads(line) for line in path.read_text().splitlines() if line.strip())
    return {int(r["timesteps"]): r for r in rows}


def learning_curves(
    sweep_dir: Path, trials: list[dict[str, Any]], reps: int, keys: tuple[str, ...] = ("rms_acc", "max_peak_rsd")
) -> dict[str, dict[str, Any]]:
    """Per configuration and key: the IQM and its 95 % CI over seeds at each evaluation all its seeds reached."""
    by_config: dict[str, list[dict[int, dict[str, Any]]]] = {}
    labels: dict[str, str] = {}
    for trial in trials:
        evals = read_evaluations(sweep_dir / "runs" / trial["trial_id"])
        labels[trial["config_id"]] = trial["label"]
        if evals:
            by_config.setdefault(trial["config_id"], []).append(evals)
    curves: dict[str, dict[str, Any]] = {}
    for config_id, runs in by_config.items():
        steps = sorted(set.intersection(*(set(r) for r in runs)))
        curve: dict[str, Any] = {"label": labels[config_id], "timesteps": steps, "seeds": len(runs)}
        for key in keys:
            est = [interval_estimates(np.array([r[t][key] for r in runs]), reps) for t in steps]
            curve[key] = {"iqm": [e["iqm"] for e in est], "ci95": [e["iqm_ci95"] for e in est]}
        curves[config_id] = curve
    return curves


def plot_learning_curves(curves: dict[str, dict[str, Any]], path: Path) -> Path:
    """Learning curves with their CI bands, one line per configuration: RMS body acceleration and peak |RSD|."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for curve in curves.values():
        for ax, key in zip(axes, ("rms_acc", "max_peak_rsd"), strict=True):
            x = np.array(curve["timesteps"])
            iqm = np.array(curve[key]["iqm"])
            ci = np.array(curve[key]["ci95"]).reshape(-1, 2)
            (line,) = ax.plot(x, iqm, marker=".", label=f"{curve['label']} ({curve['seeds']} seeds)")
            ax.fill_between(x, ci[:, 0], ci[:, 1], color=line.get_color(), alpha=0.2)
    axes[0].set_ylabel("RMS body acceleration (m/s$^2$), IQM")
    axes[1].set_ylabel("largest peak |RSD| over the episodes, IQM")
    axes[1].axhline(1.0, color="k", lw=0.8, ls="--")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("train.py's periodic evaluations (its selection seeds) over seeds: IQM and 95 % bootstrap CI")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def format_table(configs: list[dict[str, Any]]) -> str:
    """The printed table: per configuration, IQM [95 % CI], mean and worst seed of the main held-out metrics."""

    def cell(m: dict[str, Any] | None) -> tuple[str, str, str]:
        if m is None:
            return "-", "-", "-"
        lo, hi = m["iqm_ci95"]
        return f"{m['iqm']:.4f} [{lo:.4f}, {hi:.4f}]", f"{m['mean']:.4f}", f"{m['worst']:.4f} (s{m['worst_seed']})"

    head = (
        f"{'configuration':<34}{'seeds':>6}{'failed':>7}  {'rms_acc IQM [95% CI]':<26}{'mean':>8}"
        f"  {'worst':<16}{'peak_rsd IQM':>13}  {'worst':<16}{'peak_rtf worst':>15}"
    )
    lines = [head, "-" * len(head)]
    for cfg in configs:
        m = cfg["metrics"]
        rms = cell(m.get("rms_acc"))
        rsd = cell(m.get("max_peak_rsd"))
        rtf = cell(m.get("max_peak_rtf"))
        n = len(cfg["seeds"])
        lines.append(
            f"{cfg['label'][:33]:<34}{len(cfg['seeds_done']):>3}/{n:<2}{len(cfg['failed_seeds']):>4}/{n:<2}  "
            f"{rms[0]:<26}{rms[1]:>8}  {rms[2]:<16}{rsd[0].split(' ')[0]:>13}  {rsd[2]:<16}{rtf[2].split(' ')[0]:>15}"
        )
    lines.append(
        "IQM: interquartile mean over seeds of the selected models' held-out means; CI: 95 % stratified bootstrap "
        "(rliable); worst: the largest (every metric is lower-is-better); failed: seeds that errored or left the "
        "limits (|RSD|, |RTF| < 1, no early end) on a held-out episode; peak_rsd/peak_rtf: the largest over episodes."
    )
    return "\n".join(lines)


def write_statistics(
    sweep_dir: Path,
    trials: list[dict[str, Any]],
    results: dict[str, dict[str, Any]],
    reps: int = 2000,
    timing: dict[str, float] | None = None,
) -> dict[str, Any]:
    """Write ``sweep.json`` and ``learning_curves.png`` into the sweep directory; returns what was written.

    Args:
        sweep_dir: The sweep directory.
        trials: The sweep's trials (``spec.json``).
        results: ``trials/<id>/result.json`` by trial id (missing: not run).
        reps: Bootstrap resamples of each confidence interval.
        timing: This session's Ray timings (start-up, Tune), kept per session in ``sweep.json``.
    """
    configs = config_statistics(trials, results, reps)
    curves = learning_curves(sweep_dir, trials, min(reps, 500))
    path = sweep_dir / "sweep.json"
    sessions = json.loads(path.read_text()).get("sessions", []) if path.is_file() else []
    if timing:
        sessions.append(timing)
    stats: dict[str, Any] = {
        "configs": configs,
        "trials": [
            {
                "trial_id": t["trial_id"],
                "config_id": t["config_id"],
                "seed": t["seed"],
                "run_dir": str(Path("runs") / t["trial_id"]),
                **{
                    k: v
                    for k, v in results.get(t["trial_id"], {"status": "not run"}).items()
                    if k not in ("trial_id", "sessions")
                },
            }
            for t in trials
        ],
        "front_points": front_points(trials, results, configs),
        "learning_curves": curves,
        "sessions": sessions,
        "table": format_table(configs),
    }
    path.write_text(json.dumps(stats, indent=2))
    plot_learning_curves(curves, sweep_dir / "learning_curves.png")
    return stats

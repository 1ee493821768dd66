"""Held-out scoreboard of trained agents: the roads they never saw, against passive and the classical fronts.

    python benchmarks/heldout.py runs/a/best_model.zip runs/b/best_model.zip ...   # one model per training seed
    python benchmarks/heldout.py --sweep sweeps/res-ppo                            # every trial of a sweep
    python benchmarks/heldout.py sac ppo --episodes 20 --out heldout.json          # shipped agents by name
    python benchmarks/heldout.py --sweep sweeps/ppo-preview --preview-seconds 0.5  # agents that see the road ahead
    python benchmarks/heldout.py runs/c/best_model.zip --reference heldout.json    # its classical rows, not re-scored
    python benchmarks/heldout.py --sweep sweeps/a --road '{"road": "iso8608-B", "speed": 30}'  # other roads

Scoring, as in docs/RL.md's held-out protocol (no training or selection seed is
used here):

* the paper road, noise seeds ``0 .. episodes - 1``;
* ISO 8608 class C at 20 m/s, road seeds ``0 .. episodes - 1`` (a new
  realisation per seed);
* or, with ``--road`` (repeatable), the roads given as env kwargs instead, on
  the same seeds.

On each road the script scores passive and the classical families without
preview (``lqr``, ``dlqr`` and ``mpc`` over their knob values, the same evaluation path
and seeds) and compares every model with the lowest of the fronts at the
model's own mean peak RSD: the lower envelope of all their points, interpolated
(:func:`envelope_rms`). Outside the
fronts' range of peak RSD the nearest end point is used, and the table says so:
left of it the ratio is an upper bound (the front only rises to the left),
right of it a lower bound. With ``--preview-seconds S`` every road gives the
S-second road preview (``preview_seconds``), which agents trained with it
need; the fronts stay those without preview (the classical laws ignore it), and
``mpc-preview`` with the same preview is scored beside them as the classical
law that uses it. A model trained with ``filter="road_free"`` is scored with
that filter, and ``--agent-env-kwargs`` adds further env options to the models'
episodes only; the passive, classical and front rows keep the protocol's env,
so the models are still compared with the protocol's fronts. Each row also counts
the episodes whose tire lifted (peak |RTF| >= 1, eq. 24 of the paper: both
signs count, +1 unloads the wheel and -1 doubles its load). A row whose
episodes ended early is marked ``(!)``: its means include those episodes,
whose figures a diverged state makes meaningless. Over the models (one per
training seed) it prints the IQM of each figure with a 95 % bootstrap CI
(``agents.sweep_stats.interval_estimates``) and the worst model (over the
``--sweep`` trials when a sweep is given, the others being reference rows).
The robustness suite is a separate command (docs/RL.md):
``python evaluate.py --suite robustness --policy passive,dlqr,mpc,MODEL --episodes 1000``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ROADS: dict[str, dict[str, Any]] = {"paper": {}, "iso8608-C 20 m/s": {"road": "iso8608-C", "speed": 20.0}}
FAMILIES = ("lqr", "dlqr", "mpc")  # the classical families without preview with the lowest fronts (docs/FRONTS.md)


def envelope_rms(points: list[tuple[float, float]], rsd: float) -> tuple[float, str]:
    """RMS of the lower envelope of ``(peak_rsd, rms_acc)`` points at ``rsd``, and where it was read (``<``, ``>``).

    The envelope (:func:`susp_gym.fronts.lower_envelope`) joined by straight lines.
    Every point counts, admissible or not: on
    ISO C at 20 m/s every classical member lifts the tire on some road seed (peak
    RTF >= 1), and the comparison is at equal travel; the tire is reported beside
    it. Outside the points' range the nearest end point is used.
    """
    from susp_gym.fronts import lower_envelope

    env = lower_envelope(points)
    if rsd < env[0][0]:
        return env[0][1], "<"
    if rsd > env[-1][0]:
        return env[-1][1], ">"
    return float(np.interp(rsd, [x for x, _ in env], [y for _, y in env])), ""


def model_env_kwargs(agent: Any, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """A model's env on a road: the road's (``env_kwargs``), with the filter the model was trained on first."""
    spec = getattr(agent, "memory", None)
    own = {"filter": spec.filter} if spec is not None else {}
    return {**own, **env_kwargs}  # the preview is the road's (--preview-seconds)


def load_models(models: dict[str, str], envs: list[dict[str, Any]]) -> dict[str, Any]:
    """Each model loaded once, checked before any episode runs: ``ValueError`` if it cannot drive one of the envs."""
    import gymnasium as gym

    from agents import load_agent

    agents = {}
    for label, path in models.items():
        agent = agents[label] = load_agent(path)
        for env_kwargs in envs:
            agent.with_env(gym.make("QuarterCarActive-v0", **model_env_kwargs(agent, env_kwargs)))  # checks it
    return agents


def score_model(name: str, agent: Any, env_kwargs: dict[str, Any], episodes: int) -> dict[str, Any]:
    """One model on one road: the table row's figures (means, worst peaks, failures)."""
    from susp_gym.evaluation import evaluate

    res = evaluate(name, agent.with_env, env_kwargs=model_env_kwargs(agent, env_kwargs), episodes=episodes, seed=0)
    return summary_of(res)


def summary_of(res: Any) -> dict[str, Any]:
    """The table row of an evaluation: means, the largest peaks over its episodes, the episodes that ended early."""
    from susp_gym.metrics import tire_lifted

    s = res.summary
    return {
        "rms_acc": s["rms_acc"],
        "peak_acc": s["peak_acc"],
        "max_peak_acc": s["max_peak_acc"],
        "peak_rsd": s["peak_rsd"],
        "max_peak_rsd": s["max_peak_rsd"],
        "peak_rtf": s["peak_rtf"],
        "max_peak_rtf": s["max_peak_rtf"],
        "tire_lifted": tire_lifted(res.episodes),
        "rms_force_rate": s["rms_force_rate"],
        "failures": sum(bool(r["failed"]) for r in res.episodes),
    }


def _opt(row: dict[str, Any], key: str, fmt: str) -> str:
    """A figure of a row: "?" for a key that a reference run from before it was added does not hold, "-" for null."""
    if key not in row:
        return "?"
    return "-" if row[key] is None else format(row[key], fmt)  # None: not finite when written


def road_label(env_kwargs: dict[str, Any]) -> str:
    """A scoring road's name in the tables and the JSON: the road, its speed and any other option."""
    label = str(env_kwargs.get("road", "paper"))
    if "speed" in env_kwargs:
        label += f" {env_kwargs['speed']:g} m/s"
    rest = {k: v for k, v in env_kwargs.items() if k not in ("road", "speed")}
    return f"{label} {json.dumps(rest, sort_keys=True)}" if rest else label


def env_kwargs_option(option: str, text: str, example: str, forbidden: dict[str, str]) -> dict[str, Any]:
    """One JSON env-kwargs option, checked by the env; a key of ``forbidden`` raises with its reason."""
    from susp_gym.cli.train import check_env_kwargs
    from susp_gym.validation import parse_json_object

    kwargs = parse_json_object(option, text, example)
    for key, why in forbidden.items():
        if key in kwargs:
            raise ValueError(f"{option} must not set {key!r}: {why}")
    check_env_kwargs(option, kwargs)
    return kwargs


def parse_roads(texts: list[str] | None) -> dict[str, dict[str, Any]]:
    """The ``--road`` options (JSON env kwargs, checked by the env), or the protocol's two roads."""
    if not texts:
        return ROADS
    why = "give the preview with --preview-seconds, which every road then has"
    roads = {}
    for text in texts:
        kwargs = env_kwargs_option("--road", text, '{"road": "iso8608-B", "speed": 30}', {"preview_seconds": why})
        roads[road_label(kwargs)] = kwargs
    return roads


def parse_agent_env_kwargs(text: str | None) -> dict[str, Any]:
    """``--agent-env-kwargs``: what the models' env adds to each road (not the road, its speed or the preview)."""
    if text is None:
        return {}
    why = "the roads and the preview are the protocol's"
    forbidden = dict.fromkeys(("road", "speed", "road_options", "preview_seconds"), why)
    return env_kwargs_option("--agent-env-kwargs", text, '{"filter": "road_free"}', forbidden)


def read_reference(
    path: Path, episodes: int, preview_seconds: float, roads: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    """The reference rows of an earlier run (JSON only), checked to be for the same seeds, preview and roads."""
    try:
        earlier = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"--reference {path}: not a readable heldout.py JSON ({exc})") from exc
    if not isinstance(earlier, dict) or not isinstance(earlier.get("roads"), dict):
        raise SystemExit(f"--reference {path}: not a heldout.py --out JSON (no 'roads')")
    got = (earlier.get("episodes"), earlier.get("preview_seconds"))
    if got != (episodes, preview_seconds):
        raise SystemExit(
            f"--reference {path} was scored with episodes {got[0]}, preview_seconds {got[1]}; this run asks for "
            f"episodes {episodes}, preview_seconds {preview_seconds}: give the same, or no --reference"
        )
    missing = [r for r in roads if r not in earlier["roads"]]
    if missing:
        raise SystemExit(f"--reference {path} has no rows for road(s) {missing}")
    return earlier


def selected_at(run: Path) -> int | None:
    """Steps of the checkpoint a trial's ``best_model.zip`` holds (train.py's rule, ``selection_key``); None unknown."""
    from susp_gym.cli.train import read_evaluations
    from susp_gym.metrics import best_checkpoint

    return best_checkpoint(read_evaluations(run / "evaluations.jsonl"))


def models_of(args: argparse.Namespace) -> tuple[dict[str, str], list[str]]:
    """Label -> model path (or shipped name), from the arguments and ``--sweep``'s trials; the trials' labels."""
    from agents.agent import model_label

    models = {model_label(m) if m.endswith(".zip") else m: m for m in args.models}
    trials = []
    if args.sweep is not None:
        for run in sorted((args.sweep / "runs").glob("*")):
            if (run / "best_model.zip").is_file():
                models[run.name] = str(run / "best_model.zip")
                trials.append(run.name)
    if not models:
        raise SystemExit("give model paths, shipped agent names or --sweep SWEEP_DIR")
    return models, trials


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="*", help="model files (.zip) or shipped agent names")
    parser.add_argument("--sweep", type=Path, default=None, help="a sweep directory: every trial's best model")
    parser.add_argument("--episodes", type=int, default=20, help="scoring seeds per road (0 .. N-1)")
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    parser.add_argument(
        "--preview-seconds", type=float, default=0.0, help="the road preview every road gives, s (default 0: none)"
    )
    parser.add_argument(
        "--road",
        action="append",
        default=None,
        metavar="JSON",
        help="a scoring road as env kwargs, repeatable (default: the paper road and ISO 8608 C at 20 m/s)",
    )
    parser.add_argument(
        "--agent-env-kwargs",
        default=None,
        metavar="JSON",
        help="env kwargs for the models' episodes only, e.g. '{\"sensor_std\": [0.004, 0.04]}' (a model already "
        "gets the filter it was trained on); the passive, classical and front rows keep the protocol's env",
    )
    parser.add_argument(
        "--reference",
        type=Path,
        default=None,
        help="an earlier --out JSON with the same --episodes and --preview-seconds: reuse its passive, classical "
        "and front rows instead of scoring them again (about 2 min)",
    )
    args = parser.parse_args(argv)
    if args.episodes < 5:
        parser.error(f"--episodes must be >= 5, got {args.episodes}")
    if not 0 <= args.preview_seconds <= 2:
        parser.error(f"--preview-seconds must be in [0, 2] s, got {args.preview_seconds:g}")
    preview = {"preview_seconds": args.preview_seconds} if args.preview_seconds > 0 else {}
    try:
        roads = parse_roads(args.road)
        agent_kwargs = parse_agent_env_kwargs(args.agent_env_kwargs)
    except ValueError as exc:
        parser.error(str(exc))

    import susp_gym  # noqa: F401  (registers the env)
    from agents.sweep_stats import interval_estimates
    from baselines import CONTROLLERS
    from susp_gym.evaluation import evaluate
    from susp_gym.fronts import family_front

    models, sweep_models = models_of(args)
    try:
        loaded = load_models(models, [{**kw, **preview, **agent_kwargs} for kw in roads.values()])
    except ValueError as exc:
        parser.error(str(exc))
    earlier = read_reference(args.reference, args.episodes, args.preview_seconds, roads) if args.reference else None
    t0 = time.perf_counter()
    out: dict[str, Any] = {"episodes": args.episodes, "preview_seconds": args.preview_seconds, "roads": {}}
    if agent_kwargs:
        out["agent_env_kwargs"] = agent_kwargs
    for road, road_kwargs in roads.items():
        env_kwargs = {**road_kwargs, **preview}
        if earlier is not None:
            old = earlier["roads"][road]
            passive, defaults, reference = old["passive"], old["classical"], old["with_preview"]
            front_rows = old["fronts"]
        else:
            passive = summary_of(evaluate("passive", CONTROLLERS["passive"].from_env, env_kwargs, args.episodes, 0))
            fronts = [family_front(f, CONTROLLERS[f], env_kwargs, episodes=args.episodes) for f in FAMILIES]
            front_rows = {f.name: [{"label": q.label, **q.summary} for q in f.points] for f in fronts}
            defaults = {
                f: summary_of(evaluate(f, CONTROLLERS[f].from_env, env_kwargs, args.episodes, 0)) for f in FAMILIES
            }
            # The classical law that uses the preview: a reference row, not a point of the fronts without preview.
            reference = {}
            if preview:
                reference["mpc-preview"] = summary_of(
                    evaluate("mpc-preview", CONTROLLERS["mpc-preview"].from_env, env_kwargs, args.episodes, 0)
                )
        # The classical points: every family member and each family's default (dlqr's and mpc's q1 = 50 lie
        # between their knob values and below the line joining them).
        points = [(q["peak_rsd"], q["rms_acc"]) for rows_ in front_rows.values() for q in rows_]
        points += [(d["peak_rsd"], d["rms_acc"]) for d in defaults.values()]
        rows = {}
        for label, agent in loaded.items():
            row = score_model(label, agent, {**env_kwargs, **agent_kwargs}, args.episodes)
            if label in sweep_models:
                row["selected_at_timesteps"] = selected_at(args.sweep / "runs" / label)
            row["vs_passive"] = row["rms_acc"] / passive["rms_acc"] - 1.0
            front_rms, row["front_side"] = envelope_rms(points, row["peak_rsd"])
            row["front_rms"] = front_rms
            row["vs_front"] = row["rms_acc"] / front_rms
            rows[label] = row
        stats = {}
        seeds = [label for label in rows if label in sweep_models] if sweep_models else list(rows)
        if len(seeds) >= 2:
            for key in ("rms_acc", "vs_passive", "vs_front", "max_peak_rsd", "peak_acc", "max_peak_rtf"):
                vals = np.array([rows[label][key] for label in seeds])
                stats[key] = {**interval_estimates(vals, reps=2000), "worst": float(vals.max())}
        out["roads"][road] = {
            "env_kwargs": env_kwargs,
            "passive": passive,
            "classical": defaults,
            "with_preview": reference,
            "fronts": front_rows,
            "models": rows,
            "over_models": stats,
        }
        print(f"\n## {road} (seeds 0-{args.episodes - 1})\n")
        print(
            "| policy | rms_acc | vs passive | vs best front | peak_acc (max) | peak RSD (max) | peak RTF (max) "
            "| tire lifted | force rate kN/s | failures |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        table = [("passive", passive), *defaults.items(), *reference.items(), *rows.items()]
        for label, r in table:
            if r.get("selected_at_timesteps") is not None:
                label = f"{label} (best at {r['selected_at_timesteps'] / 1e3:g}k)"
            vp = "-" if label == "passive" else f"{r['rms_acc'] / passive['rms_acc'] - 1:+.1%}"
            vf = f"{r['vs_front']:.3f}{r['front_side']}" if "vs_front" in r else "-"
            mark = " (!)" if r["failures"] else ""
            print(
                f"| {label} | {r['rms_acc']:.4f}{mark} | {vp} | {vf} | {r['peak_acc']:.3f} ({r['max_peak_acc']:.3f}) "
                f"| {r['peak_rsd']:.3f} ({r['max_peak_rsd']:.3f}) "
                f"| {_opt(r, 'peak_rtf', '.3f')} ({r['max_peak_rtf']:.3f}) | {_opt(r, 'tire_lifted', 'd')} "
                f"| {r['rms_force_rate'] / 1e3:.1f} | {r['failures']} |"
            )
        if any(r["failures"] for _, r in table):
            print(
                "\n(!) some episodes ended early (the travel limit, or a diverged state): the means include "
                "them, and a diverged episode's figures can reach 1e300; compare the counts, not the means."
            )
        for key, st in stats.items():
            lo, hi = st["iqm_ci95"]
            print(
                f"{key}: IQM {st['iqm']:.4f} [95 % CI {lo:.4f}, {hi:.4f}], mean {st['mean']:.4f}, "
                f"worst {st['worst']:.4f}"
            )
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(f"\n{len(models)} model(s), {args.episodes} seeds per road, {out['wall_s']} s")
    if args.out is not None:
        from susp_gym.metrics import dump_json

        args.out.write_text(dump_json(out))  # strict JSON: a figure that is not finite is null
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Do the selection roads rank trained models as the held-out roads do?

    python benchmarks/selection_check.py --sweep sweeps/a --sweep sweeps/b --episodes 50 \\
        --env-kwargs '{"road": "mix", "road_options": {...}, "preview_seconds": 0.5}' \\
        --heldout a.json --heldout b.json

Every model (each ``--sweep`` trial's best model, with ``--evaluated`` also every
model a run kept with ``train.py --keep-evaluated``, labelled ``run@steps``, and
any model named after the options) runs the same selection episodes (reset seeds ``--seed`` ..
``--seed + episodes - 1``, 1000 by default: train.py's selection seeds, never a
scoring seed) and gets train.py's selection figures
(:func:`susp_gym.metrics.selection_row`, :func:`susp_gym.metrics.selection_key`),
plus ``rms_acc_common``: the mean rms_acc over the episodes that *every* model
completed, which compares like with like even where the models end different
episodes early, and ``rms_ratio``: the mean per-episode ratio to the passive car's
rms_acc on the same episode (``train.py --select-by rms_ratio``'s third term;
``--select-by rms_ratio`` ranks the key by it). Given ``benchmarks/heldout.py --out`` files, one per
``--sweep`` in the same order, it prints the Spearman rank correlation between
each selection figure and each held-out road's ``vs_front``: a selection set
that ranks models as the held-out roads do gives a clearly positive one. The
figures are docs/RL.md's, *What the selection roads see*.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from susp_gym.metrics import SELECT_BY, dump_json
from susp_gym.validation import parse_json_object

FIGURES = ("failure_rate", "outside_limits", "rms_acc_completed", "rms_acc_common", "rms_ratio")


def selection_episodes(path: str | None, env_kwargs: dict[str, Any], seeds: range) -> list[dict[str, Any]]:
    """One model's ``episode_metrics`` rows on the selection seeds, run as train.py's selection runs them.

    ``path`` None: the passive car's, the reference of ``rms_ratio``.
    """
    from agents import load_agent
    from baselines import Passive
    from susp_gym.evaluation import run_episodes
    from susp_gym.metrics import episode_metrics

    make = Passive.from_env if path is None else load_agent(path).with_env
    return [episode_metrics(t) for t in run_episodes(make, seeds, env_kwargs)]


def figures(
    episodes: dict[str, list[dict[str, Any]]],
    reference: list[dict[str, Any]] | None = None,
    select_by: str = "rms_acc",
) -> dict[str, dict[str, Any]]:
    """Each model's selection figures and key, and its mean rms_acc over the episodes every model completed.

    With ``reference`` (passive's rows on the same episodes) also ``rms_ratio``, which is the key's third
    term if ``select_by`` is ``"rms_ratio"``.
    """
    from susp_gym.metrics import selection_key, selection_row

    if select_by == "rms_ratio" and reference is None:
        raise ValueError("select_by='rms_ratio' needs the passive car's rows as reference")

    n = {len(rows) for rows in episodes.values()}
    if len(n) != 1:
        raise ValueError(f"every model needs the same selection episodes, got counts {sorted(n)}")
    common = [i for i in range(n.pop()) if not any(rows[i]["failed"] for rows in episodes.values())]
    out = {}
    for label, rows in episodes.items():
        row = selection_row(rows)
        by_ratio = selection_row(rows, reference) if reference is not None else None
        if by_ratio is not None:
            row["rms_ratio"] = by_ratio["rms_ratio_completed"]
        row["rms_acc_common"] = float(np.mean([rows[i]["rms_acc"] for i in common])) if common else math.inf
        row["common_episodes"] = len(common)
        row["key"] = list(selection_key(by_ratio if select_by == "rms_ratio" and by_ratio else row))
        out[label] = row
    return out


def rank_key(row: dict[str, Any], rank: str) -> tuple[float, ...]:
    """A model's place in the table: train.py's selection key, or ("common") ended early, then rms_acc common."""
    return tuple(row["key"]) if rank == "key" else (row["failure_rate"], row["rms_acc_common"])


def rank_correlations(rows: dict[str, dict[str, Any]], heldout: dict[str, dict[str, float]]) -> dict[str, Any]:
    """Spearman's rho (and its p-value) of each selection figure against each held-out road's ``vs_front``."""
    from scipy.stats import spearmanr

    labels = [label for label in rows if label in heldout]
    out: dict[str, Any] = {}
    for road in next(iter(heldout.values()), {}):
        target = [heldout[label][road] for label in labels]
        for fig in FIGURES:
            if any(fig not in rows[label] for label in labels):
                continue
            x = [rows[label][fig] for label in labels]
            if len(labels) < 3 or len(set(x)) < 2:
                out[f"{fig} / {road}"] = None  # a constant figure ranks nothing
                continue
            rho, p = spearmanr(x, target)
            out[f"{fig} / {road}"] = {"rho": float(rho), "p": float(p), "models": len(labels)}
    return out


def read_heldout(path: Path, runs: list[str]) -> dict[str, Any]:
    """The roads of a ``heldout.py --out`` file (JSON only), checked to score every run of its sweep."""
    try:
        roads = json.loads(path.read_text())["roads"]
        missing = sorted({run for r in roads.values() for run in runs if run not in r["models"]})
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SystemExit(f"--heldout {path}: not a readable heldout.py --out JSON ({exc!r})") from exc
    if missing:
        raise SystemExit(f"--heldout {path} has no rows for run(s) {missing} of its --sweep")
    return roads


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", help="model files (.zip) or shipped agent names")
    parser.add_argument("--sweep", type=Path, action="append", default=[], help="a sweep directory (repeatable)")
    parser.add_argument(
        "--heldout", type=Path, action="append", default=[], help="heldout.py --out JSON of the --sweep at this place"
    )
    parser.add_argument(
        "--evaluated", action="store_true", help="also every model the runs kept (train.py --keep-evaluated)"
    )
    parser.add_argument("--env-kwargs", required=True, help="the selection env: a JSON object passed to gym.make")
    parser.add_argument("--episodes", type=int, default=50, help="selection episodes per model (default 50)")
    parser.add_argument("--seed", type=int, default=1000, help="the first selection seed (default 1000)")
    parser.add_argument(
        "--rank",
        choices=("key", "common"),
        default="key",
        help="table order: train.py's selection key (default), or the share that ended early, then rms_acc common",
    )
    parser.add_argument(
        "--select-by",
        choices=SELECT_BY,
        default="rms_acc",
        help="the key's third term, as train.py --select-by (default rms_acc)",
    )
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = parser.parse_args(argv)
    try:
        env_kwargs = parse_json_object("--env-kwargs", args.env_kwargs, '{"road": "mix"}')
    except ValueError as exc:
        parser.error(str(exc))
    if args.episodes < 1:
        parser.error(f"--episodes must be a positive number of episodes, got {args.episodes}")
    if args.heldout and len(args.heldout) != len(args.sweep):
        parser.error(f"--heldout gives {len(args.heldout)} file(s) for {len(args.sweep)} --sweep(s): one per sweep")
    from agents.agent import EVALUATED_DIR, model_label

    models: dict[str, str] = {m: m for m in args.models}
    heldout: dict[str, dict[str, float]] = {}
    for i, sweep in enumerate(args.sweep):
        runs = sorted(p for p in (sweep / "runs").glob("*") if (p / "best_model.zip").is_file())
        if not runs:
            parser.error(f"--sweep {sweep}: no runs/*/best_model.zip there")
        scored = read_heldout(args.heldout[i], [run.name for run in runs]) if args.heldout else {}
        for run in runs:
            label = f"{sweep.name}/{run.name}"
            models[label] = str(run / "best_model.zip")
            if args.evaluated:
                for kept in sorted((run / EVALUATED_DIR).glob("*.zip")):
                    models[f"{sweep.name}/{model_label(kept)}"] = str(kept)
            if scored:
                heldout[label] = {road: r["models"][run.name]["vs_front"] for road, r in scored.items()}
    if not models:
        parser.error("give models, or --sweep")
    seeds = range(args.seed, args.seed + args.episodes)
    episodes = {label: selection_episodes(path, env_kwargs, seeds) for label, path in models.items()}
    rows = figures(episodes, selection_episodes(None, env_kwargs, seeds), args.select_by)
    print(
        f"selection seeds {args.seed}-{args.seed + args.episodes - 1}, {next(iter(rows.values()))['common_episodes']}"
        " completed by every model\n"
    )
    print(
        "| model | ended early | outside limits | rms_acc completed | rms_acc common | ratio to passive "
        "| held-out vs front |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, r in sorted(rows.items(), key=lambda kv: rank_key(kv[1], args.rank)):
        h = ", ".join(f"{road} {v:.3f}" for road, v in heldout.get(label, {}).items())
        print(
            f"| {label} | {r['failure_rate']:.0%} | {r['outside_limits']} | {r['rms_acc_completed']:.4f} "
            f"| {r['rms_acc_common']:.4f} | {r['rms_ratio']:.4f} | {h} |"
        )
    corr = rank_correlations(rows, heldout) if heldout else {}
    for name, c in corr.items():
        print(f"{name}: " + ("constant, no rank" if c is None else f"rho {c['rho']:+.2f} (p {c['p']:.3f})"))
    if args.out is not None:
        out = {
            "env_kwargs": env_kwargs,
            "seeds": [seeds.start, seeds.stop - 1],
            "select_by": args.select_by,
            "models": rows,
        }
        args.out.write_text(dump_json({**out, "heldout": heldout, "spearman": corr}))  # inf (none common): null
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

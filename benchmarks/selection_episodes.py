"""A sweep's kept models, episode by episode, on the selection episodes of their runs.

    python benchmarks/selection_episodes.py --sweep sweeps/a --out a.json

For every run of the sweep and every model it kept (``train.py --keep-evaluated``:
``RUN_DIR/evaluated/<steps>.zip``, step 0 the untrained model, for a residual its
base law), the run's own selection episodes are run again (its ``config.json``'s
``eval_env_kwargs`` and ``eval_episodes``, reset seeds 1000 on, as train.py runs
them) with the passive car on the same episodes, and it prints:

- each model's selection key (:func:`susp_gym.metrics.selection_key` with the
  per-episode ratio to passive, ``--select-by rms_ratio``'s), which repeats
  ``evaluations.jsonl``;
- per ISO 8608 class of the drawn road, the mean ratio to passive of the run's
  selected model against its untrained one, over the episodes all three completed;
- the *paired one-standard-error pick*: the earliest model with the same first two
  key terms as the lowest-key model ``b`` whose mean per-episode difference to ``b``
  is at most its standard error (Hastie, Tibshirani and Friedman, *The Elements of
  Statistical Learning*, 2nd ed., sec. 7.10: the simplest model within one standard
  error of the best; here the least trained).

The figures are docs/RL.md's, *Training roads with long events*.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from susp_gym.metrics import episode_ratios, selection_key, selection_row

FIRST_SELECTION_SEED = 1000  # train.py's selection seeds start here
EPISODE_FIGURES = ("rms_acc", "failed", "peak_rsd", "peak_rtf")


def paired_ratios(rows: list[dict[str, Any]], other: list[dict[str, Any]], passive: list[dict[str, Any]]) -> np.ndarray:
    """Per-episode ratio-to-passive differences ``rows - other``, over the episodes all three completed."""
    d = episode_ratios(rows, passive) - episode_ratios(other, passive)
    return d[np.isfinite(d)]


def one_se_pick(models: dict[int, list[dict[str, Any]]], passive: list[dict[str, Any]]) -> tuple[int, int]:
    """``(lowest-key steps, paired one-standard-error pick)`` of one run's models (steps -> episode rows)."""
    keys = {steps: selection_key(selection_row(rows, passive)) for steps, rows in models.items()}
    best = min(keys, key=lambda s: keys[s])
    for steps in sorted(models):
        if keys[steps][:2] != keys[best][:2]:
            continue
        d = paired_ratios(models[steps], models[best], passive)
        se = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
        if steps == best or (d.size and float(np.mean(d)) <= se):
            return best, steps
    return best, best


def class_means(
    rows: list[dict[str, Any]], base: list[dict[str, Any]], passive: list[dict[str, Any]], classes: list[str]
) -> dict[str, dict[str, float]]:
    """Per road class: the mean ratio to passive of ``rows`` and of ``base``, over the episodes all three completed."""
    r, b = episode_ratios(rows, passive), episode_ratios(base, passive)
    out = {}
    for c in sorted(set(classes)):
        keep = np.array([ci == c for ci in classes]) & np.isfinite(r) & np.isfinite(b)
        if keep.any():
            out[c] = {"episodes": int(keep.sum()), "ratio": float(r[keep].mean()), "base_ratio": float(b[keep].mean())}
    return out


def road_classes(env_kwargs: dict[str, Any], seeds: range) -> list[str]:
    """The ISO class each selection episode draws (``road="mix"``), or the road's name for any other road."""
    import gymnasium as gym

    import susp_gym  # noqa: F401  (registers the envs)

    env = gym.make("QuarterCarActive-v0", **env_kwargs)
    out = []
    for seed in seeds:
        _, info = env.reset(seed=seed)
        draw = info.get("road_draw")
        out.append(draw["class"] if draw else str(env_kwargs.get("road", "paper")))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, required=True, help="a sweep directory whose runs kept their models")
    parser.add_argument("--out", type=Path, default=None, help="write every episode's figures as JSON here")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from selection_check import selection_episodes

    from agents.agent import EVALUATED_DIR

    runs = sorted(p for p in (args.sweep / "runs").glob("*") if any((p / EVALUATED_DIR).glob("*.zip")))
    if not runs:
        parser.error(f"--sweep {args.sweep}: no run kept its models (train.py --keep-evaluated)")
    out: dict[str, Any] = {"sweep": str(args.sweep), "runs": {}}
    cache: dict[str, Any] = {}
    for run in runs:
        config = json.loads((run / "config.json").read_text())
        env_kwargs = config["eval_env_kwargs"] or config["env_kwargs"]
        seeds = range(FIRST_SELECTION_SEED, FIRST_SELECTION_SEED + int(config["eval_episodes"]))
        tag = json.dumps([env_kwargs, seeds.start, seeds.stop], sort_keys=True)
        if tag not in cache:  # every run of a sweep shares its selection episodes
            cache[tag] = (selection_episodes(None, env_kwargs, seeds), road_classes(env_kwargs, seeds))
        passive, classes = cache[tag]
        kept = sorted((run / EVALUATED_DIR).glob("*.zip"))
        models = {int(z.stem): selection_episodes(str(z), env_kwargs, seeds) for z in kept}
        best, pick = one_se_pick(models, passive)
        base = models.get(0)
        by_class = class_means(models[best], base, passive, classes) if base is not None else {}
        keys = {s: list(selection_key(selection_row(rows, passive))) for s, rows in sorted(models.items())}
        print(
            f"{run.name}: lowest key at {best} steps, one-SE pick at {pick}; keys "
            + ", ".join(f"{s}: ({k[0]:.2f}, {k[1]:g}, {k[2]:.4f})" for s, k in keys.items())
        )
        for c, v in by_class.items():
            print(
                f"  class {c} ({v['episodes']} episodes): ratio {v['ratio']:.4f} against the untrained model's "
                f"{v['base_ratio']:.4f} ({v['ratio'] - v['base_ratio']:+.4f})"
            )
        out["runs"][run.name] = {
            "lowest_key": best,
            "one_se_pick": pick,
            "keys": keys,
            "by_class": by_class,
            "classes": classes,
            "passive_rms_acc": [r["rms_acc"] for r in passive],
            "models": {s: [{k: r[k] for k in EPISODE_FIGURES} for r in rows] for s, rows in sorted(models.items())},
        }
    if args.out is not None:
        args.out.write_text(json.dumps(out, indent=1, default=lambda v: v.item()) + "\n")  # numpy scalars
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

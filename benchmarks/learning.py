"""Learning-quality target of issue 4: does SAC from the default command beat the classical controllers?

    python benchmarks/learning.py                    # the shipped SAC agent (agents/trained/sac.zip)
    python benchmarks/learning.py --model runs/<run>/best_model.zip
    python benchmarks/learning.py --train            # first run `python train.py --algo sac` (100k steps)

Target, as the mean over ``--episodes`` (>= 5) noise seeds on the paper road:

1. RMS body acceleration at least 40 % below the passive car's;
2. RMS body acceleration below the best classical baseline's (the lowest RMS
   among ``baselines.CONTROLLERS`` other than passive whose episodes all stay
   within |RSD| < 1 and |RTF| < 1);
3. peak |RSD| < 1 and peak |RTF| < 1 (the largest over the episodes).

Every policy is scored by :func:`susp_gym.evaluation.evaluate` on the same
seeds. The script prints the measured ratios and the training cost recorded
beside the model; it exits with 1 if a criterion is missed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REDUCTION_TARGET = 0.40  # issue 4: RMS body acceleration at least 40 % below passive


def worst(result: Any, key: str) -> float:
    return max(row[key] for row in result.episodes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="saved agent (default: the shipped SAC agent)")
    parser.add_argument("--train", action="store_true", help="train with the default command first")
    parser.add_argument("--episodes", type=int, default=5, help="noise seeds (>= 5)")
    parser.add_argument("--seed", type=int, default=0, help="first noise seed")
    args = parser.parse_args(argv)
    if args.episodes < 5:
        parser.error(f"--episodes must be >= 5 (the target is a mean over at least 5 seeds), got {args.episodes}")

    import susp_gym  # noqa: F401  (registers the env)
    from agents import load_agent
    from agents.agent import TRAINED_DIR, read_training_record
    from baselines import CONTROLLERS
    from susp_gym.evaluation import evaluate
    from susp_gym.metrics import within_limits

    model = args.model if args.model is not None else TRAINED_DIR / "sac.zip"
    if args.train:
        out = ROOT / "runs" / f"benchmark_sac_{time.strftime('%Y%m%d-%H%M%S')}"
        subprocess.run([sys.executable, str(ROOT / "train.py"), "--algo", "sac", "--out", str(out)], check=True)
        model = out / "best_model.zip"

    kw = {"episodes": args.episodes, "seed": args.seed}
    results = {name: evaluate(name, lambda env, c=cls: c.from_env(env), **kw) for name, cls in CONTROLLERS.items()}
    agent = evaluate("agent", lambda env: load_agent(model, env), **kw)

    print(f"{'policy':<16}{'rms_acc':>10}{'peak_acc':>10}{'max_rsd':>10}{'max_rtf':>10}{'failures':>10}")
    for name, res in [*results.items(), (f"agent:{model.stem}", agent)]:
        s = res.summary
        print(
            f"{name:<16}{s['rms_acc']:>10.4f}{s['peak_acc']:>10.4f}{worst(res, 'peak_rsd'):>10.4f}"
            f"{worst(res, 'peak_rtf'):>10.4f}{s['failure_rate']:>10.0%}"
        )

    passive = results["passive"].summary["rms_acc"]
    admissible = {n: r for n, r in results.items() if n != "passive" and within_limits(r.episodes)}
    best_name = min(admissible, key=lambda n: admissible[n].summary["rms_acc"]) if admissible else None
    rms = agent.summary["rms_acc"]
    reduction = 1 - rms / passive
    checks = [
        (f"RMS acc {reduction:.1%} below passive (target >= {REDUCTION_TARGET:.0%})", reduction >= REDUCTION_TARGET)
    ]
    if best_name is not None:
        best = admissible[best_name].summary["rms_acc"]
        checks.append(
            (f"RMS acc / best classical ({best_name}, {best:.4f}) = {rms / best:.3f} (target < 1)", rms < best)
        )
    checks.append((f"peak RSD {worst(agent, 'peak_rsd'):.3f} (target < 1)", worst(agent, "peak_rsd") < 1))
    checks.append((f"peak RTF {worst(agent, 'peak_rtf'):.3f} (target < 1)", worst(agent, "peak_rtf") < 1))
    checks.append(
        (f"episodes run to the end: {1 - agent.summary['failure_rate']:.0%}", agent.summary["failure_rate"] == 0)
    )
    print(f"\nagent {model} over {args.episodes} noise seeds from {args.seed}:")
    for text, ok in checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    rec = read_training_record(model)
    if rec:
        saved = rec.get("model_saved_at_timesteps")
        print(
            f"training: {rec.get('command', '?')}; {rec.get('timesteps_done', '?')} steps in "
            f"{rec.get('wall_time_s', '?')} s ({rec.get('steps_per_s', '?')} steps/s, {rec.get('cpu', '?')})"
            + (f"; this model is the run's best, saved at {saved} steps" if saved is not None else "")
        )
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())

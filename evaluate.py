"""Score policies, classical or learned, on one set of metrics.

    python evaluate.py --policy passive
    python evaluate.py --policy all --episodes 5 --out results

Every policy goes through :func:`susp_gym.evaluation.evaluate`: the same env,
the same noise seeds, the same metrics.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

import susp_gym  # noqa: F401  (registers the env)
from baselines import CONTROLLERS
from susp_gym.evaluation import EvaluationResult, Policy, evaluate
from susp_gym.metrics import TABLE3_KEYS
from susp_gym.paper import PAPER_ROW_FOR_POLICY, TABLE2, TABLE3


def policy_names() -> list[str]:
    """Every name ``--policy`` accepts besides ``all`` and a model path."""
    return list(CONTROLLERS)


def resolve_policy(name: str) -> Callable[[gym.Env], Policy]:
    """A factory ``env -> policy`` for a shipped policy name."""
    if name in CONTROLLERS:
        cls = CONTROLLERS[name]
        return lambda env: cls.from_env(env)
    raise ValueError(f"unknown policy {name!r}; choose from {[*policy_names(), 'all']}")


def format_table3(results: list[EvaluationResult]) -> str:
    """Our Table 3 rows, each followed by the paper's row where it has one."""
    head = f"{'policy':<22}" + "".join(f"{k:>12}" for k in TABLE3_KEYS)
    lines = [head, "-" * len(head)]
    for res in results:
        s = res.summary
        spread = res.summary.get("episodes", 1) > 1
        cells = "".join(
            f"{s[k]:>12.4f}" if not spread else f"{s[k]:>8.4f}±{s[k + '_std']:<.0e}"[:12].rjust(12) for k in TABLE3_KEYS
        )
        lines.append(f"{res.name:<22}{cells}")
        paper = PAPER_ROW_FOR_POLICY.get(res.name)
        if paper is not None:
            lines.append(f"{'  paper ' + paper:<22}" + "".join(f"{TABLE3[paper][k]:>12.4f}" for k in TABLE3_KEYS))
    if any(r.summary.get("failure_rate", 0) > 0 for r in results):
        lines.append("")
        for r in results:
            if r.summary.get("failure_rate", 0) > 0:
                lines.append(
                    f"{r.name}: {r.summary['failure_rate']:.0%} of episodes ended early (travel or divergence)"
                )
    return "\n".join(lines)


def format_table2(result: EvaluationResult) -> str:
    """Estimation errors of one policy's runs next to Table 2."""
    names = ("z_s", "z_s_dot", "z_u", "z_u_dot")
    lines = [f"{'estimation error':<22}" + "".join(f"{n:>12}" for n in names)]
    for kind in ("peak", "rms"):
        lines.append(
            f"{kind + ' (' + result.name + ')':<22}"
            + "".join(f"{result.summary[f'{kind}_err_{n}']:>12.3e}" for n in names)
        )
        lines.append(f"{kind + ' (paper)':<22}" + "".join(f"{TABLE2[kind][n]:>12.3e}" for n in names))
    return "\n".join(lines)


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--env-kwargs must be a JSON object, e.g. '{{\"noise\": false}}': {exc}") from exc
    if not isinstance(value, dict):
        raise SystemExit("--env-kwargs must be a JSON object")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="all", help=f"one of {[*policy_names(), 'all']}")
    parser.add_argument("--episodes", type=int, default=1, help="noise realisations per policy")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--env-kwargs", default=None, help="JSON object passed to gym.make")
    parser.add_argument("--out", type=Path, default=None, help="directory for metrics.json")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    names = policy_names() if args.policy == "all" else [args.policy]
    try:
        factories = [(n, resolve_policy(n)) for n in names]
    except ValueError as exc:
        parser.error(str(exc))
    results = [evaluate(n, f, env_kwargs=env_kwargs, episodes=args.episodes, seed=args.seed) for n, f in factories]
    print(format_table3(results))
    print()
    print(format_table2(results[0]))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        rows = [{"policy": r.name, **r.summary} for r in results]
        (args.out / "metrics.json").write_text(json.dumps(rows, indent=2))
        print(f"\nwrote {args.out / 'metrics.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

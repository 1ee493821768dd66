"""How often the training reward sits at its cap, where it cannot tell a better action from a worse one.

    python benchmarks/reward_cap.py                                   # dlqr, the default weights
    python benchmarks/reward_cap.py --weights '{"acc": 0.25, "rtf": 0.25}' --policy dlqr,passive

The reward is ``1 - min(cost, COST_CAP)`` (:mod:`susp_gym.reward`): on a step
whose cost reaches the cap, every action that keeps it there earns the same
reward, so a learner gets no gradient from it. For each road (docs/RL.md's
training mix, ISO 8608 class C at 20 m/s, the paper road) and each weight set
(the defaults and every ``--weights``), the script drives a classical law over
``--episodes`` reset seeds from ``--seed`` (the selection seeds by default: no
scoring seed) and prints the share of steps at the cap and the mean reward.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# docs/RL.md, The protocol: the agents' training roads.
TRAINING_MIX = {
    "road": "mix",
    "road_options": {"classes": ["A", "B", "C"], "speed": [10, 25], "height": [0.02, 0.08], "length": [1.0, 4.0]},
}
ROADS: dict[str, dict[str, Any]] = {
    "training mix": TRAINING_MIX,
    "iso8608-C 20 m/s": {"road": "iso8608-C", "speed": 20.0},
    "paper": {},
}


def capped_share(policy: str, env_kwargs: dict[str, Any], seeds: range) -> tuple[float, float]:
    """Share of steps whose reward is at the cap and the mean reward, over one episode per seed."""
    from baselines import CONTROLLERS
    from susp_gym.evaluation import run_episodes
    from susp_gym.reward import COST_CAP

    rewards = np.concatenate(
        [np.asarray(t.reward, dtype=float) for t in run_episodes(CONTROLLERS[policy].from_env, seeds, env_kwargs)]
    )
    return float(np.mean(rewards <= 1.0 - COST_CAP + 1e-12)), float(rewards.mean())


def main(argv: list[str] | None = None) -> None:
    from baselines import CONTROLLERS
    from susp_gym.reward import COST_CAP, DEFAULT_REWARD_WEIGHTS
    from susp_gym.validation import parse_json_object

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="dlqr", help=f"comma-separated laws of {sorted(CONTROLLERS)}")
    parser.add_argument("--weights", action="append", default=[], help="a JSON dict of reward weights (repeatable)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per road (default 10)")
    parser.add_argument("--seed", type=int, default=1000, help="first reset seed (default 1000, the selection seeds)")
    args = parser.parse_args(argv)
    policies = [p for p in args.policy.split(",") if p]
    for p in policies:
        if p not in CONTROLLERS:
            parser.error(f"unknown policy {p!r}; allowed: {sorted(CONTROLLERS)}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    weight_sets: list[dict[str, float]] = [{}]
    for text in args.weights:
        try:
            weight_sets.append(parse_json_object("--weights", text, '{"acc": 0.25, "rtf": 0.25}'))
        except ValueError as exc:
            parser.error(str(exc))

    seeds = range(args.seed, args.seed + args.episodes)
    print(f"reset seeds {seeds.start}-{seeds.stop - 1}, cost cap {COST_CAP:g}")
    print("| policy | road | reward weights | steps at the cap | mean reward |")
    print("|---|---|---|---|---|")
    for policy in policies:
        for road, kwargs in ROADS.items():
            for w in weight_sets:
                env_kwargs = {**kwargs, "reward_weights": w or None}
                share, mean = capped_share(policy, env_kwargs, seeds)
                label = json.dumps({**DEFAULT_REWARD_WEIGHTS, **w})
                print(f"| {policy} | {road} | `{label}` | {share:.1%} | {mean:.3f} |")


if __name__ == "__main__":
    main()

"""SAC's training speed: stable-baselines3 (torch) against sbx (JAX), side by side in one run.

    pip install sbx-rl            # not a dependency of susp-gym: measured here before any adoption
    python benchmarks/sbx_speed.py --steps 6000

Both train SAC with the shipped agent's settings, read from agents/configs/sac.json
(64x64 networks, batch 256, one gradient step per env step) on ``QuarterCarActive-v0``
for ``--learning-starts`` random steps and then ``--steps`` learning steps; the
script times the learning steps only, alternating the two libraries ``--rounds``
times so that both see the same machine load, and prints the steps per second and
their ratio. One thread each (``--threads``), as train.py's default.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def timed_learn(cls: type, steps: int, learning_starts: int, seed: int) -> float:
    """Learning steps per second of ``cls`` (SB3's or sbx's SAC) after ``learning_starts`` random steps."""
    import gymnasium as gym

    import susp_gym  # noqa: F401  (registers the env)
    from agents.algos import default_hyperparams, split_hyperparams

    _, kwargs = split_hyperparams(default_hyperparams("sac"))  # the shipped SAC's constructor arguments
    policy = kwargs.pop("policy")
    kwargs["learning_starts"] = learning_starts
    model = cls(policy, gym.make("QuarterCarActive-v0"), seed=seed, verbose=0, **kwargs)
    model.learn(total_timesteps=learning_starts + 200)  # random steps, then the first updates (JAX compiles here)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=6000, help="timed learning steps per library and round")
    parser.add_argument("--learning-starts", type=int, default=1500, help="random steps before learning")
    parser.add_argument("--rounds", type=int, default=2, help="alternations of the two libraries")
    parser.add_argument("--threads", type=int, default=1, help="torch threads and XLA CPU threads")
    args = parser.parse_args(argv)
    flags = f"--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads={args.threads}"
    os.environ.setdefault("XLA_FLAGS", flags)  # before jax is imported
    try:
        import sbx
    except ImportError:
        print("sbx is not installed: pip install sbx-rl (a measurement, not a susp-gym dependency)", file=sys.stderr)
        return 2
    import stable_baselines3 as sb3
    import torch

    torch.set_num_threads(args.threads)
    rates: dict[str, list[float]] = {"sb3 (torch)": [], "sbx (jax)": []}
    for r in range(args.rounds):
        for name, cls in (("sb3 (torch)", sb3.SAC), ("sbx (jax)", sbx.SAC)):
            rates[name].append(timed_learn(cls, args.steps, args.learning_starts, seed=r))
            print(f"round {r}: {name:12s} {rates[name][-1]:7.1f} learning steps/s", flush=True)
    mean = {k: sum(v) / len(v) for k, v in rates.items()}
    print(f"sb3 {sb3.__version__}, sbx {sbx.__version__}, torch {torch.__version__}, {args.threads} thread(s)")
    print(
        f"mean: sb3 {mean['sb3 (torch)']:.1f}, sbx {mean['sbx (jax)']:.1f} steps/s; "
        f"sbx / sb3 = {mean['sbx (jax)'] / mean['sb3 (torch)']:.2f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Time of one ``predict`` call of mpc (and of dlqr) per control step, on a single env.

    python benchmarks/mpc_timing.py
    python benchmarks/mpc_timing.py --filter road_free --acc 1000 --episodes 3
    python benchmarks/mpc_timing.py --preview 0.5 --horizon 0.5      # mpc-preview
    python benchmarks/mpc_timing.py --road iso8608-C --speed 20 --filter road_free --episodes 3

Runs a paper-road episode (1500 steps, default sensor noise, seed 0, 1, ...; or
``--road iso8608-C --speed 20``, where the limits bind and OSQP runs) with
mpc in the loop and times every ``predict`` on the single observation with
``time.perf_counter`` (wall) and ``time.process_time`` (CPU: on a loaded
machine the wall time also counts the steps on which the process was
descheduled); then the same for dlqr. Prints the median and the 95th
percentile per step, the ratio of the wall medians, how many steps OSQP solved
(the others take the unconstrained minimiser, which keeps every limit there) and
their times, OSQP's iterations and the fallback count. The first step (cold start) is included.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np

import susp_gym  # noqa: F401  (registers the env)
from baselines import DLQR, MPC, MPCPreview
from baselines.dlqr import DEFAULT_WEIGHTS, SampledRideWeights
from baselines.mpc import DEFAULT_HORIZON, DEFAULT_PREVIEW_WEIGHTS
from susp_gym.envs.config import FILTER_MODES


def time_episode(controller: Any, env: gym.Env, seed: int) -> np.ndarray:
    """Wall and CPU seconds per ``predict`` over one episode and whether OSQP ran, (steps, 3)."""
    obs, _ = env.reset(seed=seed)
    state, start, times = None, np.ones(1, dtype=bool), []
    while True:
        solves = getattr(controller, "qp_solves", 0)
        t0, c0 = time.perf_counter(), time.process_time()
        action, state = controller.predict(obs, state=state, episode_start=start)
        times.append((time.perf_counter() - t0, time.process_time() - c0, getattr(controller, "qp_solves", 0) - solves))
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--filter", default="known_road", choices=list(FILTER_MODES))
    parser.add_argument("--acc", type=float, default=None, help="acceleration weight q1 (default: the controller's)")
    parser.add_argument("--horizon", type=float, default=DEFAULT_HORIZON, help="MPC horizon, s (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--preview", type=float, default=0.0, help="s of the env's road preview: times mpc-preview")
    parser.add_argument("--always-qp", action="store_true", help="OSQP on every step (no unconstrained check)")
    parser.add_argument("--road", default="paper", help="the env's road, e.g. iso8608-C (seeded by the episode)")
    parser.add_argument("--speed", type=float, default=None, help="m/s, for an ISO 8608 road")
    args = parser.parse_args()
    road_kwargs: dict[str, Any] = {"road": args.road}
    if args.speed is not None:
        road_kwargs["speed"] = args.speed
    env = gym.make("QuarterCarActive-v0", filter=args.filter, preview_seconds=args.preview, **road_kwargs)
    cls = MPCPreview if args.preview > 0 else MPC
    default = DEFAULT_PREVIEW_WEIGHTS if args.preview > 0 else DEFAULT_WEIGHTS
    weights = default if args.acc is None else SampledRideWeights(acc=args.acc)
    mpc = cls.from_env(env, weights=weights, horizon=args.horizon, unconstrained_first=not args.always_qp)
    iterations: list[int] = []
    solve = mpc._solver.solve

    def counted(**kwargs):
        result = solve(**kwargs)
        iterations.append(result.info.iter)
        return result

    mpc._solver.solve = counted
    dlqr = DLQR.from_env(env, weights=weights)
    t_mpc = np.concatenate([time_episode(mpc, env, s) for s in range(args.episodes)])
    t_dlqr = np.concatenate([time_episode(dlqr, env, s) for s in range(args.episodes)])
    qp = t_mpc[:, 2] > 0
    t_mpc, t_dlqr = t_mpc[:, :2] * 1e3, t_dlqr[:, :2] * 1e3
    steps = t_mpc.shape[0]
    print(
        f"road {args.road}, {mpc.name}, filter {args.filter}, preview {args.preview:g} s, q1 = {weights.acc:g}, "
        f"horizon {mpc.horizon_steps} periods, {steps} steps"
    )
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for label, t in ((mpc.name, t_mpc), ("dlqr", t_dlqr)):
        for col, kind in ((0, "wall"), (1, "cpu")):
            tt = t[:, col]
            print(
                f"{label:<11} {kind:<4} median {np.median(tt):.3f} ms   p95 {np.percentile(tt, 95):.3f} ms"
                f"   max {tt.max():.2f} ms"
            )
    print(f"ratio of wall medians mpc / dlqr: {np.median(t_mpc[:, 0]) / np.median(t_dlqr[:, 0]):.1f}")
    print(f"steps solved by OSQP: {qp.sum()} of {steps}")
    if qp.any():
        for col, kind in ((0, "wall"), (1, "cpu")):
            tt = t_mpc[qp, col]
            print(f"  on those steps, {kind:<4} median {np.median(tt):.3f} ms   p95 {np.percentile(tt, 95):.3f} ms")
        its = np.array(iterations)
        print(f"OSQP iterations: median {np.median(its):.0f}, p95 {np.percentile(its, 95):.0f}, max {its.max()}")
    print(f"fallbacks to dlqr: {mpc.fallbacks}")


if __name__ == "__main__":
    main()

"""Estimation errors of the env's Kalman filters, for docs/CONTROL.md ("Preview in the filter").

    python benchmarks/filter_errors.py --road mix --seed 1000 --episodes 10 --road-velocity-std 0.037,0.1,0.3
    python benchmarks/filter_errors.py --road iso8608-C --speed 20 --seed 100 --episodes 10

The passive car (zero force) drives each episode (noise seeds ``seed .. seed +
episodes - 1``, which also draw a random road) once per filter: ``road_free``
and ``road_preview`` (both estimate the relative state ``[z_s - z_u, z_s',
z_u - z_r, z_u']``), the latter at its default road-velocity std and at each
value of ``--road-velocity-std``. Prints, per filter, the mean over episodes of
the RMS error of each state and of those errors' ratios to ``road_free``'s on
the same episode, and the mean of the four ratios. ``--road mix`` is the
training distribution of docs/RL.md (classes A-C, 10-25 m/s, events of 2-8 cm).
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

import susp_gym  # noqa: F401  (registers the env)
from susp_gym.kalman import to_relative
from susp_gym.validation import parse_json_object

TRAINING_MIX = {
    "road": "mix",
    "road_options": {"classes": ["A", "B", "C"], "speed": [10, 25], "height": [0.02, 0.08], "length": [1.0, 4.0]},
}
STATES = ("z_s - z_u", "z_s'", "z_u - z_r", "z_u'")


def estimation_errors(seed: int, env_kwargs: dict[str, Any]) -> np.ndarray:
    """RMS of ``truth - estimate`` per relative state over one passive episode, (4,)."""
    env = gym.make("QuarterCarActive-v0", **env_kwargs)
    env.reset(seed=seed)
    err = []
    while True:
        obs, _, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
        err.append(to_relative(info["state"], info["road"]) - obs[:4])
        if term or trunc:
            return np.sqrt(np.mean(np.square(err), axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--road", default="mix", help="'mix' (the training roads) or a road name")
    parser.add_argument("--speed", type=float, default=None)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--preview-seconds", type=float, default=0.5)
    parser.add_argument("--road-velocity-std", default="", help="comma-separated values for road_preview, m/s")
    parser.add_argument("--env-kwargs", default="{}", help="JSON object of further env options")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        env_kwargs = parse_json_object("--env-kwargs", args.env_kwargs, '{"noise": false}')
        stds = [float(v) for v in args.road_velocity_std.split(",") if v.strip()]
    except ValueError as exc:
        parser.error(str(exc))
    env_kwargs = {**(TRAINING_MIX if args.road == "mix" else {"road": args.road}), **env_kwargs}
    if args.speed is not None:
        env_kwargs["speed"] = args.speed
    env_kwargs["preview_seconds"] = args.preview_seconds
    seeds = range(args.seed, args.seed + args.episodes)
    print(f"env kwargs {env_kwargs}; passive; seeds {seeds.start}..{seeds.stop - 1}")
    reference = np.array([estimation_errors(s, {**env_kwargs, "filter": "road_free"}) for s in seeds])
    rows = [("road_free", {"filter": "road_free"}), ("road_preview (default)", {"filter": "road_preview"})]
    rows += [(f"road_preview {v:g}", {"filter": "road_preview", "road_velocity_std": v}) for v in stds]
    print(f"{'filter':<26}" + "".join(f"{s:>12}" for s in STATES) + f"{'ratios':>34}{'mean':>8}")
    for label, kw in rows:
        errors = (
            reference
            if kw == {"filter": "road_free"}
            else np.array([estimation_errors(s, {**env_kwargs, **kw}) for s in seeds])
        )
        ratios = np.mean(errors / reference, axis=0)
        rms = "".join(f"{v:>12.3e}" for v in errors.mean(axis=0))
        print(f"{label:<26}{rms}  " + " ".join(f"{r:>7.3f}" for r in ratios) + f"{ratios.mean():>8.3f}", flush=True)


if __name__ == "__main__":
    main()

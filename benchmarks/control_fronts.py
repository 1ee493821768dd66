"""Comfort-travel fronts of the ride regulators (lqr, dlqr, mpc), for docs/CONTROL.md.

    python benchmarks/control_fronts.py --family lqr,dlqr --episodes 10
    python benchmarks/control_fronts.py --family dlqr --road iso8608-C --speed 20 --env-kwargs '{"filter": "road_free"}'
    python benchmarks/control_fronts.py --family dlqr --values 30,100,300

Each family member is scored by :func:`susp_gym.evaluation.evaluate` exactly as
``evaluate.py --episodes N --seed 0`` scores a policy (noise seeds 0..N-1, which
also fix a random road's realisation). The ``lqr`` family is the continuous
:class:`baselines.lqr.LQR` with ``RideWeights(acc=q1)``. Prints one row per
member: the knob, the means over episodes of RMS and peak z_s'', peak RSD and
peak RTF, the number of failed episodes, the largest peak |RTF|, the number
of episodes in which it reached 1 (the tire lifted) and the RMS force rate (N/s);
passive first, as the reference.

``--exact-preview S`` gives ``mpc-preview`` the exact road ``S`` seconds ahead,
``p_k = z_r(t + k dt) - z_r(t)``, computed from the env's road (``ExactPreview``)
for an env without its own preview; the episodes then run one by one.
``--true-state`` feeds every law the true state (relative with a road-free
filter) in place of the filter's estimate (``TrueState``): what the estimate
costs the law, one episode at a time. ``--force-cutoff F`` passes every law's
force through a first-order low-pass at ``F`` Hz (:class:`baselines.ForceLowPass`).
``--rate-weight R`` gives the MPC families a move-suppression term
(``rate_weight`` of :class:`baselines.mpc.MPC`).
``--robustness N`` also runs each member in the robustness suite (N episodes,
default ranges, the paper road and ISO C), with the env options of
``--env-kwargs`` other than the road added to its own env.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

import susp_gym  # noqa: F401  (registers the env)
from baselines import CONTROLLERS, LQR, ForceLowPass, Passive
from baselines.dlqr import SampledRideWeights
from baselines.lqr import RideWeights
from baselines.mpc import MPC
from susp_gym import core
from susp_gym.evaluation import evaluate
from susp_gym.kalman import to_relative
from susp_gym.metrics import tire_lifted

LQR_VALUES = (3.0, 10.0, 20.0, 30.0, 100.0, 300.0, 1000.0, 3000.0)


class ExactPreview:
    """A controller fed ``[x_hat, p_1 .. p_n]`` with the exact road ahead of a single env (counted in steps)."""

    def __init__(self, controller: Any, env: Any, seconds: float) -> None:
        base = env.unwrapped
        self.controller, self.dt, self.k = controller, base.dt, 0
        self.road = base.config.road
        controller.set_preview(round(seconds / base.dt))

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
        if episode_start is not None and np.asarray(episode_start).any():
            self.k = 0
        t = self.k * self.dt
        ahead = t + self.dt * np.arange(1, self.controller.preview_steps + 1)
        preview = self.road.height(ahead) - self.road.height(np.array([t]))
        self.k += 1
        return self.controller.predict(np.concatenate([np.asarray(obs).reshape(-1), preview]), state, episode_start)


class TrueState:
    """A controller fed the true state, in the estimate's coordinates, in place of the filter's estimate.

    A diagnostic of what the estimate costs a law: it reads the single env's plant state
    and road samples, which no policy may do.
    """

    def __init__(self, controller: Any, env: Any) -> None:
        self.controller, self.base = controller, env.unwrapped
        self.relative = self.base.filter_mode == "road_free"

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
        base = self.base
        x = np.array(base._st[core.S.x : core.S.x + 4])
        if self.relative:  # the road sample the plant drove on at the observation's time
            x = to_relative(x, base._road[2 * base.config.n_sub * int(base._st[core.S.k])])
        obs = np.array(obs, dtype=np.float64).reshape(-1)
        obs[:4] = x
        return self.controller.predict(obs, state, episode_start)


def family(
    name: str, weights: dict[str, float], rate_weight: float | None = None
) -> tuple[Callable[[float], Callable[[Any], Any]], tuple[float, ...]]:
    """``(member, default values)`` of a family name; ``weights``: the other ride weights of dlqr and mpc;
    ``rate_weight``: the MPCs' move-suppression weight (``baselines.mpc.MPC``), None: their default."""
    if name != "lqr" and name not in CONTROLLERS:
        raise ValueError(f"unknown family {name!r}; allowed: {', '.join(sorted({'lqr', *CONTROLLERS}))}")
    if rate_weight is not None and not (name in CONTROLLERS and issubclass(CONTROLLERS[name], MPC)):
        raise ValueError(
            f"--rate-weight is an option of the MPC families (mpc, mpc-preview, mpc-preview-smooth), not {name}'s"
        )
    if name == "lqr":
        return (lambda q1: lambda env: LQR.from_env(env, weights=RideWeights(acc=q1))), LQR_VALUES
    cls = CONTROLLERS[name]
    if cls.front_knob is None:
        raise ValueError(f"{name} is not a front family")
    if not weights and rate_weight is None:
        return cls.front_member, cls.front_values
    extra = {} if rate_weight is None else {"rate_weight": rate_weight}

    def member(q1: float) -> Callable[[Any], Any]:
        w = replace(getattr(cls, "default_weights", SampledRideWeights()), acc=q1, **weights)
        return lambda env: cls.from_env(env, weights=w, **extra)

    return member, cls.front_values


def _exact_preview_factory(cls: Any, value: float, seconds: float, weights: dict[str, float]) -> Callable[[Any], Any]:
    def make(env: Any) -> ExactPreview:
        base = env.unwrapped
        controller = cls(base.nominal_params, base.dt, base.max_force, weights=SampledRideWeights(acc=value, **weights))
        controller.set_filter_mode(base.filter_mode)
        return ExactPreview(controller, env, seconds)

    return make


def _true_state_factory(make: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda env: TrueState(make(env), env)


def _low_pass_factory(make: Callable[[Any], Any], cutoff_hz: float) -> Callable[[Any], Any]:
    return lambda env: ForceLowPass(make(env), cutoff_hz, env.unwrapped.dt)


def row(label: str, result: Any) -> str:
    """One member's line: means over episodes, failures, the largest peak |RTF|, the episodes it reached 1 in,
    the RMS force rate."""
    summary = result.summary
    failures = round(summary["failure_rate"] * summary["episodes"])
    lifted = tire_lifted(result.episodes)
    return (
        f"{label:<22}{summary['rms_acc']:>9.4f}{summary['peak_acc']:>9.4f}"
        f"{summary['peak_rsd']:>9.4f}{summary['peak_rtf']:>9.4f}{failures:>6d}"
        f"{summary['max_peak_rtf']:>9.4f}{lifted:>8d}{summary['rms_force_rate']:>9.0f}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--family", default="lqr,dlqr", help="comma-separated: lqr, dlqr, mpc, mpc-preview")
    parser.add_argument("--values", default=None, help="comma-separated knob values (default: the family's)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--road", default=None)
    parser.add_argument("--speed", type=float, default=None)
    parser.add_argument("--env-kwargs", default="{}", help="JSON object passed to gym.make")
    parser.add_argument("--weights", default="{}", help='dlqr/mpc: the other ride weights, e.g. {"tire": 1e5}')
    parser.add_argument("--exact-preview", type=float, default=None, help="seconds of exact preview for mpc-preview")
    parser.add_argument(
        "--true-state", action="store_true", help="feed every law the true state in place of the estimate (diagnostic)"
    )
    parser.add_argument(
        "--force-cutoff",
        type=float,
        default=None,
        help="pass every law's force through a first-order low-pass at this cut-off, Hz (baselines.ForceLowPass)",
    )
    parser.add_argument(
        "--rate-weight",
        type=float,
        default=None,
        help="the MPC families: the move-suppression weight r_rate, N^-2 s^2 (baselines.mpc.MPC's rate_weight)",
    )
    parser.add_argument(
        "--robustness",
        type=int,
        default=0,
        metavar="N",
        help="also run each member in the robustness suite over N episodes, beside passive and dlqr (0: no)",
    )
    args = parser.parse_args(argv)
    if args.robustness < 0:
        parser.error(f"--robustness must be >= 0 episodes, got {args.robustness}")
    if args.exact_preview is not None and args.rate_weight is not None:
        parser.error("--exact-preview builds mpc-preview with its default settings: it does not take --rate-weight")
    env_kwargs = json.loads(args.env_kwargs)
    weights = json.loads(args.weights)
    for key in ("road", "speed"):
        if getattr(args, key) is not None:
            env_kwargs[key] = getattr(args, key)
    seeds = f"seeds {args.seed}..{args.seed + args.episodes - 1}"
    low_pass = f"; force low-pass {args.force_cutoff:g} Hz" if args.force_cutoff is not None else ""
    rate = f"; rate weight {args.rate_weight:g}" if args.rate_weight is not None else ""
    families = [name.strip() for name in args.family.split(",")]
    try:
        members = {name: family(name, weights, args.rate_weight) for name in families}
    except ValueError as exc:
        parser.error(str(exc))
    print(f"env kwargs {env_kwargs}; weights {weights}; {args.episodes} episodes, {seeds}{low_pass}{rate}")
    header = f"{'member':<22}{'RMS acc':>9}{'pk acc':>9}{'pk RSD':>9}{'pk RTF':>9}{'fail':>6}"
    header += f"{'max RTF':>9}{'lifted':>8}{'F rate':>9}"
    passive = evaluate("passive", Passive.from_env, env_kwargs=env_kwargs, episodes=args.episodes, seed=args.seed)
    print(header)
    print(row("passive", passive))
    for name in families:
        member, values = members[name]
        if args.values:
            values = tuple(float(v) for v in args.values.split(","))
        batch_size: int | None = 256
        for value in values:
            factory = member(value)
            if args.exact_preview is not None and name == "mpc-preview":
                factory = _exact_preview_factory(CONTROLLERS["mpc-preview"], value, args.exact_preview, weights)
                batch_size = None
            if args.true_state:
                factory = _true_state_factory(factory)
                batch_size = None
            if args.force_cutoff is not None:
                factory = _low_pass_factory(factory, args.force_cutoff)
            result = evaluate(
                name, factory, env_kwargs=env_kwargs, episodes=args.episodes, seed=args.seed, batch_size=batch_size
            )
            print(row(f"{name} {value:g}", result), flush=True)
            if args.robustness:
                suite_of(f"{name} {value:g}", factory, env_kwargs, args.robustness, batch_size)


def suite_of(
    label: str, factory: Callable[[Any], Any], env_kwargs: dict[str, Any], episodes: int, batch_size: int | None
) -> None:
    """The robustness suite (default ranges and roads) for one member beside passive and the default dlqr.

    The member drives the env of ``env_kwargs`` less its road (the suite's roads are the paper road
    and ISO C); passive and dlqr drive the suite's own env, as in ``evaluate.py --suite robustness``.
    """
    from susp_gym.robustness import format_table, run_suite

    own = {k: v for k, v in env_kwargs.items() if k not in ("road", "speed", "road_options")}
    policies = {"passive": Passive.from_env, "dlqr": CONTROLLERS["dlqr"].from_env, label: factory}
    result = run_suite(policies, episodes=episodes, policy_env_kwargs={label: own}, batch_size=batch_size)
    print(format_table(result), flush=True)


if __name__ == "__main__":
    main()

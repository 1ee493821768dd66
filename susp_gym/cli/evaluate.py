"""Score policies, classical or learned, on one set of metrics, beside the paper's numbers (``susp-evaluate``).

    python evaluate.py --policy all --episodes 10 --seed 0 --out results
    python evaluate.py --policy pismc,lqr --env-kwargs '{"noise": false}'
    python evaluate.py --policy sac,ppo,runs/<run>/best_model.zip --episodes 5
    python evaluate.py --suite robustness --episodes 1000 --out results
    python evaluate.py --policy all --road iso8608-C --speed 20 --episodes 5
    python evaluate.py --policy oracle,lqr --oracle-rsd 0.172 --env-kwargs '{"noise": false}'
    python evaluate.py --front lqr,skyhook,pismc --episodes 10 --out fronts
    python evaluate.py --front lqr,sac,ppo --front-values lqr=10,100,1000 --out fronts

Every policy goes through :func:`susp_gym.evaluation.evaluate`: the same env, the
same noise seeds (``seed, seed + 1, ...``), the same metrics. A policy whose
observation needs more than the env gives (a road preview; a saved agent's
filter) drives the same road, car and noise with those options added
(:func:`observation_options`), and a note under the table says so. ``--out DIR`` writes
``metrics.json`` and ``metrics.csv`` (mean and standard deviation over episodes per
policy) and the paper's Figures 2-6 as PNG (first episode of each policy).
``--road`` and ``--speed`` choose the road (``docs/ROADS_AND_COMFORT.md``); the
episode seed also fixes a random road's realisation, so every policy drives the
same roads. The tables and figure titles name the road.

``--front`` sweeps each family's tuning knob (``docs/FRONTS.md``) and writes
``fronts.json`` and ``front.png``: RMS body acceleration against peak RSD, one
curve per family, passive and the named agents as points, the clairvoyant
oracle's frontier as the limit. Every table has a ``gap`` column: the policy's
RMS over the oracle's at the same peak RSD, where the oracle is defined (a road
known in advance, the ``oracle`` extra installed or its frontier cached).

``--policy oracle`` adds the clairvoyant oracle as a row, ``oracle(rsd<=R)`` for
``--oracle-rsd R`` (:mod:`susp_gym.oracle`): not a controller but the optimal
open-loop forces for the known road and the exact state, a bound on every row.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

import susp_gym  # noqa: F401  (registers the env)
from agents import load_agent, shipped_agents
from agents.features import describe_observation, observation_needs, residual_class
from baselines import CONTROLLERS
from baselines.mpc import DEFAULT_PREVIEW_HORIZON
from susp_gym import fronts, oracle, robustness
from susp_gym.envs.config import EnvConfig
from susp_gym.evaluation import EvaluationResult, Policy, evaluate
from susp_gym.report import format_comfort, format_table2, format_table3, write_metrics
from susp_gym.road import ROAD_NAMES, PaperRoad
from susp_gym.validation import check_output_dir, parse_json_object


def policy_names() -> list[str]:
    """Every name ``--policy`` accepts besides ``all`` and a path to a saved agent: controllers, then shipped agents."""
    return [*CONTROLLERS, *shipped_agents()]


def resolve_policy(
    name: str,
    trust_model: bool = False,
    oracle_rsd: float | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Callable[[gym.Env], Policy]:
    """The single place where a ``--policy`` name becomes a factory ``env -> policy``.

    A classical controller is built from the env's public description (nominal
    model, control period, force limit). A saved agent is loaded here, once, so
    that a file that cannot be read safely is refused before any episode runs
    (``trust_model`` allows full loading). ``oracle`` is the clairvoyant oracle
    for the road of ``env_kwargs`` with peak |RSD| <= ``oracle_rsd``, checked
    here (it solves, or reads its cache, when the factory is first called).
    Extend here for other kinds of policies.
    """
    if name == fronts.ORACLE:
        return oracle.OracleFactory(env_kwargs, oracle.DEFAULT_MAX_RSD if oracle_rsd is None else oracle_rsd)
    if name in CONTROLLERS:
        cls = CONTROLLERS[name]
        return lambda env: cls.from_env(env)
    # A trained agent (agents/trained/<name>.zip, a model saved by train.py, or an exported .onnx):
    # it sees the same observations; loading needs torch and stable-baselines3, or onnxruntime.
    if name in shipped_agents() or name.endswith((".zip", ".onnx")):
        if name not in shipped_agents() and not Path(name).is_file():
            raise ValueError(f"no saved agent at {name!r}")
        if name.endswith(".onnx"):
            if importlib.util.find_spec("onnxruntime") is None:
                raise ValueError(f"cannot load {name!r}: {ONNX_NEED}")
        elif not agents_available():
            raise ValueError(f"cannot load {name!r}: {AGENTS_NEED}")
        agent = _load_agent_once(name, trust_model)
        # A residual agent builds its base law from each env's nominal model; the others are env-free.
        return lambda env: agent.with_env(env)
    raise ValueError(
        f"unknown policy {name!r}; choose from {[*policy_names(), 'all']} or give a path to a model .zip or .onnx"
    )


_AGENTS: dict[tuple[str, bool], Policy] = {}


def _load_agent_once(name: str, trust_model: bool) -> Policy:
    """Load a saved agent (once per process): its errors, an untrusted file's included, as ``ValueError``."""
    key = (str(Path(name).resolve()) if name.endswith((".zip", ".onnx")) else name, trust_model)
    if key not in _AGENTS:
        try:
            _AGENTS[key] = load_agent(name, trust=trust_model)
        except FileNotFoundError as exc:
            raise ValueError(str(exc)) from exc
    return _AGENTS[key]


def agents_available() -> bool:
    """Whether the trained agents can be loaded: they need the ``train`` extra (stable-baselines3, torch)."""
    return all(importlib.util.find_spec(m) is not None for m in ("torch", "stable_baselines3"))


AGENTS_NEED = "trained agents need torch and stable-baselines3: pip install -e '.[train]'"
ONNX_NEED = "ONNX policies need onnxruntime: pip install -e '.[onnx]'"


def parse_policies(text: str, env_kwargs: dict[str, Any] | None = None) -> list[str]:
    """``all`` or a comma-separated list of names, in the given order, without repeats.

    ``all`` leaves the shipped agents out, with a note, when torch or stable-baselines3 is missing;
    given the env kwargs, also the policies whose observation clashes with them
    (:func:`observation_options`; a note for agents), and the controllers whose optional packages
    are missing (mpc: osqp).
    """
    if text == "all":
        names = policy_names()
        if not agents_available() and shipped_agents():
            print(f"note: skipping {', '.join(shipped_agents())}: {AGENTS_NEED}", file=sys.stderr)
            names = list(CONTROLLERS)
        if env_kwargs is not None:
            names = [n for n in names if _can_run(n, env_kwargs)]
    else:
        names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--policy needs a name or 'all', got {text!r}")
    return list(dict.fromkeys(names))


def _agent_memory(name: str, trust_model: bool = False) -> Any:
    """The memory spec of a saved agent (loaded once), or None: not an agent, its runtime missing, or none kept.

    Without torch (or onnxruntime) :func:`resolve_policy` says what to install; an ONNX file exported
    without a spec has a 4-column input, which it checks itself.
    """
    if not (name in shipped_agents() or name.endswith((".zip", ".onnx"))):
        return None
    if name.endswith(".onnx"):
        if importlib.util.find_spec("onnxruntime") is None:
            return None
    elif not agents_available():
        return None
    return getattr(_load_agent_once(name, trust_model), "memory", None)


def observation_options(name: str, env_kwargs: dict[str, Any], trust_model: bool = False) -> dict[str, Any]:
    """The env options policy ``name``'s observation needs that ``env_kwargs`` does not give (``{}``: none).

    A controller with ``requires_preview`` needs a road preview (``mpc.DEFAULT_PREVIEW_HORIZON`` when none is
    given), one with ``required_filter`` that filter's estimate; a saved agent needs the preview and the filter
    of its memory spec (:func:`agents.features.observation_needs`). The policy then drives the same road, car
    and noise seeds with these options added. ``ValueError`` when ``env_kwargs`` sets one of them to something
    else (or the agent's preview needs another control period ``dt``, which is not an observation option).
    """
    cfg = EnvConfig.from_kwargs(dict(env_kwargs))
    cls = CONTROLLERS.get(name)
    if cls is not None:
        need: dict[str, Any] = {}
        if getattr(cls, "requires_preview", False) and not cfg.preview_steps:
            if "preview_seconds" in env_kwargs:
                raise ValueError(f"{name} needs road preview: give preview_seconds > 0 in --env-kwargs")
            need["preview_seconds"] = DEFAULT_PREVIEW_HORIZON
        required = cls.required_filter
        if required is not None and cfg.filter != required:
            if "filter" in env_kwargs:
                raise ValueError(
                    f"{name} observes the {required!r} filter's estimate: give filter {required!r} in --env-kwargs "
                    f"(got {cfg.filter!r})"
                )
            need["filter"] = required
        return need
    spec = _agent_memory(name, trust_model)
    if spec is None:
        return {}
    need = observation_needs(spec, cfg.filter, cfg.preview_steps, cfg.dt)
    if need and (set(need) & set(env_kwargs) or "dt" in need):
        raise ValueError(f"{name} observes {describe_observation(need)}: give '{json.dumps(need)}' in --env-kwargs")
    return need


MPC_INSTALL = "pip install -e '.[mpc]'"  # the extra of every requires_modules today (osqp, baselines.mpc)


def _missing_modules(name: str, trust_model: bool = False) -> list[str]:
    """The optional packages policy ``name`` needs and this install lacks (a controller's, an agent's base law's)."""
    cls = CONTROLLERS.get(name)
    if cls is None:
        spec = _agent_memory(name, trust_model)
        cls = residual_class(spec) if spec is not None else None
    return [m for m in getattr(cls, "requires_modules", ()) if importlib.util.find_spec(m) is None]


def check_observations(
    names: list[str], env_kwargs: dict[str, Any], one_env: bool = False, trust_model: bool = False
) -> dict[str, Any]:
    """Each policy's :func:`observation_options`; a clash or a missing package raises ``ValueError``.

    ``one_env``: every policy must drive ``env_kwargs`` as it is (a front), so a needed option raises too.
    """
    options = {n: observation_options(n, env_kwargs, trust_model) for n in names}
    for n, need in options.items():
        missing = _missing_modules(n, trust_model)
        if missing:
            raise ValueError(f"{n} needs {', '.join(missing)}: {MPC_INSTALL}")
        if one_env and need:
            raise ValueError(
                f"{n} observes {describe_observation(need)}: a front's members share one env, so give "
                f"'{json.dumps(need)}' in --env-kwargs"
            )
    return options


def _can_run(name: str, env_kwargs: dict[str, Any]) -> bool:
    """Whether ``--policy all`` keeps ``name`` on this env (its observation, its optional packages)."""
    try:
        observation_options(name, env_kwargs)
    except ValueError as exc:
        print(f"note: skipping {name}: {exc}", file=sys.stderr)
        return False
    missing = _missing_modules(name)
    if missing:
        print(f"note: skipping {name}: needs {', '.join(missing)} ({MPC_INSTALL})", file=sys.stderr)
    return not missing


def observation_note(options: dict[str, dict[str, Any]]) -> str:
    """One line per set of added env options: which policies drove an env with them, and why."""
    groups: dict[str, list[str]] = {}
    for name, need in options.items():
        if need:
            groups.setdefault(json.dumps(need, sort_keys=True), []).append(name)
    return "\n".join(
        f"{', '.join(names)}: on the same road, car and noise seeds with {added} added to the env "
        "(what their observation needs)"
        for added, names in groups.items()
    )


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """The ``--env-kwargs`` JSON object (``{}`` when absent)."""
    return parse_json_object("--env-kwargs", text, '{"noise": false}')


def apply_road_options(env_kwargs: dict[str, Any], road: str | None, speed: float | None) -> dict[str, Any]:
    """Merge ``--road`` and ``--speed`` into the env kwargs (a clash with ``--env-kwargs`` raises ``ValueError``)."""
    out = dict(env_kwargs)
    for key, value in (("road", road), ("speed", speed)):
        if value is None:
            continue
        if key in out:
            raise ValueError(f"give the {key} either with --{key} or in --env-kwargs, not both")
        out[key] = value
    return out


def run(
    names: list[str],
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    progress: bool = True,
    factories: dict[str, Callable[[gym.Env], Policy]] | None = None,
    policy_env_kwargs: dict[str, dict[str, Any]] | None = None,
) -> list[EvaluationResult]:
    """Evaluate each named policy over ``episodes`` seeds, with a progress bar over all episodes.

    ``policy_env_kwargs`` adds options to one policy's env (:func:`observation_options`).
    """
    from tqdm import tqdm

    added = policy_env_kwargs or {}
    made = factories or {}
    pairs = [(n, made[n] if n in made else resolve_policy(n)) for n in names]
    results = []
    with tqdm(total=len(pairs) * episodes, unit="episode", disable=not progress or None) as bar:
        for name, factory in pairs:
            bar.set_description(name)
            kwargs = {**env_kwargs, **added.get(name, {})}
            res = evaluate(name, factory, env_kwargs=kwargs, episodes=episodes, seed=seed, progress=bar.update)
            results.append(res)
    return results


def parse_front_values(items: list[str] | None) -> dict[str, tuple[float, ...]]:
    """``--front-values FAMILY=V1,V2,...`` (repeatable) as ``{family: values}``."""
    out: dict[str, tuple[float, ...]] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--front-values needs FAMILY=V1,V2,..., got {item!r}")
        try:
            values = tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise ValueError(f"--front-values {name}: the values must be numbers, got {text!r}") from None
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError(f"--front-values {name}: give one or more finite numbers, got {text!r}")
        out[name] = values
    return out


def front_plan(
    text: str, values: dict[str, tuple[float, ...]], trust_model: bool, env_kwargs: dict[str, Any] | None = None
) -> tuple[list[tuple[str, Any, tuple[float, ...] | None]], dict[str, Callable[[gym.Env], Policy]]]:
    """The families and the single points ``--front`` names, checked before any episode runs.

    A controller with a tuning knob is a family; any other policy name (passive, ``lqr-sdre``, a shipped agent,
    a saved model) is a point. ``passive`` is always a point.
    """
    env_kwargs = env_kwargs or {}
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--front needs one or more family or policy names, got {text!r}")
    families: list[tuple[str, Any, tuple[float, ...] | None]] = []
    points: dict[str, Callable[[gym.Env], Policy]] = {"passive": resolve_policy("passive")}
    check_observations(list(dict.fromkeys(names)), env_kwargs, one_env=True, trust_model=trust_model)
    for name in dict.fromkeys(names):
        cls = CONTROLLERS.get(name)
        if cls is not None and cls.front_knob is not None:
            vals = values.get(name)
            for v in vals or ():
                cls.front_member(v)  # a bad knob value fails now
            families.append((name, cls, vals))
        elif name != fronts.ORACLE:
            points[name] = resolve_policy(name, trust_model)
    unknown = set(values) - {f[0] for f in families}
    if unknown:
        raise ValueError(f"--front-values names {sorted(unknown)}, which are not families in --front {text!r}")
    return families, points


def run_fronts(
    families: list[tuple[str, Any, tuple[float, ...] | None]],
    points: dict[str, Callable[[gym.Env], Policy]],
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    oracle: fronts.Front | None,
    progress: bool = True,
) -> list[fronts.Front]:
    """Evaluate every family member and point (a progress bar over all episodes), then their gaps."""
    from tqdm import tqdm

    n_points = sum(len(cls.front_values if vals is None else vals) for _, cls, vals in families) + len(points)
    out = []
    with tqdm(total=n_points * episodes, unit="episode", disable=not progress or None) as bar:
        for name, cls, vals in families:
            bar.set_description(name)
            out.append(fronts.family_front(name, cls, env_kwargs, episodes, seed, vals, progress=bar.update))
        bar.set_description("points")
        out.append(fronts.single_points("points", points, env_kwargs, episodes, seed, progress=bar.update))
    if oracle is not None:
        out.append(oracle)
    fronts.add_gaps(out, oracle)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--policy",
        default="all",
        help=f"'all' or comma-separated names from {policy_names()} (default: all); "
        "'oracle' adds the clairvoyant oracle's row (see --oracle-rsd)",
    )
    parser.add_argument("--episodes", type=int, default=1, help="noise realisations per policy (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")
    parser.add_argument("--env-kwargs", default=None, help="JSON object passed to gym.make")
    parser.add_argument(
        "--road",
        default=None,
        help=f"road: one of {list(ROAD_NAMES)} or a CSV file of time (s), height (m) (default: paper)",
    )
    parser.add_argument("--speed", type=float, default=None, help="driving speed, m/s (default: 20)")
    parser.add_argument("--out", type=Path, default=None, help="directory for metrics.json, metrics.csv, figures")
    parser.add_argument("--no-figures", action="store_true", help="with --out, skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument(
        "--trust-model",
        action="store_true",
        help="allow full stable-baselines3/pickle loading of saved agents; this RUNS CODE from the model's files, "
        "so use it only for files whose author you trust (default: weights and JSON only)",
    )
    parser.add_argument(
        "--suite",
        choices=["robustness"],
        default=None,
        help="robustness: the policies over --episodes parameter draws and roads, relative to passive "
        "(writes robustness.json and robustness.png to --out, default '.')",
    )
    parser.add_argument(
        "--roads",
        default=",".join(robustness.DEFAULT_ROADS),
        help="with --suite: comma-separated roads cycled over the episodes (default: %(default)s)",
    )
    parser.add_argument(
        "--front",
        default=None,
        metavar="FAMILY[,FAMILY...]",
        help="sweep each family's tuning knob and write fronts.json and front.png to --out (default 'fronts'); "
        f"families: {[n for n, c in CONTROLLERS.items() if c.front_knob]}; other policy names are single points",
    )
    parser.add_argument(
        "--front-values",
        action="append",
        default=None,
        metavar="FAMILY=V1,V2,...",
        help="with --front: the knob values of one family (repeatable; default: each family's own)",
    )
    parser.add_argument(
        "--solve-oracle",
        action="store_true",
        help="compute the oracle's frontier for the gap column when it is not cached (minutes; needs the oracle "
        "extra); the paper road's at the defaults ships with the package",
    )
    parser.add_argument(
        "--no-oracle",
        action="store_true",
        help="leave the clairvoyant oracle out: no frontier in --front, no gap column",
    )
    parser.add_argument(
        "--oracle-rsd",
        type=float,
        default=None,
        metavar="R",
        help="with --policy oracle: the oracle's peak |RSD| bound, in (0, 1] (default: 1.0); its row is oracle(rsd<=R)",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.front is not None:
        return _main_front(parser, args)
    try:
        env_kwargs = apply_road_options(parse_env_kwargs(args.env_kwargs), args.road, args.speed)
        if args.suite is None:
            road = EnvConfig.from_kwargs(env_kwargs).road  # validates the road before any episode runs
        elif args.road is not None:
            raise ValueError("--road names one road; with --suite, list the roads with --roads")
        else:
            roads = [r.strip() for r in args.roads.split(",") if r.strip()]
            robustness.check_suite_options(roads, env_kwargs)
        out = args.out if args.out is not None or args.suite is None else Path(".")
        if out is not None:
            check_output_dir("--out", out)
        names = parse_policies(args.policy, env_kwargs)
        added = check_observations(names, env_kwargs, trust_model=args.trust_model)
        if args.oracle_rsd is not None and fronts.ORACLE not in names:
            raise ValueError("--oracle-rsd is the bound of --policy oracle; add oracle to --policy")
        if args.suite is not None and fronts.ORACLE in names:
            raise ValueError("--policy oracle needs one known road and car; the suite draws them: leave it out")
        factories = {
            oracle_label(n, args.oracle_rsd): resolve_policy(n, args.trust_model, args.oracle_rsd, env_kwargs)
            for n in names
        }
        added = {oracle_label(n, args.oracle_rsd): v for n, v in added.items()}
        names = list(factories)
    except ValueError as exc:
        parser.error(str(exc))
    note = observation_note(added)
    if args.suite == "robustness":
        if "passive" not in names:  # the suite's reference
            names.insert(0, "passive")
        factories = {n: resolve_policy(n, args.trust_model) for n in names}
        robustness.run_cli(
            factories,
            args.episodes,
            args.seed,
            roads,
            env_kwargs,
            out,
            progress=not args.no_progress,
            policy_env_kwargs=added,
        )
        if note:
            print(note)
        return 0
    limit, oracle_note = (None, "") if args.no_oracle else fronts.oracle_for_gaps(env_kwargs, args.solve_oracle)
    results = run(
        names,
        env_kwargs,
        args.episodes,
        args.seed,
        progress=not args.no_progress,
        factories=factories,
        policy_env_kwargs=added,
    )
    if not args.no_oracle:
        for res in results:
            s = res.summary
            s["gap"] = fronts.gap(s["rms_acc"], s["peak_rsd"], limit) if limit is not None else math.nan
    road_label = road.describe()
    paper_road = isinstance(road, PaperRoad)
    print(f"road: {road_label}; {args.episodes} episode(s), seeds {args.seed}..{args.seed + args.episodes - 1}\n")
    print(format_table3(results, show_paper=paper_road))
    if note:
        print(note)
    if oracle_note:
        print(oracle_note)
    for label, factory in factories.items():
        if hasattr(factory, "note"):  # the oracle's row: say what it is
            print(factory.note(label))
    print()
    print(format_comfort(results))
    print()
    estimator = next((r for r in results if r.name == "pismc"), results[0])
    print(format_table2(estimator, show_paper=paper_road))
    if args.out is not None:
        written = write_metrics(results, args.out, meta={"road": road_label}, paper_road=paper_road)
        if not args.no_figures:
            from susp_gym.figures import save_figures

            written += save_figures(results, args.out, road_label=road_label)
        print()
        for path in written:
            print(f"wrote {path}")
    return 0


def oracle_label(name: str, oracle_rsd: float | None) -> str:
    """A policy's row name: ``oracle(rsd<=R)`` for the oracle, the name itself otherwise."""
    if name != fronts.ORACLE:
        return name
    return f"oracle(rsd<={oracle.DEFAULT_MAX_RSD if oracle_rsd is None else oracle_rsd:g})"


def _main_front(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """``--front``: every family's sweep, the points and the oracle's frontier; table, fronts.json, front.png."""
    try:
        if args.suite is not None:
            raise ValueError("--front and --suite are separate runs; give one of them")
        env_kwargs = apply_road_options(parse_env_kwargs(args.env_kwargs), args.road, args.speed)
        road = EnvConfig.from_kwargs(env_kwargs).road
        out = args.out if args.out is not None else Path("fronts")
        check_output_dir("--out", out)
        families, points = front_plan(args.front, parse_front_values(args.front_values), args.trust_model, env_kwargs)
        if not args.no_oracle:
            fronts.check_oracle(env_kwargs)  # a road without a known profile, a missing solver: before any work
    except ValueError as exc:
        parser.error(str(exc))
    limit = None if args.no_oracle else fronts.oracle_front_for(env_kwargs, progress=not args.no_progress)
    result = run_fronts(families, points, env_kwargs, args.episodes, args.seed, limit, progress=not args.no_progress)
    road_label = road.describe()
    print(
        f"road: {road_label}; {args.episodes} episode(s) per point, seeds {args.seed}..{args.seed + args.episodes - 1}"
    )
    print(fronts.format_fronts(result))
    meta = {"road": road_label, "episodes": args.episodes, "seed": args.seed, "env_kwargs": env_kwargs}
    written = fronts.write_fronts(result, out, meta=meta, figure=not args.no_figures)
    print()
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

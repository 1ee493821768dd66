"""The one evaluation path: roll a policy out, record the episode, score it.

Any object with stable-baselines3's ``predict`` (a classical controller from
``baselines/``, a trained agent) is run through :func:`rollout` and scored by
:func:`susp_gym.metrics.episode_metrics`, so every number in a table comes
from the same code.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from susp_gym import core, episode_steps
from susp_gym.envs.episode import physics_records
from susp_gym.metrics import Trajectory, aggregate, episode_metrics

# The step quantities an env's info carries under the names of the kernel's record (core.STEP_RECORD).
RECORDED: tuple[str, ...] = ("road", "body_acc", "force", "rsd", "rtf", "measurement")


class Policy(Protocol):
    """stable-baselines3's ``PolicyPredictor`` protocol."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]: ...


def rollout(env: gym.Env, policy: Policy, seed: int | None = None, deterministic: bool = True) -> Trajectory:
    """Run one episode of ``policy`` on ``env`` and record it, at the control rate and on the physics grid.

    Args:
        env: A ``QuarterCarActive-v0`` env (wrapped or not).
        policy: Anything with ``predict``.
        seed: Passed to ``env.reset``; it fixes the noise realisation.
        deterministic: Passed to ``predict``.
    """
    base = env.unwrapped
    n_max = base.config.n_steps
    state = np.empty((n_max, 4))
    estimate = np.empty((n_max, 4))
    steps = np.zeros(n_max, dtype=core.STEP_RECORD)
    physics = np.zeros((n_max, base.config.n_sub, 3))
    obs, reset_info = env.reset(seed=seed)
    policy_state = None
    episode_start = np.ones((1,), dtype=bool)
    n = 0
    failed = False
    diverged = False
    while n < n_max:
        action, policy_state = policy.predict(
            obs, state=policy_state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action)
        state[n] = info["state"]
        estimate[n] = obs[:4]  # the filter estimate; a road preview follows it
        rec = steps[n]
        for key in RECORDED:
            rec[key] = info[key]
        rec["reward"] = reward
        physics[n] = info["physics"]
        n += 1
        if terminated:
            failed = True
            diverged = bool(info["diverged"])
            break
        if truncated:
            break
    return Trajectory.from_steps(
        base.dt,
        state[:n],
        estimate[:n],
        steps[:n],
        failed=bool(failed),
        relative_estimate=base.filter_mode == "road_free",
        physics=physics_records(physics[:n].reshape(-1, 3)),
        physics_dt=base.config.h,
        extra={"diverged": diverged, "params": reset_info.get("params")},
    )


@dataclass
class EvaluationResult:
    """Per-episode metrics, their aggregate, and the first episode's trajectory (for figures)."""

    name: str
    episodes: list[dict[str, float]]
    summary: dict[str, float]
    trajectory: Trajectory
    env_kwargs: dict[str, Any] = field(default_factory=dict)  # the env's gym.make options


def run_episodes(
    make_policy: Callable[[gym.Env], Policy],
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any] | None = None,
    env_id: str = "QuarterCarActive-v0",
    progress: Callable[[int], None] | None = None,
    batch_size: int | None = 256,
) -> Iterator[Trajectory]:
    """One episode of the policy per seed, in order: the one evaluation loop (:func:`evaluate`, the robustness suite).

    Several episodes run as the cars of the batched env, ``batch_size`` at a
    time, through :func:`rollout_batch`: car ``i`` is the single env seeded
    ``seeds[i]``, so the episodes are :func:`rollout`'s (to float rounding in a
    learned policy's batched forward pass). The episode is as long as the road
    (``max_episode_steps`` from :func:`susp_gym.episode_steps` unless given).

    Args:
        make_policy: Builds the policy from a single env (a controller reads the
            env's nominal model, ``dt`` and ``max_force``; an agent ignores it).
        seeds: One ``reset`` seed per episode.
        env_kwargs: Passed to ``gym.make``.
        env_id: Registered env id.
        progress: Called with the number of episodes just finished.
        batch_size: Most cars per batched run; ``None`` runs the episodes one by one
            in a single env (for a policy that cannot take a batch of observations).
    """
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1):
        raise ValueError(f"batch_size must be None or an integer >= 1, got {batch_size!r}")
    seeds = [int(s) for s in seeds]
    kwargs = dict(env_kwargs or {})
    # The registered TimeLimit is 1500 steps; a longer episode (shorter dt, longer road) needs its own.
    kwargs.setdefault("max_episode_steps", episode_steps(**kwargs))
    env = gym.make(env_id, **kwargs)
    try:
        policy = make_policy(env)
        batched = batch_size is not None and len(seeds) > 1 and gym.spec(env_id).vector_entry_point is not None
        chunk = batch_size if batched else 1
        for start in range(0, len(seeds), chunk):
            part = seeds[start : start + chunk]
            if batched:
                envs = gym.make_vec(env_id, num_envs=len(part), vectorization_mode="vector_entry_point", **kwargs)
                trajectories = rollout_batch(envs, policy, seed=part)
                envs.close()
            else:
                trajectories = [rollout(env, policy, seed=part[0])]
            if progress is not None:
                progress(len(trajectories))
            yield from trajectories
    finally:
        env.close()


def evaluate(
    name: str,
    make_policy: Callable[[gym.Env], Policy],
    env_kwargs: dict[str, Any] | None = None,
    episodes: int = 1,
    seed: int = 0,
    env_id: str = "QuarterCarActive-v0",
    progress: Callable[[int], None] | None = None,
    batch_size: int | None = 256,
) -> EvaluationResult:
    """Score a policy over ``episodes`` noise realisations with seeds ``seed, seed + 1, ...`` (:func:`run_episodes`).

    Args:
        name: Label of the policy in tables.
        make_policy: Builds the policy from the env (a controller reads the env's
            nominal model, ``dt`` and ``max_force``; an agent ignores it).
        env_kwargs: Passed to ``gym.make``.
        episodes: Number of episodes (noise realisations), >= 1.
        seed: Seed of the first episode.
        env_id: Registered env id.
        progress: Called with the number of episodes finished (a progress bar's ``update``).
        batch_size: Most cars per batched run; ``None`` runs the episodes one by one
            in a single env (for a policy that cannot take a batch of observations).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    rows: list[dict[str, float]] = []
    first: Trajectory | None = None
    for traj in run_episodes(
        make_policy, range(seed, seed + episodes), env_kwargs, env_id=env_id, progress=progress, batch_size=batch_size
    ):
        rows.append(episode_metrics(traj))
        if first is None:
            first = traj
    assert first is not None
    return EvaluationResult(
        name=name, episodes=rows, summary=aggregate(rows), trajectory=first, env_kwargs=dict(env_kwargs or {})
    )


def rollout_batch(envs: Any, policy: Policy, seed: int | Sequence[int], deterministic: bool = True) -> list[Trajectory]:
    """One episode per car of a batched env (``QuarterCarVectorEnv``), recorded like :func:`rollout`.

    Car ``i`` is reset with seed ``seed + i`` (or ``seed[i]``), which makes its
    episode the one a single env reset with that seed runs, step for step; the
    policy sees the whole batch at once. A car whose episode has ended is left
    out of the record (its autoreset step is not recorded).

    Args:
        envs: A ``QuarterCarVectorEnv`` (``NEXT_STEP`` autoreset).
        policy: Anything with a batched ``predict`` (observations of shape (n, 4)).
        seed: First seed, or one seed per car.
        deterministic: Passed to ``predict``.
    """
    base = envs.unwrapped if hasattr(envs, "unwrapped") else envs
    n_cars = base.num_envs
    n_max = base.max_episode_steps
    seeds = [int(seed) + i for i in range(n_cars)] if np.isscalar(seed) else [int(s) for s in seed]
    state = np.empty((n_max, n_cars, 4))
    estimate = np.empty((n_max, n_cars, 4))
    steps = np.zeros((n_max, n_cars), dtype=core.STEP_RECORD)
    physics = np.zeros((n_max, n_cars, base.config.n_sub, 3))
    obs, reset_info = envs.reset(seed=seeds)
    params = list(reset_info["params"])
    length = np.zeros(n_cars, dtype=np.int64)
    failed = np.zeros(n_cars, dtype=bool)
    diverged = np.zeros(n_cars, dtype=bool)
    running = np.ones(n_cars, dtype=bool)
    policy_state = None
    episode_start = np.ones((n_cars,), dtype=bool)
    k = 0
    while running.any() and k < n_max:
        action, policy_state = policy.predict(
            obs, state=policy_state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros((n_cars,), dtype=bool)
        obs, reward, terminated, truncated, info = envs.step(action)
        state[k] = info["state"]
        estimate[k] = obs[:, :4]  # the filter estimates; a road preview follows them
        rec = steps[k]
        for key in RECORDED:
            rec[key] = info[key]
        rec["reward"] = reward
        physics[k] = info["physics"]
        k += 1
        length[running] = k
        ended = running & (terminated | truncated)
        failed |= running & terminated
        diverged |= running & info["diverged"]
        running &= ~ended
    # Copies: each car's record must not keep the whole batch's arrays alive.
    return [
        Trajectory.from_steps(
            base.dt,
            state[: length[i], i].copy(),
            estimate[: length[i], i].copy(),
            steps[: length[i], i].copy(),
            failed=bool(failed[i]),
            relative_estimate=base.filter_mode == "road_free",
            physics=physics_records(physics[: length[i], i].reshape(-1, 3)),
            physics_dt=base.config.h,
            extra={"diverged": bool(diverged[i]), "params": params[i]},
        )
        for i in range(n_cars)
    ]

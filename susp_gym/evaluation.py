"""The one evaluation path: roll a policy out, record the episode, score it.

Any object with stable-baselines3's ``predict`` (a classical controller from
``baselines/``, a trained agent) is run through :func:`rollout` and scored by
:func:`susp_gym.metrics.episode_metrics`, so every number in a table comes
from the same code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from susp_gym.envs.config import EnvConfig
from susp_gym.metrics import Trajectory, aggregate, episode_metrics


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
    """Run one episode of ``policy`` on ``env`` and record it at the control rate.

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
    scalars = np.empty((n_max, 6))  # road, body_acc, force, rsd, rtf, reward
    measurement = np.empty((n_max, 2))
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
        estimate[n] = obs
        scalars[n] = (info["road"], info["body_acc"], info["force"], info["rsd"], info["rtf"], reward)
        measurement[n] = info["measurement"]
        n += 1
        if terminated:
            failed = True
            diverged = bool(info["diverged"])
            break
        if truncated:
            break
    return Trajectory(
        dt=base.dt,
        state=state[:n],
        estimate=estimate[:n],
        road=scalars[:n, 0],
        body_acc=scalars[:n, 1],
        force=scalars[:n, 2],
        rsd=scalars[:n, 3],
        rtf=scalars[:n, 4],
        reward=scalars[:n, 5],
        failed=failed,
        extra={"measurement": measurement[:n], "diverged": diverged, "params": reset_info.get("params")},
    )


@dataclass
class EvaluationResult:
    """Per-episode metrics, their aggregate, and the first episode's trajectory (for figures)."""

    name: str
    episodes: list[dict[str, float]]
    summary: dict[str, float]
    trajectory: Trajectory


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
    """Score a policy over ``episodes`` noise realisations with seeds ``seed, seed + 1, ...``.

    Several episodes run as the cars of the batched env, ``batch_size`` at a
    time, through :func:`rollout_batch`: car ``i`` is the single env seeded
    ``seed + i``, so the numbers are :func:`rollout`'s (to float rounding in
    a learned policy's batched forward pass).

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
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1):
        raise ValueError(f"batch_size must be None or an integer >= 1, got {batch_size!r}")
    kwargs = dict(env_kwargs or {})
    # The registered TimeLimit is 1500 steps; a longer episode (shorter dt, longer road) needs its own.
    if "max_episode_steps" not in kwargs:
        kwargs["max_episode_steps"] = EnvConfig.from_kwargs(dict(kwargs)).n_steps
    env = gym.make(env_id, **kwargs)
    policy = make_policy(env)
    rows: list[dict[str, float]] = []
    first: Trajectory | None = None
    batched = batch_size is not None and episodes > 1 and gym.spec(env_id).vector_entry_point is not None
    for start in range(0, episodes, batch_size if batched else 1):
        if batched:
            n = min(batch_size, episodes - start)
            envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
            trajectories = rollout_batch(envs, policy, seed=[seed + start + i for i in range(n)])
            envs.close()
        else:
            trajectories = [rollout(env, policy, seed=seed + start)]
        for traj in trajectories:
            rows.append(episode_metrics(traj))
            if first is None:
                first = traj
        if progress is not None:
            progress(len(trajectories))
    env.close()
    assert first is not None
    return EvaluationResult(name=name, episodes=rows, summary=aggregate(rows), trajectory=first)


def summarize_table(results: Sequence[EvaluationResult], keys: Sequence[str]) -> list[dict[str, Any]]:
    """Rows ``{"policy": name, key: mean, key_std: std, ...}`` for a table or ``metrics.json``."""
    table = []
    for res in results:
        row: dict[str, Any] = {"policy": res.name}
        for k, v in res.summary.items():
            row[k] = v
        table.append(row)
    return table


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
    scalars = np.empty((n_max, n_cars, 6))  # road, body_acc, force, rsd, rtf, reward
    measurement = np.empty((n_max, n_cars, 2))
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
        estimate[k] = obs
        scalars[k] = np.stack([info["road"], info["body_acc"], info["force"], info["rsd"], info["rtf"], reward], axis=1)
        measurement[k] = info["measurement"]
        k += 1
        length[running] = k
        ended = running & (terminated | truncated)
        failed |= running & terminated
        diverged |= running & info["diverged"]
        running &= ~ended
    trajectories = []
    for i in range(n_cars):
        n = length[i]
        trajectories.append(
            Trajectory(
                dt=base.dt,
                state=state[:n, i].copy(),
                estimate=estimate[:n, i].copy(),
                road=scalars[:n, i, 0].copy(),
                body_acc=scalars[:n, i, 1].copy(),
                force=scalars[:n, i, 2].copy(),
                rsd=scalars[:n, i, 3].copy(),
                rtf=scalars[:n, i, 4].copy(),
                reward=scalars[:n, i, 5].copy(),
                failed=bool(failed[i]),
                extra={"measurement": measurement[:n, i].copy(), "diverged": bool(diverged[i]), "params": params[i]},
            )
        )
    return trajectories

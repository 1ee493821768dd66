"""What the single and the batched env share per car: an episode's draws, the noise block, divergence, the preview.

Both envs keep their cars in the arrays of :mod:`susp_gym.core` and step them
with the same kernel; this module holds the Python side they have in common.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numba import njit

from susp_gym import core
from susp_gym.envs.config import OBS_BOUND_POS, OBS_BOUND_VEL, EnvConfig
from susp_gym.kalman import preview_rate_weights
from susp_gym.params import QuarterCarParams
from susp_gym.plant import PHYSICS_RECORD

NOISE_BLOCK = 256  # steps of noise drawn from np_random at once: one draw call instead of 256

OBS_HIGH = np.array([OBS_BOUND_POS, OBS_BOUND_VEL, OBS_BOUND_POS, OBS_BOUND_VEL], dtype=np.float32)
# Scanner-noise numbers drawn per refill and car (rows of preview_steps numbers): one draw call
# every few steps without a block of NOISE_BLOCK rows per car, which a long preview would make large.
PREVIEW_NOISE_NUMBERS = 4096

_BIG = 1e300  # diverged scalars are clipped here: finite, and still obviously absurd
_FLOAT_MAX = np.finfo(np.float64).max
_SANITIZED_OUTPUTS = [core.O.body_acc, core.O.rsd, core.O.rtf, core.O.reward]


def observation_high(preview_steps: int) -> np.ndarray:
    """The observation box's upper bound (float32): :data:`OBS_HIGH`, then ``OBS_BOUND_POS`` per preview sample."""
    return np.concatenate([OBS_HIGH, np.full(preview_steps, OBS_BOUND_POS, dtype=np.float32)])


def preview_generator(rng: np.random.Generator) -> np.random.Generator:
    """The scanner-noise stream of a car whose episodes draw from ``rng``: its bit generator jumped ahead.

    ``rng`` is not advanced, so the car's other draws (road, parameters, sensor
    noise) are the same with the preview on or off; the stream is a function of
    ``rng``'s state, hence of the seed.
    """
    jumped = getattr(rng.bit_generator, "jumped", None)
    if jumped is None:
        raise ValueError(
            f"the preview's noise needs a bit generator with jumped() (PCG64, Gymnasium's), got "
            f"{type(rng.bit_generator).__name__}"
        )
    return np.random.Generator(jumped())


_NO_NOISE = np.zeros((1, 1, 1))  # the kernel's noise block when the preview is exact


@njit(cache=True)
def _preview_kernel(
    st: np.ndarray,
    k_col: int,
    roads: np.ndarray,
    road_index: np.ndarray,
    cars: np.ndarray,
    stride: int,
    last: int,
    noise: np.ndarray,
    noise_j: np.ndarray,
    std: float,
    bound: float,
    out: np.ndarray,
    rate_col: int,
    rate: np.ndarray,
) -> None:
    # RoadPreview.update for the cars `cars`, in one call: a handful of numpy calls per step
    # cost more than the single env's physics. The layout comes in as arguments (k_col), not
    # as globals, which numba's cache of this file would freeze. With the road-preview filter
    # (rate: kalman.preview_rate_weights, else empty) the road velocity it reads goes to st.
    n = out.shape[1]
    for c in range(cars.size):
        i = cars[c]
        ri = road_index[i]
        i0 = stride * int(st[i, k_col])
        z0 = roads[ri, i0]
        jn = noise_j[i]
        for j in range(n):
            p = roads[ri, min(i0 + stride * (j + 1), last)] - z0  # held past the last sample
            if std > 0.0:
                p += std * noise[i, jn, j]
            out[i, j] = min(max(p, -bound), bound)
        if std > 0.0:
            noise_j[i] = jn + 1
        if rate.size > 0:
            w = 0.0
            for j in range(rate.size):
                w += rate[j] * out[i, j]
            st[i, rate_col] = w


class RoadPreview:
    """Each car's road preview: the road ahead relative to the road now, plus scanner noise.

    ``values[i, j - 1]`` is ``z_r(t + j dt) - z_r(t)`` for ``j = 1 .. preview_steps``, ``t``
    the time of car ``i``'s observation, plus ``N(0, preview_std^2)``, clipped to
    ``+-OBS_BOUND_POS``. Past the end of the episode's road the height is held at its
    last value, as :class:`~susp_gym.road.TabulatedRoad` holds past its last sample.
    The road is read from the samples the plant drives on (the physics grid), so the
    preview is exact at ``preview_std = 0``.

    The noise has a stream of its own per car, :func:`preview_generator` of the car's
    generator whenever that generator is new (seeded), drawn in blocks like the
    sensor noise; a new episode discards the rest of its car's block.

    With ``filter="road_preview"`` each update also writes into the car's state
    row the road's mean velocity over the coming period, as the filter reads it
    from this preview (:func:`susp_gym.kalman.preview_rate_weights`).

    Args:
        config: The env's options (``preview_steps > 0``).
        n_cars: Cars of the env.
    """

    def __init__(self, config: EnvConfig, n_cars: int) -> None:
        n = config.preview_steps
        self.std = config.preview_noise_std
        self._stride = 2 * config.n_sub  # road samples per control period (the grid is every h / 2)
        self._last = config.road_samples - 1
        self.values = np.zeros((n_cars, n))
        self._rows = max(1, min(NOISE_BLOCK, PREVIEW_NOISE_NUMBERS // n))
        self._noise = np.zeros((n_cars, self._rows, n)) if self.std > 0 else None
        self._noise_j = np.full(n_cars, self._rows, dtype=np.int64)
        self._rngs: list[np.random.Generator | None] = [None] * n_cars
        # The road-preview filter's road velocity, written into each car's state row at every update.
        self._rate = preview_rate_weights(n, config.dt, self.std)[0] if config.filter == "road_preview" else np.zeros(0)
        self._parents: list[np.random.Generator | None] = [None] * n_cars

    @staticmethod
    def bytes_per_car(config: EnvConfig) -> int:
        """Memory one car's preview takes, bytes (0 when off)."""
        n = config.preview_steps
        return 0 if n == 0 else 8 * n * (1 + max(1, min(NOISE_BLOCK, PREVIEW_NOISE_NUMBERS // n)))

    def restart(self, index: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """New episodes for the cars ``index``, whose generators are ``rngs``: their noise blocks start afresh."""
        if self._noise is not None:
            for i, rng in zip(index, rngs, strict=True):
                if rng is not self._parents[i]:
                    self._rngs[i] = preview_generator(rng)
                    self._parents[i] = rng
        self._noise_j[index] = self._rows

    def update(self, index: np.ndarray, st: np.ndarray, roads: np.ndarray, road_index: np.ndarray) -> None:
        """Set the preview of the cars ``index`` (int array) at their current time (the observation's).

        Args:
            index: Cars to update.
            st: The cars' state rows (layout ``core.S``); their control steps give the time.
            roads: The road bank; car ``i`` drives ``roads[road_index[i]]``.
            road_index: (N,) int.
        """
        if self._noise is not None:
            if index.size == 1:  # the single env: no array operations for one car
                refill = index if self._noise_j[index[0]] >= self._rows else index[:0]
            else:
                refill = index[self._noise_j[index] >= self._rows]
            for i in refill:
                # In place: the same numbers as standard_normal((rows, preview_steps)).
                self._rngs[i].standard_normal(out=self._noise[i])
            self._noise_j[refill] = 0
        noise = self._noise if self._noise is not None else _NO_NOISE
        _preview_kernel(
            st, core.S.k, roads, road_index, index, self._stride, self._last, noise, self._noise_j, self.std,
            OBS_BOUND_POS, self.values, core.S.road_rate, self._rate,
        )  # fmt: skip

    def observe(self, estimates: np.ndarray, index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Observations of the cars ``index``: their estimates (..., 4) float32, then their preview."""
        return np.concatenate([estimates, self.values[index].astype(np.float32)], axis=-1)


def numeric_action(action: Any, name: str = "action") -> np.ndarray:
    """``action`` as a float64 array if it holds real numbers (ints or floats), else ``ValueError`` naming ``name``."""
    arr = np.asarray(action)
    if arr.dtype.kind not in "iuf":  # strings, None/objects, bools and complex numbers are not forces
        raise ValueError(f"{name} must hold real numbers, got {action!r} (dtype {arr.dtype})")
    return arr.astype(np.float64, copy=False)


def car_generators(
    rngs: list[np.random.Generator] | None, seed: int | Sequence[int | None] | None, n: int
) -> list[np.random.Generator]:
    """Each car's generator after a batched reset with ``seed``, the same for every batched env.

    ``None`` keeps each car's generator (fresh entropy the first time), an int ``s``
    seeds car ``i`` with ``s + i``, a sequence of ``n`` ints or ``None`` seeds car by car.
    """
    if seed is None:
        seeds: list[int | None] = [None] * n
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        seeds = [int(seed) + i for i in range(n)]
    else:
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed must be None, an int or {n} seeds (one per car), got {len(seeds)}")
    if rngs is None:
        return [seeding.np_random(s)[0] for s in seeds]
    return [rng if s is None else seeding.np_random(s)[0] for rng, s in zip(rngs, seeds, strict=True)]


def check_vector_options(num_envs: Any, max_episode_steps: Any, render_mode: Any) -> None:
    """The batched envs' own arguments: ``num_envs >= 1``, ``max_episode_steps`` None or >= 1, no rendering."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if max_episode_steps is not None and (
        isinstance(max_episode_steps, bool)
        or not isinstance(max_episode_steps, (int, np.integer))
        or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}")
    if render_mode is not None:
        raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")


def draw_episode(
    config: EnvConfig, rng: np.random.Generator, fixed_road: np.ndarray | None = None
) -> tuple[np.ndarray, QuarterCarParams]:
    """Every random draw of an episode's start, in order: the road, then the plant's parameters.

    The single and the batched env both start episodes here, so that a car of the
    batch and a single env with the same seed draw the same numbers.

    Args:
        config: The env's options.
        rng: The episode's generator (the env's ``np_random``, or the car's).
        fixed_road: The samples of a road that draws nothing (:meth:`EnvConfig.fixed_road`), reused.

    Returns:
        ``(road, params)``: road heights on the physics grid, and the plant's parameters.
    """
    road = fixed_road if fixed_road is not None else config.sample_road(rng)
    return road, config.draw_params(rng)


def physics_records(fine: np.ndarray) -> np.ndarray:
    """The kernels' physics samples ``(..., n_sub, 3)`` as structured records ``(..., n_sub)`` (a view)."""
    return fine.view(PHYSICS_RECORD)[..., 0]


def sanitize_physics(fine: np.ndarray) -> np.ndarray:
    """A diverged step's physics samples (..., 3) with NaN as 0 and everything within +-1e300 (a copy)."""
    return np.clip(np.nan_to_num(fine), -_BIG, _BIG)


def sanitize_diverged(obs: np.ndarray, state: np.ndarray, out: np.ndarray) -> tuple[np.ndarray, ...]:
    """Finite, in-bounds values to report for a diverged step; shared by the single and batched env.

    Args:
        obs: Estimates, (..., 4) float32.
        state: True states, (..., 4).
        out: Kernel outputs, (..., O_SIZE); a sanitized copy is returned.

    Returns:
        ``(obs, state, out)``: obs clipped to the observation bounds, NaN as 0;
        state with NaN as 0 and infinities as the largest floats; the body
        acceleration, RSD, RTF and reward of ``out`` within +-1e300.
    """
    obs = np.clip(np.nan_to_num(obs), -OBS_HIGH, OBS_HIGH)
    state = np.nan_to_num(state, posinf=_FLOAT_MAX, neginf=-_FLOAT_MAX)
    out = np.array(out)
    out[..., _SANITIZED_OUTPUTS] = np.clip(np.nan_to_num(out[..., _SANITIZED_OUTPUTS]), -_BIG, _BIG)
    return obs, state, out

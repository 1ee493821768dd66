"""The environment's reward: ride comfort against road holding and effort.

    cost = w_acc (z_s'' / A_REF)^2 + w_rtf (RTF / RTF_REF)^2 + w_force (u / F_max)^2
           + w_limit [b(|RSD|) + b(|RTF|)],    b(z) = max(0, (z - LIMIT_START) / (1 - LIMIT_START))^2
    reward = 1 - min(cost, COST_CAP)

With ``reward_reference="passive"`` (an env option) ``A_REF`` is replaced by the
passive car's RMS body acceleration on the episode's own road and car.

The constant 1 makes staying alive worth something, so an agent never gains by
ending the episode at the travel limit; the cap bounds the reward to
[1 - COST_CAP, 1]. The barrier ``b`` is zero below 70 % of a limit and reaches
1 at the limit (|RSD| = 1: travel used up; |RTF| = 1: the wheel unloads). Its
default weight 5 makes it cost as much as the cap at 89 % of a limit: with the
earlier weight 1, SAC (256x256 networks, gamma 0.99, seed 0; docs/RL.md)
learned to hold the body level over the pothole until the travel ran out
(|RSD| >= 1 in its evaluations at 15k, 20k and 25k steps): a barrier as gentle
as the comfort term did not keep it off the stop. The reference values put the passive car on the paper road at a cost
of about 0.2 per step, so SAC and PPO see rewards of order one without reward
scaling.

The reward is a training signal only; policies are scored by
:mod:`susp_gym.metrics`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

A_REF = 0.5  # m/s^2: of the order of the passive car's peak body acceleration on the paper road
RTF_REF = 0.25  # dimensionless: dynamic tire load a quarter of the static load
LIMIT_START = 0.7  # fraction of a limit where the barrier starts
COST_CAP = 2.0

# reward_reference: the unit of the comfort term. None: A_REF. "passive": the passive car's RMS
# body acceleration on the episode's own road and car, so that every road weighs alike (the
# robustness suite's statistic is that ratio) and passive's mean comfort cost per step, before
# the cap, is about w_acc; A_REF again on a road the passive car does not complete.
REWARD_REFERENCES: tuple[str, ...] = ("passive",)
# limit = 5: the barrier alone reaches COST_CAP at 89 % of a limit (see the module docstring).
DEFAULT_REWARD_WEIGHTS = {"acc": 1.0, "rtf": 1.0, "force": 0.01, "limit": 5.0}
WEIGHT_ORDER = ("acc", "rtf", "force", "limit")


def weights_array(weights: dict[str, float] | None) -> np.ndarray:
    """Pack reward weights (defaults filled in) into the kernel's order; unknown keys raise."""
    merged = dict(DEFAULT_REWARD_WEIGHTS)
    if weights is not None:
        unknown = sorted(set(weights) - set(WEIGHT_ORDER))
        if unknown:
            raise ValueError(f"unknown reward weight(s) {unknown}; allowed: {list(WEIGHT_ORDER)}")
        merged.update(weights)
    out = np.array([float(merged[k]) for k in WEIGHT_ORDER])
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise ValueError(f"reward weights must be finite and >= 0, got {merged}")
    return out


@njit(cache=True, inline="always")
def _barrier(z: float) -> float:
    e = (abs(z) - LIMIT_START) / (1.0 - LIMIT_START)
    return e * e if e > 0.0 else 0.0


@njit(cache=True)
def reward(body_acc: float, rsd: float, rtf: float, force_frac: float, w: tuple[float, ...]) -> float:
    """Reward of one step; ``force_frac = u / F_max`` in [-1, 1], ``w`` the weights in :data:`WEIGHT_ORDER`."""
    a = body_acc / A_REF
    t = rtf / RTF_REF
    cost = w[0] * a * a + w[1] * t * t + w[2] * force_frac * force_frac + w[3] * (_barrier(rsd) + _barrier(rtf))
    if not cost < COST_CAP:  # also catches NaN
        cost = COST_CAP
    return 1.0 - cost

"""The agents' view of the observation: a fixed, documented linear map of the Kalman estimate.

The env observes ``x_hat = [z_s, z_s', z_u, z_u']`` in m and m/s. On the paper
road the passive car's body and wheel displacements reach about 0.1 m, while
their difference, the suspension deflection that the spring and damper act on,
stays near 0.01 m: a network fed the raw estimate has to subtract two nearly
equal inputs to see it. The agents therefore see

    f = [z_s / 0.1 m, z_s' / 0.2 m/s, (z_s - z_u) / x_r, (z_s' - z_u') / 0.5 m/s]

(``x_r = 0.15 m``, Table 1, so ``f[2]`` is the estimated RSD of eq. 23). The map
is invertible and fixed, so it needs no statistics file and is applied
identically in training (:class:`agents.vec_env.FeatureVecEnv`) and in evaluation
(:class:`agents.agent.Agent`). This module needs neither torch nor stable-baselines3.
VecNormalize (``"normalize": true`` in a config) can be layered on top.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

# Scales, each about the passive car's peak of that quantity on the paper road
# (measured: |z_s| 0.11 m, |z_s'| 0.15 m/s), rounded; x_r = 0.15 m is Table 1.
FEATURE_SCALE = np.array([0.1, 0.2, 0.15, 0.5])
FEATURE_NAMES = ("z_s/0.1m", "z_s_dot/0.2mps", "rsd", "(z_s_dot-z_u_dot)/0.5mps")


def features(obs: np.ndarray) -> np.ndarray:
    """Map env observations, shape (4,) or (n, 4), to agent features of the same shape (float32)."""
    o = np.asarray(obs, dtype=np.float64)
    if o.shape[-1] != 4:
        raise ValueError(f"observation must have shape (4,) or (n, 4), got {o.shape}")
    f = np.stack([o[..., 0], o[..., 1], o[..., 0] - o[..., 2], o[..., 1] - o[..., 3]], axis=-1) / FEATURE_SCALE
    return f.astype(np.float32)


def feature_space(obs_space: spaces.Box) -> spaces.Box:
    """Box of the features: bounds mapped from the env's observation bounds."""
    hi = np.asarray(obs_space.high, dtype=np.float64)
    bound = np.array([hi[0], hi[1], hi[0] + hi[2], hi[1] + hi[3]]) / FEATURE_SCALE
    return spaces.Box(-bound.astype(np.float32), bound.astype(np.float32), dtype=np.float32)

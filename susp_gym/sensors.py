"""The two suspension sensors of eq. (17): ``y = H x + v``.

Channel 0 is the suspension deflection ``z_s - z_u`` (m), channel 1 the relative
velocity ``z_s' - z_u'`` (m/s); ``v`` is zero-mean Gaussian with one standard
deviation per channel. The noise samples are drawn by the caller (the env, from
its ``np_random``) and passed in, so this module holds no random state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

H_MATRIX = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]])
"""Output matrix H of eq. (17)."""

SENSOR_NAMES: tuple[str, ...] = ("deflection", "relative_velocity")
SENSOR_UNITS: tuple[str, ...] = ("m", "m/s")

# Defaults chosen so the filter's estimation errors on the paper road are of the
# order of Table 2 (docs/REPRODUCTION.md): with 2 mm and 2 cm/s the wheel-state
# errors match Table 2 within a factor 1.5; the body-state errors are about 3x
# smaller than the paper's. A 2 mm / 2 cm/s class is a plain suspension
# potentiometer and a differentiated or coil velocity pick-up.
DEFAULT_SENSOR_STD = (2.0e-3, 2.0e-2)


@njit(cache=True, inline="always")
def measure(
    x0: float, x1: float, x2: float, x3: float, std0: float, std1: float, z0: float, z1: float
) -> tuple[float, float]:
    """``y = H x + std * z`` for the state ``x`` and standard-normal draws ``z``, as scalars."""
    return (
        H_MATRIX[0, 0] * x0 + H_MATRIX[0, 1] * x1 + H_MATRIX[0, 2] * x2 + H_MATRIX[0, 3] * x3 + std0 * z0,
        H_MATRIX[1, 0] * x0 + H_MATRIX[1, 1] * x1 + H_MATRIX[1, 2] * x2 + H_MATRIX[1, 3] * x3 + std1 * z1,
    )


def measure_numpy(x: np.ndarray, std: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Vectorised ``H x + std * z`` for x of shape (..., 4) and z of shape (..., 2)."""
    return np.asarray(x) @ H_MATRIX.T + np.asarray(std) * np.asarray(z)

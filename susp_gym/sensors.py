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


@njit(cache=True)
def measure(x: np.ndarray, hm: np.ndarray, std: np.ndarray, z: np.ndarray, y: np.ndarray) -> None:
    """Write ``y = H x + std * z`` where ``z`` are standard-normal draws (2,)."""
    for i in range(hm.shape[0]):
        acc = std[i] * z[i]
        for j in range(x.shape[0]):
            acc += hm[i, j] * x[j]
        y[i] = acc


def measure_numpy(x: np.ndarray, std: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Vectorised ``H x + std * z`` for x of shape (..., 4) and z of shape (..., 2)."""
    return np.asarray(x) @ H_MATRIX.T + np.asarray(std) * np.asarray(z)

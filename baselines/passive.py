"""The passive car: no actuator force."""

from __future__ import annotations

import numpy as np

from baselines.base import Controller


class Passive(Controller):
    """``u = 0``: the car rides on its spring and damper alone."""

    name = "passive"

    def force(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(obs.shape[0]), state

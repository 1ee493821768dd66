"""Road profiles as functions of time.

A road is an object the environment is given. It knows its duration and its
height at any time; a random road draws a new realisation in :meth:`Road.reset`
from the generator it is handed (the env's ``np_random``), so that episodes are
seeded. The env samples the road once per episode on its physics grid, so a road
may be as slow to evaluate as it likes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Road(ABC):
    """A road height profile ``z_r(t)`` in metres.

    Attributes:
        duration: Length of the road in seconds; the episode follows it unless
            the env is told otherwise.
        name: Short label used in tables and figures.
    """

    name: str = "road"
    duration: float = 15.0

    def reset(self, rng: np.random.Generator) -> None:  # noqa: B027 (deliberately a no-op)
        """Draw a new realisation from ``rng``; deterministic roads ignore it."""

    @abstractmethod
    def height(self, t: np.ndarray) -> np.ndarray:
        """Road height (m) at times ``t`` (s), same shape as ``t``."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, duration={self.duration})"


class PaperRoad(Road):
    """The road of eq. (25): a 0.1 m bump (3.5-6.5 s), a 0.1 m pothole (8.5-11.5 s).

    Both events are cubic splines peaking at 5 s and 10 s, and a periodic
    disturbance ``d(t) = 0.002 sin(2 pi t) + 0.002 sin(7.5 pi t)`` is added
    everywhere. The cubic coefficients are printed to three or four digits, so
    the peak is 0.0999 m rather than 0.1 m; the halves meet with zero slope at
    5 s and 10 s and at the ends. We evaluate eq. (25) exactly as printed.

    Args:
        duration: Length in seconds; 15 s covers both events and the figures.
    """

    name = "paper"
    # Eq. (25) of the paper.
    A3 = 0.0592
    A2 = 0.1332

    def __init__(self, duration: float = 15.0) -> None:
        if not np.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration must be > 0 s, got {duration}")
        self.duration = float(duration)

    def height(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        a3, a2 = self.A3, self.A2
        d = 0.002 * np.sin(2.0 * np.pi * t) + 0.002 * np.sin(7.5 * np.pi * t)
        t1 = t - 3.5
        t2 = t - 6.5
        t3 = t - 8.5
        t4 = t - 11.5
        z = np.select(
            [
                (t >= 3.5) & (t < 5.0),
                (t >= 5.0) & (t < 6.5),
                (t >= 8.5) & (t < 10.0),
                (t >= 10.0) & (t < 11.5),
            ],
            [
                -a3 * t1**3 + a2 * t1**2,
                a3 * t2**3 + a2 * t2**2,
                a3 * t3**3 - a2 * t3**2,
                -a3 * t4**3 - a2 * t4**2,
            ],
            default=0.0,
        )
        return z + d

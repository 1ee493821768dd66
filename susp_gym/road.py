"""Road profiles as functions of time.

A road is an object the environment is given. It knows its duration and its
height at any time; a random road draws a new realisation in :meth:`Road.reset`
from the generator it is handed (the env's ``np_random``), so that episodes are
seeded. The env samples the road once per episode on its physics grid, so a road
may be as slow to evaluate as it likes.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np
from scipy.fft import irfft, next_fast_len
from scipy.signal import lfilter, welch

from susp_gym.validation import check_nonnegative, check_positive

# Fewest physics steps a single event (bump, pothole) must last to be resolved.
MIN_EVENT_STEPS = 4
# Largest ISO 8608 profile the generator builds (points; 8 bytes each, several arrays of it): 80 MB.
MAX_PROFILE_POINTS = 10_000_000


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

    @property
    def is_random(self) -> bool:
        """Whether :meth:`reset` draws a new realisation (by default: whether the class overrides it).

        A road that is not random is the same every episode: the envs sample it
        once and a batch shares it (sampling on the physics grid takes milliseconds).
        """
        return type(self).reset is not Road.reset

    @abstractmethod
    def height(self, t: np.ndarray) -> np.ndarray:
        """Road height (m) at times ``t`` (s), same shape as ``t``."""

    def check_grid(self, h: float) -> None:  # noqa: B027 (deliberately a no-op: most roads fit any grid)
        """Refuse a road the env's physics step ``h`` (s) cannot resolve (``ValueError`` naming the option).

        The plant sees the road only at its RK4 points: content above the
        step's Nyquist frequency ``1 / (2 h)`` aliases, and an event lasting
        fewer than :data:`MIN_EVENT_STEPS` steps is skipped or reduced to a spike.
        """

    def describe(self) -> str:
        """A label for tables and figure titles, e.g. ``"ISO 8608 class C at 20 m/s"``."""
        return f"{self.name} road"

    def draw_info(self) -> dict[str, Any] | None:
        """What the last :meth:`reset` drew, for the env's ``info["road_draw"]``; ``None`` for most roads."""
        return None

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
        self.duration = check_positive("duration", duration, "s")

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


# --------------------------------------------------------------------------- #
# ISO 8608 random roads
# --------------------------------------------------------------------------- #

ISO8608_CLASSES: tuple[str, ...] = ("A", "B", "C", "D", "E", "F", "G", "H")
# ISO 8608 road classification (Table 1): geometric-mean displacement PSD at n0 per class,
# m^3 (= m^2 / (cycles/m)). The class bounds are these values times 2 and / 2;
# the mean, not the upper bound, is the class's representative road.
ISO8608_GD0: dict[str, float] = {c: 16e-6 * 4.0**i for i, c in enumerate(ISO8608_CLASSES)}
ISO8608_N0 = 0.1  # cycles/m, reference spatial frequency (ISO 8608)
ISO8608_WAVINESS = 2.0  # exponent w of Gd(n) = Gd(n0) (n / n0)^-w (ISO 8608)
# ISO 8608's classification range: octave bands centred on 2^k cycles/m from
# 1/64 to 2, whose outer edges are 0.0156 / sqrt(2) and 2 sqrt(2).
ISO8608_N_MIN = 0.011  # cycles/m
ISO8608_N_MAX = 2.83  # cycles/m
# Cut-on of the first-order filtered white noise (ours, = ISO8608_N_MIN): low enough
# that Gd(n) keeps its n^-2 shape over the classification range (using n0 here
# would remove half the power at 0.1 cycles/m).
ISO8608_N00 = 0.011  # cycles/m
ISO8608_METHODS: tuple[str, ...] = ("sinusoids", "filtered_noise")
DEFAULT_SPEED = 20.0  # m/s (72 km/h): a country road; ISO roads, bumps and potholes use it
# m: covers the env's last step past `duration` (at most dt / 2 = 0.05 s, 3 m at 60 m/s).
PROFILE_MARGIN = 10.0
DEFAULT_FADE_IN = 1.0  # s: one body period (about 1 Hz); starts the car gently on a random road


def iso8608_psd(n: np.ndarray | float, road_class: str) -> np.ndarray:
    """ISO 8608 one-sided displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2`` (m^3).

    Args:
        n: Spatial frequency, cycles/m (> 0).
        road_class: ``"A"`` to ``"H"``.
    """
    gd0 = ISO8608_GD0[_iso_class(road_class)]
    return gd0 * (np.asarray(n, dtype=np.float64) / ISO8608_N0) ** (-ISO8608_WAVINESS)


def _iso_class(road_class: str) -> str:
    if not isinstance(road_class, str) or road_class.upper() not in ISO8608_CLASSES:
        raise ValueError(f"road_class must be one of {list(ISO8608_CLASSES)}, got {road_class!r}")
    return road_class.upper()


def _fade(t: np.ndarray, fade_in: float) -> np.ndarray:
    """Raised-cosine ramp from 0 to 1 over ``fade_in`` s: zero height and slope at t = 0."""
    if fade_in <= 0:
        return np.ones_like(t)
    r = np.clip(t / fade_in, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * r)


class ISO8608Road(Road):
    """A random road of ISO 8608 class A to H, driven at constant speed.

    The profile is a realisation of the one-sided displacement PSD
    ``Gd(n) = Gd(n0) (n / n0)^-2`` with the class's geometric-mean ``Gd(n0)``
    (:data:`ISO8608_GD0`) and ``n0 = 0.1`` cycles/m. It is generated in space,
    on a grid of step ``dx``, and driven at ``speed``: ``z_r(t) = z(speed t)``,
    so a spatial frequency ``n`` (cycles/m) excites the car at ``speed n`` Hz and
    the time-domain PSD is ``Gd(f / speed) / speed``.

    Two generators (``method``):

    - ``"sinusoids"`` (default): ``z(x) = sum_i sqrt(2 Gd(n_i) dn) cos(2 pi n_i x + phi_i)``
      over ``n_min <= n_i <= n_max`` on the uniform grid ``n_i = i dn``, phases
      uniform in [0, 2 pi). The sum is synthesised with one inverse real FFT over
      a profile of length ``1 / dn >= max(speed * duration + margin, 2 / n_min)``,
      so it costs about a millisecond for a 15 s episode.
    - ``"filtered_noise"``: first-order filtered white noise
      ``dz/dx = -2 pi n00 z + noise`` with the cut-on ``n00 = 0.011`` cycles/m,
      discretised exactly (an AR(1) recursion, started in its stationary
      distribution). Its PSD is ``Gd(n0) n0^2 / (n^2 + n00^2)``: ``Gd(n)`` for
      ``n >> n00``, with no upper cut-off.

    Between grid points the profile is interpolated linearly; with the default
    ``dx = 1 / (32 n_max)`` this lowers the amplitude at ``n_max`` by 0.3 %.
    A raised-cosine fade-in over the first ``fade_in`` seconds starts the road at
    zero height and slope, so that the car, at rest at ``z_r = 0``, is not kicked
    by a step; set ``fade_in=0`` for the raw profile.

    Each :meth:`reset` draws a new realisation from the generator it is given
    (the env's ``np_random``), unless ``seed`` is given: then every reset
    returns the same realisation, the one of ``numpy.random.default_rng(seed)``.

    Args:
        road_class: ``"A"`` (very good) to ``"H"`` (very poor).
        speed: Driving speed, m/s.
        duration: Length of the road in seconds.
        method: ``"sinusoids"`` or ``"filtered_noise"``.
        n_min: Lowest spatial frequency, cycles/m; ``None`` for 0.011 (``"sinusoids"`` only).
        n_max: Highest spatial frequency, cycles/m; ``None`` for 2.83 (``"sinusoids"`` only;
            it also sets the default ``dx``).
        dx: Spatial grid step, m; ``None`` for ``1 / (32 n_max)``.
        fade_in: Length of the fade-in, s (0 for none).
        seed: Fix the realisation to this seed; ``None`` draws a new one per reset.
    """

    def __init__(
        self,
        road_class: str = "C",
        speed: float = DEFAULT_SPEED,
        duration: float = 15.0,
        *,
        method: str = "sinusoids",
        n_min: float | None = None,
        n_max: float | None = None,
        dx: float | None = None,
        fade_in: float = DEFAULT_FADE_IN,
        seed: int | None = None,
    ) -> None:
        self.road_class = _iso_class(road_class)
        self.name = f"iso8608-{self.road_class}"
        self.speed = check_positive("speed", speed, "m/s")
        self.duration = check_positive("duration", duration, "s")
        if method not in ISO8608_METHODS:
            raise ValueError(f"method must be one of {list(ISO8608_METHODS)}, got {method!r}")
        self.method = method
        if method == "filtered_noise" and (n_min is not None or n_max is not None):
            raise ValueError(
                "n_min and n_max set the band of method 'sinusoids'; 'filtered_noise' has the cut-on "
                f"n00 = {ISO8608_N00} cycles/m and no upper limit (choose the grid with dx)"
            )
        self.n_min = check_positive("n_min", ISO8608_N_MIN if n_min is None else n_min, "cycles/m")
        self.n_max = check_positive("n_max", ISO8608_N_MAX if n_max is None else n_max, "cycles/m")
        if self.n_min >= self.n_max:
            raise ValueError(f"n_min must be < n_max, got n_min={self.n_min}, n_max={self.n_max} cycles/m")
        self.dx = 1.0 / (32.0 * self.n_max) if dx is None else check_positive("dx", dx, "m")
        if self.dx * self.n_max > 0.25:
            raise ValueError(
                f"dx must be <= 0.25 / n_max = {0.25 / self.n_max:.4g} m (4 points per shortest wave), got {self.dx}"
            )
        self.fade_in = check_nonnegative("fade_in", fade_in, "s")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        points = max(self.profile_length(), 2.0 / self.n_min) / self.dx
        if points > MAX_PROFILE_POINTS:
            raise ValueError(
                f"an ISO 8608 road of duration {self.duration:g} s at {self.speed:g} m/s with dx {self.dx:g} m "
                f"needs {points:.3g} profile points, more than the cap of {MAX_PROFILE_POINTS:.0e}: "
                "shorten the duration (episode_seconds) or raise dx"
            )
        self._profile: np.ndarray | None = None
        if self.seed is not None:
            self._profile = self.generate(np.random.default_rng(self.seed))

    @property
    def gd0(self) -> float:
        """``Gd(n0)`` of the class, m^3."""
        return ISO8608_GD0[self.road_class]

    def psd(self, n: np.ndarray | float) -> np.ndarray:
        """The target one-sided displacement PSD of this generator, m^3, at ``n`` cycles/m.

        ``Gd(n)`` inside ``[n_min, n_max]`` and 0 outside for ``"sinusoids"``;
        ``Gd(n0) n0^2 / (n^2 + n00^2)`` for ``"filtered_noise"``.
        """
        n = np.asarray(n, dtype=np.float64)
        if self.method == "filtered_noise":
            return self.gd0 * ISO8608_N0**2 / (n**2 + ISO8608_N00**2)
        inside = (n >= self.n_min) & (n <= self.n_max)
        return np.where(inside, iso8608_psd(np.where(inside, n, 1.0), self.road_class), 0.0)

    def check_grid(self, h: float) -> None:
        nyquist = 0.5 / h
        if self.method == "sinusoids" and self.n_max * self.speed > nyquist:
            raise ValueError(
                f"n_max = {self.n_max:g} cycles/m at {self.speed:g} m/s is {self.n_max * self.speed:g} Hz, above the "
                f"physics step's Nyquist frequency {nyquist:g} Hz (physics_dt {h:g} s): lower n_max or the speed, "
                "or shorten physics_dt"
            )
        if self.method == "filtered_noise" and 0.25 / self.dx * self.speed > nyquist:
            raise ValueError(
                f"dx = {self.dx:g} m at {self.speed:g} m/s resolves {0.25 / self.dx * self.speed:g} Hz, above the "
                f"physics step's Nyquist frequency {nyquist:g} Hz (physics_dt {h:g} s): raise dx or shorten physics_dt"
            )

    def profile_length(self) -> float:
        """Length (m) of road needed for the episode, ``speed * duration`` plus a margin.

        The margin is a fixed distance, so that the realisation depends on the
        distance driven only: the same seed gives the same road at 10 m/s for
        30 s as at 20 m/s for 15 s.
        """
        return self.speed * self.duration + PROFILE_MARGIN

    def generate(self, rng: np.random.Generator, length: float | None = None) -> np.ndarray:
        """One realisation of the profile on the grid ``x = dx * arange(N)``, m.

        Args:
            rng: The generator every random draw is taken from.
            length: Profile length, m; ``None`` for :meth:`profile_length`.
        """
        length = self.profile_length() if length is None else check_positive("length", length, "m")
        if self.method == "filtered_noise":
            n_pts = math.ceil(length / self.dx) + 1
            a = math.exp(-2.0 * math.pi * ISO8608_N00 * self.dx)
            var = self.gd0 * ISO8608_N0**2 * math.pi / (2.0 * ISO8608_N00)  # integral of psd over n > 0
            eps = rng.standard_normal(n_pts)
            # Exact discretisation of the first-order filter: an AR(1) with the
            # continuous process's variance, started in its stationary law.
            z0 = math.sqrt(var) * eps[0]
            tail = lfilter([math.sqrt(var * (1.0 - a * a))], [1.0, -a], eps[1:], zi=[a * z0])[0]
            return np.concatenate(([z0], tail))
        # A periodic profile of length >= 2 / n_min keeps at least two lines below
        # n_min's octave edge, so the long waves that carry most of the
        # displacement are not lost on a short episode.
        n_fft = next_fast_len(math.ceil(max(length, 2.0 / self.n_min) / self.dx))
        dn = 1.0 / (n_fft * self.dx)
        k = np.arange(math.ceil(self.n_min / dn), math.floor(self.n_max / dn) + 1)
        k = k[(k > 0) & (k < n_fft // 2)]
        amp = np.sqrt(2.0 * self.psd(k * dn) * dn)
        phase = rng.uniform(0.0, 2.0 * np.pi, size=k.size)
        spec = np.zeros(n_fft // 2 + 1, dtype=np.complex128)
        spec[k] = 0.5 * n_fft * amp * np.exp(1j * phase)  # irfft's 1/N and the two-sided half
        return irfft(spec, n=n_fft)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new realisation from ``rng``, unless the road was given a ``seed``."""
        if self.seed is None:
            self._profile = self.generate(rng)

    @property
    def is_random(self) -> bool:
        """A seeded road is one fixed realisation."""
        return self.seed is None

    def height(self, t: np.ndarray) -> np.ndarray:
        if self._profile is None:
            raise RuntimeError(f"{self.name}: call reset(rng) to draw a realisation before asking for heights")
        t = np.asarray(t, dtype=np.float64)
        x = self.speed * t
        grid_end = (self._profile.size - 1) * self.dx
        if np.any(x > grid_end + 1e-9) or np.any(x < 0):
            raise ValueError(
                f"{self.name}: heights exist for 0 <= t <= {grid_end / self.speed:.3f} s, "
                f"got t in [{t.min():.3f}, {t.max():.3f}] s; make the road longer (duration)"
            )
        z = np.interp(x, self.dx * np.arange(self._profile.size), self._profile)
        return z * _fade(t, self.fade_in)

    def describe(self) -> str:
        extra = "" if self.method == "sinusoids" else ", filtered noise"
        return f"ISO 8608 class {self.road_class} at {self.speed:g} m/s{extra}"

    def __repr__(self) -> str:
        fixed = "" if self.seed is None else f", seed={self.seed}"
        return (
            f"ISO8608Road(class={self.road_class!r}, speed={self.speed}, duration={self.duration}, "
            f"method={self.method!r}{fixed})"
        )


OCTAVE_CENTRES = tuple(2.0**k for k in range(-4, 2))  # cycles/m: ISO 8608 octave bands 1/16 .. 2


def octave_psd_ratios(
    road: ISO8608Road,
    rng: np.random.Generator,
    length: float = 20_000.0,
    spacing: float = 0.05,
    centres: tuple[float, ...] = OCTAVE_CENTRES,
) -> dict[float, float]:
    """Check a generator against the standard: Welch PSD of a long realisation over ``Gd(n)``, per octave.

    The realisation is sampled through :meth:`ISO8608Road.height` (so the
    interpolation is included) every ``spacing`` metres over ``length`` metres,
    without fade-in. For each octave band ``[c / sqrt(2), c sqrt(2))`` the ratio
    is the estimated band power over the band power of ISO 8608's
    ``Gd(n) = Gd(n0) (n / n0)^-2``: 1 is a perfect match.

    Args:
        road: The road to check (its class, method, band and grid are used; its
            speed and duration are not).
        rng: Generator of the realisation.
        length: Length of the realisation, m.
        spacing: Sampling step, m.
        centres: Octave centres, cycles/m.

    Returns:
        ``{centre: ratio}``.
    """
    probe = ISO8608Road(
        road.road_class,
        speed=1.0,
        duration=length,
        method=road.method,
        n_min=road.n_min if road.method == "sinusoids" else None,
        n_max=road.n_max if road.method == "sinusoids" else None,
        dx=road.dx,
        fade_in=0.0,
    )
    probe.reset(rng)
    x = np.arange(0.0, length, spacing)
    z = probe.height(x)  # at 1 m/s, t in s equals x in m
    # Segments of ~400 m resolve the lowest octave (0.044-0.088 cycles/m) with
    # about 18 lines, and a 20 km record averages ~100 of them.
    nperseg = min(z.size, 2 ** round(math.log2(400.0 / spacing)))
    n, psd = welch(z, fs=1.0 / spacing, nperseg=nperseg)
    dn = n[1] - n[0]
    out = {}
    for c in centres:
        lo, hi = c / math.sqrt(2.0), c * math.sqrt(2.0)
        sel = (n >= lo) & (n < hi)
        target = probe.gd0 * ISO8608_N0**2 * (1.0 / lo - 1.0 / hi)  # integral of Gd over the band
        out[c] = float(psd[sel].sum() * dn / target)
    return out


# --------------------------------------------------------------------------- #
# Single events, sine, and user roads
# --------------------------------------------------------------------------- #

DEFAULT_EVENT_HEIGHT = 0.1  # m: the height of the paper's bump and pothole (eq. 25)
DEFAULT_EVENT_LENGTH = 5.0  # m: a long speed hump; 0.25 s at 20 m/s, a 4 Hz excitation
DEFAULT_EVENT_START = 1.0  # s of flat road before the event
DEFAULT_EVENT_SETTLE = 4.0  # s after the event: the passive body decays by ~1e-3 (1 Hz, 30 % damping)


class BumpRoad(Road):
    """A single cosine bump on a flat road, driven at constant speed.

    ``z_r = height (1 - cos(2 pi x / length)) / 2`` for ``0 <= x <= length``
    with ``x = speed (t - start)``, and 0 elsewhere: a smooth hump whose height
    and slope are zero at both ends.

    Args:
        height: Height of the bump, m (> 0).
        length: Length of the bump along the road, m.
        speed: Driving speed, m/s.
        start: Time at which the wheel reaches the bump, s.
        duration: Length of the road, s; ``None`` for ``start + length / speed + 4``
            (the body settles in 4 s).
    """

    name = "bump"
    sign = 1.0

    def __init__(
        self,
        height: float = DEFAULT_EVENT_HEIGHT,
        length: float = DEFAULT_EVENT_LENGTH,
        speed: float = DEFAULT_SPEED,
        start: float = DEFAULT_EVENT_START,
        duration: float | None = None,
    ) -> None:
        self.event_height = check_positive("height", height, "m")
        self.length = check_positive("length", length, "m")
        self.speed = check_positive("speed", speed, "m/s")
        self.start = check_nonnegative("start", start, "s")
        end = self.start + self.length / self.speed
        self.duration = end + DEFAULT_EVENT_SETTLE if duration is None else check_positive("duration", duration, "s")

    def check_grid(self, h: float) -> None:
        lasts = self.length / self.speed
        if lasts < MIN_EVENT_STEPS * h:
            raise ValueError(
                f"{self.name} length {self.length:g} m at {self.speed:g} m/s lasts {lasts:g} s, fewer than "
                f"{MIN_EVENT_STEPS} physics steps of {h:g} s: make it longer (length) or shorten physics_dt"
            )

    def height(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        x = self.speed * (t - self.start)
        inside = (x >= 0) & (x <= self.length)
        shape = 0.5 * (1.0 - np.cos(2.0 * np.pi * x / self.length))
        return np.where(inside, self.sign * self.event_height * shape, 0.0)

    def describe(self) -> str:
        return f"{self.name} {self.event_height:g} m x {self.length:g} m at {self.speed:g} m/s"

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(height={self.event_height}, length={self.length}, speed={self.speed}, "
            f"start={self.start}, duration={self.duration})"
        )


class PotholeRoad(BumpRoad):
    """A single cosine pothole: :class:`BumpRoad` upside down, ``height`` is its depth (m, > 0)."""

    name = "pothole"
    sign = -1.0


class SineRoad(Road):
    """A pure sine in time, ``z_r = amplitude sin(2 pi frequency t)``.

    It starts at zero height with the slope ``2 pi f amplitude``; the speed does
    not enter (the frequency is the one the wheel sees).

    Args:
        amplitude: m (> 0).
        frequency: Hz (> 0).
        duration: Length of the road, s.
    """

    name = "sine"

    def __init__(self, amplitude: float = 0.01, frequency: float = 1.0, duration: float = 15.0) -> None:
        self.amplitude = check_positive("amplitude", amplitude, "m")
        self.frequency = check_positive("frequency", frequency, "Hz")
        self.duration = check_positive("duration", duration, "s")

    def height(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return self.amplitude * np.sin(2.0 * np.pi * self.frequency * t)

    def check_grid(self, h: float) -> None:
        if self.frequency > 0.5 / h:
            raise ValueError(
                f"frequency {self.frequency:g} Hz is above the physics step's Nyquist frequency {0.5 / h:g} Hz "
                f"(physics_dt {h:g} s): lower the frequency or shorten physics_dt"
            )

    def describe(self) -> str:
        return f"sine {self.amplitude:g} m at {self.frequency:g} Hz"

    def __repr__(self) -> str:
        return f"SineRoad(amplitude={self.amplitude}, frequency={self.frequency}, duration={self.duration})"


class TabulatedRoad(Road):
    """A road given as samples ``(t_i, z_i)``: a measured or user-made profile.

    Between samples the height is interpolated linearly (continuous height,
    piecewise-constant road velocity); after the last sample it is held. The
    road's duration is its last time.

    Args:
        t: Sample times, s: finite, strictly increasing, starting at 0.
        z: Heights, m, as many as ``t``.
        name: Label in tables and figures.
    """

    def __init__(self, t: Any, z: Any, name: str = "user") -> None:
        t = np.asarray(t, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        if t.ndim != 1 or z.ndim != 1 or t.size != z.size or t.size < 2:
            raise ValueError(
                f"a user road needs two 1-D arrays of equal length >= 2 (time s, height m), "
                f"got shapes {t.shape} and {z.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(z))):
            raise ValueError("a user road's times and heights must be finite (no NaN or inf)")
        if t[0] != 0.0:
            raise ValueError(f"a user road's times must start at 0 s, got {t[0]} s (shift them)")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise ValueError(
                f"a user road's times must be strictly increasing, got t[{i}]={t[i]}, t[{i + 1}]={t[i + 1]}"
            )
        self.t = t
        self.z = z
        self.name = str(name)
        self.duration = float(t[-1])

    @classmethod
    def from_array(cls, data: Any, dt: float | None = None, name: str = "user") -> TabulatedRoad:
        """From an ``(n, 2)`` array of (time s, height m), or a 1-D array of heights every ``dt`` s."""
        arr = np.asarray(data, dtype=np.float64)
        if arr.ndim == 1:
            if dt is None:
                raise ValueError(
                    "a 1-D road array holds heights only: give road_options={'dt': sample period in s}, "
                    "or pass an (n, 2) array of (time s, height m)"
                )
            dt = check_positive("dt", dt, "s")
            return cls(dt * np.arange(arr.size), arr, name=name)
        if dt is not None:
            raise ValueError("dt is only for a 1-D array of heights; an (n, 2) array carries its own times")
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"a road array must be (n, 2) (time s, height m) or 1-D (heights), got shape {arr.shape}")
        return cls(arr[:, 0], arr[:, 1], name=name)

    @classmethod
    def from_csv(cls, path: str | os.PathLike, name: str | None = None) -> TabulatedRoad:
        """From a CSV file of two columns, time (s) and height (m), with or without a header line."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"road file {str(path)!r} does not exist (a CSV of time s, height m)")
        with path.open() as f:
            first = f.readline()
        try:
            [float(v) for v in first.split(",")]
            skip = 0
        except ValueError:
            skip = 1  # a header line
        try:
            arr = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
        except ValueError as exc:
            raise ValueError(
                f"road file {str(path)!r} must hold two numeric columns, time (s), height (m): {exc}"
            ) from exc
        if arr.shape[1] != 2:
            raise ValueError(f"road file {str(path)!r} must hold two columns (time s, height m), got {arr.shape[1]}")
        return cls(arr[:, 0], arr[:, 1], name=path.stem if name is None else name)

    def height(self, t: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t, dtype=np.float64), self.t, self.z)

    def __repr__(self) -> str:
        return f"TabulatedRoad(name={self.name!r}, samples={self.t.size}, duration={self.duration})"


# --------------------------------------------------------------------------- #
# A training distribution of roads
# --------------------------------------------------------------------------- #

# Defaults of road="mix". The classes and their PSDs are ISO 8608's: A (very good) to D
# (poor) covers paved roads; E-H are rough tracks. The speeds (36-108 km/h), the events'
# sizes and counts and the share of potholes are engineering choices for the benchmark:
# heights from a small pothole to the paper's 0.1 m events and a little beyond, lengths from
# a short pothole to a round-top speed hump.
MIX_CLASSES: tuple[str, ...] = ("A", "B", "C", "D")
MIX_SPEED = (10.0, 30.0)  # m/s
MIX_EVENTS = (0, 3)  # events per episode, both ends included
MIX_HEIGHT = (0.02, 0.12)  # m, height of a bump or depth of a pothole
MIX_LENGTH = (0.5, 4.0)  # m, along the road
MIX_POTHOLE_FRACTION = 0.5  # chance that an event is a pothole rather than a bump
# How an event's length is drawn within ``length``: "uniform", or "log" (log-uniform: each
# decade of length, a 1 m pothole to a 100 m dip, equally likely; lengths then span scales
# without the longest crowding out the short ones).
MIX_LENGTH_SCALES: tuple[str, ...] = ("uniform", "log")
MAX_MIX_EVENTS = 50  # per episode; more is a rough track, not a road with events


def _range(name: str, value: Any, unit: str, allow_zero: bool = False) -> tuple[float, float]:
    """A ``(low, high)`` pair of finite numbers, ``0 < low <= high`` (``0 <=`` with ``allow_zero``)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name} must be a pair (low, high) in {unit}, got {value!r}")
    check = check_nonnegative if allow_zero else check_positive
    low, high = check(f"{name}[0]", value[0], unit), check(f"{name}[1]", value[1], unit)
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return low, high


class MixRoad(Road):
    """A new road at every reset, drawn from a distribution: the training roads of ``road="mix"``.

    Each :meth:`reset` draws, in this order and all from the generator it is given:

    1. an ISO 8608 class, uniform over ``classes``;
    2. a speed, uniform in ``speed`` (m/s);
    3. the class's random profile at that speed (:class:`ISO8608Road`, ``method``,
       with its ``fade_in``);
    4. a number of events, uniform over the integers of ``events``, and for each:
       a pothole with probability ``pothole_fraction`` (else a bump), a height
       uniform in ``height``, a length in ``length`` (uniform, or log-uniform
       with ``length_scale="log"``), and the time the
       wheel reaches it, uniform over ``[fade_in, duration - length / speed]`` so
       that it lies whole after the fade-in. An event is the cosine of
       :class:`BumpRoad` added to the profile; events may overlap.

    :meth:`draw_info` tells what was drawn. The defaults (:data:`MIX_CLASSES`,
    :data:`MIX_SPEED`, ...) are documented in ``docs/ROADS_AND_COMFORT.md``.

    Args:
        duration: Length of the road, s.
        classes: ISO 8608 classes to draw from.
        speed: ``(low, high)`` driving speed, m/s.
        events: ``(low, high)`` number of events per road, integers.
        height: ``(low, high)`` height of a bump or depth of a pothole, m.
        length: ``(low, high)`` length of an event along the road, m.
        length_scale: How the length is drawn in ``length``: ``"uniform"`` or ``"log"``
            (log-uniform, for lengths that span several scales).
        pothole_fraction: Probability that an event is a pothole, in [0, 1].
        method: The ISO 8608 generator, ``"sinusoids"`` or ``"filtered_noise"``.
        fade_in: Fade-in of the ISO profile, s; events start after it.
    """

    name = "mix"

    def __init__(
        self,
        duration: float = 15.0,
        *,
        classes: Any = MIX_CLASSES,
        speed: Any = MIX_SPEED,
        events: Any = MIX_EVENTS,
        height: Any = MIX_HEIGHT,
        length: Any = MIX_LENGTH,
        length_scale: str = "uniform",
        pothole_fraction: float = MIX_POTHOLE_FRACTION,
        method: str = "sinusoids",
        fade_in: float = DEFAULT_FADE_IN,
    ) -> None:
        self.duration = check_positive("duration", duration, "s")
        names = [] if isinstance(classes, str) or not hasattr(classes, "__iter__") else list(classes)
        if not names or not all(isinstance(c, str) and c.upper() in ISO8608_CLASSES for c in names):
            raise ValueError(
                f"classes must be a non-empty sequence of ISO 8608 classes from {list(ISO8608_CLASSES)}, "
                f"got {classes!r}"
            )
        self.classes = tuple(c.upper() for c in names)
        self.speed_range = _range("speed", speed, "m/s")
        if (
            isinstance(events, (str, bytes))
            or not hasattr(events, "__len__")
            or len(events) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in events)
            or not 0 <= events[0] <= events[1] <= MAX_MIX_EVENTS
        ):
            raise ValueError(
                f"events must be a pair of integers (low, high) with 0 <= low <= high <= {MAX_MIX_EVENTS}, "
                f"got {events!r}"
            )
        self.events_range = (int(events[0]), int(events[1]))
        self.height_range = _range("height", height, "m")
        self.length_range = _range("length", length, "m")
        if length_scale not in MIX_LENGTH_SCALES:
            raise ValueError(f"length_scale must be one of {list(MIX_LENGTH_SCALES)}, got {length_scale!r}")
        self.length_scale = length_scale
        self.pothole_fraction = check_nonnegative("pothole_fraction", pothole_fraction, "(a probability)")
        if self.pothole_fraction > 1.0:
            raise ValueError(f"pothole_fraction must be a probability in [0, 1], got {pothole_fraction}")
        if method not in ISO8608_METHODS:
            raise ValueError(f"method must be one of {list(ISO8608_METHODS)}, got {method!r}")
        self.method = method
        self.fade_in = check_nonnegative("fade_in", fade_in, "s")
        longest = self.length_range[1] / self.speed_range[0]
        if self.events_range[1] > 0 and self.duration < self.fade_in + longest:
            raise ValueError(
                f"a mix road of {self.duration:g} s cannot hold its longest event ({self.length_range[1]:g} m at "
                f"{self.speed_range[0]:g} m/s, {longest:g} s) after the fade-in ({self.fade_in:g} s): lengthen "
                "the episode (episode_seconds) or shorten the events (length)"
            )
        # The fastest, finest ISO road this distribution draws: built once, it checks the profile's size.
        ISO8608Road(self.classes[0], speed=self.speed_range[1], duration=self.duration, method=method)
        self._iso: ISO8608Road | None = None
        self._events = np.zeros((0, 4))  # sign, height (m), length (m), start (s)
        self._info: dict[str, Any] | None = None

    def check_grid(self, h: float) -> None:
        fastest = ISO8608Road(self.classes[0], speed=self.speed_range[1], duration=self.duration, method=self.method)
        fastest.check_grid(h)
        lasts = self.length_range[0] / self.speed_range[1]
        if self.events_range[1] > 0 and lasts < MIN_EVENT_STEPS * h:
            raise ValueError(
                f"the shortest event ({self.length_range[0]:g} m at {self.speed_range[1]:g} m/s) lasts {lasts:g} s, "
                f"fewer than {MIN_EVENT_STEPS} physics steps of {h:g} s: raise length, lower speed or physics_dt"
            )

    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new road from ``rng`` (class, speed, profile, events; see the class docstring)."""
        road_class = self.classes[int(rng.integers(len(self.classes)))]
        speed = float(rng.uniform(*self.speed_range))
        self._iso = ISO8608Road(
            road_class, speed=speed, duration=self.duration, method=self.method, fade_in=self.fade_in
        )
        self._iso.reset(rng)
        n = int(rng.integers(self.events_range[0], self.events_range[1] + 1))
        events = []
        for _ in range(n):
            sign = -1.0 if rng.random() < self.pothole_fraction else 1.0
            height = float(rng.uniform(*self.height_range))
            if self.length_scale == "log":
                length = float(np.exp(rng.uniform(*np.log(self.length_range))))
            else:
                length = float(rng.uniform(*self.length_range))
            start = float(rng.uniform(self.fade_in, self.duration - length / speed))
            events.append((sign, height, length, start))
        self._events = np.array(events, dtype=np.float64).reshape(-1, 4)
        self._info = {
            "class": road_class,
            "speed": speed,
            "events": [
                {"kind": "pothole" if e[0] < 0 else "bump", "height": e[1], "length": e[2], "start": e[3]}
                for e in events
            ],
        }

    @property
    def speed(self) -> float:
        """The drawn speed, m/s (after :meth:`reset`)."""
        if self._iso is None:
            raise RuntimeError("mix: call reset(rng) to draw a road before asking for its speed")
        return self._iso.speed

    def height(self, t: np.ndarray) -> np.ndarray:
        if self._iso is None:
            raise RuntimeError("mix: call reset(rng) to draw a road before asking for heights")
        t = np.asarray(t, dtype=np.float64)
        z = self._iso.height(t)
        speed = self._iso.speed
        for sign, height, length, start in self._events:
            x = speed * (t - start)
            inside = (x >= 0) & (x <= length)
            z = z + np.where(inside, sign * height * 0.5 * (1.0 - np.cos(2.0 * np.pi * x / length)), 0.0)
        return z

    def draw_info(self) -> dict[str, Any] | None:
        """Last draw: ``{"class", "speed" (m/s), "events": [{"kind", "height" (m), "length" (m), "start" (s)}]}``."""
        if self._info is None:
            return None
        return {**self._info, "events": [dict(e) for e in self._info["events"]]}

    def describe(self) -> str:
        lo, hi = self.speed_range
        return (
            f"mix of ISO 8608 {', '.join(self.classes)} at {lo:g}-{hi:g} m/s with "
            f"{self.events_range[0]}-{self.events_range[1]} bumps or potholes"
        )

    def __repr__(self) -> str:
        return (
            f"MixRoad(duration={self.duration}, classes={self.classes}, speed={self.speed_range}, "
            f"events={self.events_range}, height={self.height_range}, length={self.length_range}, "
            f"length_scale={self.length_scale!r}, "
            f"pothole_fraction={self.pothole_fraction}, method={self.method!r})"
        )


# --------------------------------------------------------------------------- #
# Road specification -> Road
# --------------------------------------------------------------------------- #

ROAD_NAMES: tuple[str, ...] = ("paper", *(f"iso8608-{c}" for c in ISO8608_CLASSES), "bump", "pothole", "sine")
ROAD_OPTIONS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "iso8608": ("method", "n_min", "n_max", "dx", "fade_in", "seed"),
    "bump": ("height", "length", "start", "duration"),
    "pothole": ("height", "length", "start", "duration"),
    "sine": ("amplitude", "frequency"),
    "array": ("dt", "name"),
    "csv": ("name",),
    "mix": ("classes", "speed", "events", "height", "length", "length_scale", "pothole_fraction", "method", "fade_in"),
}
# Distributions of roads, a new one per reset, for training; not among the evaluation roads (ROAD_NAMES).
TRAINING_ROADS: tuple[str, ...] = ("mix",)
ACCEPTED_ROADS = (
    f"a susp_gym.road.Road, one of {list(ROAD_NAMES + TRAINING_ROADS)}, an (n, 2) array of (time s, height m), "
    "a 1-D array of heights with road_options={'dt': ...}, or the path of a CSV file of time, height"
)


def _check_options(kind: str, options: dict[str, Any]) -> None:
    unknown = sorted(set(options) - set(ROAD_OPTIONS[kind]))
    if unknown:
        raise ValueError(
            f"road_options {unknown} are not options of a {kind} road; allowed: {list(ROAD_OPTIONS[kind])}"
        )


def build_road(
    spec: Any,
    speed: float = DEFAULT_SPEED,
    episode_seconds: float | None = None,
    options: dict[str, Any] | None = None,
) -> Road:
    """Turn a road specification (the env's ``road`` option) into a :class:`Road`.

    Args:
        spec: A :class:`Road` (used as is), a name from :data:`ROAD_NAMES` or
            :data:`TRAINING_ROADS`, an
            array (see :meth:`TabulatedRoad.from_array`) or a CSV path (str or
            ``Path`` ending in ``.csv``).
        speed: Driving speed, m/s (ISO roads, bump and pothole).
        episode_seconds: Length of a paper, ISO or sine road, s (15 s when
            ``None``); the other roads have their own length.
        options: Road-specific keyword arguments (:data:`ROAD_OPTIONS`).

    Raises:
        ValueError: On an unknown road or option, or an invalid value; the
            message lists what is accepted.
    """
    options = {} if options is None else options
    if not isinstance(options, dict):
        raise ValueError(f"road_options must be a dict or None, got {type(options).__name__}")
    seconds = 15.0 if episode_seconds is None else episode_seconds
    if isinstance(spec, Road):
        if options:
            raise ValueError("road_options are for a named, array or CSV road; a Road object takes its own arguments")
        return spec
    if isinstance(spec, (np.ndarray, list, tuple)):
        _check_options("array", options)
        return TabulatedRoad.from_array(spec, **options)
    if isinstance(spec, os.PathLike) or (isinstance(spec, str) and spec.lower().endswith(".csv")):
        _check_options("csv", options)
        return TabulatedRoad.from_csv(spec, **options)
    if not isinstance(spec, str):
        raise ValueError(f"road must be {ACCEPTED_ROADS}; got {type(spec).__name__}")
    if spec == "paper":
        _check_options("paper", options)
        return PaperRoad(duration=seconds)
    if spec.startswith("iso8608-") and spec[len("iso8608-") :] in ISO8608_CLASSES:
        _check_options("iso8608", options)
        return ISO8608Road(spec[len("iso8608-") :], speed=speed, duration=seconds, **options)
    if spec in ("bump", "pothole"):
        _check_options(spec, options)
        cls = BumpRoad if spec == "bump" else PotholeRoad
        return cls(speed=speed, **options)
    if spec == "sine":
        _check_options("sine", options)
        return SineRoad(duration=seconds, **options)
    if spec == "mix":
        _check_options("mix", options)
        if speed != DEFAULT_SPEED:
            raise ValueError(
                f"road='mix' draws its speed from road_options['speed'] (default {MIX_SPEED} m/s); "
                f"leave speed at its default, got speed={speed}"
            )
        return MixRoad(duration=seconds, **options)
    raise ValueError(f"road must be {ACCEPTED_ROADS}; got {spec!r}")

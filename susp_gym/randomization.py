"""Model mismatch: draw the plant's true parameters around a centre car.

The plant integrates one car (its *truth*); the filter and the controllers are
designed on another (the *nominal* model, ``env.unwrapped.nominal_params``), as
safe-control-gym separates ``inertial_prop`` from ``prior_prop``. With
randomisation on, every reset draws a new truth; the nominal model never moves.

Ranges are uniform and independent per parameter. A range is either a relative
half-width ``f`` (the value is drawn in ``[c (1 - f), c (1 + f)]`` around the
centre car's value ``c``) or an absolute interval ``(low, high)`` in SI units.
The default ranges are those of the robustness issue: sprung mass +/-20 %,
linear and cubic stiffness and linear and quadratic damping +/-15 %.

This module is plain numerics: it takes a :class:`numpy.random.Generator` (the
env's ``np_random``) and returns :class:`~susp_gym.params.QuarterCarParams`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from susp_gym.params import QuarterCarParams

# Robustness issue: "sprung mass +/-20 %, the stiffness and damping coefficients +/-15 %".
DEFAULT_RANGES: dict[str, float] = {"m_s": 0.20, "k_s": 0.15, "k_sn": 0.15, "b_s": 0.15, "b_sn": 0.15}

RANDOMIZABLE: tuple[str, ...] = ("m_s", "m_u", "k_s", "k_sn", "b_s", "b_sn", "k_t")
"""Parameters a range may be given for (``x_r``, ``g`` and ``damper`` describe the test, not the car)."""

Interval = tuple[float, float]


def parse_ranges(randomize: Any, center: QuarterCarParams) -> dict[str, Interval] | None:
    """Turn the ``randomize`` option into absolute sampling intervals.

    Args:
        randomize: ``False`` (no randomisation), ``True`` (:data:`DEFAULT_RANGES`),
            or a mapping from parameter name to a relative half-width in [0, 1)
            or an absolute ``(low, high)`` interval in SI units.
        center: The car the relative ranges are taken around (the env's ``params``).

    Returns:
        ``None`` when randomisation is off, else ``{name: (low, high)}`` in the
        order of :data:`RANDOMIZABLE` (which fixes the order of the draws).

    Raises:
        ValueError: For an unknown name, a negative or >= 1 half-width, an
            interval with ``low > high``, or bounds the parameter cannot take.
    """
    if isinstance(randomize, (bool, np.bool_)):
        if not randomize:
            return None
        spec: Mapping[str, Any] = DEFAULT_RANGES
    elif isinstance(randomize, Mapping):
        spec = randomize
    else:
        raise ValueError(
            f"randomize must be True, False or a dict {{parameter: half-width or (low, high)}}, got {randomize!r}"
        )
    unknown = sorted(set(spec) - set(RANDOMIZABLE))
    if unknown:
        raise ValueError(f"randomize: unknown parameter(s) {unknown}; allowed: {list(RANDOMIZABLE)}")
    out: dict[str, Interval] = {}
    for name in RANDOMIZABLE:
        if name not in spec:
            continue
        value = spec[name]
        c = float(getattr(center, name))
        if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
            f = float(value)
            if not (math.isfinite(f) and 0.0 <= f < 1.0):
                raise ValueError(f"randomize[{name!r}]: a relative half-width must be in [0, 1), got {value!r}")
            low, high = c * (1.0 - f), c * (1.0 + f)
        else:
            try:
                low, high = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(
                    f"randomize[{name!r}] must be a half-width in [0, 1) or a (low, high) pair, got {value!r}"
                ) from None
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(f"randomize[{name!r}]: need finite low <= high, got {value!r}")
        # Validate both ends as a car now rather than failing at some reset.
        center.replace(**{name: low})
        center.replace(**{name: high})
        out[name] = (low, high)
    return out


def sample_params(
    center: QuarterCarParams, ranges: Mapping[str, Interval] | None, rng: np.random.Generator
) -> QuarterCarParams:
    """Draw a car: every parameter in ``ranges`` uniformly in its interval, the rest from ``center``.

    Exactly one uniform draw per ranged parameter, in the order of ``ranges``, so
    a seeded generator gives the same car every time. ``ranges=None`` returns
    ``center`` itself and draws nothing.
    """
    if not ranges:
        return center
    u = rng.random(len(ranges))
    changes = {name: low + (high - low) * ui for (name, (low, high)), ui in zip(ranges.items(), u, strict=True)}
    return center.replace(**changes)


def relative_deviation(params: QuarterCarParams, nominal: QuarterCarParams) -> dict[str, float]:
    """``params / nominal - 1`` for every randomisable parameter (0 where the nominal value is 0)."""
    out = {}
    for name in RANDOMIZABLE:
        ref = float(getattr(nominal, name))
        out[name] = float(getattr(params, name)) / ref - 1.0 if ref != 0.0 else 0.0
    return out

"""Checks of user input shared by the env options and the roads, with errors that say what is allowed."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_positive(name: str, value: Any, unit: str) -> float:
    """``value`` as a float if it is a finite number > 0, else ``ValueError`` naming ``name`` and ``unit``."""
    value = _number(name, value, unit)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value}")
    return value


def check_nonnegative(name: str, value: Any, unit: str) -> float:
    """``value`` as a float if it is a finite number >= 0, else ``ValueError`` naming ``name`` and ``unit``."""
    value = _number(name, value, unit)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0 {unit}, got {value}")
    return value


def _number(name: str, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number in {unit}, got {value!r}")
    return float(value)

"""Shared fixtures."""

from __future__ import annotations

import numpy as np
import pytest

import susp_gym  # noqa: F401  (registers the env)
from susp_gym.params import QuarterCarParams


@pytest.fixture
def params() -> QuarterCarParams:
    return QuarterCarParams()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)

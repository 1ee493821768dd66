"""Shared fixtures."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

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


@pytest.fixture(autouse=True, scope="session")
def _private_oracle_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The oracle's cache in a directory of the test session: tests neither read nor fill the user's."""
    mp = pytest.MonkeyPatch()
    mp.setenv("SUSP_GYM_CACHE", str(tmp_path_factory.mktemp("susp-gym-cache")))
    yield
    mp.undo()


@pytest.fixture
def benchmark_script() -> Callable[[str], ModuleType]:
    """Load ``benchmarks/<name>.py`` (a script, not a package) as a module."""

    def load(name: str) -> ModuleType:
        path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load

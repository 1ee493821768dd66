"""numba's disk cache follows edits to the modules a cached kernel calls (susp_gym.jit_cache)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from numba.core.dispatcher import Dispatcher

from susp_gym import core
from susp_gym.jit_cache import _SourcesKeyedCache


def test_core_kernels_are_keyed_on_all_physics_sources():
    kernels = [
        obj for obj in vars(core).values() if isinstance(obj, Dispatcher) and obj.py_func.__module__ == core.__name__
    ]
    assert {k.__name__ for k in kernels} >= {"step_block", "step_batch", "reset_kernel"}
    assert all(isinstance(k._cache, _SourcesKeyedCache) for k in kernels)


def _run(tmp_path, code):
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path / "cache")},
    )
    return out.stdout.strip()


def test_editing_a_callee_recompiles_the_cached_caller(tmp_path):
    callee = "from numba import njit\n@njit(cache=True)\ndef value():\n    return {}\n"
    caller = textwrap.dedent(
        """
        from numba import njit
        from callee import value
        from susp_gym.jit_cache import key_on_sources
        @njit(cache=True)
        def run():
            return value()
        key_on_sources({keys})
        """
    )
    main = "import caller; print(caller.run())"
    (tmp_path / "callee.py").write_text(callee.format(1))
    (tmp_path / "caller.py").write_text(caller.format(keys=["callee", "caller"]))
    assert _run(tmp_path, main) == "1"  # compiled and cached
    # numba alone keys the cached caller on caller.py only and would print 1 again.
    (tmp_path / "callee.py").write_text(callee.format(2))
    assert _run(tmp_path, main) == "2"

"""numba's on-disk cache, keyed on every physics source file rather than one.

numba keys a cached function on the source of its own file only. A kernel that
calls functions of other modules keeps its compiled copy of them: edit
``kalman.py`` and the cached ``core.step_block`` still runs the old filter
until ``core.py`` itself changes (this happened while speeding up the filter:
the env ran the previous version, silently). :func:`key_on_sources` adds a
hash of a set of source files to the cache key of every cached kernel of those
modules, so an edit to any of them recompiles all of them (a few seconds, once).
"""

from __future__ import annotations

import hashlib
import importlib
from collections.abc import Iterable
from pathlib import Path

from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher


class _SourcesKeyedCache(FunctionCache):
    """A ``FunctionCache`` whose index key also carries a hash of other source files."""

    def __init__(self, py_func, sources_hash: str) -> None:
        super().__init__(py_func)
        self._sources_hash = sources_hash

    def _index_key(self, sig, codegen):
        # Any hashable, picklable key works for numba's index; wrapping (rather
        # than unpacking numba's private tuple) survives changes of its layout.
        return (super()._index_key(sig, codegen), self._sources_hash)


def sources_hash(module_names: Iterable[str]) -> str:
    """SHA-256 over the source files of the (imported) modules named, in the order given."""
    digest = hashlib.sha256()
    for name in module_names:
        digest.update(Path(importlib.import_module(name).__file__).read_bytes())
    return digest.hexdigest()


def key_on_sources(module_names: Iterable[str]) -> int:
    """Key the cache of every cached numba function defined in the modules named on all their sources.

    Call it before the kernels are first compiled (at import). Functions already
    compiled in this process keep their code; only what is loaded or saved later
    uses the new key.

    Returns:
        The number of functions re-keyed.
    """
    names = list(module_names)
    key = sources_hash(names)
    count = 0
    if not hasattr(FunctionCache, "_index_key"):  # a numba whose cache internals moved: plain per-file keys
        return 0
    for module in map(importlib.import_module, names):
        for obj in list(vars(module).values()):
            if (
                isinstance(obj, Dispatcher)
                and obj.py_func.__module__ == module.__name__
                and isinstance(getattr(obj, "_cache", None), FunctionCache)
                and not isinstance(obj._cache, _SourcesKeyedCache)
            ):
                obj._cache = _SourcesKeyedCache(obj.py_func, key)
                count += 1
    return count

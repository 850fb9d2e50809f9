"""numba's on-disk cache (``cache=True``) for kernels that call other modules' kernels.

numba keys a cached function on its own source file only: after an edit of
``elastic.py``, a cached fused kernel in ``advance.py`` that calls it would still
load (and run, or crash on) the old machine code. :func:`tie_cache_to_callees`
folds the callee modules' stamps into the caller's cache key, so a stale entry is
simply not found and the caller recompiles. Every kernel that calls across modules
is tied here (the fused world kernels, the baselines' stepper).
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["tie_cache_to_callees", "cache_stamp"]


def tie_cache_to_callees(dispatcher, *modules: ModuleType) -> None:
    """Fold the source stamps (name, mtime, size) of ``modules`` into ``dispatcher``'s
    cache key. Uses numba's cache internals; if they change, caching falls back to
    numba's own behaviour (``cache_stamp`` then shows no callee: a test checks it)."""
    try:
        cache_file = dispatcher._cache._cache_file
        stamps = [cache_file._source_stamp]
        for module in modules:
            st = os.stat(module.__file__)
            stamps.append((os.path.basename(module.__file__), st.st_mtime, st.st_size))
        cache_file._source_stamp = tuple(stamps)
    except (AttributeError, OSError, TypeError):
        pass


def cache_stamp(dispatcher):
    """The stamp ``dispatcher``'s cache entries are keyed on (``None`` if unknown)."""
    try:
        return dispatcher._cache._cache_file._source_stamp
    except AttributeError:
        return None

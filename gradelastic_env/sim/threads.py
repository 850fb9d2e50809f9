"""numba's thread count for the parallel kernels, without taking torch's threads.

numba's OpenMP threading layer starts its thread pool at the first parallel kernel
or thread-count query in a process (here: a world's or a batch's first step), and in
starting it sets the OpenMP runtime's thread count, which torch's CPU kernels read
when they share that runtime. A learner set to one thread (``torch.set_num_threads(1)``,
as the agent configs' ``torch_threads`` does) that had run a forward pass then ran
its kernels on a team of two: measured on this project's 2-core machine,
``torch.get_num_threads()`` went from 1 to 2 at the first step of a native batch, and
SAC on Push-v0 (one copy, a gradient step per env step) beside two busy processes ran
11 steps/s against 48 with this module, its second OpenMP thread waiting at every
barrier for a core (idle, both ran 63-77). :func:`thread_count` starts the pool with
torch's count put back; numba's kernels keep their own threads (they are given the
count per call).

Nothing here imports torch: a torch that the process has already imported is looked
up in ``sys.modules``; one imported later sets its own count afterwards.
"""

from __future__ import annotations

import contextlib
import sys

import numba

__all__ = ["thread_count", "set_thread_count", "threads_set_to"]

_started = False


def _start() -> None:
    """Start numba's thread pool (once), an already imported torch's count kept."""
    global _started
    if _started:
        return
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    numba.get_num_threads()  # starts the pool (and sets the OpenMP runtime's count)
    if before is not None and torch.get_num_threads() != before:
        torch.set_num_threads(before)
    _started = True


def thread_count() -> int:
    """``numba.get_num_threads()``, the pool started as :func:`_start` does."""
    _start()
    return numba.get_num_threads()


def set_thread_count(n: int) -> None:
    """``numba.set_num_threads(n)`` (capped at ``NUMBA_NUM_THREADS``), the pool started
    as :func:`_start` does."""
    _start()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


@contextlib.contextmanager
def threads_set_to(n: int | None):
    """A block run with :func:`set_thread_count` ``(n)`` (``None``: as it is), the
    count from before put back after it."""
    previous = thread_count()
    try:
        if n is not None:
            set_thread_count(n)
        yield
    finally:
        numba.set_num_threads(previous)

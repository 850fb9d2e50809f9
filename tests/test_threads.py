"""numba's thread pool starts without taking torch's thread count (sim/threads.py).

Each check runs in a fresh process: the pool starts once per process, and the test
session's own envs have started it long before.
"""

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("torch")

pytestmark = pytest.mark.skipif(
    (os.cpu_count() or 1) < 2, reason="one core: numba and torch both run one thread"
)


def _run(code: str) -> str:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS")}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_a_native_batch_keeps_a_one_thread_learner_at_one_thread():
    # torch at one thread and its learner built before the envs step, as agents/train.py
    # does; the batch's first step starts numba's pool, which used to set the shared
    # OpenMP runtime's count to numba's (measured: torch 1 -> 2 threads)
    out = _run("""
        import torch
        torch.set_num_threads(1)
        # a learner's first forward pass: its parallel kernel starts torch's OpenMP use
        torch.nn.Linear(256, 256)(torch.ones(256, 256)).sum().item()
        import gymnasium as gym
        import numpy as np
        import gradelastic_env  # noqa: F401
        envs = gym.make_vec("GradElastic/Push-v0", num_envs=8)
        envs.reset(seed=0)
        envs.step(np.zeros((8, 2), dtype=np.float32))
        import numba
        print(torch.get_num_threads(), numba.get_num_threads(), numba.config.NUMBA_NUM_THREADS)
    """)
    torch_threads, numba_threads, numba_limit = map(int, out.split())
    assert torch_threads == 1
    # numba's kernels still get all their threads: the fix does not take them away
    assert numba_threads == numba_limit >= 2


def test_set_thread_count_caps_at_numba_num_threads_and_keeps_torch():
    out = _run("""
        import torch
        torch.set_num_threads(1)
        torch.nn.Linear(256, 256)(torch.ones(256, 256)).sum().item()
        import numba
        from gradelastic_env.sim.threads import set_thread_count, thread_count
        set_thread_count(10_000)
        a = thread_count()
        set_thread_count(0)
        print(torch.get_num_threads(), a, thread_count(), numba.config.NUMBA_NUM_THREADS)
    """)
    torch_threads, capped, floor, limit = map(int, out.split())
    assert torch_threads == 1
    assert capped == limit
    assert floor == 1

"""The simulator: voxels -> gradational mesh -> kernels -> world (DESIGN.md §2-§5).

``voxels`` (grids from primitives and files), ``mesh`` (the gradational resolution
mesh), ``elastic`` / ``contact`` / ``self_contact`` (the ``@njit`` kernels over
arrays), ``settings`` (the world's settings objects, which check themselves),
``stepping`` (the stable sub-step and the energy guard), ``advance`` (the fused
kernels that run one control step), ``tangled`` (the shared-rotation relaxation of
tangled states), ``threads`` (numba's thread count, started without taking torch's),
``state`` (state, step results, divergence) and ``world`` (the
:class:`~gradelastic_env.sim.world.World` that ties them together). Nothing here
imports gymnasium or anything above it.
"""

import os

# numba's OpenMP threads (the batch and parallel=True kernels) spin between
# parallel regions, by default for 300,000 turns, before they sleep. On a machine
# with few cores that spin takes the core from whatever runs next: measured on 2
# cores with another process running, a 64x64 PPO update in the same process took
# 75 ms after the first batch step instead of 1.2 ms, and a batch step of 32 copies
# 6.9 ms instead of 0.7. A short spin (10,000 turns) still bridges the two parallel
# regions of a parallel world's sub-step (sleeping threads would cost it up to 5x on
# a small mesh) and then lets the core go. A user's own setting is kept; it must be
# set before the OpenMP runtime starts, which is at the first parallel kernel call.
os.environ.setdefault("GOMP_SPINCOUNT", "10000")

"""The simulator: voxels -> gradational mesh -> kernels -> world (DESIGN.md §2-§5).

``voxels`` (grids from primitives and files), ``mesh`` (the gradational resolution
mesh), ``elastic`` / ``contact`` / ``self_contact`` (the ``@njit`` kernels over
arrays), ``settings`` (the world's settings objects, which check themselves),
``stepping`` (the stable sub-step and the energy guard), ``advance`` (the fused
kernels that run one control step), ``tangled`` (the shared-rotation relaxation of
tangled states), ``state`` (state, step results, divergence) and ``world`` (the
:class:`~gradelastic_env.sim.world.World` that ties them together). Nothing here
imports gymnasium or anything above it.
"""

import os

# numba's OpenMP threads (the batch and parallel=True kernels) spin between
# parallel regions by default. On a machine with few cores that spin takes the
# core from whatever runs next: measured on 2 cores, a 64x64 PPO update in the
# same process ran 1.2 ms before the first batch step and 75 ms after it, and a
# batch step of 32 copies took 6.9 ms instead of 0.7 ms while another process ran.
# Passive threads sleep instead (a user's own setting is kept); it must be set
# before the OpenMP runtime starts, which is at the first parallel kernel call.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

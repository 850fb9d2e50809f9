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

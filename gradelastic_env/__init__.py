"""gradelastic_env: elastic bodies on a gradational voxel mesh, as Gymnasium environments.

The package is laid out one way down (voxels -> mesh -> world -> env -> agent):

- :mod:`gradelastic_env.sim`: the simulator (voxels, mesh, elastic / contact /
  self-contact kernels, the world); it never imports gymnasium;
- :mod:`gradelastic_env.envs`: the Gymnasium tasks, their scene settings and rendering;
- :mod:`gradelastic_env.bench`: the measurements (speed, throughput, accuracy,
  stability, the baselines, figures);
- :mod:`gradelastic_env.cli`: the ``gradelastic`` command.

Importing the package registers the environments (cheaply: entry points are
strings, so no kernel is compiled and neither torch nor pygame is imported)::

    import gymnasium as gym
    import gradelastic_env

    gym.register_envs(gradelastic_env)
    env = gym.make("GradElastic/Push-v0", render_mode="rgb_array")
"""

from .envs import ENV_IDS

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "__version__"]

"""gradelastic_env: elastic bodies on a gradational voxel mesh, as Gymnasium environments.

Importing the package registers the environments (cheaply: entry points are
strings, so no kernel is compiled and neither torch nor pygame is imported)::

    import gymnasium as gym
    import gradelastic_env

    gym.register_envs(gradelastic_env)
    env = gym.make("GradElastic/Push-v0", render_mode="rgb_array")
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_IDS = ("GradElastic/Push-v0", "GradElastic/Shape-v0")

if "GradElastic/Push-v0" not in registry:
    register(
        id="GradElastic/Push-v0",
        entry_point="gradelastic_env.envs.push:PushEnv",
        max_episode_steps=200,
    )
if "GradElastic/Shape-v0" not in registry:
    register(
        id="GradElastic/Shape-v0",
        entry_point="gradelastic_env.envs.shape:ShapeEnv",
        max_episode_steps=200,
    )

"""The GradElastic environments (Gymnasium), one level above the simulator.

``base`` (what the tabletop tasks share; ``tabletop3d`` its 3D scene), ``push``,
``shape``, ``push3d`` and ``shape3d`` (the tasks),
``scene`` (scene settings: the YAML defaults in ``scenes/`` shipped as package data,
keyword overrides, the mesh under an element budget), ``features`` (what the tasks
read off the world, batch-first), ``vector`` (the native vector envs of
``gymnasium.make_vec``), ``render`` and ``render3d`` (headless frames),
``occupancy`` (3D shapes on a voxel grid) and ``viewer`` (the pygame window).
Importing this package only registers the ids: entry points are strings, so no
kernel is compiled.
"""

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS"]

# id -> (entry point, native vector entry point, max_episode_steps)
_ENTRY_POINTS = {
    "GradElastic/Push-v0": ("gradelastic_env.envs.push:PushEnv",
                            "gradelastic_env.envs.vector:PushVectorEnv", 200),
    "GradElastic/Shape-v0": ("gradelastic_env.envs.shape:ShapeEnv",
                             "gradelastic_env.envs.vector:ShapeVectorEnv", 200),
    "GradElastic/Push3D-v0": ("gradelastic_env.envs.push3d:Push3DEnv",
                              "gradelastic_env.envs.vector:Push3DVectorEnv", 200),
    "GradElastic/Shape3D-v0": ("gradelastic_env.envs.shape3d:Shape3DEnv",
                               "gradelastic_env.envs.vector:Shape3DVectorEnv", 200),
}
ENV_IDS = tuple(_ENTRY_POINTS)

for _env_id, (_entry_point, _vector_entry_point, _steps) in _ENTRY_POINTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, vector_entry_point=_vector_entry_point,
                 max_episode_steps=_steps)

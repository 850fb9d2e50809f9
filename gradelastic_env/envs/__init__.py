"""The GradElastic environments (Gymnasium), one level above the simulator.

``base`` (what the tabletop tasks share), ``push`` and ``shape`` (the tasks),
``scene`` (scene settings: the YAML defaults in ``scenes/`` shipped as package data,
keyword overrides, the mesh under an element budget), ``render`` (headless frames)
and ``viewer`` (the pygame window). Importing this package only registers the ids:
entry points are strings, so no kernel is compiled.
"""

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS"]

# id -> (entry point, max_episode_steps)
_ENTRY_POINTS = {
    "GradElastic/Push-v0": ("gradelastic_env.envs.push:PushEnv", 200),
    "GradElastic/Shape-v0": ("gradelastic_env.envs.shape:ShapeEnv", 200),
}
ENV_IDS = tuple(_ENTRY_POINTS)

for _env_id, (_entry_point, _steps) in _ENTRY_POINTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)

"""Fixtures the test modules share."""

from __future__ import annotations

import gymnasium as gym
import pytest


@pytest.fixture
def batch_push_id():
    """A Push-v0 id that registers a vector entry point (a stand-in for the native batch:
    a SyncVectorEnv made from the keywords it is given), and the list of its calls
    ``(num_envs, autoreset_mode, render_mode, scene keywords)``; unregistered after."""
    calls = []

    def entry_point(num_envs, autoreset_mode, render_mode=None, **kwargs):
        calls.append((num_envs, autoreset_mode, render_mode, kwargs))
        return gym.make_vec("GradElastic/Push-v0", num_envs=num_envs, vectorization_mode="sync",
                            vector_kwargs={"autoreset_mode": autoreset_mode},
                            render_mode=render_mode, **kwargs)

    env_id = "GradElasticTest/PushBatch-v0"
    gym.register(env_id, entry_point="gradelastic_env.envs.push:PushEnv", max_episode_steps=12,
                 vector_entry_point=entry_point)
    try:
        yield env_id, calls
    finally:
        del gym.registry[env_id]

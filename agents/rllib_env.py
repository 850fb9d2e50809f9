"""What runs inside RLlib's env runners: the env creator and the episode callback.

:func:`make_env` is registered with ``ray.tune.registry.register_env`` under
:data:`ENV_NAME`. RLlib's ``SingleAgentEnvRunner`` calls it with the run's
``env_config`` plus ``num_envs`` (``gym_env_vectorize_mode="vector_entry_point"``:
"the creator already returns a ``gymnasium.vector.VectorEnv``"), and it returns
the id's native batch, ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` (for Push-v0 a
:class:`~gradelastic_env.envs.vector.PushVectorEnv`: N copies stepped by one
kernel call), in its default ``NEXT_STEP`` autoreset mode, which is the one RLlib's
env runner expects (the step after an episode's end returns the reset), under the
vector forms of the run's wrappers and :class:`SpreadSeeds`. Without ``num_envs``
(RLlib asking for a single env) it returns the single env with the single-env
wrappers.

The batch's numba kernels use as many threads as the env runner reserved CPUs
(``env_config["threads"]``, the run's ``num_cpus_per_env_runner``), so that env
runners sharing a node do not oversubscribe it.

:class:`EpisodeStats` (an ``RLlibCallback``) logs each finished episode as an
item ``{"r": return, "l": length, "is_success": success}`` (``episodes``, RLlib's
``item_series``: the items of all env runners, gathered per training iteration),
which the training loop writes to the run's Monitor file and averages as SB3 does.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper
from ray.rllib.callbacks.callbacks import RLlibCallback

__all__ = ["ENV_NAME", "make_env", "SpreadSeeds", "EpisodeStats"]

# The name the creator is registered under (ray.tune.registry.register_env).
ENV_NAME = "gradelastic"


class SpreadSeeds(VectorWrapper):
    """Give every copy of every env runner its own seed.

    RLlib resets env runner ``w`` (1-based; 0 is the driver's) with
    ``seed = run_seed + w``, and a vector env seeds copy ``j`` with ``seed + j``, so
    runners ``w`` and ``w + 1`` would share all but one seed and draw the same
    goals and starting states for the whole run. Here copy ``j`` of runner ``w``
    gets ``run_seed + (w - 1) N + j`` (``N`` copies a runner): the seeds of a
    ``vec_env: native`` SB3 run with ``W N`` copies, each used once. (The creator
    is not told ``w`` when RLlib asks for a vector env, so it is read off the seed.)
    """

    def __init__(self, env, run_seed: int):
        super().__init__(env)
        self.run_seed = int(run_seed)

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (int, np.integer)):
            runner = max(int(seed) - self.run_seed, 1)
            seed = [self.run_seed + (runner - 1) * self.num_envs + j for j in range(self.num_envs)]
        return self.env.reset(seed=seed, options=options)


def make_env(env_config: dict[str, Any]):
    """The env creator (see the module): ``env_config`` holds ``env_id``, ``env_kwargs``,
    ``wrappers``, ``threads``, ``seed`` (the run's), and ``num_envs`` when RLlib asks
    for a vector env."""
    import gradelastic_env  # noqa: F401  (registers the ids in this worker)
    from gradelastic_env.sim.threads import set_thread_count

    from .wrappers import VECTOR_WRAPPERS, apply_wrappers

    env_id = env_config["env_id"]
    env_kwargs = dict(env_config.get("env_kwargs") or {})
    wrappers = list(env_config.get("wrappers") or [])
    set_thread_count(env_config.get("threads", 1))
    num_envs = env_config.get("num_envs")
    if num_envs is None:
        return apply_wrappers(gym.make(env_id, **env_kwargs), wrappers)
    env = gym.make_vec(env_id, num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                       **env_kwargs)
    try:
        for name in wrappers:
            env = VECTOR_WRAPPERS[name](env)
        return SpreadSeeds(env, env_config["seed"])
    except BaseException:
        env.close()
        raise


class EpisodeStats(RLlibCallback):
    """Log each finished episode's return, length and success."""

    def on_episode_end(self, *, episode, metrics_logger, prev_episode_chunks=None, **kwargs):
        # an episode that spans samples comes in chunks: this one ends it, the earlier
        # ones this env runner sampled come with it
        chunks = [episode, *(prev_episode_chunks or [])]
        success = bool(episode.get_infos(-1).get("is_success", False))
        metrics_logger.log_value(
            "episodes", {"r": float(sum(c.get_return() for c in chunks)),
                         "l": int(sum(len(c) for c in chunks)), "is_success": success},
            reduce="item_series")

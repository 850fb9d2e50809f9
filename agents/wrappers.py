"""Agent-side wrappers, named in a config's ``wrappers`` list (looked up in
:data:`WRAPPERS`, never evaluated). They change what the policy sees and how its
action is read, never the environment's dynamics, reward or success test.

- ``goal_frame`` (Push): express the observation in the frame of the push, the
  x axis pointing from the body's centre of mass to the goal, and rotate the
  policy's action back into the world. A push toward the goal is then always
  "+x" and getting behind the body always "-x", whatever the goal's direction,
  so one behaviour serves every goal instead of being relearned per direction.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["GoalFrame", "WRAPPERS", "apply_wrappers"]


class GoalFrame(gym.Wrapper):
    """Push-v0 observation and action in the body-to-goal frame.

    Observation (float32, in ``[-2, 2]``; positions in arena units, velocities
    in units of ``manipulator_speed``), with ``R`` the rotation taking the
    body-to-goal direction to +x:

    | Index          | Feature                                             |
    |----------------|-----------------------------------------------------|
    | 0, 1           | ``R (circle - centre)``                             |
    | 2, 3           | ``R`` circle velocity                               |
    | 4, 5           | ``R`` centre-of-mass velocity                       |
    | 6              | distance centre to goal                             |
    | 7, 8           | centre of mass (world frame, for the walls)         |
    | 9, 10          | ``cos, sin`` of the goal direction                  |
    | 11, 12         | ``R`` centre of mass (the walls in the push frame)  |
    | 13 .. 13+2S-1  | ``R (surface vertex - centre)`` (the body's shape)  |

    Action: ``(ax, ay)`` in the push frame; the env receives ``R^T a``.
    """

    def __init__(self, env):
        super().__init__(env)
        n = env.observation_space.shape[0]
        self._s2 = n - 10  # 2 S surface coordinates
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(13 + self._s2,), dtype=np.float32)
        self._rot = np.eye(2)

    def _transform(self, obs):
        s2 = self._s2
        surface = obs[:s2].reshape(-1, 2)
        m, mv, c, cv, g = (obs[s2 + 2 * i: s2 + 2 * i + 2].astype(np.float64) for i in range(5))
        d = g - c
        dist = float(np.hypot(*d))
        cos, sin = (d / dist) if dist > 1e-9 else (1.0, 0.0)
        rot = np.array([[cos, sin], [-sin, cos]])  # world -> push frame
        self._rot = rot
        out = np.concatenate([
            rot @ (m - c), rot @ mv, rot @ cv, [dist], c, [cos, sin], rot @ c,
            ((surface - c) @ rot.T).ravel(),
        ])
        return np.clip(out, -2.0, 2.0).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._transform(obs), info

    def step(self, action):
        world = self._rot.T @ np.asarray(action, dtype=np.float64)
        obs, reward, terminated, truncated, info = self.env.step(world.astype(np.float32))
        return self._transform(obs), reward, terminated, truncated, info


WRAPPERS = {"goal_frame": GoalFrame}


def apply_wrappers(env, names):
    for name in names or ():
        env = WRAPPERS[name](env)
    return env

"""Agent-side wrappers, named in a config's ``wrappers`` list (looked up in
:data:`WRAPPERS`, never evaluated). They change what the policy sees and how its
action is read, never the environment's dynamics, reward or success test.

- ``goal_frame`` (Push): express the observation in the frame of the push, the
  x axis pointing from the body's centre of mass to the goal, and rotate the
  policy's action back into the world. A push toward the goal is then always
  "+x" and getting behind the body always "-x", whatever the goal's direction,
  so one behaviour serves every goal instead of being relearned per direction.
- ``shape_frame`` (Shape): the same idea for Shape-v0. The frame is the
  target's own: centred on the body's centre of mass, its x axis along the
  target's narrow direction (where it must be pressed), fixed for the episode
  at reset. Besides the rotated body outline it gives the per-direction
  "excess" (body radius minus target radius at 16 angles), i.e. where the body
  still sticks out of the target and must be pressed in.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["GoalFrame", "ShapeFrame", "WRAPPERS", "apply_wrappers"]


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


SHAPE_ANGLES = 16


def _polar_radius(points: np.ndarray, n: int = SHAPE_ANGLES) -> np.ndarray:
    """Radius of a closed outline around the origin at ``n`` angles ``2 pi k / n``
    (interpolated over the points sorted by angle)."""
    ang = np.arctan2(points[:, 1], points[:, 0])
    r = np.hypot(points[:, 0], points[:, 1])
    order = np.argsort(ang)
    ang, r = ang[order], r[order]
    ang = np.concatenate([ang - 2 * np.pi, ang, ang + 2 * np.pi])
    r = np.concatenate([r, r, r])
    return np.interp(np.linspace(0.0, 2 * np.pi, n, endpoint=False), ang, r)


class ShapeFrame(gym.Wrapper):
    """Shape-v0 observation and action in the target's frame.

    At reset the target outline (relative to the body's centre) fixes a rotation
    ``R`` taking its narrow principal axis (smallest second moment) to +x, the
    sign chosen by the outline's third moment (so a flat side or a dent is
    always on the same side). The target moves with the body's centre but does
    not turn, so ``R`` holds for the episode. Observation (float32, in
    ``[-2, 2]``; positions in arena units, velocities in units of
    ``manipulator_speed``), ``S`` surface vertices, ``K = 16`` angles:

    | Index               | Feature                                              |
    |---------------------|------------------------------------------------------|
    | 0, 1                | ``R (circle - centre)``                              |
    | 2, 3                | ``R`` circle velocity                                |
    | 4, 5                | ``R`` centre-of-mass velocity                        |
    | 6, 7                | centre of mass (world frame, for the walls)          |
    | 8, 9                | ``cos, sin`` of the frame's x axis                   |
    | 10, 11              | ``R`` centre of mass (the walls in the target frame) |
    | 12 .. 12+K-1        | excess: body radius - target radius at angle k/K     |
    | 12+K .. 12+2K-1     | target radius at angle k/K (which target it is)      |
    | 12+2K .. 12+2K+2S-1 | ``R (surface vertex - centre)`` (the body's shape)   |

    Radii are in the target frame, angle ``2 pi k / K`` from its x axis, in
    arena units x 4 (so a 0.05 excess reads 0.2). Action: ``(a_in, a_around)``
    relative to the body: ``a_in`` toward its centre of mass, ``a_around``
    counter-clockwise round it (pressing is "+a_in" and going round to another
    side "+-a_around" wherever the circle is); the env receives that vector in
    the world frame (and clips it to its action box as always).
    """

    radius_scale = 4.0

    def __init__(self, env):
        super().__init__(env)
        n = env.observation_space.shape[0]
        self._s2 = n - 8 - 64  # 2 S surface coordinates (the target is 32 points)
        size = 12 + 2 * SHAPE_ANGLES + self._s2
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(size,), dtype=np.float32)
        self._rot = np.eye(2)
        self._cos_sin = np.array([1.0, 0.0])
        self._target_r = np.zeros(SHAPE_ANGLES)

    def _split(self, obs):
        s2 = self._s2
        surface = obs[:s2].reshape(-1, 2).astype(np.float64)
        m, mv, c, cv = (obs[s2 + 2 * i: s2 + 2 * i + 2].astype(np.float64) for i in range(4))
        target = obs[s2 + 8:].reshape(-1, 2).astype(np.float64)
        return surface, m, mv, c, cv, target

    def _set_frame(self, obs):
        _, _, _, c, _, target = self._split(obs)
        rel = target - c
        evals, evecs = np.linalg.eigh(rel.T @ rel)
        u = evecs[:, 0]  # narrow direction
        if np.sum((rel @ u) ** 3) < 0:
            u = -u
        self._cos_sin = u
        self._rot = np.array([[u[0], u[1]], [-u[1], u[0]]])  # world -> target frame
        self._target_r = _polar_radius(rel @ self._rot.T)

    def _transform(self, obs):
        surface, m, mv, c, cv, _ = self._split(obs)
        rot = self._rot
        body = (surface - c) @ rot.T
        k = self.radius_scale
        out = np.concatenate([
            rot @ (m - c), rot @ mv, rot @ cv, c, self._cos_sin, rot @ c,
            k * (_polar_radius(body) - self._target_r), k * self._target_r, body.ravel(),
        ])
        return np.clip(out, -2.0, 2.0).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._set_frame(obs)
        self._last = obs
        return self._transform(obs), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        _, m, _, c, _, _ = self._split(self._last)
        d = m - c
        dist = float(np.hypot(*d))
        e_in = -d / dist if dist > 1e-9 else np.array([1.0, 0.0])
        e_around = np.array([e_in[1], -e_in[0]])  # counter-clockwise round the body
        world = a[0] * e_in + a[1] * e_around
        obs, reward, terminated, truncated, info = self.env.step(world.astype(np.float32))
        self._last = obs
        return self._transform(obs), reward, terminated, truncated, info


WRAPPERS = {"goal_frame": GoalFrame, "shape_frame": ShapeFrame}


def apply_wrappers(env, names):
    for name in names or ():
        env = WRAPPERS[name](env)
    return env

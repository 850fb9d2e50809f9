"""Agent-side wrappers, named in a config's ``wrappers`` list (looked up in
:data:`WRAPPERS`, never evaluated). They change what the policy sees and how its
action is read, never the environment's dynamics, reward or success test.

- ``goal_frame`` (Push): express the observation in the frame of the push, the
  x axis pointing from the body's centre of mass to the goal, and rotate the
  policy's action back into the world. A push toward the goal is then always
  "+x" and getting behind the body always "-x", whatever the goal's direction,
  so one behaviour serves every goal instead of being relearned per direction.
- ``goal_frame_3d`` (Push3D): ``goal_frame`` in the table's plane, the frame turned
  about the vertical, the surface vertices' heights kept beside them.
- ``shape_frame`` (Shape): the same idea for Shape-v0. The frame is the
  target's own: centred on the body's centre of mass, its x axis along the
  target's narrow direction (where it must be pressed), fixed for the episode
  at reset. Besides the rotated body outline it gives the per-direction
  "excess" (body radius minus target radius at 16 angles), i.e. where the body
  still sticks out of the target and must be pressed in.
- ``shape_press`` (Shape): ``shape_frame``'s observation with a press action:
  which of 8 sides of the target's frame to press and how deep (relative to the
  target's outline there, 3 depths), a ``MultiDiscrete`` action. The wrapper
  steers the circle round the body at a safe distance to that side and in, and
  holds a side until the circle has pressed there, so a two-sided target (an
  ellipse, a squeeze) is "press this side, then that one", not a half-turn of
  velocity commands the policy has to discover; ``ShapePressScript`` is the
  reference rule in this action space.
- ``shape3d_press`` (Shape3D): a press action in the target's frame: which of 9
  sites (5 on the top, 4 on the sides) and to what level of the body's height or
  radius; the wrapper drives the sphere over the body, in, holds and withdraws, so
  shaping is a short sequence of presses to choose.
- ``Pixels`` (Push, a config's ``observation: pixels``, not a ``wrappers`` name): the
  scene drawn as small pictures, the last few stacked, for a CNN policy; in the
  body-to-goal frame (action rotated as ``goal_frame`` does) or the world's.

Each comes in two forms sharing one batch-first transform
(:class:`GoalFrameTransform`, :class:`ShapeFrameTransform`: observations of
shape ``(B, n)``, actions ``(B, 2)``): the single-env ``gym.Wrapper``
(:data:`WRAPPERS`, a batch of one) and the ``gymnasium.vector.VectorWrapper``
over a vector env (:data:`VECTOR_WRAPPERS`, a batch of its copies; e.g. the native
batch, whose copies cannot be wrapped one by one). The vector form follows the
vector env's autoreset mode (``NEXT_STEP``, ``SAME_STEP``, whose
``infos["final_obs"]`` it transforms in the finished episode's frame, or
``DISABLED`` with ``reset(options={"reset_mask": ...})``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorWrapper
from gymnasium.vector.utils import batch_space

__all__ = ["GoalFrame", "GoalFrame3D", "ShapeFrame", "ShapePress", "GoalFrameVector",
           "GoalFrame3DVector", "ShapeFrameVector", "ShapePressVector", "GoalFrameTransform",
           "GoalFrame3DTransform", "ShapeFrameTransform", "ShapePressTransform",
           "ShapePressScript", "Shape3DPress", "Shape3DPressVector", "Shape3DPressTransform",
           "WRAPPERS", "VECTOR_WRAPPERS", "apply_wrappers",
           "apply_vector_wrappers", "Pixels", "PixelsVector", "PixelTransform",
           "check_pixel_options", "pixel_wrappers", "PIXEL_DEFAULTS", "PIXEL_FRAMES", "PIXEL_ENVS",
           "PIXEL_COLORS", "GRAY_LEVELS"]


def _rotate(cos, sin, v):
    """``R v`` for ``R = [[cos, sin], [-sin, cos]]`` (world -> frame) per row:
    ``cos``, ``sin`` of shape ``(B,)``, ``v`` of shape ``(B, 2)`` or ``(B, K, 2)``."""
    if v.ndim == 3:
        cos, sin = cos[:, None], sin[:, None]
    x, y = v[..., 0], v[..., 1]
    return np.stack([cos * x + sin * y, -sin * x + cos * y], axis=-1)


def _unrotate(cos, sin, v):
    """``R^T v`` (frame -> world) per row."""
    x, y = v[..., 0], v[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)


class _FrameTransform:
    """Batch-first state and transforms of one agent-side frame for ``num_envs`` copies.

    ``start(obs, rows)``: copies ``rows`` begin an episode with raw observations
    ``obs`` (one row each); ``observe(obs, rows)``: the transformed observations
    of those copies (float32), remembering what the next action needs;
    ``act(actions)``: the env's actions (float32, one row a copy) for the policy's.
    ``rows`` are copy indices (``None``: all).
    """

    observation_space: spaces.Box
    action_space: spaces.Space | None = None  # None: the env's own

    def __init__(self, raw_space: spaces.Box, num_envs: int):
        self.num_envs = num_envs

    @classmethod
    def for_env(cls, raw_space: spaces.Box, num_envs: int, scene) -> _FrameTransform:
        """The transform for an env whose scene (a ``TabletopEnv``) is ``scene``; most
        transforms read only the observation."""
        return cls(raw_space, num_envs)

    def _rows(self, rows):
        return np.arange(self.num_envs) if rows is None else np.asarray(rows, dtype=np.intp)

    def _actions(self, actions) -> np.ndarray:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be an array of shape ({self.num_envs}, 2), "
                             f"got {actions!r}") from None
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got shape {a.shape}")
        return a

    def start(self, obs: np.ndarray, rows=None) -> None:
        pass

    def observe(self, obs: np.ndarray, rows=None) -> np.ndarray:
        raise NotImplementedError

    def act(self, actions) -> np.ndarray:
        raise NotImplementedError


def _goal_direction(c: np.ndarray, g: np.ndarray):
    """``(dist, cos, sin)`` per row of the body-to-goal vector ``g - c`` (``(B, 2)`` each);
    the +x direction where the two coincide."""
    d = g - c
    dist = np.hypot(d[:, 0], d[:, 1])
    far = dist > 1e-9
    safe = np.where(far, dist, 1.0)
    return dist, np.where(far, d[:, 0] / safe, 1.0), np.where(far, d[:, 1] / safe, 0.0)


class GoalFrameTransform(_FrameTransform):
    """The ``goal_frame`` transform (see :class:`GoalFrame`), batch-first."""

    def __init__(self, raw_space: spaces.Box, num_envs: int):
        super().__init__(raw_space, num_envs)
        self._s2 = raw_space.shape[0] - 10  # 2 S surface coordinates
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(13 + self._s2,), dtype=np.float32)
        self._cos = np.ones(num_envs)
        self._sin = np.zeros(num_envs)

    def observe(self, obs, rows=None):
        rows = self._rows(rows)
        s2 = self._s2
        surface = obs[:, :s2].reshape(len(obs), -1, 2)
        m, mv, c, cv, g = (obs[:, s2 + 2 * i: s2 + 2 * i + 2].astype(np.float64) for i in range(5))
        dist, cos, sin = _goal_direction(c, g)
        self._cos[rows], self._sin[rows] = cos, sin
        out = np.concatenate([
            _rotate(cos, sin, m - c), _rotate(cos, sin, mv), _rotate(cos, sin, cv), dist[:, None],
            c, cos[:, None], sin[:, None], _rotate(cos, sin, c),
            _rotate(cos, sin, surface - c[:, None]).reshape(len(obs), -1),
        ], axis=1)
        return np.clip(out, -2.0, 2.0).astype(np.float32)

    def act(self, actions):
        return _unrotate(self._cos, self._sin, self._actions(actions)).astype(np.float32)


class GoalFrame3DTransform(GoalFrameTransform):
    """The ``goal_frame_3d`` transform (see :class:`GoalFrame3D`), batch-first: the
    frame of :class:`GoalFrameTransform` turned about the vertical; heights kept."""

    def __init__(self, raw_space: spaces.Box, num_envs: int):
        _FrameTransform.__init__(self, raw_space, num_envs)
        self._s3 = raw_space.shape[0] - 14  # 3 S surface coordinates
        self._s2 = 0  # the planar part is handed to the 2D transform without a surface
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(13 + self._s3,), dtype=np.float32)
        self._cos = np.ones(num_envs)
        self._sin = np.zeros(num_envs)

    def observe(self, obs, rows=None):
        s3 = self._s3
        surface = obs[:, :s3].reshape(len(obs), -1, 3).astype(np.float64)
        m, mv, c, cv = (obs[:, s3 + 3 * i: s3 + 3 * i + 3].astype(np.float64) for i in range(4))
        g = obs[:, s3 + 12: s3 + 14].astype(np.float64)
        # the 2D transform's layout: (circle, velocity, centre, velocity, goal) in the
        # table's plane, then the surface with its heights beside it
        flat = np.concatenate([m[:, :2], mv[:, :2], c[:, :2], cv[:, :2], g], axis=1)
        head = super().observe(flat, rows)[:, :13]
        cos, sin = self._cos[self._rows(rows)], self._sin[self._rows(rows)]
        planar = _rotate(cos, sin, surface[..., :2] - c[:, None, :2])
        shape = np.concatenate([planar, surface[..., 2:]], axis=2).reshape(len(obs), -1)
        return np.concatenate([head, np.clip(shape, -2.0, 2.0).astype(np.float32)], axis=1)


SHAPE_ANGLES = 16


def _polar_radius(points: np.ndarray, n: int = SHAPE_ANGLES) -> np.ndarray:
    """Radius of closed outlines around the origin at ``n`` angles ``2 pi k / n``
    (interpolated over the points sorted by angle), one row per outline:
    ``points`` of shape ``(B, K, 2)``, the result ``(B, n)``."""
    grid = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    out = np.empty((len(points), n))
    for b, p in enumerate(points):
        ang = np.arctan2(p[:, 1], p[:, 0])
        r = np.hypot(p[:, 0], p[:, 1])
        order = np.argsort(ang)
        ang, r = ang[order], r[order]
        out[b] = np.interp(grid, np.concatenate([ang - 2 * np.pi, ang, ang + 2 * np.pi]),
                           np.concatenate([r, r, r]))
    return out


class ShapeFrameTransform(_FrameTransform):
    """The ``shape_frame`` transform (see :class:`ShapeFrame`), batch-first."""

    radius_scale = 4.0

    def __init__(self, raw_space: spaces.Box, num_envs: int):
        super().__init__(raw_space, num_envs)
        self._s2 = raw_space.shape[0] - 8 - 64  # 2 S surface coordinates (the target is 32 points)
        size = 12 + 2 * SHAPE_ANGLES + self._s2
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(size,), dtype=np.float32)
        self._cos = np.ones(num_envs)
        self._sin = np.zeros(num_envs)
        self._target_r = np.zeros((num_envs, SHAPE_ANGLES))
        self._last = np.zeros((num_envs, raw_space.shape[0]), dtype=np.float64)

    def _split(self, obs):
        s2 = self._s2
        surface = obs[:, :s2].reshape(len(obs), -1, 2).astype(np.float64)
        m, mv, c, cv = (obs[:, s2 + 2 * i: s2 + 2 * i + 2].astype(np.float64) for i in range(4))
        target = obs[:, s2 + 8:].reshape(len(obs), -1, 2).astype(np.float64)
        return surface, m, mv, c, cv, target

    def start(self, obs, rows=None):
        rows = self._rows(rows)
        _, _, _, c, _, target = self._split(obs)
        rel = target - c[:, None]
        _, evecs = np.linalg.eigh(np.matmul(rel.transpose(0, 2, 1), rel))
        u = evecs[:, :, 0]  # narrow direction
        # the sign: the target's shorter reach along the axis at -x, so a flattened side
        # or a dent (where the body must be pressed in) is always at -x (a third
        # moment's sign puts a deep dent at +x and a shallow one at -x)
        proj = np.einsum("bki,bi->bk", rel, u)
        u = np.where((proj.max(axis=1) < -proj.min(axis=1))[:, None], -u, u)
        cos, sin = u[:, 0], u[:, 1]
        self._cos[rows], self._sin[rows] = cos, sin
        self._target_r[rows] = _polar_radius(_rotate(cos, sin, rel))

    def observe(self, obs, rows=None):
        rows = self._rows(rows)
        surface, m, mv, c, cv, _ = self._split(obs)
        self._last[rows] = obs
        cos, sin, target_r = self._cos[rows], self._sin[rows], self._target_r[rows]
        body = _rotate(cos, sin, surface - c[:, None])
        k = self.radius_scale
        out = np.concatenate([
            _rotate(cos, sin, m - c), _rotate(cos, sin, mv), _rotate(cos, sin, cv), c,
            cos[:, None], sin[:, None], _rotate(cos, sin, c),
            k * (_polar_radius(body) - target_r), k * target_r, body.reshape(len(obs), -1),
        ], axis=1)
        return np.clip(out, -2.0, 2.0).astype(np.float32)

    def act(self, actions):
        a = self._actions(actions)
        _, m, _, c, _, _ = self._split(self._last)
        d = m - c
        dist = np.hypot(d[:, 0], d[:, 1])
        far = dist > 1e-9
        safe = np.where(far, dist, 1.0)[:, None]
        e_in = np.where(far[:, None], -d / safe, np.array([1.0, 0.0]))
        e_around = np.stack([e_in[:, 1], -e_in[:, 0]], axis=1)  # counter-clockwise round the body
        return (a[:, :1] * e_in + a[:, 1:] * e_around).astype(np.float32)


def _integer_pairs(a: np.ndarray, actions, names: tuple, sizes: tuple) -> np.ndarray:
    """The ``(B, 2)`` press actions ``a`` as integers, column ``k`` in ``0..sizes[k]-1``;
    anything else (out of range, not an integer, not finite) raises ``ValueError``
    naming the columns and their allowed values."""
    ok = np.isfinite(a) & (a == np.round(a)) & (a >= 0) & (a < np.asarray(sizes))
    if not ok.all():
        raise ValueError(f"actions must be ({names[0]}, {names[1]}) integers with {names[0]} in "
                         f"0..{sizes[0] - 1} and {names[1]} in 0..{sizes[1] - 1}, "
                         f"got {np.asarray(actions).tolist()}")
    return a.astype(np.intp)


class ShapePressTransform(ShapeFrameTransform):
    """The ``shape_press`` transform (see :class:`ShapePress`), batch-first: the
    observation of :class:`ShapeFrameTransform` plus the press in progress, a discrete
    press action in the target's frame, held until the circle has got there.

    ``scene`` gives the numbers the steering needs, in arena units: the circle's
    radius (``manipulator_radius``; under ``randomize`` its nominal value, the
    press depth absorbs the rest) and its largest move in one control step
    (``manipulator_speed x control_dt``)."""

    sides = 8                        # press directions, 2 pi k / sides from the target's x axis
    depths = (0.0, 0.02, 0.04)       # the circle's rim inside the target's outline [arena units]
    hold = 3                         # steps a press lasts once the circle is there
    pressed_scale = 20.0             # steps pressed on a side that read 1 in the observation
    turn_window = 0.3      # [rad]: farther round the body than this, the circle goes round
    clearance = 0.02       # [arena units]: gap kept to the body while going round
    radial_gain = 4.0      # per arena unit: holds the path's radius while going round

    def __init__(self, raw_space: spaces.Box, num_envs: int, half: float = 1.0,
                 radius: float = 0.12, step: float = 0.025):
        super().__init__(raw_space, num_envs)
        self._half, self._radius, self._step = float(half), float(radius), float(step)
        size = self.observation_space.shape[0] + 5
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(size,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([self.sides, len(self.depths)])
        self._target_side = np.zeros((num_envs, self.sides))  # the target's radius per side
        # the press in progress per copy: its side (-1: none yet), the way round it
        # goes (+1 counter-clockwise, -1 clockwise, 0 not chosen) and the steps it has
        # pressed since the circle got there
        self._side = np.full(num_envs, -1, dtype=np.intp)
        self._way = np.zeros(num_envs)
        self._pressed = np.zeros(num_envs, dtype=np.intp)

    @classmethod
    def for_env(cls, raw_space, num_envs, scene):
        cfg = scene.config
        return cls(raw_space, num_envs, half=cfg["arena_half_size"],
                   radius=cfg["manipulator_radius"],
                   step=cfg["manipulator_speed"] * cfg["control_dt"])

    def start(self, obs, rows=None):
        super().start(obs, rows)
        rows = self._rows(rows)
        _, _, _, c, _, target = self._split(obs)
        cos, sin = self._cos[rows], self._sin[rows]
        self._target_side[rows] = _polar_radius(_rotate(cos, sin, target - c[:, None]), self.sides)
        self._side[rows], self._way[rows], self._pressed[rows] = -1, 0.0, 0

    def _turn(self, m, c, side, cos, sin):
        """The signed angle (rad) from the circle's direction round the body (``m - c``,
        world frame) to the press direction of ``side`` (the frames ``cos, sin``), and
        that direction (world)."""
        phi = 2 * np.pi * side / self.sides
        u = _unrotate(cos, sin, np.stack([np.cos(phi), np.sin(phi)], axis=1))
        d = m - c
        turn = np.arctan2(d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0], d[:, 0] * u[:, 0] + d[:, 1] * u[:, 1])
        return turn, u

    def observe(self, obs, rows=None):
        rows = self._rows(rows)
        head = super().observe(obs, rows)
        side = self._side[rows]
        phi = 2 * np.pi * np.maximum(side, 0) / self.sides
        busy = (side >= 0) & (self._pressed[rows] < self.hold)
        _, m, _, c, _, _ = self._split(obs)
        turn, _ = self._turn(m, c, np.maximum(side, 0), self._cos[rows], self._sin[rows])
        # how long the circle has pressed this side: while it holds still against the
        # body the rest of the observation stops changing, and a policy that reads
        # only that keeps choosing the same side (a deterministic one for ever)
        pressed = np.minimum(self._pressed[rows] / self.pressed_scale, 2.0)
        held = np.stack([np.where(side >= 0, np.cos(phi), 0.0), np.where(side >= 0, np.sin(phi), 0.0),
                         np.where(side >= 0, turn / np.pi, 0.0), pressed, busy.astype(np.float64)],
                        axis=1)
        return np.concatenate([head, held.astype(np.float32)], axis=1)

    def _press_actions(self, actions) -> np.ndarray:
        return _integer_pairs(self._actions(actions), actions, ("side", "depth"),
                              (self.sides, len(self.depths)))

    def act(self, actions):
        a = self._press_actions(actions)
        surface, m, _, c, _, _ = self._split(self._last)
        h = self._half
        surface, m, c = surface * h, m * h, c * h  # arena units from here on
        # a new side is taken once the press in progress has lasted `hold` steps there
        free = (self._side < 0) | (self._pressed >= self.hold)
        new = free & (a[:, 0] != self._side)
        self._side = np.where(free, a[:, 0], self._side)
        self._way[new], self._pressed[new] = 0.0, 0
        depth = np.asarray(self.depths)[a[:, 1]]  # the depth follows every step's action
        turn, u = self._turn(m, c, self._side, self._cos, self._sin)
        # the way round is chosen once per press (the shorter one) and kept, so a press
        # on the far side (a turn near +-pi) does not go one way, then the other
        self._way = np.where(self._way == 0, np.where(turn >= 0, 1.0, -1.0), self._way)
        d = m - c
        dist = np.hypot(d[:, 0], d[:, 1])
        radial = d / np.maximum(dist, 1e-9)[:, None]
        # the target's radius in the press direction
        target_r = self._target_side[np.arange(self.num_envs), self._side] * h
        # going round: along the tangent the chosen way, at the body's largest radius
        # plus the circle and a clearance
        reach = np.max(np.hypot(*(surface - c[:, None]).transpose(2, 0, 1)), axis=1)
        safe = reach + self._radius + self.clearance
        tangent = np.stack([-radial[:, 1], radial[:, 0]], axis=1) * self._way[:, None]
        round_v = tangent + (self.radial_gain * (safe - dist))[:, None] * radial
        # pressing: to the press point, the circle's rim `depth` inside the target's outline
        goal = c + u * (target_r + self._radius - depth)[:, None]
        press_v = (goal - m) / self._step
        there = np.abs(turn) <= self.turn_window
        self._pressed += there
        v = np.where(there[:, None], press_v, round_v)
        norm = np.maximum(np.hypot(v[:, 0], v[:, 1]), 1.0)[:, None]
        return (v / norm).astype(np.float32)


class Shape3DPressTransform(_FrameTransform):
    """The ``shape3d_press`` transform (see :class:`Shape3DPress`), batch-first: a
    discrete press action (a site of the target's frame and a level), turned into
    the sphere's velocity commands along the press's waypoints.

    ``settled`` are the observed surface points of the settled body before it is
    turned (``Tabletop3DEnv.settled_surface``); ``scene`` gives them and, in arena
    units, the sphere's radius and its largest move in one control step
    (``manipulator_speed x control_dt``)."""

    # press sites in the target's frame, in units of the body's radius at reset:
    # five on the top (the centre and half a radius along +-x, +-y), four on the sides
    top_sites = ((0.0, 0.0), (0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5))
    side_sites = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
    # a top press lowers the sphere's underside to level x the body's height at reset;
    # a side press brings its rim to level x the body's radius from its axis
    levels = (0.4, 0.5, 0.6, 0.7, 0.8)
    hold = 6               # steps a press is held at its deepest (the clay creeps)
    arrived = 1e-6         # [arena units]: the sphere is at a waypoint (the drive reaches it)
    done_scale = 3.0       # presses on a site that read 1 in the observation

    def __init__(self, raw_space: spaces.Box, num_envs: int, settled: np.ndarray,
                 radius: float = 0.1, step: float = 0.025):
        super().__init__(raw_space, num_envs)
        from gradelastic_env.envs.shape3d import TARGET_DIRECTIONS

        self._s3 = raw_space.shape[0] - 12 - TARGET_DIRECTIONS  # 3 S surface coordinates
        if settled.shape != (self._s3 // 3, 3):
            raise ValueError(f"settled must hold the {self._s3 // 3} observed surface points, "
                             f"got shape {settled.shape}")
        self._settled = np.asarray(settled, dtype=np.float64)
        self._radius, self._step = float(radius), float(step)
        n_sites = len(self.top_sites) + len(self.side_sites)
        size = 16 + TARGET_DIRECTIONS + 2 * n_sites + 3
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(size,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([n_sites, len(self.levels)])
        self._cos = np.ones(num_envs)
        self._sin = np.zeros(num_envs)
        self._height = np.zeros(num_envs)   # the body's at reset (arena units)
        self._width = np.zeros(num_envs)    # its radius about its centre of mass at reset
        # the press in progress per copy: its site (-1: none), level, waypoint (index
        # into its route), steps held at the deepest point, steps spent on the waypoint
        self._site = np.full(num_envs, -1, dtype=np.intp)
        self._level = np.zeros(num_envs, dtype=np.intp)
        self._waypoint = np.zeros(num_envs, dtype=np.intp)
        self._held = np.zeros(num_envs, dtype=np.intp)
        self._spent = np.zeros(num_envs, dtype=np.intp)
        self._budget = np.zeros(num_envs, dtype=np.intp)
        self._routes = [[] for _ in range(num_envs)]
        self._centre = np.zeros((num_envs, 2))
        self._done = np.zeros((num_envs, n_sites))  # presses finished per site
        self._last = np.zeros((num_envs, raw_space.shape[0]), dtype=np.float64)

    @classmethod
    def for_env(cls, raw_space, num_envs, scene):
        if getattr(scene, "scene_name", None) != "shape3d":
            raise ValueError("the shape3d_press wrapper drives Shape3D-v0's sphere; allowed env: "
                             f"GradElastic/Shape3D-v0, got a {type(scene).__name__}")
        cfg = scene.config
        half = cfg["arena_half_size"]
        return cls(raw_space, num_envs, scene.settled_surface(),
                   radius=cfg["manipulator_radius"] / half,
                   step=cfg["manipulator_speed"] * cfg["control_dt"] / half)

    def _split(self, obs):
        s3 = self._s3
        surface = obs[:, :s3].reshape(len(obs), -1, 3).astype(np.float64)
        m, mv, c, cv = (obs[:, s3 + 3 * i: s3 + 3 * i + 3].astype(np.float64) for i in range(4))
        extent = obs[:, s3 + 12:].astype(np.float64)
        return surface, m, mv, c, cv, extent

    def start(self, obs, rows=None):
        rows = self._rows(rows)
        surface, _, _, c, _, _ = self._split(obs)
        # the frame: the body's own turn about the vertical at reset, which the target
        # shares (each target is the settled body pressed in its own frame, turned
        # with it): the planar rotation that best fits the settled surface points to
        # the observed ones (the target's extents, 32 rays from its centroid, are too
        # coarse to show a squeeze's direction)
        p = surface[:, :, :2] - c[:, None, :2]
        q = self._settled[None, :, :2]
        dot = np.einsum("bki,bki->b", p, np.broadcast_to(q, p.shape))
        cross = np.sum(q[..., 0] * p[..., 1] - q[..., 1] * p[..., 0], axis=1)
        theta = np.arctan2(cross, dot)
        self._cos[rows], self._sin[rows] = np.cos(theta), np.sin(theta)
        self._height[rows] = surface[:, :, 2].max(axis=1)
        self._width[rows] = np.hypot(*(surface[:, :, :2] - c[:, None, :2]).transpose(2, 0, 1)).max(axis=1)
        self._centre[rows] = c[:, :2]
        self._site[rows] = -1
        self._done[rows] = 0.0

    def _route(self, b, m, c):
        """Copy ``b``'s press waypoints ``[(point (3,), held), ...]`` (world frame, arena
        units) about ``c`` (the centre of mass in the table's plane at reset, where the
        target's press was made), from the sphere at ``m``: the geometry of
        :func:`gradelastic_env.envs.shape3d.press_recipe`, which makes the targets.
        Fixed for the press: a body that slides under it does not drag the sphere
        along."""
        site, f = self._site[b], self.levels[self._level[b]]
        h, r, R = self._height[b], self._width[b], self._radius
        up = h + 1.5 * R
        start = (np.array([m[0], m[1], up]), False)
        n_top = len(self.top_sites)
        cos, sin = self._cos[b], self._sin[b]
        if site < n_top:
            ox, oy = self.top_sites[site]
            xy = c + r * np.array([cos * ox - sin * oy, sin * ox + cos * oy])
            return [start, (np.array([*xy, up]), False), (np.array([*xy, f * h + R]), True),
                    (np.array([*xy, up]), False)]
        ox, oy = self.side_sites[site - n_top]
        d = np.array([cos * ox - sin * oy, sin * ox + cos * oy])
        out = c + d * (r + 1.5 * R)  # outside the body at reset by half the sphere's radius
        mid = max(0.45 * h, R)
        return [start, (np.array([*out, up]), False), (np.array([*out, mid]), False),
                (np.array([*(c + d * (f * r + R)), mid]), True),
                (np.array([*out, mid]), False), (np.array([*out, up]), False)]

    def observe(self, obs, rows=None):
        rows = self._rows(rows)
        self._last[rows] = obs
        _, m, mv, c, cv, extent = self._split(obs)
        cos, sin = self._cos[rows], self._sin[rows]

        def turn(v):  # into the target's frame, about the vertical
            return np.concatenate([_rotate(cos, sin, v[:, :2]), v[:, 2:]], axis=1)

        n_sites = self.action_space.nvec[0]
        site = self._site[rows]
        busy = site >= 0
        current = np.zeros((len(rows), n_sites))
        current[np.flatnonzero(busy), site[busy]] = 1.0
        level = np.where(busy, np.asarray(self.levels)[self._level[rows]], 0.0)
        rel = m - c
        rel[:, 2] = m[:, 2]
        out = np.concatenate([
            turn(rel), turn(mv), turn(cv), c[:, :2], cos[:, None], sin[:, None],
            self._height[rows, None], self._width[rows, None], c[:, 2:], extent,
            current, np.minimum(self._done[rows] / self.done_scale, 2.0),
            level[:, None], busy[:, None].astype(np.float64),
            np.minimum(self._waypoint[rows] / 6.0, 1.0)[:, None],
        ], axis=1)
        return np.clip(out, -2.0, 2.0).astype(np.float32)

    def _press_actions(self, actions) -> np.ndarray:
        return _integer_pairs(self._actions(actions), actions, ("site", "level"),
                              tuple(int(n) for n in self.action_space.nvec))

    def act(self, actions):
        a = self._press_actions(actions)
        m = self._split(self._last)[1]
        out = np.zeros((self.num_envs, 3), dtype=np.float32)
        for b in range(self.num_envs):
            if self._site[b] < 0:  # free: the action's press begins where the sphere is
                self._site[b], self._level[b] = a[b, 0], a[b, 1]
                self._waypoint[b] = self._held[b] = self._spent[b] = 0
                self._routes[b] = self._route(b, m[b], self._centre[b])
            route = self._routes[b]
            while True:
                point, held = route[self._waypoint[b]]
                gap = point - m[b]
                if self._spent[b] == 0:  # a new waypoint: twice the steps the move takes
                    self._budget[b] = 2 * int(np.abs(gap).max() / self._step) + 10
                # there (or kept from it by the arena's bounds: given up)
                late = self._spent[b] > self._budget[b]
                if np.abs(gap).max() <= self.arrived or late:
                    if held and self._held[b] < self.hold:
                        self._held[b] += 1
                        break  # hold still
                    self._waypoint[b] += 1
                    self._spent[b] = 0
                    if self._waypoint[b] == len(route):  # the press is over
                        self._done[b, self._site[b]] += 1
                        self._site[b] = -1
                        break
                    continue
                self._spent[b] += 1
                out[b] = np.clip(gap / self._step, -1.0, 1.0)
                break
        return out


# ---------------------------------------------------------------------------------
# the two forms: a single env (a batch of one) and a vector env
# ---------------------------------------------------------------------------------


class _SingleFrame(gym.Wrapper):
    transform: type[_FrameTransform]

    def __init__(self, env):
        super().__init__(env)
        self._frame = self.transform.for_env(env.observation_space, 1, env.unwrapped)
        self.observation_space = self._frame.observation_space
        if self._frame.action_space is not None:
            self.action_space = self._frame.action_space

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        batch = np.asarray(obs)[None]
        self._frame.start(batch)
        return self._frame.observe(batch)[0], info

    def step(self, action):
        a = np.asarray(action)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {a.shape}")
        obs, reward, terminated, truncated, info = self.env.step(self._frame.act(a[None])[0])
        return self._frame.observe(np.asarray(obs)[None])[0], reward, terminated, truncated, info


def _vector_scene(venv):
    """One copy's scene (a ``TabletopEnv``) of a vector env: the native batch's or a
    sync vector env's first copy."""
    base = venv.unwrapped
    envs = getattr(base, "envs", None)
    if not envs:
        raise ValueError(f"the vector form of this wrapper reads the scene of the vector env's "
                         f"copies (``envs``), which {type(base).__name__} does not expose; "
                         "allowed: the native batch (gymnasium.make_vec) or a SyncVectorEnv")
    return envs[0].unwrapped


class _VectorFrame(VectorWrapper):
    transform: type[_FrameTransform]

    def __init__(self, env):
        super().__init__(env)
        self._frame = self.transform.for_env(env.single_observation_space, env.num_envs,
                                             _vector_scene(env))
        self.single_observation_space = self._frame.observation_space
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        if self._frame.action_space is not None:
            self.single_action_space = self._frame.action_space
            self.action_space = batch_space(self.single_action_space, env.num_envs)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self._mode = AutoresetMode(mode)
        self._autoreset = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        mask = None if options is None else options.get("reset_mask")
        rows = None if mask is None else np.flatnonzero(mask)
        obs, info = self.env.reset(seed=seed, options=options)
        obs = np.asarray(obs)
        self._frame.start(obs if rows is None else obs[rows], rows)
        self._autoreset[slice(None) if rows is None else rows] = False
        return self._frame.observe(obs), info

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(self._frame.act(actions))
        obs = np.asarray(obs)
        if self._mode == AutoresetMode.NEXT_STEP:
            restarted = np.flatnonzero(self._autoreset)  # these copies were reset, not stepped
        elif self._mode == AutoresetMode.SAME_STEP:
            restarted = np.flatnonzero(np.asarray(terminated) | np.asarray(truncated))
            if "final_obs" in info and len(restarted):
                # the finished episodes' last observations, in their own frame
                final = np.stack([np.asarray(info["final_obs"][i]) for i in restarted])
                seen = self._frame.observe(final, restarted)
                info = dict(info)
                info["final_obs"] = np.full(self.num_envs, None, dtype=object)
                for row, i in enumerate(restarted):
                    info["final_obs"][i] = seen[row]
        else:  # DISABLED: the caller resets (reset_mask)
            restarted = np.zeros(0, dtype=np.intp)
        if len(restarted):
            self._frame.start(obs[restarted], restarted)
        self._autoreset = np.asarray(terminated) | np.asarray(truncated)
        return self._frame.observe(obs), reward, terminated, truncated, info


class GoalFrame(_SingleFrame):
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

    transform = GoalFrameTransform


class GoalFrame3D(_SingleFrame):
    """Push3D-v0 observation and action in the body-to-goal frame, as
    :class:`GoalFrame` in the table's plane (``R`` turns about the vertical):
    indices 0 .. 12 as there (the cylinder, velocities, distance, centre of mass,
    ``cos, sin``), then ``R (surface vertex - centre)`` in the plane and the vertex's
    height, three numbers per observed surface vertex. Action: ``(ax, ay)`` in the push
    frame; the env receives ``R^T a``."""

    transform = GoalFrame3DTransform


class ShapeFrame(_SingleFrame):
    """Shape-v0 observation and action in the target's frame.

    At reset the target outline (relative to the body's centre) fixes a rotation
    ``R`` taking its narrow principal axis (smallest second moment) to +x, the
    sign putting the outline's shorter reach along that axis at -x (so a flat side
    or a dent, shallow or deep, is always at -x). The target moves with the body's centre but does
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

    transform = ShapeFrameTransform


class ShapePress(_SingleFrame):
    """Shape-v0 with :class:`ShapeFrame`'s observation, the press in progress, and
    a discrete press action in the target's frame.

    Observation: :class:`ShapeFrame`'s (indices ``0 .. 12+2K+2S-1``), then 5 more:
    ``cos, sin`` of the side being pressed (in the target's frame; 0, 0 before the
    first press), the turn still to go round the body to it (rad / pi, signed), the
    steps the circle has pressed there (/ 20, at most 2; a new side starts at 0) and
    ``busy`` (1 while the press in progress holds its side: the next action's side
    is not taken yet).

    Action ``MultiDiscrete([8, 3])``: ``(side, depth)``. ``side`` ``k`` presses the body
    from the direction ``2 pi k / 8`` of the target's frame (0: +x; 4: -x, where a
    flattened side or a dent is); ``depth`` puts the circle's rim 0, 0.02 or 0.04
    (arena units) inside the target's outline there. A side, once taken, holds until
    the circle has got there (within 0.3 rad round the body) and pressed for 3 steps;
    the actions' sides meanwhile are not followed (their depths are), so a policy
    that hesitates between sides, as a sampled one does, still has one pressed
    instead of a circle that goes one way round, then the other. Each step the
    wrapper turns the press into the circle's velocity command: while the side is
    more than 0.3 rad round the body from the circle it goes round (the shorter way,
    chosen once per press, along the tangent at the body's largest radius plus the
    circle's radius plus 0.02), else it heads for the press point, at most one
    control step's move (``manipulator_speed x control_dt``) at a time. One policy
    step is one env step; the env, its reward and success are unchanged. The
    steering reads the circle's radius from the config (``manipulator_radius``; under
    ``randomize`` the nominal value). A side or depth out of range, not an integer
    or not finite raises ``ValueError`` naming the allowed values, and changes
    nothing.
    """

    transform = ShapePressTransform


class Shape3DPress(_SingleFrame):
    """Shape3D-v0 with a discrete press action in the target's frame, and the press
    in progress in the observation.

    The target's frame is fixed at reset: the body's own turn about the vertical,
    which the target shares (each target is the settled body pressed in its own
    frame; a squeeze presses along its x axis), fitted from the observed surface
    points to the settled body's (``settled_surface()``). Action
    ``MultiDiscrete([9, 5])``: ``(site, level)``. Sites 0-4 press the top from
    above, at the centre and half the body's radius along ``+x, -x, +y, -y`` of the
    frame, the sphere's underside down to ``level x`` the body's height; sites 5-8
    press the side at ``+x, -x, +y, -y`` at 0.45 of its height, the sphere's rim in
    to ``level x`` the body's radius from its centre of mass at reset; levels 0.4,
    0.5, 0.6, 0.7, 0.8 (height and radius measured at reset; the geometry of
    ``press_recipe``, which makes the targets). A press, once taken (when none is in
    progress), runs to its end: the sphere rises where it is to clear the body, goes
    over (for a side: out to the body's radius plus 1.5 sphere radii, then down),
    presses in, holds 6 steps and withdraws the way it came; the actions meanwhile
    are not followed. Each step the wrapper turns the press into the sphere's
    velocity command toward its next waypoint (at most one control step's move at a
    time; a waypoint that the arena's bounds keep the sphere from reaching is given
    up after twice the steps the move takes, plus 10). One policy step is one env
    step; the env, its reward and success are unchanged.

    Observation (float32, in ``[-2, 2]``; positions in arena units, velocities in
    units of ``manipulator_speed``; ``R`` turns the world into the frame about the
    vertical):

    | Index      | Feature                                                       |
    |------------|---------------------------------------------------------------|
    | 0 .. 2     | ``R (sphere - centre)`` in the plane, and the sphere's height |
    | 3 .. 5     | ``R`` sphere velocity                                         |
    | 6 .. 8     | ``R`` centre-of-mass velocity                                 |
    | 9, 10      | centre of mass in the plane (world frame, for the walls)      |
    | 11, 12     | ``cos, sin`` of the frame's x axis                            |
    | 13, 14     | the body's height and radius at reset                         |
    | 15         | the centre of mass's height                                   |
    | 16 .. 47   | the target's extents (the env's, along its 32 directions)     |
    | 48 .. 56   | the site being pressed (one-hot; zeros when free)             |
    | 57 .. 65   | presses finished per site (/ 3, at most 2)                    |
    | 66         | the level being pressed (0 when free)                         |
    | 67         | ``busy`` (1 while a press is in progress)                     |
    | 68         | the press's waypoint (/ 6)                                    |

    A site or level out of range, not an integer or not finite raises
    ``ValueError`` naming the allowed values, and changes nothing.
    """

    transform = Shape3DPressTransform


class ShapePressScript:
    """The reference rule in :class:`ShapePress`'s action space, for one env: press
    the side (of the wrapper's 8) where the body sticks out most (the excess summed
    over three neighbouring angles; of the sides within ``share`` of the most, the
    nearest to the circle), 0.02 (arena units, ``depth`` 1) inside the target, and
    stay on it until the excess there is below ``tolerance`` and the press in
    progress is over, then pick again. It reads the wrapper's observation
    only; ``reset()`` at every episode start."""

    def __init__(self, depth: int = 1, tolerance: float = 0.004, share: float = 0.7):
        self.depth, self.tolerance, self.share = depth, tolerance, share
        self.reset()

    def reset(self) -> None:
        self._side = None

    def __call__(self, obs) -> np.ndarray:
        k, sides = SHAPE_ANGLES, ShapePressTransform.sides
        excess = np.asarray(obs[12:12 + k], dtype=np.float64) / ShapeFrameTransform.radius_scale
        wide = (np.roll(excess, 1) + excess + np.roll(excess, -1))[::k // sides]
        busy = obs[-1] > 0.5
        if self._side is None or (wide[self._side] < 3 * self.tolerance and not busy):
            # of the sides that stick out nearly the most, the nearest to the circle
            # (going round to the far side costs some 45 of the 200 steps)
            circle = np.arctan2(obs[1], obs[0])
            phi = 2 * np.pi * np.arange(sides) / sides
            far = np.abs((phi - circle + np.pi) % (2 * np.pi) - np.pi)
            near_max = wide >= self.share * wide.max()
            self._side = int(np.flatnonzero(near_max)[np.argmin(far[near_max])])
        return np.array([self._side, self.depth], dtype=np.int64)


class GoalFrameVector(_VectorFrame):
    """:class:`GoalFrame` over every copy of a vector env (the same transform)."""

    transform = GoalFrameTransform


class GoalFrame3DVector(_VectorFrame):
    """:class:`GoalFrame3D` over every copy of a vector env (the same transform)."""

    transform = GoalFrame3DTransform


class ShapeFrameVector(_VectorFrame):
    """:class:`ShapeFrame` over every copy of a vector env (the same transform)."""

    transform = ShapeFrameTransform


class ShapePressVector(_VectorFrame):
    """:class:`ShapePress` over every copy of a vector env (the same transform)."""

    transform = ShapePressTransform


class Shape3DPressVector(_VectorFrame):
    """:class:`Shape3DPress` over every copy of a vector env (the same transform)."""

    transform = Shape3DPressTransform


WRAPPERS = {"goal_frame": GoalFrame, "goal_frame_3d": GoalFrame3D, "shape_frame": ShapeFrame,
            "shape_press": ShapePress, "shape3d_press": Shape3DPress}
VECTOR_WRAPPERS = {"goal_frame": GoalFrameVector, "goal_frame_3d": GoalFrame3DVector,
                   "shape_frame": ShapeFrameVector, "shape_press": ShapePressVector,
                   "shape3d_press": Shape3DPressVector}


def apply_wrappers(env, names):
    for name in names or ():
        env = WRAPPERS[name](env)
    return env


def apply_vector_wrappers(venv, names):
    for name in names or ():
        venv = VECTOR_WRAPPERS[name](venv)
    return venv


# ---------------------------------------------------------------------------------
# pixels: the scene as small stacked pictures (observation: pixels in a config)
# ---------------------------------------------------------------------------------

PIXEL_FRAMES = ("goal", "world")
PIXEL_COLORS = ("gray", "rgb")
PIXEL_ENVS = ("GradElastic/Push-v0",)
PIXEL_DEFAULTS = {"size": 64, "stack": 4, "frame": "goal", "view": 1.0, "color": "gray"}
# color gray: one channel a frame, the sum of these intensities of what covers a pixel
# (every overlap a distinct value: the body over the goal reads 168, the circle
# outside the walls 104); rgb: three, one thing per channel (outside the walls at
# half the goal's blue)
GRAY_LEVELS = {"body": 128, "circle": 80, "goal": 40, "walls": 24}
# Each picture is drawn this many times larger, then box-filtered down: an edge that
# moves by less than a pixel (the circle's largest move in a step is 0.8 pixel at
# 64 x 64 in the world frame) still changes the frame, so stacked frames show speed.
PIXEL_SUPERSAMPLE = 2


def check_pixel_options(size=64, stack=4, frame="goal", view=1.0, color="gray") -> dict:
    """The pixel wrapper's options, checked: ``ValueError`` naming the option and its
    allowed values for a bad one."""
    def integer(value):
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)

    if not integer(size) or not 16 <= size <= 256:
        raise ValueError(f"pixels size must be an integer in 16..256 (pixels per side), "
                         f"got {size!r}")
    if not integer(stack) or not 1 <= stack <= 16:
        raise ValueError(f"pixels stack must be an integer in 1..16 (frames stacked), got {stack!r}")
    if frame not in PIXEL_FRAMES:
        raise ValueError(f"pixels frame must be one of {', '.join(PIXEL_FRAMES)}, got {frame!r}")
    if color not in PIXEL_COLORS:
        raise ValueError(f"pixels color must be one of {', '.join(PIXEL_COLORS)}, got {color!r}")
    if (isinstance(view, bool) or not isinstance(view, (int, float, np.floating))
            or not np.isfinite(view) or not 0.25 <= view <= 4.0):
        raise ValueError(f"pixels view must be a number in [0.25, 4] (half the picture's side "
                         f"in arena units), got {view!r}")
    return {"size": int(size), "stack": int(stack), "frame": frame, "view": float(view),
            "color": color}


def _signed_area(p: np.ndarray) -> float:
    """Twice the signed area of the closed polygon ``p (K, 2)``: > 0 counter-clockwise."""
    return float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


class PixelTransform(_FrameTransform):
    """The ``Pixels`` transform (see :class:`Pixels`), batch-first: Push-v0's raw
    observations drawn as pictures, the last ``stack`` of each copy stacked."""

    def __init__(self, raw_space: spaces.Box, num_envs: int, loop_sizes=None, size=64, stack=4,
                 frame="goal", view=1.0, color="gray"):
        super().__init__(raw_space, num_envs)
        opts = check_pixel_options(size, stack, frame, view, color)
        self.size, self.stack, self.frame, self.view = (opts[k] for k in ("size", "stack", "frame",
                                                                          "view"))
        self.channels = 1 if opts["color"] == "gray" else 3  # a frame's
        n = raw_space.shape[0] if len(raw_space.shape) == 1 else -1
        # the surface loops' sizes (the scene's mesh), or one loop of all the vertices
        sizes = [(n - 10) // 2] if loop_sizes is None else [int(k) for k in loop_sizes]
        s = sum(sizes)  # surface vertices
        if n != 2 * s + 10 or min(sizes) < 3:
            raise ValueError(f"the pixel wrapper draws GradElastic/Push-v0's observation "
                             f"(2 S + 10 numbers for S surface vertices, here S = {s}); got an "
                             f"observation of shape {raw_space.shape}")
        self._loops = np.split(np.arange(s), np.cumsum(sizes)[:-1])
        self._s = s
        depth = self.channels * self.stack
        self.observation_space = spaces.Box(0, 255, shape=(self.size, self.size, depth),
                                            dtype=np.uint8)
        self._frames = np.zeros((num_envs, self.size, self.size, depth), dtype=np.uint8)
        self._fresh = np.ones(num_envs, dtype=bool)  # the next frame fills the whole stack
        self._cos = np.ones(num_envs)
        self._sin = np.zeros(num_envs)

    @classmethod
    def for_env(cls, raw_space, num_envs, scene, **options):
        return cls(raw_space, num_envs, [len(loop) for loop in scene.mesh.surface_loops()],
                   **options)

    def _split(self, obs):
        s = self._s
        surface = obs[:, :2 * s].reshape(len(obs), s, 2).astype(np.float64)
        m, c, g = (obs[:, 2 * s + k: 2 * s + k + 2].astype(np.float64) for k in (0, 4, 8))
        return surface, m, c, g

    def draw(self, obs: np.ndarray) -> np.ndarray:
        """One picture per raw observation row, ``(B, size, size, channels) uint8``: the
        body (filled), the circle, the goal (its success disk) and what lies outside
        the arena's walls, as :data:`GRAY_LEVELS` (gray) or one per channel (rgb: red
        the body, green the circle, blue the goal, half blue the walls). Rows' frames:
        world (the arena, +x right, +y up) or goal (centred on the body's centre of
        mass, +x towards the goal); ``view`` arena units from the centre to each side."""
        from PIL import Image, ImageChops, ImageDraw

        obs = np.asarray(obs)
        surface, m, c, g = self._split(obs)
        n = len(obs)
        if self.frame == "goal":
            _, cos, sin = _goal_direction(c, g)
            origin = c
        else:
            cos, sin, origin = np.ones(n), np.zeros(n), np.zeros((n, 2))
        self._last_cos, self._last_sin = cos, sin
        big = self.size * PIXEL_SUPERSAMPLE
        scale = big / (2.0 * self.view)
        corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])  # the walls
        out = np.empty((n, self.size, self.size, self.channels), dtype=np.uint8)
        gray = self.channels == 1

        def pix(p, b):  # arena units, world frame -> picture pixels (y down) of row b
            q = _rotate(cos[b:b + 1], sin[b:b + 1], (np.atleast_2d(p) - origin[b])[None])[0]
            return np.stack([big / 2 + scale * q[:, 0], big / 2 - scale * q[:, 1]], axis=1)

        def disk(draw, centre, r, fill=255):
            x, y = centre
            draw.ellipse([x - r, y - r, x + r, y + r], fill=fill)

        radius = self.circle_radius * scale
        tolerance = self.goal_radius * scale
        ss = PIXEL_SUPERSAMPLE
        # gray: two layers that add up (the body and the circle never overlap, nor the
        # goal's disk and the walls: the goal is drawn clear of them); rgb: three channels
        if gray:
            levels = (GRAY_LEVELS["body"], GRAY_LEVELS["circle"], GRAY_LEVELS["goal"],
                      GRAY_LEVELS["walls"])
        else:
            levels = (255, 255, 255, 128)
        for b in range(n):
            layers = [Image.new("L", (big, big), 0) for _ in range(2 if gray else 3)]
            things, marks = ImageDraw.Draw(layers[0]), ImageDraw.Draw(layers[-1])
            for loop in self._loops:  # outer loops (counter-clockwise) filled, then holes cut
                p = surface[b, loop]
                if _signed_area(p) > 0:
                    things.polygon(pix(p, b).ravel().tolist(), fill=levels[0])
            for loop in self._loops:
                p = surface[b, loop]
                if _signed_area(p) <= 0:
                    things.polygon(pix(p, b).ravel().tolist(), fill=0)
            disk(things if gray else ImageDraw.Draw(layers[1]), pix(m[b], b)[0], radius, levels[1])
            marks.rectangle([0, 0, big, big], fill=levels[3])
            marks.polygon(pix(corners, b).ravel().tolist(), fill=0)
            disk(marks, pix(g[b], b)[0], tolerance, levels[2])
            if ss > 1:  # box filter: each pixel the mean of its ss x ss sub-pixels
                layers = [im.reduce(ss) for im in layers]
            if gray:
                out[b, :, :, 0] = np.asarray(ImageChops.add(*layers))
            else:
                out[b] = np.asarray(Image.merge("RGB", layers))
        return out

    # the circle's and the goal disk's radii in arena units (set from the scene)
    circle_radius = 0.06
    goal_radius = 0.1

    def start(self, obs, rows=None):
        self._fresh[self._rows(rows)] = True

    def stacked(self, rows=None) -> np.ndarray:
        return self._frames[self._rows(rows)].copy()

    def observe(self, obs, rows=None):
        rows = self._rows(rows)
        frames = self.draw(obs)
        self._cos[rows], self._sin[rows] = self._last_cos, self._last_sin
        fresh = self._fresh[rows]
        stack = self._frames[rows]
        # oldest first: frame j of the stack in channels c j .. c j + c - 1 (c a frame's
        # channels), the newest last
        k = self.channels
        stack = np.where(fresh[:, None, None, None], np.tile(frames, (1, 1, 1, self.stack)),
                         np.concatenate([stack[..., k:], frames], axis=-1))
        self._frames[rows] = stack
        self._fresh[rows] = False
        return stack.copy()

    def act(self, actions):
        a = self._actions(actions)
        if self.frame == "world":
            return a.astype(np.float32)
        return _unrotate(self._cos, self._sin, a).astype(np.float32)


def _pixel_transform(space, num_envs, scene, options):
    transform = PixelTransform.for_env(space, num_envs, scene, **options)
    half = scene.config["arena_half_size"]
    transform.circle_radius = scene.config["manipulator_radius"] / half
    transform.goal_radius = scene.config["goal_tolerance"] / half
    return transform


class Pixels(_SingleFrame):
    """Push-v0 seen as pictures: the last ``stack`` frames of ``size x size`` pixels.

    Each step the wrapper draws the env's observation (the body's outline, the
    circle, the goal's success disk of ``goal_tolerance``, the arena's walls) into a
    picture. ``color="gray"`` (default): one channel, each pixel the sum of
    :data:`GRAY_LEVELS` of what covers it (body 128, circle 80, goal 40, outside the
    walls 24; every overlap reads a distinct value). ``color="rgb"``: three, red the
    body, green the circle, blue the goal and, at half intensity, outside the walls.
    Observation: ``Box(0, 255, (size, size, c stack), uint8)`` with ``c`` 1 (gray) or
    3 (rgb), the frames stacked along the channels oldest first (channels
    ``c k .. c k + c - 1`` are frame ``k``, the newest last); ``reset`` fills the whole
    stack with the first frame (the body and circle start at rest). SB3's
    ``CnnPolicy`` takes it as an image (channels last: SB3 transposes it) and scales
    it by 1/255.

    ``frame="goal"`` (default) draws the picture in :class:`GoalFrame`'s frame: centred
    on the body's centre of mass, the goal straight to the right, and the policy's
    action is rotated back into the world as there; ``frame="world"`` draws the
    arena as it is (``view=1`` shows exactly the arena) and passes the action
    through. ``view`` is half the picture's side in arena units (1: 64 pixels span
    two arena units, the body's 0.4 m is 13 pixels across). Pictures are drawn at
    twice the size and box-filtered down, so motion below a pixel still shows.

    The picture is drawn from the observation (Pillow, about 0.3 ms a frame on an
    idle core: ``python -m agents.bench_pixels``), not
    from ``render()``: the same function of the same numbers in the single and vector
    forms, and a vector env that resets a finished copy in the step that ends it
    (``SAME_STEP``) still has the episode's last picture (from ``final_obs``) for SB3's
    bootstrap. Options out of range raise ``ValueError`` naming the option and the
    allowed values (:func:`check_pixel_options`).
    """

    def __init__(self, env, size=64, stack=4, frame="goal", view=1.0, color="gray"):
        gym.Wrapper.__init__(self, env)
        options = check_pixel_options(size, stack, frame, view, color)
        self._frame = _pixel_transform(env.observation_space, 1, env.unwrapped, options)
        self.observation_space = self._frame.observation_space


class PixelsVector(_VectorFrame):
    """:class:`Pixels` over every copy of a vector env (the same transform)."""

    def __init__(self, env, size=64, stack=4, frame="goal", view=1.0, color="gray"):
        VectorWrapper.__init__(self, env)
        options = check_pixel_options(size, stack, frame, view, color)
        self._frame = _pixel_transform(env.single_observation_space, env.num_envs,
                                       _vector_scene(env), options)
        self.single_observation_space = self._frame.observation_space
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        self._autoreset = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        mask = None if options is None else options.get("reset_mask")
        if mask is None:
            return super().reset(seed=seed, options=options)
        # only the reset copies get a new frame: the others keep their stacks as they are
        rows = np.flatnonzero(mask)
        obs, info = self.env.reset(seed=seed, options=options)
        obs = np.asarray(obs)
        self._frame.start(obs[rows], rows)
        self._autoreset[rows] = False
        out = self._frame.stacked()
        out[rows] = self._frame.observe(obs[rows], rows)
        return out, info


def pixel_wrappers(options: dict | None):
    """``(single, vector)``: the callables that put the pixel observation with
    ``options`` (:data:`PIXEL_DEFAULTS` keys) on an env and on a vector env."""
    import functools

    options = dict(options or {})
    unknown = sorted(set(options) - set(PIXEL_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown pixels option(s) {', '.join(map(repr, unknown))}; "
                         f"allowed: {', '.join(PIXEL_DEFAULTS)}")
    opts = check_pixel_options(**{**PIXEL_DEFAULTS, **options})
    return functools.partial(Pixels, **opts), functools.partial(PixelsVector, **opts)

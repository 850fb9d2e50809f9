"""GradElastic/Shape3D-v0: press an elasto-plastic 3D body on a table into a target
shape with a rigid sphere; and the scripted presses that make the targets."""

from __future__ import annotations

import numpy as np

from ..sim.checks import ParameterError
from .features import drive
from .occupancy import grid_iou, occupancy
from .shape import IouTask
from .tabletop3d import Tabletop3DEnv

__all__ = ["Shape3DEnv", "TARGETS_3D", "TARGET_DIRECTIONS", "press_recipe", "ScriptedPress"]

# The default target family (the ``targets`` keyword of scenes/shape3d.yaml): a
# flattened top, dents of two depths, a squeeze from two opposite sides. Each target
# is the body as the sphere leaves it after that press (press_recipe), run once at
# construction on the settled body: every target is a shape the clay can take.
TARGETS_3D = ("flat_0.7", "dent_0.3", "dent_0.5", "squeeze_0.6")
GRID = 32  # cells across the IoU grid (its height follows the body's)
TARGET_DIRECTIONS = 32  # observed target extents
HOLD_STEPS = 6  # control steps a press is held, so that the clay creeps
SETTLE_STEPS = 20  # control steps after the last press, the sphere withdrawn
ARRIVED = 1e-9  # the sphere is at a waypoint (the drive reaches it exactly, to round-off)


# (scene settings, target kind) -> the pressed shape (see Shape3DEnv._pressed)
_PRESSED: dict = {}


def _parameter(kind: str) -> float:
    try:
        return float(kind.split("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"target {kind!r} needs a number after '_' (e.g. 'flat_0.7')") from None


def press_recipe(kind: str, height: float, radius: float, sphere: float) -> list:
    """The sphere's waypoints ``[(point (3,), hold steps), ...]`` of the press ``kind``,
    in the frame of the body's base centre on the table (its ``x`` axis along the
    target's direction), for a body ``height`` tall and ``radius`` wide and a sphere
    of radius ``sphere``:

    - ``flat_F``: the sphere's underside down to ``F height`` at the top centre and at
      four points half a radius round it, going up in between (a flattened top);
    - ``dent_D``: down ``D height`` into the top centre (a dent of the sphere's size);
    - ``squeeze_F``: from ``+x`` at a little under half the height until the sphere
      reaches ``F radius`` from the axis, then the same from ``-x`` (over the top in
      between).

    Each press is held ``HOLD_STEPS`` steps; the sphere starts and ends above the
    body."""
    f = _parameter(kind)
    up = height + 1.5 * sphere
    above = (np.array([0.0, 0.0, up]), 0)
    points = [above]
    if kind.startswith("flat_"):
        low = f * height + sphere
        for x, y in ((0.0, 0.0), (0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5)):
            points += [(np.array([x * radius, y * radius, up]), 0),
                       (np.array([x * radius, y * radius, low]), HOLD_STEPS),
                       (np.array([x * radius, y * radius, up]), 0)]
    elif kind.startswith("dent_"):
        points += [(np.array([0.0, 0.0, (1.0 - f) * height + sphere]), HOLD_STEPS), above]
    elif kind.startswith("squeeze_"):
        side = radius + 1.5 * sphere
        mid = max(0.45 * height, sphere)
        for sign in (1.0, -1.0):
            points += [(np.array([sign * side, 0.0, up]), 0),
                       (np.array([sign * side, 0.0, mid]), 0),
                       (np.array([sign * (f * radius + sphere), 0.0, mid]), HOLD_STEPS),
                       (np.array([sign * side, 0.0, mid]), 0),
                       (np.array([sign * side, 0.0, up]), 0)]
        points.append(above)
    else:
        raise ValueError(f"unknown target {kind!r}; allowed: flat_F, dent_D, squeeze_F")
    return points


def _fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread over the sphere (a Fibonacci lattice), fixed."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


class Shape3DEnv(IouTask, Tabletop3DEnv):
    """
    ## Description

    An elasto-plastic 3D body (a ball of firm clay by default) rests on a table
    under gravity; a rigid sphere driven by a velocity command in 3D presses it.
    Past a yield strain the body's rest shape creeps toward its deformed shape
    (keeping its volume), so dents stay. The task is to press the body into a target
    shape drawn at every reset from ``targets``, each the body as a scripted press of
    the sphere leaves it (:func:`press_recipe`, run once on the settled body at
    construction, so every target is a shape this clay can take): a top pressed flat
    down to ``F`` of its height (``flat_F``), a dent of the sphere's size ``D`` of its
    height deep in the top (``dent_D``), or a squeeze from two opposite sides to ``F``
    of its radius (``squeeze_F``), turned by a random angle about the vertical (the
    body turned with it). Success is the intersection over union of the body and the
    target under the body's centre of mass, both voxelised on a ``32``-cell grid,
    reaching ``success_threshold``. The default threshold, 0.85, is above every
    default target's start (at most 0.80) and the press that made the target, replayed
    (:class:`ScriptedPress`), reaches it in every one of 60 episodes.

    ## Action Space

    ``Box(-1, 1, (3,), float32)``: the sphere's velocity command ``(vx, vy, vz)`` as a
    fraction of ``manipulator_speed``; clipped to ``[-1, 1]``; NaN/inf or a wrong
    shape raises ``ValueError`` and changes nothing. The sphere stays inside the
    arena, above the table (its centre at least one radius up) and below twice the
    body's height.

    ## Observation Space

    ``Box(-1, 1, (3 S + 12 + 32,), float32)``, positions divided by
    ``arena_half_size`` and velocities by ``manipulator_speed``, ``S`` observed surface
    vertices (``surface_points``, as in Push3D-v0):

    | Index             | Observation                                              |
    |-------------------|----------------------------------------------------------|
    | 0 .. 3S-1         | surface vertices ``x0, y0, z0, ...``                     |
    | 3S .. 3S+2        | sphere centre                                            |
    | 3S+3 .. 3S+5      | sphere velocity                                          |
    | 3S+6 .. 3S+8      | body centre of mass                                      |
    | 3S+9 .. 3S+11     | body centre-of-mass velocity                             |
    | 3S+12 .. 3S+43    | the target's extent along 32 fixed directions from its   |
    |                   | centroid (a Fibonacci lattice on the sphere)             |

    ## Rewards

    - ``reward_iou``: ``50 x`` the change of the IoU this step;
    - ``reward_contact``: ``-0.2 x`` the gap between the sphere and the nearest
      observed surface vertex (arena units);
    - ``reward_success``: ``+10`` on the step that reaches ``success_threshold``.

    ## Starting State

    The body at rest on the table as it settled under gravity at construction,
    centred within ``0.1`` of the arena centre and turned with the target; a target
    kind and orientation drawn uniformly; the sphere at rest above the body's top,
    clear of it.

    ## Episode End

    - Termination: IoU >= ``success_threshold`` (``info["is_success"]``).
    - Truncation: ``max_episode_steps`` (200) or a simulator divergence
      (``info["diverged"] = True``).

    ## Arguments

    As for ``GradElastic/Push3D-v0`` (without ``goal_tolerance``; the material a soft
    clay paste, ``young_modulus`` 20000 Pa at ``density`` 1500 kg/m³; the manipulator
    is the sphere, smooth by default: ``manipulator_friction = 0``), plus
    ``plastic_yield``, ``plastic_creep``, ``plastic_cap`` (as in Shape-v0),
    ``success_threshold`` (an IoU in ``(0, 1]``) and ``targets`` (a list of target
    kinds); defaults from ``gradelastic_env/envs/scenes/shape3d.yaml``.
    ``info`` holds ``elements``, ``vertices``, ``substeps``, ``contact_force``,
    ``diverged``, ``is_success``, ``iou``, ``target_index``, the reward terms and the
    ``randomize`` draws (the targets are the default material's pressed shapes).
    :class:`ScriptedPress` is the reference policy (the target's own press).

    ## Version History

    - v0: initial version. Since: SI materials (the former ``stiffness`` 40 at
      ``density`` 1 is ``young_modulus`` 20000 at 1500) and ``randomize``.
    """

    scene_name = "shape3d"
    task_keywords = ("plastic_yield", "plastic_creep", "plastic_cap", "success_threshold",
                     "targets")
    plastic = True
    manipulator_shape = "sphere"
    action_dim = 3

    def __init__(self, render_mode: str | None = None, **kwargs):
        super().__init__(render_mode=render_mode, **kwargs)
        for kind in self.config["targets"]:
            try:
                press_recipe(kind, 1.0, 1.0, 0.1)
            except ValueError as exc:
                raise ParameterError("targets", f"a list of target kinds ({exc})",
                                     list(self.config["targets"])) from None
        self._directions = _fibonacci_directions(TARGET_DIRECTIONS)
        # the IoU grid, in the frame of the body's base centre (under its centre of
        # mass, on the table), wide and tall enough for a flattened or squeezed body
        settled = self._settled.positions
        self._settled_height = float(settled[:, 2].max())
        self._settled_radius = float(np.linalg.norm(settled[:, :2], axis=1).max())
        reach = 1.6 * self._settled_radius
        cell = 2.0 * reach / GRID
        nz = int(np.ceil(1.5 * self._settled_height / cell))
        self._grid_shape = (GRID, GRID, nz)
        self._grid_origin = np.array([-reach, -reach, 0.0])
        self._grid_cell = cell
        c = (np.arange(GRID) + 0.5) * cell - reach
        z = (np.arange(nz) + 0.5) * cell
        self._grid_points = np.stack(np.meshgrid(c, c, z, indexing="ij"), axis=-1)
        # every target: the settled body after its press, relative to its base centre
        # (the same scene always presses to the same shape: made once per process)
        key = repr(sorted((k, repr(v)) for k, v in self.config.items()
                          if k not in ("render_width", "render_height", "camera")))
        self._target_shapes = {}
        for kind in self.config["targets"]:
            if (key, kind) not in _PRESSED:
                _PRESSED[key, kind] = self._pressed(kind)
            self._target_shapes[kind] = _PRESSED[key, kind]

    def _goal_size(self) -> int:
        return TARGET_DIRECTIONS

    # --- the target ------------------------------------------------------------------

    def _sample_task(self) -> None:
        rng = self.np_random
        targets = self.config["targets"]
        self.target_index = int(rng.integers(len(targets)))
        self.target_kind = targets[self.target_index]
        self.target_angle = float(rng.uniform(0.0, np.pi))
        body = rng.uniform(-0.1, 0.1, size=2) * self._half
        # the body turned with the target: the target is this body pressed, so the two
        # match voxel for voxel however the target points
        self._place(body, self._sample_manipulator_start(body), yaw=self.target_angle)
        self._set_grid()
        self._iou = self.iou()

    def _pressed(self, kind: str) -> np.ndarray:
        """The settled body after the press ``kind`` (:func:`press_recipe`) and
        ``SETTLE_STEPS`` steps with the sphere withdrawn: positions relative to the
        body's base centre (under its centre of mass, on the table)."""
        w = self.world
        state = self._settled.copy()
        recipe = press_recipe(kind, self._settled_height, self._settled_radius, self._radius)
        state.manipulator_position[:] = recipe[0][0]
        w.reset()
        w.set_state(state)
        for point, hold in recipe[1:]:
            for _ in range(4 * GRID):  # at most (a waypoint is a few steps away)
                if np.allclose(w.manipulator_position, point, rtol=0.0, atol=ARRIVED):
                    break
                pos = w.manipulator_position
                action = np.clip((point - pos) / (self._speed * self._dt), -1.0, 1.0)
                w.manipulator_velocity = drive(pos[None], action[None], self._speed, self._dt,
                                               self._drive_low, self._drive_high)[0]
                w.step(self._dt)
            w.manipulator_velocity = np.zeros(3)
            for _ in range(hold):
                w.step(self._dt)
        for _ in range(SETTLE_STEPS):
            w.step(self._dt)
        x = w.positions.copy()
        centre = self._mass_fraction @ x
        x[:, :2] -= centre[:2]
        w.reset()
        return x

    def _set_grid(self) -> None:
        """The target on the IoU grid: its pressed shape turned by the target's angle
        about the vertical; and its extent along the observed directions from its
        centroid."""
        c, s = np.cos(self.target_angle), np.sin(self.target_angle)
        shape = self._target_shapes[self.target_kind] @ np.array(
            [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        self._target_grid = occupancy(shape, self._triangles, self._grid_origin,
                                      self._grid_cell, self._grid_shape)
        points = self._grid_points
        centroid = points[self._target_grid].mean(axis=0)
        # the target's extent along each direction from its centroid, to half a cell
        extent = np.zeros(TARGET_DIRECTIONS)
        steps = np.arange(1, 2 * GRID + 1) * (0.5 * self._grid_cell)
        for j, u in enumerate(self._directions):
            idx = np.floor((centroid + steps[:, None] * u - self._grid_origin)
                           / self._grid_cell).astype(np.int64)
            ok = np.all((idx >= 0) & (idx < np.array(self._grid_shape)), axis=1)
            inside = np.zeros(len(steps), dtype=bool)
            inside[ok] = self._target_grid[idx[ok, 0], idx[ok, 1], idx[ok, 2]]
            first_out = int(np.argmin(inside)) if not inside.all() else len(steps)
            extent[j] = steps[first_out - 1] if first_out > 0 else 0.0
        self._target_extent = extent

    def body_grid(self) -> np.ndarray:
        """The body voxelised on the IoU grid (placed under its centre of mass)."""
        centre = self.body_centre()
        origin = self._grid_origin + np.array([centre[0], centre[1], 0.0])
        return occupancy(self.world.positions, self._triangles, origin, self._grid_cell,
                         self._grid_shape)

    def iou(self) -> float:
        """IoU of the voxelised body with the target under its centre of mass."""
        return float(grid_iou(self.body_grid(), self._target_grid))

    def _goal_observation(self) -> np.ndarray:
        return self._target_extent / self._half

    def _render_goal(self) -> dict:
        centre = self.body_centre()
        origin = self._grid_origin + np.array([centre[0], centre[1], 0.0])
        return {"target": {"grid": self._target_grid, "origin": origin,
                           "voxel_size": self._grid_cell}}


class ScriptedPress:
    """The press that made the episode's target (:func:`press_recipe`), replayed from
    the sphere's start: a reference policy that reads the env's state (the target's
    kind and direction, the body's place at reset), not a learner.

    ``policy = ScriptedPress(env); action = policy(obs)`` for a (wrapped) Shape3D env;
    make a new one (or call :meth:`reset`) after each ``env.reset``."""

    def __init__(self, env):
        self.env = env.unwrapped
        self._plan = []
        if hasattr(self.env, "target_kind"):  # the env was reset: plan its episode
            self.reset()

    def reset(self) -> None:
        """Plan the episode the env has just been reset to."""
        e = self.env
        c, s = np.cos(e.target_angle), np.sin(e.target_angle)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        centre = e.body_centre()
        base = np.array([centre[0], centre[1], 0.0])
        recipe = press_recipe(e.target_kind, e._settled_height, e._settled_radius, e._radius)
        self._plan = [(base + turn @ point, hold) for point, hold in recipe]
        self._held = 0

    def __call__(self, obs=None) -> np.ndarray:
        e = self.env
        pos = np.asarray(e.world.manipulator_position)
        while self._plan:
            point, hold = self._plan[0]
            if not np.allclose(pos, point, rtol=0.0, atol=ARRIVED):
                return np.clip((point - pos) / (e._speed * e._dt), -1.0, 1.0)
            if self._held < hold:
                self._held += 1
                return np.zeros(3)
            self._plan.pop(0)
            self._held = 0
        return np.zeros(3)

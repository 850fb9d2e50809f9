"""GradElastic/Shape3D-v0: press an elasto-plastic 3D body on a table into a target
shape with a rigid sphere; and a scripted reference policy for it."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from ..sim.checks import ParameterError
from .occupancy import grid_iou, occupancy
from .tabletop3d import Tabletop3DEnv

__all__ = ["Shape3DEnv", "TARGETS_3D", "target_cut", "ScriptedPress"]

# The default target family (the ``targets`` keyword of scenes/shape3d.yaml): a
# flattened top, dents of two depths pressed into the top by the sphere, a squeeze
# from two opposite sides. Each is the body as it rests on the table, cut so, then
# scaled about its base centre to the body's volume (plastic flow keeps it).
TARGETS_3D = ("flat_0.7", "dent_0.35", "dent_0.5", "squeeze_0.65")
GRID = 32  # cells across the IoU grid (its height follows the body's)
TARGET_DIRECTIONS = 32  # observed target extents


def _parameter(kind: str) -> float:
    try:
        return float(kind.split("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"target {kind!r} needs a number after '_' (e.g. 'flat_0.7')") from None


def target_cut(kind: str, p: np.ndarray, height: float, radius: float, dent_radius: float,
               angle: float) -> np.ndarray:
    """Whether points ``p (..., 3)`` (relative to the body's base centre on the table)
    are kept by the cut of ``kind``, for a body ``height`` tall and ``radius`` wide:
    ``flat_F`` keeps ``z <= F height``; ``dent_D`` removes a sphere of ``dent_radius``
    pressed ``D height`` into the top centre; ``squeeze_F`` keeps ``|p . n| <= F
    radius`` for the horizontal direction ``n`` at ``angle``."""
    p = np.asarray(p, dtype=np.float64)
    f = _parameter(kind)
    if kind.startswith("flat_"):
        return p[..., 2] <= f * height
    if kind.startswith("dent_"):
        centre = np.array([0.0, 0.0, height - f * height + dent_radius])
        return np.sum((p - centre) ** 2, axis=-1) > dent_radius**2
    if kind.startswith("squeeze_"):
        return np.abs(p[..., 0] * np.cos(angle) + p[..., 1] * np.sin(angle)) <= f * radius
    raise ValueError(f"unknown target {kind!r}; allowed: flat_F, dent_D, squeeze_F")


def _fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread over the sphere (a Fibonacci lattice), fixed."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


class Shape3DEnv(Tabletop3DEnv):
    """
    ## Description

    An elasto-plastic 3D body (a ball of firm clay by default) rests on a table
    under gravity; a rigid sphere driven by a velocity command in 3D presses it.
    Past a yield strain the body's rest shape creeps toward its deformed shape
    (keeping its volume), so dents stay. The task is to press the body into a target
    shape drawn at every reset from ``targets``: the rest ball with its top cut flat
    (``flat_F``: at ``F`` of its height), with a dent of the sphere's size pressed
    ``D`` of its height into the top (``dent_D``), or cut by two vertical planes at
    ``+-F`` of its radius across a random horizontal direction (``squeeze_F``),
    each scaled to the body's volume and placed under the body's centre of mass on
    the table. Success is the intersection over union of the two shapes, voxelised
    on a ``32``-cell grid around the target, reaching ``success_threshold``.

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
    centred within ``0.1`` of the arena centre; a target kind and orientation drawn
    uniformly; the sphere at rest above the table, clear of the body.

    ## Episode End

    - Termination: IoU >= ``success_threshold`` (``info["is_success"]``).
    - Truncation: ``max_episode_steps`` (200) or a simulator divergence
      (``info["diverged"] = True``).

    ## Arguments

    As for ``GradElastic/Push3D-v0`` (without ``goal_tolerance``; the manipulator is
    the sphere), plus ``plastic_yield``, ``plastic_creep``, ``plastic_cap`` (as in
    Shape-v0), ``success_threshold`` (an IoU in ``(0, 1]``) and ``targets`` (a list
    of target kinds); defaults from ``gradelastic_env/envs/scenes/shape3d.yaml``.
    ``info`` holds ``elements``, ``vertices``, ``substeps``, ``contact_force``,
    ``diverged``, ``is_success``, ``iou``, ``target_index`` and the reward terms.
    :class:`ScriptedPress` is a reference policy that reads the env's state.

    ## Version History

    - v0: initial version.
    """

    scene_name = "shape3d"
    task_keywords = ("plastic_yield", "plastic_creep", "plastic_cap", "success_threshold",
                     "targets")
    plastic = True
    manipulator_shape = "sphere"
    action_dim = 3
    success_bonus = 10.0
    iou_weight = 50.0
    contact_weight = 0.2

    def __init__(self, render_mode: str | None = None, **kwargs):
        super().__init__(render_mode=render_mode, **kwargs)
        for kind in self.config["targets"]:
            try:
                target_cut(kind, np.zeros((1, 3)), 1.0, 1.0, 0.1, 0.0)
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
        self._place(body, self._sample_manipulator_start(body))
        self._set_grid()
        self._iou = self.iou()

    def _set_grid(self) -> None:
        """The target on the IoU grid: the settled body cut as the target says, scaled
        about its base centre so that it keeps the body's volume (measured on the
        grid); and its extent along the observed directions from its centroid."""
        args = (self.target_kind, self._settled_height, self._settled_radius, self._radius,
                self.target_angle)
        points = self._grid_points
        whole = self._settled_grid(1.0)
        kept = whole & target_cut(args[0], points, *args[1:])
        scale = (np.count_nonzero(whole) / max(np.count_nonzero(kept), 1)) ** (1.0 / 3.0)
        self._target_grid = self._settled_grid(scale) & target_cut(args[0], points / scale,
                                                                   *args[1:])
        centroid = points[self._target_grid].mean(axis=0)
        self._target_centroid = centroid
        # the target's extent along each direction from its centroid, to a cell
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

    def _settled_grid(self, scale: float) -> np.ndarray:
        """The settled body, scaled by ``scale`` about its base centre, on the IoU grid."""
        return occupancy(self._settled.positions * scale, self._triangles, self._grid_origin,
                         self._grid_cell, self._grid_shape)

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

    def _reset_info(self) -> dict:
        return {"iou": self._iou, "target_index": self.target_index, "is_success": False}

    def _task_step(self):
        iou = self.iou()
        change = self.iou_weight * (iou - self._iou)
        self._iou = iou
        contact = -self.contact_weight * self.manipulator_gap() / self._half
        success = iou >= self.config["success_threshold"]
        bonus = self.success_bonus if success else 0.0
        terms = {
            "reward_iou": change,
            "reward_contact": contact,
            "reward_success": bonus,
            "iou": iou,
            "target_index": self.target_index,
        }
        return change + contact + bonus, success, terms


    def _render_goal(self) -> dict:
        centre = self.body_centre()
        origin = self._grid_origin + np.array([centre[0], centre[1], 0.0])
        return {"target": {"grid": self._target_grid, "origin": origin,
                           "voxel_size": self._grid_cell}}


class ScriptedPress:
    """A reference policy for Shape3D-v0 that reads the env's state (not a learner).

    It picks the voxel of the body that sticks out of the target deepest (farthest
    from the target), brings the sphere outside it along the line from the
    centroid (up over the body, across, then down when it has to go round), and
    presses it in along that line; a press lasts until the sphere gets there or
    ``PRESS_STEPS`` steps have passed, then the next voxel is picked.

    ``policy = ScriptedPress(env); action = policy(obs)`` for a (wrapped) Shape3D env;
    call :meth:`reset` (or make a new one) after ``env.reset``."""

    PRESS_STEPS = 12

    def __init__(self, env):
        self.env = env.unwrapped
        self.reset()

    def reset(self) -> None:
        self._press = None  # (approach, press point, steps left)

    def _pick(self):
        e = self.env
        centre = e.body_centre()
        base = np.array([centre[0], centre[1], 0.0])
        excess = e.body_grid() & ~e._target_grid
        if not excess.any():
            return None
        # the excess voxel deepest outside the target (ties: the first in grid order)
        depth = distance_transform_edt(~e._target_grid)
        idx = np.argwhere(excess)
        far = int(np.argmax(depth[excess]))
        cells = e._grid_origin + (idx + 0.5) * e._grid_cell
        rel = cells - e._target_centroid
        u = rel[far] / max(float(np.linalg.norm(rel[far])), 1e-12)
        point = base + cells[far]
        r = e._radius
        return [point + u * (r + e._grid_cell), point - 0.5 * r * u, self.PRESS_STEPS, False]

    def __call__(self, obs=None) -> np.ndarray:
        e = self.env
        pos = np.asarray(e.world.manipulator_position)
        r = e._radius
        if self._press is None or self._press[2] <= 0:
            self._press = self._pick()
            if self._press is None:
                return np.zeros(3)
        approach, press, left, pressing = self._press
        if pressing:
            goal = press
            self._press[2] = left - 1
            if np.linalg.norm(press - pos) < 0.1 * r:
                self._press[2] = 0
        elif np.linalg.norm(approach - pos) < 0.3 * r:
            self._press[3] = True
            goal = press
        elif np.linalg.norm((approach - pos)[:2]) > 0.3 * r:
            # go round: up to clear the body's top, then across
            safe = max(float(e.world.positions[:, 2].max()) + 1.3 * r, approach[2])
            goal = (np.array([pos[0], pos[1], safe]) if pos[2] < safe - 0.2 * r
                    else np.array([approach[0], approach[1], safe]))
        else:
            goal = approach
        return np.clip((goal - pos) / (e._speed * e._dt), -1.0, 1.0)

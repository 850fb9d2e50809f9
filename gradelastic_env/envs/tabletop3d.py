"""What the 3D tabletop tasks share (Push3D-v0, Shape3D-v0): a 3D body resting on a
table (the floor ``z >= 0``) under gravity, with friction, inside four walls round a
square arena, and a rigid manipulator: a vertical cylinder that moves in the table's
plane (the 2D circle seen from above) or a sphere that moves in 3D.

:class:`Tabletop3DEnv` overrides the hooks of
:class:`~gradelastic_env.envs.base.TabletopEnv` (the world, the manipulator, the
observed surface points, the start, the frame); the task classes mix it in before the
2D task they share their task with (``Push3DEnv(Tabletop3DEnv, PushEnv)``).

The body comes to rest on the table once, at construction (its sag under gravity and,
for clay, the creep that goes with it), and every episode starts from that state,
moved in the table's plane: a reset costs no settling steps (unless ``randomize``
draws the episode a material or a table friction: then it settles again).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..sim import checks
from ..sim.faces import surface_triangles
from ..sim.world import HalfPlane, Manipulator, Plasticity, World
from .base import COMMON_KEYWORDS, WALL_FRICTION, TabletopEnv
from .features import farthest_points
from .randomize import MATERIAL_KEYS

__all__ = ["Tabletop3DEnv", "KEYWORDS_3D"]

# Keywords every 3D tabletop scene takes (the 2D scene's, without its top-down table
# friction, with the table under gravity, the drag, the observed surface points and the
# camera); a task adds its own.
KEYWORDS_3D = tuple(k for k in COMMON_KEYWORDS if k != "table_friction") + (
    "gravity", "floor_friction", "drag", "surface_points", "camera")

# Settling at construction: this long [s] with at least this much drag [1/s] on every
# vertex (the damping of the model spares each element's rigid motion, so a body's
# slow whole-body wobble on the table would take many seconds to die out alone).
SETTLE_TIME = 3.0
SETTLE_DRAG = 5.0

# Strain drawn in the full strained colour (as in the 2D frames).
STRAIN_SCALE = 0.25


def _surface_points_keyword(value):
    return checks.integer("surface_points", value, 1, allow_none=True, none="null")


class Tabletop3DEnv(TabletopEnv):
    """Base class of the GradElastic 3D tabletop tasks (see Push3DEnv and Shape3DEnv)."""

    metadata = {**TabletopEnv.metadata, "render_modes": ["human", "rgb_array", "depth_array"]}
    scene_keywords = KEYWORDS_3D
    dim = 3
    manipulator_shape = "cylinder"  # or "sphere" (Manipulator.shape "ball" in 3D)
    action_dim = 2
    randomize_keys = ("young_modulus", "poisson_ratio", "density", "floor_friction",
                      "manipulator_friction", "manipulator_radius")

    @property
    def gap_axes(self) -> int:
        return 2 if self.manipulator_shape == "cylinder" else 3

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        super().__init__(render_mode=render_mode, **kwargs)
        # the body's surface as outward triangles (frames, voxelisation)
        self._triangles = surface_triangles(self.mesh.surface_faces)
        if render_mode is not None:
            self._renderer3d()  # a bad camera keyword fails here, not at the first frame
        elif self.config["camera"] is not None:  # checked without building a renderer
            from .render3d import camera_from

            camera_from(self.config["camera"], self._half)
        self._settle()

    # --- the scene -------------------------------------------------------------------

    def _manipulator_fields(self) -> dict:
        return {"shape": "cylinder" if self.manipulator_shape == "cylinder" else "ball"}

    def _build_world(self, cfg: dict, mesh, manipulator: Manipulator,
                     plasticity: Plasticity | None) -> World:
        """The body on the table (a floor at ``z = 0`` with ``floor_friction``) under
        ``gravity``, four vertical walls round the arena, ``drag`` on every vertex."""
        half = self._half
        g = checks.non_negative("gravity", cfg["gravity"])
        walls = [
            HalfPlane((1.0, 0.0, 0.0), -half, WALL_FRICTION),
            HalfPlane((-1.0, 0.0, 0.0), -half, WALL_FRICTION),
            HalfPlane((0.0, 1.0, 0.0), -half, WALL_FRICTION),
            HalfPlane((0.0, -1.0, 0.0), -half, WALL_FRICTION),
        ]
        try:
            return World(
                mesh,
                gravity=(0.0, 0.0, -g) if g > 0.0 else None,
                floor=0.0,
                floor_friction=cfg["floor_friction"],
                walls=walls,
                table_drag=cfg["drag"],
                damping=cfg["damping"],
                volume_stiffness=self.material.volume_stiffness,
                plasticity=plasticity,
                control_dt=self._dt,
                manipulator=manipulator,
                max_substeps=cfg["max_substeps"],
            )
        except checks.ParameterError as exc:
            raise exc.renamed({"table_drag": "drag"}.get(exc.name, exc.name)) from None

    def _surface_points(self) -> np.ndarray:
        """``surface_points`` of the surface vertices, spread over the rest surface by
        farthest-point sampling (once per mesh: the same vertices every episode), or
        every one (``null``), in the mesh's order."""
        n = _surface_points_keyword(self.config["surface_points"])
        surface = np.asarray(self.mesh.surface_vertices, dtype=np.int64)
        if n is None or n >= len(surface):
            return surface
        chosen = farthest_points(np.asarray(self.mesh.rest_positions)[surface], n)
        return surface[chosen]

    def _drive_box(self) -> tuple[np.ndarray, np.ndarray]:
        limit = self._arena_limit
        if self.action_dim == 2:
            return np.full(2, -limit), np.full(2, limit)
        # a sphere: above the table, below twice the body's height
        return (np.array([-limit, -limit, self._radius]),
                np.array([limit, limit, self._ceiling]))

    @property
    def _ceiling(self) -> float:
        """The highest the sphere's centre may go."""
        return 2.0 * float(np.ptp(np.asarray(self.mesh.rest_positions)[:, 2])) + self._radius

    def _apply_draw(self, values: dict[str, float]) -> None:
        """As the 2D scene's; a drawn material or table friction changes how the body
        rests on the table, so it settles again (``SETTLE_TIME`` of simulated time)."""
        super()._apply_draw(values)
        if any(k in values for k in MATERIAL_KEYS + ("floor_friction",)):
            self._settle()

    # --- the start -------------------------------------------------------------------

    def _settle(self) -> None:
        """Let the body come to rest on the table, its centre of mass above the origin,
        the manipulator out of reach; keep that state for every reset."""
        w = self.world
        rest = np.asarray(self.mesh.rest_positions, dtype=np.float64)
        start = rest - np.array([*(self._mass_fraction @ rest)[:2], rest[:, 2].min()])
        w.reset()
        w.set_positions(start)
        corner = self._arena_limit
        w.manipulator_position = (corner, corner, self._manipulator_height(start))
        w.manipulator_velocity = np.zeros(3)
        drag = w.table_drag
        w.table_drag = max(drag, SETTLE_DRAG)
        try:
            for _ in range(max(1, int(round(SETTLE_TIME / self._dt)))):
                w.step(self._dt)
        finally:
            w.table_drag = drag
        state = w.get_state()
        state.velocities[:] = 0.0
        centre = self._mass_fraction @ state.positions
        state.positions[:, :2] -= centre[:2]
        state.time = 0.0
        self._settled = state

    def settled_surface(self) -> np.ndarray:
        """The observed surface points of the body as it settled at construction, in
        the observation's units (``/ arena_half_size``), ``(S, 3)`` in the observation's
        order, centred in the table's plane on the centre of mass: the pose every
        episode starts from before it is turned (by ``yaw``) and moved."""
        return self._settled.positions[self._surface] / self._half

    def _manipulator_height(self, positions: np.ndarray) -> float:
        """The height of the manipulator's centre at the start: a cylinder stands on
        the table; a sphere starts clear above the body's top."""
        if self.manipulator_shape == "cylinder":
            return 0.0
        return min(float(positions[:, 2].max()) + 1.5 * self._radius, self._ceiling)

    def _place(self, body_centre: np.ndarray, manipulator: np.ndarray,
               yaw: float = 0.0) -> None:
        """The settled body turned by ``yaw`` [rad] about the vertical through its centre
        of mass and moved so that it is above ``body_centre`` (x, y), the manipulator at
        ``manipulator`` (x, y, z), both still."""
        state = self._settled.copy()
        if yaw != 0.0:
            c, s = np.cos(yaw), np.sin(yaw)
            x, y = state.positions[:, 0].copy(), state.positions[:, 1].copy()
            state.positions[:, 0] = c * x - s * y
            state.positions[:, 1] = s * x + c * y
            # each element's rotation turned with it (the warm starts stay the optimum)
            state.rotations[:] = _yaw_quaternions(state.rotations, yaw)
        state.positions[:, 0] += body_centre[0]
        state.positions[:, 1] += body_centre[1]
        state.manipulator_position[:] = manipulator
        state.manipulator_velocity[:] = 0.0
        self.world.reset()
        self.world.set_state(state)

    def _sample_manipulator_start(self, body_centre: np.ndarray) -> np.ndarray:
        """A point in the arena clear of the body by at least one radius (in the table's
        plane), at the start height."""
        xy = super()._sample_manipulator_start(np.asarray(body_centre)[:2])
        return np.array([xy[0], xy[1], self._manipulator_height(self._settled.positions)])

    # --- rendering -------------------------------------------------------------------

    def render(self):
        if self.render_mode == "depth_array":
            w = self.world
            return self._renderer3d().depth(w.positions, self._triangles,
                                            self._manipulator_drawing())
        return super().render()

    def _renderer3d(self):
        if self._renderer is None:
            from .render3d import FrameRenderer3D

            self._renderer = FrameRenderer3D(
                self.config["render_width"], self.config["render_height"],
                camera=self.config["camera"], arena_half=self._half,
                cylinder_height=1.5 * float(np.ptp(np.asarray(self.mesh.rest_positions)[:, 2])))
        return self._renderer

    def _manipulator_drawing(self) -> tuple:
        kind = "cylinder" if self.manipulator_shape == "cylinder" else "sphere"
        return (kind, self.world.manipulator_position, self._radius)

    def _frame(self) -> np.ndarray:
        w = self.world
        from .render3d import vertex_strain_3d

        strain = vertex_strain_3d(self.mesh, w.positions, w.rotations,
                                  w.rest_offsets) / STRAIN_SCALE
        text = f"{self.mesh.n_elements} elements  {self._last_substeps} sub-steps"
        return self._renderer3d().draw(w.positions, self._triangles, strain,
                                       self._manipulator_drawing(), text=text,
                                       **self._render_goal())

    def _render_goal(self) -> dict:
        return {}

    def mouse_action(self, viewer) -> np.ndarray:
        """The action that heads for the table point under the mouse (and, for the
        sphere, for the height the mouse wheel set: ``viewer.wheel`` notches of a
        tenth of the body's height above the start height)."""
        pos = self.world.manipulator_position
        column, row = viewer.mouse()
        point = self._renderer3d().table_point(column, row)
        target = pos.copy() if point is None else np.array([point[0], point[1], pos[2]])
        if self.action_dim == 3:
            height = self._manipulator_height(self._settled.positions)
            step = 0.1 * float(np.ptp(np.asarray(self.mesh.rest_positions)[:, 2]))
            target[2] = np.clip(height + step * viewer.wheel, self._drive_low[2],
                                self._drive_high[2])
        delta = (target - pos)[:self.action_dim]
        return np.clip(delta / (self._speed * self._dt), -1.0, 1.0)


def _yaw_quaternions(quaternions: np.ndarray, yaw: float) -> np.ndarray:
    """``q_yaw * q`` for unit quaternions ``(w, x, y, z)`` ``(E, 4)``: each rotation
    followed by a turn of ``yaw`` about the vertical."""
    hw, hz = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    w, x, y, z = (quaternions[:, k] for k in range(4))
    return np.stack([hw * w - hz * z, hw * x - hz * y, hw * y + hz * x, hw * z + hz * w], axis=1)

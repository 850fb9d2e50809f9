"""What the tabletop tasks share: an elastic body in a square arena with walls, a
kinematic rigid manipulator driven by a velocity command, the observation of the
body's surface, action checks, divergence handling and rendering. The task (goal
sampling, reward, termination) is the subclass's; :class:`TabletopEnv` is the 2D,
top-down scene (Push-v0, Shape-v0), and :mod:`~gradelastic_env.envs.tabletop3d`
overrides its hooks (the world, the manipulator, the surface points, the frame) for
the 3D scene on a table under gravity.

Data flow: scene keywords -> material (``scene_material``: SI values onto the model's)
-> mesh (``choose_mesh``) -> ``World`` -> this env; ``randomize`` draws at every reset
(:mod:`~gradelastic_env.envs.randomize`) go to the world through
:meth:`World.set_material` and :meth:`World.set_contact`.
Physics state and stepping live in :class:`gradelastic_env.sim.world.World`; this
module never touches the kernels.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from ..sim.checks import ParameterError
from ..sim.world import HalfPlane, Manipulator, Plasticity, SimulationDiverged, World
from .features import drive, fill_observations, nearest_gaps, weighted_means
from .randomize import MATERIAL_KEYS, check_ranges, corners, draw
from .scene import MeshChoice, SceneMaterial, choose_mesh, resolve_scene, scene_material

__all__ = ["TabletopEnv"]

WALL_FRICTION = 0.3

# Keywords every tabletop scene takes; a task adds its own.
COMMON_KEYWORDS = (
    "shape",
    "size",
    "body_diameter",
    "young_modulus",
    "poisson_ratio",
    "density",
    "stiffness",
    "volume_stiffness",
    "damping",
    "table_friction",
    "control_dt",
    "max_substeps",
    "manipulator_radius",
    "manipulator_speed",
    "manipulator_friction",
    "grade",
    "max_level",
    "element_budget",
    "arena_half_size",
    "randomize",
    "render_width",
    "render_height",
)


# Scene keywords that reach a settings object under another name: its field -> keyword.
MANIPULATOR_KEYWORDS = {"Manipulator.radius": "manipulator_radius",
                        "Manipulator.max_speed": "manipulator_speed",
                        "Manipulator.friction": "manipulator_friction"}
PLASTICITY_KEYWORDS = {"Plasticity.yield_strain": "plastic_yield",
                       "Plasticity.creep": "plastic_creep",
                       "Plasticity.cap": "plastic_cap"}


def _renamed(settings_class, keywords: dict[str, str], **fields):
    """``settings_class(**fields)``; its own check's error names the scene keyword."""
    try:
        return settings_class(**fields)
    except ParameterError as exc:
        raise exc.renamed(keywords.get(exc.name, exc.name)) from None


class TabletopEnv(gym.Env):
    """Base class of the GradElastic tabletop tasks (see PushEnv and ShapeEnv)."""

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    scene_name = ""
    scene_keywords: tuple[str, ...] = COMMON_KEYWORDS
    task_keywords: tuple[str, ...] = ()
    plastic = False
    dim = 2  # of the body
    action_dim = 2  # the manipulator's velocity command
    # what the randomize keyword may draw (envs.randomize)
    randomize_keys = ("young_modulus", "poisson_ratio", "density", "table_friction",
                      "manipulator_friction", "manipulator_radius")
    # the contact values of a draw: World.set_contact's keywords
    contact_keys = ("table_friction", "floor_friction", "manipulator_friction",
                    "manipulator_radius")

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        cfg = resolve_scene(self.scene_name, self.scene_keywords + self.task_keywords, kwargs,
                            caller=f"{type(self).__name__}.__init__()")
        self.config = cfg
        # the body's material (SI, or the model's own values: scene_material), and what
        # randomize draws at every reset (envs.randomize)
        self.material: SceneMaterial = scene_material(cfg, set(kwargs), self.dim)
        self._base_material = self.material
        self._ranges = check_ranges(cfg["randomize"], self.randomize_keys)
        if self.material.raw:
            for key in ("young_modulus", "poisson_ratio"):
                if key in self._ranges:
                    raise ValueError(
                        f"randomize[{key!r}] draws an SI material, but stiffness or "
                        "volume_stiffness give the model's own values: draw them from "
                        "young_modulus and poisson_ratio instead (or drop the key)")
        self._drawn: dict[str, float] = {}
        manipulator = _renamed(Manipulator, MANIPULATOR_KEYWORDS, radius=cfg["manipulator_radius"],
                               position=(0.0,) * self.dim, max_speed=cfg["manipulator_speed"],
                               friction=cfg["manipulator_friction"],
                               **self._manipulator_fields())
        plasticity = None
        if self.plastic:
            plasticity = _renamed(Plasticity, PLASTICITY_KEYWORDS, yield_strain=cfg["plastic_yield"],
                                  creep=cfg["plastic_creep"], cap=cfg["plastic_cap"])
        half = cfg["arena_half_size"]
        radii = [("manipulator_radius", cfg["manipulator_radius"])]
        if "manipulator_radius" in self._ranges:
            radii.append(("randomize['manipulator_radius']",
                          self._ranges["manipulator_radius"][1]))
        for name, radius in radii:
            if cfg["body_diameter"] + 4 * radius >= 2 * half:
                raise ValueError(
                    f"body_diameter + 4 * {name} must be smaller than the arena "
                    f"(2 * arena_half_size = {2 * half}), got body_diameter="
                    f"{cfg['body_diameter']}, {name}={radius}")
        self.mesh_choice: MeshChoice = choose_mesh(
            cfg["shape"],
            cfg["size"],
            cfg["grade"],
            cfg["max_level"],
            cfg["element_budget"],
            dim=self.dim,
            body_diameter=cfg["body_diameter"],
            density=self.material.density,
            stiffness=self.material.stiffness,
        )
        mesh = self.mesh_choice.mesh
        self.mesh = mesh
        # The body's rest shape, centred on its centre of mass at the origin.
        mass = np.asarray(mesh.vertex_mass)
        self._rest = mesh.rest_positions - (mass @ mesh.rest_positions) / mass.sum()
        self._mass_fraction = mass / mass.sum()
        self._radius = cfg["manipulator_radius"]
        self._speed = cfg["manipulator_speed"]
        self._half = half
        self._arena_limit = half - cfg["manipulator_radius"]  # the circle's centre stays within
        self._dt = cfg["control_dt"]
        self.world = self._build_world(cfg, mesh, manipulator, plasticity)
        self._check_stiffest_draw()
        # the sub-steps the stability bound asks for; a step of a fast body takes more
        # (info["substeps"] is the last step's own count)
        self.substeps, self.substep_dt = self.world.substeps_for(self._dt)
        self._last_substeps = self.substeps
        self._surface = self._surface_points()
        # the box the manipulator's centre is driven within (drive clamps to it)
        self._drive_low, self._drive_high = self._drive_box()
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / self._dt)))}

        d = self.dim
        n_obs = d * len(self._surface) + 4 * d + self._goal_size()
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(n_obs,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32)
        self._obs = np.zeros(n_obs, dtype=np.float32)
        self._contact_force = np.zeros(d)
        self._diverged = False
        self._renderer = None
        self._viewer = None

    # --- the scene (the 3D tabletop overrides these) ----------------------------------

    def _manipulator_fields(self) -> dict:
        """Further :class:`Manipulator` fields of the scene (2D: a circle, the default)."""
        return {}

    def _build_world(self, cfg: dict, mesh, manipulator: Manipulator,
                     plasticity: Plasticity | None) -> World:
        """The top-down world: table friction under the body, four walls round the arena."""
        half = self._half
        walls = [
            HalfPlane((1.0, 0.0), -half, WALL_FRICTION),
            HalfPlane((-1.0, 0.0), -half, WALL_FRICTION),
            HalfPlane((0.0, 1.0), -half, WALL_FRICTION),
            HalfPlane((0.0, -1.0), -half, WALL_FRICTION),
        ]
        return World(
            mesh,
            walls=walls,
            table_friction=cfg["table_friction"],
            damping=cfg["damping"],
            volume_stiffness=self.material.volume_stiffness,
            plasticity=plasticity,
            control_dt=self._dt,
            manipulator=manipulator,
            max_substeps=cfg["max_substeps"],
        )

    def _check_stiffest_draw(self) -> None:
        """Refuse ``randomize`` ranges of which a corner (the low or high end of each
        of the material's and the radius' ranges) needs more than ``max_substeps``
        sub-steps per env step: it would fail at some reset, not here."""
        keys = MATERIAL_KEYS + ("manipulator_radius",)
        if not any(k in self._ranges for k in keys):
            return
        for corner in corners(self._ranges, keys):
            m = self._base_material.drawn(self.dim, corner.get("young_modulus"),
                                          corner.get("poisson_ratio"), corner.get("density"))
            try:
                self.world.substeps_with(density=m.density, stiffness=m.stiffness,
                                         volume_stiffness=m.volume_stiffness,
                                         manipulator_radius=corner.get("manipulator_radius"))
            except ValueError as exc:
                where = ", ".join(f"{k}={v:g}" for k, v in corner.items())
                raise ValueError(f"randomize reaches {where}, where {exc}") from None

    def _apply_draw(self, values: dict[str, float]) -> None:
        """Set a reset's drawn values (:mod:`~gradelastic_env.envs.randomize`) on the
        world and the env: the material, the friction, the manipulator's radius."""
        if any(k in values for k in MATERIAL_KEYS):
            self.material = self._base_material.drawn(
                self.dim, values.get("young_modulus"), values.get("poisson_ratio"),
                values.get("density"))
            self.world.set_material(density=self.material.density,
                                    stiffness=self.material.stiffness,
                                    volume_stiffness=self.material.volume_stiffness)
        contact = {k: values[k] for k in self.contact_keys if k in values}
        if contact:
            self.world.set_contact(**contact)
        if "manipulator_radius" in values:
            self._radius = values["manipulator_radius"]
            self._arena_limit = self._half - self._radius
            self._drive_low, self._drive_high = self._drive_box()
        self.substeps, self.substep_dt = self.world.substeps_for(self._dt)

    def _surface_points(self) -> np.ndarray:
        """The surface vertices the observation lists: every one, in loop order (outer
        loops counter-clockwise, holes clockwise)."""
        self._loops = self.mesh.surface_loops()
        return np.concatenate(self._loops)

    def _drive_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)``: where the manipulator's centre may be driven (the arena less
        its radius)."""
        limit = np.full(self.action_dim, self._arena_limit)
        return -limit, limit

    # Coordinates of the manipulator's gap to the surface (the circle's plane; a
    # vertical cylinder's horizontal plane; all three for a sphere).
    gap_axes = 2

    # --- for subclasses --------------------------------------------------------------

    def _goal_size(self) -> int:
        raise NotImplementedError

    def _goal_observation(self) -> np.ndarray:
        raise NotImplementedError

    def _sample_task(self) -> None:
        raise NotImplementedError

    def _task_step(self) -> tuple[float, bool, dict]:
        """``(reward, success, reward terms)`` after a control step."""
        raise NotImplementedError

    def _render_goal(self) -> dict:
        return {}

    # --- shared pieces ---------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        return self.world.positions

    def body_centre(self) -> np.ndarray:
        """Centre of mass of the body."""
        return weighted_means(self._mass_fraction, self.world.positions[None])[0]

    def surface_positions(self) -> np.ndarray:
        return self.world.positions[self._surface]

    def manipulator_gap(self) -> float:
        """Distance from the circle's rim to the nearest surface vertex (0 in contact)."""
        return float(nearest_gaps(self.world.positions[None], self._surface,
                                  self.world.manipulator_position[None],
                                  np.full(1, self._radius), self.gap_axes)[0])

    def _place(self, body_centre: np.ndarray, manipulator: np.ndarray) -> None:
        self.world.reset()
        self.world.set_positions(self._rest + body_centre)
        self.world.manipulator_position = manipulator
        self.world.manipulator_velocity = np.zeros(self.dim)

    def _sample_manipulator_start(self, body_centre: np.ndarray) -> np.ndarray:
        """A point in the arena clear of the body by at least one radius."""
        half = self._half - self._radius
        clearance = self._radius * 2 + np.linalg.norm(self._rest, axis=1).max()
        for _ in range(1000):
            p = self.np_random.uniform(-half, half, size=2)
            if np.linalg.norm(p - body_centre) > clearance:
                return p
        raise RuntimeError("could not place the manipulator clear of the body")

    def _observe(self) -> np.ndarray:
        w = self.world
        fill_observations(self._obs[None], w.positions[None], w.velocities[None],
                          w.manipulator_position[None], w.manipulator_velocity[None],
                          self._surface, self._mass_fraction, self._half, self._speed,
                          self._goal_observation()[None])
        return self._obs.copy()

    def _check_action(self, action) -> np.ndarray:
        k = self.action_dim
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be an array of shape ({k},), got {action!r}") from None
        if a.shape != (k,):
            raise ValueError(f"action must have shape ({k},), got shape {a.shape}")
        if not all(math.isfinite(value) for value in a):
            raise ValueError(f"action must be finite (no NaN or inf), got {a.tolist()}")
        return np.clip(a, -1.0, 1.0)

    def _base_info(self) -> dict:
        return {
            "elements": self.mesh.n_elements,
            "vertices": self.mesh.n_vertices,
            "substeps": self._last_substeps,
            "contact_force": self._contact_force.copy(),
            "diverged": self._diverged,
            **self._drawn,
        }

    # --- Gymnasium API ---------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._ranges:
            self._drawn = draw(self._ranges, self.np_random)
            self._apply_draw(self._drawn)
        self._contact_force[:] = 0.0
        self._diverged = False
        self._last_substeps = self.substeps
        self._sample_task()
        info = {**self._base_info(), **self._reset_info()}
        if self.render_mode == "human":
            self.render()
        return self._observe(), info

    def _reset_info(self) -> dict:
        return {}

    def step(self, action):
        a = self._check_action(action)
        self.world.manipulator_velocity = drive(self.world.manipulator_position[None], a[None],
                                                self._speed, self._dt, self._drive_low,
                                                self._drive_high)[0]
        truncated = False
        try:
            result = self.world.step(self._dt)
            self._contact_force[:] = result.contact_force
            self._last_substeps = result.substeps
        except SimulationDiverged:
            # The world rolled back to the last good state: end the episode there.
            self._diverged = True
            self._contact_force[:] = 0.0
            truncated = True
        reward, success, terms = self._task_step()
        if self._diverged:
            reward = 0.0
        terminated = bool(success) and not self._diverged
        info = {**self._base_info(), **terms, "is_success": bool(success)}
        if self.render_mode == "human":
            self.render()
        return self._observe(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or "
                "'human' to gymnasium.make"
            )
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            from .viewer import Viewer

            self._viewer = Viewer(frame.shape[1], frame.shape[0], self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def _frame(self) -> np.ndarray:
        if self._renderer is None:
            from .render import FrameRenderer

            h = self._half
            self._renderer = FrameRenderer(
                self.mesh, (-h, h, -h, h), self.config["render_width"], self.config["render_height"]
            )
        text = f"{self.mesh.n_elements} elements  {self.substeps} sub-steps"
        return self._renderer.draw(
            self.world.positions,
            self.world.manipulator_position,
            self._radius,
            text=text,
            **self._render_goal(),
        )

    def mouse_action(self, viewer) -> np.ndarray:
        """The action that heads for the mouse in ``viewer`` (``gradelastic play``) at up
        to full speed: the paper's Figure 7."""
        target = self._renderer.to_world(viewer.mouse())
        delta = target - self.world.manipulator_position
        return np.clip(delta / (self._speed * self._dt), -1.0, 1.0)

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def _copy_for(self, world: World) -> TabletopEnv:
        """This env over ``world`` (a copy of its world in a
        :class:`~gradelastic_env.sim.batch.WorldBatch`): the mesh and settings shared,
        everything else its own, not yet reset (its generator unseeded, as a new env's)."""
        memo = {id(self.world): world, id(self.mesh): self.mesh,
                id(self.mesh_choice): self.mesh_choice, id(self._renderer): None,
                id(self._viewer): None}
        env = copy.deepcopy(self, memo)
        env._np_random = None
        env._np_random_seed = None
        return env

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_viewer"] = None  # a window does not pickle; it reopens on render
        return state

    def __repr__(self) -> str:
        return (
            f"<{type(self).__name__} mesh({self.mesh_choice.describe()}), "
            f"vertices={self.mesh.n_vertices}, substeps={self.substeps}>"
        )

    __str__ = __repr__

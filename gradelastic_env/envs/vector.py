"""The native vector envs: N copies of a tabletop task stepped by one kernel call.

``gymnasium.make_vec("GradElastic/Push-v0", num_envs=N)`` gives a
:class:`PushVectorEnv` (the ids' ``vector_entry_point``): the copies' worlds are one
:class:`~gradelastic_env.sim.batch.WorldBatch`, advanced together and spread over
the threads; observations, rewards and infos are computed for all copies at once
with the same batch-first functions the single env uses
(:mod:`~gradelastic_env.envs.features`), so copy ``i`` of a vector env seeded with
``seed`` gives the same bits as a single env reset with ``seed + i``. What is rare
or per episode (resets, task sampling, rendering, Shape's raster IoU) runs on the
copies themselves: each copy is a full single env (``envs[i]``, unwrapped) whose
world is the batch's copy ``i``. The copies are reset, rendered and read through,
never stepped: what a step records (its info, Push's last distance) is the vector
env's.

Autoreset as Gymnasium's own vector envs (``autoreset_mode=`` keyword; Gymnasium's
``vector_kwargs`` are not passed to a vector entry point):

- ``NEXT_STEP`` (default): a copy that ended is reset by the next ``step``, which
  ignores its action and returns its first observation, reward 0, not done.
- ``SAME_STEP``: it is reset in the step that ends it; ``info["final_obs"]`` and
  ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``) hold the last step's.
- ``DISABLED``: nothing is reset until ``reset(options={"reset_mask": mask})``;
  stepping a copy that ended first raises ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..sim.batch import WorldBatch
from ..sim.checks import ParameterError, integer
from ..sim.stepping import cap_speeds
from .base import TabletopEnv
from .features import drive, fill_observations, nearest_gaps, weighted_means
from .push import PushEnv, goal_distances
from .push3d import Push3DEnv
from .shape import ShapeEnv
from .shape3d import Shape3DEnv

__all__ = ["TabletopVectorEnv", "PushVectorEnv", "ShapeVectorEnv", "Push3DVectorEnv",
           "Shape3DVectorEnv"]


class TabletopVectorEnv(VectorEnv):
    """``num_envs`` copies of ``env_class`` (a :class:`TabletopEnv`) with the scene
    keywords ``kwargs``; see the module for autoreset. ``max_episode_steps``
    truncates an episode as Gymnasium's ``TimeLimit`` does (``None``: never)."""

    env_class: type[TabletopEnv] = TabletopEnv

    def __init__(self, num_envs: int = 1, *, autoreset_mode=AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = 200, render_mode: str | None = None,
                 **kwargs: Any):
        self.num_envs = integer("num_envs", num_envs, 1)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        if max_episode_steps is not None:
            max_episode_steps = integer("max_episode_steps", max_episode_steps, 1)
        self.max_episode_steps = max_episode_steps
        if render_mode not in (None, "rgb_array"):
            raise ParameterError("render_mode", "None or 'rgb_array' (one frame per copy)",
                                 render_mode)
        template = self.env_class(render_mode=render_mode, **kwargs)
        self.batch = WorldBatch(template.world, self.num_envs)
        self.envs = [template._copy_for(w) for w in self.batch.worlds]
        self.render_mode = render_mode
        self.metadata = {**template.metadata, "render_modes": ["rgb_array"],
                         "autoreset_mode": self.autoreset_mode}
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        e = self.envs[0]
        self._surface, self._mass_fraction = e._surface, e._mass_fraction
        self._half, self._speed, self._dt = e._half, e._speed, e._dt
        self._gap_axes = e.gap_axes
        self._action_dim = e.action_dim
        self._max_speed = float(template.world.manipulator.max_speed)
        n = self.num_envs
        self._obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)
        self._substeps = np.full(n, e.substeps, dtype=np.int64)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._ended = np.zeros(n, dtype=np.bool_)  # terminated or truncated in the last step
        self._mesh_counts = {"elements": e.mesh.n_elements, "vertices": e.mesh.n_vertices}
        # per copy, set at its reset (randomize may draw each copy's own): the
        # manipulator's radius and drive box, and the drawn values (its info)
        self._radii = np.full(n, e._radius)
        self._drive_low = np.tile(e._drive_low, (n, 1))
        self._drive_high = np.tile(e._drive_high, (n, 1))
        self._drawn_keys = tuple(e._ranges)
        self._drawn = np.zeros((n, len(self._drawn_keys)))

    # --- for subclasses ------------------------------------------------------------------

    def _goal_observations(self) -> np.ndarray:
        """``(N, g)``: each copy's goal features (default: from the copies)."""
        return np.stack([e._goal_observation() for e in self.envs])

    def _task_steps(self, stepped: np.ndarray, centres: np.ndarray):
        """``(reward, success, terms)`` of the copies that ``stepped`` (arrays over all
        copies; default: each copy's own ``_task_step``)."""
        n = self.num_envs
        reward, success, terms = np.zeros(n), np.zeros(n, dtype=np.bool_), {}
        for c in np.flatnonzero(stepped):
            r, ok, t = self.envs[c]._task_step()
            reward[c], success[c] = r, ok
            for key, value in t.items():
                if key not in terms:
                    terms[key] = np.zeros(n, dtype=type(value))
                terms[key][c] = value
        return reward, success, terms

    def _after_reset(self, c: int) -> None:
        """Copy ``c`` was reset (a subclass gathers its task state)."""

    # --- Gymnasium API -------------------------------------------------------------------

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        """Reset every copy (or those of ``options["reset_mask"]``); ``seed``: ``None``,
        an int (copy ``i`` gets ``seed + i``) or one per copy, as SyncVectorEnv."""
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be None, an int or a list of num_envs={n} seeds, "
                                 f"got a list of {len(seeds)}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},), "
                             f"got {mask!r}")
        elif not mask.any():
            raise ValueError("options['reset_mask'] must select at least one copy")
        infos: dict[str, Any] = {}
        for c in np.flatnonzero(mask):
            infos = self._reset_copy(int(c), infos, seed=seeds[c], options=options or None)
        return self._obs.copy(), infos

    def _reset_copy(self, c: int, infos: dict, **kwargs) -> dict:
        e = self.envs[c]
        self._obs[c], info = e.reset(**kwargs)
        self._substeps[c] = e._last_substeps
        self._radii[c] = e._radius
        self._drive_low[c], self._drive_high[c] = e._drive_low, e._drive_high
        for j, key in enumerate(self._drawn_keys):
            self._drawn[c, j] = e._drawn[key]
        self._elapsed[c] = 0
        self._ended[c] = False
        self._after_reset(c)
        return self._add_info(infos, info, c)

    def step(self, actions):
        n = self.num_envs
        actions = self._check_actions(actions)
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(
                f"copies {np.flatnonzero(self._ended).tolist()} ended and autoreset_mode is "
                "DISABLED: reset them with reset(options={'reset_mask': mask}) first")
        resetting = self._ended.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(n, bool)
        stepping = ~resetting
        batch = self.batch
        mvel = drive(batch.manipulator_positions, actions, self._speed, self._dt,
                     self._drive_low, self._drive_high)
        cap_speeds(mvel, self._max_speed)
        batch.manipulator_velocities[stepping] = mvel[stepping]
        result = batch.step(self._dt, active=stepping)
        diverged = result.diverged
        self._substeps[stepping & ~diverged] = result.substeps[stepping & ~diverged]
        contact_force = np.where(diverged[:, None], 0.0, result.contact_force)
        x, v = batch.positions, batch.velocities
        centres = fill_observations(self._obs, x, v, batch.manipulator_positions,
                                    batch.manipulator_velocities, self._surface,
                                    self._mass_fraction, self._half, self._speed,
                                    self._goal_observations())
        reward, success, terms = self._task_steps(stepping, centres)
        reward = np.where(diverged, 0.0, reward)
        terminated = success & ~diverged & stepping
        self._elapsed[stepping] += 1
        truncated = diverged & stepping
        if self.max_episode_steps is not None:
            truncated |= stepping & (self._elapsed >= self.max_episode_steps)
        infos = {
            "elements": np.full(n, self._mesh_counts["elements"]),
            "vertices": np.full(n, self._mesh_counts["vertices"]),
            "substeps": self._substeps.copy(),
            "contact_force": contact_force,
            "diverged": diverged.copy(),
            **{key: self._drawn[:, j].copy() for j, key in enumerate(self._drawn_keys)},
            **terms,
            "is_success": success.copy(),
        }
        any_reset = resetting.any()
        for key in list(infos):
            if any_reset:
                infos[key][resetting] = 0  # as Gymnasium's: a copy without the key holds 0
            infos["_" + key] = stepping.copy()
        ended = terminated | truncated
        obs = self._obs
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(n, None, dtype=object)
            final_info: dict[str, Any] = {}
            for c in np.flatnonzero(ended):
                final_obs[c] = obs[c].copy()
                final_info = self._add_info(final_info, _copy_info(infos, c), c)
            for c in np.flatnonzero(ended):
                self._clear_info(infos, c)
                infos = self._reset_copy(int(c), infos)
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = final_info, ended.copy()
            self._ended[:] = False
        else:
            self._ended[:] = ended
        if any_reset:
            for c in np.flatnonzero(resetting):
                infos = self._reset_copy(int(c), infos)
            reward[resetting] = 0.0
        if any_reset or ended.any():
            # as Gymnasium's own vector envs: a key that no copy has is absent
            infos = {key: value for key, value in infos.items()
                     if infos["_" + key.lstrip("_")].any()}
        return obs.copy(), reward, terminated, truncated, infos

    @staticmethod
    def _clear_info(infos: dict, c: int) -> None:
        """Copy ``c`` holds no key (0 and mask False), as before its reset info."""
        for value in infos.values():
            value[c] = 0

    def _check_actions(self, actions) -> np.ndarray:
        n, k = self.num_envs, self._action_dim
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be an array of shape ({n}, {k}), got {actions!r}") from None
        if a.shape != (n, k):
            raise ValueError(f"actions must have shape ({n}, {k}), got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions must be finite (no NaN or inf); copies {bad} are not")
        return np.clip(a, -1.0, 1.0)

    def render(self):
        """One frame per copy (``render_mode="rgb_array"``), as SyncVectorEnv."""
        if self.render_mode is None:
            return None
        return tuple(e.render() for e in self.envs)

    def get_attr(self, name: str) -> tuple:
        """``getattr`` of every copy (the unwrapped single envs)."""
        return tuple(getattr(e, name) for e in self.envs)

    def set_attr(self, name: str, values) -> None:
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"values must have num_envs={self.num_envs} items, got {len(values)}")
        for e, value in zip(self.envs, values):
            setattr(e, name, value)

    def call(self, name: str, *args, **kwargs) -> tuple:
        """Call ``name`` on every copy (or read it, if not callable), as SyncVectorEnv."""
        out = []
        for e in self.envs:
            attr = getattr(e, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return tuple(out)

    def close_extras(self, **kwargs) -> None:
        for e in self.envs:
            e.close()

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} num_envs={self.num_envs} "
                f"autoreset_mode={self.autoreset_mode.name} {self.envs[0]!r}>")


def _autoreset_mode(value) -> AutoresetMode:
    """An AutoresetMode, its value (``"SameStep"``) or its name (``"SAME_STEP"``)."""
    if isinstance(value, AutoresetMode):
        return value
    for mode in AutoresetMode:
        if value in (mode.value, mode.name):
            return mode
    raise ParameterError("autoreset_mode", "an AutoresetMode ("
                         + ", ".join(f"{m.name} or {m.value!r}" for m in AutoresetMode) + ")",
                         value)


def _copy_info(infos: dict, c: int) -> dict:
    """Copy ``c``'s entries of a vector info dict, as the single env's info."""
    out = {}
    for key, value in infos.items():
        if not key.startswith("_") and infos["_" + key][c]:
            item = value[c]  # a NumPy scalar back to the Python one the single env gives
            out[key] = item.copy() if isinstance(item, np.ndarray) else item.item()
    return out


class PushVectorEnv(TabletopVectorEnv):
    """``GradElastic/Push-v0``, ``num_envs`` copies stepped together (see
    :class:`~gradelastic_env.envs.push.PushEnv` for the task and its keywords and
    the module for autoreset)."""

    env_class = PushEnv

    def __init__(self, num_envs: int = 1, **kwargs: Any):
        super().__init__(num_envs, **kwargs)
        self._goals = np.zeros((self.num_envs, self.envs[0]._goal_size()))
        self._distances = np.zeros(self.num_envs)
        self._tolerance = self.envs[0].config["goal_tolerance"]

    def _after_reset(self, c: int) -> None:
        self._goals[c] = self.envs[c].goal
        self._distances[c] = self.envs[c]._distance

    def _goal_observations(self) -> np.ndarray:
        return self._goals / self._half

    def _task_steps(self, stepped, centres):
        batch = self.batch
        distance = goal_distances(centres, self._goals)
        gaps = nearest_gaps(batch.positions, self._surface, batch.manipulator_positions,
                            self._radii, self._gap_axes)
        reward, success, terms = PushEnv.task_terms(distance, self._distances, gaps, self._half,
                                                    self._tolerance)
        self._distances[stepped] = distance[stepped]
        return reward, success, terms


class ShapeVectorEnv(TabletopVectorEnv):
    """``GradElastic/Shape-v0``, ``num_envs`` copies stepped together (see
    :class:`~gradelastic_env.envs.shape.ShapeEnv`; its raster IoU is computed per
    copy)."""

    env_class = ShapeEnv

    _targets = None  # (N, 32, 2): each copy's target outline, gathered at its reset

    def _after_reset(self, c: int) -> None:
        points = self.envs[c]._target_points
        if self._targets is None:
            self._targets = np.zeros((self.num_envs, *points.shape))
        self._targets[c] = points

    def _goal_observations(self) -> np.ndarray:
        # the target outline placed on each body's centre, as ShapeEnv._goal_observation
        centres = weighted_means(self._mass_fraction, self.batch.positions)
        return ((self._targets + centres[:, None, :]) / self._half).reshape(self.num_envs, -1)


class Push3DVectorEnv(PushVectorEnv):
    """``GradElastic/Push3D-v0``, ``num_envs`` copies stepped together (see
    :class:`~gradelastic_env.envs.push3d.Push3DEnv` and the module for autoreset)."""

    env_class = Push3DEnv


class Shape3DVectorEnv(TabletopVectorEnv):
    """``GradElastic/Shape3D-v0``, ``num_envs`` copies stepped together (see
    :class:`~gradelastic_env.envs.shape3d.Shape3DEnv`; its voxel IoU is computed per
    copy)."""

    env_class = Shape3DEnv

"""GradElastic/Push-v0: push an elastic body to a goal with a rigid circle."""

from __future__ import annotations

import numpy as np

from .base import TabletopEnv

__all__ = ["PushEnv", "goal_distances"]


def goal_distances(centres: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``|centre - goal|`` per copy in the table's plane (``(N, d)`` centres, ``(N, 2)``
    goals: a 3D body's height does not count), elementwise."""
    dx = centres[:, 0] - goals[:, 0]
    dy = centres[:, 1] - goals[:, 1]
    return np.sqrt(dx * dx + dy * dy)


class PushEnv(TabletopEnv):
    """
    ## Description

    A soft elastic body lies on a table seen from above, inside a square arena with
    walls. A rigid circle, driven by a velocity command, pushes it; the task is to
    bring the body's centre of mass within ``goal_tolerance`` of a goal point that
    is drawn anew at every reset. The body is simulated with the elastic element
    model of Miyazaki et al. on a gradational resolution mesh (small elements on
    the surface, large inside), stepped with as many stable sub-steps per control
    step as its stiffness needs; table friction stops it when it is not pushed.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the circle's velocity command ``(vx, vy)`` as a
    fraction of ``manipulator_speed``. Actions outside ``[-1, 1]`` are clipped; a
    NaN/inf action or one of another shape raises ``ValueError`` and changes
    nothing. The circle stops at the walls.

    ## Observation Space

    ``Box(-1, 1, (2 S + 10,), float32)``, positions divided by ``arena_half_size``
    and velocities by ``manipulator_speed``, with ``S`` the number of surface
    vertices of the scene's mesh (fixed per scene: ``env.unwrapped.mesh``):

    | Index            | Observation                                            |
    |------------------|--------------------------------------------------------|
    | 0 .. 2S-1        | surface vertices ``x0, y0, x1, y1, ...`` in loop order |
    | 2S, 2S+1         | circle centre                                          |
    | 2S+2, 2S+3       | circle velocity                                        |
    | 2S+4, 2S+5       | body centre of mass                                    |
    | 2S+6, 2S+7       | body centre-of-mass velocity                           |
    | 2S+8, 2S+9       | goal point                                             |

    ## Rewards

    The sum of three terms, each also in ``info``:

    - ``reward_progress``: ``10 x`` the decrease of the centre-to-goal distance
      this step (arena units);
    - ``reward_contact``: ``-0.5 x`` the gap between the circle's rim and the
      body's surface (arena units), zero while touching: it leads the circle to
      the body;
    - ``reward_success``: ``+10`` on the step that reaches the goal.

    ## Starting State

    The body at rest in its rest shape, its centre of mass uniformly within
    ``0.2`` of the arena centre; the goal uniformly in the arena at least
    ``0.3 x arena_half_size`` from the body and clear of the walls by the body's
    radius; the circle at rest, uniformly in the arena clear of the body.

    ## Episode End

    - Termination: the centre of mass is within ``goal_tolerance`` of the goal
      (``info["is_success"]``).
    - Truncation: ``max_episode_steps`` (200 at ``control_dt = 0.05``: 10 s), or a
      simulator divergence (``info["diverged"] = True``; the state is the last good
      one; never seen with the stability-derived sub-steps).

    ## Arguments

    ``gymnasium.make("GradElastic/Push-v0", **kwargs)``; defaults from
    ``gradelastic_env/envs/scenes/push.yaml`` (package data); an unknown keyword raises
    ``TypeError`` (Python's wording), a bad value ``ValueError`` naming the keyword and
    the allowed values:

    SI units throughout: metres, seconds, Pa, kg/m³. The body is a slab in plane
    strain, per metre of thickness (its density and forces per metre).

    - ``shape`` (``"ball"``): a primitive (``ball``, ``box``, ``ring``, ``lshape``,
      ``star``) or a ``.png`` / ``.npy`` mask path; ``size`` voxels across;
    - ``body_diameter``: the body's size [m] (the voxel grid's longest side);
    - ``young_modulus`` [Pa] (2100: a soft gel), ``poisson_ratio`` (in ``[0, 0.49]``;
      0: no volume energy, the fastest), ``density`` [kg/m³] (1050): the material,
      mapped onto the model by a measured calibration
      (:func:`gradelastic_env.sim.materials.model_parameters`; stiffer costs
      sub-steps, never stability: see the README's material table);
    - ``stiffness`` [Pa], ``volume_stiffness`` (``>= 0``): expert keywords, the
      model's own values (``null`` by default: those ``young_modulus`` and
      ``poisson_ratio`` map to), not to be given together with those two;
    - ``damping`` [1/s] of the non-rigid motion;
    - ``table_friction`` (deceleration ``mu g`` of the table [m/s²]), ``control_dt``;
    - ``manipulator_radius`` [m], ``manipulator_speed`` [m/s], ``manipulator_friction``;
    - ``grade``, ``max_level``: the gradational mesh; ``element_budget``: pick
      the most accurate mesh with at most that many elements instead;
    - ``arena_half_size`` [m], ``goal_tolerance`` [m], ``render_width``,
      ``render_height``;
    - ``randomize``: ranges ``{key: [low, high]}`` of ``young_modulus``,
      ``poisson_ratio``, ``density``, ``table_friction``, ``manipulator_friction``,
      ``manipulator_radius``, drawn uniformly at every reset from the env's generator
      (:mod:`gradelastic_env.envs.randomize`);
    - ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``.

    ``info`` holds ``elements``, ``vertices``, ``substeps``, ``contact_force``
    (force on the circle [N per metre]), ``diverged``, ``is_success``, ``distance``,
    the reward terms and, with ``randomize``, the drawn values under their keyword
    names: numbers and arrays only. The mesh and how it was chosen are in
    ``repr(env.unwrapped)`` and ``env.unwrapped.mesh_choice``; the episode's material
    in ``env.unwrapped.material``.

    ## Version History

    - v0: initial version. Since: ``poisson``, a goal blend that added energy, was
      replaced by ``volume_stiffness``, a volume energy; ``info["mesh"]``, a string,
      left ``info`` for ``repr``; ``max_substeps`` bounds the sub-steps of a step,
      which follow the body's speed (``info["substeps"]`` is the step's own);
      ``gymnasium.make_vec`` gives the native batch (``PushVectorEnv``, the same bits
      as a ``SyncVectorEnv`` of this env); SI materials (``young_modulus``,
      ``poisson_ratio``, ``density`` in kg/m³; the former ``stiffness`` 4 at
      ``density`` 1 is ``young_modulus`` 2100 at 1050, the same dynamics to
      rounding; ``stiffness`` and ``volume_stiffness`` became expert keywords) and
      ``randomize``.
    """

    scene_name = "push"
    task_keywords = ("goal_tolerance",)
    success_bonus = 10.0
    progress_weight = 10.0
    contact_weight = 0.5

    def _goal_size(self) -> int:
        return 2

    def _goal_observation(self) -> np.ndarray:
        return self.goal / self._half

    def _sample_task(self) -> None:
        rng = self.np_random
        body = rng.uniform(-0.2, 0.2, size=2) * self._half
        body_radius = float(np.linalg.norm(self._rest, axis=1).max())
        lim = self._half - body_radius - self._radius
        for _ in range(1000):
            goal = rng.uniform(-lim, lim, size=2)
            if np.linalg.norm(goal - body) >= 0.3 * self._half:
                break
        self.goal = goal
        self._place(body, self._sample_manipulator_start(body))
        self._distance = self._goal_distance()

    def _goal_distance(self) -> float:
        return float(goal_distances(self.body_centre()[None], self.goal[None])[0])

    def _reset_info(self) -> dict:
        return {"distance": self._distance, "is_success": False}

    def _task_step(self):
        distance = goal_distances(self.body_centre()[None], self.goal[None])
        gap = np.array([self.manipulator_gap()])
        reward, success, terms = self.task_terms(distance, np.array([self._distance]), gap,
                                                 self._half, self.config["goal_tolerance"])
        self._distance = float(distance[0])
        return float(reward[0]), bool(success[0]), {k: float(v[0]) for k, v in terms.items()}

    @classmethod
    def task_terms(cls, distance, previous, gap, half: float, tolerance: float):
        """``(reward, success, terms)`` per copy (arrays; the single env passes a batch
        of one) from the centre-to-goal ``distance`` now and ``previous``ly and the
        circle's ``gap`` to the surface."""
        progress = cls.progress_weight * (previous - distance) / half
        contact = -cls.contact_weight * gap / half
        success = distance <= tolerance
        bonus = np.where(success, cls.success_bonus, 0.0)
        terms = {
            "reward_progress": progress,
            "reward_contact": contact,
            "reward_success": bonus,
            "distance": distance,
        }
        return progress + contact + bonus, success, terms

    def _render_goal(self) -> dict:
        return {"goal": self.goal, "goal_radius": self.config["goal_tolerance"]}

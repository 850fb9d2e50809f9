"""GradElastic/Push3D-v0: push a soft 3D body across a table to a goal with a rigid
vertical cylinder."""

from __future__ import annotations

from .push import PushEnv
from .tabletop3d import Tabletop3DEnv

__all__ = ["Push3DEnv"]


class Push3DEnv(Tabletop3DEnv, PushEnv):
    """
    ## Description

    A soft elastic 3D body (a ball by default) rests on a table under gravity, with
    friction, inside a square arena with walls. A rigid vertical cylinder standing
    on the table (the circle of ``GradElastic/Push-v0`` seen from above), driven by a
    velocity command in the table's plane, pushes it; the task is to bring the
    body's centre of mass, seen from above, within ``goal_tolerance`` of a goal point
    on the table drawn anew at every reset. The body is simulated with the elastic
    element model on a gradational resolution mesh (small elements on the surface,
    large inside), with contact against every element face, self-contact, and as many
    stable sub-steps per control step as its stiffness and speed need.

    A ball rolls: the model has no rolling resistance of its own (its damping spares
    each element's rigid motion, so a rolling ball loses only what its contact patch
    dissipates), so ``drag`` (a linear drag on every vertex, the air and the rolling
    resistance in one number) stops a ball that is no longer pushed within about
    ``1 / drag`` seconds. ``drag=0`` lets it roll to the wall.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the cylinder's velocity command ``(vx, vy)`` as a
    fraction of ``manipulator_speed``. Actions outside ``[-1, 1]`` are clipped; a
    NaN/inf action or one of another shape raises ``ValueError`` and changes
    nothing. The cylinder stops at the walls.

    ## Observation Space

    ``Box(-1, 1, (3 S + 14,), float32)``, positions divided by ``arena_half_size``
    (the height too) and velocities by ``manipulator_speed``, with ``S`` the number of
    observed surface vertices (``surface_points``, picked once per mesh by
    farthest-point sampling over the rest surface, the same every episode;
    ``env.unwrapped._surface`` lists them):

    | Index            | Observation                                            |
    |------------------|--------------------------------------------------------|
    | 0 .. 3S-1        | surface vertices ``x0, y0, z0, x1, ...``               |
    | 3S .. 3S+2       | cylinder base centre (its ``z`` is 0: on the table)    |
    | 3S+3 .. 3S+5     | cylinder velocity                                      |
    | 3S+6 .. 3S+8     | body centre of mass                                    |
    | 3S+9 .. 3S+11    | body centre-of-mass velocity                           |
    | 3S+12, 3S+13     | goal point on the table ``(x, y)``                     |

    ## Rewards

    As in ``GradElastic/Push-v0``, with distances in the table's plane:
    ``reward_progress`` (``10 x`` the decrease of the centre-to-goal distance,
    arena units), ``reward_contact`` (``-0.5 x`` the gap between the cylinder and
    the nearest observed surface vertex, zero while touching) and
    ``reward_success`` (``+10`` on the step that reaches the goal), each in ``info``.

    ## Starting State

    The body at rest on the table as it settled under gravity at construction, its
    centre of mass uniformly within ``0.2`` of the arena centre; the goal uniformly
    in the arena at least ``0.3 x arena_half_size`` from the body and clear of the
    walls by the body's radius; the cylinder at rest, uniformly in the arena clear of
    the body.

    ## Episode End

    - Termination: the centre of mass is within ``goal_tolerance`` of the goal, seen
      from above (``info["is_success"]``).
    - Truncation: ``max_episode_steps`` (200 at ``control_dt = 0.05``: 10 s), or a
      simulator divergence (``info["diverged"] = True``; the state is the last good
      one).

    ## Arguments

    ``gymnasium.make("GradElastic/Push3D-v0", **kwargs)``; defaults from
    ``gradelastic_env/envs/scenes/push3d.yaml`` (package data); an unknown keyword
    raises ``TypeError``, a bad value ``ValueError`` naming the keyword:

    - ``shape`` (``"ball"``): a primitive (``ball``, ``box``, ...) or a ``.npy``
      volume path; ``size`` voxels across; ``body_diameter`` its size [m];
    - ``young_modulus`` [Pa] (3500: a soft gel), ``poisson_ratio`` (0), ``density``
      [kg/m³] (1050), ``stiffness``, ``volume_stiffness``, ``damping``: the
      material, as in Push-v0;
    - ``gravity`` (its magnitude, ``>= 0``, pointing down ``-z``), ``floor_friction``
      (Coulomb μ of the table), ``drag`` (linear drag rate [1/s] on every vertex);
    - ``control_dt``, ``max_substeps``;
    - ``manipulator_radius``, ``manipulator_speed``, ``manipulator_friction``: the
      cylinder;
    - ``grade``, ``max_level``, ``element_budget``: the mesh, as in Push-v0;
    - ``surface_points``: how many surface vertices the observation holds (``null``:
      every one);
    - ``arena_half_size``, ``goal_tolerance``;
    - ``randomize``: as in Push-v0, with ``floor_friction`` in place of
      ``table_friction``; a reset that draws a material or a floor friction lets
      the body settle on the table again (3 s simulated: ~0.1 s of wall time);
    - ``render_width``, ``render_height``, ``camera`` (see
      :class:`~gradelastic_env.envs.render3d.Camera`): the frames;
    - ``render_mode``: ``None``, ``"rgb_array"``, ``"depth_array"`` or ``"human"``.

    ``info`` holds ``elements``, ``vertices``, ``substeps``, ``contact_force`` (the
    force on the cylinder [N], 3 components), ``diverged``, ``is_success``,
    ``distance``, the reward terms and the ``randomize`` draws.

    ## Version History

    - v0: initial version. Since: SI materials (the former ``stiffness`` 10 at
      ``density`` 1 is ``young_modulus`` 3500 at 1050) and ``randomize``.
    """

    scene_name = "push3d"
    manipulator_shape = "cylinder"
    action_dim = 2

    def _render_goal(self) -> dict:
        return {"goal_point": self.goal, "goal_radius": self.config["goal_tolerance"]}

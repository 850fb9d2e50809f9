"""What a world hands out and takes back: its evolving state, the result of one
control step, and the divergence error."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimulationDiverged", "WorldState", "StepResult"]


class SimulationDiverged(RuntimeError):
    """The simulation produced a non-finite value or an energy blow-up.

    The world has been rolled back to its state before the failed control step;
    ``substep`` is the sub-step at which it was detected and ``reason`` says what.
    """

    def __init__(self, message: str, substep: int = -1, reason: str = ""):
        super().__init__(message)
        self.substep = substep
        self.reason = reason


@dataclass
class WorldState:
    """Everything that evolves: enough to restore a world exactly.

    ``positions, velocities (V, d)``; ``rotations (E, 1)`` 2D angle θ or ``(E, 4)`` 3D
    quaternion ``(w, x, y, z)`` (the warm start); ``rest_offsets (nnz, d)`` (changed by
    plasticity); ``manipulator_position, manipulator_velocity (d,)``; ``time`` [s];
    ``tangled``: a body still relaxing with one shared rotation and without
    self-contact (see :attr:`World.tangled`), and ``tangled_bodies (B,)`` which of the
    mesh's connected bodies (``None``: every one when ``tangled``); ``touching``:
    whether the manipulator touched the body in the last step.
    """

    positions: np.ndarray
    velocities: np.ndarray
    rotations: np.ndarray
    rest_offsets: np.ndarray
    manipulator_position: np.ndarray
    manipulator_velocity: np.ndarray
    time: float
    tangled: bool = False
    touching: bool = False
    tangled_bodies: np.ndarray | None = None

    def copy(self) -> WorldState:
        return copy.deepcopy(self)


@dataclass
class StepResult:
    """What one control step did.

    ``substeps``: sub-steps run; ``dt``: their length [s]; ``time``: world time after
    the step; ``contact_force (d,)``: force on the manipulator averaged over the
    control step; ``contacts``: largest number of surface edges (triangles) in contact
    in a sub-step; ``energy``: elastic energy after the step; ``kinetic_energy``;
    ``potential_energy``: gravitational, relative to the origin;
    ``rotation_cap_hits``: 3D element rotation solves (one per element and sub-step)
    that hit the world's ``rotation_iterations`` cap before converging to
    ``ROTATION_TOL`` (0 in 2D, whose rotation is closed-form, and while tangled).
    """

    substeps: int
    dt: float
    time: float
    contact_force: np.ndarray
    contacts: int
    energy: float
    kinetic_energy: float
    potential_energy: float
    rotation_cap_hits: int = 0
    info: dict = field(default_factory=dict)

"""The world's settings objects; each checks itself when it is made.

A bad value raises :class:`~gradelastic_env.sim.checks.ParameterError` naming the
field as ``Class.field`` (``Manipulator.radius must be a positive finite number,
got 0.0``); a caller that knows the field under another name (a scene keyword such
as ``manipulator_radius``) re-raises it with :meth:`ParameterError.renamed`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import checks
from .checks import ParameterError

__all__ = ["HalfPlane", "Plasticity", "Manipulator", "MANIPULATOR_SHAPES", "half_planes"]

#: The manipulator's shapes (:attr:`Manipulator.shape`), in the order of the kernels'
#: shape flag (``MANIPULATOR_SHAPES.index(shape)``: 0 ball, 1 cylinder).
MANIPULATOR_SHAPES = ("ball", "cylinder")


@dataclass(frozen=True)
class HalfPlane:
    """The allowed side ``normal · x >= offset`` of a floor or wall, with Coulomb
    ``friction`` (μ >= 0). ``normal`` (2D or 3D, non-zero) is normalised by the
    world, and ``offset`` with it."""

    normal: Sequence[float]
    offset: float = 0.0
    friction: float = 0.5

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=np.float64) if _numeric(self.normal) else None
        if n is None or n.shape not in ((2,), (3,)) or not np.all(np.isfinite(n)) or not n.any():
            raise ParameterError("HalfPlane.normal", "a non-zero finite vector of length 2 or 3",
                                 self.normal)
        checks.finite("HalfPlane.offset", self.offset)
        checks.non_negative("HalfPlane.friction", self.friction)


@dataclass(frozen=True)
class Plasticity:
    """Plastic creep of the rest shape (DESIGN.md §2).

    An element whose strain ``sqrt(Σ|Rᵀp - q|² / Σ|q|²)`` exceeds ``yield_strain``
    moves its rest offsets toward ``Rᵀp`` at ``creep`` per second (scaled by how far
    past the yield it is), never further than ``cap`` (relative RMS change from the
    original rest shape), and keeps its rest area/volume. All three are finite and
    ``>= 0``; ``creep = 0`` or ``cap = 0`` keep the rest shape (an elastic body).
    """

    yield_strain: float = 0.05
    creep: float = 20.0
    cap: float = 0.6

    def __post_init__(self):
        checks.non_negative("Plasticity.yield_strain", self.yield_strain)
        checks.non_negative("Plasticity.creep", self.creep)
        checks.non_negative("Plasticity.cap", self.cap)


@dataclass(frozen=True)
class Manipulator:
    """A kinematic rigid circle (sphere in 3D) or vertical cylinder moved by the caller.

    ``position``: initial centre (length 2 or 3, the body's dimension); ``max_speed``
    (>= 0): the largest speed it may be given (the sub-step keeps its per-sub-step
    move below ``step_fraction · min(radius, voxel_size)``, ``step_fraction`` in
    ``(0, 1]``); ``friction``: Coulomb μ >= 0 against the body.

    ``shape``: ``"ball"`` (default: a circle in 2D, a sphere in 3D) or ``"cylinder"``
    (3D only; a world refuses it in 2D): a rigid vertical cylinder of ``radius``
    whose axis runs along the last coordinate (``z``, up) through ``position[:2]``,
    unbounded in height, so contact is in the horizontal plane (its normal is
    horizontal; ``position[2]`` and a vertical velocity do not change where it
    touches, though friction acts on the vertical sliding too). The paper's circle
    seen from above, for pushing a 3D body on a table.
    """

    radius: float
    position: Sequence[float]
    max_speed: float = 1.0
    friction: float = 0.5
    step_fraction: float = 0.25
    shape: str = "ball"

    def __post_init__(self):
        if not isinstance(self.shape, str) or self.shape not in MANIPULATOR_SHAPES:
            raise ParameterError("Manipulator.shape", "'ball' or 'cylinder'", self.shape)
        checks.positive("Manipulator.radius", self.radius)
        p = np.asarray(self.position, dtype=np.float64) if _numeric(self.position) else None
        if p is None or p.shape not in ((2,), (3,)) or not np.all(np.isfinite(p)):
            raise ParameterError("Manipulator.position", "a finite vector of length 2 or 3",
                                 self.position)
        checks.non_negative("Manipulator.max_speed", self.max_speed)
        checks.non_negative("Manipulator.friction", self.friction)
        checks.in_range("Manipulator.step_fraction", self.step_fraction, 0.0, 1.0, low_open=True)


def _numeric(value) -> bool:
    try:
        np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return True


def half_planes(dim: int, floor: float | None, floor_friction: float,
                walls: Sequence[HalfPlane]) -> tuple[tuple[HalfPlane, ...], np.ndarray,
                                                      np.ndarray, np.ndarray]:
    """The floor (``x[dim-1] >= floor``, unless ``None``) and the walls as the kernels'
    arrays: ``(planes, normals (P, dim) unit, offsets (P,), frictions (P,))``.
    Errors name ``floor``, ``floor_friction`` or ``walls[i]``."""
    planes: list[tuple[str, HalfPlane]] = []
    if floor is not None:
        up = np.zeros(dim)
        up[-1] = 1.0
        try:
            planes.append(("floor", HalfPlane(up, floor, floor_friction)))
        except ParameterError as exc:
            raise exc.renamed("floor" if exc.name == "HalfPlane.offset" else "floor_friction") from None
    if isinstance(walls, (HalfPlane, str)) or not isinstance(walls, Sequence):
        raise ParameterError("walls", "a sequence of HalfPlane", walls)
    for i, wall in enumerate(walls):
        if not isinstance(wall, HalfPlane):
            raise ParameterError(f"walls[{i}]", "a HalfPlane", wall)
        planes.append((f"walls[{i}]", wall))
    normals = np.zeros((len(planes), dim))
    offsets = np.zeros(len(planes))
    frictions = np.zeros(len(planes))
    for i, (name, plane) in enumerate(planes):
        n = np.asarray(plane.normal, dtype=np.float64)
        if n.shape != (dim,):
            raise ParameterError(f"{name}.normal", f"a non-zero finite vector of length {dim}",
                                 plane.normal)
        norm = float(np.linalg.norm(n))
        normals[i] = n / norm
        offsets[i] = float(plane.offset) / norm
        frictions[i] = float(plane.friction)
    return tuple(p for _, p in planes), normals, offsets, frictions

"""The simulated world: an elastic body, optional gravity, floor, walls, table friction
and a kinematic rigid manipulator, advanced by symplectic Euler (DESIGN.md §3, §5).

:class:`World` is plain Python orchestration: it checks the settings (without numba),
owns the state and the workspaces (allocated once), derives the sub-step from the
stability bound, and hands one whole control step to the fused kernel
:func:`_advance`, which loops over the sub-steps calling the kernels of
:mod:`gradelastic_env.sim.elastic` and :mod:`gradelastic_env.sim.contact`.

Sub-step (``dt``) of one control step of ``T`` seconds::

    ω² = max_i Σ_{e∋i} k_e / m_i            (upper bound of the stiffness spectrum)
    γ  = damping · max_i Σ_{e∋i} s_e / m_i + table_drag
                                            (upper bound of the damping rates; s_e is
                                             the element's damping weight mass_share,
                                             so the first term is just ``damping``
                                             when the masses are lumped from the
                                             density, but not when the mesh's masses
                                             were replaced, e.g. the paper's unit ones)
    dt_el = (-γ + sqrt(γ² + 4ω²)) / ω²      (symplectic Euler stable: (ωdt)² + 2γdt < 4;
                                             = 2/ω without damping)
    dt_max = min(safety_factor · dt_el,
                 step_fraction · min(radius, voxel_size) / max_speed)   (no tunnelling)
    substeps = ceil(T / dt_max), dt = T / substeps

Sub-step order: element forces (elastic + damping; plastic creep), per-vertex gather
and ``v += dt a; x += dt v`` with table friction and the half-planes, the surface's
self-contact (2D, :mod:`gradelastic_env.sim.self_contact`), then the manipulator moves by
``velocity · dt`` and its contact is resolved.

Divergence: every sub-step's elastic energy is checked (outside any fastmath code)
against a blow-up bound, and positions/velocities are checked for finiteness after the
control step. On failure the state from before the control step is restored and
:class:`SimulationDiverged` is raised.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import get_num_threads, njit, prange

from . import contact as _contact_module
from . import elastic as _elastic_module
from . import self_contact as _self_contact_module
from .contact import (
    circle_contact_sides,
    manipulator_substep_bound,
    sphere_contact,
    surface_triangles,
)
from .elastic import (
    element_energy,
    element_energy_range,
    element_range_2d,
    element_range_3d,
    min_volume_ratio,
    n_chunks,
    rest_determinants,
    rotation_gap,
    shared_rotation,
    state_summary,
    sum_energy,
    vertex_range_2d,
    vertex_range_3d,
)
from .mesh import Mesh
from .self_contact import (
    CONSTRAINT_PASSES,
    body_is_sound,
    gate_energies,
    opposite_entries,
    self_contact_sweep,
)

__all__ = [
    "World",
    "WorldState",
    "StepResult",
    "HalfPlane",
    "Plasticity",
    "Manipulator",
    "SimulationDiverged",
]


# Rotation extraction (3D): a sub-step iterates at most ``rotation_iterations`` times
# from its warm start and stops once the update angle is below ROTATION_TOL radians.
# A measured energy (end of a control step, elastic_energy()) refines the same warm
# start by the same iterations, so it costs one element pass, not a full convergence;
# its error is second order in the remaining angle.
ROTATION_TOL = 1e-10

# Self-contact (2D), in voxels: surface vertices keep SELF_CONTACT_THICKNESS from
# the surface edges they face; the candidate list holds the pairs within
# SELF_CONTACT_MARGIN and is renewed once the surface has moved (non-rigidly) by a
# quarter of the difference; pairs closer than SELF_CONTACT_EXCLUDE at rest never
# count. The thickness exceeds the manipulator's quarter voxel per sub-step.
SELF_CONTACT_THICKNESS = 0.3
SELF_CONTACT_MARGIN = 0.8
SELF_CONTACT_EXCLUDE = 0.5

# Tangled states (see elastic.shared_rotation): a state set from outside, or the
# state in which the manipulator lets go of the body, is tangled when an element's
# linear fit keeps less than TANGLED_VOLUME_FLOOR of its rest area (volume) or is
# inside out (2D with self-contact: or a fan triangle is below its floor). It then
# relaxes with one rotation shared by all elements, which cannot come to rest
# anywhere but at the rest shape, and is untangled once no element is below the
# floor and every element's own rotation is within TANGLED_ANGLE of the shared one:
# from there on each element fits its own again. A body that its surroundings hold
# deformed (gravity on a floor, a table's static friction) may never get there, so
# it is also untangled once it has come to rest: kinetic energy below
# TANGLED_SETTLED times its elastic energy (a free body relaxes with both falling
# together, far above that ratio); and before any step in which the manipulator
# may touch it (the shared rotation is no model of contact).
# SHARED_ROTATION_ITERATIONS bounds the shared rotation's warm-started iteration (3D:
# one 3x3 matrix, so converging it fully costs next to nothing).
TANGLED_VOLUME_FLOOR = 0.1
TANGLED_ANGLE = math.radians(10.0)
TANGLED_SETTLED = 1e-8
SHARED_ROTATION_ITERATIONS = 200


class SimulationDiverged(RuntimeError):
    """The simulation produced a non-finite value or an energy blow-up.

    The world has been rolled back to its state before the failed control step;
    ``substep`` is the sub-step at which it was detected and ``reason`` says what.
    """

    def __init__(self, message: str, substep: int = -1, reason: str = ""):
        super().__init__(message)
        self.substep = substep
        self.reason = reason


# ----------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------


def _positive(name: str, value, allow_zero: bool = False, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not ok or math.isnan(value) or (math.isinf(value) and not allow_inf):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return value


def _vector(name: str, value, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (dim,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite vector of length {dim}, got {value!r}")
    return arr.copy()


@dataclass(frozen=True)
class HalfPlane:
    """The allowed side ``normal · x >= offset`` of a floor or wall, with Coulomb
    ``friction`` (μ >= 0). ``normal`` is normalised by the world."""

    normal: Sequence[float]
    offset: float = 0.0
    friction: float = 0.5


@dataclass(frozen=True)
class Plasticity:
    """Plastic creep of the rest shape (DESIGN.md §2).

    An element whose strain ``sqrt(Σ|Rᵀp - q|² / Σ|q|²)`` exceeds ``yield_strain``
    moves its rest offsets toward ``Rᵀp`` at ``creep`` per second (scaled by how far
    past the yield it is), never further than ``cap`` (relative RMS change from the
    original rest shape), and keeps its rest area/volume.
    """

    yield_strain: float = 0.05
    creep: float = 20.0
    cap: float = 0.6


@dataclass(frozen=True)
class Manipulator:
    """A kinematic rigid circle (sphere in 3D) moved by the caller.

    ``position``: initial centre; ``max_speed``: the largest speed it may be given
    (the sub-step keeps its per-sub-step move below ``step_fraction ·
    min(radius, voxel_size)``); ``friction``: Coulomb μ against the body.
    """

    radius: float
    position: Sequence[float]
    max_speed: float = 1.0
    friction: float = 0.5
    step_fraction: float = 0.25


@dataclass
class WorldState:
    """Everything that evolves: enough to restore a world exactly.

    ``positions, velocities (V, d)``; ``rotations (E, 1)`` 2D angle θ or ``(E, 4)`` 3D
    quaternion ``(w, x, y, z)`` (the warm start); ``rest_offsets (nnz, d)`` (changed by
    plasticity); ``manipulator_position, manipulator_velocity (d,)``; ``time`` [s];
    ``tangled``: a body still relaxing with one shared rotation and without
    self-contact (see :attr:`World.tangled`); ``touching``: whether the manipulator
    touched the body in the last step.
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

    def copy(self) -> WorldState:
        return copy.deepcopy(self)


@dataclass
class StepResult:
    """What one control step did.

    ``substeps``: sub-steps run; ``dt``: their length [s]; ``time``: world time after
    the step; ``contact_force (d,)``: force on the manipulator averaged over the
    control step; ``contacts``: largest number of surface edges (triangles) in contact
    in a sub-step; ``energy``: elastic energy after the step; ``kinetic_energy``;
    ``potential_energy``: gravitational, relative to the origin.
    """

    substeps: int
    dt: float
    time: float
    contact_force: np.ndarray
    contacts: int
    energy: float
    kinetic_energy: float
    potential_energy: float
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------
# Kernels
# ----------------------------------------------------------------------------------


@njit(cache=True)
def _advance(n_sub, dt, x, v, inv_mass, offsets, verts, q, q0, k, mass_share, rest_det, rot,
             entry_force, elem_energy, vinc_offsets, vinc, damping, beta, plastic,
             yield_strain, creep_dt, cap, max_iter, tol, gravity, has_gravity, table_drag,
             table_friction, plane_normal, plane_offset, plane_friction, has_manip, center,
             mvel, radius, mfriction, surface, n_surface, near, force_step, force_sum, energy_limit,
             mass, rot_scratch, self_on, sc_gate, sc_pair_offsets, sc_pair_entries, rest,
             sc_edges, sc_verts, sc_order, sc_keys, sc_ref, sc_cand, sc_status, sc_thickness,
             sc_margin, sc_exclude):
    """Run ``n_sub`` sub-steps of length ``dt`` (serial); see :class:`World` for the arrays.

    Returns ``(done, energy, contacts, end_energy, finite, kinetic, potential, vmax)``:
    ``done < n_sub`` means the elastic energy at the start of sub-step ``done`` was
    non-finite or above ``energy_limit`` (the caller rolls back). After a complete
    step, ``end_energy`` is the elastic energy of the final state (as
    :func:`~gradelastic_env.sim.elastic.element_energy` with ``max_iter``, ``tol``;
    ``rot`` is not touched by it) and ``finite, kinetic, potential, vmax`` its
    :func:`~gradelastic_env.sim.elastic.state_summary`. ``force_sum (d,)`` accumulates
    the per-sub-step force on the manipulator (``force_step`` is its workspace);
    ``center (d,)`` is moved.

    Every pass is one call of a range kernel of :mod:`gradelastic_env.sim.elastic` over
    all elements (vertices): no per-item call.
    """
    two = x.shape[1] == 2
    n_el = offsets.shape[0] - 1
    n_v = x.shape[0]
    energy = 0.0
    contacts = 0
    # tangled: one shared rotation, neither the linear-fit blend nor plastic creep
    tangled = sc_status[3] != 0
    if tangled:
        beta = 0.0
        plastic = False
    for s in range(n_sub):
        if tangled:
            shared_rotation(x, offsets, verts, q, k, rot, SHARED_ROTATION_ITERATIONS, tol)
        if two:
            element_range_2d(0, n_el, x, v, offsets, verts, q, q0, k, mass_share, rest_det,
                             rot, entry_force, elem_energy, damping, beta, plastic,
                             yield_strain, creep_dt, cap, s == n_sub - 1, tangled)
        else:
            element_range_3d(0, n_el, x, v, offsets, verts, q, q0, k, mass_share, rest_det,
                             rot, entry_force, elem_energy, damping, beta, plastic,
                             yield_strain, creep_dt, cap, max_iter, tol, tangled)
        energy = sum_energy(elem_energy)
        if not energy <= energy_limit:  # NaN fails this comparison too
            return s, energy, contacts, energy, False, 0.0, 0.0, 0.0
        if two:
            vertex_range_2d(0, n_v, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity,
                            has_gravity, dt, table_drag, table_friction, plane_normal,
                            plane_offset, plane_friction)
        else:
            vertex_range_3d(0, n_v, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity,
                            has_gravity, dt, table_drag, table_friction, plane_normal,
                            plane_offset, plane_friction)
        contacts = max(contacts, _contacts(
            x, v, inv_mass, has_manip, surface, n_surface, near, center, mvel, radius, mfriction, dt,
            force_step, force_sum, self_on, offsets, verts, q, elem_energy, sc_gate,
            sc_pair_offsets, sc_pair_entries, rest, sc_edges, sc_verts, sc_order, sc_keys,
            sc_ref, sc_cand, sc_status, sc_thickness, sc_margin, sc_exclude))
    if tangled:
        shared_rotation(x, offsets, verts, q, k, rot, SHARED_ROTATION_ITERATIONS, tol)
    element_energy_range(0, n_el, x, offsets, verts, q, k, rot, rot_scratch, max_iter, tol,
                         elem_energy, tangled)
    end_energy = sum_energy(elem_energy)
    finite, kinetic, potential, vmax = state_summary(x, v, mass, gravity, has_gravity)
    return n_sub, energy, contacts, end_energy, finite, kinetic, potential, vmax


@njit(cache=True, parallel=True)
def _advance_parallel(n_sub, dt, x, v, inv_mass, offsets, verts, q, q0, k, mass_share,
                      rest_det, rot, entry_force, elem_energy, vinc_offsets, vinc, damping,
                      beta, plastic, yield_strain, creep_dt, cap, max_iter, tol, gravity,
                      has_gravity, table_drag, table_friction, plane_normal, plane_offset,
                      plane_friction, has_manip, center, mvel, radius, mfriction, surface,
                      n_surface, near, force_step, force_sum, energy_limit, mass, rot_scratch, self_on,
                      sc_gate, sc_pair_offsets, sc_pair_entries, rest,
                      sc_edges, sc_verts, sc_order, sc_keys, sc_ref, sc_cand, sc_status,
                      sc_thickness, sc_margin, sc_exclude, threads):
    """:func:`_advance` with the element and vertex passes split into one chunk per
    thread (``threads``, from ``numba.get_num_threads()``) in ``prange``.

    The ``prange`` loops are written here rather than by calling
    ``element_pass_parallel``: a cached function that calls another module's
    ``parallel=True`` function segfaults when loaded from the cache (numba issue
    #8578); the chunks call the same serial range kernels as :func:`_advance`.
    Race-free as in the elastic module: elements write only their own entries,
    vertices only their own rows; the energy is summed serially, so results equal
    the serial path's bit for bit.
    """
    two = x.shape[1] == 2
    n_el = offsets.shape[0] - 1
    n_v = x.shape[0]
    nc_el = n_chunks(n_el, threads)
    nc_v = n_chunks(n_v, threads)
    energy = 0.0
    contacts = 0
    tangled = sc_status[3] != 0
    if tangled:
        beta = 0.0
        plastic = False
    for s in range(n_sub):
        last = s == n_sub - 1
        if tangled:
            shared_rotation(x, offsets, verts, q, k, rot, SHARED_ROTATION_ITERATIONS, tol)
        for c in prange(nc_el):
            lo = n_el * c // nc_el
            hi = n_el * (c + 1) // nc_el
            if two:
                element_range_2d(lo, hi, x, v, offsets, verts, q, q0, k, mass_share,
                                 rest_det, rot, entry_force, elem_energy, damping, beta,
                                 plastic, yield_strain, creep_dt, cap, last, tangled)
            else:
                element_range_3d(lo, hi, x, v, offsets, verts, q, q0, k, mass_share,
                                 rest_det, rot, entry_force, elem_energy, damping, beta,
                                 plastic, yield_strain, creep_dt, cap, max_iter, tol, tangled)
        energy = sum_energy(elem_energy)
        if not energy <= energy_limit:
            return s, energy, contacts, energy, False, 0.0, 0.0, 0.0
        for c in prange(nc_v):
            lo = n_v * c // nc_v
            hi = n_v * (c + 1) // nc_v
            if two:
                vertex_range_2d(lo, hi, x, v, inv_mass, vinc_offsets, vinc, entry_force,
                                gravity, has_gravity, dt, table_drag, table_friction,
                                plane_normal, plane_offset, plane_friction)
            else:
                vertex_range_3d(lo, hi, x, v, inv_mass, vinc_offsets, vinc, entry_force,
                                gravity, has_gravity, dt, table_drag, table_friction,
                                plane_normal, plane_offset, plane_friction)
        contacts = max(contacts, _contacts(
            x, v, inv_mass, has_manip, surface, n_surface, near, center, mvel, radius, mfriction, dt,
            force_step, force_sum, self_on, offsets, verts, q, elem_energy, sc_gate,
            sc_pair_offsets, sc_pair_entries, rest, sc_edges, sc_verts, sc_order, sc_keys,
            sc_ref, sc_cand, sc_status, sc_thickness, sc_margin, sc_exclude))
    if tangled:
        shared_rotation(x, offsets, verts, q, k, rot, SHARED_ROTATION_ITERATIONS, tol)
    for c in prange(nc_el):
        element_energy_range(n_el * c // nc_el, n_el * (c + 1) // nc_el, x, offsets, verts,
                             q, k, rot, rot_scratch, max_iter, tol, elem_energy, tangled)
    end_energy = sum_energy(elem_energy)
    finite, kinetic, potential, vmax = state_summary(x, v, mass, gravity, has_gravity)
    return n_sub, energy, contacts, end_energy, finite, kinetic, potential, vmax


@njit(cache=True)
def _manipulator_contact(x, v, inv_mass, surface, n_surface, near, center, mvel, radius,
                         mfriction, dt, force_step, force_sum):
    """Resolve the manipulator's contact where it is (serial: the Gauss–Seidel sweep
    over the surface is sequential); accumulate its force. 2D: ``surface`` holds
    every element side, the ``n_surface`` surface edges first."""
    if x.shape[1] == 2:
        c = circle_contact_sides(x, v, inv_mass, surface, n_surface, near, center, mvel,
                                 radius, mfriction, dt, force_step)
    else:
        c = sphere_contact(x, v, inv_mass, surface, center, mvel, radius, mfriction, dt,
                           force_step)
    for a in range(x.shape[1]):
        force_sum[a] += force_step[a]
    return c


@njit(cache=True)
def _contacts(x, v, inv_mass, has_manip, surface, n_surface, near, center, mvel, radius, mfriction,
              dt, force_step, force_sum, self_on, offsets, verts, q, elem_energy, sc_gate,
              sc_pair_offsets, sc_pair_entries, rest, sc_edges, sc_verts, sc_order, sc_keys,
              sc_ref, sc_cand, sc_status, sc_thickness, sc_margin, sc_exclude):
    """The sub-step's contacts: the manipulator moves by ``mvel · dt`` and its contact
    is resolved; then, with ``self_on``, the body's constraints against itself
    (:func:`gradelastic_env.sim.self_contact.self_contact_sweep`) and the manipulator's
    contact again, in turn, until a sweep of the constraints projects nothing (at
    most ``CONSTRAINT_PASSES``), so that the step ends with the manipulator
    resolved. Returns the largest number of edges (triangles) the manipulator
    touched in one call."""
    contacts = 0
    if has_manip:
        for a in range(x.shape[1]):
            center[a] += dt * mvel[a]
        contacts = _manipulator_contact(x, v, inv_mass, surface, n_surface, near, center,
                                        mvel, radius, mfriction, dt, force_step, force_sum)
    if self_on:
        for _ in range(CONSTRAINT_PASSES):
            projected = self_contact_sweep(x, v, inv_mass, offsets, verts, q, elem_energy,
                                           sc_gate, sc_pair_offsets, sc_pair_entries, rest,
                                           sc_edges, sc_verts, sc_order, sc_keys, sc_ref,
                                           sc_cand, sc_status, sc_thickness, sc_margin,
                                           sc_exclude)
            if projected == 0:
                break
            if has_manip:
                contacts = max(contacts, _manipulator_contact(
                    x, v, inv_mass, surface, n_surface, near, center, mvel, radius, mfriction,
                    dt, force_step, force_sum))
    return contacts


def element_sides(element_offsets: np.ndarray, element_vertices: np.ndarray,
                  surface_edges: np.ndarray) -> np.ndarray:
    """Every side ``(a, b)`` of every element, directed counter-clockwise round its
    element (2D): first the surface edges (in the order of ``surface_edges``), then
    every interior side twice, once per element."""
    offsets = np.asarray(element_offsets, dtype=np.int64)
    verts = np.asarray(element_vertices, dtype=np.int64)
    nxt = np.arange(1, len(verts) + 1)
    ends = offsets[1:] - 1
    nxt[ends] = offsets[:-1]
    sides = np.stack([verts, verts[nxt]], axis=1)
    surface = np.asarray(surface_edges, dtype=np.int64).reshape(-1, 2)
    on_surface = {(int(a), int(b)) for a, b in surface}
    interior = np.array([(a, b) not in on_surface for a, b in sides.tolist()], dtype=bool)
    return np.ascontiguousarray(np.concatenate([surface, sides[interior]]))


def _tie_cache_to_callees(dispatcher, *modules) -> None:
    """Fold the source stamps of ``modules`` into ``dispatcher``'s cache key.

    numba keys a cached function on its own file only, so after an edit of
    ``elastic.py`` or ``contact.py`` a cached :func:`_advance` would still run (or
    crash on) the old code of the kernels it calls. With their stamps in the key, the
    stale entry is simply not found and :func:`_advance` recompiles. Uses numba's
    cache internals; if they change, caching falls back to numba's own behaviour.
    """
    try:
        cache_file = dispatcher._cache._cache_file
        stamps = [cache_file._source_stamp]
        for module in modules:
            st = os.stat(module.__file__)
            stamps.append((os.path.basename(module.__file__), st.st_mtime, st.st_size))
        cache_file._source_stamp = tuple(stamps)
    except (AttributeError, OSError, TypeError):
        pass


_tie_cache_to_callees(_advance, _elastic_module, _contact_module, _self_contact_module)
_tie_cache_to_callees(_advance_parallel, _elastic_module, _contact_module,
                      _self_contact_module)
_tie_cache_to_callees(_manipulator_contact, _contact_module)
_tie_cache_to_callees(_contacts, _contact_module, _self_contact_module)


# ----------------------------------------------------------------------------------
# World
# ----------------------------------------------------------------------------------


class World:
    """An elastic body on a gradational mesh with its surroundings.

    Args:
        mesh: the body (:func:`gradelastic_env.sim.mesh.build_mesh`); its masses and
            element stiffnesses are used as they are.
        gravity: acceleration vector of length ``dim``, or ``None`` (no gravity).
        floor: height of a floor ``x[dim-1] >= floor`` or ``None``; ``floor_friction``
            its Coulomb μ.
        walls: further half-planes (:class:`HalfPlane`).
        table_friction: Coulomb deceleration of a table under a top-down scene,
            ``μ g`` [length/s²]; ``table_drag``: linear drag rate [1/s]. Both act on
            each vertex (they do damp rigid motion: that is what a table does).
        damping: rate [1/s] at which non-rigid vertex motion is damped per element.
        beta: Poisson/volume blending ``[0, 1]`` of the element's linear fit.
        plasticity: :class:`Plasticity` or ``None`` (elastic).
        control_dt: default length [s] of :meth:`step`.
        safety_factor: ``(0, 1]``, fraction of the stability limit used.
        rotation_iterations: 3D rotation-extraction iterations per sub-step (warm
            started; stops earlier once converged).
        manipulator: :class:`Manipulator` or ``None``.
        parallel: use the ``prange`` kernels (``NUMBA_NUM_THREADS`` sets the threads).
        self_contact: keep the body from passing through itself: no element pressed
            inside out, no surface vertex through a surface edge
            (:mod:`gradelastic_env.sim.self_contact`); ``None`` (default): on in 2D, off
            in 3D, where it is not implemented (``True`` raises). In 2D the
            manipulator is also resolved against every element side, not only the
            surface (:func:`element_sides`), so it cannot get inside the body.
        energy_blowup: divergence when the elastic energy exceeds this factor times
            the energy scale of the step (see :meth:`energy_limit`).
    """

    def __init__(
        self,
        mesh: Mesh,
        *,
        gravity: Sequence[float] | None = None,
        floor: float | None = None,
        floor_friction: float = 0.5,
        walls: Sequence[HalfPlane] = (),
        table_friction: float = 0.0,
        table_drag: float = 0.0,
        damping: float = 0.0,
        beta: float = 0.0,
        plasticity: Plasticity | None = None,
        control_dt: float = 1.0 / 30.0,
        safety_factor: float = 0.5,
        rotation_iterations: int = 4,
        manipulator: Manipulator | None = None,
        parallel: bool = False,
        energy_blowup: float = 1e3,
        self_contact: bool | None = None,
    ):
        if not isinstance(mesh, Mesh):
            raise ValueError(f"mesh must be a gradelastic_env.sim.mesh.Mesh, got {type(mesh)!r}")
        if mesh.n_elements == 0:
            raise ValueError("mesh must have at least one element")
        self.mesh = mesh
        d = self.dim = mesh.dim

        self.gravity = None if gravity is None else _vector("gravity", gravity, d)
        named: list[tuple[str, HalfPlane]] = []
        if floor is not None:
            up = np.zeros(d)
            up[-1] = 1.0
            _positive("floor_friction", floor_friction, allow_zero=True)
            named.append(("floor", HalfPlane(up, _finite("floor", floor), floor_friction)))
        for i, w in enumerate(walls):
            if not isinstance(w, HalfPlane):
                raise ValueError(f"walls[{i}] must be a HalfPlane, got {w!r}")
            named.append((f"walls[{i}]", w))
        planes = [p for _, p in named]
        normals = np.zeros((len(planes), d))
        offs = np.zeros(len(planes))
        mus = np.zeros(len(planes))
        for i, (name, p) in enumerate(named):
            n = _vector(f"{name}.normal", p.normal, d)
            norm = float(np.linalg.norm(n))
            if norm == 0.0:
                raise ValueError(f"{name}.normal must be a non-zero vector")
            normals[i] = n / norm
            offs[i] = _finite(f"{name}.offset", p.offset) / norm
            mus[i] = _positive(f"{name}.friction", p.friction, allow_zero=True)
        self.planes = tuple(planes)
        self._plane_normal, self._plane_offset, self._plane_friction = normals, offs, mus

        self.table_friction = _positive("table_friction", table_friction, allow_zero=True)
        self.table_drag = _positive("table_drag", table_drag, allow_zero=True)
        self.damping = _positive("damping", damping, allow_zero=True)
        beta = _positive("beta", beta, allow_zero=True)
        if beta > 1.0:
            raise ValueError(f"beta must be in [0, 1], got {beta!r}")
        self.beta = beta
        if plasticity is not None and not isinstance(plasticity, Plasticity):
            raise ValueError(f"plasticity must be a Plasticity or None, got {plasticity!r}")
        if plasticity is not None:
            _positive("plasticity.yield_strain", plasticity.yield_strain, allow_zero=True)
            _positive("plasticity.creep", plasticity.creep)
            _positive("plasticity.cap", plasticity.cap)
        self.plasticity = plasticity
        self.control_dt = _positive("control_dt", control_dt)
        sf = _positive("safety_factor", safety_factor)
        if sf > 1.0:
            raise ValueError(f"safety_factor must be in (0, 1], got {safety_factor!r}")
        self.safety_factor = sf
        if (isinstance(rotation_iterations, bool)
                or not isinstance(rotation_iterations, (int, np.integer))
                or rotation_iterations < 1):
            raise ValueError(
                f"rotation_iterations must be an integer >= 1, got {rotation_iterations!r}"
            )
        self.rotation_iterations = int(rotation_iterations)
        if not isinstance(parallel, bool):
            raise ValueError(f"parallel must be True or False, got {parallel!r}")
        self.parallel = parallel
        self.energy_blowup = _positive("energy_blowup", energy_blowup)
        if self_contact is None:
            self_contact = d == 2
        if not isinstance(self_contact, bool):
            raise ValueError(f"self_contact must be True, False or None, got {self_contact!r}")
        if self_contact and d != 2:
            raise ValueError("self_contact=True is implemented for 2D bodies only; "
                             "use None or False in 3D")
        self.self_contact = self_contact

        if manipulator is not None and not isinstance(manipulator, Manipulator):
            raise ValueError(f"manipulator must be a Manipulator or None, got {manipulator!r}")
        self.manipulator = manipulator
        self._center = np.zeros(d)
        self._mvel = np.zeros(d)
        if manipulator is not None:
            _positive("manipulator.radius", manipulator.radius)
            _positive("manipulator.max_speed", manipulator.max_speed, allow_zero=True)
            _positive("manipulator.friction", manipulator.friction, allow_zero=True)
            f = _positive("manipulator.step_fraction", manipulator.step_fraction)
            if f > 1.0:
                raise ValueError(f"manipulator.step_fraction must be in (0, 1], got {f!r}")
            self._center = _vector("manipulator.position", manipulator.position, d)
            self._surface = (element_sides(mesh.element_offsets, mesh.element_vertices,
                                           mesh.surface_edges) if d == 2
                             else surface_triangles(mesh.surface_faces))
        else:
            self._surface = np.zeros((0, d), dtype=np.int64)
        # 2D: the manipulator meets every element side, the surface edges first
        self._n_surface = (len(mesh.surface_edges) if d == 2 and manipulator is not None
                           else len(self._surface))
        self._near = np.zeros_like(self._surface)  # the sides within the circle's reach

        # --- constant per-mesh arrays --------------------------------------------
        self._offsets = np.ascontiguousarray(mesh.element_offsets, dtype=np.int64)
        self._verts = np.ascontiguousarray(mesh.element_vertices, dtype=np.int64)
        self._vinc_offsets = np.ascontiguousarray(mesh.vertex_incidence_offsets, dtype=np.int64)
        self._vinc = np.ascontiguousarray(mesh.vertex_incidence, dtype=np.int64)
        self._k = np.ascontiguousarray(mesh.element_stiffness, dtype=np.float64)
        mass = np.asarray(mesh.vertex_mass, dtype=np.float64)
        self._mass = mass.copy()
        self._inv_mass = np.where(mass > 0, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)
        counts = np.diff(self._offsets)
        self._mass_share = mesh.density * np.asarray(mesh.element_volume) / counts
        self._mass_total = float(self._mass.sum())
        self._gravity_norm = 0.0 if self.gravity is None else float(np.linalg.norm(self.gravity))
        self._q0 = np.array(mesh.element_rest_offsets, dtype=np.float64)
        self._rest_det = rest_determinants(self._offsets, self._q0)
        self._gravity_arr = np.zeros(d) if self.gravity is None else self.gravity.copy()
        self._collapse_energy = float(
            0.5 * np.sum(self._k[mesh.entry_element] * np.sum(self._q0**2, axis=1))
        )
        extent = np.ptp(np.asarray(mesh.rest_positions), axis=0)
        self._extent = float(np.linalg.norm(extent)) + mesh.voxel_size

        # --- state and workspaces (allocated once) --------------------------------
        E = mesh.n_elements
        nnz = len(self._verts)
        self._rot_width = 1 if d == 2 else 4
        self._x = np.empty((mesh.n_vertices, d))
        self._v = np.empty((mesh.n_vertices, d))
        self._rot = np.empty((E, self._rot_width))
        self._q = np.empty((nnz, d))
        self._entry_force = np.zeros((nnz, d))
        self._elem_energy = np.zeros(E)
        self._rot_scratch = np.empty((E, self._rot_width))
        self._force_step = np.zeros(d)
        self._force_sum = np.zeros(d)
        # self-contact: broad-phase workspaces (empty when off)
        h = mesh.voxel_size
        self._sc_thickness = SELF_CONTACT_THICKNESS * h
        self._sc_margin = SELF_CONTACT_MARGIN * h
        self._sc_exclude = SELF_CONTACT_EXCLUDE * h
        if self_contact:
            self._sc_edges = np.ascontiguousarray(mesh.surface_edges, dtype=np.int64)
            self._sc_verts = np.ascontiguousarray(mesh.surface_vertices, dtype=np.int64)
            self._sc_pair_offsets, self._sc_pair_entries = opposite_entries(
                mesh.rest_positions, self._offsets, self._verts)
        else:
            self._sc_edges = np.zeros((0, 2), dtype=np.int64)
            self._sc_verts = np.zeros(0, dtype=np.int64)
            self._sc_pair_offsets = np.zeros(mesh.n_elements + 1, dtype=np.int64)
            self._sc_pair_entries = np.zeros((0, 3), dtype=np.int64)
        self._sc_gate = gate_energies(self._k, self._offsets, self._q0)
        n_s = len(self._sc_verts)
        self._rest = np.ascontiguousarray(mesh.rest_positions, dtype=np.float64)
        self._sc_order = np.repeat(np.arange(n_s, dtype=np.int64)[:, None], 2, axis=1)
        self._sc_keys = np.zeros((n_s, 2))
        self._sc_ref = np.zeros((n_s, 2))
        self._sc_cand = np.zeros((4 * n_s + 16, 2), dtype=np.int64)
        self._sc_status = np.zeros(4, dtype=np.int64)  # valid, count, overflows, tangled
        self._touching = False  # the manipulator touched the body in the last step
        self._backup: WorldState | None = None
        # (elastic, kinetic, vmax) of the current state, as the last step's kernel
        # returned them; None after anything that changes the state from outside.
        self._summary: tuple[float, float, float] | None = None
        # Energy budget since the state was last set from outside (see step()).
        self._budget = math.inf
        self.time = 0.0
        self.reset()

        self._omega = self._max_frequency()
        self._damping_rate = self._max_damping_rate()
        self.dt_max = self._dt_max()

    # --- construction helpers ------------------------------------------------------

    def _max_frequency(self) -> float:
        """``ω = sqrt(max_i Σ_{e∋i} k_e / m_i)`` over free vertices (Rayleigh bound:
        the element stiffness ``k_e P_e`` has eigenvalues at most ``k_e``)."""
        ksum = np.bincount(self._verts, weights=self._k[self.mesh.entry_element],
                           minlength=self.mesh.n_vertices)
        free = self._inv_mass > 0
        if not free.any():
            return 0.0
        return float(np.sqrt(np.max(ksum[free] * self._inv_mass[free])))

    def _max_damping_rate(self) -> float:
        """``max_i Σ_{e∋i} mass_share_e / m_i`` over free vertices: the element damping's
        largest rate per unit ``damping`` (Rayleigh bound, as for ω: the rigid-motion
        projection has norm 1). Exactly 1 when the masses are lumped from the density;
        with other masses (e.g. unit masses on a gradational mesh, whose coarse
        elements have a large ``mass_share``) it can be far larger, and a bound that
        assumed 1 let the damping itself go unstable."""
        share = np.bincount(self._verts, weights=self._mass_share[self.mesh.entry_element],
                            minlength=self.mesh.n_vertices)
        free = self._inv_mass > 0
        if not free.any():
            return 0.0
        return float(np.max(share[free] * self._inv_mass[free]))

    def _dt_max(self) -> float:
        w = self._omega
        gamma = self.damping * self._damping_rate + self.table_drag
        if w > 0.0:
            dt = (-gamma + math.sqrt(gamma * gamma + 4.0 * w * w)) / (w * w)
        elif gamma > 0.0:
            dt = 2.0 / gamma
        else:
            dt = math.inf
        dt *= self.safety_factor
        m = self.manipulator
        if m is not None and m.max_speed > 0.0:
            dt = min(dt, manipulator_substep_bound(m.max_speed, m.radius, self.mesh.voxel_size,
                                                   m.step_fraction))
        return dt

    # --- state ---------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the rest shape at rest, identity rotations, original rest offsets,
        time 0; the manipulator to its initial position, still."""
        np.copyto(self._x, self.mesh.rest_positions)
        self._v.fill(0.0)
        self._rot.fill(0.0)
        if self._rot_width == 4:
            self._rot[:, 0] = 1.0
        np.copyto(self._q, self._q0)
        if self.manipulator is not None:
            self._center[:] = np.asarray(self.manipulator.position, dtype=np.float64)
        self._mvel.fill(0.0)
        self.time = 0.0
        self._summary = None
        self._sc_status[:] = 0
        self._touching = False
        self._sync_backup_rest_offsets()

    def _sync_backup_rest_offsets(self) -> None:
        # Without plasticity only reset/set_state change the rest offsets, so step()
        # does not copy them into its rollback backup (megabytes on a large mesh):
        # they are synced here instead.
        backup = getattr(self, "_backup", None)
        if backup is not None and self.plasticity is None:
            np.copyto(backup.rest_offsets, self._q)

    def get_state(self) -> WorldState:
        """A copy of everything that evolves (see :class:`WorldState`)."""
        return WorldState(
            positions=self._x.copy(),
            velocities=self._v.copy(),
            rotations=self._rot.copy(),
            rest_offsets=self._q.copy(),
            manipulator_position=self._center.copy(),
            manipulator_velocity=self._mvel.copy(),
            time=float(self.time),
            tangled=bool(self._sc_status[3]),
            touching=self._touching,
        )

    def set_state(self, state: WorldState) -> None:
        """Restore a state from :meth:`get_state` (copied in; shapes are checked)."""
        if not isinstance(state, WorldState):
            raise ValueError(f"state must be a WorldState, got {type(state)!r}")
        for name, dst in (
            ("positions", self._x),
            ("velocities", self._v),
            ("rotations", self._rot),
            ("rest_offsets", self._q),
            ("manipulator_position", self._center),
            ("manipulator_velocity", self._mvel),
        ):
            src = np.asarray(getattr(state, name))
            if src.shape != dst.shape:
                raise ValueError(f"state.{name} must have shape {dst.shape}, got {src.shape}")
            np.copyto(dst, src)
        self.time = float(state.time)
        self._summary = None
        self._sc_status[:2] = 0
        self._sc_status[3] = bool(state.tangled)
        self._touching = bool(state.touching)
        if state is not self._backup:
            self._sync_backup_rest_offsets()

    @property
    def positions(self) -> np.ndarray:
        """Vertex positions ``(V, d)`` (a read-only view of the live state)."""
        view = self._x.view()
        view.flags.writeable = False
        return view

    @property
    def velocities(self) -> np.ndarray:
        view = self._v.view()
        view.flags.writeable = False
        return view

    @property
    def rotations(self) -> np.ndarray:
        view = self._rot.view()
        view.flags.writeable = False
        return view

    @property
    def rest_offsets(self) -> np.ndarray:
        view = self._q.view()
        view.flags.writeable = False
        return view

    def set_positions(self, positions, velocities=None) -> None:
        """Place the vertices (e.g. a deformed or inverted start); velocities default
        to zero. Rotations keep their warm start, unless the start is tangled (an
        element inside out or collapsed): then it relaxes with one shared rotation
        until it is untangled (:attr:`tangled`)."""
        x = np.asarray(positions, dtype=np.float64)
        if x.shape != self._x.shape or not np.all(np.isfinite(x)):
            raise ValueError(f"positions must be finite with shape {self._x.shape}")
        np.copyto(self._x, x)
        if velocities is None:
            self._v.fill(0.0)
        else:
            vel = np.asarray(velocities, dtype=np.float64)
            if vel.shape != self._v.shape or not np.all(np.isfinite(vel)):
                raise ValueError(f"velocities must be finite with shape {self._v.shape}")
            np.copyto(self._v, vel)
        self._summary = None
        self._sc_status[:2] = 0
        self._sc_status[3] = 0
        if self._is_tangled():
            self._tangle()

    def _tangle(self) -> None:
        """Enter the tangled state (see :attr:`tangled`)."""
        self._sc_status[3] = 1
        shared_rotation(self._x, self._offsets, self._verts, self._q, self._k, self._rot,
                        SHARED_ROTATION_ITERATIONS, ROTATION_TOL)
        self._summary = None  # the energy changes model: measure it again

    def _is_tangled(self) -> bool:
        """Whether the current state is a tangled start (TANGLED_VOLUME_FLOOR): an
        element inside out or collapsed, or (2D with self-contact) a fan triangle
        below its floor."""
        if min_volume_ratio(self._x, self._offsets, self._verts, self._q) < TANGLED_VOLUME_FLOOR:
            return True
        return bool(self.self_contact) and not body_is_sound(
            self._x, self._offsets, self._verts, self._q, self._sc_pair_offsets,
            self._sc_pair_entries)

    @property
    def tangled(self) -> bool:
        """Whether the body is relaxing from a tangled state: a state set from outside
        (:meth:`set_positions`), or left by the manipulator when it stops touching
        the body, with an element inside out or collapsed to below
        ``TANGLED_VOLUME_FLOOR`` of its rest area (volume) (2D with self-contact:
        or a fan triangle below its floor). Each element fitting its
        own rotation, such a start can settle in a local minimum of the model's
        energy that is not the rest shape (a coarse 3D ball twisted end to end); so
        until no element is below the floor and each element's own rotation is
        within ``TANGLED_ANGLE`` of it, or until the body has come to rest (kinetic
        energy below ``TANGLED_SETTLED`` times the elastic: a body its surroundings
        hold deformed), and only while the manipulator is out of reach (the shared
        rotation is a way back to the rest shape for a body left alone, not a model
        of contact: a step in which the manipulator may touch the body untangles it
        first), every element has the one rotation that minimises the
        body's energy (:func:`gradelastic_env.sim.elastic.shared_rotation`: momentum and
        angular momentum are kept, and a free body's only resting state is the rest
        shape), the linear-fit blend and plastic creep are off, and so is the
        self-contact, since the body must pass through itself to recover."""
        return bool(self._sc_status[3])

    def _update_tangled(self, elastic: float, kinetic: float) -> None:
        """After a step: untangle once no element is below the floor and every
        element's own rotation agrees with the shared one, or once the body has come
        to rest (see :attr:`tangled`)."""
        if kinetic <= TANGLED_SETTLED * elastic or (
                rotation_gap(self._x, self._offsets, self._verts, self._q, self._rot,
                             SHARED_ROTATION_ITERATIONS, ROTATION_TOL) <= TANGLED_ANGLE
                and not self._is_tangled()):
            self._untangle()

    def _untangle(self) -> None:
        self._sc_status[3] = 0
        self._sc_status[0] = 0  # a new self-contact candidate list
        self._summary = None  # the energy changes model: measure it again

    def _manipulator_within_reach(self, T: float) -> bool:
        """Whether the manipulator can touch the body within the next ``T`` seconds
        (its reach, radius + max_speed T + a voxel, meets the body's bounding box)."""
        m = self.manipulator
        if m is None:
            return False
        lo = self._x.min(axis=0)
        hi = self._x.max(axis=0)
        gap = np.clip(self._center, lo, hi) - self._center
        reach = float(m.radius) + m.max_speed * T + self.mesh.voxel_size
        return float(gap @ gap) <= reach * reach

    @property
    def manipulator_position(self) -> np.ndarray:
        return self._center.copy()

    @manipulator_position.setter
    def manipulator_position(self, value) -> None:
        if self.manipulator is None:
            raise ValueError("manipulator_position needs a manipulator (manipulator=None)")
        self._center[:] = _vector("manipulator_position", value, self.dim)

    @property
    def manipulator_velocity(self) -> np.ndarray:
        return self._mvel.copy()

    @manipulator_velocity.setter
    def manipulator_velocity(self, value) -> None:
        """Set the manipulator's velocity; a speed above ``max_speed`` is scaled down
        to it (the sub-step was derived from that speed)."""
        if self.manipulator is None:
            raise ValueError("manipulator_velocity needs a manipulator (manipulator=None)")
        vel = _vector("manipulator_velocity", value, self.dim)
        speed = float(np.linalg.norm(vel))
        vmax = self.manipulator.max_speed
        if speed > vmax:
            vel *= vmax / speed if speed > 0 else 0.0
        self._mvel[:] = vel

    # --- energies --------------------------------------------------------------------

    def elastic_energy(self) -> float:
        """``Σ_e k_e/2 Σ_i |x_i - g_i|²`` now (does not change the state); while
        :attr:`tangled`, with the shared rotation."""
        if self._sc_status[3]:
            rot = self._rot.copy()
            shared_rotation(self._x, self._offsets, self._verts, self._q, self._k, rot,
                            SHARED_ROTATION_ITERATIONS, ROTATION_TOL)
            return float(element_energy(self._x, self._offsets, self._verts, self._q,
                                        self._k, rot, self._rot_scratch, 0, ROTATION_TOL,
                                        True))
        return float(element_energy(self._x, self._offsets, self._verts, self._q, self._k,
                                    self._rot, self._rot_scratch,
                                    self.rotation_iterations, ROTATION_TOL))

    @property
    def collapse_energy(self) -> float:
        """Elastic energy with every element collapsed to its centre,
        ``Σ_e k_e/2 Σ_i |q_i|²``: the scale of any large deformation."""
        return self._collapse_energy

    def kinetic_energy(self) -> float:
        return float(0.5 * np.sum(self._mass[:, None] * self._v**2))

    def potential_energy(self) -> float:
        """Gravitational ``-Σ m_i g·x_i`` (0 without gravity)."""
        if self.gravity is None:
            return 0.0
        return float(-np.sum(self._mass * (self._x @ self.gravity)))

    def substeps_for(self, control_dt: float | None = None) -> tuple[int, float]:
        """``(substeps, dt)`` that :meth:`step` uses for ``control_dt``."""
        T = self.control_dt if control_dt is None else _positive("control_dt", control_dt)
        n = max(1, math.ceil(T / self.dt_max - 1e-9)) if math.isfinite(self.dt_max) else 1
        return n, T / n

    def energy_limit(self, control_dt: float, e_elastic: float, e_kinetic: float) -> float:
        """Bound on the elastic energy during a control step.

        ``energy_blowup ×`` (elastic + kinetic energy at the start + the energy of
        collapsing every element to its centre + what gravity and the manipulator can
        add: ``M (½ v_max² + |g| (L + v T + |g| T²/2))``). A stable step stays orders
        of magnitude below it; an unstable one grows exponentially past it.
        :meth:`step` uses the smaller of this and the same scale accumulated since the
        state was last set from outside (start scale + the additive term of every step
        since), so a blow-up cannot keep raising its own limit.
        """
        vmax = float(np.sqrt(np.max(np.sum(self._v**2, axis=1)))) if len(self._v) else 0.0
        return self.energy_blowup * (e_elastic + e_kinetic + self._collapse_energy
                                     + self._energy_input(control_dt, vmax))

    def _energy_input(self, T: float, vmax: float, body_kinetic: bool = True) -> float:
        """What gravity and the manipulator can add in ``T`` seconds (the additive part
        of :meth:`energy_limit`): ``M (½ v_max² + |g| (L + v T + |g| T²/2))``, with
        ``v`` (and ``v_max``) the larger of the fastest vertex and the manipulator's
        max speed. ``body_kinetic=False``: ``v_max`` is the manipulator's speed only
        (for the accumulated budget of :meth:`step`, which must not grow with the
        body's own speed: that would let a blow-up raise its own limit)."""
        vm = 0.0 if self.manipulator is None else self.manipulator.max_speed
        v = max(vmax, vm)
        vk = v if body_kinetic else vm
        g = self._gravity_norm
        return self._mass_total * (0.5 * vk**2 + g * (self._extent + v * T + 0.5 * g * T * T))

    # --- stepping ------------------------------------------------------------------

    def step(self, control_dt: float | None = None) -> StepResult:
        """Advance by ``control_dt`` seconds (default ``self.control_dt``).

        Raises :class:`SimulationDiverged` (state rolled back) on a non-finite value
        or an energy blow-up.
        """
        n_sub, dt = self.substeps_for(control_dt)
        T = n_sub * dt
        if self._sc_status[3] and self._manipulator_within_reach(T):
            self._untangle()  # the shared rotation is no model of contact
        if self._backup is None:
            self._backup = self.get_state()
        else:  # reuse the backup's arrays: no allocation per step
            b = self._backup
            np.copyto(b.positions, self._x)
            np.copyto(b.velocities, self._v)
            np.copyto(b.rotations, self._rot)
            if self.plasticity is not None:  # otherwise kept in sync on reset/set_state
                np.copyto(b.rest_offsets, self._q)
            np.copyto(b.manipulator_position, self._center)
            np.copyto(b.manipulator_velocity, self._mvel)
            b.time = self.time
            b.tangled = bool(self._sc_status[3])
            b.touching = self._touching
        summary = self._summary
        if summary is None:  # the state was set from outside: measure it
            e0 = self.elastic_energy()
            k0 = self.kinetic_energy()
            vmax0 = float(np.sqrt(np.max(np.sum(self._v**2, axis=1)))) if len(self._v) else 0.0
        else:  # what the last step's kernel measured on this very state
            e0, k0, vmax0 = summary
        finite0 = math.isfinite(e0 + k0)
        # energy_limit() is relative to the energy at the start of this step, so on its
        # own it lets a slow blow-up (x10 per step, say) raise its own limit step after
        # step. It is therefore also capped by a budget that only grows additively:
        # the scale when the state was last set from outside, plus what gravity and the
        # manipulator can add in each step since.
        scale = e0 + k0 + self._collapse_energy + self._energy_input(T, vmax0)
        budget = (scale if summary is None
                  else min(self._budget + self._energy_input(T, vmax0, False), scale))
        limit = self.energy_blowup * budget if finite0 else -1.0
        self._summary = None
        p = self.plasticity
        m = self.manipulator
        if self.parallel:
            kernel = _advance_parallel
            extra = (get_num_threads(),)
        else:
            kernel = _advance
            extra = ()
        while True:
            self._force_sum.fill(0.0)
            done, energy, contacts, end_energy, finite, kinetic, potential, vmax = kernel(
                n_sub, dt, self._x, self._v, self._inv_mass, self._offsets,
                self._verts, self._q, self._q0, self._k, self._mass_share, self._rest_det,
                self._rot, self._entry_force, self._elem_energy, self._vinc_offsets,
                self._vinc, self.damping, self.beta, p is not None,
                0.0 if p is None else float(p.yield_strain),
                0.0 if p is None else float(p.creep) * dt,
                1.0 if p is None else float(p.cap),
                self.rotation_iterations, ROTATION_TOL, self._gravity_arr,
                self.gravity is not None, self.table_drag, self.table_friction,
                self._plane_normal, self._plane_offset, self._plane_friction,
                m is not None, self._center, self._mvel,
                0.0 if m is None else float(m.radius),
                0.0 if m is None else float(m.friction),
                self._surface, self._n_surface, self._near, self._force_step, self._force_sum,
                limit, self._mass,
                self._rot_scratch, self.self_contact, self._sc_gate, self._sc_pair_offsets,
                self._sc_pair_entries, self._rest, self._sc_edges, self._sc_verts,
                self._sc_order, self._sc_keys, self._sc_ref, self._sc_cand, self._sc_status,
                self._sc_thickness, self._sc_margin, self._sc_exclude, *extra,
            )
            if not self._sc_status[2]:
                break
            # A self-contact candidate list overflowed, so pairs went unchecked: room
            # for twice as many and the step again from its start (the same result as
            # a world that had the room from the start).
            self._sc_cand = np.zeros((2 * len(self._sc_cand), 2), dtype=np.int64)
            self.set_state(self._backup)
            self._sc_status[2] = 0
        reason = ""
        if not finite0:
            reason = "non-finite energy at the start of the step"
        elif done < n_sub:
            reason = ("non-finite elastic energy" if not math.isfinite(energy)
                      else f"elastic energy {energy:.3g} above the bound {limit:.3g}")
        elif not finite:
            reason = "non-finite positions or velocities"
        if reason:
            self.set_state(self._backup)
            raise SimulationDiverged(
                f"simulation diverged at sub-step {done} of {n_sub} (dt={dt:.3g} s): {reason};"
                " the state before this control step was restored",
                substep=int(done), reason=reason,
            )
        if not end_energy <= limit:
            self.set_state(self._backup)
            reason = f"elastic energy {end_energy:.3g} above the bound {limit:.3g}"
            raise SimulationDiverged(
                f"simulation diverged at the end of the control step: {reason}; the state"
                " before this control step was restored", substep=n_sub, reason=reason)
        self.time += T
        self._summary = (end_energy, kinetic, vmax)
        self._budget = budget
        touching = contacts > 0
        if self._sc_status[3]:
            self._update_tangled(end_energy, kinetic)
        elif self._touching and not touching and self._is_tangled():
            # the manipulator has let go of a body it left tangled (a kinematic circle
            # pinning a soft body against a wall squeezes it through itself): relax
            # it as a tangled start
            self._tangle()
        self._touching = touching
        return StepResult(
            substeps=n_sub,
            dt=dt,
            time=self.time,
            contact_force=self._force_sum / n_sub,
            contacts=int(contacts),
            energy=end_energy,
            kinetic_energy=kinetic,
            potential_energy=potential if self.gravity is not None else 0.0,
        )

    def __repr__(self) -> str:
        return (f"World(dim={self.dim}, elements={self.mesh.n_elements}, "
                f"vertices={self.mesh.n_vertices}, dt_max={self.dt_max:.3g}, "
                f"planes={len(self.planes)}, manipulator={self.manipulator is not None})")


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value

"""The simulated world: an elastic body, optional gravity, floor, walls, table friction
and a kinematic rigid manipulator, advanced by symplectic Euler (DESIGN.md §3, §5).

:class:`World` ties the simulator's parts together and is plain Python: the
settings objects check themselves (:mod:`~gradelastic_env.sim.settings`), the
surroundings, accessors and energies are :class:`~gradelastic_env.sim.base.WorldBase`'s,
the sub-step and the energy guard are :mod:`~gradelastic_env.sim.stepping`'s, the
tangled relaxation :mod:`~gradelastic_env.sim.tangled`'s, and one whole control step
is one call of the fused kernel of :mod:`~gradelastic_env.sim.advance`. The world
owns the state and the workspaces (allocated once, packed into the kernel's named
bundles once) and the rollback copy.

Divergence: every sub-step's elastic energy is checked (outside any fastmath code)
against a blow-up bound, and positions/velocities are checked for finiteness after the
control step. On failure the state from before the control step is restored and
:class:`SimulationDiverged` is raised.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from . import checks
from .advance import (
    COEF_COLLAPSE,
    COEF_DT_MAX,
    COEF_MANIPULATOR_FRICTION,
    COEF_MASS_TOTAL,
    COEF_RADIUS,
    COEF_TABLE_FRICTION,
    COEF_TRAVEL,
    COEF_VOLUME,
    N_COEFFS,
    advance,
    advance_parallel,
)
from .base import WorldBase
from .contact import element_sides, surface_triangles
from .elastic import element_energy, rest_determinants
from .faces import conforming_faces
from .mesh import Mesh
from .self_contact import gate_energies, opposite_entries
from .self_contact_3d import tetrahedra
from .settings import MANIPULATOR_SHAPES, HalfPlane, Manipulator, Plasticity
from .state import SimulationDiverged, StepResult, WorldState
from .stepping import (
    DEFAULT_MAX_SUBSTEPS,
    guard_limit,
    max_damping_rate,
    max_frequency,
    stable_dt,
    substeps_for,
    substeps_to_travel,
    travel_bound,
    volume_entry_stiffness,
)
from .tangled import (
    SHARED_ROTATION_ITERATIONS,
    manipulator_within_reach,
    quiet_bodies,
    rigid_kinetic_energies,
    shared_rotations,
    tangled_bodies,
    untangled_bodies,
)
from .threads import thread_count

__all__ = [
    "World",
    "WorldState",
    "StepResult",
    "HalfPlane",
    "Plasticity",
    "Manipulator",
    "SimulationDiverged",
    "ROTATION_TOL",
    "ROTATION_ITERATIONS",
]


# Rotation extraction (3D): each element's rotation is iterated from its warm start
# until the update angle is below ROTATION_TOL radians, at most
# ``rotation_iterations`` (ROTATION_ITERATIONS by default) times; the solves that hit
# that cap unconverged are counted (StepResult.rotation_cap_hits). A rotation that is
# off by δ leaves each element a torque ~ k_e Σ|q|² δ, which is what drifts the
# angular momentum: at 1e-10 the free 3D ball of the conservation test keeps L to
# ~1e-11 relative over 100 control steps (4 fixed iterations of Müller's step: 3e-2).
# The iteration takes Newton steps (elastic.extract_rotation_3d_converged): from a
# warm start it converges in one to three, so the cap costs nothing until it is
# needed; at 32 the accuracy benchmark's 3D compression (single voxels squeezed to
# 40%) never hits it in 150,000 solves (at 8: once). Far from its optimum (a body
# squashed to a fifth of its height against a volume energy) an element's Newton
# matrix may not be positive definite, and it takes Müller's slower steps there:
# the cap of 128 leaves room for those. A measured energy (end of a
# control step, elastic_energy()) refines the same warm start the same way.
ROTATION_TOL = 1e-10
ROTATION_ITERATIONS = 128

# Self-contact, in voxels: surface vertices keep SELF_CONTACT_THICKNESS from the
# surface edges (3D: triangles) they face; the candidate list holds the pairs within
# SELF_CONTACT_MARGIN and is renewed once the surface has moved (non-rigidly) by a
# quarter of the difference; pairs closer than SELF_CONTACT_EXCLUDE (3D:
# SELF_CONTACT_EXCLUDE_3D) at rest never count. The thickness exceeds the
# manipulator's quarter voxel per sub-step. In 3D a vertex is 1/sqrt(2) voxels from
# the far triangle of a surface quad it is a corner of, and at least a voxel from any
# triangle of a quad it is not on: the exclusion lies between, so a list at rest is
# empty.
SELF_CONTACT_THICKNESS = 0.3
SELF_CONTACT_MARGIN = 0.8
SELF_CONTACT_EXCLUDE = 0.5
SELF_CONTACT_EXCLUDE_3D = 0.75
# In 3D with self-contact no vertex moves more than this (voxels) in one sub-step
# (the travel bound, else half a voxel): two parts closing at twice it cannot pass
# the thickness between one sub-step and the next. (2D keeps the half voxel.)
SELF_CONTACT_TRAVEL_3D = 0.4 * SELF_CONTACT_THICKNESS

# The status array of the self-contact kernels: list valid, candidate count,
# overflows, tangled (the flag of gradelastic_env.sim.tangled rides along).
_VALID, _COUNT, _OVERFLOW, _TANGLED, _UNRESOLVED = 0, 1, 2, 3, 4

# The arrays of a world that its material, friction and manipulator set (World._allocate:
# rows of a batch's stacked arrays, like the state); the kernels' per-copy numbers are
# in "coeffs" (the COEF_* of gradelastic_env.sim.advance).
_MATERIAL_ROWS = ("k", "mass_share", "inv_mass", "mass", "sc_gate", "plane_friction", "coeffs")


def _coefficient(index: int, doc: str) -> property:
    """An attribute kept in the world's ``coeffs`` row (so a batch reads it per copy)."""

    def get(self) -> float:
        return float(self._coeffs[index])

    def put(self, value: float) -> None:
        self._coeffs[index] = value

    return property(get, put, doc=doc)


# The step's bookkeeping of a world (see World._allocate): index of each value
# (module constants, so a batch's kernels can read them).
CLOCK_TIME, CLOCK_ELASTIC, CLOCK_KINETIC, CLOCK_VMAX, CLOCK_BUDGET = 0, 1, 2, 3, 4
FLAG_SUMMARY, FLAG_TOUCHING, FLAG_CAP_HITS = 0, 1, 2


def _pinned_vertices(pinned, n_vertices: int) -> np.ndarray:
    """The sorted vertex ids of ``pinned`` (ids or a boolean mask of length
    ``n_vertices``), checked: :class:`~gradelastic_env.sim.checks.ParameterError`
    naming ``pinned`` otherwise."""
    allowed = (f"distinct vertex ids in [0, {n_vertices}) or a boolean mask of length "
               f"{n_vertices}")
    try:
        arr = np.asarray(pinned)
    except (TypeError, ValueError):
        raise checks.ParameterError("pinned", allowed, pinned) from None
    if arr.dtype == np.bool_:
        if arr.shape != (n_vertices,):
            raise checks.ParameterError("pinned", allowed, pinned)
        return np.flatnonzero(arr).astype(np.int64)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if (arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0
            or arr.max() >= n_vertices or len(np.unique(arr)) != len(arr)):
        raise checks.ParameterError("pinned", allowed, pinned)
    return np.sort(arr).astype(np.int64)


class World(WorldBase):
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
        volume_stiffness: ``>= 0`` (0: off), the stiffness of each element's volume
            energy ``½ κ_e (det F_e - 1)²`` relative to its shape stiffness:
            ``κ_e = volume_stiffness · k_e Σ_i |q_i|²`` (``volume_stiffness · E ·
            V_e`` for the mesh's material stiffness), ``F_e`` the element's linear
            fit. An energy (reported, in the sub-step bound), not a Poisson ratio.
        plasticity: :class:`Plasticity` or ``None`` (elastic).
        control_dt: default length [s] of :meth:`step`.
        safety_factor: ``(0, 1]``, fraction of the stability limit used.
        rotation_iterations: the cap on the 3D rotation-extraction iterations per
            element and sub-step (warm started; each stops once converged to
            ``ROTATION_TOL``); the solves that hit it are counted in
            :attr:`rotation_cap_hits`.
        pinned: vertices held still (a clamp, or a prescribed displacement): vertex
            ids (a sequence of distinct integers in ``[0, V)``) or a boolean mask of
            length ``V``. A pinned vertex gets no force, gravity or drag, and neither
            the manipulator nor the self-contact moves it (inverse mass 0, which the
            kernels treat as kinematic); its velocity is kept at zero, so it stays
            where :meth:`reset` (the rest position) or :meth:`set_positions` puts it
            (place it outside the floor and walls: a half-plane still projects any
            vertex out of itself). Default: none.
        manipulator: :class:`Manipulator` or ``None``. It is resolved against every
            element side (2D) or face (3D, :func:`~gradelastic_env.sim.faces.conforming_faces`),
            not only the surface, so it cannot get inside the body; in 3D its
            ``shape`` may be ``"cylinder"`` (a vertical cylinder, for a table scene).
        parallel: use the ``prange`` kernels (``NUMBA_NUM_THREADS`` sets the threads).
        self_contact: keep the body from passing through itself: no element pressed
            inside out, no surface vertex through a surface edge (3D: triangle)
            (:mod:`gradelastic_env.sim.self_contact`,
            :mod:`gradelastic_env.sim.self_contact_3d`); ``None`` (default) means on,
            in 2D and 3D. In 2D the manipulator is also resolved against every element
            side, not only the surface
            (:func:`~gradelastic_env.sim.contact.element_sides`), so it cannot get
            inside the body.
        energy_blowup: divergence when the elastic energy exceeds this factor times
            the energy scale of the step (see :meth:`energy_limit`).
        max_substeps: the most sub-steps one control step may take (an integer >=
            1). A world whose stability bound needs more for ``control_dt`` refuses
            at construction (``ValueError`` naming what drives the count), and
            :meth:`step` refuses a longer ``control_dt`` the same way, instead of
            running for minutes. Within a step the count also grows with the body's
            speed, so that no vertex moves more than half of ``min(manipulator
            radius, voxel)`` per sub-step (:data:`~gradelastic_env.sim.stepping.TRAVEL_FRACTION`:
            a fast body cannot pass through the circle; in 3D with self-contact at most
            ``SELF_CONTACT_TRAVEL_3D`` voxels, so that two parts of the body cannot pass
            each other's contact thickness); a body too fast for even
            ``max_substeps`` is a divergence (:class:`SimulationDiverged`, rolled back).

    Between steps, :meth:`set_material` gives the body another density, stiffness or
    volume stiffness and :meth:`set_contact` other friction or another manipulator
    radius (domain randomisation: each copy of a
    :class:`~gradelastic_env.sim.batch.WorldBatch` may have its own). SI materials
    (Young's modulus, Poisson ratio) map onto ``stiffness`` and ``volume_stiffness`` by
    :func:`gradelastic_env.sim.materials.model_parameters`.
    """

    volume_stiffness = _coefficient(COEF_VOLUME, "The volume energy's stiffness (see above).")
    table_friction = _coefficient(COEF_TABLE_FRICTION, "The table's deceleration μ g.")
    dt_max = _coefficient(COEF_DT_MAX, "The stable sub-step [s] (DESIGN.md §3).")
    _travel = _coefficient(COEF_TRAVEL, "The farthest a vertex may move in one sub-step.")
    _collapse_energy = _coefficient(COEF_COLLAPSE, "Energy of every element collapsed.")
    _mass_total = _coefficient(COEF_MASS_TOTAL, "The body's mass.")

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
        volume_stiffness: float = 0.0,
        plasticity: Plasticity | None = None,
        control_dt: float = 1.0 / 30.0,
        safety_factor: float = 0.5,
        rotation_iterations: int = ROTATION_ITERATIONS,
        manipulator: Manipulator | None = None,
        pinned: Sequence[int] | np.ndarray = (),
        parallel: bool = False,
        energy_blowup: float = 1e3,
        self_contact: bool | None = None,
        max_substeps: int = DEFAULT_MAX_SUBSTEPS,
    ):
        # the per-copy numbers (a row of a batch's stacked array once allocated)
        self._coeffs = np.zeros(N_COEFFS)
        self._init_surroundings(
            mesh, gravity=gravity, floor=floor, floor_friction=floor_friction, walls=walls,
            table_friction=table_friction, table_drag=table_drag, damping=damping,
            control_dt=control_dt, safety_factor=safety_factor, manipulator=manipulator,
            energy_blowup=energy_blowup)
        self._mirror_manipulator()
        self.volume_stiffness = checks.non_negative("volume_stiffness", volume_stiffness)
        if plasticity is not None and not isinstance(plasticity, Plasticity):
            raise checks.ParameterError("plasticity", "a Plasticity or None", plasticity)
        self.plasticity = plasticity
        self.rotation_iterations = checks.integer("rotation_iterations", rotation_iterations, 1)
        self.max_substeps = checks.integer("max_substeps", max_substeps, 1)
        self.parallel = checks.boolean("parallel", parallel)
        self_contact = checks.boolean("self_contact", self_contact, allow_none=True)
        self.self_contact = True if self_contact is None else self_contact
        self.pinned = _pinned_vertices(pinned, mesh.n_vertices)
        self._pack_mesh(mesh)
        self._inv_mass[self.pinned] = 0.0
        self._allocate()
        self.reset()
        self._set_bounds(self._bounds(self._k, self._inv_mass, self._mass_share,
                                      self.volume_stiffness, self.manipulator))
        self._check_substeps(*self.substeps_for(self.control_dt))

    def _bounds(self, k: np.ndarray, inv_mass: np.ndarray, mass_share: np.ndarray,
                volume_stiffness: float, manipulator: Manipulator | None) -> dict:
        """The stability bounds of this body with the element stiffnesses ``k``, the
        masses and the manipulator given (:mod:`~gradelastic_env.sim.stepping`): the
        material's own sub-step, with the manipulator's no-tunnelling bound, the travel
        bound, the collapse energy."""
        mesh, h = self.mesh, self.mesh.voxel_size
        omega = max_frequency(self._verts, k[mesh.entry_element], inv_mass,
                              volume_entry_stiffness(self._offsets, self._q0, k, volume_stiffness))
        damping_rate = max_damping_rate(self._verts, mass_share[mesh.entry_element], inv_mass)
        gamma = self.damping * damping_rate + self.table_drag
        travel = travel_bound(h, manipulator)
        if self.self_contact and self.dim == 3:
            # two surface vertices closing at twice this in a sub-step stay on each
            # other's outward side, so the contact catches them (SELF_CONTACT_TRAVEL_3D)
            travel = min(travel, SELF_CONTACT_TRAVEL_3D * h)
        # every element collapsed to its centre: ½ k_e Σ|q|², and (J = 0) the volume
        # energy ½ κ_e = ½ volume_stiffness k_e Σ|q|²
        collapse = float(0.5 * np.sum(k[mesh.entry_element] * np.sum(self._q0**2, axis=1)))
        if volume_stiffness > 0.0:
            collapse *= 1.0 + volume_stiffness
        return {"_omega": omega, "_damping_rate": damping_rate,
                "_dt_material": stable_dt(omega, gamma, self.safety_factor, None, h),
                "dt_max": stable_dt(omega, gamma, self.safety_factor, manipulator, h),
                "_travel": travel, "_collapse_energy": collapse}

    def _set_bounds(self, bounds: dict) -> None:
        for name, value in bounds.items():
            setattr(self, name, value)

    def _mirror_manipulator(self) -> None:
        m = self.manipulator
        self._coeffs[COEF_RADIUS] = 0.0 if m is None else float(m.radius)
        self._coeffs[COEF_MANIPULATOR_FRICTION] = 0.0 if m is None else float(m.friction)

    # --- the material and the contact, changed between steps --------------------------

    def set_material(self, *, density: float | None = None, stiffness: float | None = None,
                     volume_stiffness: float | None = None) -> None:
        """Give the body another material (``None`` keeps a value): the mesh's
        ``density`` and ``stiffness`` (its masses and element stiffnesses, re-lumped as
        :meth:`Mesh.with_material` does, so the world is the one built on that mesh)
        and the ``volume_stiffness``. The sub-step bound follows the material; the
        state is kept. A material whose ``control_dt`` needs more than
        ``max_substeps`` sub-steps is refused (``ValueError``, nothing changed), as
        at construction."""
        material, _, bounds = self._candidate(density, stiffness, volume_stiffness, None, None)
        if material is None:
            return
        mesh, k, mass, inv_mass, mass_share, vs = material
        self.mesh = mesh
        np.copyto(self._k, k)
        np.copyto(self._mass, mass)
        np.copyto(self._inv_mass, inv_mass)
        np.copyto(self._mass_share, mass_share)
        np.copyto(self._sc_gate, gate_energies(k, self._offsets, self._q0))
        self._mass_total = float(mass.sum())
        self.volume_stiffness = vs
        self._set_bounds(bounds)
        self._summary = None  # the energies changed: the next step measures them

    def set_contact(self, *, table_friction: float | None = None,
                    floor_friction: float | None = None,
                    manipulator_radius: float | None = None,
                    manipulator_friction: float | None = None) -> None:
        """Other friction or another manipulator radius (``None`` keeps a value): the
        table's ``table_friction`` (μ g), the floor's Coulomb ``floor_friction`` (a
        world with a floor), the manipulator's ``radius`` and ``friction`` (a world
        with one). The sub-step and travel bounds follow the radius; refused
        (``ValueError``, nothing changed) past ``max_substeps``, as at construction."""
        if table_friction is not None:
            table_friction = checks.non_negative("table_friction", table_friction)
        if floor_friction is not None:
            if not self._has_floor:
                raise checks.ParameterError("floor_friction", "None (this world has no floor)",
                                            floor_friction)
            try:
                floor = dataclasses.replace(self.planes[0], friction=floor_friction)
            except checks.ParameterError as exc:
                raise exc.renamed("floor_friction") from None
        _, m, bounds = self._candidate(None, None, None, manipulator_radius,
                                       manipulator_friction)
        if table_friction is not None:
            self.table_friction = table_friction
        if floor_friction is not None:
            self.planes = (floor,) + self.planes[1:]
            self._plane_friction[0] = floor.friction
        if m is not self.manipulator:
            self.manipulator = m
            self._mirror_manipulator()
            self._set_bounds(bounds)

    def substeps_with(self, *, density: float | None = None, stiffness: float | None = None,
                      volume_stiffness: float | None = None,
                      manipulator_radius: float | None = None) -> int:
        """The sub-steps of ``control_dt`` with that material and manipulator radius
        (``None``: this world's), without setting them; raises what
        :meth:`set_material` and :meth:`set_contact` would (past ``max_substeps``)."""
        _, _, bounds = self._candidate(density, stiffness, volume_stiffness,
                                       manipulator_radius, None)
        return substeps_for(self.control_dt, bounds["dt_max"])[0]

    def _candidate(self, density, stiffness, volume_stiffness, manipulator_radius,
                   manipulator_friction):
        """``(material, manipulator, bounds)`` of the world with these values (``None``:
        its own), checked, the sub-steps of ``control_dt`` within ``max_substeps``:
        ``material`` is ``(mesh, k, mass, inv_mass, mass_share, volume_stiffness)`` or
        ``None`` (unchanged)."""
        material = None
        k, inv_mass, mass_share = self._k, self._inv_mass, self._mass_share
        vs = self.volume_stiffness
        if density is not None or stiffness is not None or volume_stiffness is not None:
            if density is not None:
                density = checks.positive("density", density)
            if stiffness is not None:
                stiffness = checks.positive("stiffness", stiffness)
            if volume_stiffness is not None:
                vs = checks.non_negative("volume_stiffness", volume_stiffness)
            mesh = self.mesh.with_material(density=density, stiffness=stiffness)
            k = np.ascontiguousarray(mesh.element_stiffness, dtype=np.float64)
            mass = np.asarray(mesh.vertex_mass, dtype=np.float64)
            inv_mass = np.where(mass > 0, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)
            inv_mass[self.pinned] = 0.0  # pinned vertices stay pinned
            mass_share = mesh.density * np.asarray(mesh.element_volume) / np.diff(self._offsets)
            material = (mesh, k, mass, inv_mass, mass_share, vs)
        m = self.manipulator
        if manipulator_radius is not None or manipulator_friction is not None:
            if m is None:
                name, value = (("manipulator_radius", manipulator_radius)
                               if manipulator_radius is not None
                               else ("manipulator_friction", manipulator_friction))
                raise checks.ParameterError(name, "None (this world has no manipulator)", value)
            try:
                m = dataclasses.replace(
                    m, radius=m.radius if manipulator_radius is None else manipulator_radius,
                    friction=m.friction if manipulator_friction is None else manipulator_friction)
            except checks.ParameterError as exc:
                raise exc.renamed({"Manipulator.radius": "manipulator_radius",
                                   "Manipulator.friction": "manipulator_friction"}.get(
                                       exc.name, exc.name)) from None
        bounds = self._bounds(k, inv_mass, mass_share, vs, m)
        n, dt = substeps_for(self.control_dt, bounds["dt_max"])
        self._check_substeps(n, dt, bounds, m)
        return material, m, bounds

    def _check_substeps(self, n: int, dt: float, bounds: dict | None = None,
                        manipulator: Manipulator | None = None) -> None:
        """Refuse a control step that needs more than ``max_substeps`` sub-steps,
        naming what sets the sub-step: the stiffest element for its mass (the
        material's stiffness and density, the voxel size) or the manipulator's speed
        (``bounds`` and ``manipulator``: those of a material or manipulator not yet
        set; default this world's)."""
        if n <= self.max_substeps:
            return
        h = self.mesh.voxel_size
        dt_material = self._dt_material if bounds is None else bounds["_dt_material"]
        m = self.manipulator if manipulator is None else manipulator
        dt_manipulator = stable_dt(0.0, 0.0, 1.0, m, h)  # inf without one
        if dt_manipulator < dt_material:
            driver = (f"the manipulator's max_speed={m.max_speed:g} (a quarter "
                      f"of min(radius, voxel) per sub-step: {dt_manipulator:.3g} s)")
        else:
            driver = (f"the stiffest element for its mass (stiffness, density and voxel size "
                      f"{h:.3g}: {dt_material:.3g} s)")
        raise ValueError(
            f"control_dt={dt * n:.4g} s needs {n} sub-steps, above max_substeps="
            f"{self.max_substeps}; the sub-step is set by {driver}. Lower the stiffness or "
            "control_dt, raise the density or the voxel size, slow the manipulator, or "
            "allow more with max_substeps")

    # --- construction ----------------------------------------------------------------

    def _pack_mesh(self, mesh: Mesh) -> None:
        """The mesh's constant arrays, as the kernels take them."""
        d = self.dim
        if self.manipulator is not None:
            # the manipulator meets every element side (2D) or face (3D), the surface
            # first, so that it cannot get inside the body
            if d == 2:
                self._surface = element_sides(mesh.element_offsets, mesh.element_vertices,
                                              mesh.surface_edges)
                self._n_surface = len(mesh.surface_edges)
            else:
                faces = conforming_faces(mesh)
                self._surface = faces.triangles
                self._n_surface = faces.n_surface
            self._shape = MANIPULATOR_SHAPES.index(self.manipulator.shape)
        else:
            self._surface = np.zeros((0, d), dtype=np.int64)
            self._n_surface = 0
            self._shape = 0
        self._offsets = np.ascontiguousarray(mesh.element_offsets, dtype=np.int64)
        self._verts = np.ascontiguousarray(mesh.element_vertices, dtype=np.int64)
        self._vinc_offsets = np.ascontiguousarray(mesh.vertex_incidence_offsets, dtype=np.int64)
        self._vinc = np.ascontiguousarray(mesh.vertex_incidence, dtype=np.int64)
        self._k = np.ascontiguousarray(mesh.element_stiffness, dtype=np.float64)
        self._init_mass(mesh.vertex_mass)
        counts = np.diff(self._offsets)
        self._mass_share = mesh.density * np.asarray(mesh.element_volume) / counts
        self._q0 = np.array(mesh.element_rest_offsets, dtype=np.float64)
        self._rest_det = rest_determinants(self._offsets, self._q0)
        self._extent = float(np.linalg.norm(np.ptp(np.asarray(mesh.rest_positions), axis=0)))
        self._extent += mesh.voxel_size
        self._rest = np.ascontiguousarray(mesh.rest_positions, dtype=np.float64)
        self._element_body = np.ascontiguousarray(mesh.element_body, dtype=np.int64)
        self._vertex_body = np.ascontiguousarray(mesh.vertex_body, dtype=np.int64)
        # each body's first element: the warm start of its shared rotation
        self._body_first = np.unique(self._element_body, return_index=True)[1].astype(np.int64)
        self._body_collapse = np.bincount(  # each body's share of the collapse energy
            self._element_body[mesh.entry_element], minlength=len(self._body_first),
            weights=0.5 * self._k[mesh.entry_element] * np.sum(self._q0**2, axis=1)
        ) * (1.0 + self.volume_stiffness)
        # each body's shear-wave transit, extent / sqrt(E/rho) (E V = 2 x its collapse
        # energy without the volume term, rho V its mass): how long a fold must hold
        # against the floors before it counts as stuck (see _after_step_tangled)
        n_b = len(self._body_first)
        body_mass = np.bincount(self._vertex_body, weights=np.asarray(mesh.vertex_mass),
                                minlength=n_b)
        rest = np.asarray(mesh.rest_positions)
        body_extent = np.array([np.linalg.norm(np.ptp(rest[self._vertex_body == b], axis=0))
                                for b in range(n_b)])
        self._body_transit = body_extent * np.sqrt(
            body_mass * (1.0 + self.volume_stiffness) / (2.0 * self._body_collapse))
        # self-contact: the surface and the element pairs it checks (empty when off).
        # 2D: surface edges and each vertex's opposite side (pair_entries (P, 3));
        # 3D: surface triangles and the floored tetrahedra (P, 4)
        if self.self_contact and d == 2:
            self._sc_edges = np.ascontiguousarray(mesh.surface_edges, dtype=np.int64)
            self._sc_verts = np.ascontiguousarray(mesh.surface_vertices, dtype=np.int64)
            self._sc_pair_offsets, self._sc_pair_entries = opposite_entries(
                mesh.rest_positions, self._offsets, self._verts)
        elif self.self_contact:
            self._sc_edges = np.ascontiguousarray(surface_triangles(mesh.surface_faces))
            self._sc_verts = np.ascontiguousarray(mesh.surface_vertices, dtype=np.int64)
            self._sc_pair_offsets, self._sc_pair_entries = tetrahedra(mesh)
        else:
            self._sc_edges = np.zeros((0, d), dtype=np.int64)
            self._sc_verts = np.zeros(0, dtype=np.int64)
            self._sc_pair_offsets = np.zeros(mesh.n_elements + 1, dtype=np.int64)
            self._sc_pair_entries = np.zeros((0, d + 1), dtype=np.int64)
        self._sc_gate = gate_energies(self._k, self._offsets, self._q0)
        h = mesh.voxel_size
        self._sc_thickness = SELF_CONTACT_THICKNESS * h
        self._sc_margin = SELF_CONTACT_MARGIN * h
        self._sc_exclude = (SELF_CONTACT_EXCLUDE if d == 2 else SELF_CONTACT_EXCLUDE_3D) * h

    def _allocate(self, storage=None) -> None:
        """State and workspaces, allocated once, and the kernel's bundles over them
        (those that hold only arrays and constants; the others are built per step).

        ``storage(name, shape, dtype)`` gives each array that is this world's own
        (default: a new zeroed array); a :class:`~gradelastic_env.sim.batch.WorldBatch`
        passes rows of its stacked arrays, so that one kernel call steps every copy.
        The step's bookkeeping (time, the measured summary, the energy budget, the
        touching flag, the rotation cap hits) lives in two small arrays for the same
        reason (:attr:`time` and the properties below read them)."""
        mesh, d = self.mesh, self.dim
        E, nnz = mesh.n_elements, len(self._verts)
        new = storage or (lambda name, shape, dtype=np.float64: np.zeros(shape, dtype))
        # The material's arrays and the per-copy numbers (COEF_*) are this world's own
        # too: a batch's copies may each have another material, friction or manipulator
        # radius (set_material, set_contact), in the same kernel call.
        for name in _MATERIAL_ROWS:
            value = getattr(self, "_" + name)
            row = new(name, value.shape, value.dtype)
            row[...] = value
            setattr(self, "_" + name, row)
        self._rot_width = 1 if d == 2 else 4
        self._x = new("x", (mesh.n_vertices, d))
        self._v = new("v", (mesh.n_vertices, d))
        self._rot = new("rot", (E, self._rot_width))
        self._q = new("q", (nnz, d))
        self._entry_force = new("entry_force", (nnz, d))
        self._elem_energy = new("elem_energy", (E,))
        self._rot_scratch = new("rot_scratch", (E, self._rot_width))
        # per element: 3D rotation solves of the last step that hit the iteration cap
        self._rot_cap_hits = new("rot_cap_hits", (E,), np.int64)
        self._force_step = new("force_step", (d,))
        self._force_sum = new("force_sum", (d,))
        center, mvel = new("center", (d,)), new("mvel", (d,))
        center[:] = self._center  # checked by the surroundings
        self._center, self._mvel = center, mvel
        self._near = new("near", self._surface.shape, np.int64)  # sides (faces) within reach
        # the broad phase: the surface sorted along each axis (2D), by grid cell (3D)
        n_s, sorts = len(self._sc_verts), 2 if d == 2 else 1
        self._sc_order = new("sc_order", (n_s, sorts), np.int64)
        self._sc_order[:] = np.arange(n_s, dtype=np.int64)[:, None]
        self._sc_keys = new("sc_keys", (n_s, sorts))
        self._sc_ref = new("sc_ref", (n_s, d))
        self._sc_cand = new("sc_cand", (4 * n_s + 16, 2), np.int64)
        self._sc_status = new("sc_status", (5,), np.int64)  # valid, count, overflows, tangled,
        # sub-steps whose constraints were left unresolved
        # tangled states, per connected body (gradelastic_env.sim.tangled)
        n_bodies = int(self._element_body.max()) + 1
        self._body_tangled = new("body_tangled", (n_bodies,), np.int64)
        # the bodies the manipulator let go of that still swing (see _after_step_tangled)
        self._body_watch = np.zeros(n_bodies, dtype=bool)
        self._stuck_from = np.full(n_bodies, np.nan)  # since when a watched body's fold holds
        self._stuck_last = np.full(n_bodies, -np.inf)  # and when it was last seen holding
        self._rot_acc = new("rot_acc", (n_bodies, 9))
        self._clock = new("clock", (CLOCK_BUDGET + 1,))
        self._flags = new("flags", (FLAG_CAP_HITS + 1,), np.int64)
        self._backup: WorldState | None = None
        self._summary = None
        # Energy budget since the state was last set from outside (see step()).
        self._budget = math.inf
        self.time = 0.0
        self._state = (self._x, self._v, self._rot, self._q)
        self._body = (self._offsets, self._verts, self._q0, self._k, self._mass_share,
                      self._rest_det, self._vinc_offsets, self._vinc, self._inv_mass, self._mass)
        self._work = (self._entry_force, self._elem_energy, self._rot_scratch,
                      self._rot_cap_hits)
        self._tangles = (self._element_body, self._body_tangled, self._body_first, self._rot_acc,
                         self._vertex_body)

    # The step's bookkeeping, in self._clock and self._flags (see _allocate).
    @property
    def time(self) -> float:
        """World time [s]."""
        return float(self._clock[CLOCK_TIME])

    @time.setter
    def time(self, value: float) -> None:
        self._clock[CLOCK_TIME] = value

    @property
    def _summary(self) -> tuple[float, float, float] | None:
        """``(elastic, kinetic, vmax)`` of the current state, as the last step's kernel
        returned them; None after anything that changes the state from outside."""
        if not self._flags[FLAG_SUMMARY]:
            return None
        c = self._clock
        return c[CLOCK_ELASTIC], c[CLOCK_KINETIC], c[CLOCK_VMAX]

    @_summary.setter
    def _summary(self, value) -> None:
        if value is None:
            self._flags[FLAG_SUMMARY] = 0
            return
        c = self._clock
        c[CLOCK_ELASTIC], c[CLOCK_KINETIC], c[CLOCK_VMAX] = value
        self._flags[FLAG_SUMMARY] = 1

    @property
    def _budget(self) -> float:
        return self._clock[CLOCK_BUDGET]

    @_budget.setter
    def _budget(self, value: float) -> None:
        self._clock[CLOCK_BUDGET] = value

    @property
    def _touching(self) -> bool:
        """The manipulator touched the body in the last step."""
        return bool(self._flags[FLAG_TOUCHING])

    @_touching.setter
    def _touching(self, value: bool) -> None:
        self._flags[FLAG_TOUCHING] = value

    @property
    def rotation_cap_hits(self) -> int:
        """3D rotation solves of the last step that hit the iteration cap (see
        :attr:`StepResult.rotation_cap_hits`)."""
        return int(self._flags[FLAG_CAP_HITS])

    @rotation_cap_hits.setter
    def rotation_cap_hits(self, value: int) -> None:
        self._flags[FLAG_CAP_HITS] = value

    def _manipulator_bundle(self) -> tuple:
        m = self.manipulator
        return (m is not None, self._center, self._mvel, 0.0 if m is None else float(m.radius),
                0.0 if m is None else float(m.friction), self._surface, self._n_surface,
                self._near, self._force_step, self._force_sum, self._shape)

    def _surroundings(self) -> tuple:
        # built per step, from the attributes: a caller may change the table's
        # friction between steps (the stability sweep lifts the body off the table)
        return (self._gravity_arr, self.gravity is not None, self.table_drag,
                self.table_friction, self._plane_normal, self._plane_offset,
                self._plane_friction)

    def _material(self, dt: float) -> tuple:
        p = self.plasticity
        return (self.damping, self.volume_stiffness, p is not None,
                0.0 if p is None else float(p.yield_strain),
                0.0 if p is None else float(p.creep) * dt,
                1.0 if p is None else float(p.cap),
                self.rotation_iterations, ROTATION_TOL)

    def _self_contact_bundle(self) -> tuple:
        # built per step: the candidate list grows when it overflows
        return (self.self_contact, self._sc_gate, self._sc_pair_offsets, self._sc_pair_entries,
                self._rest, self._sc_edges, self._sc_verts, self._sc_order, self._sc_keys,
                self._sc_ref, self._sc_cand, self._sc_status, self._sc_thickness,
                self._sc_margin, self._sc_exclude)

    # --- state -----------------------------------------------------------------------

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
        self._body_tangled[:] = 0
        self._unwatch()
        self._touching = False
        self._sync_backup_rest_offsets()

    def _sync_backup_rest_offsets(self) -> None:
        # Without plasticity only reset/set_state change the rest offsets, so step()
        # does not copy them into its rollback backup (megabytes on a large mesh):
        # they are synced here instead.
        if self._backup is not None and self.plasticity is None:
            np.copyto(self._backup.rest_offsets, self._q)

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
            tangled=bool(self._sc_status[_TANGLED]),
            touching=self._touching,
            tangled_bodies=self._body_tangled.astype(bool),
        )

    def set_state(self, state: WorldState) -> None:
        """Restore a state from :meth:`get_state` (copied in; shapes are checked first,
        so a bad state changes nothing)."""
        if not isinstance(state, WorldState):
            raise checks.ParameterError("state", "a WorldState", type(state))
        pairs = (
            ("positions", self._x),
            ("velocities", self._v),
            ("rotations", self._rot),
            ("rest_offsets", self._q),
            ("manipulator_position", self._center),
            ("manipulator_velocity", self._mvel),
        )
        sources = []
        for name, dst in pairs:
            src = np.asarray(getattr(state, name))
            if src.shape != dst.shape:
                raise ValueError(f"state.{name} must have shape {dst.shape}, got {src.shape}")
            sources.append(src)
        for (_, dst), src in zip(pairs, sources):
            np.copyto(dst, src)
        self.time = float(state.time)
        self._summary = None
        self._sc_status[:2] = 0
        self._set_tangled_bodies(state)
        self._touching = bool(state.touching)
        if state is not self._backup:  # (a step's retry keeps what it watched)
            self._unwatch()
            self._sync_backup_rest_offsets()

    def _keep_backup(self) -> None:
        """The rollback copy of the state before a step (its arrays reused: no
        allocation per step)."""
        b = self._backup
        if b is None:
            self._backup = self.get_state()
            return
        np.copyto(b.positions, self._x)
        np.copyto(b.velocities, self._v)
        np.copyto(b.rotations, self._rot)
        if self.plasticity is not None:  # otherwise kept in sync on reset/set_state
            np.copyto(b.rest_offsets, self._q)
        np.copyto(b.manipulator_position, self._center)
        np.copyto(b.manipulator_velocity, self._mvel)
        b.time = self.time
        b.tangled = bool(self._sc_status[_TANGLED])
        b.tangled_bodies = self._body_tangled.astype(bool)
        b.touching = self._touching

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
        self._place(positions, velocities)
        self._v[self.pinned] = 0.0
        self._summary = None
        self._sc_status[:2] = 0
        self._body_tangled[:] = 0
        self._sc_status[_TANGLED] = 0
        self._tangle(self._tangled_now())

    # --- tangled states (gradelastic_env.sim.tangled) ----------------------------------

    @property
    def tangled(self) -> bool:
        """Whether a body of the mesh is relaxing from a tangled state (which ones:
        :attr:`tangled_bodies`): a state set from outside (:meth:`set_positions`), or
        left by the manipulator when it stops touching a body, with an element of
        that body inside out or collapsed to below ``TANGLED_VOLUME_FLOOR`` of its
        rest area (volume) (with self-contact: or a fan or opposite-side triangle, in 3D
        a fan or opposite-face tetrahedron, below its floor); or a body the manipulator
        let go of that swings on into such a state and is held there, its constraints
        unresolved, for one shear-wave transit of the body.
        Each element fitting its own rotation, such a start can settle in a local
        minimum of the model's energy that is not the rest shape; so until no
        element of the body is below the floor, each element's own rotation is
        within ``TANGLED_ANGLE`` of it and (with damping) the body is calm (its elastic
        energy and the kinetic energy of its deformation below ``TANGLED_CALM`` of its
        collapse energy: a body let go of while it still swings fast swings back into
        the fold), or until the body has come to rest (kinetic
        energy below ``TANGLED_SETTLED`` times the elastic: a body its surroundings
        hold deformed), and only while the manipulator is out of reach (the shared
        rotation is a way back to the rest shape for a body left alone, not a model
        of contact: a step in which the manipulator may touch the body untangles it
        first), every element of the body has the one rotation that minimises the
        body's energy (:func:`gradelastic_env.sim.tangled.shared_rotations`: each
        body's momentum and angular momentum are kept, and a free body's only resting
        state is the rest shape; the other bodies keep their own rotations). While
        a body is tangled, its plastic creep and its self-contact are off (it must
        pass through itself to recover; the other bodies keep theirs); the volume
        term, an energy, stays on."""
        return bool(self._sc_status[_TANGLED])

    @property
    def tangled_bodies(self) -> np.ndarray:
        """Per connected body (``mesh.element_body``), whether it is :attr:`tangled`."""
        return self._body_tangled.astype(bool)

    def _set_tangled_bodies(self, state: WorldState) -> None:
        flags = getattr(state, "tangled_bodies", None)
        if not state.tangled:
            self._body_tangled[:] = 0
        elif flags is None:  # a state of a world that kept one flag: every body
            self._body_tangled[:] = 1
        else:
            flags = np.asarray(flags, dtype=bool)
            if flags.shape != self._body_tangled.shape:
                raise ValueError(f"state.tangled_bodies must have shape "
                                 f"{self._body_tangled.shape}, got {flags.shape}")
            self._body_tangled[:] = flags
        self._sc_status[_TANGLED] = int(self._body_tangled.any())

    def _tangled_now(self) -> np.ndarray:
        """The bodies whose current state is tangled (a mask)."""
        out = np.zeros(len(self._body_tangled), dtype=np.int64)
        tangled_bodies(self._x, self._offsets, self._verts, self._q, self._element_body,
                       self.self_contact, self._sc_pair_offsets, self._sc_pair_entries, out)
        return out != 0

    def _shared_rotations(self, rot: np.ndarray) -> None:
        shared_rotations(self._x, self._offsets, self._verts, self._q, self._k, rot,
                         self._element_body, self._body_tangled, self._body_first,
                         SHARED_ROTATION_ITERATIONS, ROTATION_TOL, self.rotation_iterations,
                         self._rot_acc)

    def _tangle(self, bodies: np.ndarray) -> None:
        """The ``bodies`` (a mask) enter the tangled state (see :attr:`tangled`)."""
        if not bodies.any():
            return
        self._body_tangled[bodies] = 1
        self._sc_status[_TANGLED] = 1
        self._shared_rotations(self._rot)
        self._summary = None  # the energy changes model: measure it again

    def _untangle(self, bodies: np.ndarray) -> None:
        """The ``bodies`` (a mask) leave the tangled state."""
        if not (bodies & (self._body_tangled != 0)).any():
            return
        self._body_tangled[bodies] = 0
        self._sc_status[_TANGLED] = int(self._body_tangled.any())
        self._sc_status[_VALID] = 0  # a new self-contact candidate list
        self._summary = None  # the energy changes model: measure it again

    def _body_energies(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per body: the elastic energy of the last element pass, the kinetic energy,
        and the kinetic energy of the deformation (less the rigid motion's)."""
        n_b = len(self._body_tangled)
        elastic = np.bincount(self._element_body, weights=self._elem_energy, minlength=n_b)
        kinetic = np.bincount(self._vertex_body, minlength=n_b,
                              weights=0.5 * self._mass * np.einsum("ij,ij->i", self._v, self._v))
        internal = kinetic - rigid_kinetic_energies(self._x, self._v, self._mass,
                                                    self._vertex_body, n_b)
        return elastic, kinetic, internal

    def _calm_scale(self) -> np.ndarray:
        """Per body, the collapse energy that calm is measured against
        (:func:`~gradelastic_env.sim.tangled.calm_bodies`); without damping nothing
        calms a body down, so every body counts as calm (infinite)."""
        if self.damping > 0.0:
            return self._body_collapse
        return np.full_like(self._body_collapse, np.inf)

    def _unwatch(self, bodies=slice(None)) -> None:
        self._body_watch[bodies] = False
        self._stuck_from[bodies] = np.nan
        self._stuck_last[bodies] = -np.inf

    def _after_step_tangled(self, touching: bool, T: float) -> None:
        """After a step of ``T`` seconds: untangle each relaxing body once it may (see
        :attr:`tangled`); tangle the bodies the manipulator has just let go of in a
        tangled state (a kinematic circle pinning a soft body against a wall squeezes
        it through itself), and those it let go of that swing on into one and stay
        stuck in it: tangled with every constraint pass of each sub-step still
        projecting, nothing pressing on the body, for one shear-wave transit of the
        body, before it is calm or at rest (a body thrown fast at a still circle folds
        after it has left it, and its own elastic forces hold the fold against the
        floors; a pressed body's floors also stay unmet for a sub-step or two as it
        springs back, which is not a fold)."""
        if self._sc_status[_TANGLED]:
            elastic, kinetic, internal = self._body_energies()
            self._untangle(untangled_bodies(
                elastic, kinetic, internal, self._calm_scale(), self._x, self._offsets,
                self._verts, self._q, self._rot, self._element_body, self._body_tangled,
                ROTATION_TOL, self.self_contact, self._sc_pair_offsets, self._sc_pair_entries))
        if touching:
            return
        if self._touching:
            self._tangle(self._tangled_now() & (self._body_tangled == 0))
            self._unwatch()
            self._body_watch[:] = self._body_tangled == 0
        elif self._sc_status[_UNRESOLVED] and self._body_watch.any():
            elastic, kinetic, internal = self._body_energies()
            self._unwatch(quiet_bodies(elastic, kinetic, internal, self._calm_scale())
                          | (self._body_tangled != 0))
            held = self._tangled_now() & self._body_watch
            t = self.time
            # a streak holds from one step to the next (a step without unresolved
            # constraints is not looked at: it ends the streak)
            going = held & (self._stuck_last >= t - 1.5 * T)
            self._stuck_from = np.where(held, np.where(going, self._stuck_from, t - T), np.nan)
            self._stuck_last = np.where(held, t, -np.inf)
            stuck = held & (t - self._stuck_from >= self._body_transit)
            stuck &= ~self._bodies_within_reach(T, stuck)
            self._tangle(stuck)
            self._unwatch(stuck)

    def _untangle_within_reach(self, T: float) -> None:
        """Before a step of ``T`` seconds: untangle the tangled bodies the manipulator
        may touch in it (the shared rotation is no model of contact), and watch them
        (see :meth:`_after_step_tangled`): they are let go of in a tangled state."""
        reach = self._bodies_within_reach(T)
        self._untangle(reach)
        self._body_watch |= reach

    def _bodies_within_reach(self, T: float, bodies: np.ndarray | None = None) -> np.ndarray:
        """The tangled bodies (or those of the mask ``bodies``) the manipulator can
        touch within ``T`` seconds (a mask)."""
        reach = np.zeros(len(self._body_tangled), dtype=bool)
        m = self.manipulator
        if m is None:
            return reach
        # a cylinder reaches any height: its reach is in the horizontal plane
        axes = 2 if m.shape == "cylinder" else self.dim
        for b in np.flatnonzero(self._body_tangled if bodies is None else bodies):
            reach[b] = manipulator_within_reach(self._x[self._vertex_body == b, :axes],
                                                self._center[:axes], m.radius, m.max_speed, T,
                                                self.mesh.voxel_size)
        return reach

    # --- energies --------------------------------------------------------------------

    def elastic_energy(self) -> float:
        """``Σ_e k_e/2 Σ_i |x_i - g_i|²`` (plus the volume energy ``Σ_e ½ κ_e (J_e - 1)²``
        with ``volume_stiffness > 0``) now (does not change the state); while
        :attr:`tangled`, with the shared rotation."""
        if self._sc_status[_TANGLED]:
            rot = self._rot.copy()
            self._shared_rotations(rot)
            return float(element_energy(self._x, self._offsets, self._verts, self._q,
                                        self._k, rot, self._rot_scratch, 0, ROTATION_TOL,
                                        True, self.volume_stiffness))
        return float(element_energy(self._x, self._offsets, self._verts, self._q, self._k,
                                    self._rot, self._rot_scratch,
                                    self.rotation_iterations, ROTATION_TOL, False,
                                    self.volume_stiffness))

    def _step_limit(self, T: float) -> tuple[float, float, float]:
        """``(limit, budget, vmax)`` of the energy guard for a step of ``T`` seconds,
        with the fastest vertex's speed at the start.

        :meth:`energy_limit` is relative to the energy at the start of this step, so
        on its own it lets a slow blow-up (x10 per step, say) raise its own limit step
        after step. It is therefore also capped by a budget that only grows
        additively: the scale when the state was last set from outside, plus what
        gravity and the manipulator can add in each step since. A non-finite start
        gives the limit -1 (the kernel stops at once)."""
        summary = self._summary
        if summary is None:  # the state was set from outside: measure it
            e0, k0, vmax0 = self.elastic_energy(), self.kinetic_energy(), self._vmax()
        else:  # what the last step's kernel measured on this very state
            e0, k0, vmax0 = summary
        limit, budget = guard_limit(self.energy_blowup, self._collapse_energy, e0, k0,
                                    self._energy_input(T, vmax0),
                                    self._energy_input(T, vmax0, False), self._budget,
                                    summary is None)
        return limit, budget, vmax0

    # --- stepping --------------------------------------------------------------------

    def step(self, control_dt: float | None = None) -> StepResult:
        """Advance by ``control_dt`` seconds (default ``self.control_dt``).

        The step runs at least :meth:`substeps_for` sub-steps, more when the body is
        fast: no vertex may move more than the travel bound (half of
        ``min(manipulator radius, voxel)``; 3D with self-contact at most
        ``SELF_CONTACT_TRAVEL_3D`` voxels) in one sub-step, planned from the speed at
        the start and redone from the start of the step with more sub-steps if a
        vertex got faster during it. Raises ``ValueError`` (nothing changed) if
        ``control_dt`` needs more than ``max_substeps`` by the stability bound, and
        :class:`SimulationDiverged` (state rolled back) on a non-finite value, an
        energy blow-up, or a body too fast for ``max_substeps``.
        """
        n_sub, dt = self.substeps_for(control_dt)
        self._check_substeps(n_sub, dt)
        T = n_sub * dt
        if self._sc_status[_TANGLED]:
            self._untangle_within_reach(T)
        self._keep_backup()
        limit, budget, vmax0 = self._step_limit(T)
        self._summary = None
        n_sub = min(self.max_substeps, max(n_sub, self._substeps_to_travel(T, vmax0)))
        while True:
            dt = T / n_sub
            self._force_sum.fill(0.0)
            self._rot_cap_hits.fill(0)
            self._sc_status[_UNRESOLVED] = 0
            args = (n_sub, dt, limit, self._travel, self._state, self._body, self._material(dt),
                    self._surroundings(), self._manipulator_bundle(),
                    self._self_contact_bundle(), self._work, self._tangles)
            if self.parallel:
                out = advance_parallel(*args, thread_count())
            else:
                out = advance(*args)
            if self._sc_status[_OVERFLOW]:
                # A self-contact candidate list overflowed, so pairs went unchecked: room
                # for twice as many and the step again from its start (the same result
                # as a world that had the room from the start).
                self._sc_cand = np.zeros((2 * len(self._sc_cand), 2), dtype=np.int64)
                self.set_state(self._backup)
                self._sc_status[_OVERFLOW] = 0
                continue
            fastest = out[8]
            if fastest * dt > self._travel:  # (the kernel stopped at that sub-step)
                # a vertex got faster than the sub-step allows: the step again with
                # enough sub-steps for that speed (or a divergence at the cap)
                self.set_state(self._backup)
                if n_sub >= self.max_substeps:
                    raise SimulationDiverged(
                        f"a vertex moved {fastest * dt / self.mesh.voxel_size:.3g} voxels in one "
                        f"sub-step at max_substeps={self.max_substeps} (speed {fastest:.3g}); "
                        "the state before this control step was restored",
                        substep=n_sub, reason="body too fast for max_substeps")
                n_sub = min(self.max_substeps, max(n_sub + 1, self._substeps_to_travel(T, fastest)))
                continue
            break
        done, energy, contacts, end_energy, finite, kinetic, potential, vmax, fastest = out
        self._check_diverged(limit, n_sub, dt, done, energy, end_energy, finite)
        self.rotation_cap_hits = int(self._rot_cap_hits.sum())
        self.time += T
        self._summary = (end_energy, kinetic, vmax)
        self._budget = budget
        touching = contacts > 0
        self._after_step_tangled(touching, T)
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
            rotation_cap_hits=self.rotation_cap_hits,
        )

    def _substeps_to_travel(self, T: float, speed: float) -> int:
        """Sub-steps that keep a vertex at ``speed`` within the travel bound."""
        return substeps_to_travel(T, speed, self._travel)

    def _check_diverged(self, limit, n_sub, dt, done, energy, end_energy, finite) -> None:
        """Roll back and raise :class:`SimulationDiverged` if the step failed."""
        reason = ""
        if limit < 0.0:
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

    def __repr__(self) -> str:
        return (f"World(dim={self.dim}, elements={self.mesh.n_elements}, "
                f"vertices={self.mesh.n_vertices}, dt_max={self.dt_max:.3g}, "
                f"planes={len(self.planes)}, manipulator={self.manipulator is not None})")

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

import math
from collections.abc import Sequence

import numpy as np
from numba import get_num_threads

from . import checks
from .advance import advance, advance_parallel
from .base import WorldBase
from .contact import element_sides, surface_triangles
from .elastic import element_energy, rest_determinants, shared_rotation
from .mesh import Mesh
from .self_contact import gate_energies, opposite_entries
from .settings import HalfPlane, Manipulator, Plasticity
from .state import SimulationDiverged, StepResult, WorldState
from .stepping import max_damping_rate, max_frequency, stable_dt
from .tangled import (
    SHARED_ROTATION_ITERATIONS,
    is_tangled,
    manipulator_within_reach,
    may_untangle,
)

__all__ = [
    "World",
    "WorldState",
    "StepResult",
    "HalfPlane",
    "Plasticity",
    "Manipulator",
    "SimulationDiverged",
    "ROTATION_TOL",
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

# The status array of the self-contact kernels: list valid, candidate count,
# overflows, tangled (the flag of gradelastic_env.sim.tangled rides along).
_VALID, _COUNT, _OVERFLOW, _TANGLED = 0, 1, 2, 3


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
        volume_blend: ``[0, 1)``, how much of the element's volume-keeping linear fit
            is blended into its goal positions (0: off; the paper's §2.6 blend, not
            a Poisson ratio).
        plasticity: :class:`Plasticity` or ``None`` (elastic).
        control_dt: default length [s] of :meth:`step`.
        safety_factor: ``(0, 1]``, fraction of the stability limit used.
        rotation_iterations: 3D rotation-extraction iterations per sub-step (warm
            started; stops earlier once converged).
        manipulator: :class:`Manipulator` or ``None``.
        parallel: use the ``prange`` kernels (``NUMBA_NUM_THREADS`` sets the threads).
        self_contact: keep the body from passing through itself: no element pressed
            inside out, no surface vertex through a surface edge
            (:mod:`gradelastic_env.sim.self_contact`); ``None`` (default): on in 2D,
            off in 3D, where it is not implemented (``True`` raises). In 2D the
            manipulator is also resolved against every element side, not only the
            surface (:func:`~gradelastic_env.sim.contact.element_sides`), so it cannot
            get inside the body.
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
        volume_blend: float = 0.0,
        plasticity: Plasticity | None = None,
        control_dt: float = 1.0 / 30.0,
        safety_factor: float = 0.5,
        rotation_iterations: int = 4,
        manipulator: Manipulator | None = None,
        parallel: bool = False,
        energy_blowup: float = 1e3,
        self_contact: bool | None = None,
    ):
        self._init_surroundings(
            mesh, gravity=gravity, floor=floor, floor_friction=floor_friction, walls=walls,
            table_friction=table_friction, table_drag=table_drag, damping=damping,
            control_dt=control_dt, safety_factor=safety_factor, manipulator=manipulator,
            energy_blowup=energy_blowup)
        d = self.dim
        self.volume_blend = checks.in_range("volume_blend", volume_blend, 0.0, 1.0, high_open=True)
        if plasticity is not None and not isinstance(plasticity, Plasticity):
            raise checks.ParameterError("plasticity", "a Plasticity or None", plasticity)
        self.plasticity = plasticity
        self.rotation_iterations = checks.integer("rotation_iterations", rotation_iterations, 1)
        self.parallel = checks.boolean("parallel", parallel)
        self_contact = checks.boolean("self_contact", self_contact, allow_none=True)
        if self_contact is None:
            self_contact = d == 2
        if self_contact and d != 2:
            raise ValueError("self_contact=True is implemented for 2D bodies only; "
                             "use None or False in 3D")
        self.self_contact = self_contact
        self._pack_mesh(mesh)
        self._allocate()
        self.reset()
        self._omega = max_frequency(self._verts, self._k[mesh.entry_element], self._inv_mass)
        self._damping_rate = max_damping_rate(self._verts, self._mass_share[mesh.entry_element],
                                              self._inv_mass)
        self.dt_max = stable_dt(self._omega, self.damping * self._damping_rate + self.table_drag,
                                self.safety_factor, self.manipulator, mesh.voxel_size)

    # --- construction ----------------------------------------------------------------

    def _pack_mesh(self, mesh: Mesh) -> None:
        """The mesh's constant arrays, as the kernels take them."""
        d = self.dim
        if self.manipulator is not None:
            # 2D: the manipulator meets every element side, the surface edges first
            self._surface = (element_sides(mesh.element_offsets, mesh.element_vertices,
                                           mesh.surface_edges) if d == 2
                             else surface_triangles(mesh.surface_faces))
            self._n_surface = len(mesh.surface_edges) if d == 2 else len(self._surface)
        else:
            self._surface = np.zeros((0, d), dtype=np.int64)
            self._n_surface = 0
        self._near = np.zeros_like(self._surface)  # the sides within the circle's reach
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
        self._collapse_energy = float(
            0.5 * np.sum(self._k[mesh.entry_element] * np.sum(self._q0**2, axis=1)))
        self._extent = float(np.linalg.norm(np.ptp(np.asarray(mesh.rest_positions), axis=0)))
        self._extent += mesh.voxel_size
        self._rest = np.ascontiguousarray(mesh.rest_positions, dtype=np.float64)
        # self-contact: the surface and the element pairs it checks (empty when off)
        if self.self_contact:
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
        h = mesh.voxel_size
        self._sc_thickness = SELF_CONTACT_THICKNESS * h
        self._sc_margin = SELF_CONTACT_MARGIN * h
        self._sc_exclude = SELF_CONTACT_EXCLUDE * h

    def _allocate(self) -> None:
        """State and workspaces, allocated once, and the kernel's bundles over them
        (those that hold only arrays and constants; the others are built per step)."""
        mesh, d = self.mesh, self.dim
        E, nnz = mesh.n_elements, len(self._verts)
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
        n_s = len(self._sc_verts)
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
        self._state = (self._x, self._v, self._rot, self._q)
        self._body = (self._offsets, self._verts, self._q0, self._k, self._mass_share,
                      self._rest_det, self._vinc_offsets, self._vinc, self._inv_mass, self._mass)
        self._work = (self._entry_force, self._elem_energy, self._rot_scratch)

    def _manipulator_bundle(self) -> tuple:
        m = self.manipulator
        return (m is not None, self._center, self._mvel, 0.0 if m is None else float(m.radius),
                0.0 if m is None else float(m.friction), self._surface, self._n_surface,
                self._near, self._force_step, self._force_sum)

    def _surroundings(self) -> tuple:
        # built per step, from the attributes: a caller may change the table's
        # friction between steps (the stability sweep lifts the body off the table)
        return (self._gravity_arr, self.gravity is not None, self.table_drag,
                self.table_friction, self._plane_normal, self._plane_offset,
                self._plane_friction)

    def _material(self, dt: float) -> tuple:
        p = self.plasticity
        return (self.damping, self.volume_blend, p is not None,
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
        self._sc_status[_TANGLED] = bool(state.tangled)
        self._touching = bool(state.touching)
        if state is not self._backup:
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
        self._summary = None
        self._sc_status[:2] = 0
        self._sc_status[_TANGLED] = 0
        if self._is_tangled():
            self._tangle()

    # --- tangled states (gradelastic_env.sim.tangled) ----------------------------------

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
        return bool(self._sc_status[_TANGLED])

    def _is_tangled(self) -> bool:
        return is_tangled(self._x, self._offsets, self._verts, self._q, self.self_contact,
                          self._sc_pair_offsets, self._sc_pair_entries)

    def _tangle(self) -> None:
        """Enter the tangled state (see :attr:`tangled`)."""
        self._sc_status[_TANGLED] = 1
        shared_rotation(self._x, self._offsets, self._verts, self._q, self._k, self._rot,
                        SHARED_ROTATION_ITERATIONS, ROTATION_TOL)
        self._summary = None  # the energy changes model: measure it again

    def _untangle(self) -> None:
        self._sc_status[_TANGLED] = 0
        self._sc_status[_VALID] = 0  # a new self-contact candidate list
        self._summary = None  # the energy changes model: measure it again

    def _after_step_tangled(self, elastic: float, kinetic: float, touching: bool) -> None:
        """Untangle a relaxing body once it may (see :attr:`tangled`), or tangle a
        body the manipulator has just let go of in a tangled state (a kinematic
        circle pinning a soft body against a wall squeezes it through itself)."""
        if self._sc_status[_TANGLED]:
            if may_untangle(elastic, kinetic, self._x, self._offsets, self._verts, self._q,
                            self._rot, ROTATION_TOL, self.self_contact,
                            self._sc_pair_offsets, self._sc_pair_entries):
                self._untangle()
        elif self._touching and not touching and self._is_tangled():
            self._tangle()

    def _manipulator_within_reach(self, T: float) -> bool:
        m = self.manipulator
        return m is not None and manipulator_within_reach(
            self._x, self._center, m.radius, m.max_speed, T, self.mesh.voxel_size)

    # --- energies --------------------------------------------------------------------

    def elastic_energy(self) -> float:
        """``Σ_e k_e/2 Σ_i |x_i - g_i|²`` now (does not change the state); while
        :attr:`tangled`, with the shared rotation."""
        if self._sc_status[_TANGLED]:
            rot = self._rot.copy()
            shared_rotation(self._x, self._offsets, self._verts, self._q, self._k, rot,
                            SHARED_ROTATION_ITERATIONS, ROTATION_TOL)
            return float(element_energy(self._x, self._offsets, self._verts, self._q,
                                        self._k, rot, self._rot_scratch, 0, ROTATION_TOL,
                                        True))
        return float(element_energy(self._x, self._offsets, self._verts, self._q, self._k,
                                    self._rot, self._rot_scratch,
                                    self.rotation_iterations, ROTATION_TOL))

    def _step_limit(self, T: float) -> tuple[float, float]:
        """``(limit, budget)`` of the energy guard for a step of ``T`` seconds.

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
        scale = e0 + k0 + self._collapse_energy + self._energy_input(T, vmax0)
        budget = (scale if summary is None
                  else min(self._budget + self._energy_input(T, vmax0, False), scale))
        finite = math.isfinite(e0 + k0)
        return (self.energy_blowup * budget if finite else -1.0), budget

    # --- stepping --------------------------------------------------------------------

    def step(self, control_dt: float | None = None) -> StepResult:
        """Advance by ``control_dt`` seconds (default ``self.control_dt``).

        Raises :class:`SimulationDiverged` (state rolled back) on a non-finite value
        or an energy blow-up.
        """
        n_sub, dt = self.substeps_for(control_dt)
        T = n_sub * dt
        if self._sc_status[_TANGLED] and self._manipulator_within_reach(T):
            self._untangle()  # the shared rotation is no model of contact
        self._keep_backup()
        limit, budget = self._step_limit(T)
        self._summary = None
        material = self._material(dt)
        while True:
            self._force_sum.fill(0.0)
            args = (n_sub, dt, limit, self._state, self._body, material, self._surroundings(),
                    self._manipulator_bundle(), self._self_contact_bundle(), self._work)
            if self.parallel:
                out = advance_parallel(*args, get_num_threads())
            else:
                out = advance(*args)
            if not self._sc_status[_OVERFLOW]:
                break
            # A self-contact candidate list overflowed, so pairs went unchecked: room
            # for twice as many and the step again from its start (the same result as
            # a world that had the room from the start).
            self._sc_cand = np.zeros((2 * len(self._sc_cand), 2), dtype=np.int64)
            self.set_state(self._backup)
            self._sc_status[_OVERFLOW] = 0
        done, energy, contacts, end_energy, finite, kinetic, potential, vmax = out
        self._check_diverged(limit, n_sub, dt, done, energy, end_energy, finite)
        self.time += T
        self._summary = (end_energy, kinetic, vmax)
        self._budget = budget
        touching = contacts > 0
        self._after_step_tangled(end_energy, kinetic, touching)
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

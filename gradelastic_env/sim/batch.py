"""N copies of one world stepped by one kernel call (issue 13).

:class:`WorldBatch` holds N :class:`~gradelastic_env.sim.world.World` copies of one
scene (the same mesh geometry and settings, each its own state, and its own material,
friction and manipulator radius: :meth:`World.set_material`, :meth:`World.set_contact`)
whose arrays are rows of stacked arrays (``x (N, V, d)``, ``k (N, E)``, ...), so that
:func:`~gradelastic_env.sim.advance.advance_batch_parallel` steps every copy in one
call, spread over the threads (``numba.set_num_threads``; one thread or one copy:
:func:`~gradelastic_env.sim.advance.advance_batch`, the same kernel without
threads). Each copy's kernel sees exactly what its world would pass on its own, so
a copy evolves bit for bit as a single world does.

The batch runs the common case of :meth:`World.step` for all copies at once: the
sub-step plan, the energy guard, the rollback copy and the bookkeeping, in two
kernels over the copies (``_plan``, ``_finish``) with the same scalar kernels
(:func:`~gradelastic_env.sim.stepping.guard_limit`,
:func:`~gradelastic_env.sim.stepping.substeps_to_travel`). Whatever is rare is left to
the copy's own world: a copy whose step diverged, overflowed its self-contact
candidate list or outran its travel bound is restored to its state before the step
and stepped again by its own :meth:`World.step` (which retries, grows or raises
:class:`SimulationDiverged`, rolled back, as it always does); a tangled copy's
relaxation is its world's too. There is no second implementation of the physics.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import checks
from . import stepping as _stepping_module
from .advance import (
    COEF_COLLAPSE,
    COEF_DT_MAX,
    COEF_MASS_TOTAL,
    COEF_TRAVEL,
    advance_batch,
    advance_batch_parallel,
)
from .numba_cache import tie_cache_to_callees
from .state import SimulationDiverged
from .stepping import energy_input, guard_limit, substep_count, substeps_to_travel
from .threads import thread_count
from .world import (
    _OVERFLOW,
    _TANGLED,
    _UNRESOLVED,
    CLOCK_BUDGET,
    CLOCK_ELASTIC,
    CLOCK_KINETIC,
    CLOCK_TIME,
    CLOCK_VMAX,
    FLAG_CAP_HITS,
    FLAG_SUMMARY,
    FLAG_TOUCHING,
    World,
)

__all__ = ["WorldBatch", "BatchStepResult"]

# What a step changes in a copy and its rollback restores: the state and the
# self-contact lists that carry over between steps (the rest offsets only with
# plasticity: without it nothing in a step changes them). Work arrays that a step
# overwrites before it reads them are not kept.
_KEPT = ("x", "v", "rot", "center", "mvel", "clock", "flags", "sc_order", "sc_keys",
         "sc_ref", "sc_cand", "sc_status", "body_tangled")


@dataclass
class BatchStepResult:
    """What one control step did to each copy (arrays over the ``N`` copies; see
    :class:`~gradelastic_env.sim.state.StepResult` for each field). ``diverged[c]``:
    copy ``c`` diverged and was rolled back to its state before the step (its
    ``substeps`` is then the sub-step where it was detected, its force zero);
    ``reasons`` maps each such copy to the reason."""

    substeps: np.ndarray
    contact_force: np.ndarray
    contacts: np.ndarray
    energy: np.ndarray
    kinetic_energy: np.ndarray
    diverged: np.ndarray
    reasons: dict


class WorldBatch:
    """``n`` copies of ``world`` (its mesh and settings; each copy starts from the
    rest state, as after :meth:`World.reset`), stepped together.

    ``worlds[c]`` is copy ``c``: a full :class:`World` for anything per copy (reset,
    positions, the manipulator, energies, get/set state); its arrays are rows of
    the batch's, so what it changes the batch steps. :attr:`positions` and the other
    stacked views are read-only; set per copy through ``worlds[c]``. The template
    ``world`` itself is not part of the batch and is left as it is.
    """

    def __init__(self, world: World, n: int):
        if not isinstance(world, World):
            raise checks.ParameterError("world", "a gradelastic_env.sim.world.World", type(world))
        self.n = checks.integer("n", n, 1)
        self._stacks: dict[str, np.ndarray] = {}
        self.worlds: list[World] = []
        for c in range(self.n):
            w = copy.copy(world)  # the mesh, settings and constant arrays are shared
            w._allocate(self._storage(c))
            w.reset()
            self.worlds.append(w)
        self.template = self.worlds[0]
        kept = _KEPT + (("q",) if world.plasticity is not None else ())
        self._backup = {name: self._stacks[name].copy() for name in kept}
        n = self.n
        self._out = np.zeros((n, 9))
        self._active = np.ones(n, dtype=np.bool_)
        # the step's plan and outcome per copy (see _plan and _finish)
        self._n_sub = np.zeros(n, dtype=np.int64)
        self._n_sub0, self._T = np.zeros(n, dtype=np.int64), np.zeros(n)  # nominal plan
        self._dt, self._limit, self._budget = np.zeros(n), np.zeros(n), np.zeros(n)
        self._redo = np.zeros(n, dtype=np.bool_)
        self._touching = np.zeros(n, dtype=np.bool_)
        self._check = np.zeros(n, dtype=np.bool_)
        self._bundles()

    def _storage(self, c: int):
        stacks, n = self._stacks, self.n

        def storage(name, shape, dtype=np.float64):
            if name not in stacks:
                stacks[name] = np.zeros((n, *shape), dtype)
            return stacks[name][c]

        return storage

    def _bundles(self) -> None:
        """The kernel's stacked bundles (again after the candidate lists grow): each
        copy's state, workspaces and material (its rows), the mesh's arrays shared."""
        s, w = self._stacks, self.template
        self._state = (s["x"], s["v"], s["rot"], s["q"])
        self._body = (w._offsets, w._verts, w._q0, s["k"], s["mass_share"], w._rest_det,
                      w._vinc_offsets, w._vinc, s["inv_mass"], s["mass"])
        self._work = (s["entry_force"], s["elem_energy"], s["rot_scratch"], s["rot_cap_hits"])
        self._tangles = (w._element_body, s["body_tangled"], w._body_first, s["rot_acc"],
                         w._vertex_body)
        m = w.manipulator
        self._manipulator = (m is not None, s["center"], s["mvel"],
                             0.0 if m is None else float(m.radius),
                             0.0 if m is None else float(m.friction), w._surface, w._n_surface,
                             s["near"], s["force_step"], s["force_sum"], w._shape)
        self._self_contact = (w.self_contact, s["sc_gate"], w._sc_pair_offsets,
                              w._sc_pair_entries, w._rest, w._sc_edges, w._sc_verts,
                              s["sc_order"], s["sc_keys"], s["sc_ref"], s["sc_cand"],
                              s["sc_status"], w._sc_thickness, w._sc_margin, w._sc_exclude)

    # --- stacked views -----------------------------------------------------------------

    def _view(self, name: str) -> np.ndarray:
        view = self._stacks[name].view()
        view.flags.writeable = False
        return view

    @property
    def positions(self) -> np.ndarray:
        """Vertex positions ``(N, V, d)`` of every copy (read-only view)."""
        return self._view("x")

    @property
    def velocities(self) -> np.ndarray:
        return self._view("v")

    @property
    def manipulator_positions(self) -> np.ndarray:
        """``(N, d)``, read-only."""
        return self._view("center")

    @property
    def manipulator_velocities(self) -> np.ndarray:
        """``(N, d)``, writable: the commanded velocities of the next step, already
        capped at ``max_speed`` (:func:`~gradelastic_env.sim.stepping.cap_speeds`, as
        :attr:`World.manipulator_velocity` caps them)."""
        return self._stacks["mvel"]

    # --- stepping ----------------------------------------------------------------------

    def step(self, control_dt: float | None = None, active=None) -> BatchStepResult:
        """Advance every copy (or those with ``active (N,)`` true; the others are left
        as they are, with ``substeps`` 0) by ``control_dt`` seconds (default the
        world's), as each copy's :meth:`World.step` would (``ValueError`` for a control
        step that needs more than ``max_substeps``, nothing changed). A copy that
        diverges is rolled back and reported in the result instead of raising."""
        w0, s, n = self.template, self._stacks, self.n
        control_dt = w0.control_dt if control_dt is None else checks.positive("control_dt",
                                                                              control_dt)
        if active is None:
            active = np.ones(n, dtype=np.bool_)
        else:
            active = np.asarray(active, dtype=np.bool_)
        coeffs = s["coeffs"]
        # each copy's own sub-steps for its material (a copy's world may have another)
        n_sub0, T = self._n_sub0, self._T
        _nominal_substeps(control_dt, coeffs[:, COEF_DT_MAX], n_sub0, T)
        for c in np.flatnonzero(active & (n_sub0 > w0.max_substeps)):
            self.worlds[c]._check_substeps(int(n_sub0[c]), T[c] / n_sub0[c])  # raises
        self._active[:] = active
        active = self._active
        status, clock, flags = s["sc_status"], s["clock"], s["flags"]
        for c in np.flatnonzero((status[:, _TANGLED] != 0) & active):
            self.worlds[c]._untangle_within_reach(float(T[c]))
        for name, kept in self._backup.items():
            np.copyto(kept, s[name])
        for c in np.flatnonzero((flags[:, FLAG_SUMMARY] == 0) & active):
            w = self.worlds[c]  # the state was set from outside: measure it
            clock[c, CLOCK_ELASTIC] = w.elastic_energy()
            clock[c, CLOCK_KINETIC] = w.kinetic_energy()
            clock[c, CLOCK_VMAX] = w._vmax()
        blowup = np.array([w.energy_blowup for w in self.worlds])  # a copy's own may differ
        n_sub, dt, limit, budget = self._n_sub, self._dt, self._limit, self._budget
        _plan(T, n_sub0, w0.max_substeps, coeffs, w0._gravity_norm, w0._extent,
              w0._manipulator_speed(), blowup, active, clock, flags, n_sub, dt, limit, budget)
        s["force_sum"].fill(0.0)
        s["rot_cap_hits"].fill(0)
        status[:, _UNRESOLVED] = 0
        out = self._out
        # the template's surroundings (built per step, as a world does) with each copy's
        # plane frictions (its table friction is in coeffs)
        surroundings = w0._surroundings()[:-1] + (s["plane_friction"],)
        args = (n_sub, dt, limit, coeffs, active, self._state, self._body, self._material(),
                surroundings, self._manipulator, self._self_contact, self._work,
                self._tangles, out)
        threads = min(thread_count(), n)
        if threads > 1:
            advance_batch_parallel(*args, threads)
        else:  # no thread start-up for one copy or one thread
            advance_batch(*args)
        redo, touching, check = self._redo, self._touching, self._check
        contact_force = np.zeros((n, w0.dim))
        _finish(T, coeffs, active, n_sub, dt, limit, budget, out, status, clock, flags,
                s["rot_cap_hits"], s["force_sum"], contact_force, redo, touching, check)
        for c in np.flatnonzero(check):  # a tangled copy, or one the manipulator let go of
            self.worlds[c]._after_step_tangled(bool(touching[c]), float(T[c]))
        ok = active & ~redo
        flags[ok, FLAG_TOUCHING] = touching[ok]
        result = BatchStepResult(
            substeps=np.where(active, n_sub, 0),
            contact_force=contact_force,
            contacts=np.where(active, out[:, 2], 0).astype(np.int64),
            energy=np.where(active, out[:, 3], 0.0),
            kinetic_energy=np.where(active, out[:, 5], 0.0),
            diverged=np.zeros(n, dtype=np.bool_),
            reasons={},
        )
        for c in np.flatnonzero(redo):
            self._step_alone(int(c), float(T[c]), result)
        return result

    def _material(self) -> tuple:
        """The material bundle with the creep rate in place of ``creep · dt``: the
        world's own for a sub-step of 1 (exact), the kernel multiplying by each copy's."""
        return self.template._material(1.0)

    def _step_alone(self, c: int, T: float, result: BatchStepResult) -> None:
        """Copy ``c`` back to its state before the batch's step, then stepped by its own
        :meth:`World.step` (which retries, grows its candidate list or diverges)."""
        s = self._stacks
        for name, kept in self._backup.items():
            np.copyto(s[name][c], kept[c])
        w = self.worlds[c]
        try:
            r = w.step(T)
        except SimulationDiverged as exc:
            result.diverged[c] = True
            result.reasons[c] = exc.reason
            result.substeps[c] = exc.substep
            result.contact_force[c] = 0.0
            result.contacts[c] = 0
            result.energy[c] = w.elastic_energy()
            result.kinetic_energy[c] = w.kinetic_energy()
        else:
            result.substeps[c] = r.substeps
            result.contact_force[c] = r.contact_force
            result.contacts[c] = r.contacts
            result.energy[c] = r.energy
            result.kinetic_energy[c] = r.kinetic_energy
        self._adopt_candidates()

    def _adopt_candidates(self) -> None:
        """A copy whose candidate list overflowed grew its own (World.step): room for
        as many in every copy's row, the lists carried over."""
        rows = [w._sc_cand for w in self.worlds]
        cap = max(len(r) for r in rows)
        if cap == self._stacks["sc_cand"].shape[1]:
            return
        grown = np.zeros((self.n, cap, 2), dtype=np.int64)
        kept = np.zeros_like(grown)
        old_kept = self._backup["sc_cand"]
        for c, (w, row) in enumerate(zip(self.worlds, rows)):
            grown[c, : len(row)] = row
            kept[c, : old_kept.shape[1]] = old_kept[c]
            w._sc_cand = grown[c]
        self._stacks["sc_cand"] = grown
        self._backup["sc_cand"] = kept
        self._bundles()

    def __repr__(self) -> str:
        return f"WorldBatch(n={self.n}, {self.template!r})"


@njit(cache=True)
def _nominal_substeps(control_dt, dt_max, n_sub0, T):
    """Each copy's sub-steps and step length by its own stability bound, as
    :meth:`World.substeps_for` plans them (``T = n · (control_dt / n)``)."""
    for c in range(dt_max.shape[0]):
        n = substep_count(control_dt, dt_max[c])
        n_sub0[c] = n
        T[c] = n * (control_dt / n)


@njit(cache=True)
def _plan(T, n_sub0, max_substeps, coeffs, gravity_norm, extent, manipulator_speed, blowup,
          active, clock, flags, n_sub, dt, limit, budget):
    """The start of World.step for each active copy: the energy guard's limit and
    budget from the measured summary, the sub-steps for the fastest vertex."""
    for c in range(active.shape[0]):
        if not active[c]:
            continue
        fresh = flags[c, FLAG_SUMMARY] == 0
        e0, k0, vmax0 = clock[c, CLOCK_ELASTIC], clock[c, CLOCK_KINETIC], clock[c, CLOCK_VMAX]
        mass_total = coeffs[c, COEF_MASS_TOTAL]
        limit[c], budget[c] = guard_limit(
            blowup[c], coeffs[c, COEF_COLLAPSE], e0, k0,
            energy_input(mass_total, gravity_norm, extent, manipulator_speed, T[c], vmax0, True),
            energy_input(mass_total, gravity_norm, extent, manipulator_speed, T[c], vmax0,
                         False),
            clock[c, CLOCK_BUDGET], fresh)
        flags[c, FLAG_SUMMARY] = 0
        n = min(max_substeps, max(n_sub0[c], substeps_to_travel(T[c], vmax0,
                                                                coeffs[c, COEF_TRAVEL])))
        n_sub[c] = n
        dt[c] = T[c] / n


@njit(cache=True)
def _finish(T, coeffs, active, n_sub, dt, limit, budget, out, status, clock, flags, cap_hits,
            force_sum, contact_force, redo, touching, check):
    """The end of World.step for each active copy that took the common path; ``redo``
    marks the others (a divergence, an overflowed candidate list, a vertex faster than
    planned), ``check`` the copies whose tangled state its world must look at."""
    for c in range(active.shape[0]):
        redo[c] = False
        check[c] = False
        touching[c] = False
        if not active[c]:
            continue
        done = out[c, 0]
        if (status[c, _OVERFLOW] != 0 or limit[c] < 0.0 or done < n_sub[c] or out[c, 4] == 0.0
                or not out[c, 3] <= limit[c] or out[c, 8] * dt[c] > coeffs[c, COEF_TRAVEL]):
            redo[c] = True
            continue
        touching[c] = out[c, 2] > 0.0
        clock[c, CLOCK_TIME] += T[c]
        clock[c, CLOCK_ELASTIC] = out[c, 3]
        clock[c, CLOCK_KINETIC] = out[c, 5]
        clock[c, CLOCK_VMAX] = out[c, 7]
        clock[c, CLOCK_BUDGET] = budget[c]
        flags[c, FLAG_SUMMARY] = 1
        hits = 0
        for e in range(cap_hits.shape[1]):
            hits += cap_hits[c, e]
        flags[c, FLAG_CAP_HITS] = hits
        for a in range(force_sum.shape[1]):
            contact_force[c, a] = force_sum[c, a] / n_sub[c]
        check[c] = status[c, _TANGLED] != 0 or (
            (flags[c, FLAG_TOUCHING] != 0 or status[c, _UNRESOLVED] != 0) and not touching[c])


# _plan and _nominal_substeps call the stepping module's kernels: keyed on its source too.
tie_cache_to_callees(_plan, _stepping_module)
tie_cache_to_callees(_nominal_substeps, _stepping_module)

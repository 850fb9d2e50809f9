"""The fused kernels that run one whole control step: the sub-step loop over the
range kernels of :mod:`~gradelastic_env.sim.elastic`, :mod:`~gradelastic_env.sim.contact`,
:mod:`~gradelastic_env.sim.self_contact` and :mod:`~gradelastic_env.sim.self_contact_3d`
(DESIGN.md §3, §5).

Sub-step order: element forces (elastic + damping; plastic creep), per-vertex
gather and ``v += dt a; x += dt v`` with table friction and the half-planes, then
the manipulator moves by ``velocity · dt`` and its contact is resolved, with the
body's self-contact in turn.

Arguments come in named bundles (tuples of arrays and numbers, built once by the
world; only ``material`` changes with the sub-step length)::

    state        = (x, v, rot, q)                    positions, velocities (V, d),
                                                     rotations (E, r), rest offsets (nnz, d)
    body         = (offsets, verts, q0, k, mass_share, rest_det, vinc_offsets, vinc,
                    inv_mass, mass)                  the mesh's constant arrays
    material     = (damping, volume_stiffness, plastic, yield_strain, creep_dt, cap,
                    max_iter, tol)
    surroundings = (gravity, has_gravity, table_drag, table_friction,
                    plane_normal, plane_offset, plane_friction)
    manipulator  = (has_manip, center, mvel, radius, friction, sides, n_surface, near,
                    force_step, force_sum, shape)
                                                     sides: every element side (2D) or
                                                     face (3D), the n_surface of the
                                                     surface first; shape: 0 ball
                                                     (circle, sphere), 1 vertical cylinder
    self_contact = (on, gate, pair_offsets, pair_entries, rest, edges, surface_vertices,
                    order, keys, reference, candidates, status, thickness, margin, exclude)
                                                     2D: pair_entries (P, 3) opposite sides,
                                                     edges (S, 2); 3D: the floored tetrahedra
                                                     (P, 4), surface triangles (T, 3);
                                                     order, keys, reference (n_s, d)
    work         = (entry_force, elem_energy, rot_scratch, cap_hits)
                                                     cap_hits (E,) int: 3D rotation solves
                                                     that hit max_iter (the world zeroes it)
    tangles      = (element_body, body_tangled, body_first, rotation_sums, vertex_body)
                                                     per connected body: which are tangled

``status = (list valid, candidate count, overflows, tangled, unresolved)``: whether any
body is tangled (:mod:`~gradelastic_env.sim.tangled`) rides in it, and ``unresolved``
counts the sub-steps whose every constraint pass still projected something (the world
then looks for a tangled body once the manipulator is off it). The serial :func:`advance` and
:func:`advance_parallel` share every step but the ``prange`` loops of the element
and vertex passes.

Divergence: every sub-step's elastic energy is checked (outside any fastmath code)
against ``energy_limit``; the caller rolls back on failure.
"""

from __future__ import annotations

from numba import njit, prange

from . import contact as _contact_module
from . import elastic as _elastic_module
from . import self_contact as _self_contact_module
from . import self_contact_3d as _self_contact_3d_module
from . import tangled as _tangled_module
from .contact import circle_contact_sides, clamp_half_planes, cylinder_contact_faces, sphere_contact_faces
from .elastic import (
    element_energy_range,
    element_range_2d,
    element_range_3d,
    n_chunks,
    state_summary,
    sum_energy,
    vertex_range_2d,
    vertex_range_3d,
)
from .numba_cache import tie_cache_to_callees
from .self_contact import CONSTRAINT_PASSES, keep_elements_unfolded, self_contact_sweep
from .self_contact_3d import keep_elements_unfolded_3d, self_contact_sweep_3d
from .tangled import SHARED_ROTATION_ITERATIONS, shared_rotations

__all__ = ["advance", "advance_parallel", "advance_batch", "advance_batch_parallel",
           "N_COEFFS", "COEF_VOLUME", "COEF_TABLE_FRICTION", "COEF_RADIUS",
           "COEF_MANIPULATOR_FRICTION", "COEF_TRAVEL", "COEF_COLLAPSE", "COEF_MASS_TOTAL",
           "COEF_DT_MAX"]

# A world's numbers that may differ between the copies of a batch (its ``coeffs``
# row; :class:`~gradelastic_env.sim.world.World` keeps them there): the index of each.
(COEF_VOLUME, COEF_TABLE_FRICTION, COEF_RADIUS, COEF_MANIPULATOR_FRICTION, COEF_TRAVEL,
 COEF_COLLAPSE, COEF_MASS_TOTAL, COEF_DT_MAX) = range(8)
N_COEFFS = 8


@njit(cache=True)
def _mode(material, self_contact):
    """``(tangled, plastic)`` for this control step: a tangled body relaxes with one
    shared rotation, without plastic creep (the element kernels skip its elements;
    the other bodies creep). (The volume energy stays on: it is an energy of the
    positions alone, so the reported energy stays the one the forces descend, also
    across the step that untangles the body.)"""
    return self_contact[11][3] != 0, material[2]


@njit(cache=True)
def _share_rotation(tangled, state, body, material, tangles):
    """With a body tangled: its shared rotation, and every other element's own, into
    ``rot`` (:func:`~gradelastic_env.sim.tangled.shared_rotations`)."""
    if tangled:
        x, _, rot, q = state
        element_body, body_tangled, body_first, acc = tangles[:4]
        shared_rotations(x, body[0], body[1], q, body[3], rot, element_body, body_tangled,
                         body_first, SHARED_ROTATION_ITERATIONS, material[7], material[6], acc)


@njit(cache=True)
def _elements(lo, hi, last, tangled, plastic, state, body, material, work, tangles):
    """Element forces of elements ``lo <= e < hi`` (2D or 3D by ``x``)."""
    x, v, rot, q = state
    offsets, verts, q0, k, mass_share, rest_det = body[0], body[1], body[2], body[3], body[4], body[5]
    damping, volume_stiffness, _, yield_strain, creep_dt, cap, max_iter, tol = material
    entry_force, elem_energy, cap_hits = work[0], work[1], work[3]
    if x.shape[1] == 2:
        element_range_2d(lo, hi, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                         entry_force, elem_energy, damping, volume_stiffness, plastic,
                         yield_strain, creep_dt, cap, last, tangled, tangles[0], tangles[1])
    else:
        element_range_3d(lo, hi, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                         entry_force, elem_energy, cap_hits, damping, volume_stiffness,
                         plastic, yield_strain, creep_dt, cap, max_iter, tol, tangled,
                         tangles[0], tangles[1])


@njit(cache=True)
def _vertices(lo, hi, dt, state, body, surroundings, work):
    """Gather and symplectic-Euler update of vertices ``lo <= i < hi``."""
    x, v, _, _ = state
    vinc_offsets, vinc, inv_mass = body[6], body[7], body[8]
    gravity, has_gravity, table_drag, table_friction, normal, offset, friction = surroundings
    if x.shape[1] == 2:
        vertex_range_2d(lo, hi, x, v, inv_mass, vinc_offsets, vinc, work[0], gravity,
                        has_gravity, dt, table_drag, table_friction, normal, offset, friction)
    else:
        vertex_range_3d(lo, hi, x, v, inv_mass, vinc_offsets, vinc, work[0], gravity,
                        has_gravity, dt, table_drag, table_friction, normal, offset, friction)


@njit(cache=True)
def _end_energy(lo, hi, tangled, state, body, material, work):
    """Elastic energy of elements ``lo <= e < hi`` after the step (``rot`` untouched)."""
    x, _, rot, q = state
    element_energy_range(lo, hi, x, body[0], body[1], q, body[3], rot, work[2], material[6],
                         material[7], work[1], tangled, material[1])


@njit(cache=True)
def _manipulator_contact(dt, state, body, manipulator):
    """Resolve the manipulator's contact where it is (serial: the Gauss–Seidel sweep
    over the surface is sequential); accumulate its force. ``sides`` holds every
    element side (2D) or face (3D), the ``n_surface`` of the surface first; in 3D
    ``shape`` picks the sphere (0) or the vertical cylinder (1)."""
    x, v, _, _ = state
    (_, center, mvel, radius, friction, sides, n_surface, near, force_step, force_sum,
     shape) = manipulator
    if x.shape[1] == 2:
        c = circle_contact_sides(x, v, body[8], sides, n_surface, near, center, mvel, radius,
                                 friction, dt, force_step)
    elif shape == 1:  # settings.MANIPULATOR_SHAPES.index("cylinder")
        c = cylinder_contact_faces(x, v, body[8], sides, n_surface, near, center, mvel, radius,
                                   friction, dt, force_step)
    else:
        c = sphere_contact_faces(x, v, body[8], sides, n_surface, near, center, mvel, radius,
                                 friction, dt, force_step)
    for a in range(x.shape[1]):
        force_sum[a] += force_step[a]
    return c


@njit(cache=True)
def _contacts(dt, state, body, manipulator, self_contact, work, tangles, surroundings):
    """The sub-step's contacts: the manipulator moves by ``mvel · dt`` and its contact
    is resolved; then, with self-contact on, the body's constraints against itself
    (:func:`gradelastic_env.sim.self_contact.self_contact_sweep`), the
    manipulator's contact again and the walls, in turn, until a sweep of the
    constraints projects nothing (at most ``CONSTRAINT_PASSES``), so that the step
    ends with the manipulator resolved and no vertex inside a wall (3D:
    :func:`~gradelastic_env.sim.self_contact_3d.self_contact_sweep_3d`).
    Returns the largest number of edges (triangles) the manipulator touched in one
    call."""
    x, v, _, q = state
    has_manip, center, mvel = manipulator[0], manipulator[1], manipulator[2]
    contacts = 0
    if has_manip:
        for a in range(x.shape[1]):
            center[a] += dt * mvel[a]
        contacts = _manipulator_contact(dt, state, body, manipulator)
    (on, gate, pair_offsets, pair_entries, rest, edges, surface_vertices, order, keys,
     reference, candidates, status, thickness, margin, exclude) = self_contact
    if on:
        projected = 0
        walled = 0  # vertices the walls took back from the last pass's projections
        for _ in range(CONSTRAINT_PASSES):
            if x.shape[1] == 2:
                projected = self_contact_sweep(x, v, body[8], body[0], body[1], q, work[1],
                                               gate, pair_offsets, pair_entries, rest, edges,
                                               surface_vertices, order, keys, reference,
                                               candidates, status, thickness, margin, exclude,
                                               tangles[0], tangles[4], tangles[1])
            else:
                projected = self_contact_sweep_3d(x, v, body[8], body[0], body[1], q, work[1],
                                                  gate, pair_offsets, pair_entries, rest, edges,
                                                  surface_vertices, order, keys, reference,
                                                  candidates, status, thickness, margin,
                                                  exclude, tangles[0], tangles[4], tangles[1],
                                                  surroundings[4], surroundings[5])
            if projected == 0:
                break
            if has_manip:
                contacts = max(contacts, _manipulator_contact(dt, state, body, manipulator))
            # the projections move vertices without regard to the walls: put any they
            # pushed through one back on its surface within the passes, so the next
            # sweep meets its floors with the walls held
            walled = clamp_half_planes(x, v, body[8], surroundings[4], surroundings[5])
        if projected != 0:  # every pass projected: the world looks for a tangled body
            status[4] += 1
        if projected != 0 and walled != 0:
            # the passes did not settle and the walls took vertices back from the last
            # one (a hard impact on a wall): one more pass of the elements' floors, then
            # the manipulator and the walls as after every pass, so that what the walls
            # undid of the floors does not end the sub-step inside out (a ball 8 thrown
            # at a floor at 6-14 voxels/s: its worst fan tetrahedron at 0.053 of its
            # rest volume on average over ten throws, none inside out; without this pass
            # -0.036, 25 steps with one inside out). Away from the walls the floors
            # yield as before: there the extra pass had pushed a 3D body thrown at the
            # still sphere into it and kept it from recovering
            # (a tangled body left alone, as in the sweeps: looked up only while one is)
            if x.shape[1] == 2 and status[3] != 0:
                keep_elements_unfolded(x, v, body[8], body[0], body[1], q, work[1], gate,
                                       pair_offsets, pair_entries, tangles[0], tangles[1])
            elif x.shape[1] == 2:
                keep_elements_unfolded(x, v, body[8], body[0], body[1], q, work[1], gate,
                                       pair_offsets, pair_entries)
            elif status[3] != 0:
                keep_elements_unfolded_3d(x, v, body[8], body[0], body[1], q, work[1], gate,
                                          pair_offsets, pair_entries, tangles[0], tangles[1],
                                          surroundings[4], surroundings[5])
            else:
                keep_elements_unfolded_3d(x, v, body[8], body[0], body[1], q, work[1], gate,
                                          pair_offsets, pair_entries, None, None,
                                          surroundings[4], surroundings[5])
            if has_manip:
                contacts = max(contacts, _manipulator_contact(dt, state, body, manipulator))
            clamp_half_planes(x, v, body[8], surroundings[4], surroundings[5])
    return contacts


@njit(cache=True)
def _max_speed(v):
    """``max_i |v_i|`` (a NaN is left to the step's finiteness check)."""
    top = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for a in range(v.shape[1]):
            s += v[i, a] * v[i, a]
        if s > top:
            top = s
    return top**0.5


@njit(cache=True)
def _summary(n_sub, energy, contacts, fastest, state, body, surroundings, work):
    end_energy = sum_energy(work[1])
    finite, kinetic, potential, vmax = state_summary(state[0], state[1], body[9],
                                                     surroundings[0], surroundings[1])
    return n_sub, energy, contacts, end_energy, finite, kinetic, potential, vmax, fastest


@njit(cache=True)
def advance(n_sub, dt, energy_limit, travel, state, body, material, surroundings, manipulator,
            self_contact, work, tangles):
    """Run ``n_sub`` sub-steps of length ``dt`` (serial); the bundles are the module's.

    Returns ``(done, energy, contacts, end_energy, finite, kinetic, potential, vmax,
    fastest)``:
    ``done < n_sub`` means the elastic energy at the start of sub-step ``done`` was
    non-finite or above ``energy_limit``, or (with ``fastest · dt > travel``) that a
    vertex outran the travel bound in sub-step ``done``, where the step stops rather
    than run the rest of the sub-steps that the caller is about to redo with more of
    them (the caller rolls back either way; ``travel = inf``: never). After a complete
    step, ``end_energy`` is the elastic energy of the final state (as
    :func:`~gradelastic_env.sim.elastic.element_energy` with ``max_iter``, ``tol``;
    ``rot`` is not touched by it) and ``finite, kinetic, potential, vmax`` its
    :func:`~gradelastic_env.sim.elastic.state_summary`; ``fastest`` the largest vertex
    speed after any sub-step's update (the world's travel bound). ``force_sum (d,)``
    accumulates the per-sub-step force on the manipulator; ``center (d,)`` is moved.
    """
    n_el = body[0].shape[0] - 1
    n_v = state[0].shape[0]
    tangled, plastic = _mode(material, self_contact)
    energy = 0.0
    contacts = 0
    fastest = 0.0  # the largest vertex speed after any sub-step's update
    for s in range(n_sub):
        _share_rotation(tangled, state, body, material, tangles)
        _elements(0, n_el, s == n_sub - 1, tangled, plastic, state, body, material, work, tangles)
        energy = sum_energy(work[1])
        if not energy <= energy_limit:  # NaN fails this comparison too
            return s, energy, contacts, energy, False, 0.0, 0.0, 0.0, fastest
        _vertices(0, n_v, dt, state, body, surroundings, work)
        fastest = max(fastest, _max_speed(state[1]))
        if fastest * dt > travel:  # the caller redoes the step with more sub-steps
            return s, energy, contacts, energy, True, 0.0, 0.0, 0.0, fastest
        contacts = max(contacts,
                       _contacts(dt, state, body, manipulator, self_contact, work, tangles,
                                 surroundings))
    _share_rotation(tangled, state, body, material, tangles)
    _end_energy(0, n_el, tangled, state, body, material, work)
    return _summary(n_sub, energy, contacts, fastest, state, body, surroundings, work)


@njit(cache=True, parallel=True)
def advance_parallel(n_sub, dt, energy_limit, travel, state, body, material, surroundings,
                     manipulator, self_contact, work, tangles, threads):
    """:func:`advance` with the element and vertex passes split into one chunk per
    thread (``threads``, from ``numba.get_num_threads()``) in ``prange``.

    The ``prange`` loops are written here rather than in a parallel helper: a cached
    function that calls another module's ``parallel=True`` function segfaults when
    loaded from the cache (numba issue #8578); the chunks call the same serial
    pieces as :func:`advance`. Race-free as in the elastic module: elements write
    only their own entries, vertices only their own rows; the energy is summed
    serially, so results equal the serial path's bit for bit.
    """
    n_el = body[0].shape[0] - 1
    n_v = state[0].shape[0]
    nc_el = n_chunks(n_el, threads)
    nc_v = n_chunks(n_v, threads)
    tangled, plastic = _mode(material, self_contact)
    energy = 0.0
    contacts = 0
    fastest = 0.0  # the largest vertex speed after any sub-step's update
    for s in range(n_sub):
        last = s == n_sub - 1
        _share_rotation(tangled, state, body, material, tangles)
        for c in prange(nc_el):
            _elements(n_el * c // nc_el, n_el * (c + 1) // nc_el, last, tangled, plastic,
                      state, body, material, work, tangles)
        energy = sum_energy(work[1])
        if not energy <= energy_limit:
            return s, energy, contacts, energy, False, 0.0, 0.0, 0.0, fastest
        for c in prange(nc_v):
            _vertices(n_v * c // nc_v, n_v * (c + 1) // nc_v, dt, state, body, surroundings, work)
        fastest = max(fastest, _max_speed(state[1]))
        if fastest * dt > travel:
            return s, energy, contacts, energy, True, 0.0, 0.0, 0.0, fastest
        contacts = max(contacts,
                       _contacts(dt, state, body, manipulator, self_contact, work, tangles,
                                 surroundings))
    _share_rotation(tangled, state, body, material, tangles)
    for c in prange(nc_el):
        _end_energy(n_el * c // nc_el, n_el * (c + 1) // nc_el, tangled, state, body, material, work)
    return _summary(n_sub, energy, contacts, fastest, state, body, surroundings, work)


@njit(cache=True)
def _advance_copies(first, step, n_sub, dt, energy_limit, coeffs, active, state, body,
                    material, surroundings, manipulator, self_contact, work, tangles, out):
    """:func:`advance` for the copies ``first, first + step, ...`` of a batch (see
    :func:`advance_batch`)."""
    x, v, rot, q = state
    offsets, verts, q0, k, mass_share, rest_det, vinc_offsets, vinc, inv_mass, mass = body
    damping, _, plastic, yield_strain, creep_rate, cap, max_iter, tol = material
    gravity, has_gravity, table_drag, _, normal, plane_offset, plane_friction = surroundings
    (has_manip, center, mvel, _, _, sides, n_surface, near, force_step, force_sum,
     shape) = manipulator
    (on, gate, pair_offsets, pair_entries, rest, edges, surface_vertices, order, keys,
     reference, candidates, status, thickness, margin, exclude) = self_contact
    entry_force, elem_energy, rot_scratch, cap_hits = work
    element_body, body_tangled, body_first, rotation_sums, vertex_body = tangles
    for c in range(first, x.shape[0], step):
        if not active[c]:
            continue
        r = advance(
            n_sub[c], dt[c], energy_limit[c], coeffs[c, COEF_TRAVEL],
            (x[c], v[c], rot[c], q[c]),
            (offsets, verts, q0, k[c], mass_share[c], rest_det, vinc_offsets, vinc,
             inv_mass[c], mass[c]),
            (damping, coeffs[c, COEF_VOLUME], plastic, yield_strain, creep_rate * dt[c], cap,
             max_iter, tol),
            (gravity, has_gravity, table_drag, coeffs[c, COEF_TABLE_FRICTION], normal,
             plane_offset, plane_friction[c]),
            (has_manip, center[c], mvel[c], coeffs[c, COEF_RADIUS],
             coeffs[c, COEF_MANIPULATOR_FRICTION], sides, n_surface, near[c], force_step[c],
             force_sum[c], shape),
            (on, gate[c], pair_offsets, pair_entries, rest, edges, surface_vertices, order[c],
             keys[c], reference[c], candidates[c], status[c], thickness, margin, exclude),
            (entry_force[c], elem_energy[c], rot_scratch[c], cap_hits[c]),
            (element_body, body_tangled[c], body_first, rotation_sums[c], vertex_body))
        out[c, 0] = r[0]  # (a heterogeneous tuple: no loop over it)
        out[c, 1] = r[1]
        out[c, 2] = r[2]
        out[c, 3] = r[3]
        out[c, 4] = r[4]
        out[c, 5] = r[5]
        out[c, 6] = r[6]
        out[c, 7] = r[7]
        out[c, 8] = r[8]


@njit(cache=True)
def advance_batch(n_sub, dt, energy_limit, coeffs, active, state, body, material,
                  surroundings, manipulator, self_contact, work, tangles, out):
    """:func:`advance` for every copy ``c`` of a batch with ``active[c]``, one after
    the other (:func:`advance_batch_parallel` spreads them over the threads).

    The bundles are the module's, with a leading copy axis on every array that a
    world owns (``x (N, V, d)``, ``center (N, d)``, the self-contact lists, the work
    arrays, ``body_tangled (N, B)``, and its material: ``k``, ``mass_share``,
    ``inv_mass``, ``mass``, the self-contact ``gate``, ``plane_friction``) and the
    mesh's constant arrays shared; ``n_sub, dt, energy_limit (N,)`` are per copy, and
    so are the numbers of ``coeffs (N, N_COEFFS)`` (the volume stiffness, the table's
    friction, the manipulator's radius and friction, the travel bound), which take the
    place of the bundles' own slots for them; ``material``'s creep entry is the creep
    *rate* (multiplied by each copy's ``dt`` here, as the world does).
    Copy ``c``'s :func:`advance` sees exactly the arrays and numbers a single world
    in its state would pass, so it returns the same bits; its 9 results go to
    ``out[c]`` (as float64)."""
    _advance_copies(0, 1, n_sub, dt, energy_limit, coeffs, active, state, body, material,
                    surroundings, manipulator, self_contact, work, tangles, out)


@njit(cache=True, parallel=True)
def advance_batch_parallel(n_sub, dt, energy_limit, coeffs, active, state, body, material,
                           surroundings, manipulator, self_contact, work, tangles, out, threads):
    """:func:`advance_batch` with the copies dealt out to ``threads`` threads in turn
    (thread ``t`` takes copies ``t, t + threads, ...``: copies that reset or touch the
    manipulator, and so cost less or more, spread evenly). Copies write only their
    own rows: race-free, and each copy's bits are the serial path's."""
    for t in prange(threads):
        _advance_copies(t, threads, n_sub, dt, energy_limit, coeffs, active, state, body,
                        material, surroundings, manipulator, self_contact, work, tangles, out)


# Every kernel here calls the other modules' kernels (directly or through the
# pieces above), so every one is keyed on their sources too.
for _kernel in (_mode, _share_rotation, _elements, _vertices, _end_energy, _manipulator_contact,
                _contacts, _max_speed, _summary, advance, advance_parallel, _advance_copies,
                advance_batch, advance_batch_parallel):
    tie_cache_to_callees(_kernel, _elastic_module, _contact_module, _self_contact_module,
                         _self_contact_3d_module, _tangled_module)

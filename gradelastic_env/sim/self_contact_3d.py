"""The body may not pass through itself (3D): its elements may not be pressed
inside out, and a surface vertex may not pass through a surface triangle.

The 3D counterpart of :mod:`gradelastic_env.sim.self_contact`, whose module
docstring gives the why and the model; here are the differences. Per sub-step,
after the manipulator's contact, the world sweeps the three constraints below
(with the manipulator's contact again in between, until a sweep projects nothing,
at most ``CONSTRAINT_PASSES``).

Array layout (``V`` vertices, ``S`` surface vertices, ``T`` surface triangles,
``E`` elements, ``nnz`` element entries):

* ``x, v (V, 3)`` — positions and velocities, updated **in place**;
* ``element_offsets, element_vertices`` — the mesh's elements; ``q (nnz, 3)`` — the
  world's current rest offsets (plasticity changes them; the floors follow);
* ``elem_energy (E,)``, ``gate_energy (E,)`` — as in 2D
  (:func:`~gradelastic_env.sim.self_contact.gate_energies`);
* ``tet_offsets (E+1,)``, ``tet_entries (P, 4) int64`` — per element, the
  tetrahedra that keep a floor (:func:`tetrahedra`), as rows ``(k0, ka, kb, kc)``
  of entries of ``element_vertices``: the apex ``k0`` (``-1``: the element's centre,
  the mean of its vertices as in the force model) and a triangle ``a b c``
  counter-clockwise seen from the apex's far side, so that the signed volume
  ``det(a - p0, b - p0, c - p0) / 6`` is positive at rest. The fan rows
  (``k0 = -1``) come first in each element;
* ``rest (V, 3)`` — the mesh's rest positions (which surface pairs may touch);
* ``surface_tris (T, 3) int64`` — counter-clockwise seen from outside
  (:func:`~gradelastic_env.sim.contact.surface_triangles`: outward normal
  ``(b - a) x (c - a)``);
* ``surface_vertices (S,) int64``; ``order (S, 1) int64``, ``keys (S, 1)``,
  ``reference (S, 3)`` — the broad phase's workspaces (the surface vertices sorted by
  grid cell, the cells' indices; their positions when the candidates were listed);
* ``candidates (C, 2) int64`` — ``(vertex, triangle)`` pairs tested each sub-step.

Momentum and angular momentum are kept as in 2D: a constraint's gradient sums to
zero and has no moment, so the mass-weighted position change ``m_i Δx_i = λ g_i``
keeps the centre of mass and the velocity change along it keeps ``Σ m v`` and
``Σ m x × v``; the angular momentum that the move itself takes, ``τ = λ Σ g_i × v_i``
(a 3-vector now), is given back by the rigid spin ``Δv_i = ω × (x_i - c)`` of the
constraint's vertices about their centre of mass with ``I ω = -τ``, ``I`` their
inertia tensor (:func:`_restore_spin_3d`: the least kinetic change that does it).

1. *Elements keep their volume* (:func:`keep_elements_unfolded_3d`): every fan
   tetrahedron — the element's centre and one of its boundary triangles
   (:func:`gradelastic_env.sim.faces.element_faces`: each cell face of the element,
   split along a diagonal, outward) — keeps ``ORIENTATION_FLOOR`` of its rest volume,
   projected mass-weighted along the volume's gradient (the centre's share spread
   over all the element's vertices), its shrinking rate removed and the angular
   momentum given back. Fan tetrahedra of less than ``_FAN_MIN_SHARE`` of the
   element's rest volume (corners of L-shaped pieces seen from a centre near their
   side) are free, as in 2D.
2. *Vertices stay inside their element* (same function): in an element with more
   than eight vertices (more than a hexahedron's corners: the merged cells'
   mid-points, and the hanging vertices that finer neighbours put on a coarse
   element's faces and edges) every vertex keeps ``ORIENTATION_FLOOR`` of the rest
   volume of the tetrahedron it makes with the boundary triangle that the ray from
   it through the element's centre leaves the element by. **Hanging vertices**:
   the boundary triangles of a coarse face have the face's corners only, so the
   fan does not see the vertices in between; this opposite-face floor is what keeps
   each of them from being pushed through its coarse element and out of the far
   side, and toward the outside a hanging vertex is a corner of its finer
   neighbours' triangles, whose fan tetrahedra hold it. What is left: a hanging
   vertex may sink into its coarse element (the finer neighbours then overlap the
   coarse element's inside) with only the elastic forces and this far floor against
   it; coarse elements are inside the body, so the surface does not show it.
3. *Surface self-contact* (:func:`resolve_self_contact_3d`): a surface vertex ``p``
   closer than ``thickness`` to a surface triangle, on its outward side, is pushed
   apart from the triangle's closest point ``u a + s b + w c`` (barycentric weights,
   Ericson's closest point as the manipulator uses:
   :func:`~gradelastic_env.sim.contact._closest_on_triangle`) along their line:
   ``Δp = w_p λ n``, ``Δa = -w_a u λ n`` (and ``b``, ``c`` alike), ``λ = depth / (w_p +
   u² w_a + s² w_b + w² w_c)``; their approaching normal velocity is removed
   (inelastic, frictionless) and their angular momentum restored (a vertex of the
   pair that rests on a wall the push would take it into moves only along the
   wall, as the floors' vertices do, and the others take the gap:
   :func:`_resolve_pair_along_walls`); a pair within
   ``_SLACK`` of the thickness counts as clear, as a tetrahedron within ``_SLACK`` of
   its floor does (a projection lands a hair short, and the sweeps would go on
   repeating it until ``CONSTRAINT_PASSES``). A vertex behind the triangle is on the
   material's side and is left alone. The pairs come from a Verlet
   list (:func:`list_candidates_3d`): every surface vertex–triangle pair within
   ``margin``, found per surface quad in a uniform grid of the surface vertices (cells
   ``2 margin`` wide, the vertices sorted by cell with an insertion sort, as the
   order barely changes between lists: a triangle meets a few vertices besides its
   own, where a sweep along one axis, as in 2D, meets the whole slab of the surface
   it lies in), except pairs closer than ``exclude`` at rest: the triangles of the
   surface quads around the vertex (at rest 0, or ``1/√2`` voxels for the far
   triangle of a quad the vertex is a corner of; every other pair is at least a voxel
   apart), and the separate vertices that voxels touching only at an edge or a corner
   put at one place. The list is renewed when a surface vertex has moved by more
   than ``(margin - thickness) / 2`` beyond the rigid motion that best fits the
   surface to where it was listed (:func:`surface_drift_3d`; 2D subtracts the mean
   displacement only, so a spinning body renews its list as it turns).

As in 2D, nothing here acts on a tangled body (``status[3]``, ``body_tangled``), and
:func:`body_is_sound_3d` (every fan and opposite-face tetrahedron on or above its
floor) is part of what the tangled logic checks
(:mod:`~gradelastic_env.sim.tangled`).

Cost when nothing is near: the element pass's gate skips every element below
``STRAIN_GATE`` of RMS strain, and a list at rest is empty (every pair outside
``exclude`` is at least a voxel apart, beyond the margin): a sub-step pays a test
per element and the drift of the surface vertices.

The projections run after the vertex pass's floor and walls: the floors' moves of a
vertex resting on a wall keep only their part along it (:func:`_along_walls`), and
the world puts any vertex the other projections pushed through a half-plane back on
it after each sweep (:func:`~gradelastic_env.sim.contact.clamp_half_planes`), so no
vertex ends a sub-step inside a wall (before, one could end a step up to 0.3 voxels
inside a floor). When every pass still projects and the walls took vertices back
from the last (a hard impact on a wall), the floors get one more pass before the
manipulator and the walls (``advance._contacts``).

What it does not do (measured on a ball 8): the sweeps stop at
``CONSTRAINT_PASSES``, so after a hard impact (10 voxels/s flat onto a floor, the
ball flattened to a sixth of its height) the worst fan tetrahedron keeps 0.055 of its
rest volume, about half its floor (none inside out: -0.6 without); two parts closing
faster than about 14 voxels/s (7 each) can still pass the thickness between sub-steps
despite the world's travel bound; and a
kinematic manipulator that presses the body far into a floor fights the floors, so
the sub-steps and the cost of a control step grow many times.

Cost while the manipulator pushes (Push3D-v0's ball 8 pushed by its cylinder, per
sub-step run, one thread): about 50 us for the elements, vertices and the
manipulator, and 180 us here: the candidate list (0.25 renewals per sub-step at about
370 us each: the vertices near the manipulator move fast beyond the rigid motion, so
the drift bound is reached every four sub-steps), the floor sweeps (1.85 sweeps over
about 44 elements above the energy gate, which the ball's weight alone puts most of
them above), the pairs (about 470 listed, mostly neighbouring surface vertices
pressed closer than the margin) and the manipulator's contact again. The world's
travel bound (``SELF_CONTACT_TRAVEL_3D``) doubles the sub-steps (8.7 per control
step instead of 4): the vertices the manipulator presses move at about twice its
speed, relative to their neighbours too.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import contact as _contact_module
from . import elastic as _elastic_module
from . import self_contact as _self_contact_module
from .contact import _closest_on_triangle
from .elastic import extract_rotation_3d, quat_to_matrix
from .faces import element_faces
from .mesh import Mesh
from .numba_cache import tie_cache_to_callees
from .self_contact import _FAN_MIN_SHARE, _SLACK, ORIENTATION_FLOOR

__all__ = [
    "ELEMENT_PASSES",
    "body_is_sound_3d",
    "closest_point",
    "element_floors_met_3d",
    "keep_elements_unfolded_3d",
    "list_candidates_3d",
    "resolve_self_contact_3d",
    "self_contact_sweep_3d",
    "surface_drift_3d",
    "tetrahedra",
    "tetrahedron_volume_gradient",
]

#: Most sweeps over one element's tetrahedra per call: an element's fan tetrahedra
#: share its centre, so one projection moves every other's volume; they settle far
#: faster element by element than in sweeps over the whole body.
ELEMENT_PASSES = 8
# The drift's rotation fit (any rotation gives a valid bound; a better fit renews less).
_DRIFT_ITERATIONS = 8
_DRIFT_TOL = 1e-6
# Elements with more vertices than this get the opposite-face floors (a hexahedron's
# corners need none: a corner can only pass the far faces by passing the centre, which
# turns fan tetrahedra over).
_HEX_CORNERS = 8


def tetrahedra(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """The floored tetrahedra of every element of a 3D mesh (see the module
    docstring): ``(tet_offsets (E+1,), tet_entries (P, 4) int64)``, per element first
    the fan rows ``(-1, ka, kb, kc)`` (one per boundary triangle of
    :func:`~gradelastic_env.sim.faces.element_faces`), then, in an element with more
    than eight vertices, one row ``(kp, ka, kb, kc)`` per vertex with the boundary
    triangle that the ray from it through the centre leaves the element by (the
    nearest exit beyond the centre; rows of positive rest volume only). Built once
    per mesh, in Python."""
    faces = element_faces(mesh)
    X = np.asarray(mesh.rest_positions, dtype=np.float64)
    offsets = np.asarray(mesh.element_offsets, dtype=np.int64)
    verts = np.asarray(mesh.element_vertices, dtype=np.int64)
    tri_offsets = faces.element_triangle_offsets
    rows: list[np.ndarray] = []
    counts = np.zeros(len(offsets) - 1, dtype=np.int64)
    for e in range(len(offsets) - 1):
        lo, hi = int(offsets[e]), int(offsets[e + 1])
        ring = verts[lo:hi]
        entry_of = {int(u): lo + k for k, u in enumerate(ring)}
        tris = faces.triangles[faces.element_triangles[tri_offsets[e]:tri_offsets[e + 1]]]
        fan = np.array([[-1] + [entry_of[int(u)] for u in t] for t in tris],
                       dtype=np.int64).reshape(-1, 4)
        rows.append(fan)
        counts[e] += len(fan)
        if hi - lo <= _HEX_CORNERS or len(tris) == 0:
            continue
        c = X[ring].mean(axis=0)
        a, b, cc = X[tris[:, 0]], X[tris[:, 1]], X[tris[:, 2]]
        e1, e2 = b - a, cc - a
        for k, p_id in enumerate(ring):
            p = X[p_id]
            d = c - p  # the ray p + s d passes the centre at s = 1
            h = np.cross(d, e2)
            det = np.einsum("ij,ij->i", e1, h)
            ok = np.abs(det) > 1e-12 * np.linalg.norm(d) * np.linalg.norm(e1, axis=1) ** 2
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            sv = p - a
            bu = np.einsum("ij,ij->i", sv, h) * inv
            qv = np.cross(sv, e1)
            bv = np.einsum("j,ij->i", d, qv) * inv
            s = np.einsum("ij,ij->i", e2, qv) * inv
            tol = 1e-9
            hit = (ok & (s > 1.0 + tol) & (bu >= -tol) & (bv >= -tol) & (bu + bv <= 1.0 + tol)
                   & np.all(tris != p_id, axis=1))
            if not hit.any():
                continue
            j = int(np.flatnonzero(hit)[np.argmin(s[hit])])
            vol = np.dot(a[j] - p, np.cross(b[j] - p, cc[j] - p)) / 6.0
            if vol > 0.0:
                rows.append(np.array([[lo + k] + [entry_of[int(u)] for u in tris[j]]],
                                     dtype=np.int64))
                counts[e] += 1
    tet_offsets = np.zeros(len(offsets), dtype=np.int64)
    np.cumsum(counts, out=tet_offsets[1:])
    entries = (np.concatenate(rows) if rows else np.zeros((0, 4), dtype=np.int64))
    return tet_offsets, np.ascontiguousarray(entries, dtype=np.int64)


# --- geometry -------------------------------------------------------------------------


@njit(cache=True)
def _det3(ax, ay, az, bx, by, bz, cx, cy, cz):
    """``a · (b × c)``."""
    return ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)


@njit(cache=True)
def tetrahedron_volume_gradient(ox, oy, oz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """``(volume, gax, gay, gaz, gbx, gby, gbz, gcx, gcy, gcz)`` of the tetrahedron with
    apex ``o`` and triangle ``a b c``: its signed volume ``det(a - o, b - o, c - o) / 6``
    and its gradient at ``a, b, c`` (``g_a = (b - o) × (c - o) / 6`` and cyclic; at the
    apex ``-(g_a + g_b + g_c)``). The gradient of a translation- and rotation-invariant
    volume sums to zero and has no moment: what keeps momentum and angular momentum."""
    ux, uy, uz = ax - ox, ay - oy, az - oz
    vx, vy, vz = bx - ox, by - oy, bz - oz
    wx, wy, wz = cx - ox, cy - oy, cz - oz
    vol = _det3(ux, uy, uz, vx, vy, vz, wx, wy, wz) / 6.0
    gax, gay, gaz = _cross6(vx, vy, vz, wx, wy, wz)
    gbx, gby, gbz = _cross6(wx, wy, wz, ux, uy, uz)
    gcx, gcy, gcz = _cross6(ux, uy, uz, vx, vy, vz)
    return vol, gax, gay, gaz, gbx, gby, gbz, gcx, gcy, gcz


@njit(cache=True)
def _cross6(ux, uy, uz, vx, vy, vz):
    """``(u × v) / 6``."""
    return ((uy * vz - uz * vy) / 6.0, (uz * vx - ux * vz) / 6.0, (ux * vy - uy * vx) / 6.0)


@njit(cache=True)
def closest_point(x, p, a, b, c):
    """``(distance, u, s, w, dx, dy, dz)`` from vertex ``p`` to the triangle of vertices
    ``a b c`` (rows of ``x``): the closest point is ``u a + s b + w c`` and ``d = p -
    closest``."""
    u, s, w = _closest_on_triangle(x[p, 0], x[p, 1], x[p, 2], x[a, 0], x[a, 1], x[a, 2],
                                   x[b, 0], x[b, 1], x[b, 2], x[c, 0], x[c, 1], x[c, 2])
    dx = x[p, 0] - (u * x[a, 0] + s * x[b, 0] + w * x[c, 0])
    dy = x[p, 1] - (u * x[a, 1] + s * x[b, 1] + w * x[c, 1])
    dz = x[p, 2] - (u * x[a, 2] + s * x[b, 2] + w * x[c, 2])
    return math.sqrt(dx * dx + dy * dy + dz * dz), u, s, w, dx, dy, dz


@njit(cache=True)
def _centre(x, element_vertices, lo, hi):
    n = hi - lo
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for k in range(lo, hi):
        u = element_vertices[k]
        cx += x[u, 0]
        cy += x[u, 1]
        cz += x[u, 2]
    return cx / n, cy / n, cz / n


@njit(cache=True)
def _rest_volume(q, k0, ka, kb, kc):
    """Rest volume of a row from the rest offsets (the centre is their origin)."""
    ox = 0.0
    oy = 0.0
    oz = 0.0
    if k0 >= 0:
        ox = q[k0, 0]
        oy = q[k0, 1]
        oz = q[k0, 2]
    return _det3(q[ka, 0] - ox, q[ka, 1] - oy, q[ka, 2] - oz, q[kb, 0] - ox, q[kb, 1] - oy,
                 q[kb, 2] - oz, q[kc, 0] - ox, q[kc, 1] - oy, q[kc, 2] - oz) / 6.0


@njit(cache=True)
def _element_rest_volume(q, tet_entries, t0, t1):
    """The element's rest volume: the sum of its fan rows (the divergence theorem)."""
    vol = 0.0
    for r in range(t0, t1):
        if tet_entries[r, 0] < 0:
            vol += _rest_volume(q, -1, tet_entries[r, 1], tet_entries[r, 2], tet_entries[r, 3])
    return vol


@njit(cache=True)
def _floor(q, tet_entries, r, element_volume):
    """Floor of row ``r``: ``ORIENTATION_FLOOR`` of its rest volume (from the current
    rest offsets), or ``-inf`` when it holds less than ``_FAN_MIN_SHARE`` of the
    element's."""
    v0 = _rest_volume(q, tet_entries[r, 0], tet_entries[r, 1], tet_entries[r, 2],
                      tet_entries[r, 3])
    if not v0 > _FAN_MIN_SHARE * element_volume:
        return -np.inf
    return ORIENTATION_FLOOR * v0


@njit(cache=True)
def _volume_now(x, element_vertices, tet_entries, r, cx, cy, cz):
    """Current signed volume of row ``r`` (``c`` the element's centre)."""
    k0 = tet_entries[r, 0]
    ox = cx
    oy = cy
    oz = cz
    if k0 >= 0:
        p = element_vertices[k0]
        ox = x[p, 0]
        oy = x[p, 1]
        oz = x[p, 2]
    a = element_vertices[tet_entries[r, 1]]
    b = element_vertices[tet_entries[r, 2]]
    c = element_vertices[tet_entries[r, 3]]
    return _det3(x[a, 0] - ox, x[a, 1] - oy, x[a, 2] - oz, x[b, 0] - ox, x[b, 1] - oy,
                 x[b, 2] - oz, x[c, 0] - ox, x[c, 1] - oy, x[c, 2] - oz) / 6.0


@njit(cache=True)
def element_floors_met_3d(x, element_vertices, q, lo, hi, tet_offsets, tet_entries, e):
    """Whether every fan and opposite-face tetrahedron of element ``e`` (entries
    ``lo:hi``) is on or above its floor (the 3D ``_element_floors_met``)."""
    t0 = tet_offsets[e]
    t1 = tet_offsets[e + 1]
    if t0 == t1:
        return True
    volume = _element_rest_volume(q, tet_entries, t0, t1)
    cx, cy, cz = _centre(x, element_vertices, lo, hi)
    for r in range(t0, t1):
        floor = _floor(q, tet_entries, r, volume)
        if floor == -np.inf:
            continue
        if _volume_now(x, element_vertices, tet_entries, r, cx, cy, cz) < (1.0 - _SLACK) * floor:
            return False
    return True


@njit(cache=True)
def body_is_sound_3d(x, element_offsets, element_vertices, q, tet_offsets, tet_entries):
    """Whether every fan and opposite-face tetrahedron is on or above its floor."""
    for e in range(element_offsets.shape[0] - 1):
        if not element_floors_met_3d(x, element_vertices, q, element_offsets[e],
                                     element_offsets[e + 1], tet_offsets, tet_entries, e):
            return False
    return True


# --- momentum ---------------------------------------------------------------------------


@njit(cache=True)
def _restore_spin_3d(x, v, inv_mass, group, tx, ty, tz):
    """Give the vertices ``group`` (an array of ids, or a tuple) back the angular
    momentum ``τ = (tx, ty, tz)`` that a position projection added (``Σ m Δx × v``), by
    the rigid spin ``Δv_i = ω × (x_i - c)`` about their centre of mass ``c`` with
    ``I ω = -τ`` (``I`` their inertia tensor about ``c``): ``Σ m Δv = 0``,
    ``Σ m (x - c) × Δv = -τ``, the least ``Σ m |Δv|²`` that does it. Pinned vertices
    (``inv_mass == 0``) are left alone; a group on one line cannot spin about it, and
    ``τ`` of a projection along that line has no component about it (the solve is
    regularised there)."""
    if tx == 0.0 and ty == 0.0 and tz == 0.0:
        return
    mass = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for u in group:
        if inv_mass[u] > 0.0:
            m = 1.0 / inv_mass[u]
            mass += m
            cx += m * x[u, 0]
            cy += m * x[u, 1]
            cz += m * x[u, 2]
    if not mass > 0.0:
        return
    cx /= mass
    cy /= mass
    cz /= mass
    sxx = 0.0
    syy = 0.0
    szz = 0.0
    sxy = 0.0
    sxz = 0.0
    syz = 0.0
    for u in group:
        if inv_mass[u] > 0.0:
            m = 1.0 / inv_mass[u]
            rx = x[u, 0] - cx
            ry = x[u, 1] - cy
            rz = x[u, 2] - cz
            sxx += m * rx * rx
            syy += m * ry * ry
            szz += m * rz * rz
            sxy += m * rx * ry
            sxz += m * rx * rz
            syz += m * ry * rz
    trace = sxx + syy + szz
    if not trace > 0.0:  # all at one point: nothing to spin (nor was anything moved)
        return
    # I = tr(S) 1 - S, S the second moment
    i00 = syy + szz
    i11 = sxx + szz
    i22 = sxx + syy
    i01 = -sxy
    i02 = -sxz
    i12 = -syz
    c00 = i11 * i22 - i12 * i12
    c01 = i02 * i12 - i01 * i22
    c02 = i01 * i12 - i02 * i11
    det = i00 * c00 + i01 * c01 + i02 * c02
    if not det > 1e-12 * trace * trace * trace:  # collinear: regularise the line's axis
        eps = 1e-12 * trace
        i00 += eps
        i11 += eps
        i22 += eps
        c00 = i11 * i22 - i12 * i12
        c01 = i02 * i12 - i01 * i22
        c02 = i01 * i12 - i02 * i11
        det = i00 * c00 + i01 * c01 + i02 * c02
    c11 = i00 * i22 - i02 * i02
    c12 = i01 * i02 - i00 * i12
    c22 = i00 * i11 - i01 * i01
    wx = -(c00 * tx + c01 * ty + c02 * tz) / det
    wy = -(c01 * tx + c11 * ty + c12 * tz) / det
    wz = -(c02 * tx + c12 * ty + c22 * tz) / det
    for u in group:
        if inv_mass[u] > 0.0:
            rx = x[u, 0] - cx
            ry = x[u, 1] - cy
            rz = x[u, 2] - cz
            v[u, 0] += wy * rz - wz * ry
            v[u, 1] += wz * rx - wx * rz
            v[u, 2] += wx * ry - wy * rx


# --- constraints 1 and 2: the elements' tetrahedra ---------------------------------------


@njit(cache=True)
def _gradient(m, k0, ka, kb, kc, g0x, g0y, g0z, gax, gay, gaz, gbx, gby, gbz, gcx, gcy, gcz,
              sx, sy, sz):
    """The row's volume gradient at entry ``m`` of its element: its own corner's (the
    apex ``k0``, ``ka``, ``kb``, ``kc``) plus the centre's share ``s`` (for a fan row)."""
    if m == k0:
        return sx + g0x, sy + g0y, sz + g0z
    if m == ka:
        return sx + gax, sy + gay, sz + gaz
    if m == kb:
        return sx + gbx, sy + gby, sz + gbz
    if m == kc:
        return sx + gcx, sy + gcy, sz + gcz
    return sx, sy, sz


# A vertex this close to a wall (relative to its element's size) rests on it.
_ON_WALL = 1e-9


@njit(cache=True)
def _along_walls(x, u, dx, dy, dz, plane_normal, plane_offset, reach):
    """The move ``(dx, dy, dz)`` of vertex ``u`` without the part that would take it
    into a half-plane ``n·x >= offset`` it rests on (within ``reach``): a vertex the
    walls hold slides along them, so a floor is met by the others and not undone by
    the walls after the sweep."""
    for p in range(plane_offset.shape[0]):
        nx = plane_normal[p, 0]
        ny = plane_normal[p, 1]
        nz = plane_normal[p, 2]
        if nx * x[u, 0] + ny * x[u, 1] + nz * x[u, 2] - plane_offset[p] > reach:
            continue
        into = nx * dx + ny * dy + nz * dz
        if into < 0.0:
            dx -= into * nx
            dy -= into * ny
            dz -= into * nz
    return dx, dy, dz


@njit(cache=True)
def _project_tetrahedron(x, v, inv_mass, element_vertices, lo, hi, tet_entries, r, floor, now,
                         plane_normal, plane_offset, reach):
    """Move the element's vertices along the gradient of row ``r``'s volume so that it
    reaches ``floor`` (mass-weighted), remove its shrinking rate and give back the
    angular momentum of the move (see the module docstring). A vertex resting on a
    wall (``plane_normal``, ``plane_offset``; within ``reach``) moves only along it
    (:func:`_along_walls`): the wall takes the rest, as it takes a vertex's weight."""
    k0 = tet_entries[r, 0]
    ka = tet_entries[r, 1]
    kb = tet_entries[r, 2]
    kc = tet_entries[r, 3]
    n = hi - lo
    if k0 >= 0:
        p = element_vertices[k0]
        ox = x[p, 0]
        oy = x[p, 1]
        oz = x[p, 2]
    else:
        ox, oy, oz = _centre(x, element_vertices, lo, hi)
    a = element_vertices[ka]
    b = element_vertices[kb]
    c = element_vertices[kc]
    _, gax, gay, gaz, gbx, gby, gbz, gcx, gcy, gcz = tetrahedron_volume_gradient(
        ox, oy, oz, x[a, 0], x[a, 1], x[a, 2], x[b, 0], x[b, 1], x[b, 2], x[c, 0], x[c, 1],
        x[c, 2])
    g0x = -(gax + gbx + gcx)
    g0y = -(gay + gby + gcy)
    g0z = -(gaz + gbz + gcz)
    sx = 0.0
    sy = 0.0
    sz = 0.0
    if k0 < 0:  # the apex is the centre: its gradient spread over every vertex
        sx = g0x / n
        sy = g0y / n
        sz = g0z / n
    wsum = 0.0
    rate = 0.0
    for m in range(lo, hi):
        u = element_vertices[m]
        dx, dy, dz = _gradient(m, k0, ka, kb, kc, g0x, g0y, g0z, gax, gay, gaz, gbx, gby, gbz,
                               gcx, gcy, gcz, sx, sy, sz)
        rate += v[u, 0] * dx + v[u, 1] * dy + v[u, 2] * dz
        # (g·d = |d|² for the move d along the walls, so λ Σ w |d|² is the volume's gain)
        dx, dy, dz = _along_walls(x, u, dx, dy, dz, plane_normal, plane_offset, reach)
        wsum += inv_mass[u] * (dx * dx + dy * dy + dz * dz)
    if not wsum > 0.0:
        return False
    lam = (floor - now) / wsum
    mu = -rate / wsum if rate < 0.0 else 0.0
    tx = 0.0  # Σ m Δx × v / λ = Σ g × v over the vertices that move
    ty = 0.0
    tz = 0.0
    for m in range(lo, hi):
        u = element_vertices[m]
        dx, dy, dz = _gradient(m, k0, ka, kb, kc, g0x, g0y, g0z, gax, gay, gaz, gbx, gby, gbz,
                               gcx, gcy, gcz, sx, sy, sz)
        dx, dy, dz = _along_walls(x, u, dx, dy, dz, plane_normal, plane_offset, reach)
        w = inv_mass[u]
        x[u, 0] += w * lam * dx
        x[u, 1] += w * lam * dy
        x[u, 2] += w * lam * dz
        v[u, 0] += w * mu * dx
        v[u, 1] += w * mu * dy
        v[u, 2] += w * mu * dz
        if w > 0.0:
            tx += dy * v[u, 2] - dz * v[u, 1]
            ty += dz * v[u, 0] - dx * v[u, 2]
            tz += dx * v[u, 1] - dy * v[u, 0]
    _restore_spin_3d(x, v, inv_mass, element_vertices[lo:hi], lam * tx, lam * ty, lam * tz)
    return True


@njit(cache=True)
def keep_elements_unfolded_3d(x, v, inv_mass, element_offsets, element_vertices, q,
                              elem_energy, gate_energy, tet_offsets, tet_entries,
                              element_body=None, body_tangled=None, plane_normal=None,
                              plane_offset=None):
    """Constraints 1 and 2 of the module docstring: project every fan and
    opposite-face tetrahedron below its floor back onto it (floors from the current
    rest offsets ``q``) and remove its shrinking rate; elements whose elastic energy
    is below ``gate_energy`` are skipped, as in 2D, and so are the elements of a
    tangled body (``body_tangled[element_body[e]]``, when given). The vertices that
    rest on a wall (``plane_normal (P, 3)``, ``plane_offset (P,)``, when given) move
    only along it. Returns the number of tetrahedra projected."""
    if plane_offset is None:
        normals = np.zeros((0, 3))
        offsets_ = np.zeros(0)
    else:
        normals = plane_normal
        offsets_ = plane_offset
    projected = 0
    for e in range(element_offsets.shape[0] - 1):
        if elem_energy[e] < gate_energy[e]:
            continue
        if element_body is not None and body_tangled[element_body[e]] != 0:
            continue
        t0 = tet_offsets[e]
        t1 = tet_offsets[e + 1]
        if t0 == t1:
            continue
        lo = element_offsets[e]
        hi = element_offsets[e + 1]
        volume = -1.0  # the element's rest volume, once needed
        cx, cy, cz = _centre(x, element_vertices, lo, hi)
        for _ in range(ELEMENT_PASSES):
            here = 0
            for r in range(t0, t1):
                now = _volume_now(x, element_vertices, tet_entries, r, cx, cy, cz)
                v0 = _rest_volume(q, tet_entries[r, 0], tet_entries[r, 1], tet_entries[r, 2],
                                  tet_entries[r, 3])
                if now >= (1.0 - _SLACK) * ORIENTATION_FLOOR * v0:
                    continue  # (the common case, without the element's volume)
                if volume < 0.0:
                    volume = _element_rest_volume(q, tet_entries, t0, t1)
                floor = _floor(q, tet_entries, r, volume)
                if floor == -np.inf or now >= (1.0 - _SLACK) * floor:
                    continue
                # resting on a wall: as close as the vertex pass leaves it (its round-off)
                reach = _ON_WALL * volume ** (1.0 / 3.0)
                if _project_tetrahedron(x, v, inv_mass, element_vertices, lo, hi, tet_entries,
                                        r, floor, now, normals, offsets_, reach):
                    here += 1
                    cx, cy, cz = _centre(x, element_vertices, lo, hi)  # it moved with them
            projected += here
            if here == 0:
                break
    return projected


# --- constraint 3: surface self-contact ---------------------------------------------------


@njit(cache=True)
def _cell(x, u, x0, y0, z0, g, nx, ny, nz):
    """Grid cell ``(ix, iy, iz)`` of vertex ``u`` (clamped to the grid)."""
    ix = min(max(int((x[u, 0] - x0) / g), 0), nx - 1)
    iy = min(max(int((x[u, 1] - y0) / g), 0), ny - 1)
    iz = min(max(int((x[u, 2] - z0) / g), 0), nz - 1)
    return ix, iy, iz


@njit(cache=True)
def _on_quad(surface_tris, f0, f1, p):
    """Whether ``p`` is a corner of the triangles ``f0 <= f < f1`` (one surface quad)."""
    for f in range(f0, f1):
        if p == surface_tris[f, 0] or p == surface_tris[f, 1] or p == surface_tris[f, 2]:
            return True
    return False


@njit(cache=True)
def list_candidates_3d(x, rest, surface_tris, surface_vertices, order, keys, reference, margin,
                       exclude, candidates):
    """List the ``(vertex, triangle)`` pairs within ``margin`` (see the module
    docstring); remember the surface positions in ``reference``. The broad phase is a
    uniform grid of cells ``2 margin`` wide over the surface's bounding box:
    ``order (S, 1)`` holds the surface vertices sorted by cell (``keys (S, 1)``, the
    cell's index ``ix + nx (iy + ny iz)``; an insertion sort, as the order barely
    changes between lists), and each surface quad (triangles ``2f, 2f + 1``) looks up
    the rows of cells its box (widened by ``margin``) covers by bisection. A quad's
    own corners are never paired with its triangles (at rest ``1/√2`` voxels from
    them at most: they are among the triangles around the vertex that the world's
    ``exclude`` leaves out). Returns ``(count, complete)``:
    ``complete`` is False when ``candidates`` was too small for all of them."""
    n_s = surface_vertices.shape[0]
    cap = candidates.shape[0]
    if n_s == 0:
        return 0, True
    x0 = np.inf
    y0 = np.inf
    z0 = np.inf
    x1 = -np.inf
    y1 = -np.inf
    z1 = -np.inf
    for i in range(n_s):
        u = surface_vertices[i]
        reference[i, 0] = x[u, 0]
        reference[i, 1] = x[u, 1]
        reference[i, 2] = x[u, 2]
        x0 = min(x0, x[u, 0])
        y0 = min(y0, x[u, 1])
        z0 = min(z0, x[u, 2])
        x1 = max(x1, x[u, 0])
        y1 = max(y1, x[u, 1])
        z1 = max(z1, x[u, 2])
    g = 2.0 * margin
    nx = int((x1 - x0) / g) + 1
    ny = int((y1 - y0) / g) + 1
    nz = int((z1 - z0) / g) + 1
    for i in range(n_s):
        ix, iy, iz = _cell(x, surface_vertices[order[i, 0]], x0, y0, z0, g, nx, ny, nz)
        keys[i, 0] = ix + nx * (iy + ny * iz)
    for i in range(1, n_s):  # insertion sort by cell
        key = keys[i, 0]
        o = order[i, 0]
        j = i - 1
        while j >= 0 and keys[j, 0] > key:
            keys[j + 1, 0] = keys[j, 0]
            order[j + 1, 0] = order[j, 0]
            j -= 1
        keys[j + 1, 0] = key
        order[j + 1, 0] = o
    count = 0
    complete = True
    n_t = surface_tris.shape[0]
    for f0 in range(0, n_t, 2):  # a quad's two triangles (rows 2f, 2f + 1) share a box
        f1 = min(f0 + 2, n_t)
        lox = np.inf
        loy = np.inf
        loz = np.inf
        hix = -np.inf
        hiy = -np.inf
        hiz = -np.inf
        for f in range(f0, f1):
            for k in range(3):
                u = surface_tris[f, k]
                lox = min(lox, x[u, 0])
                loy = min(loy, x[u, 1])
                loz = min(loz, x[u, 2])
                hix = max(hix, x[u, 0])
                hiy = max(hiy, x[u, 1])
                hiz = max(hiz, x[u, 2])
        lox -= margin
        loy -= margin
        loz -= margin
        hix += margin
        hiy += margin
        hiz += margin
        ix0 = min(max(int((lox - x0) / g), 0), nx - 1)
        ix1 = min(max(int((hix - x0) / g), 0), nx - 1)
        iy0 = min(max(int((loy - y0) / g), 0), ny - 1)
        iy1 = min(max(int((hiy - y0) / g), 0), ny - 1)
        iz0 = min(max(int((loz - z0) / g), 0), nz - 1)
        iz1 = min(max(int((hiz - z0) / g), 0), nz - 1)
        for iz in range(iz0, iz1 + 1):
            for iy in range(iy0, iy1 + 1):
                first = ix0 + nx * (iy + ny * iz)
                last = ix1 + nx * (iy + ny * iz)
                i0 = 0  # first sorted vertex in a cell >= first
                i1 = n_s
                while i0 < i1:
                    mid = (i0 + i1) // 2
                    if keys[mid, 0] < first:
                        i0 = mid + 1
                    else:
                        i1 = mid
                j = i0
                while j < n_s and keys[j, 0] <= last:
                    p = surface_vertices[order[j, 0]]
                    j += 1
                    if (x[p, 0] < lox or x[p, 0] > hix or x[p, 1] < loy or x[p, 1] > hiy
                            or x[p, 2] < loz or x[p, 2] > hiz):
                        continue
                    if _on_quad(surface_tris, f0, f1, p):
                        continue
                    for f in range(f0, f1):
                        a = surface_tris[f, 0]
                        b = surface_tris[f, 1]
                        c = surface_tris[f, 2]
                        dist, _, _, _, _, _, _ = closest_point(x, p, a, b, c)
                        if not dist < margin:
                            continue
                        rdist, _, _, _, _, _, _ = closest_point(rest, p, a, b, c)
                        if rdist < exclude:
                            continue
                        if count < cap:
                            candidates[count, 0] = p
                            candidates[count, 1] = f
                            count += 1
                        else:
                            complete = False
    return count, complete


@njit(cache=True)
def surface_drift_3d(x, surface_vertices, reference):
    """Largest displacement of a surface vertex since ``reference`` that a rigid motion
    does not explain: ``max_i |x_i - c - R (r_i - c_r)|`` with ``c, c_r`` the means and
    ``R`` the rotation that best fits the surface to its reference (the polar rotation
    of their cross-covariance, :func:`~gradelastic_env.sim.elastic.extract_rotation_3d`
    from the identity). Any rigid motion bounds how far each pair's distance has
    moved (by twice this), so a spinning or tumbling body keeps its list while its
    shape does."""
    n_s = surface_vertices.shape[0]
    if n_s == 0:
        return 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    rx = 0.0
    ry = 0.0
    rz = 0.0
    for i in range(n_s):
        u = surface_vertices[i]
        cx += x[u, 0]
        cy += x[u, 1]
        cz += x[u, 2]
        rx += reference[i, 0]
        ry += reference[i, 1]
        rz += reference[i, 2]
    cx /= n_s
    cy /= n_s
    cz /= n_s
    rx /= n_s
    ry /= n_s
    rz /= n_s
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for i in range(n_s):
        u = surface_vertices[i]
        px = x[u, 0] - cx
        py = x[u, 1] - cy
        pz = x[u, 2] - cz
        qx = reference[i, 0] - rx
        qy = reference[i, 1] - ry
        qz = reference[i, 2] - rz
        a00 += px * qx
        a01 += px * qy
        a02 += px * qz
        a10 += py * qx
        a11 += py * qy
        a12 += py * qz
        a20 += pz * qx
        a21 += pz * qy
        a22 += pz * qz
    qw, qi, qj, qk = extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, 1.0, 0.0,
                                         0.0, 0.0, _DRIFT_ITERATIONS, _DRIFT_TOL)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qi, qj, qk)
    worst = 0.0
    for i in range(n_s):
        u = surface_vertices[i]
        qx = reference[i, 0] - rx
        qy = reference[i, 1] - ry
        qz = reference[i, 2] - rz
        dx = x[u, 0] - cx - (r00 * qx + r01 * qy + r02 * qz)
        dy = x[u, 1] - cy - (r10 * qx + r11 * qy + r12 * qz)
        dz = x[u, 2] - cz - (r20 * qx + r21 * qy + r22 * qz)
        worst = max(worst, dx * dx + dy * dy + dz * dz)
    return math.sqrt(worst)


@njit(cache=True)
def _into_wall(x, u, dx, dy, dz, plane_normal, plane_offset, reach):
    """Whether the move ``(dx, dy, dz)`` takes vertex ``u``, resting on a wall (within
    ``reach``), into it."""
    for k in range(plane_offset.shape[0]):
        nx = plane_normal[k, 0]
        ny = plane_normal[k, 1]
        nz = plane_normal[k, 2]
        if (nx * x[u, 0] + ny * x[u, 1] + nz * x[u, 2] - plane_offset[k] <= reach
                and nx * dx + ny * dy + nz * dz < 0.0):
            return True
    return False


@njit(cache=True)
def _pair_on_walls(x, p, a, b, c, nx, ny, nz, plane_normal, plane_offset, reach):
    """Whether pushing the pair apart along ``n`` (``p`` out, ``a b c`` in) would take
    one of its vertices into a wall it rests on (within ``reach``)."""
    return (_into_wall(x, p, nx, ny, nz, plane_normal, plane_offset, reach)
            or _into_wall(x, a, -nx, -ny, -nz, plane_normal, plane_offset, reach)
            or _into_wall(x, b, -nx, -ny, -nz, plane_normal, plane_offset, reach)
            or _into_wall(x, c, -nx, -ny, -nz, plane_normal, plane_offset, reach))


@njit(cache=True)
def _resolve_pair_along_walls(x, v, inv_mass, p, a, b, c, u, s, w, nx, ny, nz, depth,
                              plane_normal, plane_offset, reach):
    """:func:`resolve_self_contact_3d`'s projection of one pair of which a vertex rests
    on a wall that the push apart would take it into: as the floors do
    (:func:`_along_walls`), such a vertex moves only along the wall and the others
    take the gap (the wall takes the rest, as it takes the vertex's weight). Without
    this the walls put the vertex back after every pass and the pair stays in contact
    (a soft ball resting on the table: a vertex of its contact patch under the
    neighbouring triangles of its sagging side, projected in every one of the passes
    in a fifth of the sub-steps). ``depth`` is the gap still to open; the move is the
    least mass-weighted one along the allowed directions, its approaching normal
    velocity removed and its angular momentum given back as for a free pair (the
    walls are external: they take momentum). Returns whether it moved anything."""
    share = (1.0, u, s, w)
    group = (p, a, b, c)
    sign = (1.0, -1.0, -1.0, -1.0)
    dirs = np.empty((4, 3))
    wsum = 0.0
    for i in range(4):
        q = group[i]
        dx, dy, dz = _along_walls(x, q, sign[i] * nx, sign[i] * ny, sign[i] * nz,
                                  plane_normal, plane_offset, reach)
        dirs[i, 0] = dx
        dirs[i, 1] = dy
        dirs[i, 2] = dz
        # the gap opens by share · (n · move) per unit of the vertex's move
        wsum += inv_mass[q] * share[i] * share[i] * sign[i] * (nx * dx + ny * dy + nz * dz)
    if not wsum > 0.0:
        return False
    lam = depth / wsum
    vn = 0.0
    for i in range(4):
        q = group[i]
        vn += sign[i] * share[i] * (v[q, 0] * nx + v[q, 1] * ny + v[q, 2] * nz)
    j = -vn / wsum if vn < 0.0 else 0.0
    tx = 0.0  # Σ m Δx × v over the vertices that move
    ty = 0.0
    tz = 0.0
    for i in range(4):
        q = group[i]
        g = inv_mass[q] * share[i]
        if not g > 0.0:
            continue
        x[q, 0] += g * lam * dirs[i, 0]
        x[q, 1] += g * lam * dirs[i, 1]
        x[q, 2] += g * lam * dirs[i, 2]
        v[q, 0] += g * j * dirs[i, 0]
        v[q, 1] += g * j * dirs[i, 1]
        v[q, 2] += g * j * dirs[i, 2]
        tx += share[i] * (dirs[i, 1] * v[q, 2] - dirs[i, 2] * v[q, 1])
        ty += share[i] * (dirs[i, 2] * v[q, 0] - dirs[i, 0] * v[q, 2])
        tz += share[i] * (dirs[i, 0] * v[q, 1] - dirs[i, 1] * v[q, 0])
    _restore_spin_3d(x, v, inv_mass, group, lam * tx, lam * ty, lam * tz)
    return True


@njit(cache=True)
def resolve_self_contact_3d(x, v, inv_mass, surface_tris, candidates, count, thickness,
                            vertex_body=None, body_tangled=None, plane_normal=None,
                            plane_offset=None):
    """Resolve the listed pairs closer than ``(1 - _SLACK) thickness`` (in list
    order, in place), but those with a vertex of a tangled body
    (``body_tangled[vertex_body[i]]``, when given). With the walls (``plane_normal
    (P, 3)``, ``plane_offset (P,)``, when given) a pair with a vertex that rests on a
    wall the push would take it into moves along that wall
    (:func:`_resolve_pair_along_walls`). Returns the number of pairs in contact."""
    contacts = 0
    for k in range(count):
        p = candidates[k, 0]
        f = candidates[k, 1]
        a = surface_tris[f, 0]
        b = surface_tris[f, 1]
        c = surface_tris[f, 2]
        if vertex_body is not None and (body_tangled[vertex_body[p]] != 0
                                        or body_tangled[vertex_body[a]] != 0):
            continue
        dist, u, s, w, dx, dy, dz = closest_point(x, p, a, b, c)
        if not dist < (1.0 - _SLACK) * thickness:
            continue
        e1x = x[b, 0] - x[a, 0]
        e1y = x[b, 1] - x[a, 1]
        e1z = x[b, 2] - x[a, 2]
        e2x = x[c, 0] - x[a, 0]
        e2y = x[c, 1] - x[a, 1]
        e2z = x[c, 2] - x[a, 2]
        mx = e1y * e2z - e1z * e2y
        my = e1z * e2x - e1x * e2z
        mz = e1x * e2y - e1y * e2x
        if dist > 1e-12 * thickness:
            if not (dx * mx + dy * my + dz * mz) > 0.0:  # behind: the material's side
                continue
            nx = dx / dist
            ny = dy / dist
            nz = dz / dist
        else:  # on the triangle: out along its normal
            lm = math.sqrt(mx * mx + my * my + mz * mz)
            if not lm > 0.0:
                continue
            nx = mx / lm
            ny = my / lm
            nz = mz / lm
        wp = inv_mass[p]
        wa = inv_mass[a] * u
        wb = inv_mass[b] * s
        wc = inv_mass[c] * w
        # resting on a wall: as close as the walls' clamp leaves it (its round-off)
        if plane_offset is not None and _pair_on_walls(x, p, a, b, c, nx, ny, nz, plane_normal,
                                                       plane_offset, _ON_WALL * thickness):
            if _resolve_pair_along_walls(x, v, inv_mass, p, a, b, c, u, s, w, nx, ny, nz,
                                         thickness - dist, plane_normal, plane_offset,
                                         _ON_WALL * thickness):
                contacts += 1
            continue
        wsum = wp + wa * u + wb * s + wc * w
        if not wsum > 0.0:
            continue
        contacts += 1
        lam = (thickness - dist) / wsum
        x[p, 0] += wp * lam * nx
        x[p, 1] += wp * lam * ny
        x[p, 2] += wp * lam * nz
        x[a, 0] -= wa * lam * nx
        x[a, 1] -= wa * lam * ny
        x[a, 2] -= wa * lam * nz
        x[b, 0] -= wb * lam * nx
        x[b, 1] -= wb * lam * ny
        x[b, 2] -= wb * lam * nz
        x[c, 0] -= wc * lam * nx
        x[c, 1] -= wc * lam * ny
        x[c, 2] -= wc * lam * nz
        vn = 0.0
        for i in range(3):
            rel = v[p, i] - u * v[a, i] - s * v[b, i] - w * v[c, i]
            vn += rel * (nx if i == 0 else (ny if i == 1 else nz))
        if vn < 0.0:
            j = -vn / wsum
            v[p, 0] += wp * j * nx
            v[p, 1] += wp * j * ny
            v[p, 2] += wp * j * nz
            v[a, 0] -= wa * j * nx
            v[a, 1] -= wa * j * ny
            v[a, 2] -= wa * j * nz
            v[b, 0] -= wb * j * nx
            v[b, 1] -= wb * j * ny
            v[b, 2] -= wb * j * nz
            v[c, 0] -= wc * j * nx
            v[c, 1] -= wc * j * ny
            v[c, 2] -= wc * j * nz
        # the angular momentum the move took: Σ m Δx × v with m Δx = λ n, -u λ n, -s λ n,
        # -w λ n (a pinned vertex, inv_mass 0, is not moved)
        sx = 0.0  # Σ (signed share) v over the moved vertices; τ = λ n × sv
        sy = 0.0
        sz = 0.0
        if wp > 0.0:
            sx += v[p, 0]
            sy += v[p, 1]
            sz += v[p, 2]
        if wa > 0.0:
            sx -= u * v[a, 0]
            sy -= u * v[a, 1]
            sz -= u * v[a, 2]
        if wb > 0.0:
            sx -= s * v[b, 0]
            sy -= s * v[b, 1]
            sz -= s * v[b, 2]
        if wc > 0.0:
            sx -= w * v[c, 0]
            sy -= w * v[c, 1]
            sz -= w * v[c, 2]
        _restore_spin_3d(x, v, inv_mass, (p, a, b, c), lam * (ny * sz - nz * sy),
                         lam * (nz * sx - nx * sz), lam * (nx * sy - ny * sx))
    return contacts


@njit(cache=True)
def self_contact_sweep_3d(x, v, inv_mass, element_offsets, element_vertices, q, elem_energy,
                          gate_energy, tet_offsets, tet_entries, rest, surface_tris,
                          surface_vertices, order, keys, reference, candidates, status,
                          thickness, margin, exclude, element_body, vertex_body,
                          body_tangled, plane_normal, plane_offset):
    """One sweep over the three constraints (the 3D
    :func:`~gradelastic_env.sim.self_contact.self_contact_sweep`, with the same
    arguments and ``status``, and the walls ``plane_normal``, ``plane_offset`` the
    floors' projections slide along; a tangled body is left alone). Returns the number
    of tetrahedra and surface pairs projected."""
    if status[3] != 0:
        projected = keep_elements_unfolded_3d(x, v, inv_mass, element_offsets,
                                              element_vertices, q, elem_energy, gate_energy,
                                              tet_offsets, tet_entries, element_body,
                                              body_tangled, plane_normal, plane_offset)
    else:  # (no lookups in the common case)
        projected = keep_elements_unfolded_3d(x, v, inv_mass, element_offsets,
                                              element_vertices, q, elem_energy, gate_energy,
                                              tet_offsets, tet_entries, None, None,
                                              plane_normal, plane_offset)
    if (status[0] == 0
            or 2.0 * surface_drift_3d(x, surface_vertices, reference) > margin - thickness):
        count, complete = list_candidates_3d(x, rest, surface_tris, surface_vertices, order,
                                             keys, reference, margin, exclude, candidates)
        status[0] = 1
        status[1] = count
        if not complete:
            status[2] += 1
    if status[3] != 0:
        projected += resolve_self_contact_3d(x, v, inv_mass, surface_tris, candidates,
                                             status[1], thickness, vertex_body, body_tangled,
                                             plane_normal, plane_offset)
    else:
        projected += resolve_self_contact_3d(x, v, inv_mass, surface_tris, candidates,
                                             status[1], thickness, None, None, plane_normal,
                                             plane_offset)
    return projected


# Kernels here call the contact module's closest point and the elastic module's rotation.
for _kernel in (closest_point, list_candidates_3d, resolve_self_contact_3d, surface_drift_3d,
                self_contact_sweep_3d):
    tie_cache_to_callees(_kernel, _contact_module, _elastic_module, _self_contact_module)

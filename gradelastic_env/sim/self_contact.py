"""The body may not pass through itself (2D): its elements may not be pressed
inside out, and a surface vertex may not pass through a surface edge.

Why: a kinematic circle pushes with whatever force it takes, and the
co-rotational elements resist with a force that stays bounded however far they
are squeezed. Driven at the shear-wave speed of a soft body or faster (the
stability sweep of issue 6: 1 to 50 body lengths/s on a body with a wave speed
of 1), the circle squeezes the layer in front of it through zero area, the layer
folds, the circle gets inside the body, and a folded patch can be held by its
neighbours (a local minimum of the energy). The body also wraps round the
circle, and its two sides met behind it and passed through each other. The
world therefore resolves the circle against every element side, not only the
surface (:func:`gradelastic_env.sim.world.element_sides`), and, per sub-step after
the circle's contact, the three constraints here.

Array layout (``V`` vertices, ``S`` surface vertices, ``E`` surface edges,
``nnz`` element entries):

* ``x, v (V, 2)`` — positions and velocities, updated **in place**;
* ``element_offsets, element_vertices`` — the mesh's counter-clockwise elements;
  ``q (nnz, 2)`` — the world's current rest offsets (plasticity changes them; the
  floors follow);
* ``elem_energy (E,)`` — the elastic energy of each element from this sub-step's
  element pass, ``gate_energy (E,)`` the energy below which it is not checked
  (:func:`gate_energies`);
* ``pair_offsets (E+1,)``, ``pair_entries (P, 3) int64`` — per element with more
  than four vertices, each vertex with the side of its element across from it,
  as entries of ``element_vertices`` (:func:`opposite_entries`);
* ``rest (V, 2)`` — the mesh's rest positions (which surface pairs may touch);
* ``surface_edges (E, 2) int64`` — directed with the material on the left (as in
  :mod:`gradelastic_env.sim.contact`), outward normal ``(dy, -dx) / |b - a|``;
* ``surface_vertices (S,) int64``; ``order (S, 2) int64``, ``keys (S, 2)``,
  ``reference (S, 2)`` — the broad phase's workspaces (surface vertices sorted
  by ``x`` and by ``y``; their positions when the candidates were listed);
* ``candidates (C, 2) int64`` — ``(vertex, edge)`` pairs tested each sub-step.

Constraints (position projections like the circle's contact, mass-weighted
along the gradient, followed by removing the velocity that violates them
further, and by a spin of the constraint's vertices that gives them back their
angular momentum: :func:`_restore_spin`). Momentum and angular momentum
``Σ m v``, ``Σ m x × v`` are kept up to round-off, as by the elastic forces:

* the gradient ``g`` of a translation- and rotation-invariant constraint sums to
  zero and has no moment (``Σ g_i = 0``, ``Σ x_i × g_i = 0``), so the position
  change ``m_i Δx_i = λ g_i`` keeps the centre of mass, and the velocity change
  ``m_i Δv_i = μ g_i`` (the same gradient: it is parallel to ``Δx_i``) keeps ``Σ m v``
  and has no moment about the moved positions either;
* but moving positions under unchanged velocities changes ``Σ m x × v`` by
  ``τ = Σ m_i Δx_i × v_i = λ Σ g_i × v_i`` (a spinning body's pushed-out vertex
  would keep its speed at a larger radius; in a body spinning rigidly at ``ω``, a
  triangle of area ``A`` gives ``τ = 2 ω λ A``). A velocity change along the gradient
  cannot undo that (no moment), so the vertices of the constraint (the element,
  or the contact's vertex and edge) get the smallest kinetic change that does: a
  rigid spin ``Δv_i = -τ/I · perp(x_i - c)`` about their centre of mass ``c``, with
  ``I = Σ m_i |x_i - c|²``. It adds no momentum and exactly ``-τ`` of angular
  momentum (the contact is frictionless; this is the only tangential change).

1. *Elements keep their orientation* (:func:`keep_elements_unfolded`): every fan
   triangle (centre, x_i, x_i+1), the centre being the mean of the element's
   vertices as in the force model, keeps ``ORIENTATION_FLOOR`` of its rest area.
   For a quad that is a positive Jacobian of its bilinear map.
2. *Vertices stay inside their element* (same function): in an element with
   more than four vertices every vertex keeps ``ORIENTATION_FLOOR`` of the rest
   area of the triangle it makes with the side across from it. The fan alone
   lets a vertex in the middle of a coarse element's side be pushed straight
   through the element and out of its far side (every fan triangle stays
   positive while the element folds over).
3. *Surface self-contact* (:func:`resolve_self_contact`): a surface vertex ``p``
   closer than ``thickness`` to a surface edge, on the edge's outward side, is
   pushed apart from the edge's closest point along their line (``Δp = w_p λ n``,
   ``Δa = -w_a (1-t) λ n``, ``Δb = -w_b t λ n``, ``λ = depth / (w_p + (1-t)² w_a +
   t² w_b)``), their approaching normal velocity removed (inelastic,
   frictionless), their angular momentum restored. A vertex behind the edge is on
   the material's side (across a thin part of the body) and is left alone. The
   pairs come from a Verlet list (:func:`list_candidates`): every surface
   vertex–edge pair within ``margin``, found by a sweep over the vertices sorted
   along the edge's long axis (insertion sorts: the order barely changes between
   lists), except pairs closer than ``exclude`` at rest (the edges at a vertex,
   and the separate vertices that voxels touching only at a corner put at one
   place). A pair's distance changes by at most twice the largest displacement of
   a surface vertex relative to their mean (:func:`surface_drift`), so the list is
   renewed once that exceeds ``(margin - thickness) / 2``. ``thickness`` must
   exceed how far a vertex moves toward an edge in one sub-step; the world uses
   0.3 voxels, above the manipulator's quarter voxel per sub-step.

The three are swept in turn, and the manipulator's contact and the walls (any
vertex a sweep pushed through one put back on it) after each sweep, until a sweep
projects nothing (at most ``CONSTRAINT_PASSES`` per sub-step; if every pass still
projected and the walls took vertices back from the last, one more pass of the
floors, the manipulator and the walls): one
sweep leaves each kind undoing part of what the others did. A start with
elements turned inside out on purpose (a mirrored or scrambled body) must pass
through itself to recover: the world marks it *tangled* (so it does a body the
manipulator lets go of while squeezed through itself), and nothing here acts
until it is untangled, with every fan and opposite-side triangle back above its
floor (:func:`body_is_sound`; ``World.tangled``). Fan and opposite-side
triangles of (nearly) zero rest area — a corner of an L-shaped or bar element
collinear with its neighbours' mean — are not constrained.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "CONSTRAINT_PASSES",
    "ORIENTATION_FLOOR",
    "STRAIN_GATE",
    "body_is_sound",
    "gate_energies",
    "keep_elements_unfolded",
    "list_candidates",
    "opposite_entries",
    "resolve_self_contact",
    "self_contact_sweep",
    "surface_drift",
]

#: Most sweeps over the three constraints per sub-step.
CONSTRAINT_PASSES = 4
#: Fraction of its rest area a fan or opposite-side triangle keeps.
ORIENTATION_FLOOR = 0.1
# A triangle within this fraction below its floor counts as on it: the area is
# quadratic in the positions, so a projection lands a hair short of the floor and
# would otherwise be repeated for ever.
_SLACK = 1e-3
#: RMS strain below which an element is not checked against its floors.
STRAIN_GATE = 0.05
#: Fan triangles with less than this fraction of their element's rest area are free.
_FAN_MIN_SHARE = 0.01


def opposite_entries(rest_positions: np.ndarray, element_offsets: np.ndarray,
                     element_vertices: np.ndarray):
    """For every vertex of an element with more than four vertices: the side of the
    same element that the ray from the vertex through the element's centre leaves
    it by. Returns ``(pair_offsets (E+1,), pair_entries (P, 3))``: per element, rows
    ``(k_p, k_a, k_b)`` of entries of ``element_vertices`` (the vertex and the side
    ``a -> b``), for triangles ``(a, b, p)`` of positive rest area. (A quad needs
    none: a vertex can only pass its opposite sides by passing its centre, which
    turns two of its fan triangles over.)"""
    X = np.asarray(rest_positions, dtype=np.float64)
    offsets = np.asarray(element_offsets, dtype=np.int64)
    verts = np.asarray(element_vertices, dtype=np.int64)
    rows = []
    counts = np.zeros(len(offsets) - 1, dtype=np.int64)
    for e in range(len(offsets) - 1):
        lo = int(offsets[e])
        ring = verts[lo:offsets[e + 1]]
        n = len(ring)
        if n <= 4:
            continue
        c = X[ring].mean(axis=0)
        for k in range(n):
            p = X[ring[k]]
            d = c - p
            best = None
            for j in range(n):
                jj = (j + 1) % n
                if k in (j, jj):
                    continue
                a, b = X[ring[j]], X[ring[jj]]
                # p + s d = a + t (b - a), s > 1 (beyond the centre), 0 <= t <= 1
                m = np.array([[d[0], a[0] - b[0]], [d[1], a[1] - b[1]]])
                if abs(np.linalg.det(m)) < 1e-12:
                    continue
                s_, t_ = np.linalg.solve(m, a - p)
                if s_ > 1.0 and -1e-9 <= t_ <= 1.0 + 1e-9 and (best is None or s_ < best[0]):
                    best = (s_, j, jj)
            if best is None:
                continue
            ab = X[ring[best[2]]] - X[ring[best[1]]]
            ap = p - X[ring[best[1]]]
            if ab[0] * ap[1] - ab[1] * ap[0] > 0.0:
                rows.append((lo + k, lo + best[1], lo + best[2]))
                counts[e] += 1
    pair_offsets = np.zeros(len(offsets), dtype=np.int64)
    np.cumsum(counts, out=pair_offsets[1:])
    entries = np.array(rows, dtype=np.int64).reshape(-1, 3)
    return pair_offsets, entries


def gate_energies(element_stiffness: np.ndarray, element_offsets: np.ndarray,
                  element_rest_offsets: np.ndarray) -> np.ndarray:
    """Per element: the elastic energy ``k/2 Σ|p - R q|²`` at an RMS strain of
    ``STRAIN_GATE``; an element below it is too little deformed to be near a
    floor (see :func:`keep_elements_unfolded`)."""
    q = np.asarray(element_rest_offsets, dtype=np.float64)
    offsets = np.asarray(element_offsets, dtype=np.int64)
    entry_element = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    scale = np.bincount(entry_element, weights=np.sum(q * q, axis=1), minlength=len(offsets) - 1)
    return 0.5 * np.asarray(element_stiffness, dtype=np.float64) * STRAIN_GATE**2 * scale


@njit(cache=True)
def _segment_distance(px, py, ax, ay, bx, by):
    """``(distance, t, dx, dy)`` from ``p`` to the segment ``a b``: the closest point
    is ``a + t (b - a)`` and ``(dx, dy) = p - closest``."""
    ex = bx - ax
    ey = by - ay
    l2 = ex * ex + ey * ey
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey) / l2
        t = min(max(t, 0.0), 1.0)
    dx = px - (ax + t * ex)
    dy = py - (ay + t * ey)
    return math.sqrt(dx * dx + dy * dy), t, dx, dy


@njit(cache=True)
def _sort_axis(x, surface_vertices, order, keys, axis):
    """Insertion sort of ``order[:, axis]`` by the vertices' coordinate ``axis``
    (nearly sorted already: the order barely changes between two lists)."""
    n_s = surface_vertices.shape[0]
    for i in range(n_s):
        keys[i, axis] = x[surface_vertices[order[i, axis]], axis]
    for i in range(1, n_s):
        key = keys[i, axis]
        o = order[i, axis]
        j = i - 1
        while j >= 0 and keys[j, axis] > key:
            keys[j + 1, axis] = keys[j, axis]
            order[j + 1, axis] = order[j, axis]
            j -= 1
        keys[j + 1, axis] = key
        order[j + 1, axis] = o


@njit(cache=True)
def list_candidates(x, rest, surface_edges, surface_vertices, order, keys, reference,
                    margin, exclude, candidates):
    """List the ``(vertex, edge)`` pairs within ``margin`` (see the module docstring);
    remember the surface positions in ``reference``. ``order, keys (S, 2)``: the
    surface vertices sorted by ``x`` and by ``y``; each edge sweeps the band across
    its own long axis (a vertical edge the vertices at its height: the surface
    crosses that band in few places, while it runs along the edge through the
    other). Returns ``(count, complete)``: ``complete`` is False when
    ``candidates`` was too small for all of them."""
    n_s = surface_vertices.shape[0]
    for i in range(n_s):
        reference[i, 0] = x[surface_vertices[i], 0]
        reference[i, 1] = x[surface_vertices[i], 1]
    _sort_axis(x, surface_vertices, order, keys, 0)
    _sort_axis(x, surface_vertices, order, keys, 1)
    cap = candidates.shape[0]
    count = 0
    complete = True
    for e in range(surface_edges.shape[0]):
        a = surface_edges[e, 0]
        b = surface_edges[e, 1]
        ax = x[a, 0]
        ay = x[a, 1]
        bx = x[b, 0]
        by = x[b, 1]
        axis = 0 if abs(bx - ax) >= abs(by - ay) else 1
        other = 1 - axis
        lo = min(x[a, axis], x[b, axis]) - margin
        hi = max(x[a, axis], x[b, axis]) + margin
        olo = min(x[a, other], x[b, other]) - margin
        ohi = max(x[a, other], x[b, other]) + margin
        # first sorted vertex with coordinate >= lo
        i0 = 0
        i1 = n_s
        while i0 < i1:
            mid = (i0 + i1) // 2
            if keys[mid, axis] < lo:
                i0 = mid + 1
            else:
                i1 = mid
        j = i0
        while j < n_s and keys[j, axis] <= hi:
            p = surface_vertices[order[j, axis]]
            j += 1
            if p == a or p == b:
                continue
            po = x[p, other]
            if po < olo or po > ohi:
                continue
            dist, t, dx, dy = _segment_distance(x[p, 0], x[p, 1], ax, ay, bx, by)
            if not dist < margin:
                continue
            rdist, t, dx, dy = _segment_distance(rest[p, 0], rest[p, 1], rest[a, 0],
                                                 rest[a, 1], rest[b, 0], rest[b, 1])
            if rdist < exclude:
                continue
            if count < cap:
                candidates[count, 0] = p
                candidates[count, 1] = e
                count += 1
            else:
                complete = False
    return count, complete


@njit(cache=True)
def surface_drift(x, surface_vertices, reference):
    """Largest displacement of a surface vertex since ``reference``, relative to the
    mean displacement."""
    n_s = surface_vertices.shape[0]
    if n_s == 0:
        return 0.0
    mx = 0.0
    my = 0.0
    for i in range(n_s):
        mx += x[surface_vertices[i], 0] - reference[i, 0]
        my += x[surface_vertices[i], 1] - reference[i, 1]
    mx /= n_s
    my /= n_s
    worst = 0.0
    for i in range(n_s):
        dx = x[surface_vertices[i], 0] - reference[i, 0] - mx
        dy = x[surface_vertices[i], 1] - reference[i, 1] - my
        worst = max(worst, dx * dx + dy * dy)
    return math.sqrt(worst)


@njit(cache=True)
def _restore_spin(x, v, inv_mass, group, torque):
    """Give the vertices ``group`` (an array of ids, or a tuple) back the angular
    momentum ``torque`` that a position projection added (``Σ m Δx × v``: see the
    module docstring), by the rigid spin about their centre of mass that does it
    with the least kinetic change (``Σ m |Δv|²`` least under ``Σ m Δv = 0``,
    ``Σ m x × Δv = -torque``). Pinned vertices (``inv_mass == 0``) are left alone."""
    if torque == 0.0:
        return
    mass = 0.0
    cx = 0.0
    cy = 0.0
    for u in group:
        if inv_mass[u] > 0.0:
            m = 1.0 / inv_mass[u]
            mass += m
            cx += m * x[u, 0]
            cy += m * x[u, 1]
    if not mass > 0.0:
        return
    cx /= mass
    cy /= mass
    inertia = 0.0
    for u in group:
        if inv_mass[u] > 0.0:
            rx = x[u, 0] - cx
            ry = x[u, 1] - cy
            inertia += (rx * rx + ry * ry) / inv_mass[u]
    if not inertia > 0.0:  # all at one point: nothing to spin (nor was anything moved)
        return
    omega = -torque / inertia
    for u in group:
        if inv_mass[u] > 0.0:
            v[u, 0] -= omega * (x[u, 1] - cy)
            v[u, 1] += omega * (x[u, 0] - cx)


@njit(cache=True)
def resolve_self_contact(x, v, inv_mass, surface_edges, candidates, count, thickness,
                         vertex_body=None, body_tangled=None):
    """Resolve the listed pairs closer than ``thickness`` (in list order, in place),
    but those with a vertex of a tangled body (``body_tangled[vertex_body[i]]``, when
    given). Returns the number of pairs in contact."""
    contacts = 0
    for c in range(count):
        p = candidates[c, 0]
        e = candidates[c, 1]
        a = surface_edges[e, 0]
        b = surface_edges[e, 1]
        if vertex_body is not None and (body_tangled[vertex_body[p]] != 0
                                        or body_tangled[vertex_body[a]] != 0):
            continue
        ax = x[a, 0]
        ay = x[a, 1]
        bx = x[b, 0]
        by = x[b, 1]
        dist, t, dx, dy = _segment_distance(x[p, 0], x[p, 1], ax, ay, bx, by)
        if not dist < thickness:
            continue
        ex = bx - ax
        ey = by - ay
        if dist > 1e-12 * thickness:
            if not (dx * ey - dy * ex) > 0.0:  # behind the edge: the material's side
                continue
            nx = dx / dist
            ny = dy / dist
        else:  # on the edge: out along its normal
            le = math.sqrt(ex * ex + ey * ey)
            if not le > 0.0:
                continue
            nx = ey / le
            ny = -ex / le
        wp = inv_mass[p]
        wa = inv_mass[a] * (1.0 - t)
        wb = inv_mass[b] * t
        wsum = wp + wa * (1.0 - t) + wb * t
        if not wsum > 0.0:
            continue
        contacts += 1
        lam = (thickness - dist) / wsum
        x[p, 0] += wp * lam * nx
        x[p, 1] += wp * lam * ny
        x[a, 0] -= wa * lam * nx
        x[a, 1] -= wa * lam * ny
        x[b, 0] -= wb * lam * nx
        x[b, 1] -= wb * lam * ny
        vn = ((v[p, 0] - (1.0 - t) * v[a, 0] - t * v[b, 0]) * nx
              + (v[p, 1] - (1.0 - t) * v[a, 1] - t * v[b, 1]) * ny)
        if vn < 0.0:
            j = -vn / wsum
            v[p, 0] += wp * j * nx
            v[p, 1] += wp * j * ny
            v[a, 0] -= wa * j * nx
            v[a, 1] -= wa * j * ny
            v[b, 0] -= wb * j * nx
            v[b, 1] -= wb * j * ny
        # the angular momentum the move took: Σ m Δx × v with m Δx = λ n, -(1-t) λ n,
        # -t λ n (a pinned vertex, inv_mass 0, is not moved)
        torque = 0.0
        if wp > 0.0:
            torque += nx * v[p, 1] - ny * v[p, 0]
        if wa > 0.0:
            torque -= (1.0 - t) * (nx * v[a, 1] - ny * v[a, 0])
        if wb > 0.0:
            torque -= t * (nx * v[b, 1] - ny * v[b, 0])
        _restore_spin(x, v, inv_mass, (p, a, b), lam * torque)
    return contacts


@njit(cache=True)
def _fan_floor(q, k, j, area_share):
    """Floor of the fan triangle of entries ``k -> j``: ``ORIENTATION_FLOOR`` of its
    rest area (from the current rest offsets ``q``), or ``-inf`` when it is
    degenerate (less than ``_FAN_MIN_SHARE`` of its element's rest area)."""
    a0 = 0.5 * (q[k, 0] * q[j, 1] - q[k, 1] * q[j, 0])
    if not a0 > _FAN_MIN_SHARE * area_share:
        return -np.inf
    return ORIENTATION_FLOOR * a0


@njit(cache=True)
def _element_floors_met(x, element_vertices, q, lo, hi, pair_offsets, pair_entries, e):
    """Whether every fan and opposite-side triangle of element ``e`` (entries
    ``lo:hi``) is on or above its floor."""
    n = hi - lo
    cx = 0.0
    cy = 0.0
    area = 0.0
    for k in range(lo, hi):
        cx += x[element_vertices[k], 0]
        cy += x[element_vertices[k], 1]
        j = k + 1 if k + 1 < hi else lo
        area += 0.5 * (q[k, 0] * q[j, 1] - q[k, 1] * q[j, 0])
    cx /= n
    cy /= n
    for k in range(lo, hi):
        j = k + 1 if k + 1 < hi else lo
        floor = _fan_floor(q, k, j, area)
        i = element_vertices[k]
        jv = element_vertices[j]
        now = 0.5 * ((x[i, 0] - cx) * (x[jv, 1] - cy) - (x[i, 1] - cy) * (x[jv, 0] - cx))
        if now < (1.0 - _SLACK) * floor:
            return False
    for r in range(pair_offsets[e], pair_offsets[e + 1]):
        kp = pair_entries[r, 0]
        ka = pair_entries[r, 1]
        kb = pair_entries[r, 2]
        a0 = 0.5 * ((q[kb, 0] - q[ka, 0]) * (q[kp, 1] - q[ka, 1])
                    - (q[kb, 1] - q[ka, 1]) * (q[kp, 0] - q[ka, 0]))
        p = element_vertices[kp]
        a = element_vertices[ka]
        b = element_vertices[kb]
        now = 0.5 * ((x[b, 0] - x[a, 0]) * (x[p, 1] - x[a, 1])
                     - (x[b, 1] - x[a, 1]) * (x[p, 0] - x[a, 0]))
        if a0 > 0.0 and now < (1.0 - _SLACK) * ORIENTATION_FLOOR * a0:
            return False
    return True


@njit(cache=True)
def body_is_sound(x, element_offsets, element_vertices, q, pair_offsets, pair_entries):
    """Whether every fan and opposite-side triangle is on or above its floor."""
    for e in range(element_offsets.shape[0] - 1):
        if not _element_floors_met(x, element_vertices, q, element_offsets[e],
                                   element_offsets[e + 1], pair_offsets, pair_entries, e):
            return False
    return True


@njit(cache=True)
def _area_gradient(u, i, j, p, gix, giy, gjx, gjy, gpx, gpy, gx, gy):
    """The area's gradient at vertex ``u`` (see :func:`_project_triangle`)."""
    dx = -gx
    dy = -gy
    if u == i:
        dx += gix
        dy += giy
    elif u == j:
        dx += gjx
        dy += gjy
    elif u == p:
        dx += gpx
        dy += gpy
    return dx, dy


@njit(cache=True)
def _project_triangle(x, v, inv_mass, element_vertices, lo, hi, i, j, p, use_centre, floor,
                      area, gix, giy, gjx, gjy, gpx, gpy):
    """Move the element's vertices along the gradient of a triangle's area so that it
    reaches ``floor`` (mass-weighted), and remove its shrinking rate.

    The gradient is ``g_i, g_j`` at vertices ``i, j`` (and ``g_p`` at ``p`` when
    ``p >= 0``); with ``use_centre`` the triangle's third corner is the element's
    centre, the mean of its ``n`` vertices, which adds ``-(g_i + g_j)/n`` at every
    vertex. The gradient of a translation- and rotation-invariant area sums to zero
    and has no moment, so the move keeps the centre of mass and the velocity change
    keeps momentum and angular momentum; the angular momentum the move itself adds
    (``λ Σ g × v``) is taken back by a spin of the element (:func:`_restore_spin`)."""
    n = hi - lo
    gx = 0.0
    gy = 0.0
    if use_centre:
        gx = (gix + gjx) / n
        gy = (giy + gjy) / n
    wsum = 0.0
    rate = 0.0
    for m in range(lo, hi):
        u = element_vertices[m]
        dx, dy = _area_gradient(u, i, j, p, gix, giy, gjx, gjy, gpx, gpy, gx, gy)
        wsum += inv_mass[u] * (dx * dx + dy * dy)
        rate += v[u, 0] * dx + v[u, 1] * dy
    if not wsum > 0.0:
        return False
    lam = (floor - area) / wsum
    mu = -rate / wsum if rate < 0.0 else 0.0
    torque = 0.0  # Σ m Δx × v / λ = Σ g × v over the vertices that move
    for m in range(lo, hi):
        u = element_vertices[m]
        dx, dy = _area_gradient(u, i, j, p, gix, giy, gjx, gjy, gpx, gpy, gx, gy)
        w = inv_mass[u]
        x[u, 0] += w * lam * dx
        x[u, 1] += w * lam * dy
        v[u, 0] += w * mu * dx
        v[u, 1] += w * mu * dy
        if w > 0.0:
            torque += dx * v[u, 1] - dy * v[u, 0]
    _restore_spin(x, v, inv_mass, element_vertices[lo:hi], lam * torque)
    return True


@njit(cache=True)
def keep_elements_unfolded(x, v, inv_mass, element_offsets, element_vertices, q, elem_energy,
                           gate_energy, pair_offsets, pair_entries, element_body=None,
                           body_tangled=None):
    """Constraints 1 and 2 of the module docstring: project every fan triangle, and
    every vertex's triangle with its opposite side, that is below its floor back
    onto it (floors from the current rest offsets ``q``, so a plastic body's new
    rest shape is respected) and remove its shrinking rate. Elements whose elastic
    energy (``elem_energy``, from this sub-step's element pass) is below
    ``gate_energy`` are skipped: an RMS strain under ``STRAIN_GATE`` is several
    times less than a vertex must move to bring a triangle near its floor; so are
    the elements of a tangled body (``body_tangled[element_body[e]]``, when given).
    Returns the number of triangles projected."""
    projected = 0
    for e in range(element_offsets.shape[0] - 1):
        if elem_energy[e] < gate_energy[e]:
            continue
        if element_body is not None and body_tangled[element_body[e]] != 0:
            continue
        lo = element_offsets[e]
        hi = element_offsets[e + 1]
        n = hi - lo
        area = 0.0
        cx = 0.0
        cy = 0.0
        for k in range(lo, hi):
            j = k + 1 if k + 1 < hi else lo
            area += 0.5 * (q[k, 0] * q[j, 1] - q[k, 1] * q[j, 0])
            cx += x[element_vertices[k], 0]
            cy += x[element_vertices[k], 1]
        cx /= n
        cy /= n
        for k in range(lo, hi):
            j = k + 1 if k + 1 < hi else lo
            floor = _fan_floor(q, k, j, area)
            if floor == -np.inf:
                continue
            i = element_vertices[k]
            jv = element_vertices[j]
            ax = x[i, 0] - cx
            ay = x[i, 1] - cy
            bx = x[jv, 0] - cx
            by = x[jv, 1] - cy
            now = 0.5 * (ax * by - ay * bx)
            if now >= (1.0 - _SLACK) * floor:
                continue
            # dA/dx_i = (b_y, -b_x)/2, dA/dx_j = (-a_y, a_x)/2, then the centre's share
            if _project_triangle(x, v, inv_mass, element_vertices, lo, hi, i, jv, -1, True,
                                 floor, now, 0.5 * by, -0.5 * bx, -0.5 * ay, 0.5 * ax, 0.0,
                                 0.0):
                projected += 1
                cx = 0.0  # the centre moved with the vertices
                cy = 0.0
                for m in range(lo, hi):
                    cx += x[element_vertices[m], 0]
                    cy += x[element_vertices[m], 1]
                cx /= n
                cy /= n
        for r in range(pair_offsets[e], pair_offsets[e + 1]):
            kp = pair_entries[r, 0]
            ka = pair_entries[r, 1]
            kb = pair_entries[r, 2]
            a0 = 0.5 * ((q[kb, 0] - q[ka, 0]) * (q[kp, 1] - q[ka, 1])
                        - (q[kb, 1] - q[ka, 1]) * (q[kp, 0] - q[ka, 0]))
            if not a0 > 0.0:
                continue
            floor = ORIENTATION_FLOOR * a0
            p = element_vertices[kp]
            a = element_vertices[ka]
            b = element_vertices[kb]
            abx = x[b, 0] - x[a, 0]
            aby = x[b, 1] - x[a, 1]
            now = 0.5 * (abx * (x[p, 1] - x[a, 1]) - aby * (x[p, 0] - x[a, 0]))
            if now >= (1.0 - _SLACK) * floor:
                continue
            # gradients of the area of (a, b, p): p: perp(b - a)/2, a: perp(p - b)/2,
            # b: perp(a - p)/2, with perp(u) = (-u_y, u_x)
            if _project_triangle(x, v, inv_mass, element_vertices, lo, hi, a, b, p, False,
                                 floor, now, -0.5 * (x[p, 1] - x[b, 1]),
                                 0.5 * (x[p, 0] - x[b, 0]), -0.5 * (x[a, 1] - x[p, 1]),
                                 0.5 * (x[a, 0] - x[p, 0]), -0.5 * aby, 0.5 * abx):
                projected += 1
    return projected


@njit(cache=True)
def self_contact_sweep(x, v, inv_mass, element_offsets, element_vertices, q, elem_energy,
                       gate_energy, pair_offsets, pair_entries, rest, surface_edges,
                       surface_vertices, order, keys, reference, candidates, status,
                       thickness, margin, exclude, element_body, vertex_body, body_tangled):
    """One sweep over the three constraints (see the module docstring); the world
    repeats it, with the manipulator's contact in between, until a sweep projects
    nothing (at most ``CONSTRAINT_PASSES`` per sub-step).

    ``status = [valid, count, overflows, tangled, unresolved]``: ``valid == 0`` asks
    for a new candidate list (the caller sets it after moving the state), ``count`` is
    the list's length, ``overflows`` counts lists that did not fit into ``candidates``,
    ``tangled != 0`` says that a body is tangled (``body_tangled (B,)`` of the bodies
    ``element_body (E,)``, ``vertex_body (V,)``: the world sets it for a body with
    elements inside out and clears it, with ``valid``, once the body is sound again:
    ``World.tangled``), and the constraints leave that body alone: it must pass
    through itself to recover. Returns the number of triangles and surface pairs
    projected."""
    if status[3] != 0:
        projected = keep_elements_unfolded(x, v, inv_mass, element_offsets, element_vertices,
                                           q, elem_energy, gate_energy, pair_offsets,
                                           pair_entries, element_body, body_tangled)
    else:  # (no lookups in the common case)
        projected = keep_elements_unfolded(x, v, inv_mass, element_offsets, element_vertices,
                                           q, elem_energy, gate_energy, pair_offsets,
                                           pair_entries)
    if status[0] == 0 or 2.0 * surface_drift(x, surface_vertices, reference) > margin - thickness:
        count, complete = list_candidates(x, rest, surface_edges, surface_vertices, order, keys,
                                          reference, margin, exclude, candidates)
        status[0] = 1
        status[1] = count
        if not complete:
            status[2] += 1
    if status[3] != 0:
        projected += resolve_self_contact(x, v, inv_mass, surface_edges, candidates,
                                          status[1], thickness, vertex_body, body_tangled)
    else:
        projected += resolve_self_contact(x, v, inv_mass, surface_edges, candidates,
                                          status[1], thickness)
    return projected

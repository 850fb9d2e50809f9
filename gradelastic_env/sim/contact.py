"""Contact of the rigid manipulator with the body's surface (DESIGN.md §5).

The manipulator is a *kinematic* circle (2D), sphere or vertical cylinder (3D): the
caller sets its centre and velocity for the current sub-step, and the body answers.
Contact is tested against *edges* (2D) and *triangles* (3D), not only against
vertices, so the circle cannot slip between two vertices. The world resolves it
against every element side (:func:`element_sides`, :func:`circle_contact_sides`) or
face (:func:`gradelastic_env.sim.faces.conforming_faces`,
:func:`sphere_contact_faces`, :func:`cylinder_contact_faces`), not only the surface,
so that a manipulator that squeezes the surface layer flat pushes the next layer
instead of getting between the layers.

The cylinder (:func:`cylinder_contact`) is the sphere's algorithm in the horizontal
plane: a rigid cylinder of ``radius`` round the vertical line (``z``, the last
coordinate) through ``center[:2]``, unbounded in height; each triangle's point
closest to that line (:func:`closest_to_axis`) and a horizontal normal, so that
without friction it never pushes along ``z``; it meets side faces from their
outward side and faces that look up or down from either (:data:`AXIS_FACING`).

Array layout (``V`` vertices, ``d`` dimensions, float64 unless stated):

* ``x (V, d)``, ``v (V, d)`` — vertex positions [length] and velocities
  [length/s]; both are updated **in place**;
* ``inv_mass (V,)`` — ``1 / m_i`` [1/mass]; ``0`` pins a vertex (it is never moved
  by the contact and takes its share of the impulse into its support);
* ``surface_edges (S, 2) int64`` — 2D, directed with the material on the *left*,
  so the outward normal of ``a -> b`` is ``(b - a)`` turned clockwise,
  ``(dy, -dx) / |b - a|``;
* ``surface_tris (T, 3) int64`` — 3D, counter-clockwise seen from outside (the
  outward normal is ``(b - a) x (c - a)``); build it once with
  :func:`surface_triangles` from the mesh's quads;
* ``faces (F, 3) int64``, ``n_surface`` — 3D, every element's boundary triangles,
  each outward from its element, the ``n_surface`` surface triangles first
  (:class:`~gradelastic_env.sim.faces.ElementFaces`); ``sides (S, 2)`` likewise in 2D;
* ``near`` — workspace of the shape of ``faces`` (``sides``): the ones within reach
  are copied into it per call (nothing is allocated);
* ``center (d,)`` [length], ``velocity (d,)`` [length/s] — the manipulator, already
  moved to where it is at the end of this sub-step;
* ``force_out (d,)`` — written with the force *on the manipulator* averaged over
  the sub-step, ``-impulse_on_body / dt`` [mass·length/s²].

Algorithm (per call; position-based, like the projection step of PBD):

1. For every surface edge (triangle) whose bounding box comes within ``radius``
   of the centre (the cheap bound), find the closest point ``p`` of the element to
   the centre, with barycentric coordinates ``b_j``. Only elements with the centre
   on their *outward* side are considered: a centre behind the element (inside
   the body) is ignored, so a manipulator cannot pull a vertex through from
   inside, and a centre that got inside the body produces no force at all rather
   than a huge one (in 3D, a vertex still inside the sphere or cylinder after the
   sweeps, its faces looking away, is then put out along the ray from the centre:
   :func:`_vertex_sweep`). The element is *in contact* when it penetrates
   (``depth = radius - |p - c| > tol``) or when it touches (within ``tol`` of
   ``radius``) and its contact point approaches the centre faster than
   ``tol / dt`` (it would penetrate by more than ``tol`` in the next sub-step);
   ``tol = DEPTH_TOLERANCE · radius``.
2. A penetrating element's vertices move along the contact normal
   ``n = (p - c) / |p - c|`` so that ``p`` ends at distance ``radius``:
   ``Δx_j = w_j b_j / Σ_k b_k² w_k · depth`` (``w = inv_mass``), the
   least-mass-weighted change that moves ``p`` by ``depth``.
3. Velocities: the relative velocity of ``p`` with respect to the manipulator
   loses its approaching normal component (perfectly inelastic), and its
   tangential part is reduced by Coulomb friction, the tangential impulse clamped
   to ``friction ×`` the normal impulse. The impulse ``J`` at ``p`` is shared as
   ``Δv_j = w_j b_j J``, so the body's momentum changes by exactly ``J`` when no
   vertex of the element is pinned (a pinned vertex passes its share ``b_j J`` to
   its support; ``force_out`` always reports the full ``-ΣJ / dt``).

Shared vertices and edges: elements are resolved **one after the other, in
place** (Gauss–Seidel). When the circle touches the vertex between two edges, the
first edge moves that vertex out to exactly ``radius`` and sets its normal
relative velocity to zero, so the second edge sees neither penetration nor
approach and adds nothing: the vertex is pushed once (the *max* of the two
corrections, not their sum) and the impulse is counted once. Moving an
element's vertices out along ``n`` can only increase their distance to the
centre (``p`` is the closest point of a convex set), but it can tilt a
neighbouring element back in, and a neighbour's impulse (friction in particular)
can make an already resolved contact approach again, so the sweep repeats, up to
``CONTACT_PASSES`` times, until a sweep finds no contact. Fully pinned elements
cannot be resolved and are skipped.

Order: the first sweep starts with a read-only scan that finds the deepest
element (and ends the call at once when nothing is within reach, so a sub-step
without contact costs one scan of the surface). That element is resolved first,
then the others in storage order; later sweeps (clean-up of small residuals)
run in storage order. Resolving a shallow vertex contact before the deep face contact next to
it would push the shared vertex sideways along the tilted vertex normal; starting
at the deepest cuts the resulting order dependence of the force: for a flat row
pressed by a circle, reversing the edge order changed the force by up to ~23% of
the normal force in storage order, ~7% deepest-first. It is not zero (a circle
pressed straight down over a row's vertex feels ~5% sideways, mirrored when the
order is reversed): Gauss–Seidel without per-contact accumulated impulses, which
would need scratch storage, is order-dependent, and these kernels allocate
nothing per call. Momentum is exact whatever the order.

Tunnelling is prevented by the caller, not here: the manipulator must not move
more than a fraction of ``min(radius, voxel_size)`` per sub-step (see
:func:`manipulator_substep_bound`), so a penetration is always shallow and seen
from the outward side. The projection adds no stiffness to the stability bound
of DESIGN.md §3.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "AXIS_FACING",
    "CONTACT_PASSES",
    "DEPTH_TOLERANCE",
    "circle_contact",
    "circle_contact_sides",
    "clamp_half_planes",
    "closest_to_axis",
    "cylinder_contact",
    "cylinder_contact_faces",
    "element_sides",
    "inside_surface",
    "manipulator_substep_bound",
    "sphere_contact",
    "sphere_contact_faces",
    "surface_triangles",
]

#: Maximum Gauss–Seidel sweeps over the surface per call. One sweep resolves an
#: isolated contact exactly; the others settle neighbours that tilt back in.
CONTACT_PASSES = 8

#: Penetrations shallower than this fraction of the radius are left alone: they
#: are round-off from the previous correction (a resolved contact sits at exactly
#: ``radius``), and re-resolving them would only inflate the contact count.
DEPTH_TOLERANCE = 1e-9

#: The cylinder meets a face unless the face looks away from its axis by more than
#: this cosine (its outward normal within 60 degrees of the horizontal direction from
#: the axis to the contact point): side faces only from their outward side, as the
#: sphere meets them, and faces that look up or down (horizontal at rest) from either.
AXIS_FACING = 0.5

# A closest point closer than this fraction of the radius to the centre has no
# usable direction ``p - c``; the element's inward normal is used instead.
_DEGENERATE = 1e-12


def manipulator_substep_bound(
    speed: float, radius: float, voxel_size: float, fraction: float = 0.25
) -> float:
    """Largest sub-step [s] that keeps the manipulator from tunnelling.

    The manipulator may move at most ``fraction * min(radius, voxel_size)`` per
    sub-step, so it can neither jump over a surface edge (one voxel long) nor get
    its centre past the surface before the contact sees it. ``speed`` is the
    manipulator's maximum speed [length/s]; a speed of zero gives ``inf`` (the
    manipulator sets no limit). The world takes the minimum with the elastic
    stability step.
    """
    speed = float(speed)
    radius = float(radius)
    voxel_size = float(voxel_size)
    fraction = float(fraction)
    if not (math.isfinite(speed) and speed >= 0.0):
        raise ValueError(f"speed must be finite and >= 0, got {speed}")
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be finite and > 0, got {radius}")
    if not (math.isfinite(voxel_size) and voxel_size > 0.0):
        raise ValueError(f"voxel_size must be finite and > 0, got {voxel_size}")
    if not (0.0 < fraction <= 1.0):
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if speed == 0.0:
        return math.inf
    return fraction * min(radius, voxel_size) / speed


def surface_triangles(surface_faces: np.ndarray) -> np.ndarray:
    """Split the mesh's surface quads into triangles, keeping the outward side.

    ``surface_faces (F, 4)`` quads with corners ``q0 q1 q2 q3`` in right-hand
    order around the outward normal become ``(2F, 3) int64`` triangles: row ``2f``
    is ``(q0, q1, q2)`` and row ``2f + 1`` is ``(q0, q2, q3)`` (split along the
    ``q0``–``q2`` diagonal), both with the quad's cyclic order and so the same
    outward normal. Call it once per mesh, not per step.
    """
    faces = np.asarray(surface_faces)
    if faces.ndim != 2 or faces.shape[1] != 4:
        raise ValueError(f"surface_faces must have shape (F, 4), got {faces.shape}")
    faces = faces.astype(np.int64, copy=False)
    tris = np.empty((2 * len(faces), 3), dtype=np.int64)
    tris[0::2] = faces[:, [0, 1, 2]]
    tris[1::2] = faces[:, [0, 2, 3]]
    return tris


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


@njit(cache=True)
def _add(arr, j, s, nx, ny, nz, d):
    """``arr[j] += s * n`` for a ``d``-vector ``n`` given as three scalars."""
    arr[j, 0] += s * nx
    arr[j, 1] += s * ny
    if d == 3:
        arr[j, 2] += s * nz


@njit(cache=True)
def _resolve(
    x, v, inv_mass, nvert, i0, i1, i2, b0, b1, b2, nx, ny, nz, depth, tol, vtol, mvel, friction
):
    """Resolve one contact of an edge (``nvert = 2``) or triangle (``nvert = 3``).

    ``b*`` are the barycentric coordinates of the closest point, ``n`` the unit
    contact normal pointing from the manipulator's centre into the body and
    ``depth = radius - distance`` (it may be slightly negative inside the touching
    skin). It is a contact when penetrating deeper than ``tol`` or approaching
    faster than ``vtol``; then the penetration is removed (if deeper than
    ``tol``) and the velocity projected (if approaching at all). Returns
    ``(contact, Jx, Jy, Jz)`` with ``J`` the impulse given to the body at the
    contact point.
    """
    d = x.shape[1]
    w0 = inv_mass[i0]
    w1 = inv_mass[i1]
    w2 = 0.0
    if nvert == 3:
        w2 = inv_mass[i2]
    else:
        b2 = 0.0
    # Σ b_k² w_k: how far the contact point moves per unit of correction (and how
    # much its velocity changes per unit impulse). Zero only if all are pinned.
    wsum = b0 * b0 * w0 + b1 * b1 * w1 + b2 * b2 * w2
    if not wsum > 0.0:
        return False, 0.0, 0.0, 0.0

    # Relative velocity of the contact point with respect to the manipulator.
    rx = b0 * v[i0, 0] + b1 * v[i1, 0] - mvel[0]
    ry = b0 * v[i0, 1] + b1 * v[i1, 1] - mvel[1]
    rz = 0.0
    if nvert == 3:
        rx += b2 * v[i2, 0]
        ry += b2 * v[i2, 1]
    if d == 3:
        rz = b0 * v[i0, 2] + b1 * v[i1, 2] - mvel[2]
        if nvert == 3:
            rz += b2 * v[i2, 2]
    vn = rx * nx + ry * ny + rz * nz
    penetrating = depth > tol
    if not (penetrating or vn < -vtol):
        return False, 0.0, 0.0, 0.0

    if penetrating:
        # Positions: move the contact point out by exactly ``depth``.
        s = depth / wsum
        _add(x, i0, w0 * b0 * s, nx, ny, nz, d)
        _add(x, i1, w1 * b1 * s, nx, ny, nz, d)
        if nvert == 3:
            _add(x, i2, w2 * b2 * s, nx, ny, nz, d)

    if not vn < 0.0:
        # Separating or sliding: no normal impulse, hence (Coulomb) no friction.
        return True, 0.0, 0.0, 0.0

    # Normal impulse that cancels the approach, then friction capped by it.
    jn = -vn / wsum
    tx = rx - vn * nx
    ty = ry - vn * ny
    tz = rz - vn * nz
    vt = math.sqrt(tx * tx + ty * ty + tz * tz)
    jx = jn * nx
    jy = jn * ny
    jz = jn * nz
    if vt > 0.0 and friction > 0.0:
        jt = min(vt / wsum, friction * jn)  # full stop, or sliding at the cone
        jx -= jt * tx / vt
        jy -= jt * ty / vt
        jz -= jt * tz / vt

    _add(v, i0, w0 * b0, jx, jy, jz, d)
    _add(v, i1, w1 * b1, jx, jy, jz, d)
    if nvert == 3:
        _add(v, i2, w2 * b2, jx, jy, jz, d)
    return True, jx, jy, jz


@njit(cache=True)
def _check_args(radius, friction, dt):
    if not dt > 0.0:
        raise ValueError("dt must be > 0")
    if not friction >= 0.0:
        raise ValueError("friction must be >= 0")
    if not radius >= 0.0:
        raise ValueError("radius must be >= 0")


@njit(cache=True)
def _edge_within(x, edges, e, cx, cy, rs):
    """Whether edge ``e`` comes within ``rs`` of ``c`` (from either side), with
    ``(t, dx, dy)``: its closest point ``a + t (b - a)`` and ``closest - c``, and the
    edge vector ``(ex, ey)`` and its squared length."""
    a = edges[e, 0]
    b = edges[e, 1]
    ax = x[a, 0]
    ay = x[a, 1]
    bx = x[b, 0]
    by = x[b, 1]
    # Cheap bound: the edge's box must reach into the circle's box.
    if min(ax, bx) > cx + rs or max(ax, bx) < cx - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if min(ay, by) > cy + rs or max(ay, by) < cy - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ex = bx - ax
    ey = by - ay
    l2 = ex * ex + ey * ey
    t = 0.0
    if l2 > 0.0:
        t = ((cx - ax) * ex + (cy - ay) * ey) / l2
        t = min(max(t, 0.0), 1.0)
    dx = ax + t * ex - cx  # centre -> closest point
    dy = ay + t * ey - cy
    # also False for NaN; divergence is the world's check
    return dx * dx + dy * dy < rs * rs, t, dx, dy, ex, ey, l2


@njit(cache=True)
def _edge_geometry(x, surface_edges, e, cx, cy, r, rs):
    """Contact geometry of edge ``e`` with the circle ``(c, r)``.

    Returns ``(hit, t, nx, ny, depth)``: ``hit`` when the edge comes within the
    touching skin ``rs`` of the centre *from its outward side*; ``t`` the
    barycentric coordinate of the closest point ``p = (1 - t) x_a + t x_b``; ``n``
    the unit normal from the centre towards ``p``; ``depth = r - |p - c|``.
    """
    within, t, dx, dy, ex, ey, l2 = _edge_within(x, surface_edges, e, cx, cy, rs)
    if not within:
        return False, 0.0, 0.0, 0.0, 0.0
    dist2 = dx * dx + dy * dy
    dist = math.sqrt(dist2)
    if dist > _DEGENERATE * r:
        # Outward side: (c - p) · (ey, -ex) > 0. Behind the edge the centre is
        # inside the body; pushing would pull the edge through.
        if not (ey * dx - ex * dy) < 0.0:
            return False, 0.0, 0.0, 0.0, 0.0
        return True, t, dx / dist, dy / dist, r - dist
    if not l2 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    # Centre on the edge: push along the inward normal (-ey, ex).
    ln = math.sqrt(l2)
    return True, t, -ey / ln, ex / ln, r - dist


@njit(cache=True)
def circle_contact(
    x, v, inv_mass, surface_edges, center, velocity, radius, friction, dt, force_out
):
    """Resolve the contact of a kinematic circle with the body's surface edges (2D).

    See the module docstring for the array layout and the algorithm. ``x`` and
    ``v`` are updated in place, ``force_out (2,)`` receives the force on the
    circle [mass·length/s²] (``-impulse / dt``). ``radius >= 0`` [length];
    ``friction`` is the Coulomb coefficient ``μ >= 0``; ``dt > 0`` the sub-step
    [s], which also sets the approach-speed tolerance ``tol / dt``. Returns the
    number of edges in contact: the largest number resolved in one sweep
    (normally the first), where an edge whose contact was already settled by a
    neighbour sharing the vertex does not count.
    """
    _check_args(radius, friction, dt)
    cx = center[0]
    cy = center[1]
    r = radius
    tol = DEPTH_TOLERANCE * r
    vtol = tol / dt  # an approach that would open less than ``tol`` next sub-step
    rs = r + tol  # touching skin: resolved contacts sit at exactly ``r``
    ix = 0.0
    iy = 0.0
    contacts = 0
    n_edges = surface_edges.shape[0]
    for sweep in range(CONTACT_PASSES):
        # First sweep: a read-only scan — anything within reach? which is deepest?
        first = -1
        if sweep == 0:
            deepest = tol
            near = False
            for e in range(n_edges):
                hit, t, nx, ny, depth = _edge_geometry(x, surface_edges, e, cx, cy, r, rs)
                if hit:
                    near = True
                    if depth > deepest:
                        deepest = depth
                        first = e
            if not near:
                break  # nothing within reach: force 0, one scan spent
        resolved = 0
        # The deepest edge first, then the others in storage order.
        for k in range(-1, n_edges):
            e = k
            if k < 0:
                if first < 0:
                    continue
                e = first
            elif k == first:
                continue  # already done this sweep; the next sweep re-checks it
            hit, t, nx, ny, depth = _edge_geometry(x, surface_edges, e, cx, cy, r, rs)
            if not hit:
                continue
            a = surface_edges[e, 0]
            b = surface_edges[e, 1]
            ok, jx, jy, _ = _resolve(
                x, v, inv_mass, 2, a, b, a, 1.0 - t, t, 0.0,
                nx, ny, 0.0, depth, tol, vtol, velocity, friction,
            )
            if ok:
                resolved += 1
                ix += jx
                iy += jy
        contacts = max(contacts, resolved)
        if resolved == 0:
            break
    force_out[0] = -ix / dt
    force_out[1] = -iy / dt
    return contacts


@njit(cache=True)
def circle_contact_sides(
    x, v, inv_mass, sides, n_surface, near, center, velocity, radius, friction, dt, force_out
):
    """:func:`circle_contact` against ``sides``, every side of every element (2D), of
    which the first ``n_surface`` are the surface edges.

    The interior sides keep the circle out of the body when the surface elements
    in front of it are squeezed flat (it then pushes the next layer instead of
    getting between the layers). They can only be within reach when a surface
    edge is, or when the circle is inside the body; otherwise (the usual case, the
    circle away from the body) one scan of the surface edges decides it and the
    interior sides are not looked at. Otherwise the sides whose box comes within
    the circle's are gathered into the workspace ``near (len(sides), 2)`` (in
    their order, so the surface edges come first) and resolved as
    :func:`circle_contact` does: its sweeps then run over those few, not over
    every side of the mesh. Same arguments and result as :func:`circle_contact`."""
    _check_args(radius, friction, dt)
    cx = center[0]
    cy = center[1]
    rs = radius * (1.0 + DEPTH_TOLERANCE)
    crossings = 0
    reach = False
    for e in range(n_surface):
        a = sides[e, 0]
        b = sides[e, 1]
        ax = x[a, 0]
        ay = x[a, 1]
        bx = x[b, 0]
        by = x[b, 1]
        if (ay > cy) != (by > cy):  # crossing number of a ray from the centre along +x
            if ax + (cy - ay) * (bx - ax) / (by - ay) > cx:
                crossings += 1
        if not reach:
            reach = _edge_within(x, sides, e, cx, cy, rs)[0]
    if not (reach or crossings % 2 == 1):  # away from the body
        force_out[0] = 0.0
        force_out[1] = 0.0
        return 0
    m = 0
    for e in range(sides.shape[0]):
        a = sides[e, 0]
        b = sides[e, 1]
        if min(x[a, 0], x[b, 0]) > cx + rs or max(x[a, 0], x[b, 0]) < cx - rs:
            continue
        if min(x[a, 1], x[b, 1]) > cy + rs or max(x[a, 1], x[b, 1]) < cy - rs:
            continue
        near[m, 0] = a
        near[m, 1] = b
        m += 1
    return circle_contact(x, v, inv_mass, near[:m], center, velocity, radius, friction, dt,
                          force_out)


@njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Barycentric coordinates ``(u, v, w)`` of the point of triangle ``abc``
    closest to ``p`` (Ericson, *Real-Time Collision Detection*, §5.1.5); of a
    degenerate triangle (an edge of zero length: a body squashed flat), a point of it,
    not necessarily the closest."""
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0  # vertex a
    bpx = px - bx
    bpy = py - by
    bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0  # vertex b
    vc = d1 * d4 - d3 * d2
    # (an edge's denominator is 0 only for an edge of zero length: its first end)
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        s = d1 / (d1 - d3) if d1 > d3 else 0.0
        return 1.0 - s, s, 0.0  # edge ab
    cpx = px - cx
    cpy = py - cy
    cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0  # vertex c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        s = d2 / (d2 - d6) if d2 > d6 else 0.0
        return 1.0 - s, 0.0, s  # edge ac
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        den = (d4 - d3) + (d5 - d6)
        s = (d4 - d3) / den if den > 0.0 else 0.0
        return 0.0, 1.0 - s, s  # edge bc
    total = va + vb + vc
    if not total != 0.0:  # degenerate (zero-area) triangle that slipped through
        return 1.0, 0.0, 0.0
    s = vb / total
    u = vc / total
    return 1.0 - s - u, s, u  # interior


@njit(cache=True)
def _tri_geometry(x, surface_tris, f, qx, qy, qz, r, rs):
    """Contact geometry of triangle ``f`` with the sphere ``(q, r)``.

    Returns ``(hit, u, s, w, nx, ny, nz, depth)``: ``hit`` when the triangle
    comes within the touching skin ``rs`` of the centre *from its outward side*;
    ``(u, s, w)`` the barycentric coordinates of the closest point ``p``; ``n``
    the unit normal from the centre towards ``p``; ``depth = r - |p - q|``.
    """
    a = surface_tris[f, 0]
    b = surface_tris[f, 1]
    c = surface_tris[f, 2]
    ax = x[a, 0]
    ay = x[a, 1]
    az = x[a, 2]
    bx = x[b, 0]
    by = x[b, 1]
    bz = x[b, 2]
    cx = x[c, 0]
    cy = x[c, 1]
    cz = x[c, 2]
    # Cheap bound: the triangle's box must reach into the sphere's box.
    if min(ax, bx, cx) > qx + rs or max(ax, bx, cx) < qx - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if min(ay, by, cy) > qy + rs or max(ay, by, cy) < qy - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if min(az, bz, cz) > qz + rs or max(az, bz, cz) < qz - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    u, s, w = _closest_on_triangle(qx, qy, qz, ax, ay, az, bx, by, bz, cx, cy, cz)
    dx = u * ax + s * bx + w * cx - qx  # centre -> closest point
    dy = u * ay + s * by + w * cy - qy
    dz = u * az + s * bz + w * cz - qz
    dist2 = dx * dx + dy * dy + dz * dz
    if not dist2 < rs * rs:  # also skips NaN
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    dist = math.sqrt(dist2)
    # Outward normal (b - a) x (c - a), unnormalised.
    e1x = bx - ax
    e1y = by - ay
    e1z = bz - az
    e2x = cx - ax
    e2y = cy - ay
    e2z = cz - az
    mx = e1y * e2z - e1z * e2y
    my = e1z * e2x - e1x * e2z
    mz = e1x * e2y - e1y * e2x
    if dist > _DEGENERATE * r:
        # Outward side: (q - p) · m > 0, i.e. d · m < 0.
        if not (dx * mx + dy * my + dz * mz) < 0.0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        return True, u, s, w, dx / dist, dy / dist, dz / dist, r - dist
    lm = math.sqrt(mx * mx + my * my + mz * mz)
    if not lm > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    # Centre on the triangle: push along the inward normal.
    return True, u, s, w, -mx / lm, -my / lm, -mz / lm, r - dist


@njit(cache=True)
def closest_to_axis(qx, qy, ax, ay, bx, by, cx, cy):
    """Barycentric coordinates ``(u, s, w)`` of the point of triangle ``abc`` closest to
    the vertical line through ``(qx, qy)``: the point of the triangle's projection on
    the horizontal plane closest to ``q`` (a projection keeps barycentric coordinates,
    so only ``x`` and ``y`` are needed).

    Inside the projection (the line pierces the triangle) it is the piercing point.
    Otherwise it is the best of the three edges' closest points (the first on a tie),
    which stays well defined when the projection is a segment (a vertical triangle, as
    every side face of a voxel body is at rest: then the point is on the edge whose
    projection spans the segment, and the line of points at the same horizontal
    distance is represented by that end of it)."""
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)  # twice the signed projected area
    if area != 0.0:
        # twice the signed areas of q-b-c, q-c-a, q-a-b: the weights of a, b, c
        wa = (bx - qx) * (cy - qy) - (by - qy) * (cx - qx)
        wb = (cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)
        wc = (ax - qx) * (by - qy) - (ay - qy) * (bx - qx)
        if area > 0.0:
            inside = wa >= 0.0 and wb >= 0.0 and wc >= 0.0
        else:
            inside = wa <= 0.0 and wb <= 0.0 and wc <= 0.0
        if inside:
            total = wa + wb + wc
            return wa / total, wb / total, wc / total
    # the edges a-b, b-c, c-a: clamp q's projection onto each, keep the nearest
    best = math.inf
    u = 1.0
    s = 0.0
    w = 0.0
    for k in range(3):
        if k == 0:
            px, py, rx, ry = ax, ay, bx, by
        elif k == 1:
            px, py, rx, ry = bx, by, cx, cy
        else:
            px, py, rx, ry = cx, cy, ax, ay
        ex = rx - px
        ey = ry - py
        l2 = ex * ex + ey * ey
        t = 0.0
        if l2 > 0.0:
            t = min(max(((qx - px) * ex + (qy - py) * ey) / l2, 0.0), 1.0)
        dx = px + t * ex - qx
        dy = py + t * ey - qy
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
            if k == 0:
                u, s, w = 1.0 - t, t, 0.0
            elif k == 1:
                u, s, w = 0.0, 1.0 - t, t
            else:
                u, s, w = t, 0.0, 1.0 - t
    return u, s, w


@njit(cache=True)
def _axis_geometry(x, tris, f, qx, qy, r, rs):
    """Contact geometry of triangle ``f`` with the vertical cylinder of radius ``r``
    round the line through ``(qx, qy)``: all in the horizontal plane.

    Returns ``(hit, u, s, w, nx, ny, nz, depth)`` as :func:`_tri_geometry`, with the
    closest point ``p`` to the axis (:func:`closest_to_axis`), the horizontal unit
    normal ``n`` from the axis towards ``p`` (``nz = 0``) and ``depth = r -`` the
    horizontal distance. Outward side: a face that looks away from the axis (see
    :data:`AXIS_FACING`) is not met; a pierced face (the axis through it, distance 0)
    is pushed along its inward horizontal normal, and not at all if it is horizontal."""
    a = tris[f, 0]
    b = tris[f, 1]
    c = tris[f, 2]
    ax = x[a, 0]
    ay = x[a, 1]
    bx = x[b, 0]
    by = x[b, 1]
    cx = x[c, 0]
    cy = x[c, 1]
    # Cheap bound: the triangle's horizontal box must reach into the cylinder's.
    if min(ax, bx, cx) > qx + rs or max(ax, bx, cx) < qx - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if min(ay, by, cy) > qy + rs or max(ay, by, cy) < qy - rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    u, s, w = closest_to_axis(qx, qy, ax, ay, bx, by, cx, cy)
    dx = u * ax + s * bx + w * cx - qx  # axis -> closest point, horizontal
    dy = u * ay + s * by + w * cy - qy
    dist2 = dx * dx + dy * dy
    if not dist2 < rs * rs:  # also skips NaN
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    dist = math.sqrt(dist2)
    # The outward normal (b - a) x (c - a), unnormalised.
    e1z = x[b, 2] - x[a, 2]
    e2z = x[c, 2] - x[a, 2]
    mx = (by - ay) * e2z - e1z * (cy - ay)
    my = e1z * (cx - ax) - (bx - ax) * e2z
    if dist > _DEGENERATE * r:
        # Skip a face that looks away from the axis (cosine of its normal with the
        # direction axis -> p above AXIS_FACING): its outward side is away from the
        # axis, which is then inside its element, and pushing it would pull it
        # through. A face that looks up or down (a top terrace, tilted either way by
        # the deformation) is cut sideways by the cylinder and is pushed aside.
        mz = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        lm3 = math.sqrt(mx * mx + my * my + mz * mz)
        if not (dx * mx + dy * my) < AXIS_FACING * dist * lm3:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        return True, u, s, w, dx / dist, dy / dist, 0.0, r - dist
    lm = math.sqrt(mx * mx + my * my)
    if not lm > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    # Axis on the triangle: push along the inward horizontal normal.
    return True, u, s, w, -mx / lm, -my / lm, 0.0, r - dist


@njit(cache=True)
def _geometry(x, tris, f, cylinder, qx, qy, qz, r, rs):
    if cylinder:
        return _axis_geometry(x, tris, f, qx, qy, r, rs)
    return _tri_geometry(x, tris, f, qx, qy, qz, r, rs)


@njit(cache=True)
def _triangle_sweep(x, v, inv_mass, tris, cylinder, center, velocity, radius, friction, dt,
                    force_out):
    """The Gauss–Seidel sweeps of the module docstring over the triangles ``tris`` for
    a sphere (``cylinder`` false) or a vertical cylinder round ``center[:2]``."""
    _check_args(radius, friction, dt)
    qx = center[0]
    qy = center[1]
    qz = center[2]
    r = radius
    tol = DEPTH_TOLERANCE * r
    vtol = tol / dt
    rs = r + tol
    ix = 0.0
    iy = 0.0
    iz = 0.0
    contacts = 0
    n_tris = tris.shape[0]
    for sweep in range(CONTACT_PASSES):
        first = -1
        if sweep == 0:
            deepest = tol
            near = False
            for f in range(n_tris):
                hit, u, s, w, nx, ny, nz, depth = _geometry(x, tris, f, cylinder, qx, qy, qz,
                                                            r, rs)
                if hit:
                    near = True
                    if depth > deepest:
                        deepest = depth
                        first = f
            if not near:
                break  # nothing within reach: force 0, one scan spent
        resolved = 0
        for k in range(-1, n_tris):
            f = k
            if k < 0:
                if first < 0:
                    continue
                f = first
            elif k == first:
                continue  # already done this sweep; the next sweep re-checks it
            hit, u, s, w, nx, ny, nz, depth = _geometry(x, tris, f, cylinder, qx, qy, qz, r, rs)
            if not hit:
                continue
            ok, jx, jy, jz = _resolve(
                x, v, inv_mass, 3, tris[f, 0], tris[f, 1], tris[f, 2],
                u, s, w, nx, ny, nz, depth, tol, vtol, velocity, friction,
            )
            if ok:
                resolved += 1
                ix += jx
                iy += jy
                iz += jz
        contacts = max(contacts, resolved)
        if resolved == 0:
            break
    force_out[0] = -ix / dt
    force_out[1] = -iy / dt
    force_out[2] = -iz / dt
    return contacts


@njit(cache=True)
def sphere_contact(
    x, v, inv_mass, surface_tris, center, velocity, radius, friction, dt, force_out
):
    """Resolve the contact of a kinematic sphere with the surface triangles (3D).

    The 3D counterpart of :func:`circle_contact`, over ``surface_tris (T, 3)``
    (from :func:`surface_triangles`). ``force_out (3,)`` receives the force on the
    sphere. Returns the number of triangles in contact (largest per sweep).
    """
    return _triangle_sweep(x, v, inv_mass, surface_tris, False, center, velocity, radius,
                           friction, dt, force_out)


@njit(cache=True)
def cylinder_contact(
    x, v, inv_mass, surface_tris, center, velocity, radius, friction, dt, force_out
):
    """Resolve the contact of a kinematic vertical cylinder with the surface triangles
    (3D): the cylinder of ``radius`` round the vertical line (along ``z``) through
    ``center[:2]``, unbounded in height (``center[2]`` is not used).

    As :func:`sphere_contact` in the horizontal plane: each triangle's closest point
    to the axis (:func:`closest_to_axis`), the normal horizontal, so a frictionless
    cylinder never pushes along ``z``; friction acts on the full relative velocity
    (``velocity`` may have a ``z`` part). Same arguments and result."""
    return _triangle_sweep(x, v, inv_mass, surface_tris, True, center, velocity, radius,
                           friction, dt, force_out)


@njit(cache=True)
def _tri_within(x, tris, f, qx, qy, qz, rs):
    """Whether triangle ``f`` comes within ``rs`` of ``q`` (from either side)."""
    a = tris[f, 0]
    b = tris[f, 1]
    c = tris[f, 2]
    ax = x[a, 0]
    ay = x[a, 1]
    az = x[a, 2]
    bx = x[b, 0]
    by = x[b, 1]
    bz = x[b, 2]
    cx = x[c, 0]
    cy = x[c, 1]
    cz = x[c, 2]
    if min(ax, bx, cx) > qx + rs or max(ax, bx, cx) < qx - rs:
        return False
    if min(ay, by, cy) > qy + rs or max(ay, by, cy) < qy - rs:
        return False
    if min(az, bz, cz) > qz + rs or max(az, bz, cz) < qz - rs:
        return False
    u, s, w = _closest_on_triangle(qx, qy, qz, ax, ay, az, bx, by, bz, cx, cy, cz)
    dx = u * ax + s * bx + w * cx - qx
    dy = u * ay + s * by + w * cy - qy
    dz = u * az + s * bz + w * cz - qz
    return dx * dx + dy * dy + dz * dz < rs * rs


@njit(cache=True)
def _side(ax, ay, bx, by, px, py):
    """Which side of the projected edge ``a -> b`` the point ``p`` is on, ``+1`` (left)
    or ``-1``, never 0: a point on the edge's line is taken as moved by
    ``(ε, ε²)`` (simulation of simplicity), so that of two triangles sharing an edge
    exactly one holds it, and a ray through an edge or a vertex crosses once."""
    e = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    if e > 0.0:
        return 1
    if e < 0.0:
        return -1
    if by != ay:  # the ε term: -(by - ay) ε
        return 1 if ay > by else -1
    return 1 if bx > ax else -1  # the ε² term: (bx - ax) ε²


@njit(cache=True)
def _crosses_above(x, tris, f, qx, qy, qz):
    """Whether the vertical ray up from ``q`` crosses triangle ``f`` (see :func:`_side`
    for points on an edge; a triangle seen edge-on, zero projected area, is never
    crossed)."""
    a = tris[f, 0]
    b = tris[f, 1]
    c = tris[f, 2]
    ax = x[a, 0]
    ay = x[a, 1]
    bx = x[b, 0]
    by = x[b, 1]
    cx = x[c, 0]
    cy = x[c, 1]
    # the perturbed point (qx + ε, qy + ε²) is in [min, max) of each coordinate
    if qx < min(ax, bx, cx) or qx >= max(ax, bx, cx):
        return False
    if qy < min(ay, by, cy) or qy >= max(ay, by, cy):
        return False
    az = x[a, 2]
    bz = x[b, 2]
    cz = x[c, 2]
    if max(az, bz, cz) <= qz:
        return False
    sa = _side(bx, by, cx, cy, qx, qy)
    if _side(cx, cy, ax, ay, qx, qy) != sa or _side(ax, ay, bx, by, qx, qy) != sa:
        return False
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if area == 0.0:
        return False
    # height of the triangle's plane over q (barycentric weights from the edge functions)
    wa = (bx - qx) * (cy - qy) - (by - qy) * (cx - qx)
    wb = (cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)
    wc = area - wa - wb
    return (wa * az + wb * bz + wc * cz) / area > qz


@njit(cache=True)
def inside_surface(x, surface_tris, center):
    """Whether ``center`` is inside the closed surface ``surface_tris`` (3D): the parity
    of the crossings of the vertical ray up from it (exact for a surface that does not
    pass through itself; a point on the surface may count either way)."""
    crossings = 0
    for f in range(surface_tris.shape[0]):
        if _crosses_above(x, surface_tris, f, center[0], center[1], center[2]):
            crossings += 1
    return crossings % 2 == 1


@njit(cache=True)
def sphere_contact_faces(
    x, v, inv_mass, faces, n_surface, near, center, velocity, radius, friction, dt, force_out
):
    """:func:`sphere_contact` against ``faces``, every boundary triangle of every element
    (3D, :func:`gradelastic_env.sim.faces.element_faces`), of which the first
    ``n_surface`` are the surface triangles; the counterpart of
    :func:`circle_contact_sides`.

    The interior faces keep the sphere out of the body when the surface elements in
    front of it are squeezed flat or pushed past the next layer: it then pushes the
    next layer, whose faces it meets from their outward side. They can only be within
    reach when a surface triangle is, when the centre is inside the body
    (:func:`inside_surface`), or, in a body folded over itself (its surface layer
    slid round a fast sphere, past the vertices behind it), when a vertex is inside
    the sphere; otherwise (the usual case, the sphere away from the body) one scan of
    the surface triangles and one of the vertices decide it and the interior faces are
    not looked at. Otherwise the faces whose box comes within the sphere's are gathered into the
    workspace ``near (len(faces), 3)`` (in their order, so the surface triangles come
    first) and resolved by :func:`sphere_contact`'s sweeps over those few; then any
    vertex still inside the sphere is put on it (:func:`_vertex_sweep`). Same arguments
    as :func:`sphere_contact`; returns the triangles in contact (largest per sweep)
    plus the vertices put out."""
    _check_args(radius, friction, dt)
    qx = center[0]
    qy = center[1]
    qz = center[2]
    rs = radius * (1.0 + DEPTH_TOLERANCE)
    reach = False
    crossings = 0
    for f in range(n_surface):
        if _tri_within(x, faces, f, qx, qy, qz, rs):
            reach = True
            break  # the faces near it are gathered whatever the parity
        if _crosses_above(x, faces, f, qx, qy, qz):
            crossings += 1
    if not (reach or crossings % 2 == 1 or _vertex_within(x, qx, qy, qz, rs, False)):
        force_out[0] = 0.0  # away from the body
        force_out[1] = 0.0
        force_out[2] = 0.0
        return 0
    m = _gather(x, faces, near, qx, qy, qz, rs, False)
    c = _triangle_sweep(x, v, inv_mass, near[:m], False, center, velocity, radius,
                        friction, dt, force_out)
    return c + _vertex_sweep(x, v, inv_mass, center, velocity, radius, friction, dt, False,
                             force_out)


@njit(cache=True)
def _vertex_within(x, qx, qy, qz, rs, horizontal):
    """Whether any vertex is within ``rs`` of ``q`` (horizontally with ``horizontal``)."""
    r2 = rs * rs
    for i in range(x.shape[0]):
        dx = x[i, 0] - qx
        dy = x[i, 1] - qy
        d2 = dx * dx + dy * dy
        if not horizontal:
            dz = x[i, 2] - qz
            d2 += dz * dz
        if d2 < r2:
            return True
    return False


@njit(cache=True)
def _gather(x, faces, near, qx, qy, qz, rs, horizontal):
    """Copy the faces whose box reaches the box ``q ± rs`` (only its ``x, y`` with
    ``horizontal``) into ``near``, in order; returns how many."""
    m = 0
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if (min(x[a, 0], x[b, 0], x[c, 0]) > qx + rs
                or max(x[a, 0], x[b, 0], x[c, 0]) < qx - rs):
            continue
        if (min(x[a, 1], x[b, 1], x[c, 1]) > qy + rs
                or max(x[a, 1], x[b, 1], x[c, 1]) < qy - rs):
            continue
        if not horizontal and (min(x[a, 2], x[b, 2], x[c, 2]) > qz + rs
                               or max(x[a, 2], x[b, 2], x[c, 2]) < qz - rs):
            continue
        near[m, 0] = a
        near[m, 1] = b
        near[m, 2] = c
        m += 1
    return m


@njit(cache=True)
def cylinder_contact_faces(
    x, v, inv_mass, faces, n_surface, near, center, velocity, radius, friction, dt, force_out
):
    """:func:`cylinder_contact` against every element face, as
    :func:`sphere_contact_faces` is :func:`sphere_contact`'s: one scan of the surface
    triangles when the cylinder is away from the body; otherwise the faces whose
    horizontal box comes within the cylinder's go into ``near`` and are resolved. A
    cylinder's axis inside the body pierces a surface triangle, which is then within
    reach, so no separate inside test is needed (a vertex inside the cylinder, in a
    folded body, also counts); then any vertex still inside it is put on it
    (:func:`_vertex_sweep`). Same arguments and result."""
    _check_args(radius, friction, dt)
    qx = center[0]
    qy = center[1]
    rs = radius * (1.0 + DEPTH_TOLERANCE)
    reach = False
    for f in range(n_surface):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        ax = x[a, 0]
        ay = x[a, 1]
        bx = x[b, 0]
        by = x[b, 1]
        cx = x[c, 0]
        cy = x[c, 1]
        if min(ax, bx, cx) > qx + rs or max(ax, bx, cx) < qx - rs:
            continue
        if min(ay, by, cy) > qy + rs or max(ay, by, cy) < qy - rs:
            continue
        u, s, w = closest_to_axis(qx, qy, ax, ay, bx, by, cx, cy)
        dx = u * ax + s * bx + w * cx - qx
        dy = u * ay + s * by + w * cy - qy
        if dx * dx + dy * dy < rs * rs:
            reach = True
            break
    if not (reach or _vertex_within(x, qx, qy, 0.0, rs, True)):
        force_out[0] = 0.0  # away from the body
        force_out[1] = 0.0
        force_out[2] = 0.0
        return 0
    m = _gather(x, faces, near, qx, qy, center[2], rs, True)
    c = _triangle_sweep(x, v, inv_mass, near[:m], True, center, velocity, radius,
                        friction, dt, force_out)
    return c + _vertex_sweep(x, v, inv_mass, center, velocity, radius, friction, dt, True,
                             force_out)


@njit(cache=True)
def _vertex_sweep(x, v, inv_mass, center, velocity, radius, friction, dt, horizontal,
                  force_out):
    """Put any vertex the face sweeps left inside the sphere (the cylinder, with
    ``horizontal``) on its surface, along the ray from the centre (the axis): as a
    contact of that vertex alone (:func:`_resolve`), its approach removed and friction
    applied; the impulses are added to ``force_out``. Returns how many were moved.

    The faces meet the manipulator from their outward side only, so a vertex can be
    left inside it when the surface layer has slid round it with its triangles facing
    away, as a body thrown at 1,000 voxels/s at a still sphere does (one vertex 0.8% of
    the radius inside it after the first step). Whichever side the vertex's faces look
    to, the manipulator is solid: the nearest way out is radial. After a face sweep
    every vertex of a face it resolved is on or outside the surface, so in contact
    from the outward side this moves nothing."""
    qx = center[0]
    qy = center[1]
    qz = center[2]
    tol = DEPTH_TOLERANCE * radius
    vtol = tol / dt
    moved = 0
    for i in range(x.shape[0]):
        dx = x[i, 0] - qx
        dy = x[i, 1] - qy
        dz = 0.0 if horizontal else x[i, 2] - qz
        dist2 = dx * dx + dy * dy + dz * dz
        if not dist2 < (radius - tol) * (radius - tol):
            continue
        dist = math.sqrt(dist2)
        if not dist > _DEGENERATE * radius:
            continue  # at the centre (the axis): no way out to prefer
        ok, jx, jy, jz = _resolve(x, v, inv_mass, 2, i, i, i, 1.0, 0.0, 0.0, dx / dist,
                                  dy / dist, dz / dist, radius - dist, tol, vtol, velocity,
                                  friction)
        if ok:
            moved += 1
            force_out[0] -= jx / dt
            force_out[1] -= jy / dt
            force_out[2] -= jz / dt
    return moved


@njit(cache=True)
def clamp_half_planes(x, v, inv_mass, plane_normal, plane_offset):
    """Free vertices (``inv_mass > 0``) inside a half-plane ``n·x < offset`` back onto
    its boundary, their approaching normal velocity removed (no friction: what is left
    of a vertex's way into a wall after the constraint passes that pushed it there).
    Returns how many were moved."""
    moved = 0
    d = x.shape[1]
    for p in range(plane_offset.shape[0]):
        for i in range(x.shape[0]):
            if not inv_mass[i] > 0.0:
                continue
            dist = -plane_offset[p]
            vn = 0.0
            for a in range(d):
                dist += plane_normal[p, a] * x[i, a]
                vn += plane_normal[p, a] * v[i, a]
            if dist < 0.0:
                moved += 1
                for a in range(d):
                    x[i, a] -= dist * plane_normal[p, a]
                    if vn < 0.0:
                        v[i, a] -= vn * plane_normal[p, a]
    return moved

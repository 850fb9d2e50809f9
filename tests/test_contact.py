"""Rigid manipulator contact kernels (DESIGN.md §5): invariants, a plain NumPy
reference of the 2D kernel, and a tunnelling check with a spring-free body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gradelastic_env.sim.contact import (
    CONTACT_PASSES,
    DEPTH_TOLERANCE,
    circle_contact,
    manipulator_substep_bound,
    sphere_contact,
    surface_triangles,
)
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape

DT = 1e-3


# --------------------------------------------------------------------------- reference


def reference_circle_contact(x, v, inv_mass, edges, center, velocity, radius, friction, dt):
    """Plain NumPy transcription of ``circle_contact`` (same sweep order and tests).

    Returns ``(x, v, force, contacts)`` without touching its inputs.
    """
    x = np.array(x, dtype=float)
    v = np.array(v, dtype=float)
    c = np.asarray(center, dtype=float)
    mv = np.asarray(velocity, dtype=float)
    tol = DEPTH_TOLERANCE * radius
    vtol = tol / dt
    skin = radius + tol
    impulse = np.zeros(2)
    contacts = 0
    def geometry(a, b):
        """(hit, t, n, depth) of edge a -> b, as the kernel's _edge_geometry."""
        lo = np.minimum(x[a], x[b])
        hi = np.maximum(x[a], x[b])
        if np.any(lo > c + skin) or np.any(hi < c - skin):
            return False, 0.0, None, 0.0
        e = x[b] - x[a]
        l2 = e @ e
        t = float(np.clip((c - x[a]) @ e / l2, 0.0, 1.0)) if l2 > 0 else 0.0
        p = x[a] + t * e
        d = p - c
        if not d @ d < skin * skin:
            return False, 0.0, None, 0.0
        dist = math.sqrt(d @ d)
        outward = np.array([e[1], -e[0]])
        if dist > 1e-12 * radius:
            if not (c - p) @ outward > 0:
                return False, 0.0, None, 0.0
            return True, t, d / dist, radius - dist
        if not l2 > 0:
            return False, 0.0, None, 0.0
        return True, t, -outward / math.sqrt(l2), radius - dist

    for sweep in range(CONTACT_PASSES):
        order = list(range(len(edges)))
        if sweep == 0:  # the deepest edge first
            hits = [geometry(a, b) for a, b in edges]
            if not any(h[0] for h in hits):
                break
            depths = [h[3] if h[0] else -np.inf for h in hits]
            first = int(np.argmax(depths))  # first maximum, as the kernel's strict '>'
            if depths[first] > tol:
                order = [first] + [k for k in order if k != first]
        resolved = 0
        for k in order:
            a, b = edges[k]
            hit, t, n, depth = geometry(a, b)
            if not hit:
                continue
            ids = np.array([a, b])
            bary = np.array([1.0 - t, t])
            w = inv_mass[ids]
            wsum = bary**2 @ w
            if not wsum > 0:
                continue
            vrel = bary @ v[ids] - mv
            vn = vrel @ n
            if not (depth > tol or vn < -vtol):
                continue
            if depth > tol:
                x[ids] += np.outer(w * bary * depth / wsum, n)
            if vn < 0:
                jn = -vn / wsum
                vt = vrel - vn * n
                j = jn * n
                speed = np.linalg.norm(vt)
                if speed > 0 and friction > 0:
                    j = j - min(speed / wsum, friction * jn) * vt / speed
                v[ids] += np.outer(w * bary, j)
                impulse += j
            resolved += 1
        contacts = max(contacts, resolved)
        if resolved == 0:
            break
    return x, v, -impulse / dt, contacts


# --------------------------------------------------------------------------- helpers


def flat_row(n=11, spacing=1.0):
    """Vertices on y = 0 from x = +(n-1)/2 to -(n-1)/2, edges right to left, so
    the material (on the left of each edge) is below and the outward normal is +y."""
    xs = (np.arange(n)[::-1] - (n - 1) / 2) * spacing
    x = np.stack([xs, np.zeros(n)], axis=1)
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).astype(np.int64)
    return x, edges


def closest_on_segment(p, a, b):
    e = b - a
    t = np.clip((p - a) @ e / (e @ e), 0.0, 1.0)
    return a + t * e


def run2d(x, v, inv_mass, edges, center, velocity, radius, friction, dt=DT):
    force = np.zeros(2)
    n = circle_contact(
        x, v, inv_mass, edges, np.asarray(center, float), np.asarray(velocity, float),
        float(radius), float(friction), float(dt), force,
    )
    return n, force


def ccw_blob(rng, n=24, radius=5.0, noise=0.3):
    """A closed counter-clockwise loop (material inside) with a wobbly outline."""
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    rad = radius * (1.0 + noise * 0.3 * rng.standard_normal(n).clip(-2, 2))
    x = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    edges = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1).astype(np.int64)
    return x, edges


# --------------------------------------------------------------------------- basics


def test_substep_bound():
    assert manipulator_substep_bound(10.0, 2.0, 1.0) == pytest.approx(0.25 * 1.0 / 10.0)
    assert manipulator_substep_bound(10.0, 0.5, 1.0, fraction=0.5) == pytest.approx(0.025)
    assert manipulator_substep_bound(0.0, 1.0, 1.0) == math.inf
    for bad in [(-1.0, 1.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, -1.0), (math.nan, 1.0, 1.0)]:
        with pytest.raises(ValueError):
            manipulator_substep_bound(*bad)
    with pytest.raises(ValueError):
        manipulator_substep_bound(1.0, 1.0, 1.0, fraction=0.0)


def test_surface_triangles_keep_outward_orientation():
    mesh = build_mesh(make_shape("box", 3, 4))
    tris = surface_triangles(mesh.surface_faces)
    assert tris.shape == (2 * len(mesh.surface_faces), 3) and tris.dtype == np.int64
    p = mesh.rest_positions
    middle = p.mean(axis=0)
    normals = np.cross(p[tris[:, 1]] - p[tris[:, 0]], p[tris[:, 2]] - p[tris[:, 0]])
    centroids = p[tris].mean(axis=1)
    # a convex box: every outward normal points away from the middle
    assert np.all(np.einsum("ij,ij->i", normals, centroids - middle) > 0)
    # two triangles per voxel face, each half a voxel face in area
    assert np.allclose(np.linalg.norm(normals, axis=1) / 2, 0.5 * mesh.voxel_size**2)
    with pytest.raises(ValueError):
        surface_triangles(np.zeros((3, 3), dtype=np.int64))


def test_bad_arguments_raise():
    x, edges = flat_row()
    v = np.zeros_like(x)
    w = np.ones(len(x))
    with pytest.raises(ValueError):
        run2d(x, v, w, edges, (0, 1), (0, 0), 2.0, 0.0, dt=0.0)
    with pytest.raises(ValueError):
        run2d(x, v, w, edges, (0, 1), (0, 0), 2.0, -0.1)


def test_no_contact_changes_nothing():
    x, edges = flat_row()
    v = np.random.default_rng(0).standard_normal(x.shape)
    x0, v0 = x.copy(), v.copy()
    n, f = run2d(x, v, np.ones(len(x)), edges, (0.0, 2.5), (0.0, -3.0), 2.0, 0.5)
    assert n == 0 and np.all(f == 0)
    assert np.array_equal(x, x0) and np.array_equal(v, v0)


# --------------------------------------------------------------------------- 2D physics


@pytest.mark.parametrize("offset", [0.0, 0.3, 0.5])
@pytest.mark.parametrize("radius,depth", [(2.0, 0.3), (0.7, 0.2), (3.0, 0.05)])
def test_flat_row_pushed_down_ends_outside_and_not_approaching(offset, radius, depth):
    x, edges = flat_row()
    v = np.zeros_like(x)
    w = np.ones(len(x))
    center = np.array([offset, radius - depth])
    vel = np.array([0.0, -2.0])
    n, force = run2d(x, v, w, edges, center, vel, radius, 0.3)
    assert n >= 1
    tol = 1e-6 * radius
    vtol = DEPTH_TOLERANCE * radius / DT  # the kernel's approach-speed tolerance
    assert np.all(np.linalg.norm(x - center, axis=1) >= radius - tol)
    for a, b in edges:
        p = closest_on_segment(center, x[a], x[b])
        dist = np.linalg.norm(p - center)
        assert dist >= radius - tol
        if dist <= radius + tol:  # edge in contact: its contact point must not approach
            t = np.linalg.norm(p - x[a]) / np.linalg.norm(x[b] - x[a])
            vp = (1 - t) * v[a] + t * v[b]
            assert (vp - vel) @ (p - center) / dist >= -vtol
    touching = np.linalg.norm(x - center, axis=1) <= radius + tol
    for i in np.flatnonzero(touching):
        assert (v[i] - vel) @ (x[i] - center) / np.linalg.norm(x[i] - center) >= -vtol
    # the body pushes the circle back up
    assert force[1] > 0


def test_momentum_impulse_equals_minus_force_dt():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(30):
        x, edges = ccw_blob(rng)
        v = rng.standard_normal(x.shape)
        m = rng.uniform(0.5, 2.0, len(x))
        ang = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.8, 2.5)
        center = (5.0 + r - rng.uniform(0.05, 0.6)) * np.array([np.cos(ang), np.sin(ang)])
        vel = rng.standard_normal(2) * 3
        p0 = m @ v
        n, force = run2d(x, v, 1.0 / m, edges, center, vel, r, rng.uniform(0, 1.5))
        assert np.allclose(m @ v - p0, -force * DT, atol=1e-12)
        checked += n > 0 and np.any(force != 0)
    assert checked >= 10



def test_frictionless_contact_has_no_tangential_force():
    # one long edge pressed at its middle: it translates, so there is one contact
    # normal (+y into the circle)
    x = np.array([[5.0, 0.0], [-5.0, 0.0]])
    edges = np.array([[0, 1]], dtype=np.int64)
    v = np.zeros_like(x)
    n, force = run2d(x, v, np.ones(2), edges, (0.0, 0.9), (3.0, -1.0), 1.0, 0.0)
    assert n == 1
    assert force[1] > 0 and abs(force[0]) <= 1e-12 * force[1]
    assert np.allclose(v[:, 0], 0.0, atol=1e-12)
    # pressed straight down above a vertex of a row: the x components of the
    # per-edge normals nearly cancel. Not exactly: sequential (Gauss-Seidel)
    # resolution depends on the edge order, which the module docstring documents;
    # this bounds that artefact, in both storage orders, with mirrored sign.
    lateral = []
    for order in (1, -1):
        x, edges = flat_row()
        v = np.zeros_like(x)
        edges = edges[::order].copy()
        n, force = run2d(x, v, np.ones(len(x)), edges, (0.0, 1.7), (0.0, -1.0), 2.0, 0.0)
        assert n >= 2 and force[1] > 0 and abs(force[0]) <= 0.1 * force[1]
        lateral.append(force[0])
    assert lateral[0] == pytest.approx(-lateral[1], rel=1e-9)


@pytest.mark.parametrize("mu", [0.1, 0.5, 2.0, 50.0])
def test_friction_bounded_by_coulomb_cone(mu):
    # one long edge pressed at its middle (b = 1/2, 1/2: the edge translates)
    x = np.array([[5.0, 0.0], [-5.0, 0.0]])
    edges = np.array([[0, 1]], dtype=np.int64)
    v = np.zeros_like(x)
    vel = np.array([3.0, -1.0])
    n, force = run2d(x, v, np.ones(2), edges, (0.0, 0.9), vel, 1.0, mu)
    assert n == 1 and force[1] > 0
    assert abs(force[0]) <= mu * force[1] * (1 + 1e-12)
    # the circle drags the body along +x, so the body holds the circle back (-x)
    assert force[0] < 0
    vp = 0.5 * (v[0] + v[1])
    assert vp[1] == pytest.approx(vel[1])  # no normal approach left
    if mu >= 3.0:  # |v_t| / |v_n| = 3: a cone this wide stops the sliding
        assert np.allclose(vp, vel)
    else:  # sliding: friction saturates the cone
        assert abs(force[0]) == pytest.approx(mu * force[1], rel=1e-12)
        assert 0 < vp[0] < vel[0]


def test_sliding_without_normal_approach_leaves_velocities():
    # touching a row exactly, moving along it
    x, edges = flat_row()
    v = np.zeros_like(x)
    v[:, 0] = 0.5  # the body slides too, slower than the circle
    v0 = v.copy()
    n, force = run2d(x, v, np.ones(len(x)), edges, (0.2, 2.0), (4.0, 0.0), 2.0, 0.8)
    assert n == 0 and np.array_equal(v, v0) and np.all(force == 0)
    # slightly penetrating one long edge at its middle: the penetration is removed,
    # but with no normal approach there is no normal impulse and hence no friction
    x = np.array([[5.0, 0.0], [-5.0, 0.0]])
    edges = np.array([[0, 1]], dtype=np.int64)
    v = np.tile([0.5, -0.25], (2, 1))
    v0 = v.copy()
    n, force = run2d(x, v, np.ones(2), edges, (0.0, 1.8), (4.0, -0.25), 2.0, 0.8)
    assert n == 1 and np.allclose(x[:, 1], -0.2)
    assert np.array_equal(v, v0) and np.all(force == 0)


def test_vertex_between_two_edges_is_pushed_once():
    # a convex corner at the origin, material below, edges right -> left
    x = np.array([[1.0, -1.0], [0.0, 0.0], [-1.0, -1.0]])
    edges = np.array([[0, 1], [1, 2]], dtype=np.int64)
    v = np.zeros_like(x)
    m = 2.0
    r, depth = 1.0, 0.1
    center = np.array([0.0, r - depth])
    n, force = run2d(x, v, np.full(3, 1 / m), edges, center, (0.0, -1.0), r, 0.0)
    assert n == 1  # the second edge finds the vertex already resolved
    assert np.allclose(x[1], [0.0, -depth])  # once, not by 2·depth
    assert np.array_equal(x[[0, 2]], [[1.0, -1.0], [-1.0, -1.0]])
    assert np.allclose(v[1], [0.0, -1.0])  # matched to the circle once, not twice
    assert np.allclose(force, [0.0, m * 1.0 / DT])
    # same with the edges stored the other way round
    x = np.array([[1.0, -1.0], [0.0, 0.0], [-1.0, -1.0]])
    v = np.zeros_like(x)
    n, force = run2d(x, v, np.full(3, 1 / m), edges[::-1].copy(), center, (0.0, -1.0), r, 0.0)
    assert n == 1 and np.allclose(x[1], [0.0, -depth]) and np.allclose(v[1], [0.0, -1.0])


def test_centre_inside_body_gives_no_force():
    mesh = build_mesh(make_shape("box", 2, 6))
    x = mesh.rest_positions.copy()
    v = np.zeros_like(x)
    w = 1 / mesh.vertex_mass
    # centre in the middle, radius reaching every side from inside
    n, force = run2d(x, v, w, mesh.surface_edges, (3.0, 3.0), (1, 0), 3.5, 1.0)
    assert n == 0 and np.all(force == 0)
    assert np.array_equal(x, mesh.rest_positions) and np.all(v == 0)
    # just behind one side: nothing is pulled through it
    n, force = run2d(x, v, w, mesh.surface_edges, (5.9, 3.0), (1, 0), 1.0, 1.0)
    assert n == 0 and np.all(force == 0) and np.array_equal(x, mesh.rest_positions)


def test_pinned_vertices_do_not_move():
    x, edges = flat_row(3)  # vertices at x = 1, 0, -1
    v = np.zeros_like(x)
    w = np.array([0.0, 1.0, 0.0])
    run2d(x, v, w, edges, (0.5, 0.8), (0.0, -1.0), 1.0, 0.0)
    assert np.array_equal(x[[0, 2]], [[1.0, 0.0], [-1.0, 0.0]]) and np.all(v[[0, 2]] == 0)
    assert x[1, 1] < 0
    # fully pinned: nothing can be resolved, nothing moves, no force
    x, edges = flat_row(3)
    n, force = run2d(x, v, np.zeros(3), edges, (0.5, 0.8), (0.0, -1.0), 1.0, 0.0)
    assert n == 0 and np.all(force == 0) and np.all(x[:, 1] == 0)


def test_kernel_matches_numpy_reference():
    rng = np.random.default_rng(7)
    hits = 0
    for trial in range(60):
        x, edges = ccw_blob(rng)
        v = rng.standard_normal(x.shape)
        w = rng.uniform(0.5, 2.0, len(x))
        w[rng.random(len(x)) < 0.1] = 0.0  # some pinned vertices
        ang = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.5, 3.0)
        # from well outside to partly inside the body
        center = (5.0 + r * rng.uniform(-0.8, 1.1)) * np.array([np.cos(ang), np.sin(ang)])
        vel = rng.standard_normal(2) * 2
        mu = rng.uniform(0.0, 1.0) if trial % 3 else 0.0
        xr, vr, fr, nr = reference_circle_contact(x, v, w, edges, center, vel, r, mu, DT)
        n, force = run2d(x, v, w, edges, center, vel, r, mu)
        assert n == nr
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v, vr, rtol=0, atol=1e-10)
        np.testing.assert_allclose(force, fr, rtol=1e-10, atol=1e-7)
        hits += n > 0
    assert hits >= 20


# --------------------------------------------------------------------------- 3D


def test_sphere_on_box_top_face():
    mesh = build_mesh(make_shape("box", 3, 4))
    tris = surface_triangles(mesh.surface_faces)
    x = mesh.rest_positions.copy()
    v = np.zeros_like(x)
    m = mesh.vertex_mass
    r, depth = 1.5, 0.2
    center = np.array([2.3, 1.8, 4.0 + r - depth])
    vel = np.array([0.0, 0.0, -1.0])
    force = np.zeros(3)
    n = sphere_contact(x, v, 1 / m, tris, center, vel, r, 0.0, DT, force)
    assert n >= 1
    moved = np.flatnonzero(np.any(x != mesh.rest_positions, axis=1))
    assert len(moved) and np.allclose(mesh.rest_positions[moved, 2], 4.0)  # top face only
    assert np.all(np.linalg.norm(x - center, axis=1) >= r - 1e-6)
    assert force[2] > 0 and np.hypot(force[0], force[1]) < force[2]
    assert np.allclose(m @ v, -force * DT, atol=1e-12)
    # every triangle's closest point is outside, contact points do not approach
    vtol = DEPTH_TOLERANCE * r / DT
    for tri in tris:
        p, bary = _closest_on_triangle_ref(center, x[tri])
        dist = np.linalg.norm(p - center)
        assert dist >= r - 1e-6
        if dist <= r + 1e-6:
            assert (bary @ v[tri] - vel) @ (p - center) / dist >= -vtol
    # a frictionless press over a quad's centre, uniform masses: nearly vertical
    # (not exactly: the diagonal split and the sweep order break the symmetry)
    x = mesh.rest_positions.copy()
    v = np.zeros_like(x)
    sphere_contact(x, v, np.ones(len(x)), tris, np.array([2.5, 2.5, 5.3]), vel, r, 0.0, DT, force)
    assert force[2] > 0 and np.hypot(force[0], force[1]) <= 0.05 * force[2]


def _big_quad():
    """One 10 x 10 quad at z = 0 facing +z, as two triangles."""
    x = np.array([[-5.0, -5.0, 0.0], [5.0, -5.0, 0.0], [5.0, 5.0, 0.0], [-5.0, 5.0, 0.0]])
    tris = surface_triangles(np.array([[0, 1, 2, 3]]))
    return x, tris


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.0, 5.0])
def test_sphere_friction_cone(mu):
    x, tris = _big_quad()
    v = np.zeros_like(x)
    m = np.ones(4)
    vel = np.array([2.0, -1.0, -1.0])
    force = np.zeros(3)
    # pressed at the centroid of triangle (0, 1, 2): it translates, one normal (-z)
    centre = np.array([5.0 / 3.0, -5.0 / 3.0, 0.9])
    n = sphere_contact(x, v, 1 / m, tris, centre, vel, 1.0, mu, DT, force)
    assert n == 1 and force[2] > 0
    assert np.allclose(x[:3, 2], -0.1) and x[3, 2] == 0
    assert np.allclose(m @ v, -force * DT, atol=1e-12)
    lateral = np.hypot(force[0], force[1])
    assert lateral <= mu * force[2] * (1 + 1e-12) + 1e-12 * force[2]
    if mu > 0:  # opposes the sphere's sliding
        assert force[:2] @ vel[:2] < 0


def test_sphere_centre_inside_gives_no_force():
    mesh = build_mesh(make_shape("box", 3, 4))
    tris = surface_triangles(mesh.surface_faces)
    x = mesh.rest_positions.copy()
    v = np.zeros_like(x)
    force = np.zeros(3)
    n = sphere_contact(
        x, v, 1 / mesh.vertex_mass, tris, np.array([2.0, 2.0, 2.0]), np.array([1.0, 0, 0]),
        2.5, 1.0, DT, force,
    )
    assert n == 0 and np.all(force == 0) and np.array_equal(x, mesh.rest_positions)


def _closest_on_triangle_ref(p, tri):
    """Brute-force closest point of a triangle: interior projection or best edge point."""
    a, b, c = tri
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    q = p - (p - a) @ normal * normal
    mat = np.stack([b - a, c - a], axis=1)
    s, t = np.linalg.lstsq(mat, q - a, rcond=None)[0]
    if s >= 0 and t >= 0 and s + t <= 1:
        return q, np.array([1 - s - t, s, t])
    best = None
    for i, j in ((0, 1), (1, 2), (2, 0)):
        e = tri[j] - tri[i]
        u = np.clip((p - tri[i]) @ e / (e @ e), 0, 1)
        point = tri[i] + u * e
        bary = np.zeros(3)
        bary[i], bary[j] = 1 - u, u
        if best is None or np.linalg.norm(point - p) < np.linalg.norm(best[0] - p):
            best = (point, bary)
    return best


# --------------------------------------------------------------------------- tunnelling


def _push_through_wall(step, speed=200.0, radius=1.5):
    """Drive a circle at ``speed`` into a spring-free wall: a vertical chain of
    unit-spaced surface edges (outward normal -x, facing the circle) with masses,
    no elastic force and a little drag, integrated by symplectic Euler with the
    sub-step ``step`` [s], until the circle has travelled 8 voxels. Returns the
    smallest vertex-to-centre distance seen after any sub-step, the final
    positions and the final centre."""
    n = 21
    x = np.stack([np.zeros(n), np.arange(n)[::-1] - 10.0], axis=1)  # top to bottom
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).astype(np.int64)
    v = np.zeros_like(x)
    w = np.full(n, 1.0 / 0.5)
    centre = np.array([-radius - 0.5, 0.3])
    vel = np.array([speed, 0.0])
    force = np.zeros(2)
    closest = np.inf
    for _ in range(int(round(8.0 / (speed * step)))):
        v *= math.exp(-20.0 * step)  # drag: the wall resists, so the circle must push
        x += step * v
        centre += step * vel
        circle_contact(x, v, w, edges, centre, vel, radius, 0.3, step, force)
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(force))
        closest = min(closest, np.linalg.norm(x - centre, axis=1).min())
    return closest, x, centre


def _crossings_ahead(x, centre):
    """How often the wall (chain 0-1-...-n) crosses the horizontal ray from the
    centre towards +x: odd while the wall is still in front of the circle."""
    count = 0
    for a, b in zip(x[:-1], x[1:], strict=True):
        if (a[1] - centre[1]) * (b[1] - centre[1]) < 0:
            xc = a[0] + (centre[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
            count += xc > centre[0]
    return count


def test_fast_circle_does_not_tunnel_with_bounded_substep():
    radius, speed = 1.5, 200.0
    step = manipulator_substep_bound(speed, radius, 1.0)
    closest, x, centre = _push_through_wall(step, speed, radius)
    assert closest >= radius - 1e-6
    # the wall was carried along, wrapped round the front of the circle
    assert _crossings_ahead(x, centre) % 2 == 1
    assert x[:, 0].max() > 8.0 - radius


def test_unbounded_substep_lets_circle_tunnel():
    # the same push, moving 4 radii per sub-step: the circle jumps over the wall,
    # and the outward-side test (correctly) ignores a centre behind it
    radius, speed = 1.5, 200.0
    closest, x, centre = _push_through_wall(4.0 * radius / speed, speed, radius)
    assert _crossings_ahead(x, centre) == 0  # the wall is behind it: tunnelled
    assert x[:, 0].max() < 1.0

"""The body against itself (3D): fan and opposite-face tetrahedra keep a floor on their
volume, surface vertices keep clear of surface triangles (gradelastic_env.sim.self_contact_3d)."""

from __future__ import annotations

import numpy as np
import pytest

from gradelastic_env.sim import self_contact_3d as sc
from gradelastic_env.sim.contact import surface_triangles
from gradelastic_env.sim.faces import element_faces
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.self_contact import ORIENTATION_FLOOR
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import SELF_CONTACT_EXCLUDE_3D, World


def ball(size=8, stiffness=100.0, grade=0):
    return build_mesh(make_shape("ball", 3, size), stiffness=stiffness, grade=grade)


def momenta(mesh, x, v):
    m = np.asarray(mesh.vertex_mass)[:, None]
    return (m * v).sum(axis=0), (m * np.cross(x, v)).sum(axis=0)


def momentum_scales(mesh, x, v):
    """Σ m|v| and Σ m |x - c| |v| about the centre of mass (what the round-off of P and L
    is relative to)."""
    m = np.asarray(mesh.vertex_mass)
    c = (m[:, None] * x).sum(axis=0) / m.sum()
    speed = np.linalg.norm(v, axis=1)
    return np.sum(m * speed), np.sum(m * np.linalg.norm(x - c, axis=1) * speed)


def fan_ratios(mesh, x):
    """NumPy reference: every fan tetrahedron's volume over its rest volume (the centre
    the mean of the element's vertices), those of at least 1% of their element's."""
    faces = element_faces(mesh)
    X = np.asarray(mesh.rest_positions)
    off, ev = mesh.element_offsets, mesh.element_vertices
    now_c = np.array([x[ev[off[e]:off[e + 1]]].mean(axis=0) for e in range(mesh.n_elements)])
    rest_c = np.array([X[ev[off[e]:off[e + 1]]].mean(axis=0) for e in range(mesh.n_elements)])
    t, el = faces.triangles, faces.element

    def volumes(p, c):
        a, b, d = p[t[:, 0]] - c[el], p[t[:, 1]] - c[el], p[t[:, 2]] - c[el]
        return np.einsum("ij,ij->i", a, np.cross(b, d)) / 6.0

    v0, v = volumes(X, rest_c), volumes(x, now_c)
    keep = v0 > 0.01 * np.asarray(mesh.element_volume)[el]
    return (v / v0)[keep]


# ----------------------------------------------------------------------------------
# kernels against NumPy references
# ----------------------------------------------------------------------------------


def _closest_reference(p, a, b, c):
    """Closest point of triangle abc to p: the plane's foot if inside, else the closest
    of the three sides' closest points."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    foot = p - np.dot(p - a, n) * n
    m = np.array([b - a, c - a]).T
    s, w = np.linalg.lstsq(m, foot - a, rcond=None)[0]
    if s >= 0 and w >= 0 and s + w <= 1:
        return foot
    best = None
    for u, e in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, e - u) / np.dot(e - u, e - u), 0.0, 1.0)
        q = u + t * (e - u)
        if best is None or np.linalg.norm(p - q) < np.linalg.norm(p - best):
            best = q
    return best


def test_closest_point_matches_a_numpy_reference():
    rng = np.random.default_rng(0)
    for _ in range(300):
        x = rng.normal(size=(4, 3))
        x[0] *= 2.0  # p: often outside the triangle's prism
        dist, u, s, w, dx, dy, dz = sc.closest_point(x, 0, 1, 2, 3)
        ref = _closest_reference(x[0], x[1], x[2], x[3])
        point = u * x[1] + s * x[2] + w * x[3]
        np.testing.assert_allclose(point, ref, atol=1e-12)
        assert min(u, s, w) >= 0.0 and u + s + w == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose([dx, dy, dz], x[0] - point, atol=1e-14)
        assert dist == pytest.approx(np.linalg.norm(x[0] - ref), abs=1e-12)


def test_volume_gradient_matches_finite_differences_and_has_no_moment():
    rng = np.random.default_rng(1)
    for _ in range(20):
        pts = rng.normal(size=(4, 3))
        vol, *g = sc.tetrahedron_volume_gradient(*pts.ravel())
        o, a, b, c = pts
        assert vol == pytest.approx(np.linalg.det(np.array([a - o, b - o, c - o])) / 6.0,
                                    rel=1e-12, abs=1e-14)
        grad = np.array(g).reshape(3, 3)
        grad = np.vstack([-grad.sum(axis=0), grad])  # the apex's
        fd = np.zeros((4, 3))
        h = 1e-6
        for i in range(4):
            for k in range(3):
                up, down = pts.copy(), pts.copy()
                up[i, k] += h
                down[i, k] -= h
                fd[i, k] = (sc.tetrahedron_volume_gradient(*up.ravel())[0]
                            - sc.tetrahedron_volume_gradient(*down.ravel())[0]) / (2 * h)
        np.testing.assert_allclose(grad, fd, atol=1e-8)
        # what keeps momentum and angular momentum: no net force, no moment
        np.testing.assert_allclose(grad.sum(axis=0), 0.0, atol=1e-14)
        np.testing.assert_allclose(np.cross(pts, grad).sum(axis=0), 0.0, atol=1e-14)


@pytest.mark.parametrize("size,grade", [(8, 0), (10, 1)])
def test_tetrahedra_fill_each_element_and_give_every_vertex_its_far_face(size, grade):
    mesh = ball(size, grade=grade)
    offsets, entries = sc.tetrahedra(mesh)
    q = np.asarray(mesh.element_rest_offsets)
    owner = np.repeat(np.arange(mesh.n_elements), np.diff(offsets))
    rest = np.array([sc._rest_volume(q, *row) for row in entries])
    fan = entries[:, 0] < 0
    # the fan tetrahedra fill each element (the divergence theorem) ...
    vol = np.bincount(owner[fan], weights=rest[fan], minlength=mesh.n_elements)
    np.testing.assert_allclose(vol, mesh.element_volume, rtol=1e-12)
    # ... and every vertex of an element with more than 8 (hanging ones included) has
    # its opposite face, a tetrahedron of positive volume inside the element
    n = np.diff(mesh.element_offsets)
    assert (n > 8).any() and (mesh.element_level > 0).any()
    per = np.bincount(owner[~fan], minlength=mesh.n_elements)
    np.testing.assert_array_equal(per, np.where(n > 8, n, 0))
    assert np.all(rest[~fan] > 0.0)
    assert np.all(entries[~fan, 0] >= mesh.element_offsets[owner[~fan]])
    X = np.asarray(mesh.rest_positions)
    assert sc.body_is_sound_3d(X, mesh.element_offsets, mesh.element_vertices, q, offsets,
                               entries)


def test_rest_shape_is_untouched_and_its_candidate_list_empty():
    mesh = ball()
    offsets, entries = sc.tetrahedra(mesh)
    q = np.array(mesh.element_rest_offsets)
    x = np.array(mesh.rest_positions)
    v = np.zeros_like(x)
    hot = np.full(mesh.n_elements, np.inf)  # every element checked, gate or not
    assert sc.keep_elements_unfolded_3d(x, v, 1.0 / mesh.vertex_mass, mesh.element_offsets,
                                        mesh.element_vertices, q, hot, np.zeros(mesh.n_elements),
                                        offsets, entries) == 0
    np.testing.assert_array_equal(x, mesh.rest_positions)
    tris = surface_triangles(mesh.surface_faces)
    sv = np.asarray(mesh.surface_vertices, dtype=np.int64)
    order = np.arange(len(sv), dtype=np.int64)[:, None].copy()
    keys, ref = np.zeros((len(sv), 1)), np.zeros((len(sv), 3))
    cand = np.zeros((10 * len(sv), 2), dtype=np.int64)
    # at rest every pair is either excluded (the quads around a vertex) or a voxel apart
    count, complete = sc.list_candidates_3d(x, x, tris, sv, order, keys, ref, 0.8,
                                            SELF_CONTACT_EXCLUDE_3D, cand)
    assert complete and count == 0
    # without the exclusion only the separate vertices at one place pair up (a quad's
    # own corners never do: the far triangle of a quad is 1/sqrt(2) from its corner)
    count, complete = sc.list_candidates_3d(x, x, tris, sv, order, keys, ref, 0.8, 0.0, cand)
    assert complete
    d = [sc.closest_point(x, p, *tris[f])[0] for p, f in cand[:count]]
    assert np.all(np.isclose(d, 0.0))


def _brute_force_pairs(x, rest, tris, sv, margin, exclude):
    out = set()
    for f, (a, b, c) in enumerate(tris):
        quad = set(tris[f - f % 2:f - f % 2 + 2].ravel().tolist())
        for p in sv:
            if p in quad:
                continue
            if (sc.closest_point(x, p, a, b, c)[0] < margin
                    and not sc.closest_point(rest, p, a, b, c)[0] < exclude):
                out.add((int(p), f))
    return out


def test_candidate_list_finds_every_pair_within_the_margin():
    mesh = ball(6)
    rng = np.random.default_rng(2)
    rest = np.array(mesh.rest_positions)
    x = rest * np.array([1.0, 1.0, 0.3]) + 0.2 * rng.normal(size=rest.shape)  # crumpled
    tris = surface_triangles(mesh.surface_faces)
    sv = np.asarray(mesh.surface_vertices, dtype=np.int64)
    order = np.arange(len(sv), dtype=np.int64)[:, None].copy()
    keys, ref = np.zeros((len(sv), 1)), np.zeros((len(sv), 3))
    cand = np.zeros((100 * len(sv), 2), dtype=np.int64)
    count, complete = sc.list_candidates_3d(x, rest, tris, sv, order, keys, ref, 0.8, 0.75, cand)
    assert complete and count > 50
    assert set(map(tuple, cand[:count].tolist())) == _brute_force_pairs(x, rest, tris, sv, 0.8,
                                                                          0.75)
    np.testing.assert_array_equal(ref, x[sv])
    assert np.all(np.diff(keys[:, 0]) >= 0)  # sorted by cell
    small = np.zeros((5, 2), dtype=np.int64)
    assert sc.list_candidates_3d(x, rest, tris, sv, order, keys, ref, 0.8, 0.75, small) == (5, False)


# ----------------------------------------------------------------------------------
# the projections keep momentum and angular momentum
# ----------------------------------------------------------------------------------


def test_a_vertex_pushed_through_its_element_is_put_back_keeping_momentum():
    mesh = ball(10, grade=1)
    offsets, entries = sc.tetrahedra(mesh)
    q = np.array(mesh.element_rest_offsets)
    rng = np.random.default_rng(3)
    x = np.array(mesh.rest_positions) + 0.03 * rng.normal(size=(mesh.n_vertices, 3))
    v = rng.normal(size=x.shape)
    ev, eo = mesh.element_vertices, mesh.element_offsets
    # a hanging vertex of the coarse element through its centre and beyond (only its
    # opposite-face floor sees it), and a corner of a single voxel through its centre
    coarse = int(np.flatnonzero(mesh.element_level > 0)[0])
    ring = ev[eo[coarse]:eo[coarse + 1]]
    faces = element_faces(mesh)
    corners = set(faces.triangles[faces.element == coarse].ravel().tolist())
    hanging = [u for u in ring if u not in corners]
    assert hanging
    c = x[ring].mean(axis=0)
    x[hanging[0]] = c - 0.6 * (x[hanging[0]] - c)
    small = int(np.argmin(np.diff(eo)))
    ring = ev[eo[small]:eo[small + 1]]
    c = x[ring].mean(axis=0)
    x[ring[0]] = c - 0.5 * (x[ring[0]] - c)
    args = (mesh.element_offsets, mesh.element_vertices, q)
    assert not sc.body_is_sound_3d(x, *args, offsets, entries)
    inv = 1.0 / np.asarray(mesh.vertex_mass)
    m = np.asarray(mesh.vertex_mass)[:, None]
    cold = np.zeros(mesh.n_elements)  # below the gate: nothing is checked
    assert sc.keep_elements_unfolded_3d(x.copy(), v.copy(), inv, *args, cold,
                                        np.ones(mesh.n_elements), offsets, entries) == 0
    hot = np.full(mesh.n_elements, np.inf)
    sp, sl = momentum_scales(mesh, x, v)
    p0, L0 = momenta(mesh, x, v)
    com0 = (m * x).sum(axis=0)
    for _ in range(20):
        n = sc.keep_elements_unfolded_3d(x, v, inv, *args, hot, cold, offsets, entries)
        if n == 0:
            break
    assert n == 0
    assert sc.body_is_sound_3d(x, *args, offsets, entries)
    assert fan_ratios(mesh, x).min() >= ORIENTATION_FLOOR * (1 - 1e-3)
    p1, L1 = momenta(mesh, x, v)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-15 * sp)
    np.testing.assert_allclose((m * x).sum(axis=0), com0, atol=1e-13)  # centre of mass kept
    np.testing.assert_allclose(L1, L0, rtol=0, atol=1e-15 * sl)  # (1e-3 without the spin)


def test_a_vertex_on_a_wall_slides_along_it_while_the_floor_is_met():
    # a single voxel squashed onto the plane z = 0 with one bottom corner pushed up
    # through its centre: the projection meets the floor with the other vertices and
    # moves the bottom ones only along the wall (given the walls), not into it
    mesh = build_mesh(np.ones((1, 1, 1), dtype=bool))
    offsets, entries = sc.tetrahedra(mesh)
    q = np.array(mesh.element_rest_offsets)
    x = np.array(mesh.rest_positions, dtype=float)
    bottom = np.flatnonzero(x[:, 2] == x[:, 2].min())
    x[:, 2] -= x[:, 2].min()
    x[:, 2] *= 0.3  # squashed to 0.3 of its height, the bottom face on z = 0
    c = x.mean(axis=0)
    x[bottom[0]] = c - 0.5 * (x[bottom[0]] - c)  # a corner through the centre
    x[bottom[0], 2] = 0.0
    args = (mesh.element_offsets, mesh.element_vertices, q)
    assert not sc.body_is_sound_3d(x, *args, offsets, entries)
    inv = np.ones(mesh.n_vertices)
    hot = np.full(mesh.n_elements, np.inf)
    cold = np.zeros(mesh.n_elements)
    normal, offset = np.array([[0.0, 0.0, 1.0]]), np.zeros(1)
    free = x.copy()
    for _ in range(20):  # without walls: the bottom vertices are pushed below z = 0
        if sc.keep_elements_unfolded_3d(free, np.zeros_like(x), inv, *args, hot, cold,
                                        offsets, entries) == 0:
            break
    assert sc.body_is_sound_3d(free, *args, offsets, entries)
    assert free[bottom, 2].min() < -1e-3
    held = x.copy()
    for _ in range(20):
        if sc.keep_elements_unfolded_3d(held, np.zeros_like(x), inv, *args, hot, cold,
                                        offsets, entries, None, None, normal, offset) == 0:
            break
    assert sc.body_is_sound_3d(held, *args, offsets, entries)
    assert held[bottom, 2].min() >= 0.0  # on the wall, not through it
    assert not np.allclose(held[bottom, :2], x[bottom, :2])  # they slid along it


def test_a_pair_with_a_vertex_on_a_wall_opens_along_the_wall():
    # a vertex resting on the wall z = 0 under a triangle that faces it 0.1 above (the
    # crease where a sagging body's side meets its contact patch): the push apart is
    # straight into the wall for the vertex, so the triangle takes the whole gap and
    # the vertex stays on the wall; without the walls the vertex goes through it (and
    # the walls' clamp would put it back, the pair in contact again, pass after pass)
    h, thickness = 0.1, 0.3
    x0 = np.array([[0.3, 0.3, 0.0], [0.0, 0.0, h], [0.0, 1.0, h], [1.0, 0.0, h]])
    v0 = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    tris = np.array([[1, 2, 3]], dtype=np.int64)  # outward normal (b - a) x (c - a) = -z
    cand = np.array([[0, 0]], dtype=np.int64)
    inv = np.ones(4)
    free_x, free_v = x0.copy(), v0.copy()
    assert sc.resolve_self_contact_3d(free_x, free_v, inv, tris, cand, 1, thickness) == 1
    assert free_x[0, 2] < -0.01
    x, v = x0.copy(), v0.copy()
    normal, offset = np.array([[0.0, 0.0, 1.0]]), np.zeros(1)
    passes = 0
    while sc.resolve_self_contact_3d(x, v, inv, tris, cand, 1, thickness, None, None,
                                     normal, offset):
        passes += 1  # (the triangle tilts as it rises: a second, smaller push)
        assert x[0, 2] == 0.0  # on the wall: it moves only along it
        assert passes < 4
    assert passes >= 1
    dist, u, s, w, *_ = sc.closest_point(x, 0, 1, 2, 3)
    assert thickness * (1 - 1e-3) <= dist < thickness * (1 + 1e-2)  # the triangle took the gap
    closing = v[0, 2] - (u * v[1, 2] + s * v[2, 2] + w * v[3, 2])
    assert closing < 0.05  # its approach along the pushes removed (the tilt turned n)


def two_blocks(gap=2):
    """Two 4x4x4 cubes side by side along x, ``gap`` voxels apart, as one mesh."""
    vox = np.zeros((10 + gap, 6, 6), dtype=bool)
    vox[1:5, 1:5, 1:5] = True
    vox[5 + gap:9 + gap, 1:5, 1:5] = True
    return build_mesh(vox, stiffness=50.0)


def test_surface_contact_keeps_momentum_and_angular_momentum():
    mesh = two_blocks()
    left = np.asarray(mesh.vertex_body) == np.asarray(mesh.vertex_body)[0]
    rng = np.random.default_rng(4)
    x = np.array(mesh.rest_positions)
    x[left, 0] += 1.85  # the facing sides 0.15 voxels apart: in contact ...
    x[left, 1:] += (0.4, 0.3)  # ... and offset, so vertices meet triangles anywhere
    v = rng.normal(size=x.shape)
    tris = surface_triangles(mesh.surface_faces)
    sv = np.asarray(mesh.surface_vertices, dtype=np.int64)
    order = np.arange(len(sv), dtype=np.int64)[:, None].copy()
    keys, ref = np.zeros((len(sv), 1)), np.zeros((len(sv), 3))
    cand = np.zeros((10 * len(sv), 2), dtype=np.int64)
    count, complete = sc.list_candidates_3d(x, np.asarray(mesh.rest_positions), tris, sv,
                                            order, keys, ref, 0.8, 0.75, cand)
    assert complete
    inv = 1.0 / np.asarray(mesh.vertex_mass)
    sp, sl = momentum_scales(mesh, x, v)
    p0, L0 = momenta(mesh, x, v)
    contacts = sc.resolve_self_contact_3d(x, v, inv, tris, cand, count, 0.3)
    assert contacts >= 16
    p1, L1 = momenta(mesh, x, v)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-15 * sp)
    np.testing.assert_allclose(L1, L0, rtol=0, atol=1e-15 * sl)  # (1e-2 without the spin)
    # the two cubes' facing sides are pushed apart
    assert x[~left, 0].min() - x[left, 0].max() > 0.15


# ----------------------------------------------------------------------------------
# worlds
# ----------------------------------------------------------------------------------


def test_a_ball_thrown_at_the_floor_keeps_its_elements_the_right_way_out():
    # a ball 8 at 10 voxels/s (its shear-wave speed) flat onto a floor: without the
    # floors its bottom elements are pressed inside out
    mesh = ball(8, stiffness=100.0)
    X = np.asarray(mesh.rest_positions)
    v = np.zeros_like(X)
    v[:, 2] = -10.0
    floor = X[:, 2].min() - 0.5
    worst, deepest = {}, {}
    for on in (True, False):
        w = World(mesh, floor=floor, self_contact=on)
        w.set_positions(X, v)
        assert not w.tangled
        worst[on], deepest[on] = np.inf, np.inf
        for _ in range(30):
            w.step()
            worst[on] = min(worst[on], fan_ratios(mesh, w.positions).min())
            deepest[on] = min(deepest[on], w.positions[:, 2].min() - floor)
    # reached: 0.055 (the ball is flattened to a sixth of its height, every pass of
    # every sub-step still projects, and the floors then get the last word). Before the
    # walls were held within the passes the projections let vertices 0.17 voxels
    # through the floor (the fans kept 0.078); holding them without that last word:
    # 0.010; without the fans' floors: -0.59
    assert worst[True] > 0.03
    assert worst[False] < 0.0
    # the projections leave no vertex inside the floor (before: 0.17 voxels deep)
    assert deepest[True] >= 0.0 and deepest[False] >= 0.0


def u_shape():
    """A U: a 12x4x3 base with two 4x4x7 arms 4 voxels apart."""
    vox = np.zeros((14, 6, 12), dtype=bool)
    vox[1:13, 1:5, 1:4] = True
    vox[1:5, 1:5, 4:11] = True
    vox[9:13, 1:5, 4:11] = True
    return build_mesh(vox, stiffness=50.0)


def test_the_arms_of_a_u_thrown_at_each_other_do_not_pass_through():
    mesh = u_shape()
    assert len(np.unique(mesh.element_body)) == 1
    X = np.asarray(mesh.rest_positions)
    left = (X[:, 0] <= 5.0) & (X[:, 2] >= 6.0)
    right = (X[:, 0] >= 9.0) & (X[:, 2] >= 6.0)
    v = np.zeros_like(X)
    v[left, 0] = 6.0  # the arms' tips swing into each other (reached: 0.18 voxels
    v[right, 0] = -6.0  # apart at closest; at 8 voxels/s each they overlap by 0.1)
    gap, peak = {}, {}
    for on in (True, False):
        w = World(mesh, self_contact=on)
        w.set_positions(X, v)
        e0 = w.elastic_energy() + w.kinetic_energy()
        closest, top = np.inf, 0.0
        for _ in range(20):
            r = w.step()
            x = w.positions
            closest = min(closest, x[right, 0].min() - x[left, 0].max())
            # symplectic Euler's measured energy oscillates (here by up to 0.6% without
            # self-contact); the inelastic contact adds nothing to it (reached: 0.25%)
            top = max(top, (r.energy + r.kinetic_energy) / e0)
        gap[on] = closest
        peak[on] = top
    assert peak[True] <= 1.005 and peak[True] <= peak[False]
    assert gap[True] > 0.0  # they meet and stop ...
    assert gap[False] < -2.0  # ... where they would pass through each other


def spinning_squashed_ball(squash):
    """A ball 8 squashed to ``squash`` of its height, spinning about a tilted axis and
    drifting."""
    mesh = ball(8, stiffness=1000.0)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    x = c + (X - c) * np.array([1.0, 1.0, squash])
    v = np.cross(np.array([0.1, 0.2, 0.5]), x - c) + np.array([0.3, -0.2, 0.1])
    return mesh, x, v


def test_a_free_body_keeps_momentum_and_angular_momentum_with_self_contact():
    # issue 12's target for 3D: P to 1e-9 and L to 1e-6 relative over 100 control
    # steps at default settings, self-contact on
    mesh, x, v = spinning_squashed_ball(0.3)
    m = np.asarray(mesh.vertex_mass)
    about = (m[:, None] * x).sum(axis=0) / m.sum()
    sp, _ = momentum_scales(mesh, x, v)
    runs = {}
    for on in (True, False):
        w = World(mesh, self_contact=on)  # default settings: no damping, no surroundings
        w.set_positions(x, v)
        assert not w.tangled  # a tangled start would switch the self-contact off
        p0, L0 = momenta(mesh, w.positions - about, w.velocities)
        for _ in range(100):
            w.step()
        p1, L1 = momenta(mesh, w.positions - about, w.velocities)
        # reached: 2e-13 and 3e-11 (the rotations' tolerance; 1e-2 without the spins)
        np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * sp)
        assert np.linalg.norm(L1 - L0) < 1e-10 * np.linalg.norm(L0), (on, L1 - L0)
        runs[on] = np.array(w.positions)
    # the self-contact did act (else the test would say nothing)
    assert np.abs(runs[True] - runs[False]).max() > 1e-2


def test_3d_floors_count_for_the_tangled_state():
    mesh = ball(8)
    X = np.asarray(mesh.rest_positions)
    x = X.copy()
    x[:, 0] = -x[:, 0]  # mirrored: every element inside out
    w = World(mesh)
    w.set_positions(x)
    assert w.tangled
    # a single fan tetrahedron below its floor is enough (each element's linear fit is
    # fine): a corner of a coarse element pulled through to its centre
    e = int(np.argmax(np.diff(mesh.element_offsets)))
    ring = mesh.element_vertices[mesh.element_offsets[e]:mesh.element_offsets[e + 1]]
    x = X.copy()
    c = x[ring].mean(axis=0)
    x[ring[0]] = c + 0.05 * (x[ring[0]] - c)
    assert fan_ratios(mesh, x).min() < ORIENTATION_FLOOR
    w.set_positions(x)
    assert w.tangled
    off = World(mesh, self_contact=False)  # the floors are the self-contact's
    off.set_positions(x)
    assert not off.tangled


def test_a_candidate_list_that_overflows_is_redone_with_room():
    mesh = ball(8, stiffness=4.0)
    X = np.asarray(mesh.rest_positions)
    squeezed = X.mean(axis=0) + (X - X.mean(axis=0)) * np.array([1.0, 1.0, 0.3])
    results = []
    for room in (4, 100_000):
        w = World(mesh, damping=8.0, control_dt=0.01)
        w._sc_cand = np.zeros((room, 2), dtype=np.int64)
        w.set_positions(squeezed)
        assert not w.tangled
        w.step()
        assert len(w._sc_cand) >= w._sc_status[1] > 4
        results.append(np.array(w.positions))
    np.testing.assert_array_equal(results[0], results[1])


def test_surface_drift_ignores_rigid_motion():
    mesh = ball(8)
    sv = np.asarray(mesh.surface_vertices, dtype=np.int64)
    X = np.asarray(mesh.rest_positions)
    ref = X[sv].copy()
    c = X.mean(axis=0)
    t = 0.7  # a turn of 40 degrees about a tilted axis, and a shift
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k
    x = c + (X - c) @ R.T + np.array([3.0, -1.0, 2.0])
    assert sc.surface_drift_3d(x, sv, ref) < 1e-7  # reached: 1.4e-9 (the fit's tolerance)
    x[sv[5]] += (0.0, 0.0, 0.4)  # one vertex moved besides: about that much
    assert sc.surface_drift_3d(x, sv, ref) == pytest.approx(0.4, rel=0.05)

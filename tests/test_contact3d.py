"""The manipulator's 3D contact against every element face (issue 14): the sphere and
the vertical cylinder, their kernels against plain NumPy references and invariants,
and both driven into a soft ball, free and pinned against a wall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gradelastic_env.sim.batch import WorldBatch
from gradelastic_env.sim.checks import ParameterError
from gradelastic_env.sim.contact import (
    closest_to_axis,
    cylinder_contact,
    cylinder_contact_faces,
    inside_surface,
    sphere_contact,
    sphere_contact_faces,
    surface_triangles,
)
from gradelastic_env.sim.faces import conforming_faces
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.tangled import body_volume_ratios
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import HalfPlane, Manipulator, World

DT = 1e-3


# --------------------------------------------------------------------------- geometry


def _axis_distance_reference(q, tri):
    """Smallest horizontal distance from the vertical line through ``q`` to triangle
    ``tri (3, 3)``: zero if the line pierces its projection, else the best edge."""
    p = tri[:, :2]
    a, b, c = p
    m = np.array([b - a, c - a]).T
    if abs(np.linalg.det(m)) > 1e-14:
        s, t = np.linalg.solve(m, q[:2] - a)
        if s >= 0 and t >= 0 and s + t <= 1:
            return 0.0
    best = np.inf
    for i, j in ((0, 1), (1, 2), (2, 0)):
        e = p[j] - p[i]
        u = np.clip((q[:2] - p[i]) @ e / (e @ e), 0.0, 1.0) if e @ e > 0 else 0.0
        best = min(best, float(np.linalg.norm(p[i] + u * e - q[:2])))
    return best


def _random_triangles(rng, n):
    tris = rng.uniform(-1.0, 1.0, (n, 3, 3))
    # a third of them vertical (every side face of a voxel body at rest): the
    # projection is a segment
    vertical = tris[: n // 3]
    direction = rng.normal(size=(len(vertical), 1, 2))
    vertical[:, :, :2] = vertical[:, :1, :2] + rng.uniform(-1, 1, (len(vertical), 3, 1)) * direction
    return tris


def test_closest_to_axis_matches_numpy_reference():
    rng = np.random.default_rng(0)
    tris = _random_triangles(rng, 600)
    queries = rng.uniform(-1.5, 1.5, (600, 3))
    for tri, q in zip(tris, queries):
        u, s, w = closest_to_axis(q[0], q[1], *tri[0, :2], *tri[1, :2], *tri[2, :2])
        bary = np.array([u, s, w])
        assert np.all(bary >= -1e-12) and abs(bary.sum() - 1.0) < 1e-12
        got = float(np.linalg.norm(bary @ tri[:, :2] - q[:2]))
        assert got == pytest.approx(_axis_distance_reference(q, tri), abs=1e-12)
        # and no point of the triangle is nearer the axis (a dense sample)
        g = rng.dirichlet(np.ones(3), 200)
        assert np.min(np.linalg.norm(g @ tri[:, :2] - q[:2], axis=1)) >= got - 1e-12


def test_inside_surface_matches_the_voxels_on_lattice_aligned_points():
    """Points on voxel centres, and on vertical voxel edges (the ray up runs along the
    body's side faces and through its vertices): the parity of crossings gives
    exactly the voxels' answer."""
    grid = make_shape("ball", 3, 8)
    mesh = build_mesh(grid, voxel_size=1.0)
    tris = surface_triangles(mesh.surface_faces)
    x = np.asarray(mesh.rest_positions)
    padded = np.pad(grid, 1)
    checked = 0
    for i in range(-1, grid.shape[0] + 1):
        for j in range(-1, grid.shape[1] + 1):
            for k in range(-1, grid.shape[2] + 1):
                centre = np.array([i + 0.5, j + 0.5, k + 0.5])
                assert inside_surface(x, tris, centre) == bool(padded[i + 1, j + 1, k + 1])
                # a vertical edge between four voxels: inside if all four are filled,
                # outside if none is (on the surface otherwise: either answer)
                if i < 0 or j < 0:
                    continue
                around = padded[i:i + 2, j:j + 2, k + 1]  # voxels i-1, i and j-1, j
                corner = np.array([float(i), float(j), k + 0.5])
                if around.all() or not around.any():
                    assert inside_surface(x, tris, corner) == bool(around.all())
                    checked += 1
    assert checked > 500


def test_conforming_faces_come_in_opposite_pairs_and_close_each_element():
    """Every interior triangle has its reverse (the element on the other side's), so
    each vertex on an interior face is a corner on both sides; each element is still
    closed by its outward triangles; the surface comes first."""
    mesh = build_mesh(make_shape("ball", 3, 12), voxel_size=0.1)
    faces = conforming_faces(mesh)
    assert (mesh.element_level > 0).any()  # coarse faces with hanging vertices exist
    t = faces.triangles
    np.testing.assert_array_equal(t[:faces.n_surface], surface_triangles(mesh.surface_faces))

    def key(tri):
        r = int(np.argmin(tri))
        return tuple(np.roll(tri, -r))

    interior = [key(tri) for tri in t[faces.n_surface:]]
    reverse = {key(tri[[0, 2, 1]]) for tri in t[faces.n_surface:]}
    assert set(interior) == reverse and len(set(interior)) == len(interior)
    x = np.asarray(mesh.rest_positions)
    vol = np.einsum("ij,ij->i", x[t[:, 0]], np.cross(x[t[:, 1]], x[t[:, 2]])) / 6.0
    np.testing.assert_allclose(np.bincount(faces.element, vol, mesh.n_elements),
                               mesh.element_volume, rtol=1e-12)


# --------------------------------------------------------------------------- kernels


def _vertical_quad():
    """One 10 x 10 quad in the plane x = 0 facing -x, as two triangles."""
    x = np.array([[0.0, -5.0, -5.0], [0.0, 5.0, -5.0], [0.0, 5.0, 5.0], [0.0, -5.0, 5.0]])
    return x, surface_triangles(np.array([[0, 3, 2, 1]]))


def _axis_gap(x, tris, q):
    """Smallest horizontal distance of the triangles to the axis through ``q``."""
    gap = np.inf
    for tri in tris:
        u, s, w = closest_to_axis(q[0], q[1], *x[tri[0], :2], *x[tri[1], :2], *x[tri[2], :2])
        gap = min(gap, float(np.linalg.norm(np.array([u, s, w]) @ x[tri, :2] - q[:2])))
    return gap


@pytest.mark.parametrize("axis_height", [-40.0, 0.0, 123.0])
def test_cylinder_on_a_vertical_face(axis_height):
    """A side face (vertical, its projection a segment) is pushed out horizontally to
    the radius; the impulse is -force dt; without friction nothing moves or is pushed
    along z, at whatever height the axis is given."""
    x, tris = _vertical_quad()
    v = np.zeros_like(x)
    m = np.array([1.0, 2.0, 1.5, 0.5])
    r = 1.0
    vel = np.array([1.0, -2.0, 0.7])
    force = np.zeros(3)
    centre = np.array([-0.9, 0.3, axis_height])
    n = cylinder_contact(x, v, 1 / m, tris, centre, vel, r, 0.0, DT, force)
    assert n >= 1 and force[0] < 0
    assert _axis_gap(x, tris, centre) >= r * (1 - 1e-9)
    np.testing.assert_allclose(m @ v, -force * DT, atol=1e-12 * abs(force[0]) * DT)
    assert force[2] == 0.0 and np.all(v[:, 2] == 0.0)
    assert np.array_equal(x[:, 2], _vertical_quad()[0][:, 2])
    runs = [x]
    x, _ = _vertical_quad()
    cylinder_contact(x, np.zeros_like(x), 1 / m, tris, centre * [1, 1, 0], vel, r, 0.0, DT,
                     force)
    assert np.array_equal(x, runs[0])  # the height of the axis does not matter


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.0, 5.0])
def test_cylinder_friction_inside_the_coulomb_cone(mu):
    """One contact at a vertex of a sloping triangle (its horizontal normal towards the
    axis): the tangential impulse, along the face and along z, is at most mu times the
    normal one and opposes the sliding; the impulse is -force dt."""
    x = np.array([[0.0, 0.0, 0.0], [2.0, 3.0, 2.0], [2.0, -3.0, 2.0]])
    tris = np.array([[0, 2, 1]])  # outward normal (-12, 0, 12): towards -x and up
    v = np.zeros_like(x)
    m = np.array([1.0, 2.0, 3.0])
    vel = np.array([1.0, -2.0, 0.7])
    force = np.zeros(3)
    centre = np.array([-0.9, 0.0, 5.0])
    n = cylinder_contact(x, v, 1 / m, tris, centre, vel, 1.0, mu, DT, force)
    assert n == 1 and force[0] < 0
    assert np.allclose(x[0], [0.1, 0.0, 0.0]) and np.all(x[1:] == [[2, 3, 2], [2, -3, 2]])
    np.testing.assert_allclose(m @ v, -force * DT, atol=1e-12 * abs(force[0]) * DT)
    tangential = np.hypot(force[1], force[2])
    assert tangential <= mu * -force[0] * (1 + 1e-12)
    if mu > 0:
        assert force[1:] @ vel[1:] < 0  # friction on the cylinder opposes its sliding
    else:
        assert force[1] == 0.0 and force[2] == 0.0


def _ball(size=8, voxel=0.125):
    mesh = build_mesh(make_shape("ball", 3, size), voxel_size=voxel, stiffness=4.0)
    return mesh, conforming_faces(mesh)


@pytest.mark.parametrize("shape", ["ball", "cylinder"])
def test_faces_kernel_on_a_ball_keeps_momentum_and_holds(shape):
    """A manipulator placed two voxels deep into a ball (interior faces in reach): the
    body's momentum changes by exactly -force dt, every face it meets from its outward
    side ends at the radius, and the frictionless cylinder moves nothing along z."""
    mesh, faces = _ball()
    x = np.array(mesh.rest_positions)
    v = np.zeros_like(x)
    m = np.asarray(mesh.vertex_mass)
    c = x.mean(axis=0)
    r = 0.3
    centre = c - np.array([0.5 + r - 0.25, 0.0, 0.0])  # 0.25 into the body, centre outside
    near = np.zeros_like(faces.triangles)
    force = np.zeros(3)
    vel = np.array([1.0, 0.2, 0.3])
    kernel = sphere_contact_faces if shape == "ball" else cylinder_contact_faces
    n = kernel(x, v, 1 / m, faces.triangles, faces.n_surface, near, centre, vel, r, 0.0, DT,
               force)
    assert n > 0 and force[0] < 0
    np.testing.assert_allclose(m @ v, -force * DT, atol=1e-12 * np.abs(force).max() * DT)
    if shape == "cylinder":
        assert force[2] == 0.0 and np.array_equal(x[:, 2], mesh.rest_positions[:, 2])
        assert np.all(v[:, 2] == 0.0)
        dist = np.hypot(*(x[:, :2] - centre[:2]).T)
    else:
        dist = np.linalg.norm(x - centre, axis=1)
    assert dist.min() >= r * (1 - 1e-6)


@pytest.mark.parametrize("shape", ["ball", "cylinder"])
@pytest.mark.parametrize("friction", [0.0, 0.5])
def test_a_vertex_whose_faces_look_away_is_put_out_of_the_manipulator(shape, friction):
    """A surface slid round the manipulator: one triangle whose outward side looks away
    from the centre (the faces ignore it), its vertex 0 deep inside. The vertex leaves
    along the ray from the centre (the axis) to the surface, its approach removed; the
    other vertices, outside, do not move; momentum changes by exactly -force dt."""
    r = 0.3
    centre = np.array([0.0, 0.0, 0.0])
    # in the plane x = 0.1, outward normal (b - a) x (c - a) along +x: the centre behind it
    x = np.array([[0.1, 0.05, 0.02], [0.1, 0.9, 0.0], [0.1, -0.5, 0.9]])
    tri = np.array([[0, 1, 2]], dtype=np.int64)
    normal = np.cross(x[1] - x[0], x[2] - x[0])
    assert normal[0] > 0  # its outward side looks away from the centre
    v = np.array([[-1.0, 0.3, -0.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    m = np.array([2.0, 1.0, 1.0])
    before = x.copy()
    force = np.zeros(3)
    kernel = sphere_contact_faces if shape == "ball" else cylinder_contact_faces
    n = kernel(x, v, 1 / m, tri, 1, np.zeros_like(tri), centre, np.zeros(3), r, friction,
               DT, force)
    assert n == 1
    ray = before[0] - centre
    if shape == "cylinder":
        ray[2] = 0.0
    ray /= np.linalg.norm(ray)
    gap = x[0] - centre
    if shape == "cylinder":
        gap[2] = 0.0
    assert np.linalg.norm(gap) == pytest.approx(r, rel=1e-12)
    np.testing.assert_allclose(np.cross(x[0] - before[0], ray), 0.0, atol=1e-15)
    assert np.array_equal(x[1:], before[1:]) and not v[1:].any()
    assert v[0] @ ray == pytest.approx(0.0, abs=1e-15)  # no approach left
    np.testing.assert_allclose(m @ v - np.array([-2.0, 0.6, -0.4]), -force * DT, atol=1e-14)
    if friction == 0.0:  # the tangential velocity is kept
        v0 = np.array([-1.0, 0.3, -0.2])
        np.testing.assert_allclose(v[0], v0 - (v0 @ ray) * ray, atol=1e-15)


@pytest.mark.parametrize("shape", ["ball"])
def test_faces_kernel_equals_surface_kernel_when_only_the_surface_is_in_reach(shape):
    """A light touch reaches surface triangles only: the same bits as the surface kernel
    (the surface comes first in the faces, in the surface's order). (Not so for the
    cylinder: cut sideways at any height, the horizontal faces between the surface
    voxels are in reach at once.)"""
    mesh, faces = _ball()
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    centre = c - np.array([0.5 + 0.15 - 0.02, 0.01, 0.02])
    vel = np.array([1.0, 0.1, -0.2])
    runs = []
    for kernel in ("faces", "surface"):
        x = X.copy()
        v = np.zeros_like(x)
        force = np.zeros(3)
        if kernel == "faces":
            f = sphere_contact_faces if shape == "ball" else cylinder_contact_faces
            n = f(x, v, 1 / mesh.vertex_mass, faces.triangles, faces.n_surface,
                  np.zeros_like(faces.triangles), centre, vel, 0.15, 0.5, DT, force)
        else:
            f = sphere_contact if shape == "ball" else cylinder_contact
            n = f(x, v, 1 / mesh.vertex_mass, faces.triangles[:faces.n_surface], centre, vel,
                  0.15, 0.5, DT, force)
        runs.append((n, x, v, force))
    assert runs[0][0] > 0 and runs[0][0] == runs[1][0]
    for a, b in zip(runs[0][1:], runs[1][1:]):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("shape", ["ball", "cylinder"])
def test_no_contact_changes_nothing(shape):
    mesh, faces = _ball()
    x = np.array(mesh.rest_positions)
    v = np.full_like(x, 0.25)
    force = np.full(3, 7.0)
    kernel = sphere_contact_faces if shape == "ball" else cylinder_contact_faces
    centre = x.mean(axis=0) + np.array([0.5 + 0.15 + 0.01, 0.0, 0.0])
    n = kernel(x, v, 1 / mesh.vertex_mass, faces.triangles, faces.n_surface,
               np.zeros_like(faces.triangles), centre, np.array([-1.0, 0.0, 0.0]), 0.15, 0.5,
               DT, force)
    assert n == 0 and np.all(force == 0.0)
    assert np.array_equal(x, mesh.rest_positions) and np.all(v == 0.25)


# --------------------------------------------------------------------------- settings


def test_bad_shape_and_a_cylinder_in_2d_raise():
    with pytest.raises(ParameterError, match=r"Manipulator.shape must be 'ball' or 'cylinder'"):
        Manipulator(radius=0.1, position=(0.0, 0.0, 0.0), shape="cube")
    with pytest.raises(ParameterError, match="Manipulator.shape"):
        Manipulator(radius=0.1, position=(0.0, 0.0, 0.0), shape=None)
    assert Manipulator(radius=0.1, position=(0.0, 0.0)).shape == "ball"
    mesh2 = build_mesh(make_shape("ball", 2, 8))
    with pytest.raises(ValueError, match="cylinder.*3D"):
        World(mesh2, manipulator=Manipulator(radius=1.0, position=(-3.0, 4.0), shape="cylinder"))


def test_the_batch_steps_a_cylinder_as_a_single_world():
    mesh = build_mesh(make_shape("ball", 3, 8), voxel_size=0.125, stiffness=4.0)

    def world():
        return World(mesh, damping=2.0, gravity=(0.0, 0.0, -9.81), floor=0.0,
                     manipulator=Manipulator(radius=0.15, position=(-0.2, 0.5, 0.3),
                                             max_speed=2.0, shape="cylinder"))

    batch, single = WorldBatch(world(), 2), world()
    for step in range(15):
        vel = (2.0, 0.3 * math.sin(step), 0.0)
        single.manipulator_velocity = vel
        batch.worlds[0].manipulator_velocity = vel
        r, b = single.step(), batch.step()
        assert np.array_equal(b.contact_force[0], r.contact_force)
    assert r.contacts > 0
    assert np.array_equal(batch.worlds[0].positions, single.positions)


# --------------------------------------------------------------------------- driven

E = 4.0
SHEAR_SPEED = math.sqrt(E / 6.0)  # sqrt(mu / rho) of the material in 3D, body lengths/s


def _drive(shape, size, speed, wall, radius=0.15):
    """The manipulator (radius 0.15) driven at ``speed`` body lengths/s along +x through
    a soft ball ``size`` voxels across (body length 1, E = 4, damping 2 as the envs
    use), two body lengths or until it pins the body against a wall. Returns the
    smallest element volume ratio, the smallest distance of a surface triangle to the
    centre (axis) over the radius, and the steps with the centre (axis) inside the body."""
    mesh = build_mesh(make_shape("ball", 3, size), voxel_size=1.0 / size, stiffness=E)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    x0 = c[0] - 0.5 - radius - 0.05
    walls, x_stop = (), x0 + 2.0
    if wall:
        x_wall = c[0] + 0.55
        walls, x_stop = (HalfPlane((-1.0, 0.0, 0.0), -x_wall, 0.3),), x_wall - radius
    world = World(mesh, damping=2.0, walls=walls, control_dt=1 / 30,
                  manipulator=Manipulator(radius=radius, position=(x0, c[1], c[2]),
                                          max_speed=speed, friction=0.3, shape=shape))
    tris = surface_triangles(mesh.surface_faces)
    ratios = np.empty(1)
    worst_ratio, worst_gap, inside = np.inf, np.inf, 0
    while world.manipulator_position[0] < x_stop - 1e-12:
        p = world.manipulator_position[0]
        world.manipulator_velocity = (min(speed, (x_stop - p) / world.control_dt), 0.0, 0.0)
        world.step()
        x, q = world.positions, world.manipulator_position
        body_volume_ratios(x, mesh.element_offsets, mesh.element_vertices, world.rest_offsets,
                           mesh.element_body, ratios)
        worst_ratio = min(worst_ratio, ratios[0])
        if shape == "ball":
            inside += inside_surface(x, tris, q)
            gap = np.linalg.norm(x - q, axis=1).min()
        else:  # the axis pierces the body iff it pierces a surface triangle
            gap = _axis_gap(x, tris, q)
            inside += gap == 0.0
        worst_gap = min(worst_gap, gap / radius)
    return worst_ratio, worst_gap, inside


@pytest.mark.parametrize("wall", [False, True], ids=["free", "pinned"])
@pytest.mark.parametrize("speed", [1.0, 5.0, 50.0])
@pytest.mark.parametrize("size", [8, 12])
@pytest.mark.parametrize("shape", ["ball", "cylinder"])
def test_driven_manipulator_never_gets_inside_the_body(shape, size, speed, wall):
    """At 1-50 body lengths/s (up to 60x the shear-wave speed), free or squeezing the
    body against a wall: the centre (axis) never ends a step inside the body, and no
    vertex (for the cylinder: surface triangle) is left deep inside the manipulator.
    Where the body holds its shape that is within round-off of the radius; where its
    elements are pressed inside out (see the xfail below) a face of it folded over
    itself can be left inside, measured down to 0.71 of the radius."""
    _, gap, inside = _drive(shape, size, speed, wall)
    assert inside == 0
    assert gap >= 0.5


@pytest.mark.xfail(strict=True, reason=(
    "with 3D self-contact on (its default) the smallest element volume ratio of this case "
    "is -0.074: the sphere, resolved last in each sub-step, presses coarse elements past "
    "the fan floors (issue 14 item 1, open); against every face without self-contact: 0.26"))
def test_issue_case_sphere_no_longer_inverts_elements():
    """Issue 14's case: a sphere of radius 0.15 pushed two body lengths at twice the
    shear-wave speed through a soft ball 8 across. Against the surface triangles
    only, it burrowed in and left an element at volume ratio -0.03 (this setting; the
    issue's own script: -0.60); against every face the smallest is 0.26."""
    ratio, _, inside = _drive("ball", 8, 2.0 * SHEAR_SPEED, False)
    assert inside == 0 and ratio > 0.13


@pytest.mark.xfail(strict=True, reason=(
    "a deep, fast indentation still dents coarse interior elements of a soft body inside "
    "out: the contact against every face and the 3D volume floors (on by default) do not "
    "yet hold it (issue 14 item 1, open)"))
@pytest.mark.parametrize("shape", ["ball", "cylinder"])
def test_driven_manipulator_does_not_invert_elements(shape):
    ratio, _, _ = _drive(shape, 12, 1.0, False)
    assert ratio > 0.0


def test_the_baseline_models_refuse_a_cylinder():
    from gradelastic_env.bench.baselines import MassSpringWorld

    mesh = build_mesh(make_shape("ball", 3, 4), voxel_size=0.25)
    with pytest.raises(ParameterError, match="manipulator.shape"):
        MassSpringWorld(mesh, manipulator=Manipulator(radius=0.2, position=(-0.5, 0.5, 0.5),
                                                      shape="cylinder"))


@pytest.mark.parametrize("tri", [
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],   # ab of zero length
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],   # ac of zero length
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]],   # bc of zero length
    [[0.3, 0.2, 0.1]] * 3,                                   # a point
])
def test_closest_point_of_a_collapsed_triangle_is_on_it(tri):
    # a body squashed flat (a tangled start) has triangles of zero area; the listing
    # of self-contact pairs asks for their closest points (it divided 0 by 0). For
    # such a triangle the answer is a point of it (barycentric, finite), not
    # necessarily the closest
    from gradelastic_env.sim.contact import _closest_on_triangle

    t = np.array(tri)
    for p in ([0.5, 0.7, -0.2], [2.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.3, 0.2, 0.1]):
        u, s, w = _closest_on_triangle(*p, *t.ravel())
        assert all(math.isfinite(c) and c >= 0.0 for c in (u, s, w))
        assert u + s + w == pytest.approx(1.0, abs=1e-15)


def test_a_3d_body_squashed_flat_steps_with_its_self_contact_on():
    mesh = build_mesh(make_shape("ball", 3, 8), voxel_size=1.0 / 8, stiffness=4.0)
    X = np.asarray(mesh.rest_positions)
    x = X.copy()
    x[:, 2] = X[:, 2].mean()  # zero height: every horizontal surface triangle collapses
    w = World(mesh, damping=8.0)
    w.set_positions(x)
    assert w.tangled and w.self_contact
    for _ in range(5):
        w.step()
    assert np.all(np.isfinite(w.positions))

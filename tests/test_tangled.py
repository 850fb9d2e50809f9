"""Tangled starts (``World.tangled``): a start set with elements inside out or
collapsed relaxes with one rotation shared by all elements until it is untangled."""

from __future__ import annotations

import numpy as np
import pytest

from gradelastic_env.bench import stability as S
from gradelastic_env.bench.stability import _start, shape_deviation
from gradelastic_env.sim import elastic as el
from gradelastic_env.sim import tangled as tg
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.tangled import TANGLED_ANGLE, TANGLED_SETTLED
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import HalfPlane, Manipulator, Plasticity, World


def ball(dim, size):
    return build_mesh(make_shape("ball", dim, size), voxel_size=1.0 / size, stiffness=4.0)


def kernel_arrays(mesh):
    return (np.asarray(mesh.element_offsets, dtype=np.int64),
            np.asarray(mesh.element_vertices, dtype=np.int64),
            np.array(mesh.element_rest_offsets, dtype=np.float64))


def rotation_matrix(dim, angle):
    c, s = np.cos(angle), np.sin(angle)
    if dim == 2:
        return np.array([[c, -s], [s, c]])
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def stored_matrix(rot_row):
    if len(rot_row) == 1:
        return rotation_matrix(2, rot_row[0])
    return np.array(el.quat_to_matrix(*rot_row)).reshape(3, 3)


def one_body(mesh):
    """The per-body arrays of a mesh of one body."""
    return np.zeros(mesh.n_elements, dtype=np.int64), np.array([0]), np.array([0])


def share(x, mesh, rot, max_iter=200, tol=1e-13):
    offsets, verts, q = kernel_arrays(mesh)
    body, tangled, first = one_body(mesh)
    tg.shared_rotations(x, offsets, verts, q, np.asarray(mesh.element_stiffness, dtype=np.float64),
                        rot, body, np.array([1]), first, max_iter, tol, 4, np.zeros((1, 9)))


def gap(x, mesh, rot, max_iter=50, tol=1e-13):
    offsets, verts, q = kernel_arrays(mesh)
    out = np.zeros(1)
    tg.body_rotation_gaps(x, offsets, verts, q, rot, one_body(mesh)[0], max_iter, tol, out)
    return out[0]


def volume_ratio(x, mesh):
    offsets, verts, q = kernel_arrays(mesh)
    out = np.zeros(1)
    tg.body_volume_ratios(x, offsets, verts, q, one_body(mesh)[0], out)
    return out[0]


def min_volume_ratio(world):
    return volume_ratio(np.array(world.positions), world.mesh)


def deviation(world):
    X = np.asarray(world.mesh.rest_positions)
    return shape_deviation(world.positions, X, float(np.max(np.ptp(X, axis=0))))


@pytest.mark.parametrize("dim", [2, 3])
def test_shared_rotation_volume_ratio_and_gap_of_a_turned_body(dim):
    mesh = ball(dim, 8)
    offsets, verts, q = kernel_arrays(mesh)
    R = rotation_matrix(dim, 2.5)  # far from the identity warm start
    x = np.asarray(mesh.rest_positions) @ R.T + 0.3
    rot = np.zeros((mesh.n_elements, 1 if dim == 2 else 4))
    if dim == 3:
        rot[:, 0] = 1.0
    share(x, mesh, rot)
    assert np.all(rot == rot[0])
    np.testing.assert_allclose(stored_matrix(rot[0]), R, atol=1e-9)
    assert gap(x, mesh, rot) < 1e-6
    assert volume_ratio(x, mesh) == pytest.approx(1.0)
    mirrored = x.copy()
    mirrored[:, 0] = -mirrored[:, 0]
    assert volume_ratio(mirrored, mesh) == pytest.approx(-1.0)
    # one element turned by 90° against the rest: the gap is its angle
    x2 = np.asarray(mesh.rest_positions).copy()
    e = mesh.n_elements // 2
    ids = verts[offsets[e]:offsets[e + 1]]
    c = x2[ids].mean(axis=0)
    x2[ids] = c + (x2[ids] - c) @ rotation_matrix(dim, np.pi / 2).T
    rot[:] = 0.0
    if dim == 3:
        rot[:, 0] = 1.0
    assert gap(x2, mesh, rot, 200) == pytest.approx(np.pi / 2, abs=0.05)


# Seeds whose scrambled start, each element fitting its own rotation, settles far
# from the rest shape (3D: twisted from one side to the other, every element's
# rotation optimal and none inverted): with converged 3D rotations 2 of 24 coarse 3D
# balls (seeds 14, 16) and 2 of 40 2D disks (7, 30) do.
@pytest.mark.parametrize("dim,size,seed", [(3, 8, 14), (2, 16, 7)])
def test_scrambled_start_recovers_where_own_rotations_stay_trapped(dim, size, seed):
    mesh = ball(dim, size)
    X = np.asarray(mesh.rest_positions)
    w = World(mesh, damping=8.0)
    w.set_positions(_start("scrambled", X, seed))
    assert w.tangled
    # the same start, each element fitting its own rotation from the identity (and
    # no self-contact, which could only add constraints)
    trapped = World(mesh, damping=8.0, self_contact=False)
    state = w.get_state()
    state.tangled = False
    state.rotations[:] = 0.0
    if dim == 3:
        state.rotations[:, 0] = 1.0
    trapped.set_state(state)
    untangled_at = None
    for i in range(450):
        w.step()
        trapped.step()
        if untangled_at is None and not w.tangled:
            untangled_at = i
    assert untangled_at is not None and untangled_at < 300
    assert deviation(w) < 0.01
    assert deviation(trapped) > 0.3


@pytest.mark.parametrize("dim", [2, 3])
def test_tangled_relaxation_keeps_momentum_and_loses_energy(dim):
    mesh = ball(dim, 8)
    X = np.asarray(mesh.rest_positions)
    w = World(mesh, damping=8.0)
    rng = np.random.default_rng(3)
    w.set_positions(_start("scrambled", X, 3), 0.2 * rng.normal(size=X.shape))
    m = np.asarray(mesh.vertex_mass)[:, None]

    def momenta():
        x, mv = w.positions, m * w.velocities
        if dim == 2:
            L = np.array([np.sum(x[:, 0] * mv[:, 1] - x[:, 1] * mv[:, 0])])
        else:
            L = np.cross(x, mv).sum(axis=0)
        return mv.sum(axis=0), L

    p0, L0 = momenta()
    e0 = w.elastic_energy() + w.kinetic_energy()
    energies = []
    while w.tangled and len(energies) < 20:
        w.step()
        energies.append(w.elastic_energy() + w.kinetic_energy())
    assert len(energies) >= 5
    p1, L1 = momenta()
    np.testing.assert_allclose(p1, p0, atol=1e-12)
    # 2D: the shared angle is closed-form; 3D: the warm-started iteration's tolerance
    np.testing.assert_allclose(L1, L0, atol=(1e-12 if dim == 2 else 1e-4) * np.abs(L0).max())
    assert max(energies) <= e0
    assert energies[-1] < 0.5 * e0


def test_tangled_energy_is_the_shared_rotations_and_not_below_the_own():
    mesh = ball(3, 8)
    w = World(mesh, damping=8.0)
    w.set_positions(_start("scrambled", np.asarray(mesh.rest_positions), 0))
    offsets, verts, q = kernel_arrays(mesh)
    k = np.asarray(mesh.element_stiffness, dtype=np.float64)
    rot = np.array(w.rotations)
    own = el.element_energy(np.array(w.positions), offsets, verts, q, k, rot,
                            np.empty_like(rot), 200, 1e-12)
    assert w.elastic_energy() > own  # one rotation for all fits worse than one each
    shared = el.element_energy(np.array(w.positions), offsets, verts, q, k, rot,
                               np.empty_like(rot), 0, 1e-12, True)
    assert w.elastic_energy() == pytest.approx(shared, rel=1e-9)


def test_no_plastic_creep_while_tangled():
    mesh = ball(2, 12)
    X = np.asarray(mesh.rest_positions)
    w = World(mesh, damping=8.0, volume_stiffness=0.5, plasticity=Plasticity(yield_strain=0.01))
    w.set_positions(_start("scrambled", X, 1))
    q0 = np.array(w.rest_offsets)
    while w.tangled:
        w.step()
        if w.tangled:
            np.testing.assert_array_equal(w.rest_offsets, q0)
    assert w.time < 20.0


def test_which_starts_are_tangled():
    for dim in (2, 3):
        mesh = ball(dim, 8)
        X = np.asarray(mesh.rest_positions)
        w = World(mesh)
        for kind, tangled in (("squashed", False), ("flat", True), ("mirrored", True),
                              ("scrambled", True)):
            w.set_positions(_start(kind, X))
            assert w.tangled is tangled, (dim, kind)
            assert w.get_state().tangled is tangled
        w.set_positions(X)
        assert not w.tangled
        w.set_positions(_start("mirrored", X))
        w.reset()
        assert not w.tangled
    assert 0.0 < TANGLED_ANGLE < np.pi / 4


def test_a_tangled_start_held_deformed_untangles_once_at_rest():
    # a soft disk under gravity on a floor sags so far that its elements' own
    # rotations stay more than TANGLED_ANGLE from the shared one: it untangles by
    # coming to rest instead, and goes on with its own rotations
    mesh = ball(2, 16)
    X = np.asarray(mesh.rest_positions)
    w = World(mesh, damping=8.0, gravity=(0.0, -9.81), floor=float(X[:, 1].min()))
    w.set_positions(_start("mirrored", X))
    while w.tangled and w.time < 20.0:
        r = w.step()  # its energies are those the untangling was decided on
        kinetic, elastic = r.kinetic_energy, r.energy
    assert not w.tangled
    assert kinetic <= TANGLED_SETTLED * elastic
    assert gap(np.array(w.positions), mesh, np.array(w.rotations), 50, 1e-12) > TANGLED_ANGLE
    for _ in range(30):
        w.step()
    assert not w.tangled and np.all(np.isfinite(w.positions))


def test_a_body_the_circle_lets_go_of_tangled_relaxes_as_a_tangled_start():
    # a circle at 50 body lengths/s pins a soft 12-voxel disk against a wall and
    # squeezes it through itself; it used to keep a fold the self-contact locked in
    entered = []
    run_world = S._run_world

    def watch(world, *args, drive=None, **kwargs):
        def watched_drive(w, t):
            drive(w, t)
            entered.append(w.tangled)
        return run_world(world, *args, drive=watched_drive, **kwargs)

    S._run_world = watch
    try:
        r = S.sweep_case("t", "manipulator", speed=50.0, wall=True, stiffness=4.0, size=12)
    finally:
        S._run_world = run_world
    assert any(entered) and not entered[-1]
    assert r["passed"], r


def test_the_manipulator_in_reach_ends_the_tangled_state():
    mesh = ball(2, 12)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    w = World(mesh, damping=8.0, walls=(HalfPlane((-1.0, 0.0), -(c[0] + 0.6), 0.3),),
              manipulator=Manipulator(radius=0.1, position=(c[0] - 1.0, c[1]), max_speed=2.0))
    w.set_positions(_start("mirrored", X))
    assert w.tangled and not w.get_state().touching
    w.step()  # out of reach: the shared rotation relaxes it
    assert w.tangled
    w.manipulator_position = (c[0] - 0.45, c[1])  # into the body's side
    w.step()
    assert w.get_state().touching
    assert not w.tangled  # the shared rotation is no model of contact
    state = w.get_state()
    a = [w.step().energy for _ in range(3)]
    w.set_state(state)
    assert [w.step().energy for _ in range(3)] == a


@pytest.mark.parametrize("dim,size", [(2, 16), (3, 8)])
def test_tangled_relaxation_is_the_same_on_the_parallel_path(dim, size):
    mesh = ball(dim, size)
    X = np.asarray(mesh.rest_positions)
    runs = []
    for parallel in (False, True):
        w = World(mesh, damping=8.0, parallel=parallel)
        w.set_positions(_start("scrambled", X, 0))
        tangled = []
        for _ in range(40):
            w.step()
            tangled.append(w.tangled)
        runs.append((np.array(w.positions), tangled))
    assert runs[0][1][0] and runs[0][1] == runs[1][1]
    np.testing.assert_array_equal(runs[0][0], runs[1][0])


def _two_squares():
    grid = np.zeros((12, 5), dtype=bool)
    grid[0:4, 0:4] = True
    grid[8:12, 0:4] = True
    return build_mesh(grid, voxel_size=1.0, stiffness=4.0)


def _two_squares_a_squashed():
    """The two squares, their vertices ``A, B``, and positions with A squashed to 5%
    of its height (tangled)."""
    mesh = _two_squares()
    body = np.asarray(mesh.vertex_body)
    A, B = np.flatnonzero(body == 0), np.flatnonzero(body == 1)
    X = np.asarray(mesh.rest_positions)
    x = X.copy()
    ca = X[A].mean(axis=0)
    x[A, 1] = ca[1] + 0.05 * (X[A, 1] - ca[1])
    return mesh, A, B, x


def _spin(w, verts):
    x, v = np.asarray(w.positions)[verts], np.asarray(w.velocities)[verts]
    m = np.asarray(w.mesh.vertex_mass)[verts]
    r = x - (m @ x) / m.sum()
    return float(np.sum(m * (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0])))


def test_a_tangled_body_relaxes_alone_and_leaves_the_others_untouched():
    # two separate squares: A squashed to 5% (tangled), B turned 90 degrees at rest.
    # One rotation shared over the whole mesh used to spin B up (L_B -10.6 after 11
    # steps, -26 after 111) and leave it spinning
    mesh, A, B, x = _two_squares_a_squashed()
    X = np.asarray(mesh.rest_positions)
    cb = X[B].mean(axis=0)
    x[B] = cb + (X[B] - cb) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    w = World(mesh)
    w.set_positions(x)
    assert w.tangled and w.tangled_bodies.tolist() == [True, False]
    scale = float(np.sum(mesh.vertex_mass)) * 4.0 * 1.0  # mass x size x speed scale
    for _ in range(111):
        w.step()
        assert abs(_spin(w, B)) < 1e-15 * scale  # reached: 2e-17
        np.testing.assert_allclose(w.positions[B], x[B], atol=1e-14)  # B stays put (2e-16)
    assert abs(_spin(w, A)) < 1e-15 * scale
    assert not w.tangled  # A has relaxed out of it and is on its own again
    assert min_volume_ratio(w) > 0.1


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_kinetic_energy_is_all_of_a_rigid_motion_and_none_of_a_deformation(dim):
    mesh = ball(dim, 8)
    rng = np.random.default_rng(3)
    x = np.asarray(mesh.rest_positions) + 0.01 * rng.standard_normal((mesh.n_vertices, dim))
    m = np.asarray(mesh.vertex_mass)
    body = np.zeros(mesh.n_vertices, dtype=np.int64)
    r = x - m @ x / m.sum()
    spin = np.array([0.7]) if dim == 2 else np.array([0.3, -1.1, 0.6])
    turn = (np.stack([-r[:, 1], r[:, 0]], axis=1) * spin[0] if dim == 2
            else np.cross(spin, r))
    v = np.array([0.4, -0.2, 0.9][:dim]) + turn
    total = 0.5 * m @ np.einsum("ij,ij->i", v, v)
    rigid = tg.rigid_kinetic_energies(x, v, m, body, 1)[0]
    assert abs(rigid - total) <= 1e-14 * total  # reached: 1.3e-16 (2D), 1.2e-15 (3D)
    # a stretch along the first axis, its first coordinate made (mass-weighted)
    # orthogonal to 1 and the other coordinates: no momentum, no spin
    basis = np.column_stack([np.ones(len(r)), r[:, 1:]])
    coef = np.linalg.solve(basis.T @ (m[:, None] * basis), basis.T @ (m * r[:, 0]))
    stretch = np.zeros_like(r)
    stretch[:, 0] = r[:, 0] - basis @ coef
    kinetic = 0.5 * m @ np.einsum("ij,ij->i", stretch, stretch)
    assert abs(tg.rigid_kinetic_energies(x, stretch, m, body, 1)[0]) <= 1e-30 * kinetic  # 4e-33


def _watch_tangled(case, **kwargs):
    """Run a stability case, recording ``(tangled, touching)`` before every step."""
    seen = []
    run_world = S._run_world

    def watch(world, *args, drive=None, **kw):
        def watched_drive(w, t):
            if drive is not None:
                drive(w, t)
            seen.append((w.tangled, bool(w._touching)))
        return run_world(world, *args, drive=watched_drive, **kw)

    S._run_world = watch
    try:
        return case(**kwargs), seen
    finally:
        S._run_world = run_world


def test_a_body_that_folds_after_it_has_left_the_circle_is_tangled_and_recovers():
    # thrown at 1,000 voxels/s at a still circle, a soft disk wraps round it, leaves it
    # and folds on through itself after it has left; its own elastic forces then held
    # the fold against the floors (the shape 0.18 of its size off for 20 s): it is
    # watched after the circle lets go, tangled once the fold has held for a
    # shear-wave transit, and recovers
    r, seen = _watch_tangled(S.thrown_case, name="t", group="thrown", dim=2,
                             voxels_per_second=1000.0)
    let_go = next(k for k in range(1, len(seen)) if seen[k - 1][1] and not seen[k][1])
    assert any(t and not touching for t, touching in seen[let_go + 1:])
    assert r["passed"], r
    assert r["steps_with_vertex_inside"] == 0 and r["steps_enclosed"] == 0


def test_a_3d_body_the_cylinder_pinned_is_not_left_locked_in_a_fold():
    # a cylinder at 50 body lengths/s pins a stiff (E = 1e4) ball against a wall; it
    # used to stay 4% of its size off its rest shape with its elastic energy locked
    r, seen = _watch_tangled(S.sweep_case, name="t", group="manipulator", speed=50.0,
                             stiffness=1e4, wall=True, size=8, dim=3, shape="cylinder")
    assert any(t for t, _ in seen)
    assert r["passed"], r


def test_a_damped_tangled_body_is_let_go_of_only_once_calm():
    mesh = ball(2, 16)
    w = World(mesh, damping=8.0)
    w.set_positions(_start("mirrored", np.asarray(mesh.rest_positions)))
    assert w.tangled
    while w.tangled and w.time < 20.0:
        w.step()
        # the energies the untangling was decided on are those of the step just taken
        elastic, _, internal = w._body_energies()
    assert not w.tangled
    assert tg.calm_bodies(elastic, internal, w._calm_scale())[0]
    assert deviation(w) < 0.05


def test_the_bodies_that_are_not_tangled_keep_their_creep_and_self_contact():
    # two squares: A squashed to 5% (tangled, relaxing with its shared rotation),
    # B plastic and thrown at a wall at 5 body lengths/s (ten times its wave speed):
    # while A is tangled, B creeps and its floors keep its elements the right way out
    mesh, A, B, x = _two_squares_a_squashed()
    X = np.asarray(mesh.rest_positions)
    v = np.zeros_like(X)
    v[B, 0] = 20.0
    wall = HalfPlane((-1.0, 0.0), -(X[B, 0].max() + 0.5), 0.0)
    w = World(mesh, damping=2.0, walls=[wall], plasticity=Plasticity(yield_strain=0.02))
    w.set_positions(x, v)
    assert w.tangled_bodies.tolist() == [True, False]
    entry_body = np.asarray(mesh.element_body)[np.asarray(mesh.entry_element)]
    q0 = np.array(w.rest_offsets)
    offsets, verts, _ = kernel_arrays(mesh)
    smallest = np.inf
    for _ in range(30):
        w.step()
        assert w.tangled_bodies.tolist() == [True, False]
        q = np.asarray(w.rest_offsets)
        assert np.array_equal(q[entry_body == 0], q0[entry_body == 0])  # A does not creep
        ratios = np.zeros(2)
        tg.body_volume_ratios(np.array(w.positions), offsets, verts, q,
                              np.asarray(mesh.element_body, dtype=np.int64), ratios)
        smallest = min(smallest, ratios[1])
    # B's elements keep their floors against the wall (reached: 0.104; with the
    # self-contact off for the whole mesh while A was tangled: 0.0, flattened)
    assert smallest > 0.05
    assert not np.array_equal(w.rest_offsets[entry_body == 1], q0[entry_body == 1])  # B crept

"""World: sub-step bound, conservation, recovery, floor, manipulator, state, divergence."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from gradelastic_env.sim.mesh import build_mesh, loop_signed_area
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import (
    HalfPlane,
    Manipulator,
    Plasticity,
    SimulationDiverged,
    World,
    WorldState,
)


def ball(dim, size=None, stiffness=1000.0, **kw):
    size = size or (12 if dim == 2 else 6)
    return build_mesh(make_shape("ball", dim, size), stiffness=stiffness, **kw)


def momentum(world):
    return (world.mesh.vertex_mass[:, None] * world.velocities).sum(axis=0)


def angular_momentum(world):
    m = world.mesh.vertex_mass[:, None]
    x, p = world.positions, m * world.velocities
    if world.dim == 2:
        return np.sum(x[:, 0] * p[:, 1] - x[:, 1] * p[:, 0])
    return np.cross(x, p).sum(axis=0)


def total_energy(world):
    return world.elastic_energy() + world.kinetic_energy() + world.potential_energy()


def element_orientations(world):
    """det(Σ p qᵀ) of every element: positive when not inverted."""
    m = world.mesh
    x = world.positions
    dets = []
    for e in range(m.n_elements):
        sl = slice(m.element_offsets[e], m.element_offsets[e + 1])
        p = x[m.element_vertices[sl]]
        p = p - p.mean(axis=0)
        dets.append(np.linalg.det(p.T @ world.rest_offsets[sl]))
    return np.array(dets)


def rigid_residual(world):
    """RMS distance to the best rigid (proper) fit of the rest shape, / body size."""
    X = np.asarray(world.mesh.rest_positions)
    x = world.positions
    Xc, xc = X - X.mean(0), x - x.mean(0)
    U, _, Vt = np.linalg.svd(xc.T @ Xc)
    D = np.eye(len(U))
    D[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    return np.sqrt(np.mean(np.sum((xc - Xc @ R.T) ** 2, axis=1))) / np.ptp(X, axis=0).max()


# ----------------------------------------------------------------------------------
# settings and the sub-step bound
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(damping=-1.0), "damping"),
        (dict(volume_stiffness=-1.0), "volume_stiffness"),
        (dict(safety_factor=2.0), "safety_factor"),
        (dict(control_dt=0.0), "control_dt"),
        (dict(gravity=(0.0, 0.0, 1.0)), "gravity"),
        (dict(table_friction=float("nan")), "table_friction"),
        (dict(rotation_iterations=0), "rotation_iterations"),
        (dict(walls=[HalfPlane((0.0, 0.0, 1.0), 0.0)]), "walls[0].normal"),
        (dict(walls=[(1.0, 0.0)]), "walls[0]"),
        (dict(floor=0.0, floor_friction=-1), "floor_friction"),
        (dict(floor=float("inf")), "floor"),
        (dict(plasticity="soft"), "plasticity"),
        (dict(manipulator=Manipulator(radius=1.0, position=(0, 0, 0))), "manipulator.position"),
        (dict(parallel="yes"), "parallel"),
        (dict(self_contact=1), "self_contact"),
    ],
)
def test_invalid_settings_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]") + " must be"):
        World(ball(2), **kwargs)


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda: HalfPlane((0.0, 0.0), 0.0), "HalfPlane.normal must be a non-zero finite vector"),
        (lambda: HalfPlane((0.0, 1.0), float("nan")), "HalfPlane.offset must be a finite number"),
        (lambda: HalfPlane((0.0, 1.0), 0.0, -0.1), "HalfPlane.friction must be a finite number >= 0"),
        (lambda: Plasticity(creep=-1.0), "Plasticity.creep must be a finite number >= 0"),
        (lambda: Plasticity(cap=float("inf")), "Plasticity.cap must be a finite number >= 0"),
        (lambda: Manipulator(radius=0.0, position=(0, 0)), "Manipulator.radius must be a positive"),
        (lambda: Manipulator(radius=1.0, position=(0, "a")), "Manipulator.position must be a finite"),
        (lambda: Manipulator(1.0, (0, 0), step_fraction=0.0),
         r"Manipulator.step_fraction must be a number in \(0, 1\]"),
    ],
)
def test_settings_objects_check_themselves(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_plasticity_at_zero_creep_or_cap_keeps_the_rest_shape():
    for plasticity in (Plasticity(yield_strain=0.0, creep=0.0), Plasticity(yield_strain=0.0, cap=0.0)):
        w = World(ball(2), plasticity=plasticity, damping=1.0)
        x = w.positions.copy()
        x[:, 1] *= 0.7  # squashed far past the yield
        w.set_positions(x)
        for _ in range(5):
            w.step()
        np.testing.assert_array_equal(w.rest_offsets, w.mesh.element_rest_offsets)


def test_substeps_follow_the_stability_bound():
    soft = World(ball(2, stiffness=1e3), control_dt=0.2, safety_factor=0.5)
    stiff = World(ball(2, stiffness=1e3 * 1e4), control_dt=0.2, safety_factor=0.5)
    # the bound itself: dt·ω = 2 · safety factor without damping
    assert soft.dt_max * soft._omega == pytest.approx(1.0)
    assert stiff.dt_max == pytest.approx(soft.dt_max / 100.0)  # ω ∝ sqrt(k)
    rng = np.random.default_rng(0)
    results = {}
    for name, w in (("soft", soft), ("stiff", stiff)):
        w.set_positions(w.positions + 0.2 * rng.normal(size=w.positions.shape))
        e0 = total_energy(w)
        energies = []
        for _ in range(3):
            r = w.step()
            energies.append(total_energy(w))
        assert np.all(np.isfinite(w.positions))
        # bounded: symplectic Euler's measured energy oscillates by O(dt·ω) = O(1) at
        # the stiffest mode, but does not grow
        assert max(energies) < 1.5 * e0
        assert r.substeps >= w.substeps_for()[0]  # more when the body is fast
        results[name] = w.substeps_for()[0]
    ratio = results["stiff"] / results["soft"]
    assert 90 <= ratio <= 110, results


def test_damping_and_manipulator_tighten_the_substep():
    mesh = ball(2)
    base = World(mesh).dt_max
    assert World(mesh, damping=50.0).dt_max < base
    fast = World(mesh, manipulator=Manipulator(radius=2.0, position=(-10, 6), max_speed=1e3))
    assert fast.dt_max == pytest.approx(0.25 * 1.0 / 1e3)


# ----------------------------------------------------------------------------------
# conservation
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_momentum_conserved_and_energy_bounded_without_damping(dim):
    rng = np.random.default_rng(1)
    # the elastic model alone (with the self-contact, which keeps P and L too, in
    # tests/test_self_contact.py: its projections are inelastic, the energy falls)
    # default settings: the 3D rotations are iterated to ROTATION_TOL
    w = World(ball(dim), control_dt=0.02, self_contact=False)
    x = w.positions + 0.15 * rng.normal(size=w.positions.shape)
    v = rng.normal(size=x.shape)
    v -= v.mean(axis=0)
    v += 0.5  # drift
    w.set_positions(x, v)
    p0, L0, e0 = momentum(w), angular_momentum(w), total_energy(w)
    energies = []
    for _ in range(100):
        r = w.step()
        assert r.rotation_cap_hits == 0 == w.rotation_cap_hits
        energies.append(total_energy(w))
    # reached over these 100 steps: 4e-13 (2D) and 6e-14 (3D) relative
    np.testing.assert_allclose(momentum(w), p0, atol=1e-12 * np.abs(p0).max())
    # symplectic Euler with zero torque per element keeps L exactly in 2D (closed-form
    # angle: reached 3e-12 relative here); in 3D the rotations converged to
    # ROTATION_TOL leave a residual torque that drifts L by 9e-12 (4 fixed
    # iterations, the old default: 3e-2)
    tol = 1e-11 if dim == 2 else 1e-10
    np.testing.assert_allclose(angular_momentum(w), L0, atol=tol * np.abs(L0).max())
    # symplectic Euler's measured energy oscillates by O(dt·ω) at the stiffest modes
    # (excited by the random start) but neither grows nor decays
    assert max(energies) < 1.5 * e0
    assert min(energies) > 0.5 * e0
    assert np.mean(energies[-5:]) == pytest.approx(np.mean(energies[:5]), rel=0.2)


def test_rotation_cap_hits_are_counted_and_reported():
    rng = np.random.default_rng(3)
    mesh = ball(3)
    x = np.asarray(mesh.rest_positions) + 0.15 * rng.normal(size=(mesh.n_vertices, 3))
    v = rng.normal(size=x.shape)
    hits, substeps = {}, {}
    for cap in (1, 3, World(mesh).rotation_iterations):
        w = World(mesh, rotation_iterations=cap, self_contact=False)
        assert w.rotation_cap_hits == 0
        w.set_positions(x, v)
        r = w.step()
        assert r.rotation_cap_hits == w.rotation_cap_hits
        hits[cap], substeps[cap] = r.rotation_cap_hits, r.substeps
    # one iteration converges nothing: every element in every sub-step hits the cap
    assert hits[1] == substeps[1] * mesh.n_elements
    # Newton steps from the warm start: three converge all but a few of this start
    # (and four all of them)
    assert 0 < hits[3] < 0.1 * hits[1]
    assert hits[w.rotation_iterations] == 0  # the default cap is not hit
    w2 = World(ball(2))  # 2D: closed-form angle, nothing to count
    w2.set_positions(w2.positions + 0.1 * rng.normal(size=w2.positions.shape))
    assert w2.step().rotation_cap_hits == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_energy_decays_with_damping_but_rigid_motion_survives(dim):
    rng = np.random.default_rng(2)
    w = World(ball(dim), damping=5.0, control_dt=0.05)
    x = w.positions + 0.15 * rng.normal(size=w.positions.shape)
    c = x.mean(axis=0)
    spin = np.zeros(3)
    spin[2] = 0.2  # slow enough that the centrifugal stretch stores little energy
    v = 0.3 + np.cross(spin, np.pad(x - c, ((0, 0), (0, 3 - dim))))[:, :dim]
    w.set_positions(x, v)
    p0, L0 = momentum(w), angular_momentum(w)
    e0 = w.elastic_energy()
    prev = np.inf
    for _ in range(30):
        w.step()
        total = w.elastic_energy() + w.kinetic_energy()
        assert total <= prev * (1 + 1e-9)
        prev = total
    # what is left is mostly the centrifugal stretch of the spin and the slowest,
    # longest-wave modes (per-element damping reaches them at a rate ~ (h/L)²)
    assert w.elastic_energy() < 1e-2 * e0
    # damping is internal and spares rigid motion: momentum and spin are kept
    np.testing.assert_allclose(momentum(w), p0, atol=1e-9 * np.abs(p0).max())
    # (to round-off in 2D, 1.4e-14; in 3D the rotations are converged to 1e-10 rad:
    # 4.4e-11)
    spin_tol = 1e-13 if dim == 2 else 2e-10
    np.testing.assert_allclose(angular_momentum(w), L0, rtol=0, atol=spin_tol * np.abs(L0).max())


# ----------------------------------------------------------------------------------
# inversion and collapse
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_mirrored_body_recovers(dim):
    # (a start set inside out relaxes with one shared rotation until it is
    # untangled: tests/test_tangled.py)
    shape = ("ball", 2, 8) if dim == 2 else ("lshape", 3, 4)
    mesh = build_mesh(make_shape(*shape), stiffness=100.0)
    w = World(mesh, damping=20.0, control_dt=0.1)
    x = np.array(mesh.rest_positions)
    x[:, 0] = -x[:, 0]  # the whole body inside out
    w.set_positions(x)
    assert np.all(element_orientations(w) < 0)
    for _ in range(80):
        w.step()
    assert np.all(element_orientations(w) > 0)
    assert rigid_residual(w) < 1e-3
    assert w.elastic_energy() < 1e-6 * w._collapse_energy


@pytest.mark.parametrize("dim", [2, 3])
def test_squashed_body_recovers(dim):
    mesh = ball(dim, stiffness=100.0)
    w = World(mesh, damping=20.0, control_dt=0.1)
    x = np.array(mesh.rest_positions)
    x[:, -1] = x[:, -1].mean()  # flat
    w.set_positions(x)
    for _ in range(80):
        w.step()
    assert np.all(element_orientations(w) > 0)
    assert rigid_residual(w) < 1e-3
    if dim == 2:
        for loop in mesh.surface_loops():
            assert loop_signed_area(w.positions, loop) == pytest.approx(
                loop_signed_area(mesh.rest_positions, loop), rel=1e-3)


# ----------------------------------------------------------------------------------
# floor, walls, table, manipulator
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_dropped_body_comes_to_rest_on_the_floor(dim):
    g = np.zeros(dim)
    g[-1] = -10.0
    # per-element damping reaches the body's slow sag mode only weakly (~(h/L)²),
    # hence the strong coefficient
    w = World(ball(dim, stiffness=2e4), gravity=g, floor=-0.5, floor_friction=0.5,
              damping=300.0, control_dt=0.05)
    for _ in range(80):
        r = w.step()
        assert w.positions[:, -1].min() >= -0.5 - 1e-12  # never through the floor
    z = w.positions[:, -1]
    assert z.min() < -0.5 + 1e-6  # lying on it
    assert np.abs(w.velocities).max() < 1e-2
    assert r.kinetic_energy < 1e-4 * w.mesh.vertex_mass.sum()


def test_walls_and_table_friction():
    # slides across a table toward a wall at x = 20: stops at it, never through
    w = World(ball(2), walls=[HalfPlane((-1.0, 0.0), -14.0, friction=0.0)],
              table_friction=2.0, damping=10.0, control_dt=0.05)
    w.set_positions(w.positions, np.tile([6.0, 0.0], (w.mesh.n_vertices, 1)))
    reached = 0.0
    for _ in range(100):
        w.step()
        assert w.positions[:, 0].max() <= 14.0 + 1e-12
        reached = max(reached, w.positions[:, 0].max())
    assert reached > 14.0 - 1e-6  # it hit the wall (and bounced back a little)
    assert np.abs(w.velocities).max() < 1e-3  # table friction brought it to rest


def _points_in_polygon(points, poly):
    """Even-odd rule: which points lie inside the closed polygon (n, 2)."""
    inside = np.zeros(len(points), dtype=bool)
    a = poly
    b = np.roll(poly, -1, axis=0)
    for p_i, p in enumerate(points):
        cross = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
        t = (p[1] - a[:, 1]) / np.where(cross, b[:, 1] - a[:, 1], 1.0)
        xs = a[:, 0] + t * (b[:, 0] - a[:, 0])
        inside[p_i] = np.count_nonzero(cross & (xs > p[0])) % 2 == 1
    return inside


def _segment_distance(c, a, b):
    ab = b - a
    t = np.clip(((c - a) * ab).sum(axis=1) / (ab * ab).sum(axis=1), 0, 1)
    return np.linalg.norm(a + t[:, None] * ab - c, axis=1)


def test_circle_pushed_at_max_speed_never_ends_inside():
    mesh = ball(2, size=12, stiffness=300.0)
    radius = 1.5
    w = World(mesh, walls=[HalfPlane((-1.0, 0.0), -13.0, friction=0.3)], damping=2.0,
              manipulator=Manipulator(radius=radius, position=(-2.0, 6.0), max_speed=40.0,
                                      friction=0.3),
              control_dt=0.02)
    w.manipulator_velocity = (100.0, 0.0)  # clipped to max_speed
    assert np.linalg.norm(w.manipulator_velocity) == pytest.approx(40.0)
    edges = np.asarray(mesh.surface_edges)
    pushed = 0.0
    for _ in range(12):  # pushes the body into the wall and squeezes it
        r = w.step()
        c = w.manipulator_position
        x = w.positions
        loop = x[mesh.surface_loops()[0]]
        assert not _points_in_polygon(c[None, :], loop)[0]
        gap = _segment_distance(c, x[edges[:, 0]], x[edges[:, 1]]).min()
        assert gap > radius * (1 - 0.02)
        pushed = min(pushed, r.contact_force[0])
    assert w.manipulator_position[0] > 4.0  # it really went in...
    assert x[:, 0].mean() > 6.2  # ...pushing the body ahead of it (rest mean x: 6)
    assert pushed < 0  # the body pushes back on the circle (force along -x)


def test_contact_force_balances_weight_when_the_circle_holds_the_body():
    mesh = ball(2, size=10, stiffness=2e4, density=1.0)
    g = 9.81
    # frictionless side walls keep the ball from rolling off the circle (an unstable
    # balance otherwise); they take no vertical load, so the circle carries the weight
    walls = [HalfPlane((1.0, 0.0), 0.0, friction=0.0), HalfPlane((-1.0, 0.0), -10.0, 0.0)]
    w = World(mesh, gravity=(0.0, -g), damping=300.0, control_dt=0.05, walls=walls,
              manipulator=Manipulator(radius=3.0, position=(5.0, -3.0), max_speed=1.0,
                                      friction=1.0))
    forces = []
    for i in range(80):
        r = w.step()
        if i >= 60:
            forces.append(r.contact_force)
    f = np.mean(forces, axis=0)
    weight = mesh.vertex_mass.sum() * g
    # force on the circle = the body's weight, pointing down
    assert f[1] == pytest.approx(-weight, rel=0.02)
    assert abs(f[0]) < 0.02 * weight
    # at rest on average (a few surface vertices at the contact chatter at ~0.2/s)
    assert np.sqrt(np.mean(w.velocities**2)) < 0.05


def test_sphere_holds_the_body_in_3d():
    mesh = ball(3, size=6, stiffness=2e4)
    g = 9.81
    w = World(mesh, gravity=(0.0, 0.0, -g), damping=300.0, control_dt=0.05,
              manipulator=Manipulator(radius=2.0, position=(3.0, 3.0, -2.0), max_speed=1.0,
                                      friction=1.0))
    forces = []
    for i in range(50):
        r = w.step()
        if i >= 35:
            forces.append(r.contact_force)
    f = np.mean(forces, axis=0)
    assert f[2] == pytest.approx(-mesh.vertex_mass.sum() * g, rel=0.03)


def _press(w):
    """A press 3.5 voxels deep, a retreat, a rest."""
    w.manipulator_velocity = (10.0, 0.0)
    for _ in range(20):
        w.step()
    w.manipulator_velocity = (-10.0, 0.0)
    for _ in range(10):
        w.step()
    w.manipulator_velocity = (0.0, 0.0)
    for _ in range(50):
        w.step()


def test_plastic_body_keeps_a_dent_and_its_area():
    mesh = ball(2, size=12, stiffness=300.0)
    surroundings = dict(walls=[HalfPlane((-1.0, 0.0), -13.0, friction=0.3)],
                        manipulator=Manipulator(radius=2.0, position=(-2.5, 6.0), max_speed=10.0))
    w = World(mesh, damping=3.0, control_dt=0.02,
              plasticity=Plasticity(yield_strain=0.02, creep=30.0, cap=0.5), **surroundings)
    loop = mesh.surface_loops()[0]
    area0 = loop_signed_area(mesh.rest_positions, loop)
    _press(w)
    assert rigid_residual(w) > 0.02  # a permanent dent
    # The press squeezed the (compressible) body to ~0.82 of its area; released, it
    # breathes for seconds: its area is measured once that has died down, averaged
    # over the last 4 s. Clay keeps its volume: plastic creep keeps every element's
    # rest area, so the body at rest has its rest area (reached: 0.1-0.3%; creep
    # toward the non-affine R^T p, which kept only det sum q q^T, left it 5.6% small).
    areas = []
    for i in range(950):
        w.step()
        if i >= 750:
            areas.append(loop_signed_area(w.positions, loop))
    assert w.elastic_energy() < 2e-3 * w._collapse_energy  # at rest in the dent
    assert rigid_residual(w) > 0.02
    assert np.mean(areas) == pytest.approx(area0, rel=0.01)
    assert np.abs(np.asarray(w.rest_offsets) - mesh.element_rest_offsets).max() > 0.1
    # elastic: the same press leaves the rest shape as it was (the body rings
    # between the circle and the wall, but nothing creeps)
    e = World(mesh, damping=3.0, control_dt=0.02, **surroundings)
    _press(e)
    assert rigid_residual(e) > 0.0
    np.testing.assert_array_equal(e.rest_offsets, mesh.element_rest_offsets)


# ----------------------------------------------------------------------------------
# state, determinism, parallel, divergence
# ----------------------------------------------------------------------------------


def _busy_world(dim, **kw):
    g = np.zeros(dim)
    g[-1] = -10.0
    pos = np.full(dim, 3.0)
    pos[0] = -1.5
    return World(ball(dim), gravity=g, floor=-1.0, damping=1.0, control_dt=0.03,
                 plasticity=Plasticity(), volume_stiffness=0.3,
                 manipulator=Manipulator(radius=1.0, position=pos, max_speed=5.0), **kw)


@pytest.mark.parametrize("dim", [2, 3])
def test_state_round_trip_is_exact(dim):
    w = _busy_world(dim)
    vel = np.zeros(dim)
    vel[0] = 5.0
    w.manipulator_velocity = vel
    for _ in range(3):
        w.step()
    s = w.get_state()
    assert isinstance(s, WorldState)
    for _ in range(4):
        w.step()
    after = w.get_state()
    w.set_state(s)
    for _ in range(4):
        w.step()
    again = w.get_state()
    for name in ("positions", "velocities", "rotations", "rest_offsets",
                 "manipulator_position", "manipulator_velocity"):
        np.testing.assert_array_equal(getattr(again, name), getattr(after, name))
    assert again.time == after.time
    # copies of the whole world continue identically
    for clone in (copy.deepcopy(w), pickle.loads(pickle.dumps(w))):
        clone.step()
        w2 = copy.deepcopy(w)
        w2.step()
        np.testing.assert_array_equal(clone.positions, w2.positions)


@pytest.mark.parametrize("dim", [2, 3])
def test_serial_and_parallel_worlds_agree(dim):
    ws, wp = _busy_world(dim), _busy_world(dim, parallel=True)
    vel = np.zeros(dim)
    vel[0] = 5.0
    for w in (ws, wp):
        w.manipulator_velocity = vel
        for _ in range(5):
            w.step()
    np.testing.assert_allclose(wp.positions, ws.positions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(wp.rotations, ws.rotations, rtol=0, atol=1e-10)


def test_non_finite_state_is_detected_and_rolled_back():
    w = World(ball(2), control_dt=0.05)
    w.step()
    v = np.array(w.velocities)
    v[3] = 1e300  # overflows to inf within the step, then inf - inf = NaN
    w.set_positions(w.positions, v)
    before = w.get_state()
    with pytest.raises(SimulationDiverged, match="diverged") as info:
        w.step()
    assert "non-finite" in info.value.reason
    after = w.get_state()
    np.testing.assert_array_equal(after.positions, before.positions)
    np.testing.assert_array_equal(after.velocities, before.velocities)
    np.testing.assert_array_equal(after.rotations, before.rotations)
    assert after.time == before.time


def test_rollback_restores_rest_offsets_set_from_outside_without_plasticity():
    # Without plasticity step() does not copy the rest offsets into its backup; a
    # state set from outside must still come back exactly on a rollback.
    w = World(ball(2), control_dt=0.05)
    w.step()  # the backup exists now
    state = w.get_state()
    state.rest_offsets = state.rest_offsets * 1.1
    w.set_state(state)
    w.step()
    v = np.array(w.velocities)
    v[3] = 1e300
    w.set_positions(w.positions, v)
    before = w.get_state()
    with pytest.raises(SimulationDiverged):
        w.step()
    np.testing.assert_array_equal(w.rest_offsets, before.rest_offsets)
    np.testing.assert_array_equal(w.rest_offsets, state.rest_offsets)
    w.reset()
    w.step()
    w.set_positions(w.positions, v)
    with pytest.raises(SimulationDiverged):
        w.step()
    np.testing.assert_array_equal(w.rest_offsets, ball(2).element_rest_offsets)


def test_energy_blow_up_is_detected():
    # the bare integrator (the self-contact constraints hold the geometry together
    # and delay the blow-up by a step)
    w = World(ball(2), control_dt=0.5, self_contact=False)
    rng = np.random.default_rng(3)
    w.set_positions(w.positions + 0.01 * rng.normal(size=w.positions.shape))
    before = w.get_state()
    w.dt_max *= 3.0  # beyond the stability bound, as no setting can make it
    w._travel = np.inf  # nor would the sub-steps follow the speed of the blow-up
    with pytest.raises(SimulationDiverged):
        w.step()
    np.testing.assert_array_equal(w.positions, before.positions)


def _unit_mass(mesh):
    """The paper's Table 1 setting: plain per-element k and unit vertex masses, so the
    damping weights (from the density) no longer sum to the vertex masses."""
    import dataclasses

    plain = mesh.with_material(stiffness=1e4, stiffness_mode="per_element")
    return dataclasses.replace(plain, vertex_mass=np.ones(mesh.n_vertices))


def test_substep_bound_uses_the_actual_damping_rate():
    mesh = _unit_mass(build_mesh(make_shape("ball", 2, 64)))
    damping = 5.0
    w = World(mesh, damping=damping, control_dt=1 / 30, self_contact=False)  # bare integrator
    share = mesh.density * mesh.element_volume / np.diff(mesh.element_offsets)
    rate = np.bincount(mesh.element_vertices, weights=share[mesh.entry_element]).max()
    assert rate > 50  # coarse elements: the damping rate per vertex is ≫ damping
    gamma = damping * rate
    dt = w.dt_max / w.safety_factor
    assert (w._omega * dt) ** 2 + 2 * gamma * dt == pytest.approx(4.0)
    # with density-lumped masses the rate is exactly the damping
    assert World(ball(2), damping=damping)._damping_rate == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    x0 = w.positions + 0.05 * rng.normal(size=w.positions.shape)
    w.set_positions(x0)
    e0 = total_energy(w)
    for _ in range(30):
        w.step()
    assert total_energy(w) < e0
    # The bound that assumed a rate of `damping` made the damping itself unstable:
    # a blow-up of ~x1000 per control step, which must be caught within a few steps
    # (the limit must not ratchet up with the energy it is meant to bound).
    om = w._omega
    w.dt_max = w.safety_factor * (-damping + np.sqrt(damping**2 + 4 * om**2)) / om**2
    w._travel = np.inf  # nor would the sub-steps follow the speed of the blow-up
    w.set_positions(x0)
    with pytest.raises(SimulationDiverged, match="above the bound"):
        for _ in range(6):
            w.step()
    assert np.all(np.isfinite(w.positions)) and np.all(np.isfinite(w.velocities))


@pytest.mark.parametrize("dim", [2, 3])
def test_step_result_energies_match_the_world(dim):
    w = _busy_world(dim)
    vel = np.zeros(dim)
    vel[0] = 5.0
    w.manipulator_velocity = vel
    for _ in range(3):
        r = w.step()
        assert r.energy == w.elastic_energy()
        assert r.kinetic_energy == pytest.approx(w.kinetic_energy(), rel=1e-12)
        assert r.potential_energy == pytest.approx(w.potential_energy(), rel=1e-12, abs=1e-12)
    # a state set from outside is measured afresh
    w.set_positions(w.positions * 1.01)
    r = w.step()
    assert r.energy == w.elastic_energy()


def test_serial_and_parallel_agree_on_a_large_3d_mesh():
    mesh = build_mesh(make_shape("box", 3, 24), max_level=0, stiffness=1000.0)
    assert mesh.n_elements > 10_000
    kw = dict(gravity=(0.0, 0.0, -9.81), floor=-0.5, damping=1.0, volume_stiffness=0.3,
              plasticity=Plasticity(yield_strain=0.01), control_dt=0.01)
    rng = np.random.default_rng(4)
    x0 = np.asarray(mesh.rest_positions) + 0.05 * rng.normal(size=(mesh.n_vertices, 3))
    v0 = rng.normal(size=x0.shape)
    worlds = [World(mesh, parallel=p, **kw) for p in (False, True)]
    results = []
    for w in worlds:
        w.set_positions(x0, v0)
        results.append([w.step() for _ in range(2)])
    ws, wp = worlds
    # the same range kernels on every path: identical, not just close
    np.testing.assert_array_equal(wp.positions, ws.positions)
    np.testing.assert_array_equal(wp.velocities, ws.velocities)
    np.testing.assert_array_equal(wp.rotations, ws.rotations)
    np.testing.assert_array_equal(wp.rest_offsets, ws.rest_offsets)
    assert not np.array_equal(ws.rest_offsets, mesh.element_rest_offsets)  # plasticity ran
    for rs, rp in zip(*results):
        assert rs.energy == rp.energy and rs.substeps == rp.substeps


def _clamped_beam(dim, **kw):
    """A 12 x 3 (x 3) beam, its x = 0 face pinned (a clamp)."""
    shape = (12, 3) if dim == 2 else (12, 3, 3)
    mesh = build_mesh(np.ones(shape, dtype=bool), stiffness=2e4)
    clamp = np.flatnonzero(mesh.rest_positions[:, 0] == 0.0)
    g = [0.0] * (dim - 1) + [-1.0]
    return World(mesh, gravity=g, pinned=clamp, control_dt=0.05, **kw), clamp


@pytest.mark.parametrize("dim", [2, 3])
def test_pinned_vertices_hold_a_clamped_beam(dim):
    w, clamp = _clamped_beam(dim, table_drag=4.0)
    rest = np.array(w.positions)
    tip = np.flatnonzero(rest[:, 0] == rest[:, 0].max())
    kicked = 0.1 * np.random.default_rng(0).normal(size=rest.shape)
    w.set_positions(rest, kicked)  # pinned velocities are dropped
    assert not w.velocities[clamp].any()
    for _ in range(200):
        w.step()
    # the clamp never moves (exactly), the beam hangs from it at rest
    assert np.array_equal(w.positions[clamp], rest[clamp])
    assert not w.velocities[clamp].any()
    # reached 0.23 (2D) and 0.34 (3D); Euler-Bernoulli gives 0.35 and 0.52, which a
    # beam 3 voxels thick undercuts (tests/test_fidelity.py measures the convergence)
    sag = rest[tip, -1].mean() - w.positions[tip, -1].mean()
    assert 0.1 < sag < 1.0
    assert w.kinetic_energy() < 1e-12 * w.elastic_energy()  # reached: 6e-18
    assert w.pinned.tolist() == sorted(clamp.tolist())


def test_pinned_vertices_do_no_work():
    # Without damping the clamped beam swings for ever: pins take no energy out and
    # put none in (symplectic Euler's bounded oscillation only; reached 2.7e-4)
    w, clamp = _clamped_beam(2, self_contact=False)
    e0 = total_energy(w)
    energies = []
    for _ in range(100):
        w.step()
        energies.append(total_energy(w))
    assert max(energies) == pytest.approx(e0, rel=1e-3)
    assert min(energies) == pytest.approx(e0, rel=1e-3)


def test_pinned_vertices_stay_pinned_through_set_material():
    w, clamp = _clamped_beam(2, table_drag=4.0)
    w.set_material(density=2.0, stiffness=1e4)
    for _ in range(20):
        w.step()
    assert np.array_equal(w.positions[clamp], w.mesh.rest_positions[clamp])
    assert w.positions[:, 1].min() < w.mesh.rest_positions[:, 1].min() - 0.1  # it sags


def test_pinned_vertices_follow_set_positions_and_batches():
    from gradelastic_env.sim.batch import WorldBatch

    w, clamp = _clamped_beam(2, table_drag=4.0)
    moved = np.array(w.positions)
    moved[clamp, 1] -= 0.5  # a prescribed displacement of the clamp
    batch = WorldBatch(w, 2)
    batch.worlds[1].set_positions(moved)
    for _ in range(20):
        batch.step()
    assert np.array_equal(batch.worlds[0].positions[clamp], w.mesh.rest_positions[clamp])
    assert np.array_equal(batch.worlds[1].positions[clamp], moved[clamp])


@pytest.mark.parametrize("pinned", [[-1], [10**6], [0, 0], [0.5], "all", np.ones(3, dtype=bool),
                                    [[0, 1]]])
def test_invalid_pins_name_the_parameter(pinned):
    with pytest.raises(ValueError, match="pinned must be distinct vertex ids in"):
        World(ball(2), pinned=pinned)

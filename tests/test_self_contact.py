"""The body against itself (2D): element orientation, vertices inside their element,
surface self-contact, the manipulator against every element side."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gradelastic_env  # noqa: F401  (registers the ids)
from gradelastic_env.sim import self_contact as sc
from gradelastic_env.sim.contact import element_sides
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import Manipulator, World, WorldState


def ball(size=12, stiffness=100.0):
    return build_mesh(make_shape("ball", 2, size), stiffness=stiffness)


def fan_areas(x, mesh):
    """Area of the fan triangle (centre, x_i, x_next) of every entry."""
    out = []
    for e in range(mesh.n_elements):
        lo, hi = mesh.element_offsets[e], mesh.element_offsets[e + 1]
        q = x[mesh.element_vertices[lo:hi]]
        q = q - q.mean(axis=0)
        r = np.roll(q, -1, axis=0)
        out.append(0.5 * (q[:, 0] * r[:, 1] - q[:, 1] * r[:, 0]))
    return np.concatenate(out)


def constraint_arrays(mesh):
    pair_offsets, pair_entries = sc.opposite_entries(mesh.rest_positions, mesh.element_offsets,
                                                     mesh.element_vertices)
    q = np.array(mesh.element_rest_offsets)
    gate = sc.gate_energies(mesh.element_stiffness, mesh.element_offsets, q)
    return q, gate, pair_offsets, pair_entries


def momenta(mesh, x, v):
    m = np.asarray(mesh.vertex_mass)[:, None]
    p = (m * v).sum(axis=0)
    L = np.sum(m[:, 0] * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]))
    return p, L


def test_element_sides_hold_the_surface_once_and_interior_sides_twice():
    mesh = ball()
    sides = element_sides(mesh.element_offsets, mesh.element_vertices, mesh.surface_edges)
    assert len(sides) == len(mesh.element_vertices)
    n = len(mesh.surface_edges)
    np.testing.assert_array_equal(sides[:n], mesh.surface_edges)  # the surface first
    directed = set(map(tuple, sides))
    assert len(directed) == len(sides)  # no side twice in the same direction
    surface = set(map(tuple, np.asarray(mesh.surface_edges)))
    assert surface <= directed
    for a, b in directed - surface:  # an interior side is the reverse of another's
        assert (b, a) in directed
    for a, b in surface:
        assert (b, a) not in directed


def test_rest_shape_is_untouched():
    mesh = ball()
    q, gate, pair_offsets, pair_entries = constraint_arrays(mesh)
    assert len(pair_entries) > 0 and pair_offsets[-1] == len(pair_entries)
    assert np.all(np.diff(mesh.element_offsets)[np.diff(pair_offsets) > 0] > 4)
    x = np.array(mesh.rest_positions)
    v = np.zeros_like(x)
    args = (mesh.element_offsets, mesh.element_vertices, q)
    hot = np.full(mesh.n_elements, np.inf)  # every element checked, gate or not
    assert sc.keep_elements_unfolded(x, v, 1.0 / mesh.vertex_mass, *args, hot, gate,
                                     pair_offsets, pair_entries) == 0
    assert sc.body_is_sound(x, *args, pair_offsets, pair_entries)
    np.testing.assert_array_equal(x, mesh.rest_positions)


def test_a_vertex_pushed_through_its_element_is_put_back_keeping_momentum():
    mesh = ball()
    q, gate, pair_offsets, pair_entries = constraint_arrays(mesh)
    rng = np.random.default_rng(0)
    x = np.array(mesh.rest_positions)
    v = rng.normal(size=x.shape)
    e = int(np.argmax(np.diff(mesh.element_offsets)))  # the element with most vertices
    ring = mesh.element_vertices[mesh.element_offsets[e]:mesh.element_offsets[e + 1]]
    c = x[ring].mean(axis=0)
    x[ring[0]] = c - 0.5 * (x[ring[0]] - c)  # through the centre, beyond it
    args = (mesh.element_offsets, mesh.element_vertices, q)
    assert not sc.body_is_sound(x, *args, pair_offsets, pair_entries)
    p0, _ = momenta(mesh, x, v)
    m = np.asarray(mesh.vertex_mass)[:, None]
    com0 = (m * x).sum(axis=0)
    inv = 1.0 / np.asarray(mesh.vertex_mass)
    hot = np.full(mesh.n_elements, np.inf)
    cold = np.zeros(mesh.n_elements)  # below the gate: nothing is checked
    assert sc.keep_elements_unfolded(x.copy(), v.copy(), inv, *args, cold, gate, pair_offsets,
                                     pair_entries) == 0
    for _ in range(20):
        n = sc.keep_elements_unfolded(x, v, inv, *args, hot, gate, pair_offsets, pair_entries)
        if n == 0:
            break
    assert n == 0
    assert sc.body_is_sound(x, *args, pair_offsets, pair_entries)
    rest = fan_areas(np.asarray(mesh.rest_positions), mesh)
    now = fan_areas(x, mesh)
    free = rest <= 0.01 * rest.max()
    assert np.all(now[~free] >= sc.ORIENTATION_FLOOR * (1 - 1e-3) * rest[~free])
    p1, _ = momenta(mesh, x, v)
    np.testing.assert_allclose(p1, p0, atol=1e-12)
    np.testing.assert_allclose((m * x).sum(axis=0), com0, atol=1e-12)  # centre of mass kept


def two_blocks():
    """Two 4x4 squares side by side with a gap of 2 voxels, as one mesh."""
    vox = np.zeros((12, 6), dtype=bool)
    vox[1:5, 1:5] = True
    vox[7:11, 1:5] = True
    return build_mesh(vox, stiffness=50.0)


def test_surface_self_contact_stops_two_parts_of_a_body_and_keeps_momentum():
    mesh = two_blocks()
    assert len(np.unique(mesh.element_body)) == 2
    left = np.asarray(mesh.vertex_body) == np.asarray(mesh.vertex_body)[0]
    v = np.zeros((mesh.n_vertices, 2))
    v[left, 0] = 8.0  # the left block runs into the right one
    gap = []
    for on in (True, False):
        w = World(mesh, control_dt=0.05, self_contact=on)
        w.set_positions(mesh.rest_positions, v)
        p0 = (mesh.vertex_mass[:, None] * w.velocities).sum(axis=0)
        closest = np.inf
        for _ in range(12):
            w.step()
            x = w.positions
            closest = min(closest, x[~left, 0].min() - x[left, 0].max())
        gap.append(closest)
        p1 = (mesh.vertex_mass[:, None] * w.velocities).sum(axis=0)
        np.testing.assert_allclose(p1, p0, atol=1e-9)
    with_contact, without = gap
    assert with_contact > 0.0  # they meet and stop...
    assert without < -2.0 * mesh.voxel_size  # ...where they would pass through each other


def test_mirrored_start_is_tangled_until_it_has_recovered():
    mesh = ball(8)
    w = World(mesh, damping=20.0, control_dt=0.1)
    x = np.array(mesh.rest_positions)
    x[:, 0] = -x[:, 0]
    w.set_positions(x)
    assert w.get_state().tangled
    for _ in range(80):
        w.step()
    assert not w.get_state().tangled
    w.set_positions(mesh.rest_positions)
    assert not w.get_state().tangled


def test_state_round_trip_keeps_the_tangled_flag():
    mesh = ball(8)
    w = World(mesh, damping=20.0, control_dt=0.05)
    x = np.array(mesh.rest_positions)
    x[:, 0] = -x[:, 0]
    w.set_positions(x)
    w.step()
    state = w.get_state()
    assert state.tangled
    a = [w.step().energy for _ in range(5)]
    w.set_state(state)
    b = [w.step().energy for _ in range(5)]
    assert a == b


def test_self_contact_settings():
    assert World(ball()).self_contact is True
    assert World(build_mesh(make_shape("ball", 3, 4))).self_contact is True  # 3D too
    assert World(build_mesh(make_shape("ball", 3, 4)), self_contact=False).self_contact is False
    with pytest.raises(ValueError, match="self_contact must be True, False or None"):
        World(ball(), self_contact="yes")
    assert WorldState.__dataclass_fields__["tangled"].default is False


def _inside_any_element(x, mesh, point):
    for e in range(mesh.n_elements):
        p = x[mesh.element_vertices[mesh.element_offsets[e]:mesh.element_offsets[e + 1]]]
        a, b = p, np.roll(p, -1, axis=0)
        crosses = (a[:, 1] > point[1]) != (b[:, 1] > point[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = a[:, 0] + (point[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        if np.count_nonzero(crosses & (xs > point[0])) % 2:
            return True
    return False


@pytest.mark.parametrize("on", [True, False])
def test_a_circle_at_50_body_lengths_per_second_stays_out_of_the_body(on):
    # Push-v0 with the circle 50x faster than the soft body's shear waves, random
    # actions against the arena walls: without the body's contact with itself its
    # elements are pressed inside out and the circle ends up inside them
    env = gym.make("GradElastic/Push-v0", manipulator_speed=20.0)
    world = env.unwrapped.world
    world.self_contact = on
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    inside = 0
    for _ in range(300):
        env.step(rng.uniform(-1.0, 1.0, 2).astype(np.float32))
        inside += _inside_any_element(world.positions, world.mesh, world.manipulator_position)
    env.close()
    assert (inside == 0) if on else (inside > 0)


def test_manipulator_uses_every_element_side_in_2d():
    mesh = ball()
    w = World(mesh, manipulator=Manipulator(radius=1.0, position=(-3.0, 6.0)))
    assert len(w._surface) == len(mesh.element_vertices)


def test_a_candidate_list_that_overflows_is_redone_with_room():
    # a crumpled start puts far more pairs within the margin than the list's first
    # size: the step is redone with a larger list, so the result is the same as
    # with room from the start (no pair goes unchecked, no dependence on history)
    mesh = ball(12, stiffness=4.0)
    X = np.asarray(mesh.rest_positions)
    squeezed = X.mean(axis=0) + 0.15 * (X - X.mean(axis=0))
    results = []
    for room in (4, 10_000):
        w = World(mesh, damping=8.0, control_dt=0.01)
        w._sc_cand = np.zeros((room, 2), dtype=np.int64)
        w.set_positions(squeezed)
        w._sc_status[3] = 0  # as if not tangled: the self-contact acts at once
        w.step()
        assert len(w._sc_cand) >= w._sc_status[1] > 4
        results.append(np.array(w.positions))
    np.testing.assert_array_equal(results[0], results[1])


# ----------------------------------------------------------------------------------
# momentum and angular momentum (the projections move positions: the spin that goes
# with each must give back the angular momentum Σ m Δx × v the move took)
# ----------------------------------------------------------------------------------


def momentum_scales(mesh, x, v):
    """Σ m|v| and Σ m |x - c| |v| about the centre of mass: what the round-off of P and
    L is relative to (a pure spin has P = 0)."""
    m = np.asarray(mesh.vertex_mass)
    c = (m[:, None] * x).sum(axis=0) / m.sum()
    speed = np.linalg.norm(v, axis=1)
    return np.sum(m * speed), np.sum(m * np.linalg.norm(x - c, axis=1) * speed)


def test_element_floors_keep_angular_momentum():
    mesh = ball()
    q, gate, pair_offsets, pair_entries = constraint_arrays(mesh)
    rng = np.random.default_rng(3)
    x = np.array(mesh.rest_positions)
    x += 0.05 * rng.normal(size=x.shape)
    v = rng.normal(size=x.shape)
    # one vertex of the biggest element through its centre (opposite-side and fan
    # triangles), and a small element squashed flat (fan triangles)
    for e in (int(np.argmax(np.diff(mesh.element_offsets))),
              int(np.argmin(np.diff(mesh.element_offsets)))):
        ring = mesh.element_vertices[mesh.element_offsets[e]:mesh.element_offsets[e + 1]]
        c = x[ring].mean(axis=0)
        x[ring[0]] = c - 0.5 * (x[ring[0]] - c)
    args = (mesh.element_offsets, mesh.element_vertices, q)
    inv = 1.0 / np.asarray(mesh.vertex_mass)
    hot = np.full(mesh.n_elements, np.inf)
    sp, sl = momentum_scales(mesh, x, v)
    p0, L0 = momenta(mesh, x, v)
    projected = 0
    for _ in range(20):
        n = sc.keep_elements_unfolded(x, v, inv, *args, hot, gate, pair_offsets, pair_entries)
        projected += n
        if n == 0:
            break
    assert n == 0 and projected >= 2
    assert sc.body_is_sound(x, *args, pair_offsets, pair_entries)
    p1, L1 = momenta(mesh, x, v)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-15 * sp)
    assert abs(L1 - L0) < 1e-15 * sl  # round-off ~1e-16 (1e-4 without the spin)


def test_surface_contact_keeps_angular_momentum():
    mesh = two_blocks()
    left = np.asarray(mesh.vertex_body) == np.asarray(mesh.vertex_body)[0]
    rng = np.random.default_rng(4)
    x = np.array(mesh.rest_positions)
    x[left, 0] += 1.85  # the blocks' facing sides 0.15 voxels apart: in contact
    x[left, 1] += 0.4  # ...and offset, so edges and vertices meet at all t
    v = rng.normal(size=x.shape)
    n_s = len(mesh.surface_vertices)
    order = np.repeat(np.arange(n_s, dtype=np.int64)[:, None], 2, axis=1)
    keys, reference = np.zeros((n_s, 2)), np.zeros((n_s, 2))
    candidates = np.zeros((4 * n_s + 16, 2), dtype=np.int64)
    edges = np.asarray(mesh.surface_edges, dtype=np.int64)
    count, complete = sc.list_candidates(x, np.asarray(mesh.rest_positions), edges,
                                         np.asarray(mesh.surface_vertices, dtype=np.int64),
                                         order, keys, reference, 1.0, 0.5, candidates)
    assert complete
    inv = 1.0 / np.asarray(mesh.vertex_mass)
    sp, sl = momentum_scales(mesh, x, v)
    p0, L0 = momenta(mesh, x, v)
    contacts = sc.resolve_self_contact(x, v, inv, edges, candidates, count, 0.3)
    assert contacts >= 4
    p1, L1 = momenta(mesh, x, v)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-15 * sp)
    assert abs(L1 - L0) < 1e-15 * sl  # round-off ~1e-16 (1e-3 without the spin)


def spinning_squashed_ball(squash, stiffness):
    """A 16-voxel ball squashed to ``squash`` of its height, spinning at 0.5 rad/s and
    drifting."""
    mesh = build_mesh(make_shape("ball", 2, 16), stiffness=stiffness)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    x = c + (X - c) * np.array([1.0, squash])
    v = 0.5 * np.stack([c[1] - x[:, 1], x[:, 0] - c[0]], axis=1) + np.array([0.3, -0.2])
    return mesh, x, v


def colliding_blocks():
    """The two blocks, the left one spinning into the right one off-centre: they meet
    corner first and slide along each other."""
    vox = np.zeros((12, 8), dtype=bool)
    vox[1:5, 1:5] = True
    vox[7:11, 3:7] = True
    mesh = build_mesh(vox, stiffness=50.0)
    x = np.array(mesh.rest_positions)
    left = np.asarray(mesh.vertex_body) == np.asarray(mesh.vertex_body)[0]
    c = x[left].mean(axis=0)
    v = np.zeros_like(x)
    v[left] = (8.0, 1.0)
    v[left] += 2.0 * np.stack([c[1] - x[left, 1], x[left, 0] - c[0]], axis=1)
    return mesh, x, v


@pytest.mark.parametrize("case", [
    # the spinning ball squashed by 25% (stiff enough that its rebound
    # overshoots into the floors), flattened to 15% (fan, opposite-side and surface
    # contact all act from the first step), soft and flattened, and a collision
    ("squashed", 0.75, 1000.0), ("flattened", 0.15, 1000.0), ("soft", 0.15, 1.0),
    ("collision", None, None),
], ids=lambda case: case[0])
def test_a_free_body_keeps_momentum_and_angular_momentum_with_self_contact(case):
    name, squash, stiffness = case
    mesh, x, v = colliding_blocks() if squash is None else spinning_squashed_ball(squash,
                                                                                 stiffness)
    m = np.asarray(mesh.vertex_mass)
    about = (m[:, None] * x).sum(axis=0) / m.sum()  # L about a fixed point: the start's centre
    sp, _ = momentum_scales(mesh, x, v)
    runs = {}
    for on in (True, False):
        w = World(mesh, self_contact=on)  # default settings: no damping, no surroundings
        assert w.self_contact is on
        w.set_positions(x, v)
        assert not w.tangled  # a tangled start would switch the self-contact off
        p0, L0 = momenta(mesh, w.positions - about, w.velocities)
        for _ in range(100):
            w.step()
        p1, L1 = momenta(mesh, w.positions - about, w.velocities)
        # round-off: ~1e-13 and ~1e-14 (without the spin, L changed by 1e-6 to 3e-2)
        np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * sp)
        assert abs(L1 - L0) < 1e-13 * abs(L0), (on, (L1 - L0) / L0)
        runs[on] = np.array(w.positions)
    # the self-contact did act (else the test would say nothing)
    assert np.abs(runs[True] - runs[False]).max() > 1e-3 * mesh.voxel_size

"""WorldBatch: N copies stepped by one kernel call evolve bit for bit as N single
worlds, through the common path and every rare one (a fast body's re-planned step,
a divergence, a tangled copy's relaxation), and an inactive copy is left alone."""

import numpy as np
import pytest

from gradelastic_env.sim.batch import WorldBatch
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.threads import threads_set_to
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import HalfPlane, Manipulator, Plasticity, World


def _world(plastic=False, dim=2):
    mesh = build_mesh(make_shape("ball", dim, 12), voxel_size=0.025, stiffness=4.0)
    walls = [HalfPlane((1.0,) + (0.0,) * (dim - 1), -0.5, 0.3)]
    return World(mesh, walls=walls, table_friction=1.0, damping=2.0,
                 manipulator=Manipulator(radius=0.06, position=(0.3,) + (0.0,) * (dim - 1),
                                         max_speed=0.5),
                 plasticity=Plasticity(0.01, 20.0, 0.8) if plastic else None,
                 control_dt=0.05)


def _pair(n, **kwargs):
    """A batch of ``n`` copies and ``n`` single worlds, all with the same settings."""
    batch = WorldBatch(_world(**kwargs), n)
    singles = [_world(**kwargs) for _ in range(n)]
    return batch, singles


def _same(batch, singles):
    for c, w in enumerate(singles):
        b = batch.worlds[c]
        assert np.array_equal(b.positions, w.positions), c
        assert np.array_equal(b.velocities, w.velocities), c
        assert np.array_equal(b.rotations, w.rotations), c
        assert np.array_equal(b.rest_offsets, w.rest_offsets), c
        assert np.array_equal(b.manipulator_position, w.manipulator_position), c
        assert b.time == w.time and b.tangled == w.tangled, c


def _drive(batch, singles, rng, steps):
    for _ in range(steps):
        for c, w in enumerate(singles):
            vel = rng.uniform(-0.6, 0.6, size=w.dim)  # past max_speed at times: capped
            w.manipulator_velocity = vel
            batch.worlds[c].manipulator_velocity = vel
        result = batch.step()
        for c, w in enumerate(singles):
            r = w.step()
            assert result.substeps[c] == r.substeps
            assert np.array_equal(result.contact_force[c], r.contact_force)
            assert result.energy[c] == r.energy
            assert not result.diverged[c]
        _same(batch, singles)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("plastic", [False, True])
def test_copies_evolve_as_single_worlds(plastic, threads):
    """On one thread (the serial kernel) and on two (copies dealt out in turn)."""
    with threads_set_to(threads):
        _copies_evolve_as_single_worlds(plastic)


def _copies_evolve_as_single_worlds(plastic):
    batch, singles = _pair(3, plastic=plastic)
    rng = np.random.default_rng(1)
    for c, w in enumerate(singles):  # each copy its own start
        x = w.mesh.rest_positions + rng.uniform(-0.1, 0.1, size=w.dim)
        w.set_positions(x)
        batch.worlds[c].set_positions(x)
    _drive(batch, singles, rng, 40)


def test_copies_evolve_as_single_worlds_3d():
    batch, singles = _pair(2, dim=3)
    _drive(batch, singles, np.random.default_rng(2), 10)


def test_a_copy_that_outruns_its_plan_is_redone_as_a_single_world_is(monkeypatch):
    """A copy released at rest from a 50% squeeze gets faster during the step than the
    plan from its start allows (the travel bound): it alone is restored and stepped
    by its own World.step, which redoes it with more sub-steps."""
    batch, singles = _pair(3)
    for w in (singles[1], batch.worlds[1]):
        x = w.mesh.rest_positions.copy()
        x[:, 0] *= 0.5
        w.set_positions(x)
    alone = []
    step = World.step
    monkeypatch.setattr(World, "step", lambda self, *a: alone.append(self) or step(self, *a))
    result = batch.step()
    assert alone == [batch.worlds[1]]
    monkeypatch.undo()
    for c, w in enumerate(singles):
        assert result.substeps[c] == w.step().substeps
    assert result.substeps[1] > result.substeps[0]
    _same(batch, singles)


def test_a_diverging_copy_is_rolled_back_alone():
    batch, singles = _pair(3)
    before = batch.worlds[1].get_state()
    for w in (singles[1], batch.worlds[1]):
        w.energy_blowup = 1e-12  # any step "blows up"
    result = batch.step()
    assert result.diverged.tolist() == [False, True, False]
    assert "above the bound" in result.reasons[1]
    assert np.array_equal(batch.worlds[1].positions, before.positions)
    assert batch.worlds[1].time == before.time
    for c, w in enumerate(singles):
        if c == 1:
            with pytest.raises(Exception, match="diverged"):
                w.step()
        else:
            w.step()
    _same(batch, singles)


def test_a_tangled_copy_relaxes_as_a_single_world():
    batch, singles = _pair(2)
    for w in (singles[0], batch.worlds[0]):
        x = w.mesh.rest_positions.copy()
        x[:, 1] *= 0.05  # squashed flat: elements collapse, the body is tangled
        w.set_positions(x)
        assert w.tangled
    assert not batch.worlds[1].tangled
    for _ in range(15):
        batch.step()
        for w in singles:
            w.step()
        _same(batch, singles)


def test_inactive_copies_are_left_as_they_are():
    batch, _ = _pair(3)
    batch.worlds[0].manipulator_velocity = (-0.5, 0.0)
    batch.worlds[2].set_positions(batch.worlds[2].positions, np.full_like(batch.positions[2], 0.1))
    before = [w.get_state() for w in batch.worlds]
    result = batch.step(active=np.array([True, False, True]))
    assert result.substeps[1] == 0 and result.substeps[0] > 0
    after = batch.worlds[1].get_state()
    assert np.array_equal(after.positions, before[1].positions) and after.time == before[1].time
    assert batch.worlds[2].time > 0.0


def test_stacked_views_are_the_copies_arrays():
    batch, _ = _pair(2)
    assert batch.positions.shape == (2, batch.template.mesh.n_vertices, 2)
    assert np.shares_memory(batch.positions, batch.worlds[1].positions)
    with pytest.raises(ValueError):
        batch.positions[0, 0, 0] = 1.0  # read-only: set through worlds[c]
    with pytest.raises(ValueError, match="n must be"):
        WorldBatch(batch.template, 0)
    with pytest.raises(ValueError, match="control_dt=.* needs .* sub-steps"):
        batch.step(1e4)


def test_a_copy_whose_candidate_list_overflows_grows_every_copys_row():
    """Self-contact candidates past the list's room: the copy is stepped again alone
    by its World (which doubles its list), and the batch's rows grow to match, each
    copy keeping its list. Lists start at 8 rows here (36 candidates are seen)."""
    batch, singles = _pair(2)
    small = np.zeros((2, 8, 2), dtype=np.int64)
    batch._stacks["sc_cand"] = small  # the batch's rows, as a smaller default would make them
    batch._backup["sc_cand"] = small.copy()
    for c, w in enumerate(batch.worlds):
        w._sc_cand = small[c]
    batch._bundles()
    for w in singles:
        w._sc_cand = np.zeros((8, 2), dtype=np.int64)
    for w in (singles[1], batch.worlds[1]):
        x = w.mesh.rest_positions.copy()
        x[:, 0] *= 0.5
        w.set_positions(x)
    for _ in range(3):
        batch.step()
        for w in singles:
            w.step()
        _same(batch, singles)
    assert batch._stacks["sc_cand"].shape[1] > 8
    assert all(np.shares_memory(w._sc_cand, batch._stacks["sc_cand"]) for w in batch.worlds)


# --- per-copy materials, friction and manipulator radius (issue 15) --------------------

_VARIANTS = [  # (set_material kwargs, set_contact kwargs) per copy
    ({}, {}),
    ({"density": 1.7, "stiffness": 9.0, "volume_stiffness": 0.4},
     {"table_friction": 0.3, "manipulator_radius": 0.04, "manipulator_friction": 0.8}),
    ({"stiffness": 2.5}, {"manipulator_radius": 0.09}),
]


def _vary(world, material, contact):
    world.set_material(**material)
    world.set_contact(**contact)


@pytest.mark.parametrize("threads", [1, 2])
def test_copies_with_their_own_material_evolve_as_single_worlds(threads):
    """Each copy its own density, stiffness, volume term, table friction and
    manipulator radius and friction: one kernel call, each copy's bits its single
    world's (on one thread and on two)."""
    with threads_set_to(threads):
        batch, singles = _pair(3)
        for c, (material, contact) in enumerate(_VARIANTS):
            _vary(batch.worlds[c], material, contact)
            _vary(singles[c], material, contact)
        assert len({w.dt_max for w in singles}) == 3  # the copies do differ
        rng = np.random.default_rng(4)
        for c, w in enumerate(singles):
            x = w.mesh.rest_positions + rng.uniform(-0.05, 0.05, size=w.dim)
            w.set_positions(x)
            batch.worlds[c].set_positions(x)
        _drive(batch, singles, rng, 30)


def test_copies_with_their_own_floor_friction_evolve_as_single_worlds_3d():
    def world():
        mesh = build_mesh(make_shape("ball", 3, 6), voxel_size=0.05, stiffness=20.0)
        return World(mesh, gravity=(0.0, 0.0, -9.81), floor=0.0, damping=1.0,
                     manipulator=Manipulator(radius=0.06, position=(0.25, 0.15, 0.15),
                                             max_speed=0.5), control_dt=0.02)

    batch = WorldBatch(world(), 2)
    singles = [world(), world()]
    for w in (batch.worlds[1], singles[1]):
        w.set_contact(floor_friction=0.05, manipulator_radius=0.08)
        w.set_material(density=2.0, volume_stiffness=0.2)
    _drive(batch, singles, np.random.default_rng(5), 12)
    assert not np.array_equal(batch.worlds[0].positions, batch.worlds[1].positions)


def test_a_set_material_is_the_world_built_with_it():
    """set_material re-lumps as the mesh would: the trajectory of a world given the
    material afterwards is bit for bit that of a world built on it."""
    base = _world()
    mesh = base.mesh.with_material(density=2.0, stiffness=12.0)
    built = World(mesh, walls=[HalfPlane((1.0, 0.0), -0.5, 0.3)], table_friction=0.4,
                  damping=2.0, volume_stiffness=0.3,
                  manipulator=Manipulator(radius=0.05, position=(0.3, 0.0), max_speed=0.5,
                                          friction=0.1), control_dt=0.05)
    base.set_material(density=2.0, stiffness=12.0, volume_stiffness=0.3)
    base.set_contact(table_friction=0.4, manipulator_radius=0.05, manipulator_friction=0.1)
    assert base.dt_max == built.dt_max and base.collapse_energy == built.collapse_energy
    assert base.substeps_for() == built.substeps_for()
    for w in (base, built):
        w.manipulator_velocity = (-0.5, 0.0)
    for _ in range(20):
        a, b = base.step(), built.step()
        assert a.substeps == b.substeps and a.energy == b.energy
        assert np.array_equal(a.contact_force, b.contact_force)
    assert np.array_equal(base.positions, built.positions)
    assert base.mesh.density == 2.0 and base.mesh.stiffness == 12.0


def test_set_material_and_set_contact_refuse_and_change_nothing():
    w = _world()
    w.set_positions(w.mesh.rest_positions + 0.01)
    before, dt_max = w.get_state(), w.dt_max
    k = w._k.copy()
    with pytest.raises(ValueError, match=r"sub-steps, above max_substeps=10000; the sub-step "
                                         r"is set by the stiffest element"):
        w.set_material(stiffness=1e12)
    with pytest.raises(ValueError, match="density must be a positive finite number"):
        w.set_material(density=-1.0)
    with pytest.raises(ValueError, match="volume_stiffness must be a finite number >= 0"):
        w.set_material(volume_stiffness=float("nan"))
    with pytest.raises(ValueError, match="manipulator_radius must be a positive finite number"):
        w.set_contact(manipulator_radius=0.0)
    with pytest.raises(ValueError, match="manipulator_friction must be a finite number >= 0"):
        w.set_contact(manipulator_friction=-1.0)
    with pytest.raises(ValueError, match=r"floor_friction must be None \(this world has no "
                                         r"floor\)"):
        w.set_contact(floor_friction=0.5)
    with pytest.raises(ValueError, match="table_friction must be a finite number >= 0"):
        w.set_contact(table_friction=-0.5)
    with pytest.raises(ValueError, match=r"manipulator_radius must be None \(this world has "
                                         r"no manipulator\)"):
        World(w.mesh).set_contact(manipulator_radius=0.1)
    assert w.dt_max == dt_max and np.array_equal(w._k, k)
    assert w.manipulator.radius == 0.06 and w.table_friction == 1.0
    assert np.array_equal(w.get_state().positions, before.positions)


def test_a_stiffer_material_takes_more_substeps():
    w = _world()
    n = w.substeps_for()[0]
    planned = w.substeps_with(stiffness=400.0)
    assert w.substeps_for()[0] == n  # nothing set
    w.set_material(stiffness=400.0)  # 100x stiffer: 10x the frequency
    assert w.substeps_for()[0] == planned >= 8 * n
    w.set_material(stiffness=4.0)
    assert w.substeps_for()[0] == n
    w.set_contact(manipulator_radius=0.01)  # the no-tunnelling bound: min(radius, voxel)
    assert w.substeps_for()[0] > n

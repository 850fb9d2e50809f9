"""WorldBatch: N copies stepped by one kernel call evolve bit for bit as N single
worlds, through the common path and every rare one (a fast body's re-planned step,
a divergence, a tangled copy's relaxation), and an inactive copy is left alone."""

import numba
import numpy as np
import pytest

from gradelastic_env.sim.batch import WorldBatch
from gradelastic_env.sim.mesh import build_mesh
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
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        _copies_evolve_as_single_worlds(plastic)
    finally:
        numba.set_num_threads(previous)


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

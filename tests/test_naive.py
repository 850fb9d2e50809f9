"""The naive fixed-grid kernel of ``bench perf`` does the project kernel's work: on the
same full-resolution box it follows the World (no damping, gravity or contact) to
round-off."""

from __future__ import annotations

import numpy as np
import pytest

from gradelastic_env.bench.naive import NaiveBox
from gradelastic_env.bench.perf import paper_mesh
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.world import ROTATION_ITERATIONS, ROTATION_TOL, World


@pytest.mark.parametrize("dim, shape, paper", [(2, (7, 5), False), (2, (6, 6), True),
                                               (3, (4, 3, 2), False), (3, (3, 3, 3), True)])
def test_naive_box_follows_the_world(dim, shape, paper):
    grid = np.ones(shape, dtype=bool)
    mesh = build_mesh(grid, max_level=0, voxel_size=0.1, stiffness=50.0)
    if paper:  # the Table 1 setting of bench perf: k = 10000, unit masses
        mesh = paper_mesh(mesh)
    world = World(mesh, self_contact=False)
    rng = np.random.default_rng(dim)
    x = np.asarray(mesh.rest_positions) + 0.1 * mesh.voxel_size * rng.standard_normal(
        (mesh.n_vertices, dim))
    vel = 0.05 * rng.standard_normal(x.shape)
    world.set_positions(x, vel)
    naive = NaiveBox(shape, mesh.voxel_size, float(mesh.element_stiffness[0]), mesh.vertex_mass,
                     ROTATION_ITERATIONS, ROTATION_TOL)
    assert np.array_equal(naive.x, mesh.rest_positions)  # the same vertex numbering
    np.testing.assert_allclose(mesh.element_stiffness, mesh.element_stiffness[0], rtol=1e-14)
    naive.x[:] = x
    naive.v[:] = vel
    total = 0
    for _ in range(10):
        result = world.step()
        naive.steps(result.substeps, result.dt)
        total += result.substeps
    assert total >= 10
    scale = mesh.voxel_size
    moved = np.abs(world.positions - x).max()
    assert moved > 0.05 * scale  # the body did move and deform
    assert np.abs(world.positions - naive.x).max() < 2e-12 * scale  # reached: 1e-13 - 3e-13
    assert (np.abs(world.velocities - naive.v).max()  # reached: 3e-14 - 7e-14
            < 1e-12 * np.abs(world.velocities).max())


def test_naive_box_refuses_a_wrong_mass_array():
    with pytest.raises(ValueError, match="mass"):
        NaiveBox((2, 2), 1.0, 1.0, np.ones(5))

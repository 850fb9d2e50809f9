"""Error against run time (issue 6): baselines' kernels against NumPy references, the
material match, and small versions of the standard scenes asserting the physics claims."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gradelastic_env.bench import accuracy as A
from gradelastic_env.bench.baselines import (
    LinearFEMWorld,
    MassSpringWorld,
    fem_forces,
    hex_stiffness,
    lattice_springs,
    shear_modulus,
    spring_forces,
    voxel_cells,
)
from gradelastic_env.sim.base import WorldBase
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import HalfPlane, World


def box(dim, size, stiffness=2.0, **kw):
    return build_mesh(make_shape("box", dim, size), max_level=0, voxel_size=1.0 / size,
                      stiffness=stiffness, **kw)


# --- kernels against plain NumPy ----------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_spring_forces_match_numpy(dim):
    mesh = box(dim, 3)
    X = np.asarray(mesh.rest_positions)
    cells = voxel_cells(mesh)
    springs, length, k = lattice_springs(cells, X, shear_modulus(mesh), mesh.voxel_size, dim)
    rng = np.random.default_rng(0)
    x = X + 0.05 * rng.standard_normal(X.shape)
    f = np.zeros_like(x)
    energy = spring_forces(x, springs, length, k, f)
    d = x[springs[:, 1]] - x[springs[:, 0]]
    ln = np.linalg.norm(d, axis=1)
    fs = (k * (ln - length) / ln)[:, None] * d
    ref = np.zeros_like(x)
    np.add.at(ref, springs[:, 0], fs)
    np.add.at(ref, springs[:, 1], -fs)
    assert np.allclose(f, ref)
    assert energy == pytest.approx(0.5 * np.sum(k * (ln - length) ** 2))
    assert np.allclose(f.sum(axis=0), 0.0, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_fem_forces_match_assembled_matrix(dim):
    mesh = box(dim, 3)
    X = np.asarray(mesh.rest_positions)
    cells = voxel_cells(mesh)
    ke = hex_stiffness(dim, mesh.voxel_size, shear_modulus(mesh))
    assert np.allclose(ke, ke.T)
    n = len(X) * dim
    K = np.zeros((n, n))
    idx = (cells[:, :, None] * dim + np.arange(dim)).reshape(len(cells), -1)
    for row in idx:
        K[np.ix_(row, row)] += ke
    rng = np.random.default_rng(1)
    x = X + 0.05 * rng.standard_normal(X.shape)
    f = np.zeros_like(x)
    energy = fem_forces(x, X, cells, ke, f)
    u = (x - X).ravel()
    assert np.allclose(f.ravel(), -K @ u)
    assert energy == pytest.approx(0.5 * u @ K @ u)
    # rigid translations are force-free; the 3 (6) rigid modes are the null space
    assert np.allclose(K @ np.tile(np.eye(dim)[0], len(X)), 0.0, atol=1e-12)
    assert np.sum(np.linalg.eigvalsh(K) < 1e-9 * np.abs(K).max()) == (3 if dim == 2 else 6)


def test_voxel_cells_are_in_slot_order():
    mesh = box(3, 2)
    cells = voxel_cells(mesh)
    lat = np.asarray(mesh.lattice_points)[cells]
    off = lat - lat[:, :1]
    expect = np.array([[(s >> k) & 1 for k in range(3)] for s in range(8)])
    assert np.array_equal(off, np.broadcast_to(expect, off.shape))


@pytest.mark.parametrize("dim", [2, 3])
def test_baselines_match_the_material_at_small_strain(dim):
    """Uniaxial stretch and pure shear store the elastic-element model's energy;
    the lattice's Cauchy relation shows in a biaxial stretch only."""
    mesh = box(dim, 4)
    X = np.asarray(mesh.rest_positions)
    worlds = [World(mesh), MassSpringWorld(mesh), LinearFEMWorld(mesh)]
    uni = np.eye(dim)
    uni[0, 0] += 1e-3
    shear = np.eye(dim)
    shear[0, 1] = shear[1, 0] = 1e-3
    bi = np.eye(dim) * (1 + 1e-3)
    for F in (uni, shear):
        e = []
        for w in worlds:
            w.set_positions(X @ F.T)
            e.append(w.elastic_energy())
        assert e[1] == pytest.approx(e[0], rel=2e-2)
        assert e[2] == pytest.approx(e[0], rel=1e-6)
    e = []
    for w in worlds:
        w.set_positions(X @ bi.T)
        e.append(w.elastic_energy())
    assert e[2] == pytest.approx(e[0], rel=1e-6)
    assert e[1] > 1.3 * e[0]  # λ_eff = μ instead of 0


def test_baselines_stay_put_and_move_rigidly():
    mesh = box(2, 6)
    for cls in (MassSpringWorld, LinearFEMWorld):
        w = cls(mesh)
        v = np.tile([0.3, -0.2], (mesh.n_vertices, 1))
        w.set_positions(mesh.rest_positions, v)
        for _ in range(5):
            r = w.step(1 / 30)
        assert r.energy == pytest.approx(0.0, abs=1e-12)
        assert np.allclose(w.positions, np.asarray(mesh.rest_positions) + v * 5 / 30)


@pytest.mark.parametrize("cls", [MassSpringWorld, LinearFEMWorld])
@pytest.mark.parametrize(
    "kwargs,message",
    [
        (dict(walls=[HalfPlane((0.0, 0.0, 1.0), 0.0)]), r"walls\[0\].normal must be"),
        (dict(walls=[(0.0, 1.0)]), r"walls\[0\] must be a HalfPlane"),
        (dict(damping=-1.0), "damping must be a finite number >= 0"),
        (dict(gravity=(0.0, float("nan"))), "gravity must be a finite vector of length 2"),
        (dict(floor=0.0, floor_friction=float("nan")), "floor_friction must be"),
        (dict(control_dt=0.0), "control_dt must be a positive finite number"),
    ],
)
def test_baselines_check_their_settings_as_the_world_does(cls, kwargs, message):
    """The baselines share the world's surroundings (a zero or mis-sized wall normal
    used to become NaN in them without an error)."""
    with pytest.raises(ValueError, match=message):
        cls(box(2, 4), **kwargs)
    with pytest.raises(ValueError, match=message):
        World(box(2, 4), **kwargs)


def test_baselines_share_the_worlds_accessors():
    for name in ("positions", "velocities", "manipulator_position", "manipulator_velocity",
                 "kinetic_energy", "potential_energy", "substeps_for", "energy_limit",
                 "set_positions"):
        assert getattr(MassSpringWorld, name) is getattr(WorldBase, name), name
        assert getattr(World, name) is getattr(WorldBase, name) or name == "set_positions", name


# --- the physics claims ----------------------------------------------------------------


def test_mass_spring_loses_restoring_force_under_compression():
    """Squashing a block to 40% of its height: the elastic elements push back
    linearly (R = I, goal = rest shape), the spring lattice much less, because its
    diagonals turn sideways; squashed flat, they push back not at all vertically."""
    mesh = box(2, 8, stiffness=1.0)
    X = np.asarray(mesh.rest_positions)
    top = np.flatnonzero(np.isclose(X[:, 1], X[:, 1].max()))

    def top_force(world, squash):
        x = X.copy()
        x[:, 1] *= squash
        world.set_positions(x)
        if isinstance(world, World):
            world.step(1e-9)  # forces are not exposed: measure the velocity kick instead
            return float(np.sum(np.asarray(mesh.vertex_mass)[top] * world.velocities[top, 1])) / 1e-9
        world.step(1e-9)
        return float(np.sum(world._mass[top] * world.velocities[top, 1])) / 1e-9

    ratios = []
    for squash in (0.98, 0.4, 0.05):
        ee = top_force(World(mesh), squash)
        ms = top_force(MassSpringWorld(mesh), squash)
        ratios.append(ms / ee)
    assert ratios[0] == pytest.approx(1.0, rel=0.15)  # matched at small strain
    assert ratios[1] < 0.8 * ratios[0]
    assert ratios[2] < 0.6 * ratios[0]


def test_linear_fem_grows_under_rotation():
    """A body turned by 90° and released at rest: no force in the elastic-element
    model, while linear FEM reads the rotation as strain and blows up in area."""
    mesh = build_mesh(make_shape("ball", 2, 12), max_level=0, voxel_size=1 / 12, stiffness=1.0)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    x = (X - c) @ R.T + c
    area0 = A.body_volume(mesh, X)
    out = {}
    for name, w in (("ee", World(mesh)), ("fem", LinearFEMWorld(mesh))):
        w.set_positions(x)
        for _ in range(30):
            w.step(1 / 30)
        out[name] = A.body_volume(mesh, np.asarray(w.positions)) / area0
    assert out["ee"] == pytest.approx(1.0, abs=1e-6)
    assert out["fem"] > 1.5


def test_rigid_residual_removes_proper_rigid_motion_only():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((20, 3))
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    assert np.allclose(A.rigid_residual(X @ Q.T + 1.5, X), 0.0, atol=1e-10)
    mirrored = X * np.array([-1.0, 1.0, 1.0])
    assert np.abs(A.rigid_residual(mirrored, X)).max() > 0.1


@pytest.fixture(scope="module")
def small_scenes():
    """The quick 2D scenes (24 voxels across, half-length runs: a few hundred
    sub-steps per model)."""
    specs = [s for s in A.model_specs(quick=True)]
    out = {}
    for scene in A.standard_scenes((2,), quick=True):
        rows, peaks = A.run_scene(scene, specs, log=lambda *a: None, min_timing=0.0,
                                  max_repeats=1)
        out[scene.name] = ({r["model"]: r for r in rows}, peaks)
    return out


def test_small_scenes_deform_and_gradational_tracks_reference(small_scenes):
    for name in ("drop", "indent"):
        rows, peaks = small_scenes[name]
        # errors against what the reference deforms (reached: mean error 0.12-0.19 of
        # the mean deformation, largest error 0.04-0.06 of the peak deformation)
        for model in ("gradational-g0", "gradational-g1"):
            assert rows[model]["error_mean"] < 0.3 * peaks["deformation_mean"], (name, model)
            assert rows[model]["error_max"] < 0.1 * peaks["peak_deformation_max"], (name, model)
            assert rows[model]["diverged_at"] is None
        # and the gradational mesh tracks the reference better than the mass-spring
        # lattice on the same voxels (0.17-0.19 against 0.26-0.60)
        assert rows["gradational-g0"]["error_mean"] < 0.8 * rows["mass-spring"]["error_mean"]
    assert small_scenes["indent"][1]["peak_deformation_max"] >= 0.10
    assert small_scenes["compress"][1]["peak_deformation_max"] >= 0.10
    # a higher grade is closer to the reference where the deformation is local
    rows = small_scenes["indent"][0]
    assert rows["gradational-g1"]["error_mean"] < rows["gradational-g0"]["error_mean"]


def test_small_scenes_baseline_failures(small_scenes):
    spin = small_scenes["spin"][0]
    assert spin["linear-fem"]["volume_ratio_max"] > 3.0 * spin["reference"]["volume_ratio_max"]
    assert spin["linear-fem"]["error_mean"] > 5 * spin["gradational-g0"]["error_mean"]
    comp = small_scenes["compress"][0]
    # squashed to 40%: the spring lattice pushes back less and keeps a permanent set
    assert comp["mass-spring"]["peak_contact_force"] < comp["reference"]["peak_contact_force"]
    assert comp["mass-spring"]["final_residual"] > 2.0 * comp["reference"]["final_residual"]


def test_outputs_are_written(tmp_path, small_scenes):
    rows = [r for _, (rs, _) in small_scenes.items() for r in rs.values()]
    peaks = [p for _, (_, p) in small_scenes.items()]
    A.plot(rows, peaks, tmp_path / "accuracy.png")
    md = A.markdown(rows, peaks)
    assert (tmp_path / "accuracy.png").stat().st_size > 1000
    assert "| model |" in md and "gradational-g0" in md
    keys = {"scene", "dim", "model", "elements", "vertices", "substeps",
            "seconds_per_sim_second", "error_mean", "error_max", "error_rel_deformation"}
    for r in rows:
        assert keys <= set(r)
        json.dumps(r)

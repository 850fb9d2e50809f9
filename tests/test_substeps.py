"""The sub-step count: bounded by ``max_substeps`` (a scene that needs more refuses,
naming what drives the count), and growing with the body's speed within a step so
that a fast body cannot pass through the circle."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gradelastic_env  # noqa: F401
from gradelastic_env.bench import stability as S
from gradelastic_env.sim.advance import advance
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.stepping import DEFAULT_MAX_SUBSTEPS
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import Manipulator, SimulationDiverged, World


def ball(dim=2, size=16, stiffness=4.0):
    return build_mesh(make_shape("ball", dim, size), voxel_size=1.0 / size, stiffness=stiffness)


@pytest.mark.parametrize(
    "kwargs,driver",
    [
        (dict(young_modulus=1e9, control_dt=1.0), "the stiffest element for its mass"),
        (dict(young_modulus=1e12), "the stiffest element for its mass"),
        (dict(stiffness=1e12), "the stiffest element for its mass"),
        (dict(manipulator_speed=1000.0, control_dt=1.0), "the manipulator's max_speed=1000"),
    ],
)
def test_a_scene_that_needs_too_many_substeps_refuses_at_construction(kwargs, driver):
    with pytest.raises(ValueError, match=rf"needs \d+ sub-steps, above max_substeps=10000; the "
                                         rf"sub-step is set by {driver}.*max_substeps"):
        gym.make("GradElastic/Push-v0", **kwargs)


def test_max_substeps_is_a_keyword_with_one_check():
    env = gym.make("GradElastic/Push-v0", young_modulus=1e12, max_substeps=10**8).unwrapped
    assert env.world.max_substeps == 10**8 and env.substeps > DEFAULT_MAX_SUBSTEPS
    for bad in (0, 2.5, None, True):
        with pytest.raises(ValueError, match="max_substeps must be an integer >= 1"):
            gym.make("GradElastic/Push-v0", max_substeps=bad)


def test_a_step_longer_than_max_substeps_allows_refuses_and_changes_nothing():
    w = World(ball(), damping=1.0, max_substeps=50)
    before = w.get_state()
    with pytest.raises(ValueError, match=r"needs 60 sub-steps, above max_substeps=50"):
        w.step(60 * w.dt_max)
    after = w.get_state()
    assert after.time == before.time
    np.testing.assert_array_equal(after.positions, before.positions)
    w.step()  # the default control_dt still runs


def test_substeps_follow_the_body_speed_within_a_step():
    mesh = ball()
    circle = Manipulator(radius=0.15, position=(3.0, 0.5), max_speed=0.0)
    w = World(mesh, manipulator=circle)
    base, _ = w.substeps_for()
    v = np.zeros_like(mesh.rest_positions)
    v[:, 0] = 200.0 * mesh.voxel_size  # 200 voxels/s
    w.set_positions(mesh.rest_positions, v)
    r = w.step()
    travel = 0.5 * min(circle.radius, mesh.voxel_size)
    assert r.substeps > base
    assert 200.0 * mesh.voxel_size * r.dt <= travel * (1 + 1e-12)
    w.set_positions(mesh.rest_positions)  # at rest: the stability bound's count again
    assert w.step().substeps == base


def test_a_body_too_fast_for_max_substeps_is_a_divergence_rolled_back():
    mesh = ball()
    w = World(mesh, manipulator=Manipulator(0.15, (3.0, 0.5), max_speed=0.0), max_substeps=5)
    v = np.zeros_like(mesh.rest_positions)
    v[:, 0] = 1000.0 * mesh.voxel_size
    w.set_positions(mesh.rest_positions, v)
    before = w.get_state()
    with pytest.raises(SimulationDiverged, match="max_substeps=5") as info:
        w.step()
    assert info.value.reason == "body too fast for max_substeps"
    np.testing.assert_array_equal(w.positions, before.positions)
    np.testing.assert_array_equal(w.velocities, before.velocities)


@pytest.mark.parametrize("speed", [10.0, 200.0])
def test_a_thrown_body_never_passes_through_a_still_circle(speed):
    # before the sub-steps followed the body's speed, at 200 voxels/s the circle ended
    # inside the body's outline in every step after the impact
    r = S.thrown_case("thrown", "thrown", dim=2, voxels_per_second=speed)
    assert r["steps_enclosed"] == 0 and r["steps_with_vertex_inside"] == 0, r
    assert r["finite"] and r["max_energy_rel"] <= 1.0 + 1e-9, r
    assert r["recovered"], r


def test_the_kernel_stops_at_the_sub_step_that_outruns_the_travel_bound():
    # the world redoes such a step with more sub-steps, so the kernel runs no more of it
    mesh = ball()
    w = World(mesh, manipulator=Manipulator(radius=0.15, position=(3.0, 0.5), max_speed=0.0))
    n_sub, dt = w.substeps_for()
    v = np.zeros_like(mesh.rest_positions)
    v[:, 0] = 200.0 * mesh.voxel_size  # 200 voxels/s: far beyond the travel bound at dt
    for travel, stops_at in ((w._travel, 0), (np.inf, n_sub)):
        w.set_positions(mesh.rest_positions, v)
        limit, _, _ = w._step_limit(n_sub * dt)
        out = advance(n_sub, dt, limit, travel, w._state, w._body, w._material(dt),
                      w._surroundings(), w._manipulator_bundle(), w._self_contact_bundle(),
                      w._work, w._tangles)
        assert out[0] == stops_at
        assert out[8] * dt > w._travel

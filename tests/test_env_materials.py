"""The scenes' SI materials and domain randomisation (issue 15): the keywords reach the
simulator, the expert model keywords, the ``randomize`` ranges (checks, draws, info,
determinism, the sub-step count of the drawn material, the 3D body's rest)."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import gradelastic_env
from gradelastic_env.sim.materials import model_parameters

IDS = list(gradelastic_env.ENV_IDS)
DIM = {"GradElastic/Push-v0": 2, "GradElastic/Shape-v0": 2, "GradElastic/Push3D-v0": 3,
       "GradElastic/Shape3D-v0": 3}
# the model's stiffness per unit density of each scene before the SI keywords (the
# dynamics depend on the ratio only: the SI defaults keep it)
FORMER_STIFFNESS = {"GradElastic/Push-v0": 4.0, "GradElastic/Shape-v0": 20.0,
                    "GradElastic/Push3D-v0": 10.0, "GradElastic/Shape3D-v0": 40.0}


def _friction_key(env_id):
    return "table_friction" if DIM[env_id] == 2 else "floor_friction"


def _ranges(env_id):
    """A range for every value a scene may draw, around its defaults."""
    m = gym.make(env_id).unwrapped.material
    return {"young_modulus": [0.5 * m.young_modulus, 2.0 * m.young_modulus],
            "poisson_ratio": [0.0, 0.3], "density": [0.8 * m.density, 1.25 * m.density],
            _friction_key(env_id): [0.2, 1.0], "manipulator_friction": [0.0, 0.6],
            "manipulator_radius": [0.04, 0.09]}


# --- SI keywords -----------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_default_materials_are_si_and_keep_the_former_dynamics(env_id):
    env = gym.make(env_id).unwrapped
    m, dim = env.material, DIM[env_id]
    assert not m.raw and m.poisson_ratio == 0.0 and 1000.0 <= m.density <= 1600.0
    assert (m.stiffness, m.volume_stiffness) == model_parameters(m.young_modulus, 0.0, dim)
    assert env.mesh.stiffness == m.stiffness and env.mesh.density == m.density
    assert env.world.volume_stiffness == 0.0
    # the same up to the calibration's measured correction (reached 2.7e-11)
    assert m.stiffness / m.density == pytest.approx(FORMER_STIFFNESS[env_id], rel=1e-9)


@pytest.mark.parametrize("env_id", ["GradElastic/Push-v0", "GradElastic/Push3D-v0"])
def test_si_keywords_reach_the_simulator(env_id):
    dim = DIM[env_id]
    env = gym.make(env_id, young_modulus=8000.0, poisson_ratio=0.3, density=900.0).unwrapped
    s, v = model_parameters(8000.0, 0.3, dim)
    assert env.mesh.stiffness == s and env.world.volume_stiffness == v
    assert env.mesh.density == 900.0
    assert float(np.sum(env.world.mesh.vertex_mass)) == pytest.approx(
        900.0 * env.mesh.n_voxels * env.mesh.voxel_size**dim, rel=1e-12)
    base = gym.make(env_id).unwrapped
    assert env.substeps > base.substeps  # stiffer per mass and the volume term on


def test_the_expert_model_keywords_replace_the_si_material():
    env = gym.make("GradElastic/Push-v0", stiffness=9000.0, volume_stiffness=0.25).unwrapped
    assert env.material.raw
    assert env.mesh.stiffness == 9000.0 and env.world.volume_stiffness == 0.25
    # what they amount to: nu = 2v/(1 + 4v), E = s (1 + nu)/2 (2D)
    assert env.material.poisson_ratio == pytest.approx(0.25, rel=1e-7)
    assert env.material.young_modulus == pytest.approx(9000.0 * 1.25 / 2, rel=1e-7)
    alone = gym.make("GradElastic/Push-v0", stiffness=9000.0).unwrapped
    assert alone.world.volume_stiffness == 0.0  # the default poisson_ratio's: none


@pytest.mark.parametrize("kwargs,first,second", [
    ({"young_modulus": 1e4, "stiffness": 100.0}, "young_modulus", "stiffness"),
    ({"poisson_ratio": 0.3, "volume_stiffness": 0.1}, "poisson_ratio", "volume_stiffness"),
])
def test_si_and_model_keywords_together_are_refused(kwargs, first, second):
    with pytest.raises(ValueError, match=rf"^{first} and {second} were both given: stiffness "
                                         r"and volume_stiffness are the model's own values"):
        gym.make("GradElastic/Push-v0", **kwargs)


@pytest.mark.parametrize("kwargs,match", [
    ({"young_modulus": -5.0}, r"young_modulus must be a positive finite number, got -5.0"),
    ({"young_modulus": "soft"}, r"young_modulus must be a positive finite number"),
    ({"poisson_ratio": 0.5}, r"poisson_ratio must be a number in \[0, 0.49\], got 0.5"),
    ({"poisson_ratio": -0.2}, r"poisson_ratio must be a number in \[0, 0.49\]"),
    ({"density": 0.0}, r"density must be a positive finite number"),
    ({"young_modulus": 1e12}, r"needs \d+ sub-steps, above max_substeps=10000"),
])
def test_bad_si_values_name_the_keyword(kwargs, match):
    for env_id in ("GradElastic/Push-v0", "GradElastic/Shape3D-v0"):
        with pytest.raises(ValueError, match=match):
            gym.make(env_id, **kwargs)


# --- randomize: checks ---------------------------------------------------------------


@pytest.mark.parametrize("randomize,match", [
    ({"stiffness": [1.0, 2.0]}, r"randomize must be a mapping of young_modulus, poisson_ratio, "
                                r"density, table_friction, manipulator_friction, "
                                r"manipulator_radius to \[low, high\] ranges \(unknown key "
                                r"'stiffness'\)"),
    ({"floor_friction": [0.1, 0.2]}, r"\(unknown key 'floor_friction'\)"),
    ([1.0, 2.0], r"randomize must be a mapping of"),
    ({"young_modulus": [4000.0, 1000.0]}, r"randomize\['young_modulus'\] must be a range "
                                          r"\[low, high\] of positive finite numbers with "
                                          r"low <= high, got \[4000.0, 1000.0\]"),
    ({"young_modulus": [0.0, 1000.0]}, r"randomize\['young_modulus'\] must be a range"),
    ({"young_modulus": 2000.0}, r"randomize\['young_modulus'\] must be a range"),
    ({"young_modulus": [1000.0, 2000.0, 3000.0]}, r"randomize\['young_modulus'\] must be a"),
    ({"poisson_ratio": [0.2, 0.5]}, r"randomize\['poisson_ratio'\] must be a range \[low, "
                                    r"high\] of numbers in \[0, 0.49\]"),
    ({"density": ["a", "b"]}, r"randomize\['density'\] must be a range"),
    ({"table_friction": [-0.1, 0.5]}, r"randomize\['table_friction'\] must be a range \[low, "
                                      r"high\] of finite numbers >= 0"),
    ({"manipulator_friction": [0.0, float("inf")]}, r"randomize\['manipulator_friction'\]"),
    ({"manipulator_radius": [0.05, 0.5]}, r"body_diameter \+ 4 \* "
                                          r"randomize\['manipulator_radius'\] must be smaller "
                                          r"than the arena"),
    ({"young_modulus": [1e3, 1e12]}, r"^randomize reaches young_modulus=1e\+12, where "
                                     r"control_dt=0.05 s needs \d+ sub-steps, above "
                                     r"max_substeps=10000"),
    ({"manipulator_radius": [1e-7, 0.05]}, r"^randomize reaches manipulator_radius=1e-07, "
                                           r"where .*the manipulator's max_speed"),
])
def test_bad_ranges_name_the_key_and_the_range(randomize, match):
    with pytest.raises(ValueError, match=match):
        gym.make("GradElastic/Push-v0", randomize=randomize)


def test_3d_scenes_draw_the_floor_friction_and_not_the_table_friction():
    with pytest.raises(ValueError, match=r"unknown key 'table_friction'"):
        gym.make("GradElastic/Push3D-v0", randomize={"table_friction": [0.1, 0.2]})


def test_an_si_draw_with_the_model_keywords_is_refused():
    with pytest.raises(ValueError, match=r"randomize\['poisson_ratio'\] draws an SI material, "
                                         r"but stiffness or volume_stiffness"):
        gym.make("GradElastic/Push-v0", stiffness=5000.0, randomize={"poisson_ratio": [0, 0.2]})
    env = gym.make("GradElastic/Push-v0", stiffness=5000.0, randomize={"density": [900, 1100]})
    _, info = env.reset(seed=0)  # a raw material takes another density
    assert env.unwrapped.world.mesh.density == info["density"]
    assert env.unwrapped.world.mesh.stiffness == 5000.0


# --- randomize: draws ----------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_draws_lie_in_their_ranges_reach_the_world_and_the_info(env_id):
    ranges = _ranges(env_id)
    env = gym.make(env_id, randomize=ranges)
    e = env.unwrapped
    seen = []
    for seed in range(4):
        _, info = env.reset(seed=seed)
        drawn = {k: info[k] for k in ranges}
        for key, (low, high) in ranges.items():
            assert low <= drawn[key] <= high, key
        w = e.world
        s, v = model_parameters(drawn["young_modulus"], drawn["poisson_ratio"], DIM[env_id])
        assert w.mesh.stiffness == s and w.volume_stiffness == v
        assert w.mesh.density == drawn["density"]
        assert w.manipulator.radius == drawn["manipulator_radius"] == e._radius
        assert w.manipulator.friction == drawn["manipulator_friction"]
        if DIM[env_id] == 2:
            assert w.table_friction == drawn["table_friction"]
        else:
            assert w.planes[0].friction == drawn["floor_friction"]
        assert e.material.young_modulus == drawn["young_modulus"]
        # the sub-steps follow the drawn material: those of a world built with it
        assert info["substeps"] == e.substeps == w.substeps_for()[0]
        _, _, _, _, step_info = env.step(env.action_space.sample())
        assert {k: step_info[k] for k in ranges} == drawn  # every step's info holds them
        seen.append(drawn)
    assert len({d["young_modulus"] for d in seen}) == 4  # a new draw at every reset


def test_the_drawn_material_is_the_one_a_scene_built_with_it_has():
    ranges = _ranges("GradElastic/Push-v0")
    env = gym.make("GradElastic/Push-v0", randomize=ranges).unwrapped
    _, info = env.reset(seed=5)
    fixed = gym.make("GradElastic/Push-v0", young_modulus=info["young_modulus"],
                     poisson_ratio=info["poisson_ratio"], density=info["density"],
                     table_friction=info["table_friction"],
                     manipulator_friction=info["manipulator_friction"],
                     manipulator_radius=info["manipulator_radius"]).unwrapped
    assert env.world.dt_max == fixed.world.dt_max and env.substeps == fixed.substeps
    assert np.array_equal(env.world._k, fixed.world._k)
    assert np.array_equal(env.world._mass, fixed.world._mass)
    assert env.world.collapse_energy == fixed.world.collapse_energy


def test_the_stiffest_draw_is_within_max_substeps():
    # young_modulus up to 50x: the top of the range needs ~7x the sub-steps
    env = gym.make("GradElastic/Push-v0", max_substeps=60,
                   randomize={"young_modulus": [2000.0, 1.0e5]}).unwrapped
    counts = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        counts.append(info["substeps"])
    assert max(counts) <= 60 and max(counts) > 2 * min(counts)
    with pytest.raises(ValueError, match="randomize reaches young_modulus=100000, where "):
        gym.make("GradElastic/Push-v0", max_substeps=20,
                 randomize={"young_modulus": [2000.0, 1.0e5]})


@pytest.mark.parametrize("env_id", IDS)
def test_randomized_rollouts_repeat_with_the_seed(env_id):
    ranges = _ranges(env_id)

    def rollout(seed):
        env = gym.make(env_id, randomize=ranges)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs, np.array([info[k] for k in ranges])]
        for _ in range(15):
            obs, reward, terminated, truncated, _ = env.step(
                rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            out.append(np.append(obs, reward))
            if terminated or truncated:
                break
        return out

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[1], c[1])


def test_without_randomize_nothing_is_drawn():
    plain = gym.make("GradElastic/Push-v0")
    empty = gym.make("GradElastic/Push-v0", randomize={})
    for env in (plain, empty):
        _, info = env.reset(seed=2)
        assert "young_modulus" not in info
    assert np.array_equal(plain.reset(seed=2)[0], empty.reset(seed=2)[0])


def test_a_softer_draw_sags_more_on_the_3d_table():
    """A drawn material settles the 3D body again: every episode starts at rest on the
    table, as much sagged as its own modulus makes it."""
    env = gym.make("GradElastic/Push3D-v0",
                   randomize={"young_modulus": [1500.0, 10000.0]}).unwrapped
    tops = {}
    for seed in range(6):
        _, info = env.reset(seed=seed)
        assert np.max(np.abs(env.world.velocities)) == 0.0
        tops[info["young_modulus"]] = float(env.world.positions[:, 2].max())
    moduli = sorted(tops)
    heights = [tops[E] for E in moduli]
    assert heights == sorted(heights)  # stiffer stands taller
    assert heights[-1] - heights[0] > 0.01  # metres


@pytest.mark.parametrize("env_id", IDS)
def test_checkers_pickling_and_copies_hold_with_randomize(env_id):
    from gymnasium.utils.env_checker import check_env

    ranges = _ranges(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, randomize=ranges).unwrapped)
    env = gym.make(env_id, randomize=ranges)
    k = env.action_space.shape[0]
    for clone in (lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy):
        env.reset(seed=1)
        other = clone(env)
        for _ in range(3):
            a = env.step(np.array([0.5, -0.5, -0.2][:k], dtype=np.float32))
            b = other.step(np.array([0.5, -0.5, -0.2][:k], dtype=np.float32))
            assert np.array_equal(a[0], b[0]) and a[1] == b[1]
        oa, ia = env.reset(seed=9)
        ob, ib = other.reset(seed=9)
        assert np.array_equal(oa, ob) and {k_: ia[k_] for k_ in ranges} == {
            k_: ib[k_] for k_ in ranges}


def test_the_materials_bench_counts_the_substeps_the_env_takes():
    from gradelastic_env.bench.materials import substeps_of

    for env_id in ("GradElastic/Push-v0", "GradElastic/Push3D-v0"):
        for E, nu, rho in ((8000.0, 0.0, 1050.0), (3.0e4, 0.3, 900.0)):
            env = gym.make(env_id, young_modulus=E, poisson_ratio=nu, density=rho).unwrapped
            assert substeps_of(env_id, E, nu, rho) == env.substeps
    # past max_substeps too, and ~sqrt(E) (where the material sets the sub-step)
    a = substeps_of("GradElastic/Push-v0", 2.1e8, 0.0, 1050.0)
    b = substeps_of("GradElastic/Push-v0", 2.1e10, 0.0, 1050.0)
    assert a > 1000 and b > 10_000 and b / a == pytest.approx(10.0, rel=0.01)

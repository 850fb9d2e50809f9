"""The native vector envs (``gymnasium.make_vec``): the same bits as N single envs in
Gymnasium's SyncVectorEnv with the same seeds, in every autoreset mode, across
terminations, truncations and a divergence; and the vector API around it."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gradelastic_env  # noqa: F401
from gradelastic_env.envs.vector import PushVectorEnv, ShapeVectorEnv

N = 3


def _assert_same_info(got: dict, expected: dict, where: str) -> None:
    assert set(got) == set(expected), f"{where}: keys differ: {set(got) ^ set(expected)}"
    for key, value in expected.items():
        if key == "final_obs":
            for a, b in zip(got[key], value):
                assert (a is None and b is None) or np.array_equal(a, b), where
        elif key == "final_info":
            _assert_same_info(got[key], value, where + "/final_info")
        else:
            assert np.array_equal(got[key], value), f"{where}: info[{key!r}] differs"
            assert got[key].dtype == value.dtype, f"{where}: info[{key!r}] dtype"


def _native_and_sync(env_id, mode, **kwargs):
    native = gym.make_vec(env_id, num_envs=N, autoreset_mode=mode, **kwargs)
    sync = gym.make_vec(env_id, num_envs=N, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **kwargs)
    return native, sync


@np.errstate(over="ignore", invalid="ignore")  # the divergence's 1e200 speeds overflow
def _run_both(native, sync, steps, seed=7, diverge_at=None):
    mode = native.metadata["autoreset_mode"]
    obs_n, info_n = native.reset(seed=seed)
    obs_s, info_s = sync.reset(seed=seed)
    assert np.array_equal(obs_n, obs_s)
    _assert_same_info(info_n, info_s, "reset")
    rng = np.random.default_rng(seed)
    seen = {"terminated": 0, "truncated": 0, "diverged": 0}
    for t in range(steps):
        if t == diverge_at:  # copy 1 given a non-finite energy: its next step diverges
            for w in (native.unwrapped.envs[1].world, sync.envs[1].unwrapped.world):
                w.set_positions(w.positions, np.full_like(w.positions, 1e200))
        actions = rng.uniform(-1.0, 1.0, size=native.action_space.shape).astype(np.float32)
        got, expected = native.step(actions), sync.step(actions)
        for k, name in enumerate(("obs", "reward", "terminated", "truncated")):
            assert np.array_equal(got[k], expected[k]), f"step {t}: {name} differs"
            assert got[k].dtype == expected[k].dtype, f"step {t}: {name} dtype"
        _assert_same_info(got[4], expected[4], f"step {t}")
        seen["terminated"] += int(got[2].sum())
        seen["truncated"] += int(got[3].sum())
        for info in (got[4], got[4].get("final_info", {})):  # SAME_STEP: the ended copies'
            seen["diverged"] += int(np.sum(info.get("diverged", False) & info.get("_diverged", False)))
        if mode == AutoresetMode.DISABLED and (got[2] | got[3]).any():
            mask = got[2] | got[3]
            _assert_same_info(native.reset(options={"reset_mask": mask.copy()})[1],
                              sync.reset(options={"reset_mask": mask.copy()})[1], "mask reset")
    return seen


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_push_is_bit_identical_to_sync_vector_env(mode):
    """Short episodes (truncation), an easy goal (terminations) and one divergence."""
    native, sync = _native_and_sync("GradElastic/Push-v0", mode, max_episode_steps=12,
                                    goal_tolerance=0.5)
    seen = _run_both(native, sync, 40, diverge_at=5)
    assert seen["terminated"] > 0 and seen["truncated"] > 0 and seen["diverged"] == 1
    native.close()
    sync.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_shape_is_bit_identical_to_sync_vector_env(mode):
    native, sync = _native_and_sync("GradElastic/Shape-v0", mode, max_episode_steps=8)
    seen = _run_both(native, sync, 20, seed=3, diverge_at=3)
    assert seen["truncated"] > 0 and seen["diverged"] == 1
    native.close()
    sync.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_push3d_is_bit_identical_to_sync_vector_env(mode):
    native, sync = _native_and_sync("GradElastic/Push3D-v0", mode, max_episode_steps=10,
                                    goal_tolerance=0.6)
    seen = _run_both(native, sync, 25, diverge_at=4)
    assert seen["terminated"] > 0 and seen["truncated"] > 0 and seen["diverged"] == 1
    native.close()
    sync.close()


def test_shape3d_is_bit_identical_to_sync_vector_env():
    native, sync = _native_and_sync("GradElastic/Shape3D-v0", AutoresetMode.NEXT_STEP,
                                    max_episode_steps=8)
    seen = _run_both(native, sync, 18, seed=3, diverge_at=3)
    assert seen["truncated"] > 0 and seen["diverged"] == 1
    assert native.action_space.shape == (N, 3)
    native.close()
    sync.close()


# every value a scene may draw (issue 15's randomize), around the scenes' defaults
_RANDOMIZE_2D = {"young_modulus": [1000.0, 6000.0], "poisson_ratio": [0.0, 0.3],
                 "density": [800.0, 1300.0], "table_friction": [0.3, 1.5],
                 "manipulator_friction": [0.0, 0.6], "manipulator_radius": [0.04, 0.09]}
_RANDOMIZE_3D = {**{k: v for k, v in _RANDOMIZE_2D.items() if k != "table_friction"},
                 "floor_friction": [0.2, 0.9]}


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_randomized_push_is_bit_identical_to_sync_vector_env(mode):
    """Each copy draws its own material, friction and radius at every reset (its own
    sub-steps too), in one kernel call: the same bits as single envs."""
    native, sync = _native_and_sync("GradElastic/Push-v0", mode, max_episode_steps=10,
                                    goal_tolerance=0.5, randomize=_RANDOMIZE_2D)
    _, info = native.reset(seed=7)
    assert len(set(info["young_modulus"])) == N and len(set(info["substeps"])) > 1
    seen = _run_both(native, sync, 35, diverge_at=5)
    assert seen["terminated"] > 0 and seen["truncated"] > 0 and seen["diverged"] == 1
    native.close()
    sync.close()


@pytest.mark.parametrize("env_id,ranges,kwargs,steps,seed", [
    ("GradElastic/Shape-v0",
     {**_RANDOMIZE_2D, "young_modulus": [8000.0, 30000.0], "density": [1200, 1800],
      "manipulator_radius": [0.08, 0.14]}, {"max_episode_steps": 6}, 14, 3),
    # the 3D copies settle again on the table at a reset with a drawn material
    ("GradElastic/Push3D-v0", {**_RANDOMIZE_3D, "young_modulus": [2500.0, 8000.0]},
     {"max_episode_steps": 6, "goal_tolerance": 0.6}, 14, 7),
    ("GradElastic/Shape3D-v0",
     {**_RANDOMIZE_3D, "young_modulus": [15000.0, 30000.0], "density": [1200, 1800],
      "manipulator_radius": [0.08, 0.12]}, {"max_episode_steps": 5}, 12, 3),
], ids=["shape", "push3d", "shape3d"])
def test_randomized_env_is_bit_identical_to_sync_vector_env(env_id, ranges, kwargs, steps, seed):
    native, sync = _native_and_sync(env_id, AutoresetMode.NEXT_STEP, randomize=ranges, **kwargs)
    seen = _run_both(native, sync, steps, seed=seed)
    assert seen["truncated"] > 0
    native.close()
    sync.close()


def test_make_vec_gives_the_native_batch_and_sync_async_still_work():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=4)
    assert isinstance(env, PushVectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.observation_space.shape == (4, *env.single_observation_space.shape)
    assert env.action_space.shape == (4, 2)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert isinstance(gym.make_vec("GradElastic/Shape-v0", num_envs=2), ShapeVectorEnv)
    for mode in ("sync", "async"):
        other = gym.make_vec("GradElastic/Push-v0", num_envs=2, vectorization_mode=mode)
        assert other.reset(seed=0)[0].shape == (2, *env.single_observation_space.shape)
        other.close()
    env.close()


def test_seeding_repeats_and_differs_per_copy():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=3)
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[0], a[1])
    c, _ = env.reset(seed=[12, 13, 14])
    d, _ = env.reset(seed=12)
    assert np.array_equal(c, d)
    with pytest.raises(ValueError, match="num_envs=3"):
        env.reset(seed=[1, 2])


def test_bad_actions_raise_and_change_nothing():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=2)
    env.reset(seed=0)
    before = env.unwrapped.batch.positions.copy()
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"finite.*copies \[1\]"):
        env.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        env.step("left")
    assert np.array_equal(env.unwrapped.batch.positions, before)


def test_disabled_mode_refuses_to_step_an_ended_copy():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=2, autoreset_mode="DISABLED",
                       max_episode_steps=2)
    env.reset(seed=0)
    env.step(np.zeros((2, 2)))
    _, _, _, truncated, _ = env.step(np.zeros((2, 2)))
    assert truncated.all()
    with pytest.raises(ValueError, match=r"reset_mask"):
        env.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})
    env.reset(options={"reset_mask": np.array([True, True])})
    env.step(np.zeros((2, 2)))


def test_bad_keywords_name_the_parameter():
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec("GradElastic/Push-v0", num_envs=2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        PushVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="render_mode"):
        gym.make_vec("GradElastic/Push-v0", num_envs=2, render_mode="human")
    with pytest.raises(TypeError, match="unexpected keyword argument 'stifness'"):
        gym.make_vec("GradElastic/Push-v0", num_envs=2, stifness=3.0)
    with pytest.raises(ValueError, match="stiffness"):
        gym.make_vec("GradElastic/Push-v0", num_envs=2, stiffness=-1.0)


def test_render_gives_one_frame_per_copy():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=2, render_mode="rgb_array",
                       render_width=64, render_height=48)
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == 2 and all(f.shape == (48, 64, 3) and f.dtype == np.uint8 for f in frames)
    assert gym.make_vec("GradElastic/Push-v0", num_envs=2).render() is None


def test_attributes_and_calls_reach_the_copies():
    env = gym.make_vec("GradElastic/Push-v0", num_envs=2)
    env.reset(seed=0)
    goals = env.unwrapped.get_attr("goal")
    assert len(goals) == 2 and not np.array_equal(goals[0], goals[1])
    centres = env.unwrapped.call("body_centre")
    assert np.allclose(centres[1], env.unwrapped.batch.worlds[1].positions.T
                       @ env.unwrapped.envs[1]._mass_fraction)
    env.unwrapped.set_attr("marker", [1, 2])
    assert env.unwrapped.get_attr("marker") == (1, 2)
    with pytest.raises(ValueError, match="num_envs=2"):
        env.unwrapped.set_attr("marker", [1])

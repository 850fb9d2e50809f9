"""The agent-side wrappers' vector forms (agents.wrappers.VECTOR_WRAPPERS) give, copy
by copy, what the single-env wrappers give over the same single envs, seeds and
actions, across episode ends, in each of Gymnasium's autoreset modes; the
single wrappers read the same transform with a batch of one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gradelastic_env  # noqa: F401
from agents.wrappers import VECTOR_WRAPPERS, WRAPPERS, apply_vector_wrappers

N = 3
# episodes that end within a few steps, both by success and by the time limit
CASES = {
    "goal_frame": ("GradElastic/Push-v0", {"goal_tolerance": 0.6, "max_episode_steps": 12}),
    "goal_frame_3d": ("GradElastic/Push3D-v0", {"goal_tolerance": 0.6, "max_episode_steps": 12}),
    "shape_frame": ("GradElastic/Shape-v0", {"success_threshold": 0.8, "max_episode_steps": 10}),
    "shape_press": ("GradElastic/Shape-v0", {"success_threshold": 0.8, "max_episode_steps": 10}),
}


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.name)
@pytest.mark.parametrize("name", sorted(CASES))
def test_vector_form_matches_the_single_wrapper_per_copy(name, mode):
    env_id, kwargs = CASES[name]
    singles = [WRAPPERS[name](gym.make(env_id, **kwargs)) for _ in range(N)]
    venv = VECTOR_WRAPPERS[name](gym.make_vec(env_id, num_envs=N, vectorization_mode="sync",
                                              vector_kwargs={"autoreset_mode": mode}, **kwargs))
    assert venv.single_observation_space == singles[0].observation_space
    assert venv.single_action_space == singles[0].action_space
    obs, _ = venv.reset(seed=11)
    ref = [env.reset(seed=11 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(ref))
    assert venv.observation_space.contains(obs)
    pending = np.zeros(N, dtype=bool)  # NEXT_STEP: copies whose next step is a reset
    ends = 0
    space = singles[0].action_space  # the env's velocity box, or shape_press's (side, depth)
    space.seed(3)
    for actions in np.stack([[space.sample() for _ in range(N)] for _ in range(80)]):
        assert venv.action_space.contains(actions)
        obs, _, terminated, truncated, info = venv.step(actions)
        done = terminated | truncated
        for i, env in enumerate(singles):
            if mode == AutoresetMode.NEXT_STEP and pending[i]:
                expected, *_ = env.reset()
            else:
                expected, _, term, trunc, _ = env.step(actions[i])
                assert (term, trunc) == (terminated[i], truncated[i])
                if done[i] and mode == AutoresetMode.SAME_STEP:
                    np.testing.assert_array_equal(info["final_obs"][i], expected)
                    expected, _ = env.reset()
            np.testing.assert_array_equal(obs[i], expected)
        if mode == AutoresetMode.DISABLED and done.any():
            obs, _ = venv.reset(options={"reset_mask": done.copy()})
            for i in np.flatnonzero(done):
                np.testing.assert_array_equal(obs[i], singles[i].reset()[0])
        pending = done if mode == AutoresetMode.NEXT_STEP else pending
        ends += int(done.sum())
    assert ends >= 10
    venv.close()


def test_vector_form_refuses_actions_of_the_wrong_shape():
    venv = apply_vector_wrappers(gym.make_vec("GradElastic/Push-v0", num_envs=2,
                                              vectorization_mode="sync"), ["goal_frame"])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        venv.step(np.zeros((3, 2), np.float32))
    single = WRAPPERS["goal_frame"](gym.make("GradElastic/Push-v0"))
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        single.step(np.zeros(3, np.float32))
    venv.close()


def test_goal_frame_3d_reads_the_push_frame_and_keeps_the_heights():
    env = WRAPPERS["goal_frame_3d"](gym.make("GradElastic/Push3D-v0"))
    obs, _ = env.reset(seed=2)
    base = env.unwrapped
    half = base._half
    centre = base.body_centre()
    d = base.goal - centre[:2]
    assert obs[6] == pytest.approx(np.linalg.norm(d) / half, rel=1e-5)
    # the observed surface: in-plane offsets of norm |x - c| in the plane, heights as they are
    rest = obs[13:].reshape(-1, 3)
    x = base.world.positions[base._surface]
    np.testing.assert_allclose(np.linalg.norm(rest[:, :2], axis=1),
                               np.linalg.norm(x[:, :2] - centre[:2], axis=1) / half, atol=1e-5)
    np.testing.assert_allclose(rest[:, 2], x[:, 2] / half, atol=1e-6)
    # "+x" in the frame drives the cylinder toward the goal
    start = base.world.manipulator_position.copy()
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    moved = base.world.manipulator_position[:2] - start[:2]
    assert moved @ d / (np.linalg.norm(moved) * np.linalg.norm(d)) > 0.999

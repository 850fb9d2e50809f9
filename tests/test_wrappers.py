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
    "shape3d_press": ("GradElastic/Shape3D-v0", {"success_threshold": 0.78, "max_episode_steps": 10}),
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


# --- shape3d_press ---------------------------------------------------------------------

# the presses that make each default target (press_recipe), in the wrapper's actions
TARGET_PRESSES = {"flat_0.7": [(0, 3), (1, 3), (2, 3), (3, 3), (4, 3)], "dent_0.3": [(0, 3)],
                  "dent_0.5": [(0, 1)], "squeeze_0.6": [(5, 2), (6, 2)]}


def _shape3d_press_env(**kwargs):
    return WRAPPERS["shape3d_press"](gym.make("GradElastic/Shape3D-v0", **kwargs))


def test_shape3d_press_frame_is_the_bodys_turn_and_the_targets():
    env = _shape3d_press_env()
    for seed in range(6):
        env.reset(seed=seed)
        frame, base = env._frame, env.unwrapped
        turn = np.arctan2(frame._sin[0], frame._cos[0])
        assert abs((turn - base.target_angle + np.pi) % (2 * np.pi) - np.pi) < 1e-6


@pytest.mark.parametrize("kind", sorted(TARGET_PRESSES))
def test_shape3d_press_makes_every_default_target_with_its_recipes_presses(kind):
    """The target's own presses (press_recipe), chosen in the wrapper's action space,
    reach the success threshold: every default target is within the action space."""
    env = _shape3d_press_env(targets=[kind])
    obs, _ = env.reset(seed=5)
    presses = list(TARGET_PRESSES[kind])
    for _ in range(200):
        free = obs[67] == 0.0
        obs, _, terminated, truncated, info = env.step(np.array(presses[0]))
        if free and len(presses) > 1:
            presses.pop(0)
        if terminated or truncated:
            break
    assert terminated and info["is_success"]


def test_shape3d_press_runs_a_press_to_its_end_whatever_the_actions():
    env = _shape3d_press_env()
    obs, _ = env.reset(seed=1)
    frame, base = env._frame, env.unwrapped
    np.testing.assert_array_equal(obs[48:68], 0.0)  # no press yet, none made
    obs, *_ = env.step(np.array([0, 2]))
    assert obs[67] == 1.0 and obs[48] == 1.0 and obs[66] == np.float32(0.6)
    lowest = np.inf
    rng = np.random.default_rng(0)
    for _ in range(120):
        obs, *_ = env.step(np.array([rng.integers(9), rng.integers(5)]))  # not followed
        lowest = min(lowest, base.world.manipulator_position[2])
        if obs[67] == 0.0:
            break
        assert obs[48] == 1.0 and obs[66] == np.float32(0.6)
    assert obs[67] == 0.0 and obs[57] == np.float32(1 / frame.done_scale)  # one press made there
    # it went down to 0.6 of the body's height (the sphere's underside), held, came back up
    height = frame._height[0] * base._half
    near = frame.arrived * base._half  # (the wrapper's arrival tolerance)
    assert lowest == pytest.approx(0.6 * height + base._radius, abs=near)
    assert base.world.manipulator_position[2] == pytest.approx(height + 1.5 * base._radius, abs=near)


def test_shape3d_press_refuses_bad_actions_and_changes_nothing():
    env = _shape3d_press_env()
    base = env.unwrapped
    env.reset(seed=0)
    env.step(np.array([5, 1]))
    frame = env._frame
    state = [a.copy() for a in (frame._site, frame._level, frame._waypoint, frame._held, frame._spent)]
    sphere = base.world.manipulator_position.copy()
    for bad in ([9, 1], [-1, 0], [0, 5], [1.5, 0], [np.nan, 0]):
        with pytest.raises(ValueError, match=r"site in 0\.\.8 and level in 0\.\.4"):
            env.step(np.array(bad))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    for before, after in zip(state, (frame._site, frame._level, frame._waypoint, frame._held,
                                     frame._spent)):
        np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(base.world.manipulator_position, sphere)


@pytest.mark.parametrize("env_id", ["GradElastic/Shape-v0", "GradElastic/Push3D-v0"])
def test_shape3d_press_refuses_another_env(env_id):
    with pytest.raises(ValueError, match="allowed env: GradElastic/Shape3D-v0"):
        WRAPPERS["shape3d_press"](gym.make(env_id))

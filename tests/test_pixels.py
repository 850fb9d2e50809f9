"""The pixel observation (agents.wrappers.Pixels / PixelsVector, a config's
``observation: pixels``): its space, the frame stack, the picture's geometry in both
frames, the action's rotation, the single and vector forms' agreement, the errors,
and a short SB3 run of the CNN config through agents.train and agents.evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gradelastic_env  # noqa: F401
from agents import evaluate as evaluate_mod
from agents import train as train_mod
from agents.config import ConfigError, load_config, validate_config
from agents.wrappers import (
    GRAY_LEVELS,
    PIXEL_DEFAULTS,
    Pixels,
    PixelsVector,
    PixelTransform,
    check_pixel_options,
    pixel_wrappers,
)

ROOT = Path(__file__).resolve().parent.parent
PIXELS_CONFIG = ROOT / "configs" / "agents" / "push_pixels_ppo.yaml"
ENV_ID = "GradElastic/Push-v0"
# episodes that end within a few steps, both by success and by the time limit
SHORT = {"goal_tolerance": 0.6, "max_episode_steps": 12, "element_budget": 16}


class RawObservations(gym.Wrapper):
    """Keeps the env's last raw observation (under the pixel wrapper)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.last = obs
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self.last = out[0]
        return out


def _pixels(**options):
    raw = RawObservations(gym.make(ENV_ID, element_budget=16))
    return Pixels(raw, **options), raw


@pytest.mark.parametrize("color, channels", [("gray", 1), ("rgb", 3)])
@pytest.mark.parametrize("size, stack", [(64, 4), (32, 2)])
def test_observation_space_is_a_uint8_image_of_stacked_frames(color, channels, size, stack):
    env, _ = _pixels(size=size, stack=stack, color=color)
    space = env.observation_space
    assert space.shape == (size, size, channels * stack) and space.dtype == np.uint8
    assert space.low.min() == 0 and space.high.max() == 255
    obs, _ = env.reset(seed=0)
    assert space.contains(obs)
    assert env.action_space == env.unwrapped.action_space  # the env's velocity box


@pytest.mark.parametrize("color", ["gray", "rgb"])
def test_frames_stack_oldest_first_and_reset_clears_the_stack(color):
    env, raw = _pixels(stack=3, color=color, frame="world")
    c = 1 if color == "gray" else 3
    draw = env._frame.draw
    obs, _ = env.reset(seed=4)
    first = draw(raw.last[None])[0]
    for k in range(3):  # reset fills every slot with the first frame
        np.testing.assert_array_equal(obs[..., c * k: c * k + c], first)
    frames = [first] * 3  # the stack as reset left it
    for _ in range(6):
        obs, *_ = env.step(np.array([1.0, 0.5], dtype=np.float32))
        frames.append(draw(raw.last[None])[0])
        np.testing.assert_array_equal(obs, np.concatenate(frames[-3:], axis=-1))
    assert not np.array_equal(frames[-1], frames[0])  # the circle moved
    obs, _ = env.reset(seed=5)
    new = draw(raw.last[None])[0]
    assert not np.array_equal(new, frames[-1])
    np.testing.assert_array_equal(obs, np.concatenate([new] * 3, axis=-1))


def _scene_obs(centre, goal, circle, s=16, radius=0.15):
    """A hand-made Push observation: a round body of ``s`` surface vertices
    (counter-clockwise) at ``centre``, the circle and the goal, velocities zero."""
    t = np.linspace(0, 2 * np.pi, s, endpoint=False)
    surface = np.asarray(centre) + radius * np.stack([np.cos(t), np.sin(t)], axis=1)
    obs = np.concatenate([surface.ravel(), circle, [0, 0], centre, [0, 0], goal])
    return obs.astype(np.float32)[None]


def _centroid(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


@pytest.mark.parametrize("frame", ["goal", "world"])
def test_the_picture_puts_body_goal_and_circle_where_the_frame_says(frame):
    s = 16
    space = gym.spaces.Box(-1, 1, (2 * s + 10,), np.float32)
    t = PixelTransform(space, 1, [s], size=64, stack=1, frame=frame, color="rgb")
    centre, goal, circle = np.array([0.2, -0.1]), np.array([-0.3, 0.4]), np.array([0.5, 0.3])
    pic = t.draw(_scene_obs(centre, goal, circle))[0]
    scale = 64 / 2.0  # view 1: 64 pixels span two arena units

    def expect(p):  # where a world point lands (pixel x right, y down)
        if frame == "world":
            q = p
        else:
            d = goal - centre
            u = d / np.linalg.norm(d)
            q = np.array([[u[0], u[1]], [-u[1], u[0]]]) @ (p - centre)
        return np.array([32 + scale * q[0], 32 - scale * q[1]])

    # the disks' centroids within a pixel of where they belong (reached: 0.3 px at most)
    for channel, point in ((0, centre), (1, circle), (2, goal)):
        mask = pic[..., channel] > 200
        assert mask.any()
        np.testing.assert_allclose(_centroid(mask) + 0.5, expect(point), atol=1.0)
    if frame == "goal":  # the goal straight to the right of the centred body
        np.testing.assert_allclose(expect(goal), [32 + scale * np.linalg.norm(goal - centre), 32])
    # outside the walls at half blue: the arena corner (1, 1) of the world
    corner = np.round(expect(np.array([1.0, 1.0])) + 0.5 * (expect(np.array([1.2, 1.2]))
                                                           - expect(np.array([1.0, 1.0])))).astype(int)
    if 0 <= corner[0] < 64 and 0 <= corner[1] < 64:
        assert pic[corner[1], corner[0], 2] == 128


def test_gray_levels_add_up_the_things_under_a_pixel():
    s = 16
    space = gym.spaces.Box(-1, 1, (2 * s + 10,), np.float32)
    t = PixelTransform(space, 1, [s], size=64, stack=1, frame="world", color="gray")
    # the goal under the body's centre, the circle clear of both
    pic = t.draw(_scene_obs(np.array([0.0, 0.0]), np.array([0.0, 0.0]), np.array([0.6, 0.0])))[0]
    values = set(np.unique(pic[..., 0]).tolist())
    assert GRAY_LEVELS["body"] + GRAY_LEVELS["goal"] in values      # 168: body over the goal
    assert {GRAY_LEVELS["body"], GRAY_LEVELS["circle"], 0} <= values
    assert pic[32, 32, 0] == GRAY_LEVELS["body"] + GRAY_LEVELS["goal"]


def test_goal_frame_rotates_the_action_back_into_the_world():
    env, raw = _pixels(frame="goal")
    env.reset(seed=2)
    s = (raw.last.shape[0] - 10) // 2
    c, g = raw.last[2 * s + 4: 2 * s + 6], raw.last[2 * s + 8: 2 * s + 10]
    u = (g - c) / np.linalg.norm(g - c)
    world = env._frame.act(np.array([[1.0, 0.0]]))[0]  # "+x": towards the goal
    np.testing.assert_allclose(world, u, atol=1e-6)
    side = env._frame.act(np.array([[0.0, 1.0]]))[0]  # "+y": a quarter turn left of it
    np.testing.assert_allclose(side, [-u[1], u[0]], atol=1e-6)
    world_env, _ = _pixels(frame="world")
    world_env.reset(seed=2)
    np.testing.assert_array_equal(world_env._frame.act(np.array([[0.3, -0.2]]))[0],
                                  np.float32([0.3, -0.2]))


def _vector(mode, n, **options):
    """The native batch (Push-v0's vector entry point) in autoreset ``mode``."""
    return PixelsVector(gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                                     autoreset_mode=mode, **SHORT), **options)


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.name)
def test_vector_form_matches_the_single_form_per_copy(mode):
    n, options = 2, {"stack": 3, "frame": "goal"}
    singles = [Pixels(gym.make(ENV_ID, **SHORT), **options) for _ in range(n)]
    venv = _vector(mode, n, **options)
    assert venv.single_observation_space == singles[0].observation_space
    obs, _ = venv.reset(seed=11)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=11 + i)[0]
                                                 for i, e in enumerate(singles)]))
    pending = np.zeros(n, dtype=bool)  # NEXT_STEP: copies whose next step is a reset
    ends = 0
    rng = np.random.default_rng(3)
    for _ in range(40):
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        obs, _, terminated, truncated, info = venv.step(actions)
        done = terminated | truncated
        for i, env in enumerate(singles):
            if mode == AutoresetMode.NEXT_STEP and pending[i]:
                expected, _ = env.reset()
            else:
                expected, _, term, trunc, _ = env.step(actions[i])
                assert (term, trunc) == (terminated[i], truncated[i])
                if done[i] and mode == AutoresetMode.SAME_STEP:
                    # the finished episode's last stack, for SB3's bootstrap
                    np.testing.assert_array_equal(info["final_obs"][i], expected)
                    expected, _ = env.reset()
            np.testing.assert_array_equal(obs[i], expected)
        if mode == AutoresetMode.DISABLED and done.any():
            before = obs.copy()
            obs, _ = venv.reset(options={"reset_mask": done.copy()})
            for i in range(n):
                if done[i]:
                    np.testing.assert_array_equal(obs[i], singles[i].reset()[0])
                else:  # an untouched copy keeps its stack (no frame pushed twice)
                    np.testing.assert_array_equal(obs[i], before[i])
        pending = done if mode == AutoresetMode.NEXT_STEP else pending
        ends += int(done.sum())
    assert ends >= 3  # the test crossed episode ends


@pytest.mark.parametrize("options, name, allowed", [
    ({"size": 8}, "size", "16..256"),
    ({"size": 64.0}, "size", "16..256"),
    ({"stack": 0}, "stack", "1..16"),
    ({"stack": True}, "stack", "1..16"),
    ({"frame": "body"}, "frame", "goal, world"),
    ({"view": 0.0}, "view", "[0.25, 4]"),
    ({"view": float("nan")}, "view", "[0.25, 4]"),
    ({"color": "rgba"}, "color", "gray, rgb"),
])
def test_bad_options_name_the_option_and_the_allowed_values(options, name, allowed):
    with pytest.raises(ValueError, match=f"pixels {name} must be") as info:
        Pixels(gym.make(ENV_ID, element_budget=16), **options)
    assert allowed in str(info.value)
    with pytest.raises(ValueError, match=f"pixels {name}"):
        check_pixel_options(**options)
    with pytest.raises(ValueError, match="unknown pixels option.*'colour'.*allowed: size"):
        pixel_wrappers({"colour": "gray"})


def test_the_wrapper_refuses_an_observation_that_is_not_push():
    env = gym.make("GradElastic/Shape-v0", element_budget=16)
    with pytest.raises(ValueError, match="Push-v0"):
        Pixels(env)


def _pixel_config(**changes):
    raw = load_config(PIXELS_CONFIG)
    raw.update(changes)
    return raw


@pytest.mark.parametrize("changes, words", [
    ({"observation": "image"}, ["observation must be one of", "state, pixels"]),
    ({"pixels": {"size": 64, "colour": "rgb"}}, ["'colour'", "allowed: size, stack, frame"]),
    ({"pixels": {"frame": "table"}}, ["pixels frame", "goal, world"]),
    ({"pixels": [64]}, ["pixels must be a mapping"]),
    ({"observation": "state"}, ["pixels options are for observation: pixels"]),
    ({"wrappers": ["goal_frame"]}, ["wrappers must be []"]),
    ({"normalize": True}, ["norm_obs: false"]),
    ({"normalize": {"norm_reward": True}}, ["norm_obs: false"]),
    ({"env": "GradElastic/Shape-v0"}, ["env must be one of", "GradElastic/Push-v0"]),
    ({"policy_kwargs": {"features_extractor_class": "resnet"}},
     ["features_extractor_class must be one of", "nature_cnn, small_cnn"]),
])
def test_bad_config_values_name_the_key_and_the_allowed_values(changes, words):
    with pytest.raises(ConfigError) as info:
        validate_config(_pixel_config(**changes))
    for word in words:
        assert word in str(info.value)


def test_the_shipped_config_resolves_its_pixel_defaults():
    cfg = validate_config(_pixel_config(pixels={"stack": 2}))
    assert cfg["pixels"] == {**PIXEL_DEFAULTS, "stack": 2}
    assert validate_config(load_config(ROOT / "configs" / "agents" / "push_ppo.yaml"))[
        "observation"] == "state"


def test_small_cnn_takes_images_only():
    from gymnasium import spaces

    from agents.cnn import SmallCNN

    net = SmallCNN(spaces.Box(0, 255, (4, 64, 64), np.uint8), features_dim=32)
    import torch

    assert net(torch.zeros(3, 4, 64, 64)).shape == (3, 32)
    with pytest.raises(ValueError, match="image observations"):
        SmallCNN(spaces.Box(-1, 1, (10,), np.float32))
    with pytest.raises(ValueError, match="two integers"):
        SmallCNN(spaces.Box(0, 255, (4, 64, 64), np.uint8), channels=(8,))


@pytest.mark.parametrize("vec_env", ["native", "DummyVecEnv"])
def test_cnn_config_trains_a_few_hundred_steps_and_evaluates(tmp_path, capsys, vec_env):
    from stable_baselines3 import PPO

    argv = ["--config", str(PIXELS_CONFIG), "--runs-dir", str(tmp_path), "--run-name", "px",
            "--no-progress", f"vec_env={vec_env}", "n_envs=2", "n_steps=64", "batch_size=64",
            "n_epochs=1", "total_timesteps=256", "eval_freq=128", "eval_episodes=1",
            "checkpoint_freq=0", "env_kwargs.element_budget=16", "pixels.stack=2"]
    assert train_mod.main(argv) == 0
    run = tmp_path / "px"
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["timesteps_done"] >= 256 and not summary["interrupted"]
    model = PPO.load(run / "model.zip", device="cpu")
    # SB3 stores the image channels first: 2 frames of 1 channel, 64 x 64
    assert model.observation_space.shape == (2, 64, 64)
    assert model.observation_space.dtype == np.uint8
    assert type(model.policy.features_extractor).__name__ == "SmallCNN"
    assert (run / "best" / "best_model.zip").exists()
    capsys.readouterr()
    assert evaluate_mod.main([str(run), "--episodes", "2", "--deterministic"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0

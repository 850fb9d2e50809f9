"""The Gymnasium environments: API contracts, checkers, determinism, task logic,
keyword validation, rendering and vector envs."""

from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import gradelastic_env
from gradelastic_env.sim.world import SimulationDiverged

IDS = list(gradelastic_env.ENV_IDS)


def _rollout(env, seed, steps=25, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        out.append(np.append(obs, reward))
        if terminated or truncated:
            break
    return out


def test_registered_on_import():
    gym.register_envs(gradelastic_env)
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 200


def test_import_is_cheap_and_module_prefix_works():
    code = (
        "import sys, gymnasium as gym\n"
        "import gradelastic_env\n"
        "heavy = [m for m in ('torch', 'pygame', 'numba', 'gradelastic_env.sim.world') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "env = gym.make('gradelastic_env:GradElastic/Push-v0')\n"
        "env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert 'pygame' not in sys.modules and 'torch' not in sys.modules\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, render_mode="rgb_array")
        check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(gym.make(env_id), warn=True)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout_and_other_seed_differs(env_id):
    a = _rollout(gym.make(env_id), seed=3)
    b = _rollout(gym.make(env_id), seed=3)
    c = _rollout(gym.make(env_id), seed=4)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("clone", [pickle.loads, copy.deepcopy])
def test_pickle_and_deepcopy_round_trip(env_id, clone):
    env = gym.make(env_id)
    env.reset(seed=1)
    k = env.action_space.shape[0]
    for _ in range(5):
        env.step(np.array([0.5, -0.5, -0.2][:k], dtype=np.float32))
    other = clone(pickle.dumps(env)) if clone is pickle.loads else clone(env)
    for _ in range(10):
        a = env.step(np.array([-0.3, 0.8, 0.1][:k], dtype=np.float32))
        b = other.step(np.array([-0.3, 0.8, 0.1][:k], dtype=np.float32))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]


@pytest.mark.parametrize("env_id", IDS)
def test_observations_are_float32_inside_bounds_over_random_rollouts(env_id):
    env = gym.make(env_id)
    space = env.observation_space
    # Shape3D's sphere moves in 3D; every other manipulator in the table's plane
    assert space.dtype == np.float32
    assert env.action_space.shape == ((3,) if env_id == "GradElastic/Shape3D-v0" else (2,))
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        for _ in range(60):
            assert obs.dtype == np.float32 and space.contains(obs)
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert np.isfinite(reward)
            for key in ("elements", "vertices", "substeps", "contact_force", "diverged", "is_success"):
                assert key in info
            if terminated or truncated:
                break


def test_push_reward_terms_and_success_on_hand_made_state():
    env = gym.make("GradElastic/Push-v0")
    base = env.unwrapped
    env.reset(seed=0)
    # move the body onto the goal, circle far away and still
    base._place(base.goal.copy(), np.array([-0.8, -0.8]) if base.goal[0] > 0 else np.array([0.8, 0.8]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["distance"] < base.config["goal_tolerance"]
    assert terminated and info["is_success"] and not truncated
    assert info["reward_success"] == base.success_bonus
    assert reward == pytest.approx(info["reward_progress"] + info["reward_contact"] + info["reward_success"])
    assert info["reward_contact"] < 0  # the circle is far from the body

    env.reset(seed=0)
    far = base._distance
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert not terminated and info["reward_success"] == 0.0
    assert info["distance"] == pytest.approx(far, abs=1e-6)  # nothing pushed it


def test_push_progress_reward_is_positive_when_the_body_moves_to_the_goal():
    env = gym.make("GradElastic/Push-v0")
    base = env.unwrapped
    env.reset(seed=2)
    direction = (base.goal - base.body_centre()) / np.linalg.norm(base.goal - base.body_centre())
    # circle right behind the body, pushing toward the goal
    body_radius = np.linalg.norm(base._rest, axis=1).max()
    base._place(base.body_centre(), base.body_centre() - direction * (body_radius + base._radius + 0.01))
    total = 0.0
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(direction.astype(np.float32))
        total += info["reward_progress"]
        if terminated:
            break
    assert total > 0.2
    assert np.linalg.norm(info["contact_force"]) > 0 or terminated


def test_shape_iou_is_one_on_its_own_outline_and_success_terminates():
    from gradelastic_env.envs.shape import outline_iou

    env = gym.make("GradElastic/Shape-v0")
    base = env.unwrapped
    env.reset(seed=0)
    x = base.world.positions
    centre = base.body_centre()
    loops = [x[loop] - centre for loop in base._loops]
    assert outline_iou(loops, loops[0], base._iou_half) == pytest.approx(1.0)
    assert 0.3 < base.iou() < base.config["success_threshold"]  # the disk is not the target yet
    # make the target the body's current outline: the next step succeeds
    base.set_target(loops[0].copy())
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["iou"] > 0.95 and terminated and info["is_success"]
    assert info["reward_success"] == base.success_bonus


def test_shape_body_keeps_a_dent():
    env = gym.make("GradElastic/Shape-v0")
    base = env.unwrapped
    env.reset(seed=0)
    centre = base.body_centre()
    body_radius = np.linalg.norm(base._rest, axis=1).max()
    base._place(centre, centre + np.array([body_radius + base._radius + 0.01, 0.0]))
    start_width = np.ptp(base.world.positions[:, 0])
    for _ in range(12):  # press in from the right
        env.step(np.array([-1.0, 0.0], dtype=np.float32))
    for _ in range(30):  # back off and let it settle
        env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert np.ptp(base.world.positions[:, 0]) < start_width - 0.02  # the dent stayed


def test_element_budget_picks_the_most_accurate_mesh_that_fits():
    env = gym.make("GradElastic/Push-v0", element_budget=150)
    base = env.unwrapped
    assert base.mesh.n_elements <= 150
    choice = base.mesh_choice
    assert choice.budget == 150 and "budget=150" in repr(base)
    _, info = env.reset(seed=0)
    assert info["elements"] == base.mesh.n_elements
    bigger = gym.make("GradElastic/Push-v0", element_budget=600).unwrapped
    assert bigger.mesh.n_elements <= 600
    assert bigger.mesh.n_voxels >= base.mesh.n_voxels
    with pytest.raises(ValueError, match="element_budget"):
        gym.make("GradElastic/Push-v0", element_budget=3)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"stiffness": -1.0}, "stiffness must be a positive finite number"),
        ({"density": "heavy"}, "density must be a positive finite number"),
        ({"control_dt": float("nan")}, "control_dt must be a positive finite number"),
        ({"damping": -1.0}, "damping must be a finite number >= 0"),
        ({"table_friction": float("inf")}, "table_friction must be a finite number >= 0"),
        ({"size": 1}, "size must be an integer >= 2"),
        ({"shape": "blob"}, "shape must be one of ball, box, lshape, ring, star"),
        ({"grade": -1}, "grade must be an integer >= 0"),
        ({"max_level": 1.5}, "max_level must be an integer >= 0 or None"),
        ({"volume_stiffness": -1.0}, r"volume_stiffness must be a finite number >= 0"),
        ({"manipulator_radius": 0.9}, "manipulator_radius"),
        ({"manipulator_radius": 0.0}, "manipulator_radius must be a positive finite number"),
        ({"manipulator_friction": -0.1}, "manipulator_friction must be a finite number >= 0"),
        ({"manipulator_speed": 0.0}, "manipulator_speed must be a positive finite number"),
        ({"element_budget": 0}, "element_budget must be an integer >= 1 or null"),
        ({"render_mode": "video"}, "render_mode must be one of"),
    ],
)
def test_invalid_keywords_raise_value_error_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("GradElastic/Push-v0", **kwargs)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("keyword", ["frameskip", "bogus", "poisson"])
def test_unknown_keywords_raise_type_error_in_pythons_words(env_id, keyword):
    """Frameworks probe ``gym.make`` with extra keywords and fall back on exactly this."""
    name = type(gym.make(env_id).unwrapped).__name__
    with pytest.raises(TypeError, match=rf"^{name}\.__init__\(\) got an unexpected keyword "
                                        rf"argument '{keyword}'; allowed: shape, size"):
        gym.make(env_id, **{keyword: 1})


def test_a_task_keyword_of_another_task_is_unknown():
    with pytest.raises(TypeError, match="unexpected keyword argument 'plastic_yield'"):
        gym.make("GradElastic/Push-v0", plastic_yield=0.1)


@pytest.mark.parametrize("env_id", IDS)
def test_info_holds_numbers_and_arrays_only(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    infos = [info]
    for _ in range(3):
        infos.append(env.step(env.action_space.sample())[4])
    for info in infos:
        for key, value in info.items():
            assert isinstance(value, (bool, int, float, np.ndarray, np.number, np.bool_)), (key, value)
    assert "elements=" in repr(env.unwrapped)  # the mesh's description lives in repr


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"targets": []}, "targets must be a non-empty list of names"),
        ({"targets": "flat_0.5"}, "targets must be a non-empty list of names"),
        ({"targets": ["blob"]},
         r"targets must be a list of target kinds \(unknown target 'blob'; allowed: ellipse_R"),
        ({"targets": ["flat_x"]}, r"targets must be a list of target kinds \(target 'flat_x' needs a number"),
        ({"success_threshold": 1.5}, r"success_threshold must be a number in \(0, 1\]"),
        ({"plastic_creep": -1.0}, "plastic_creep must be a finite number >= 0"),
        ({"plastic_cap": "big"}, "plastic_cap must be a finite number >= 0"),
    ],
)
def test_invalid_shape_keywords_name_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("GradElastic/Shape-v0", **kwargs)


def test_shape_targets_keyword_sets_the_family():
    from gradelastic_env.envs.shape import TARGETS

    env = gym.make("GradElastic/Shape-v0").unwrapped
    assert env.config["targets"] == TARGETS
    seen = {TARGETS[env.reset(seed=s)[1]["target_index"]] for s in range(40)}
    assert seen == set(TARGETS)
    # the default family holds two-sided targets (ellipses, squeezes) as well
    assert {k.split("_")[0] for k in TARGETS} == {"ellipse", "squeeze", "flat", "dent"}
    one = gym.make("GradElastic/Shape-v0", targets=["flat_0.4", "bar"]).unwrapped
    seen = {one.reset(seed=s)[1]["target_index"] for s in range(20)}
    assert seen == {0, 1}
    seen = {one.reset(seed=s) and one.target_kind for s in range(20)}
    assert seen == {"flat_0.4", "bar"}
    for s in range(40):  # every default target starts below the success threshold
        _, info = env.reset(seed=s)
        # measured: at most 0.831 (flat_0.5), 0.049 below
        assert info["iou"] < env.config["success_threshold"] - 0.04


def test_scene_keywords_reach_the_simulator():
    soft = gym.make("GradElastic/Push-v0").unwrapped
    stiff = gym.make("GradElastic/Push-v0", young_modulus=100 * soft.material.young_modulus)
    assert stiff.unwrapped.substeps > 5 * soft.substeps  # sub-steps grow like sqrt(E)
    raw = gym.make("GradElastic/Push-v0", stiffness=100 * soft.material.stiffness).unwrapped
    assert raw.substeps == stiff.unwrapped.substeps
    star = gym.make("GradElastic/Shape-v0", shape="star", size=20, plastic_yield=0.1).unwrapped
    assert star.mesh.n_voxels < 400 and star.world.plasticity.yield_strain == 0.1


def test_shape_from_a_png_mask(tmp_path):
    from PIL import Image

    mask = np.zeros((12, 20), dtype=np.uint8)
    mask[2:10, 3:17] = 255
    Image.fromarray(mask).save(tmp_path / "bar.png")
    env = gym.make("GradElastic/Push-v0", shape=str(tmp_path / "bar.png"))
    assert env.unwrapped.mesh.n_voxels == 8 * 14
    env.reset(seed=0)
    env.step(env.action_space.sample())


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [0.1, 0.2, 0.3], [[0.1, 0.2]], "up"])
def test_bad_actions_raise_and_leave_the_state_untouched(bad):
    env = gym.make("GradElastic/Push-v0")
    env.reset(seed=0)
    base = env.unwrapped
    before = base.world.get_state()
    with pytest.raises(ValueError, match="action"):
        env.unwrapped.step(bad)
    after = base.world.get_state()
    assert np.array_equal(before.positions, after.positions)
    assert np.array_equal(before.manipulator_position, after.manipulator_position)
    assert before.time == after.time


def test_out_of_range_actions_are_clipped():
    a = gym.make("GradElastic/Push-v0")
    b = gym.make("GradElastic/Push-v0")
    a.reset(seed=5)
    b.reset(seed=5)
    oa = a.step(np.array([7.0, -3.0], dtype=np.float32))[0]
    ob = b.step(np.array([1.0, -1.0], dtype=np.float32))[0]
    assert np.array_equal(oa, ob)


def test_divergence_truncates_with_a_flag(monkeypatch):
    env = gym.make("GradElastic/Push-v0")
    env.reset(seed=0)
    base = env.unwrapped

    def explode(control_dt=None):
        raise SimulationDiverged("forced", substep=0, reason="test")

    monkeypatch.setattr(base.world, "step", explode)
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert truncated and not terminated and info["diverged"] is True
    assert np.all(np.isfinite(obs)) and reward == 0.0


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_frames(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    # not blank: several colours, the body's and the circle's among them
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    env.step(np.ones(env.action_space.shape, dtype=np.float32))  # the manipulator moves: so does the frame
    assert not np.array_equal(frame, env.render())


def test_record_video_writes_a_file(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("GradElastic/Push-v0", render_mode="rgb_array"),
        video_folder=str(tmp_path / "videos"),
        episode_trigger=lambda e: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    for _ in range(10):
        env.step(env.action_space.sample())
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gym.make_vec("GradElastic/Push-v0", num_envs=2, vectorization_mode=mode)
    obs, info = envs.reset(seed=[1, 2])
    assert obs.shape == (2,) + envs.single_observation_space.shape and obs.dtype == np.float32
    assert not np.array_equal(obs[0], obs[1])
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and np.all(np.isfinite(obs))
    envs.close()


@pytest.mark.parametrize("env_id", ["GradElastic/Push-v0", "GradElastic/Shape3D-v0"])
def test_play_smoke_run_under_a_dummy_video_driver(env_id):
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    proc = subprocess.run(
        [sys.executable, "-m", "gradelastic_env.cli", "play", env_id, "--steps", "15"],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "sub-steps" in proc.stdout and "played 15 steps" in proc.stdout


@pytest.mark.parametrize("env_id", ["GradElastic/Push-v0", "GradElastic/Push3D-v0"])
def test_human_render_mode_opens_a_window(monkeypatch, env_id):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    env = gym.make(env_id, render_mode="human")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env.unwrapped._viewer is not None
    env.close()

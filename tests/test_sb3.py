"""The SB3 adapter (gradelastic_env.envs.sb3) against SB3's own DummyVecEnv over the
same single envs and seeds: the same observations, rewards, dones, terminal
observations and infos across episode ends (truncations and terminations), in
both autoreset modes it takes; VecNormalize, VecMonitor and VecVideoRecorder on
top; the copies' attributes and methods; the errors it gives."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gradelastic_env  # noqa: F401
from gradelastic_env.envs.sb3 import make_sb3_vec_env, make_vector_env, unbatch_info

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    VecMonitor,
    VecNormalize,
    VecVideoRecorder,
)

from gradelastic_env.envs.sb3 import SB3VecEnv  # noqa: E402

# Push-v0 with a success radius most random starts fall in or near (terminations) and
# 12-step episodes (truncations): 300 steps of 3 copies end about 70 episodes of each kind.
PUSH = {"goal_tolerance": 0.6, "max_episode_steps": 12}
# Shape-v0 with a threshold the undeformed disk sometimes meets: both kinds of ends too.
SHAPE = {"success_threshold": 0.8, "max_episode_steps": 10}
N = 3


def _dummy(env_id, n, seed, **kwargs):
    venv = DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n)])
    venv.seed(seed)
    return venv


def _adapter(env_id, n, seed, mode=AutoresetMode.SAME_STEP, vectorization="sync", **kwargs):
    venv = SB3VecEnv(make_vector_env(env_id, n, vectorization, mode, **kwargs))
    venv.seed(seed)
    return venv


def _random_actions(steps, n, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, n, 2)).astype(np.float32)


def _same_info(a: dict, b: dict):
    assert set(a) == set(b)
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)
        if key in ("is_success", "TimeLimit.truncated", "diverged"):
            assert type(a[key]) is bool and type(b[key]) is bool, key


def _run_both(env_id, kwargs, mode, steps=300, seed=7, vectorization="sync"):
    ref = _dummy(env_id, N, seed, **kwargs)
    ours = _adapter(env_id, N, seed, mode, vectorization, **kwargs)
    np.testing.assert_array_equal(ref.reset(), ours.reset())
    for i in range(N):
        _same_info(ref.reset_infos[i], ours.reset_infos[i])
    ends = {"terminated": 0, "truncated": 0}
    for actions in _random_actions(steps, N):
        o1, r1, d1, i1 = ref.step(actions)
        o2, r2, d2, i2 = ours.step(actions)
        np.testing.assert_array_equal(o1, o2)
        assert r2.dtype == np.float32 and d2.dtype == bool and len(i2) == N
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in range(N):
            _same_info(i1[k], i2[k])
            if d1[k]:
                assert "terminal_observation" in i2[k]
                ends["truncated" if i1[k]["TimeLimit.truncated"] else "terminated"] += 1
                _same_info(ref.reset_infos[k], ours.reset_infos[k])
    ref.close()
    ours.close()
    return ends


# over Gymnasium's SyncVectorEnv and over the native batch (the ids' vector entry point)
VECTORIZATIONS = ("sync", "vector_entry_point")


@pytest.mark.parametrize("vectorization", VECTORIZATIONS)
@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED],
                         ids=lambda m: m.name)
def test_push_matches_dummy_vec_env_across_episode_ends(mode, vectorization):
    ends = _run_both("GradElastic/Push-v0", PUSH, mode, vectorization=vectorization)
    assert ends["terminated"] >= 10 and ends["truncated"] >= 10, ends


@pytest.mark.parametrize("vectorization", VECTORIZATIONS)
def test_shape_matches_dummy_vec_env_across_episode_ends(vectorization):
    ends = _run_both("GradElastic/Shape-v0", SHAPE, AutoresetMode.SAME_STEP, steps=120,
                     vectorization=vectorization)
    assert ends["terminated"] >= 3 and ends["truncated"] >= 3, ends


def test_factory_seeds_copies_like_make_vec_env():
    from stable_baselines3.common.env_util import make_vec_env

    ours = make_sb3_vec_env("GradElastic/Push-v0", N, seed=3, **PUSH)
    ref = make_vec_env("GradElastic/Push-v0", n_envs=N, seed=3, env_kwargs=PUSH)
    assert ours.vectorization_mode == "vector_entry_point"  # the native batch
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    # a second reset draws new episodes, alike
    for actions in _random_actions(30, N, seed=1):
        np.testing.assert_array_equal(ours.step(actions)[0], ref.step(actions)[0])
    ours.close()
    ref.close()


def test_vec_normalize_and_monitor_on_top_match_dummy_vec_env():
    def stack(venv):
        return VecNormalize(VecMonitor(venv, info_keywords=("is_success",)), gamma=0.99)

    ref = stack(_dummy("GradElastic/Push-v0", N, 1, **PUSH))
    ours = stack(_adapter("GradElastic/Push-v0", N, 1, **PUSH))
    np.testing.assert_array_equal(ref.reset(), ours.reset())
    episodes = 0
    for actions in _random_actions(60, N, seed=2):
        o1, r1, d1, i1 = ref.step(actions)
        o2, r2, d2, i2 = ours.step(actions)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-6)
        for k in np.flatnonzero(d1):
            episodes += 1
            np.testing.assert_allclose(i1[k]["terminal_observation"], i2[k]["terminal_observation"],
                                       rtol=0, atol=1e-6)
            assert i1[k]["episode"]["r"] == pytest.approx(i2[k]["episode"]["r"])
            assert i1[k]["episode"]["l"] == i2[k]["episode"]["l"]
            assert i1[k]["is_success"] == i2[k]["is_success"]
    assert episodes >= 5
    np.testing.assert_allclose(ref.obs_rms.mean, ours.obs_rms.mean, rtol=1e-6, atol=1e-9)
    ref.close()
    ours.close()


def test_vec_video_recorder_on_top(tmp_path):
    venv = make_sb3_vec_env("GradElastic/Push-v0", 2, seed=0, render_mode="rgb_array",
                            max_episode_steps=10)
    assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] > 0
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and frames[0].ndim == 3
    rec = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0,
                           video_length=15, name_prefix="push")
    rec.reset()
    tiled = rec.render()
    h, w, _ = frames[0].shape
    assert tiled.shape == (2 * h, w, 3)  # SB3 tiles the two copies' frames
    for actions in _random_actions(20, 2):
        rec.step(actions)
    rec.close()
    videos = list(tmp_path.glob("push-step-0-to-step-15.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_copies_attributes_and_methods():
    from gymnasium.wrappers import TimeLimit
    from stable_baselines3.common.monitor import Monitor

    ref = _dummy("GradElastic/Push-v0", N, 0, **PUSH)
    ours = _adapter("GradElastic/Push-v0", N, 0, **PUSH)
    ref.reset()
    ours.reset()
    assert ours.get_attr("render_mode") == [None] * N
    assert ours.get_attr("goal", indices=[2])[0] is not None
    for a, b in zip(ref.env_method("body_centre"), ours.env_method("body_centre")):
        np.testing.assert_array_equal(a, b)
    ours.set_attr("label", "x")
    ours.set_attr("label", "y", indices=[1])
    assert ours.get_attr("label") == ["x", "y", "x"]
    assert ours.get_attr("label", indices=1) == ["y"]
    assert ours.env_is_wrapped(TimeLimit) == ref.env_is_wrapped(TimeLimit) == [True] * N
    assert ours.env_is_wrapped(Monitor, indices=[0]) == [False]
    with pytest.raises(ValueError, match="indices=None"):
        ours.env_method("body_centre", indices=[0])
    assert ours.has_attr("goal") and not ours.has_attr("no_such_attribute")
    ref.close()
    ours.close()


def test_copies_are_reached_under_vector_wrappers():
    venv = SB3VecEnv(gym.vector.VectorWrapper(make_vector_env(
        "GradElastic/Push-v0", 2, "sync", render_mode="rgb_array")))
    assert venv.render_mode == "rgb_array"
    venv.reset()
    assert len(venv.env_method("body_centre")) == 2 and len(venv.get_images()) == 2
    with pytest.raises(AttributeError, match="indices=None first"):
        venv.set_attr("label", "z", indices=[0])  # the other copy has no value to keep
    venv.set_attr("label", "y")
    venv.set_attr("label", "z", indices=[0])
    assert venv.get_attr("label") == ["z", "y"]
    venv.close()


def test_native_entry_point_is_used_when_registered(batch_push_id):
    """An id with a vector entry point gets it, with autoreset_mode as a plain keyword
    (vector_kwargs are forbidden there); one without gets sync."""
    env_id, calls = batch_push_id
    venv = make_sb3_vec_env(env_id, 2, seed=0, goal_tolerance=0.6)
    assert venv.vectorization_mode == "vector_entry_point"
    assert calls == [(2, AutoresetMode.SAME_STEP, None,
                      {"goal_tolerance": 0.6, "max_episode_steps": 12})]
    venv.reset()
    venv.step(np.zeros((2, 2), np.float32))
    venv.close()
    forced = make_sb3_vec_env(env_id, 2, vectorization_mode="sync")
    assert forced.vectorization_mode == "sync"
    forced.close()
    prefixed = make_sb3_vec_env(f"gradelastic_env:{env_id}", 1)
    assert prefixed.vectorization_mode == "vector_entry_point"
    prefixed.close()


def test_next_step_autoreset_is_refused_naming_the_mode():
    venv = make_vector_env("GradElastic/Push-v0", 2, "sync", AutoresetMode.NEXT_STEP)
    with pytest.raises(ValueError, match="NEXT_STEP"):
        SB3VecEnv(venv)
    venv.close()
    with pytest.raises(TypeError, match="VectorEnv"):
        SB3VecEnv(gym.make("GradElastic/Push-v0"))


@pytest.mark.parametrize("shape", [(2,), (N, 3), (N + 1, 2), (N, 2, 1)])
def test_actions_of_the_wrong_shape_are_refused(shape):
    venv = _adapter("GradElastic/Push-v0", N, 0)
    venv.reset()
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        venv.step(np.zeros(shape, np.float32))
    venv.step(np.zeros((N, 2), np.float32))  # still usable
    venv.close()


def test_unbatch_info_reads_masks_and_nested_dicts():
    info = {"a": np.array([1.0, 2.0]), "_a": np.array([True, False]),
            "f": {"b": np.array([True, False]), "_b": np.array([False, True])},
            "_f": np.array([False, True])}
    assert unbatch_info(info, 2) == [{"a": 1.0}, {"f": {"b": False}}]
    assert type(unbatch_info(info, 2)[0]["a"]) is float


def test_importing_the_package_and_module_does_not_import_sb3():
    code = ("import sys, gradelastic_env, gradelastic_env.envs.sb3 as m\n"
            "assert 'stable_baselines3' not in sys.modules\n"
            "m.make_vector_env('GradElastic/Push-v0', 2).close()\n"
            "assert 'stable_baselines3' not in sys.modules\n"
            "m.SB3VecEnv\n"
            "assert 'stable_baselines3' in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_missing_sb3_names_the_extra():
    code = ("import sys\n"
            "class Block:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'stable_baselines3':\n"
            "            raise ModuleNotFoundError(name, name=name)\n"
            "sys.meta_path.insert(0, Block())\n"
            "from gradelastic_env.extras import MissingExtra\n"
            "try:\n"
            "    from gradelastic_env.envs.sb3 import SB3VecEnv\n"
            "except MissingExtra as exc:\n"
            "    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert "pip install 'gradelastic_env[train]'" in out.stdout

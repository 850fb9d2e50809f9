"""Smoke tests of agents.train / agents.evaluate with configs/agents/smoke.yaml.

Each training runs in-process for a few hundred steps on the smallest Push mesh.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agents import evaluate as evaluate_mod
from agents import train as train_mod
from agents.config import ConfigError, apply_overrides, parse_schedule, validate_config

ROOT = Path(__file__).resolve().parent.parent
SMOKE = str(ROOT / "configs" / "agents" / "smoke.yaml")
AGENT_CONFIGS = sorted((ROOT / "configs" / "agents").glob("*.yaml"))


def _train(tmp_path, name, *overrides):
    argv = ["--config", SMOKE, "--runs-dir", str(tmp_path), "--run-name", name, "--no-progress",
            *overrides]
    assert train_mod.main(argv) == 0
    return tmp_path / name


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("runs"), "smoke")


def test_smoke_train_writes_a_loadable_run(smoke_run):
    from stable_baselines3 import PPO

    for name in ("config.yaml", "env_info.json", "model.zip", "vecnormalize.pkl",
                 "train_summary.json", "learning_curve.png", "best/best_model.zip",
                 "eval/evaluations.npz"):
        assert (smoke_run / name).exists(), name
    assert list((smoke_run / "checkpoints").glob("model_*_steps.zip"))
    assert list((smoke_run / "monitor").glob("*.monitor.csv"))
    info = json.loads((smoke_run / "env_info.json").read_text())
    assert info["elements"] <= 16 and info["substeps"] >= 1 and info["steps_per_second"] > 0
    model = PPO.load(smoke_run / "model.zip", device="cpu")
    action, _ = model.predict(np.zeros(model.observation_space.shape, np.float32))
    assert action.shape == (2,)
    summary = json.loads((smoke_run / "train_summary.json").read_text())
    assert summary["timesteps_done"] >= 256 and not summary["interrupted"]
    # each evaluation's start (agents.callbacks.TimedEvalCallback), on the Monitor's clock
    evals = np.load(smoke_run / "eval" / "evaluations.npz")
    assert evals["timesteps"].tolist() == [128, 256]
    with open(smoke_run / "monitor" / "train.monitor.csv") as f:
        t_start = json.loads(f.readline()[1:])["t_start"]
    clock = evals["wall_clock"]
    assert clock.shape == (2,) and t_start < clock[0] < clock[1]


def test_evaluate_writes_video_and_json_line(smoke_run, capsys):
    assert evaluate_mod.main([str(smoke_run), "--episodes", "2", "--video", "--video-episodes", "1",
                              "--deterministic"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert result["episodes"] == 2
    for key in ("success_rate", "mean_return", "mean_final_distance"):
        assert math.isfinite(result[key])
    video = Path(result["video"])
    assert video.exists() and video.stat().st_size > 1000
    assert video.parent == smoke_run


@pytest.mark.parametrize("policy", ["random", "zero"])
def test_baselines_use_the_same_seeds(smoke_run, capsys, policy):
    assert evaluate_mod.main([str(smoke_run), "--episodes", "2", "--policy", policy]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["policy"] == policy and result["episodes"] == 2
    if policy == "zero":
        # the circle never moves, so the body stays where it was placed: return 0 + contact
        assert result["success_rate"] == 0.0


def test_scripted_policy_is_shape3ds_and_reaches_its_targets(smoke_run, tmp_path, capsys):
    # a Push run has no scripted press
    with pytest.raises(ValueError, match="scripted"):
        evaluate_mod.evaluate_run(smoke_run, episodes=1, policy="scripted", log=lambda *a: None)
    # a Shape3D run folder (evaluation needs only its config)
    run = tmp_path / "shape3d"
    run.mkdir()
    (run / "config.yaml").write_text("env: GradElastic/Shape3D-v0\nenv_kwargs: {}\n")
    assert evaluate_mod.main([str(run), "--episodes", "3", "--policy", "scripted"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["success_rate"] == 1.0 and "success_by_target" in result


def test_scripted_policy_is_shape_press_rule_on_a_shape_run(tmp_path, capsys):
    """On a Shape-v0 run with the shape_press wrapper, --policy scripted is its press
    rule; it reaches the two-sided kinds of the default family, pressed from opposite
    sides in turn, within the 200 steps (measured: 7 of 8 here, the eighth an
    ellipse_1.5 at IoU 0.879 after four presses; on the whole family 100 of 100 over
    seeds 1000000-1000099); without the wrapper it refuses."""
    from gradelastic_env.envs.shape import TARGETS

    two_sided = [k for k in TARGETS if k.startswith(("ellipse", "squeeze"))]
    assert len(two_sided) == 4
    run = tmp_path / "shape"
    run.mkdir()
    config = "env: GradElastic/Shape-v0\nenv_kwargs: {targets: [%s]}\nwrappers: [%s]\n"
    (run / "config.yaml").write_text(config % (", ".join(two_sided), "shape_frame"))
    with pytest.raises(ValueError, match=r"shape_press"):
        evaluate_mod.evaluate_run(run, episodes=1, policy="scripted", log=lambda *a: None)
    (run / "config.yaml").write_text(config % (", ".join(two_sided), "shape_press"))
    assert evaluate_mod.main([str(run), "--episodes", "8", "--policy", "scripted"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result["success_by_target"]) == set(two_sided)
    assert result["success_rate"] >= 0.75  # measured 0.875


def test_seeds_reproduce_training_at_one_env(tmp_path):
    import torch
    from stable_baselines3 import PPO

    runs = [_train(tmp_path, f"r{i}", "n_envs=1", "eval_freq=0", "checkpoint_freq=0",
                   "--total-timesteps", "128") for i in range(2)]
    params = [PPO.load(r / "model.zip", device="cpu").policy.state_dict() for r in runs]
    for key in params[0]:
        assert torch.equal(params[0][key], params[1][key]), key
    other = _train(tmp_path, "r_other", "n_envs=1", "eval_freq=0", "checkpoint_freq=0",
                   "--total-timesteps", "128", "--seed", "5")
    changed = PPO.load(other / "model.zip", device="cpu").policy.state_dict()
    assert any(not torch.equal(params[0][k], changed[k]) for k in params[0])


def _error(capsys, *argv):
    assert train_mod.main(["--config", SMOKE, "--runs-dir", "/nonexistent", *argv]) == 2
    return capsys.readouterr().err


def test_unknown_algorithm(capsys):
    err = _error(capsys, "algo=dqn_plus")
    assert "algo" in err and "ppo" in err and "sac" in err


def test_unknown_key(capsys):
    err = _error(capsys, "n_step=64")
    assert "'n_step'" in err and "n_steps" in err


def test_unknown_policy_kwarg_and_activation(capsys):
    assert "activation_fn" in _error(capsys, "policy_kwargs.activation_fn=sigmoidish")
    assert "'netarch'" in _error(capsys, "policy_kwargs.netarch=[8]")


@pytest.mark.parametrize("budget", ["0", "-5", "abc", "2.5"])
def test_bad_budget(capsys, budget):
    err = _error(capsys, f"env_kwargs.element_budget={budget}")
    assert "element_budget" in err


def test_budget_below_the_smallest_mesh(capsys):
    err = _error(capsys, "env_kwargs.element_budget=3")
    assert "element_budget" in err and "allowed" in err


def test_budget_and_target_are_exclusive(capsys):
    err = _error(capsys, "target_step_ms=1.0")
    assert "element_budget" in err and "target_step_ms" in err
    err = _error(capsys, "env_kwargs.element_budget=null", "target_step_ms=-1")
    assert "target_step_ms" in err


def test_unknown_scene_keyword(capsys):
    err = _error(capsys, "env_kwargs.stifness=3")
    assert "stifness" in err and "stiffness" in err


def test_schedules_and_overrides():
    assert parse_schedule("learning_rate", 1e-3) == 1e-3
    lin = parse_schedule("learning_rate", "lin_3e-4")
    assert lin(1.0) == pytest.approx(3e-4) and lin(0.5) == pytest.approx(1.5e-4)
    with pytest.raises(ConfigError, match="learning_rate"):
        parse_schedule("learning_rate", "__import__('os')")
    cfg = apply_overrides({"a": {"b": 1}}, ["a.c=[1, 2]", "d=3e-4"])
    assert cfg == {"a": {"b": 1, "c": [1, 2]}, "d": 3e-4}
    with pytest.raises(ConfigError, match="key=value"):
        apply_overrides({}, ["novalue"])


@pytest.mark.parametrize("path", AGENT_CONFIGS, ids=lambda p: p.stem)
def test_provided_configs_validate(path):
    from agents.config import load_config

    raw = load_config(path)
    if raw.get("backend") == "rllib":  # checked against RLlib's own classes: needs Ray
        pytest.importorskip("ray.rllib")
    cfg = validate_config(raw)
    assert cfg["env"].startswith("GradElastic/")


def test_target_step_ms_picks_a_budget():
    from agents.common import budget_for_step_time

    budget, detail = budget_for_step_time("GradElastic/Push-v0", {}, 3.0, log=lambda *a: None)
    assert budget >= 16
    assert detail["predicted_step_ms"] <= 3.0
    assert detail["us_per_vertex_step"] > 0
    with pytest.raises(ConfigError, match="target_step_ms"):
        budget_for_step_time("GradElastic/Push-v0", {}, 1e-6, log=lambda *a: None)


def test_shape_frame_reads_the_action_relative_to_the_body():
    import gymnasium as gym

    import gradelastic_env  # noqa: F401
    from agents.wrappers import ShapeFrame

    env = ShapeFrame(gym.make("GradElastic/Shape-v0"))
    base = env.unwrapped
    env.reset(seed=0)
    c = base.body_centre()
    m0 = base.world.manipulator_position - c
    env.step(np.array([1.0, 0.0], dtype=np.float32))  # +a_in: toward the body
    m1 = base.world.manipulator_position - base.body_centre()
    assert np.linalg.norm(m1) < np.linalg.norm(m0)
    env.reset(seed=0)
    env.step(np.array([0.0, 1.0], dtype=np.float32))  # +a_around: counter-clockwise
    m2 = base.world.manipulator_position - base.body_centre()
    assert m0[0] * m2[1] - m0[1] * m2[0] > 0


@pytest.mark.parametrize("kind", ["flat_0.4", "flat_0.5", "dent_0.7", "dent_0.9"])
def test_shape_frame_puts_a_flattened_side_or_a_dent_at_minus_x(kind):
    """Whatever the orientation drawn, the target frame's x axis is the narrow axis
    and the one-sided target's short side (where the body is pressed in) is at -x:
    the target's radius there (the observation's block at angle pi) is the smaller
    (a third moment's sign, the frame's former rule, put dent_0.9's dent at +x)."""
    import gymnasium as gym

    import gradelastic_env  # noqa: F401
    from agents.wrappers import SHAPE_ANGLES, ShapeFrame

    env = ShapeFrame(gym.make("GradElastic/Shape-v0", targets=[kind]))
    k = SHAPE_ANGLES
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        target_r = obs[12 + k:12 + 2 * k] / 4.0
        assert target_r[k // 2] < target_r[0] - 0.01  # measured: 0.036-0.10 shorter
        assert target_r[k // 2] < target_r[k // 4] and target_r[k // 2] < target_r[3 * k // 4]


def _shape_press_env():
    import gymnasium as gym

    import gradelastic_env  # noqa: F401
    from agents.wrappers import ShapePress

    return ShapePress(gym.make("GradElastic/Shape-v0"))


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def test_shape_press_goes_round_the_body_then_presses_the_chosen_side():
    from gymnasium import spaces

    from agents.wrappers import SHAPE_ANGLES, ShapePressTransform

    env = _shape_press_env()
    base, frame = env.unwrapped, env._frame
    sides = ShapePressTransform.sides
    assert env.action_space == spaces.MultiDiscrete([sides, len(ShapePressTransform.depths)])
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.observation_space.shape[0] == 12 + 2 * SHAPE_ANGLES + 2 * len(base._surface) + 5
    np.testing.assert_array_equal(obs[-5:], 0.0)  # no press yet

    def side():  # the circle's direction from the body's centre, in the target's frame
        return float(np.arctan2(obs[1], obs[0]))

    # the side of the target's frame opposite to the circle: it first goes round
    # without touching the body (the gap stays above half the clearance), one way only
    far = int(np.round(_wrap(side() + np.pi) / (2 * np.pi / sides))) % sides
    phi = 2 * np.pi * far / sides
    gaps, iou0, angles = [], base.iou(), [side()]
    for _ in range(120):
        obs, *_ = env.step(np.array([far, 1]))
        gaps.append(base.manipulator_gap())
        angles.append(side())
        np.testing.assert_allclose(obs[-5:-3], [np.cos(phi), np.sin(phi)], atol=1e-6)
        if abs(_wrap(phi - side())) < frame.turn_window:
            break
    assert abs(_wrap(phi - side())) < frame.turn_window
    assert min(gaps) > 0.5 * frame.clearance
    moves = _wrap(np.diff(angles))
    assert np.all(moves > 0) or np.all(moves < 0)
    # ... then presses there: contact, and the body's outline changes
    for _ in range(30):
        obs, _, terminated, *_ = env.step(np.array([far, 1]))
        if terminated:
            break
    assert base.manipulator_gap() < 0.01
    assert base.iou() != iou0
    assert abs(_wrap(phi - side())) < frame.turn_window


def test_shape_press_holds_a_side_until_the_circle_has_pressed_there():
    """A press taken is kept while the circle goes round (the policy's other sides are
    not followed), the way round too; once the circle has pressed there for `hold`
    steps the next action's side is taken."""
    from agents.wrappers import ShapePressTransform

    env = _shape_press_env()
    frame = env._frame
    sides = ShapePressTransform.sides
    obs, _ = env.reset(seed=3)
    start = float(np.arctan2(obs[1], obs[0]))
    far = int(np.round(_wrap(start + np.pi) / (2 * np.pi / sides))) % sides
    other = (far + 1) % sides
    phi = 2 * np.pi * far / sides
    obs, *_ = env.step(np.array([far, 1]))
    assert obs[-1] == 1.0  # busy: the next side is not taken yet
    way = frame._way[0]
    rng = np.random.default_rng(0)
    for _ in range(120):
        # hesitation between sides, as a sampled policy does: not followed
        obs, *_ = env.step(np.array([rng.integers(sides), 1]))
        np.testing.assert_allclose(obs[-5:-3], [np.cos(phi), np.sin(phi)], atol=1e-6)
        assert frame._way[0] == way
        if frame._pressed[0] >= frame.hold:
            break
    assert frame._pressed[0] == frame.hold
    assert obs[-1] == 0.0  # the press is over: the next side is taken
    assert obs[-2] == np.float32(frame.hold / frame.pressed_scale)
    obs, *_ = env.step(np.array([other, 1]))
    psi = 2 * np.pi * other / sides
    np.testing.assert_allclose(obs[-5:-3], [np.cos(psi), np.sin(psi)], atol=1e-6)
    assert obs[-1] == 1.0 and obs[-2] == 0.0  # a new side: its own count of steps


def test_shape_press_refuses_bad_actions_and_changes_nothing():
    env = _shape_press_env()
    base = env.unwrapped
    env.reset(seed=0)
    env.step(np.array([2, 1]))
    state = (env._frame._side.copy(), env._frame._way.copy(), env._frame._pressed.copy())
    circle = base.world.manipulator_position.copy()
    for bad in ([8, 1], [-1, 0], [0, 3], [1.5, 0], [np.nan, 0]):
        with pytest.raises(ValueError, match=r"side in 0\.\.7 and depth in 0\.\.2"):
            env.step(np.array(bad))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    for before, after in zip(state, (env._frame._side, env._frame._way, env._frame._pressed)):
        np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(base.world.manipulator_position, circle)
    env.step(np.array([2.0, 1.0]))  # integer-valued floats (a zero policy's) are fine


def test_native_vec_env_trains_the_same_model_as_dummy_vec_env(tmp_path, capsys):
    """vec_env: native (the SB3 adapter over gym.make_vec, the wrappers' vector forms,
    VecMonitor) and DummyVecEnv (single envs, single wrappers, Monitor) see the same
    observations from the same seeds, so PPO learns the same parameters."""
    import torch
    from stable_baselines3 import PPO

    common = ("n_envs=2", "wrappers=[goal_frame]", "eval_freq=0", "checkpoint_freq=0",
              "--total-timesteps", "128")
    native = _train(tmp_path, "native", "vec_env=native", *common)
    out = capsys.readouterr().out
    assert "vec_env native" in out and "vectorization_mode='vector_entry_point'" in out
    summary = json.loads((native / "train_summary.json").read_text())
    assert summary["vec_env"] == "native" and summary["vectorization_mode"] == "vector_entry_point"
    assert [p.name for p in (native / "monitor").glob("*.monitor.csv")] == ["train.monitor.csv"]
    dummy = _train(tmp_path, "dummy", "vec_env=DummyVecEnv", *common)
    a = PPO.load(native / "model.zip", device="cpu").policy.state_dict()
    b = PPO.load(dummy / "model.zip", device="cpu").policy.state_dict()
    for key in a:
        assert torch.equal(a[key], b[key]), key  # the same bits (measured: 0 difference)


def test_unknown_vec_env(capsys):
    err = _error(capsys, "vec_env=RayVecEnv")
    assert "vec_env" in err and "native" in err and "SubprocVecEnv" in err


def test_native_vec_env_takes_the_vector_entry_point_once_registered(tmp_path, capsys,
                                                                      batch_push_id):
    env_id, calls = batch_push_id
    run = _train(tmp_path, "entry", f"env={env_id}", "eval_freq=0", "checkpoint_freq=0",
                 "--total-timesteps", "64")
    assert "vectorization_mode='vector_entry_point'" in capsys.readouterr().out
    assert [c[0] for c in calls] == [2]  # the training env's two copies
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["vectorization_mode"] == "vector_entry_point"


def test_rllib_backend_without_ray_names_the_extra(tmp_path, capsys):
    """Where Ray is not installed (the main venv), an RLlib config or run folder says
    which extra brings it instead of failing on an import."""
    import importlib.util

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed here (tests/test_rllib.py covers the backend)")
    config = str(ROOT / "configs" / "agents" / "push_rllib.yaml")
    assert train_mod.main(["--config", config, "--runs-dir", str(tmp_path)]) == 2
    assert "pip install 'gradelastic_env[distributed]'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
    run = tmp_path / "rllib_run"
    run.mkdir()
    (run / "config.yaml").write_text((ROOT / "configs" / "agents" / "push_rllib.yaml").read_text())
    (run / "model").mkdir()
    assert evaluate_mod.main([str(run), "--episodes", "1"]) == 2
    assert "pip install 'gradelastic_env[distributed]'" in capsys.readouterr().err


def test_a_second_interrupt_while_the_model_is_saved_is_held_and_the_save_finishes():
    # `timeout -s INT` (or a second Ctrl-C) can deliver SIGINT again right after the
    # first: it used to raise inside model.save and leave the run without a model
    import os
    import signal
    import time

    from agents.common import SaveOnInterrupt

    logs, saved = [], []
    before = signal.getsignal(signal.SIGINT)
    with SaveOnInterrupt(logs.append) as run:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)  # the handler raises at the next bytecode, long before this ends
    assert run.interrupted
    os.kill(os.getpid(), signal.SIGINT)  # between the training block and the save
    with run.saving():
        os.kill(os.getpid(), signal.SIGTERM)
        saved.append("model")
    assert saved == ["model"]
    assert sum("still saving" in line for line in logs) == 2
    assert signal.getsignal(signal.SIGINT) is before  # the handlers from before the run


def test_without_an_interrupt_the_handlers_are_back_after_the_training_block():
    import signal

    from agents.common import SaveOnInterrupt

    before = signal.getsignal(signal.SIGINT)
    with SaveOnInterrupt(lambda line: None) as run:
        assert signal.getsignal(signal.SIGINT) is not before
    assert not run.interrupted
    assert signal.getsignal(signal.SIGINT) is before
    with run.saving():
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before

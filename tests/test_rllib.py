"""The RLlib backend (backend: rllib): two iterations with two env runners on a local
Ray instance that the tests start and stop, the run folder, and evaluation.

Ray RLlib is the optional ``[distributed]`` extra, installed in its own venv
(``.venv-rllib``, see the Makefile): where it is missing, the module is skipped.
"""

from __future__ import annotations

import csv
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

from agents import evaluate as evaluate_mod  # noqa: E402
from agents import train as train_mod  # noqa: E402
from agents.config import ConfigError, load_config, validate_config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = str(ROOT / "configs" / "agents" / "push_rllib.yaml")
EPISODE = 20  # steps: short episodes, so that some end within the two iterations
FRAGMENT = 32  # steps per copy and iteration; not a multiple of EPISODE, so episodes span samples
# push_rllib.yaml, made small: 2 env runners x 2 copies x 32 steps = 128 steps an iteration
SMALL = (
    "env_kwargs.element_budget=16", f"env_kwargs.max_episode_steps={EPISODE}",
    "num_env_runners=2", "num_envs_per_env_runner=2", f"rollout_fragment_length={FRAGMENT}",
    "train_batch_size_per_learner=128", "minibatch_size=64", "num_epochs=2",
    "model.fcnet_hiddens=[16,16]", "total_timesteps=256", "eval_freq=128", "eval_episodes=2",
    "checkpoint_freq=128",
)


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance of 2 CPUs for this module (never a cluster), stopped after."""
    from agents.rllib_train import runtime_env

    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning",
             runtime_env=runtime_env())
    yield
    ray.shutdown()


def _train(tmp_path, name, *overrides):
    return train_mod.main(["--config", CONFIG, "--runs-dir", str(tmp_path), "--run-name", name,
                           "--no-progress", *SMALL, *overrides])


@pytest.fixture(scope="module")
def run(local_ray, tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    assert _train(runs, "rllib") == 0
    return runs / "rllib"


def test_two_iterations_on_two_env_runners_stepping_the_native_batch(run):
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["backend"] == "rllib" and summary["iterations"] == 2
    assert summary["timesteps_done"] == 256 and not summary["interrupted"]
    assert summary["ray"] == "the running Ray instance"
    runners = summary["env_runners"]
    assert [(r["env"], r["num_envs"]) for r in runners] == [("PushVectorEnv", 2)] * 2
    assert len({r["pid"] for r in runners}) == 2  # two actors, not the driver
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["backend"] == "rllib" and cfg["num_env_runners"] == 2


def test_run_folder_has_the_sb3_layout_with_rllib_checkpoints(run):
    for name in ("config.yaml", "env_info.json", "train_summary.json", "learning_curve.png",
                 "progress.csv", "model/rllib_checkpoint.json",
                 "best/best_model/rllib_checkpoint.json", "eval/evaluations.npz",
                 "monitor/train.monitor.csv"):
        assert (run / name).exists(), name
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "model_128_steps", "model_256_steps"]
    assert not (run / "best" / "candidate").exists()
    evals = np.load(run / "eval" / "evaluations.npz")
    assert evals["timesteps"].tolist() == [128, 256]
    assert evals["results"].shape == evals["ep_lengths"].shape == evals["successes"].shape == (2, 2)
    assert np.all(evals["ep_lengths"] <= EPISODE)
    with open(run / "monitor" / "train.monitor.csv") as f:
        t_start = json.loads(f.readline()[1:])["t_start"]
    assert evals["wall_clock"].shape == (2,) and t_start < evals["wall_clock"][0] < evals["wall_clock"][1]


def test_logged_metrics(run):
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["timesteps"]) for r in rows] == [128, 256]
    for r in rows:
        for key in ("policy_loss", "vf_loss", "entropy", "lr", "fps"):
            assert np.isfinite(float(r[key])), key
    # lin_6e-4: 6e-4 at step 0, down to 0 at total_timesteps = 256 (RLlib's piecewise
    # schedule over the steps sampled before each update: 128, 256)
    assert [float(r["lr"]) for r in rows] == pytest.approx([3e-4, 0.0], abs=1e-12)
    with open(run / "monitor" / "train.monitor.csv") as f:
        assert json.loads(f.readline()[1:])["env_id"] == "GradElastic/Push-v0"
        episodes = list(csv.DictReader(f))
    # 4 copies x 64 steps, episodes of 20 steps (the reset step is not one): 3 each; the
    # one ending at step 40 spans both samples and is whole, not its last chunk
    assert len(episodes) == 12 == int(rows[-1]["episodes"])
    assert [int(e["l"]) for e in episodes] == [EPISODE] * 12
    assert all(np.isfinite(float(e["r"])) for e in episodes)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb" / "run_1"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/success_rate", "time/fps", "train/value_loss",
            "train/learning_rate", "eval/mean_reward", "eval/success_rate"} <= tags
    assert [e.step for e in acc.Scalars("eval/mean_reward")] == [128, 256]
    means = [e.value for e in acc.Scalars("rollout/ep_rew_mean")]
    assert means[-1] == pytest.approx(np.mean([float(e["r"]) for e in episodes]), rel=1e-5)


def test_evaluate_loads_the_checkpoint(run, capsys):
    for model in ("final", "best"):
        assert evaluate_mod.main([str(run), "--episodes", "2", "--deterministic",
                                  "--model", model]) == 0
        result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0
        assert result["mean_length"] <= EPISODE and np.isfinite(result["mean_return"])
    # deterministic twice: the same episodes
    assert evaluate_mod.main([str(run), "--episodes", "2", "--deterministic"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert evaluate_mod.main([str(run), "--episodes", "2", "--deterministic"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == again


def test_policy_is_the_filtered_observation_through_the_module_mode(run):
    """RLlibPolicy: the checkpoint's MeanStdFilter statistics, frozen, then the mean of
    the module's Gaussian (its mode) for deterministic actions, clipped to [-1, 1]."""
    import torch
    from ray.rllib.utils.filter import RunningStat

    from agents.common import make_env
    from agents.rllib_policy import FILTER_PATH, RLlibPolicy

    env = make_env("GradElastic/Push-v0", wrappers=["goal_frame"], element_budget=16)
    policy = RLlibPolicy(run / "model", env.observation_space, env.action_space)
    with open(run / "model" / FILTER_PATH / "state.pkl", "rb") as f:
        stats = RunningStat.from_state(pickle.load(f)[None]["running_stats"][0])
    assert stats.num_pushes >= 256  # every sampled observation of both runners, merged
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        expected = np.clip((obs - stats.mean) / (stats.std + 1e-8), -10.0, 10.0)
        filtered = policy.filter(obs)
        assert np.allclose(filtered, expected, atol=1e-5)  # float32 of the float64 stats
        assert np.array_equal(policy.filter(obs), filtered)  # frozen: evaluating does not update
        out = policy.module.forward_inference({"obs": torch.from_numpy(filtered[None])})
        mean = out["action_dist_inputs"][0, :2].numpy()
        assert np.allclose(policy(obs, deterministic=True), np.clip(mean, -1.0, 1.0), atol=1e-6)
    env.close()


def test_spread_seeds_gives_each_copy_of_each_runner_its_own_seed():
    from agents.rllib_env import SpreadSeeds

    def first_obs(seed):
        env = gym.make("GradElastic/Push-v0", element_budget=16)
        obs, _ = env.reset(seed=seed)
        env.close()
        return obs

    run_seed, n = 7, 3
    for runner, first in ((2, run_seed + n), (1, run_seed), (0, run_seed)):  # 0: the driver
        env = SpreadSeeds(gym.make_vec("GradElastic/Push-v0", num_envs=n, element_budget=16),
                          run_seed)
        obs, _ = env.reset(seed=run_seed + runner)  # what RLlib passes env runner `runner`
        for j in range(n):
            assert np.array_equal(obs[j], first_obs(first + j))
        env.close()


def test_too_many_env_runners_for_the_cluster_is_refused(local_ray, tmp_path, capsys):
    assert _train(tmp_path, "big", "num_env_runners=3", "train_batch_size_per_learner=192") == 2
    err = capsys.readouterr().err
    assert "num_env_runners x num_cpus_per_env_runner = 3 x 1 = 3 CPUs" in err and "has 2" in err
    assert not (tmp_path / "big").exists()  # refused before anything is written


@pytest.mark.parametrize("override, message", [
    ("vec_env=native", "unknown config key(s) 'vec_env' for backend rllib"),
    ("model.fcnet_hidden=[8]", "unknown model key(s) 'fcnet_hidden'"),
    ("model.fcnet_activation=sigmoidal", "model.fcnet_activation"),
    ("algo=sac", "algo must be ppo for backend rllib"),
    ("normalize.clip=3", "unknown normalize key(s) 'clip'"),
    ("rollout_fragment_length=0", "rollout_fragment_length must be 'auto' or an integer >= 1"),
    ("lr=fast_1e-3", "lr must be a number or a schedule"),
    ("train_batch_size_per_learner=1000", "RLlib rejects the config"),
])
def test_config_mistakes_name_the_key(override, message):
    from agents.config import apply_overrides

    with pytest.raises(ConfigError) as exc:
        validate_config(apply_overrides(load_config(CONFIG), [override]))
    assert message in str(exc.value)


def test_address_is_refused_for_an_sb3_config(tmp_path, capsys):
    smoke = str(ROOT / "configs" / "agents" / "smoke.yaml")
    assert train_mod.main(["--config", smoke, "--runs-dir", str(tmp_path), "--no-progress",
                           "--address", "127.0.0.1:6379"]) == 2
    assert "--address is for configs with backend: rllib" in capsys.readouterr().err


def test_an_address_where_nothing_listens_fails_fast():
    """--address HOST:PORT with no Ray there: a ConfigError naming the address (ray.init
    itself retries for minutes)."""
    import socket

    from agents.rllib_train import _reachable

    with socket.socket() as s:  # a port that was free a moment ago, on this machine
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match=f"Ray address 127.0.0.1:{port}: nothing answers there"):
        _reachable(f"127.0.0.1:{port}")
    with socket.socket() as s:  # something listening: passes
        s.bind(("127.0.0.1", 0))
        s.listen()
        _reachable(f"127.0.0.1:{s.getsockname()[1]}")
    _reachable("auto")  # Ray's own forms are left to Ray

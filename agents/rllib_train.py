"""Train with Ray RLlib (``backend: rllib``) into the run folder the SB3 backend writes.

:func:`train_rllib` connects to Ray (the instance the caller started; else the
cluster at ``address`` or ``RAY_ADDRESS``; else a new local instance), builds the
PPO Algorithm of :func:`agents.rllib_config.algorithm_config` and calls
``algo.train()`` until ``total_timesteps`` env steps were sampled. One
iteration: every env runner (a Ray actor, on any node of the cluster) samples
``rollout_fragment_length`` steps of its native batch, the Learner (in this
process) updates the module, and the new weights and the merged observation-filter
statistics go back to the env runners. The run folder holds, as for SB3:

- ``config.yaml``, ``env_info.json``, ``train_summary.json``, ``learning_curve.png``;
- ``monitor/train.monitor.csv``: every training episode (``r``, ``l``, ``t``,
  ``is_success``; ``t`` is the end of the iteration that returned it);
- ``tb/run_1/``: TensorBoard scalars under SB3's names (``rollout/ep_rew_mean``,
  ``rollout/success_rate`` over the last 100 episodes, ``time/fps``, ``train/*``
  from the Learner, ``eval/*``); also ``progress.csv``, one row per iteration;
- ``model/`` (the final Algorithm checkpoint), ``checkpoints/model_<N>_steps/``
  every ``checkpoint_freq`` steps, ``best/best_model/`` (the best evaluation's) and
  ``eval/evaluations.npz`` (the EvalCallback's arrays, and ``wall_clock``: when each
  evaluation started, in Unix seconds): every ``eval_freq`` steps,
  ``eval_episodes`` deterministic episodes on a single env in this process
  (episode ``i`` reset with seed ``seed + 10000 + i``), through
  :class:`agents.rllib_policy.RLlibPolicy`, as ``agents.evaluate`` runs them.

Ctrl-C (or SIGTERM) stops training and saves the model first.
"""

from __future__ import annotations

import collections
import csv
import json
import math
import os
import shutil
import socket
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .config import ConfigError

__all__ = ["train_rllib", "connect", "runtime_env", "evaluate_checkpoint"]

EVAL_SEED_OFFSET = 10_000
MONITOR_FIELDS = ("r", "l", "t", "is_success")
PROGRESS_FIELDS = ("iteration", "timesteps", "time_s", "fps", "episodes", "ep_rew_mean",
                   "ep_len_mean", "success_rate", "policy_loss", "vf_loss", "entropy",
                   "mean_kl", "vf_explained_var", "lr", "sample_s", "learn_s")
# Learner results -> SB3's TensorBoard names
LEARNER_SCALARS = {
    "total_loss": "train/loss",
    "policy_loss": "train/policy_gradient_loss",
    "vf_loss": "train/value_loss",
    "entropy": "train/entropy",
    "mean_kl_loss": "train/approx_kl",
    "vf_explained_var": "train/explained_variance",
    "default_optimizer_learning_rate": "train/learning_rate",
}


def runtime_env() -> dict[str, Any]:
    """The job's runtime env: the ``agents`` package shipped to every worker."""
    return {"py_modules": [str(Path(__file__).resolve().parent)]}


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast when nothing listens at ``HOST:PORT`` (``ray.init`` would retry for
    minutes); other forms (``auto``, ``ray://...``) are left to Ray."""
    host, sep, port = address.rpartition(":")
    if not sep or "://" in address or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(f"Ray address {address}: nothing answers there ({exc}); start a cluster "
                          "with `ray start --head --port=PORT` on the head node, or leave "
                          "--address and RAY_ADDRESS out for a local instance") from None


def connect(address: str | None = None) -> tuple[bool, str]:
    """Make sure Ray is running here: ``(started, where)``.

    A Ray instance this process already joined is used as it is (``started`` is
    False: the caller stops it). Otherwise ``address`` (``HOST:PORT`` of a running
    cluster's head, or ``auto``), else ``$RAY_ADDRESS``, else a new local instance
    (``address="local"``: never a cluster that happens to run on this machine).
    The ``agents`` package travels to the workers with the job
    (``runtime_env={"py_modules": [...]}``); ``gradelastic_env`` and its
    dependencies must be installed on every node.
    """
    import ray

    if ray.is_initialized():
        return False, "the running Ray instance"
    target = address or os.environ.get("RAY_ADDRESS") or "local"
    kwargs: dict[str, Any] = {"runtime_env": runtime_env(), "logging_level": "warning"}
    if target == "local":
        kwargs["include_dashboard"] = False
    else:
        _reachable(target)
    try:
        ray.init(address=target, **kwargs)
    except ConnectionError as exc:
        raise ConfigError(f"Ray address {target}: no Ray cluster there ({exc}); start one with "
                          "`ray start --head` or leave --address out for a local instance") from None
    where = "a new local Ray instance" if target == "local" else f"the Ray cluster at {target}"
    return True, where


def _check_resources(cfg) -> dict[str, Any]:
    """Fail (rather than wait forever) when the cluster cannot place the env runners."""
    import ray

    resources = ray.cluster_resources()
    cpus = float(resources.get("CPU", 0.0))
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    need = cfg["num_env_runners"] * cfg["num_cpus_per_env_runner"]
    if need > cpus:
        raise ConfigError(
            f"num_env_runners x num_cpus_per_env_runner = {cfg['num_env_runners']} x "
            f"{cfg['num_cpus_per_env_runner']} = {need} CPUs, but the Ray cluster has {cpus:g}; "
            f"allowed: num_env_runners <= {int(cpus // cfg['num_cpus_per_env_runner'])}"
        )
    return {"ray_nodes": len(nodes), "ray_cpus": cpus}


def _runner_report(algo) -> list[dict[str, Any]]:
    """Where each env runner runs and what it steps."""
    def describe(runner):
        import ray

        env = runner.env
        return {"node_ip": ray.util.get_node_ip_address(), "pid": os.getpid(),
                "env": type(env.unwrapped).__name__, "num_envs": int(env.num_envs)}

    group = algo.env_runner_group
    if algo.config.num_env_runners == 0:
        return group.foreach_env_runner(describe, local_env_runner=True)
    return group.foreach_env_runner(describe, local_env_runner=False)


def evaluate_checkpoint(path, cfg, episodes: int, seed: int):
    """``episodes`` deterministic episodes of the checkpoint's policy on a single env:
    arrays of returns, lengths and successes."""
    from .common import make_env
    from .rllib_policy import RLlibPolicy

    env = make_env(cfg["env"], wrappers=cfg["wrappers"], **cfg["env_kwargs"])
    try:
        policy = RLlibPolicy(path, env.observation_space, env.action_space)
        returns, lengths, successes = [], [], []
        for i in range(episodes):
            obs, info = env.reset(seed=seed + i)
            ret, length, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs, deterministic=True))
                ret += float(reward)
                length += 1
                done = terminated or truncated
            returns.append(ret)
            lengths.append(length)
            successes.append(bool(info.get("is_success", False)))
    finally:
        env.close()
    return np.array(returns), np.array(lengths), np.array(successes)


class _Logs:
    """The run's Monitor file, progress.csv and TensorBoard writer."""

    def __init__(self, run_dir: Path, env_id: str, log):
        (run_dir / "monitor").mkdir(parents=True, exist_ok=True)
        self.t_start = time.time()
        self._monitor = open(run_dir / "monitor" / "train.monitor.csv", "w", newline="")
        self._monitor.write("#" + json.dumps({"t_start": self.t_start, "env_id": env_id}) + "\n")
        self.monitor = csv.DictWriter(self._monitor, fieldnames=MONITOR_FIELDS)
        self.monitor.writeheader()
        self._progress = open(run_dir / "progress.csv", "w", newline="")
        self.progress = csv.DictWriter(self._progress, fieldnames=PROGRESS_FIELDS)
        self.progress.writeheader()
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            log("tensorboard is not installed: no TensorBoard logs (pip install tensorboard)")
        else:
            self.tb = SummaryWriter(str(run_dir / "tb" / "run_1"))

    def scalar(self, name, value, step):
        if self.tb is not None and value is not None and math.isfinite(value):
            self.tb.add_scalar(name, value, step)

    def flush(self):
        self._monitor.flush()
        self._progress.flush()
        if self.tb is not None:
            self.tb.flush()

    def close(self):
        self._monitor.close()
        self._progress.close()
        if self.tb is not None:
            self.tb.close()


def _number(value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _episodes(runner_results) -> list[dict[str, Any]]:
    """The episodes :class:`agents.rllib_env.EpisodeStats` logged in one iteration.
    RLlib's ``item_series`` result is a list of the items, the item itself when
    there is one, and missing (or NaN) when there is none."""
    items = runner_results.get("episodes", [])
    if isinstance(items, dict):
        return [items]
    if not isinstance(items, list):
        return []
    return items


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import TqdmExperimentalWarning

    warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    from tqdm.rich import tqdm

    return tqdm(total=total)


def train_rllib(cfg: dict[str, Any], env_info: dict[str, Any], run_dir: Path, address=None,
                progress: bool = True, log=print) -> dict[str, Any]:
    import ray
    import torch

    from .rllib_config import algorithm_config

    torch.set_num_threads(cfg["torch_threads"])
    run_dir = Path(run_dir)
    started, where = connect(address)
    algo = None
    try:
        cluster = _check_resources(cfg)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        (run_dir / "env_info.json").write_text(json.dumps(env_info, indent=2))
        algo = algorithm_config(cfg).build_algo()
        runners = _runner_report(algo)
        log(f"ray: {where} ({cluster['ray_nodes']} node(s), {cluster['ray_cpus']:g} CPUs); "
            f"learner in this process (pid {os.getpid()})")
        for i, r in enumerate(runners):
            log(f"env runner {i + 1}: {r['env']} with {r['num_envs']} copies "
                f"(vectorization_mode='vector_entry_point') on {r['node_ip']}, pid {r['pid']}")
        summary = _loop(algo, cfg, run_dir, progress, log)
        summary.update({"ray": where, **cluster, "env_runners": runners,
                        "ray_version": ray.__version__})
    finally:
        if algo is not None:
            logdir = Path(algo.logdir)
            algo.stop()
            # Algorithm (a Tune Trainable) makes a log folder under ~/ray_results even
            # outside Tune; everything went to the run folder, so drop it if empty
            if logdir.is_dir() and not any(logdir.iterdir()):
                logdir.rmdir()
        if started:
            ray.shutdown()
    (run_dir / "train_summary.json").write_text(json.dumps(summary, indent=2))
    try:
        from .plot import plot_run

        plot_run(run_dir)
    except Exception as exc:  # a plot must never lose a trained model
        log(f"learning-curve plot failed: {exc}")
    return summary


def _loop(algo, cfg, run_dir: Path, progress: bool, log) -> dict[str, Any]:
    from .common import SaveOnInterrupt

    logs = _Logs(run_dir, cfg["env"], log)
    recent = collections.deque(maxlen=100)  # (return, length, success), as SB3's ep_info_buffer
    # wall_clock: when each evaluation started (Unix seconds), as agents.callbacks keeps it
    evals: dict[str, list] = {"timesteps": [], "results": [], "ep_lengths": [], "successes": [],
                              "wall_clock": []}
    best_reward = -math.inf
    steps, iteration, n_episodes = 0, 0, 0
    total = cfg["total_timesteps"]
    bar = _progress_bar(total, progress)

    def save(path: Path) -> Path:
        if path.exists():
            shutil.rmtree(path)
        algo.save_to_path(str(path.resolve()))
        return path

    def evaluate(steps):
        nonlocal best_reward
        started = time.time()
        candidate = save(run_dir / "best" / "candidate")
        r, lengths, ok = evaluate_checkpoint(candidate, cfg, cfg["eval_episodes"],
                                             cfg["seed"] + EVAL_SEED_OFFSET)
        for key, value in zip(("timesteps", "results", "ep_lengths", "successes", "wall_clock"),
                              (steps, r, lengths, ok, started)):
            evals[key].append(value)
        (run_dir / "eval").mkdir(exist_ok=True)
        np.savez(run_dir / "eval" / "evaluations.npz", **{k: np.array(v) for k, v in evals.items()})
        logs.scalar("eval/mean_reward", r.mean(), steps)
        logs.scalar("eval/mean_ep_length", lengths.mean(), steps)
        logs.scalar("eval/success_rate", ok.mean(), steps)
        if r.mean() > best_reward:
            best_reward = r.mean()
            best = run_dir / "best" / "best_model"
            if best.exists():
                shutil.rmtree(best)
            candidate.rename(best)
        else:
            shutil.rmtree(candidate)

    start = time.perf_counter()
    with SaveOnInterrupt(log) as run:
        try:
            while steps < total:
                result = algo.train()
                iteration += 1
                before, steps = steps, int(result["num_env_steps_sampled_lifetime"])
                elapsed = time.perf_counter() - start
                runner_results = result.get("env_runners", {})
                t = round(time.time() - logs.t_start, 6)
                for e in _episodes(runner_results):
                    logs.monitor.writerow({"r": round(e["r"], 6), "l": e["l"], "t": t,
                                           "is_success": e["is_success"]})
                    recent.append((e["r"], e["l"], e["is_success"]))
                    n_episodes += 1
                learner = result.get("learners", {}).get("default_policy", {})
                timers = result.get("timers", {})
                row = {
                    "iteration": iteration, "timesteps": steps, "time_s": round(elapsed, 3),
                    "fps": steps / elapsed if elapsed > 0 else None, "episodes": n_episodes,
                    "ep_rew_mean": float(np.mean([e[0] for e in recent])) if recent else None,
                    "ep_len_mean": float(np.mean([e[1] for e in recent])) if recent else None,
                    "success_rate": float(np.mean([e[2] for e in recent])) if recent else None,
                    "policy_loss": _number(learner.get("policy_loss")),
                    "vf_loss": _number(learner.get("vf_loss")),
                    "entropy": _number(learner.get("entropy")),
                    "mean_kl": _number(learner.get("mean_kl_loss")),
                    "vf_explained_var": _number(learner.get("vf_explained_var")),
                    "lr": _number(learner.get("default_optimizer_learning_rate")),
                    "sample_s": _number(timers.get("env_runner_sampling_timer")),
                    "learn_s": _number(timers.get("learner_update_timer")),
                }
                logs.progress.writerow(row)
                for key, name in (("ep_rew_mean", "rollout/ep_rew_mean"),
                                  ("ep_len_mean", "rollout/ep_len_mean"),
                                  ("success_rate", "rollout/success_rate"), ("fps", "time/fps")):
                    logs.scalar(name, row[key], steps)
                for key, name in LEARNER_SCALARS.items():
                    logs.scalar(name, _number(learner.get(key)), steps)
                freq = cfg["checkpoint_freq"]
                if freq > 0 and steps // freq > before // freq:
                    save(run_dir / "checkpoints" / f"model_{steps}_steps")
                freq = cfg["eval_freq"]
                if freq > 0 and steps // freq > before // freq:
                    evaluate(steps)
                logs.flush()
                if bar is not None:
                    bar.update(min(steps, total) - bar.n)
        finally:
            if bar is not None:
                bar.close()
            logs.close()
    wall = time.perf_counter() - start
    with run.saving():
        save(run_dir / "model")
    return {
        "env": cfg["env"],
        "algo": cfg["algo"],
        "backend": "rllib",
        "seed": cfg["seed"],
        "total_timesteps": total,
        "timesteps_done": steps,
        "iterations": iteration,
        "train_seconds": wall,
        "train_steps_per_second": steps / wall if wall > 0 else None,
        "interrupted": run.interrupted,
        "num_env_runners": cfg["num_env_runners"],
        "num_envs_per_env_runner": cfg["num_envs_per_env_runner"],
        "vectorization_mode": "vector_entry_point",
        "best_model": str(run_dir / "best" / "best_model") if evals["timesteps"] else None,
    }

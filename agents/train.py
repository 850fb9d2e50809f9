"""Train an SB3 or RLlib agent on a GradElastic environment.

    python -m agents.train --config configs/agents/push_ppo.yaml [key=value ...]
        [--total-timesteps N] [--seed N] [--runs-dir runs] [--no-progress]
        [--address HOST:PORT]

A config with ``backend: rllib`` (e.g. ``configs/agents/push_rllib.yaml``) trains
with Ray RLlib instead (:mod:`agents.rllib_train`: env runners stepping the native
batch, on a local Ray instance, or on the running cluster at ``--address`` or
``$RAY_ADDRESS``) into the same run-folder layout; the rest of this text is the
SB3 backend's.

Top to bottom: read the YAML config and the overrides (``n_envs=4``,
``env_kwargs.element_budget=40``, ``policy_kwargs.net_arch=[64,64]``), validate
them, fix the element budget (given, or from ``target_step_ms`` by measuring this
machine), probe the env's speed, build the vectorised and normalised training
env and an evaluation env (``vec_env: native``, the default: the env's vector
batch from ``gym.make_vec``, sync while the id registers no vector entry point,
under :class:`gradelastic_env.envs.sb3.SB3VecEnv` with the wrappers' vector forms
and a VecMonitor; ``DummyVecEnv`` / ``SubprocVecEnv``: SB3's own over single
envs), train with checkpoints, an evaluation callback (best model; it also records when
each evaluation started, :class:`agents.callbacks.TimedEvalCallback`), TensorBoard
logs and a progress bar, then save the model, the VecNormalize statistics, a
summary and the learning-curve plot into

    runs/<env>__<config>__<seed>__<time>/

Ctrl-C stops training and saves the model first. Config mistakes exit with
status 2 and a message naming the key and the allowed values.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from .config import (
    ConfigError,
    algorithm_kwargs,
    apply_overrides,
    load_config,
    policy_kwargs,
    validate_config,
)

__all__ = ["main", "train", "resolve"]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="YAML file under configs/agents/")
    p.add_argument("overrides", nargs="*", help="key=value overrides (values are YAML)")
    p.add_argument("--total-timesteps", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--runs-dir", default="runs", help="parent folder of the run folder")
    p.add_argument("--run-name", default=None, help="run folder name (default: generated)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (0, 1, 2)")
    p.add_argument("--address", default=None,
                   help="backend rllib: HOST:PORT of a running Ray cluster's head (default: "
                        "$RAY_ADDRESS, else a new local Ray instance)")
    return p.parse_args(argv)


def resolve(config_path: str, overrides: list[str], total_timesteps=None, seed=None,
            log=print) -> tuple[dict[str, Any], dict[str, Any]]:
    """Validated config with the element budget fixed, and the env's probe results."""
    from .common import budget_for_step_time, probe_env

    raw = apply_overrides(load_config(config_path), overrides)
    if total_timesteps is not None:
        raw["total_timesteps"] = total_timesteps
    if seed is not None:
        raw["seed"] = seed
    cfg = validate_config(raw)
    env_info: dict[str, Any] = {}
    if cfg["target_step_ms"] is not None:
        budget, detail = budget_for_step_time(cfg["env"], cfg["env_kwargs"], cfg["target_step_ms"],
                                              log=log)
        cfg["env_kwargs"]["element_budget"] = budget
        env_info["budget_from_target"] = detail
    env_info.update(probe_env(cfg["env"], cfg["env_kwargs"]))
    env_info["budget"] = cfg["env_kwargs"].get("element_budget")
    return cfg, env_info


def _make_native(cfg, n_envs, seed, monitor_dir=None, log=None):
    """The adapter over ``gym.make_vec`` (the vector entry point, or sync while the id
    registers none), the wrappers' vector forms, and SB3's VecMonitor."""
    from stable_baselines3.common.vec_env import VecMonitor

    from gradelastic_env.envs.sb3 import make_sb3_vec_env

    from .config import observation_wrappers
    from .wrappers import VECTOR_WRAPPERS

    wrappers = [VECTOR_WRAPPERS[w] for w in cfg["wrappers"]] + observation_wrappers(cfg)[1]
    venv = make_sb3_vec_env(cfg["env"], n_envs, seed=seed, vector_wrappers=wrappers,
                            **cfg["env_kwargs"])
    if log is not None:
        if venv.vectorization_mode == "vector_entry_point":
            log(f"vec_env native: {n_envs} copies in {cfg['env']}'s own vector batch "
                "(vectorization_mode='vector_entry_point') under the SB3 adapter")
        else:
            log(f"vec_env native: {cfg['env']} registers no vector entry point; using gymnasium's "
                f"SyncVectorEnv (vectorization_mode='{venv.vectorization_mode}') under the SB3 adapter")
    filename = None
    if monitor_dir is not None:
        Path(monitor_dir).mkdir(parents=True, exist_ok=True)
        filename = str(Path(monitor_dir) / "train")  # train.monitor.csv, all copies
    return VecMonitor(venv, filename=filename, info_keywords=("is_success",))


def _make_vec(cfg, n_envs, seed, monitor_dir=None, training=True, log=None):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from .common import make_env
    from .config import observation_wrappers

    if cfg["vec_env"] == "native":
        venv = _make_native(cfg, n_envs, seed, monitor_dir, log)
    else:
        vec_cls = SubprocVecEnv if (cfg["vec_env"] == "SubprocVecEnv" and n_envs > 1) else DummyVecEnv
        venv = make_vec_env(
            functools.partial(make_env, cfg["env"], wrappers=tuple(cfg["wrappers"]),
                              observation=tuple(observation_wrappers(cfg)[0])),
            n_envs=n_envs,
            seed=seed,
            env_kwargs=cfg["env_kwargs"],
            monitor_dir=str(monitor_dir) if monitor_dir else None,
            monitor_kwargs={"info_keywords": ("is_success",)},
            vec_env_cls=vec_cls,
        )
    norm = cfg["normalize"]
    if norm:
        kw = dict(norm) if isinstance(norm, dict) else {}
        kw.setdefault("gamma", cfg.get("gamma", 0.99))
        if not training:
            kw.update(training=False, norm_reward=False)
        venv = VecNormalize(venv, **kw)
    return venv


def _tensorboard_dir(run_dir: Path, log=print):
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        log("tensorboard is not installed: no TensorBoard logs (pip install tensorboard)")
        return None
    return str(run_dir / "tb")


def train(cfg: dict[str, Any], env_info: dict[str, Any], run_dir: Path, progress: bool = True,
          verbose: int = 0, log=print) -> dict[str, Any]:
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from .callbacks import TimedEvalCallback
    from .common import SaveOnInterrupt
    from .config import _algorithms

    torch.set_num_threads(cfg["torch_threads"])
    set_random_seed(cfg["seed"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run_dir / "env_info.json").write_text(json.dumps(env_info, indent=2))

    venv = _make_vec(cfg, cfg["n_envs"], cfg["seed"], monitor_dir=run_dir / "monitor", log=log)
    callbacks = []
    eval_env = None
    n = cfg["n_envs"]
    if cfg["checkpoint_freq"] > 0:
        callbacks.append(CheckpointCallback(
            save_freq=max(cfg["checkpoint_freq"] // n, 1),
            save_path=str(run_dir / "checkpoints"),
            name_prefix="model",
            save_vecnormalize=True,
        ))
    if cfg["eval_freq"] > 0:
        eval_env = _make_vec(cfg, 1, cfg["seed"] + 10_000, monitor_dir=None, training=False)
        if cfg.get("observation") == "pixels":
            # the model puts image observations channels first (VecTransposeImage over the
            # training env); the eval env needs the same layers for the callback's sync
            # of the normalisation statistics and for the policy's input
            from stable_baselines3.common.vec_env import VecTransposeImage

            eval_env = VecTransposeImage(eval_env)
        callbacks.append(TimedEvalCallback(
            eval_env,
            n_eval_episodes=cfg["eval_episodes"],
            eval_freq=max(cfg["eval_freq"] // n, 1),
            best_model_save_path=str(run_dir / "best"),
            log_path=str(run_dir / "eval"),
            deterministic=True,
            verbose=0,
        ))

    algo_cls = _algorithms()[cfg["algo"]]
    model = algo_cls(
        cfg["policy"],
        venv,
        seed=cfg["seed"],
        device=cfg["device"],
        policy_kwargs=policy_kwargs(cfg),
        tensorboard_log=_tensorboard_dir(run_dir, log),
        verbose=verbose,
        **algorithm_kwargs(cfg),
    )

    def save(name="model"):
        model.save(run_dir / name)
        if isinstance(venv, VecNormalize):
            venv.save(str(run_dir / "vecnormalize.pkl"))

    start = time.perf_counter()
    with SaveOnInterrupt(log) as run:
        model.learn(
            total_timesteps=cfg["total_timesteps"],
            callback=CallbackList(callbacks),
            log_interval=cfg["log_interval"],
            tb_log_name="run",
            progress_bar=progress,
        )
    wall = time.perf_counter() - start
    with run.saving():
        save()
    summary = {
        "env": cfg["env"],
        "algo": cfg["algo"],
        "seed": cfg["seed"],
        "total_timesteps": cfg["total_timesteps"],
        "timesteps_done": int(model.num_timesteps),
        "train_seconds": wall,
        "train_steps_per_second": model.num_timesteps / wall if wall > 0 else None,
        "interrupted": run.interrupted,
        "vec_env": cfg["vec_env"],
        "vectorization_mode": getattr(venv.unwrapped, "vectorization_mode", None),
        "best_model": str(run_dir / "best" / "best_model.zip") if eval_env is not None else None,
    }
    (run_dir / "train_summary.json").write_text(json.dumps(summary, indent=2))
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass
    if eval_env is not None:
        eval_env.close()
    try:
        from .plot import plot_run

        plot_run(run_dir)
    except Exception as exc:  # a plot must never lose a trained model
        log(f"learning-curve plot failed: {exc}")
    return summary


def _banner(cfg, env_info, run_dir, log=print):
    log(f"run folder: {run_dir}")
    if cfg["backend"] == "rllib":
        log(f"{cfg['env']} with RLlib {cfg['algo']}, {cfg['num_env_runners']} env runner(s) x "
            f"{cfg['num_envs_per_env_runner']} copies (native batch), {cfg['total_timesteps']} "
            f"steps, seed {cfg['seed']}")
    else:
        log(f"{cfg['env']} with {cfg['algo']} ({cfg['policy']}), {cfg['n_envs']} x "
            f"{cfg['vec_env']}, {cfg['total_timesteps']} steps, seed {cfg['seed']}")
    log(f"mesh: {env_info['mesh']}; {env_info['elements']} elements, {env_info['vertices']} vertices "
        f"({env_info['surface_vertices']} on the surface), {env_info['substeps']} sub-steps per step; "
        f"measured {env_info['steps_per_second']:.0f} env steps/s "
        f"({env_info['step_ms']:.3f} ms/step, {env_info['physics_ms']:.3f} ms physics)")


def main(argv=None) -> int:
    args = parse_args(argv)
    from .common import require_training

    require_training("agents.train")
    from gradelastic_env.extras import MissingExtra

    try:
        cfg, env_info = resolve(args.config, args.overrides, args.total_timesteps, args.seed)
    except (ConfigError, MissingExtra) as exc:  # MissingExtra: a backend: rllib config without Ray
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .common import env_short_name

    name = args.run_name or "__".join([
        env_short_name(cfg["env"]), Path(args.config).stem, str(cfg["seed"]),
        time.strftime("%Y%m%d-%H%M%S"),
    ])
    run_dir = Path(args.runs_dir) / name
    if cfg["backend"] != "rllib" and args.address is not None:
        print("error: --address is for configs with backend: rllib (this one trains with "
              f"{cfg['backend']} in this process)", file=sys.stderr)
        return 2
    _banner(cfg, env_info, run_dir)
    if cfg["backend"] == "rllib":
        from .rllib_train import train_rllib

        try:
            summary = train_rllib(cfg, env_info, run_dir, address=args.address,
                                  progress=not args.no_progress)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        model = run_dir / "model"
    else:
        summary = train(cfg, env_info, run_dir, progress=not args.no_progress,
                        verbose=args.verbose)
        model = run_dir / "model.zip"
    print(f"trained {summary['timesteps_done']} steps in {summary['train_seconds']:.1f} s "
          f"({summary['train_steps_per_second']:.0f} steps/s); saved {model}")
    print(f"evaluate: python -m agents.evaluate {run_dir} --episodes 100 --deterministic")
    return 130 if summary["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluate a trained run (or a baseline policy on the same env and seeds).

    python -m agents.evaluate RUN_DIR [--episodes N] [--deterministic] [--video]
        [--policy trained|random|zero|scripted] [--model final|best] [--seed S]

Rolls out N episodes of the run's environment (its resolved config, so the same
mesh and scene) with episode ``i`` reset from seed ``S + i``, the trained policy
seeing observations through the run's VecNormalize statistics (an SB3 run's
``model.zip``) or through its checkpoint's observation filter (an RLlib run's
``model/`` checkpoint, :class:`agents.rllib_policy.RLlibPolicy`; deterministic:
the mode of its action distribution); ``scripted`` is
Shape3D-v0's reference policy (the press that made each episode's target,
:class:`gradelastic_env.envs.shape3d.ScriptedPress`) or, on a Shape-v0 run with
the ``shape_press`` wrapper, its reference rule
(:class:`agents.wrappers.ShapePressScript`: press where the body sticks out
most). Episodes run on one
single env with the single-env form of the run's wrappers, whatever its
``vec_env`` (with ``native`` training saw their vector form: the same transform,
see :mod:`agents.wrappers`). Prints a table
and, as its last line, a JSON object with ``success_rate``, ``mean_return``,
``mean_final_distance`` (Push) or ``mean_final_iou`` (Shape), ``episodes`` and a
few more; the same object goes to ``RUN_DIR/eval_<policy>.json``. ``--video``
writes the first ``--video-episodes`` episodes' ``rgb_array`` frames to
``RUN_DIR/video_<policy>.mp4`` (a GIF if no mp4 writer works).
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from pathlib import Path

import numpy as np
import yaml

__all__ = ["main", "evaluate_run"]

POLICIES = ("trained", "random", "zero", "scripted")
FINAL_KEYS = {"distance": "mean_final_distance", "iou": "mean_final_iou"}


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--deterministic", action="store_true", help="mean action instead of a sample")
    p.add_argument("--video", action="store_true", help="write an mp4 of the first episodes")
    p.add_argument("--video-episodes", type=int, default=3)
    p.add_argument("--policy", choices=POLICIES, default="trained")
    p.add_argument("--model", choices=("final", "best"), default="final",
                   help="final model.zip or the eval callback's best/best_model.zip (RLlib "
                        "runs: the checkpoints model/ and best/best_model/)")
    p.add_argument("--seed", type=int, default=1_000_000, help="seed of the first episode")
    p.add_argument("--per-episode", action="store_true", help="a table row per episode")
    return p.parse_args(argv)


class _Policy:
    def __init__(self, kind, run_dir: Path, cfg, env, model_name, deterministic, seed):
        self.kind = kind
        self.deterministic = deterministic
        self.env = env
        self.model = None
        self.norm = None
        self.rllib = None
        if kind == "random":
            env.action_space.seed(seed)
        if kind == "scripted":
            from gradelastic_env.envs.shape import ShapeEnv
            from gradelastic_env.envs.shape3d import ScriptedPress, Shape3DEnv

            from .wrappers import ShapePressScript

            wrappers = cfg.get("wrappers") or []
            if isinstance(env.unwrapped, Shape3DEnv) and not wrappers:
                self.scripted = ScriptedPress(env)
            elif isinstance(env.unwrapped, ShapeEnv) and wrappers == ["shape_press"]:
                self.scripted = ShapePressScript()
            else:
                raise ValueError("--policy scripted is GradElastic/Shape3D-v0's reference "
                                 "press (a run without wrappers) or GradElastic/Shape-v0's "
                                 "press rule (a run with wrappers [shape_press]); this run is "
                                 f"{cfg['env']} with wrappers {wrappers}")
        if kind != "trained":
            return
        if cfg.get("backend", "sb3") == "rllib":
            from .rllib_policy import RLlibPolicy

            path = run_dir / ("model" if model_name == "final" else "best/best_model")
            if not path.exists():
                raise FileNotFoundError(f"no RLlib checkpoint at {path}")
            self.rllib = RLlibPolicy(path, env.observation_space, env.action_space, seed=seed)
            return
        from .config import _algorithms

        path = run_dir / ("model.zip" if model_name == "final" else "best/best_model.zip")
        if not path.exists():
            raise FileNotFoundError(f"no model at {path}")
        self.model = _algorithms()[cfg["algo"]].load(path, device="cpu")
        stats = run_dir / "vecnormalize.pkl"
        if cfg.get("normalize") and stats.exists():
            with open(stats, "rb") as f:
                self.norm = pickle.load(f)
            self.norm.training = False

    def start(self) -> None:
        """A new episode began (the scripted press plans it: its target, the body)."""
        if self.kind == "scripted":
            self.scripted.reset()

    def __call__(self, obs):
        if self.kind == "scripted":
            return np.asarray(self.scripted(obs), dtype=np.float32)
        if self.kind == "zero":
            return np.zeros(self.env.action_space.shape, dtype=np.float32)
        if self.kind == "random":
            return self.env.action_space.sample()
        if self.rllib is not None:
            return self.rllib(obs, deterministic=self.deterministic)
        if self.norm is not None and self.norm.norm_obs:
            obs = self.norm.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return action


def _write_video(frames, path: Path, fps: int) -> Path:
    try:
        from moviepy import ImageSequenceClip
    except ImportError:
        try:
            from moviepy.editor import ImageSequenceClip
        except ImportError:
            ImageSequenceClip = None
    if ImageSequenceClip is not None:
        try:
            clip = ImageSequenceClip(list(frames), fps=fps)
            try:
                clip.write_videofile(str(path), codec="libx264", audio=False, logger=None)
            except TypeError:
                clip.write_videofile(str(path), codec="libx264", audio=False, verbose=False,
                                     logger=None)
            return path
        except Exception as exc:  # no ffmpeg: fall back to a GIF
            print(f"mp4 writing failed ({exc}); writing a GIF", file=sys.stderr)
    from PIL import Image

    gif = path.with_suffix(".gif")
    images = [Image.fromarray(f) for f in frames]
    images[0].save(gif, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return gif


def evaluate_run(run_dir, episodes=20, policy="trained", deterministic=False, video=False,
                 video_episodes=3, model="final", seed=1_000_000, per_episode=False, log=print):
    from .common import make_env
    from .config import observation_wrappers

    run_dir = Path(run_dir)
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
    cfg = yaml.safe_load(cfg_path.read_text())
    env = make_env(cfg["env"], render_mode="rgb_array" if video else None,
                   wrappers=cfg.get("wrappers") or (), observation=observation_wrappers(cfg)[0],
                   **cfg["env_kwargs"])
    act = _Policy(policy, run_dir, cfg, env, model, deterministic, seed)
    rows, frames = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        act.start()
        record = video and i < video_episodes
        if record:
            frames.append(env.render())
        ret, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            ret += reward
            length += 1
            done = terminated or truncated
            if record:
                frames.append(env.render())
        row = {"episode": i, "seed": seed + i, "return": ret, "length": length,
               "success": bool(info.get("is_success", False))}
        for key in FINAL_KEYS:
            if key in info:
                row[key] = float(info[key])
        if "target_index" in info:  # Shape: the drawn target's name, for per-target success
            row["target"] = env.unwrapped.config["targets"][int(info["target_index"])]
        rows.append(row)
    fps = env.metadata.get("render_fps", 20)
    env.close()

    result = {
        "env": cfg["env"],
        "policy": policy,
        "model": model if policy == "trained" else None,
        "deterministic": deterministic if policy == "trained" else None,
        "episodes": episodes,
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "std_return": float(np.std([r["return"] for r in rows])),
        "mean_length": float(np.mean([r["length"] for r in rows])),
    }
    for key, name in FINAL_KEYS.items():
        if key in rows[0]:
            result[name] = float(np.mean([r[key] for r in rows]))
    if "target" in rows[0]:
        by = {}
        for r in rows:
            by.setdefault(r["target"], []).append(r["success"])
        result["success_by_target"] = {k: float(np.mean(v)) for k, v in sorted(by.items())}
    if video and frames:
        result["video"] = str(_write_video(frames, run_dir / f"video_{policy}.mp4", fps))
    _print_table(rows, result, per_episode or episodes <= 10, log)
    (run_dir / f"eval_{policy}.json").write_text(json.dumps(result, indent=2))
    return result


def _print_table(rows, result, per_episode, log):
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(highlight=False)
    extra = [k for k in ("distance", "iou", "target") if k in rows[0]]
    if per_episode:
        t = Table(title=f"{result['env']}: {result['policy']} policy")
        for col in ["episode", "seed", "return", "length", "success", *extra]:
            t.add_column(col, justify="right")
        for r in rows:
            t.add_row(*[f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c])
                        for c in ["episode", "seed", "return", "length", "success", *extra]])
        console.print(t)
    s = Table(title=f"{result['env']}: {result['policy']} policy, {result['episodes']} episodes")
    s.add_column("metric")
    s.add_column("value", justify="right")
    for k, v in result.items():
        if k in ("env", "policy") or v is None or isinstance(v, dict):
            continue
        s.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    for k, v in result.get("success_by_target", {}).items():
        s.add_row(escape(f"success[{k}]"), f"{v:.3f}")  # not rich markup
    console.print(s)


def main(argv=None) -> int:
    args = parse_args(argv)
    from gradelastic_env.extras import MissingExtra

    from .common import require_training

    require_training("agents.evaluate")
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    try:
        result = evaluate_run(args.run_dir, args.episodes, args.policy, args.deterministic,
                              args.video, args.video_episodes, args.model, args.seed,
                              args.per_episode)
    except (FileNotFoundError, MissingExtra) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Pieces the training and evaluation scripts share: env construction, the
element budget (given, or derived from a target step time), the speed probe."""

from __future__ import annotations

import contextlib
import math
import signal
from typing import Any

import numpy as np

from gradelastic_env.bench.throughput import time_env_steps
from gradelastic_env.extras import require

from .config import ConfigError

__all__ = ["make_env", "probe_env", "budget_for_step_time", "env_short_name", "require_training"]

# What training and evaluation import (the [train] extra of the package).
TRAINING_MODULES = ("stable_baselines3", "torch", "tensorboard", "tqdm", "rich")


def require_training(purpose: str) -> None:
    """Fail early, with the ``pip install`` line, when the [train] extra is missing."""
    for module in TRAINING_MODULES:
        require(module, purpose)


def make_env(env_id: str, render_mode: str | None = None, wrappers=(), observation=(),
             **env_kwargs):
    """``gymnasium.make`` after registering the package's ids (works in subprocesses),
    then the named agent-side wrappers, then the ``observation`` callables (a config's
    :func:`agents.config.observation_wrappers` single forms, e.g. the pixel wrapper)."""
    import gymnasium as gym

    import gradelastic_env  # noqa: F401

    from .wrappers import apply_wrappers

    env = apply_wrappers(gym.make(env_id, render_mode=render_mode, **env_kwargs), wrappers)
    for wrap in observation:
        env = wrap(env)
    return env


def env_short_name(env_id: str) -> str:
    return env_id.split("/")[-1].replace(":", "-")


def _make_checked(env_id: str, env_kwargs: dict[str, Any]):
    try:
        return make_env(env_id, **env_kwargs)
    except ValueError as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None


def _time_steps(env, seconds: float, min_steps: int = 50) -> dict[str, float]:
    """Random-action steps of ``env`` for about ``seconds``: steps/s and physics time."""
    r = time_env_steps(env, steps=min_steps, seconds=seconds)
    return {"steps_per_second": r["steps_per_second"], "step_ms": r["step_ms"],
            "physics_ms": r["physics_ms"]}


def describe_env(env) -> dict[str, Any]:
    base = env.unwrapped
    choice = base.mesh_choice
    return {
        "mesh": choice.describe(),
        "size": choice.size,
        "grade": choice.grade,
        "max_level": choice.max_level,
        "elements": int(base.mesh.n_elements),
        "vertices": int(base.mesh.n_vertices),
        "surface_vertices": int(len(base._surface)),
        "substeps": int(base.substeps),
        "observation_size": int(env.observation_space.shape[0]),
    }


def probe_env(env_id: str, env_kwargs: dict[str, Any], seconds: float = 1.0) -> dict[str, Any]:
    """Build the env once (validating its keywords) and measure its steps/s."""
    env = _make_checked(env_id, env_kwargs)
    try:
        info = describe_env(env)
        info.update(_time_steps(env, seconds))
    finally:
        env.close()
    return info


def budget_for_step_time(env_id: str, env_kwargs: dict[str, Any], target_ms: float,
                         log=print) -> tuple[int, dict[str, Any]]:
    """The largest element budget whose predicted env step fits ``target_ms``.

    As ``gradelastic bench perf`` does, the machine's cost of one vertex in one
    sub-step is measured with :func:`gradelastic_env.bench.perf.time_substeps` on the
    scene's default mesh; the Python overhead of a step (observation, reward,
    wrappers) is measured on the same env as its step time minus its physics time.
    A mesh then costs ``overhead + substeps x vertices x cost``; budgets grow
    geometrically until that exceeds the target.
    """
    from gradelastic_env.bench.perf import time_substeps

    kwargs = {k: v for k, v in env_kwargs.items() if k != "element_budget"}
    env = _make_checked(env_id, kwargs)
    try:
        us_per_vertex = time_substeps(env.unwrapped.mesh, parallel=False, min_seconds=0.3)[
            "us_per_vertex_step"
        ]
        timing = _time_steps(env, 0.5)
    finally:
        env.close()
    overhead_ms = max(timing["step_ms"] - timing["physics_ms"], 0.0)

    def predict(desc):
        return overhead_ms + desc["substeps"] * desc["vertices"] * us_per_vertex * 1e-3

    chosen, candidates, seen = None, [], set()
    budget, smallest_error = 8, None
    while budget <= 200_000:
        try:
            env = make_env(env_id, **kwargs, element_budget=budget)
        except ValueError as exc:  # below the smallest mesh: grow
            smallest_error = exc
            budget = int(math.ceil(budget * 1.25))
            continue
        desc = describe_env(env)
        env.close()
        if desc["elements"] not in seen:
            seen.add(desc["elements"])
            desc["predicted_step_ms"] = predict(desc)
            candidates.append(desc)
            if desc["predicted_step_ms"] > target_ms:
                break
            chosen = desc
        if desc.get("size") == 128 and desc["grade"] == 0 and desc["max_level"] == 0:
            break  # the most accurate mesh the scene offers
        budget = int(math.ceil(budget * 1.25))
    if chosen is None:
        fastest = candidates[0]["predicted_step_ms"] if candidates else float("nan")
        raise ConfigError(
            f"target_step_ms={target_ms} is below the fastest mesh's predicted step time "
            f"({fastest:.3f} ms on this machine: {overhead_ms:.3f} ms overhead + physics); "
            f"allowed: target_step_ms >= {fastest:.3f}"
            + (f" ({smallest_error})" if smallest_error and not candidates else "")
        )
    detail = {
        "target_step_ms": target_ms,
        "us_per_vertex_step": us_per_vertex,
        "overhead_ms": overhead_ms,
        "predicted_step_ms": chosen["predicted_step_ms"],
        "candidates": [
            {k: c[k] for k in ("elements", "vertices", "substeps", "predicted_step_ms")}
            for c in candidates
        ],
    }
    log(f"target {target_ms} ms/step: {us_per_vertex:.4f} us per vertex-step, "
        f"{overhead_ms:.3f} ms overhead per step -> element_budget={chosen['elements']} "
        f"(predicted {chosen['predicted_step_ms']:.3f} ms/step)")
    return int(chosen["elements"]), detail


def episode_seeds(base: int, n: int) -> np.ndarray:
    return base + np.arange(n)


class SaveOnInterrupt:
    """A training loop's block that Ctrl-C (also when started in the background, where
    SIGINT is inherited as ignored) and SIGTERM (e.g. ``timeout``) end early instead of
    killing the run, so the caller saves the model after it; ``interrupted`` tells
    whether they did. After an interrupt the two signals are held (logged, not
    raised) until :meth:`saving` ends: a second Ctrl-C, or ``timeout`` passing its
    signal on to a process that got it already, used to stop the save half way and
    lose the model. Without an interrupt the previous handlers are back after the
    block; with one, after :meth:`saving`."""

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, log):
        self.log = log
        self.interrupted = False
        self._previous = {}

    def __enter__(self):
        def stop(signum, frame):
            raise KeyboardInterrupt

        self._previous = {sig: signal.signal(sig, stop) for sig in self._SIGNALS}
        return self

    def _hold(self) -> None:
        def hold(signum, frame):
            self.log("still saving the model: the run ends when it is written")

        for sig in self._SIGNALS:  # held twice: the handlers from before the run kept
            self._previous.setdefault(sig, signal.signal(sig, hold))

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __exit__(self, kind, value, traceback):
        if kind is not None and issubclass(kind, KeyboardInterrupt):
            self._hold()
            self.interrupted = True
            self.log("\ninterrupted: saving the model before leaving")
            return True
        self._restore()
        return False

    @contextlib.contextmanager
    def saving(self):
        """The block that writes the model: SIGINT and SIGTERM are held through it,
        and the handlers from before the run are back after it."""
        self._hold()
        try:
            yield
        finally:
            self._restore()

"""Stable-Baselines3 on a Gymnasium vector env: :class:`SB3VecEnv` and :func:`make_sb3_vec_env`.

SB3 takes its own ``VecEnv`` (4-tuple steps, one info dict per copy, the final
observation of an episode in ``info["terminal_observation"]``), not a
``gymnasium.vector.VectorEnv``. :class:`SB3VecEnv` adapts any ``VectorEnv`` (the
native batch of ``gym.make_vec(id, num_envs=N)`` where an id registers a vector
entry point, or a ``SyncVectorEnv`` / ``AsyncVectorEnv``) so that ``PPO``,
``SAC``, ``VecNormalize``, ``VecMonitor`` and ``VecVideoRecorder`` run on it::

    from gradelastic_env.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("GradElastic/Push-v0", n_envs=8, seed=0, element_budget=24)
    model = PPO("MlpPolicy", VecNormalize(VecMonitor(venv)))

Steps give what SB3's own ``DummyVecEnv`` gives over the same single envs and
seeds: observations, ``float32`` rewards, ``bool`` dones, and per copy the info
dict of its step (``is_success`` and every other key as the env returned it,
numpy scalars as Python numbers) with ``"TimeLimit.truncated"`` (truncated and
not terminated, on every step) and, on the step that ends an episode,
``"terminal_observation"``; the info of the reset that follows goes to
``reset_infos[i]``. ``seed(s)`` seeds copy ``i`` with ``s + i`` at the next
``reset()``, as in SB3.

Autoreset: the vector env must be in ``SAME_STEP`` mode (the final observation
read from ``infos["final_obs"]``, its info from ``infos["final_info"]``) or
``DISABLED`` (the adapter resets the finished copies itself with
``reset(options={"reset_mask": dones})``). ``NEXT_STEP`` is refused with a
``ValueError``: there the step after an episode's end returns the reset instead
of stepping, which cannot be turned into SB3's one-step-one-transition contract
without stepping the other copies twice. :func:`make_sb3_vec_env` asks for
``SAME_STEP``.

``get_attr`` and ``set_attr`` go through the vector env's own ``get_attr`` /
``set_attr`` (the innermost vector env's, under any ``VectorWrapper``; per copy;
for a subset of ``indices`` the values of all copies are read and written back,
so the attribute must exist on all); ``env_method`` through its ``call``, which
calls every copy, so it takes ``indices`` of all copies only (a subset raises
``ValueError`` rather than call the method on copies it was not asked to).
``env_is_wrapped`` looks at the single envs where the vector env holds them
(``SyncVectorEnv.envs``); a native batch's copies are unwrapped (its time limit is
inside it), so there it is ``False``.

Stable-Baselines3 is the optional ``[train]`` extra: importing this module does
not import it; using :class:`SB3VecEnv` (or the factory) does, or fails with the
``pip install 'gradelastic_env[train]'`` line.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import VectorizeMode
from gymnasium.vector import AutoresetMode, VectorEnv

from ..extras import require

# SB3VecEnv is made by the module's __getattr__ on first use (it subclasses SB3's VecEnv)
__all__ = ["SB3VecEnv", "make_sb3_vec_env", "make_vector_env",  # noqa: F822
           "vectorization_mode_for", "unbatch_info"]

_PURPOSE = "gradelastic_env.envs.sb3 (Stable-Baselines3 on a vector env)"
_FINAL_KEYS = ("final_obs", "_final_obs", "final_info", "_final_info")


def vectorization_mode_for(env_id: str, vectorization_mode: str | None = None) -> str:
    """The ``gym.make_vec`` mode to use: the one asked for, else ``"vector_entry_point"``
    when ``env_id`` registers one (the native batch), else ``"sync"``."""
    if vectorization_mode is not None:
        return VectorizeMode(vectorization_mode).value
    if ":" in env_id:  # "module:id", as gym.make takes it
        module, env_id = env_id.split(":", 1)
        importlib.import_module(module)
    spec = gym.spec(env_id)
    return "vector_entry_point" if spec.vector_entry_point is not None else "sync"


def make_vector_env(env_id: str, num_envs: int, vectorization_mode: str | None = None,
                    autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
                    render_mode: str | None = None, **scene_kwargs) -> VectorEnv:
    """``gym.make_vec`` with ``autoreset_mode`` passed where each mode takes it (a plain
    keyword of the vector entry point; ``vector_kwargs`` of Sync/Async)."""
    mode = vectorization_mode_for(env_id, vectorization_mode)
    if mode == "vector_entry_point":
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode,
                            autoreset_mode=autoreset_mode, render_mode=render_mode, **scene_kwargs)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode,
                        vector_kwargs={"autoreset_mode": autoreset_mode}, render_mode=render_mode,
                        **scene_kwargs)


def make_sb3_vec_env(env_id: str, n_envs: int, seed: int | None = None,
                     vectorization_mode: str | None = None, render_mode: str | None = None,
                     vector_wrappers: Iterable[Callable[[VectorEnv], VectorEnv]] = (),
                     **scene_kwargs):
    """An :class:`SB3VecEnv` over ``gym.make_vec(env_id, num_envs=n_envs, ...)`` in
    ``SAME_STEP`` autoreset mode.

    ``vectorization_mode=None`` takes the id's vector entry point (the native batch)
    when it registers one, else ``"sync"``; the adapter's ``vectorization_mode``
    attribute says which was used. ``vector_wrappers`` (callables taking and
    returning a ``VectorEnv``, e.g. ``gymnasium.vector.VectorWrapper`` classes) are
    applied in order before adapting. ``seed`` seeds copy ``i`` with ``seed + i`` at
    the first ``reset()``, as SB3's ``make_vec_env`` does.
    """
    mode = vectorization_mode_for(env_id, vectorization_mode)
    venv = make_vector_env(env_id, n_envs, mode, AutoresetMode.SAME_STEP, render_mode,
                           **scene_kwargs)
    try:
        for wrap in vector_wrappers:
            venv = wrap(venv)
        adapter = _adapter_class()(venv)
    except BaseException:
        venv.close()
        raise
    adapter.vectorization_mode = mode
    if seed is not None:
        adapter.seed(seed)
    return adapter


# ---------------------------------------------------------------------------------
# infos: Gymnasium's vector form -> SB3's list of dicts
# ---------------------------------------------------------------------------------


def _value(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, np.generic):
        return value.item()
    return value


def unbatch_info(info: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info (``info[key]`` over copies, ``info["_key"]`` the mask of
    copies that have it; nested dicts alike) as one dict per copy."""
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_") and key[1:] in info:
            continue
        mask = info.get(f"_{key}")
        rows = range(num_envs) if mask is None else np.flatnonzero(mask)
        if isinstance(value, dict):
            nested = unbatch_info(value, num_envs)
            for i in rows:
                out[i][key] = nested[i]
        else:
            for i in rows:
                out[i][key] = _value(value[i])
    return out


# ---------------------------------------------------------------------------------
# the adapter (its base class is SB3's, so it is built on first use)
# ---------------------------------------------------------------------------------


def _autoreset_mode(venv: VectorEnv) -> AutoresetMode:
    mode = venv.metadata.get("autoreset_mode")
    if mode is None:
        raise ValueError(
            f"{venv} has no metadata['autoreset_mode']; SB3VecEnv needs a vector env in "
            "AutoresetMode.SAME_STEP or DISABLED"
        )
    mode = AutoresetMode(mode)
    if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.DISABLED):
        raise ValueError(
            f"SB3VecEnv needs a vector env in AutoresetMode.SAME_STEP or DISABLED, got "
            f"{mode} ({venv}): in NEXT_STEP the step after an episode's end is a reset, not a "
            "transition; make it with autoreset_mode=AutoresetMode.SAME_STEP "
            "(make_sb3_vec_env does)"
        )
    return mode


def _build_adapter():
    vec_env = require("stable_baselines3.common.vec_env", _PURPOSE)
    env_util = require("stable_baselines3.common.env_util", _PURPOSE)

    class SB3VecEnv(vec_env.VecEnv):
        """SB3's ``VecEnv`` over a ``gymnasium.vector.VectorEnv`` in ``SAME_STEP`` or
        ``DISABLED`` autoreset mode (see the module's docstring): ``venv`` is the vector
        env, ``autoreset_mode`` its mode, ``vectorization_mode`` the ``gym.make_vec`` mode
        when :func:`make_sb3_vec_env` made it (else ``None``)."""

        def __init__(self, venv: VectorEnv):
            if not isinstance(venv, VectorEnv):
                raise TypeError(f"SB3VecEnv adapts a gymnasium.vector.VectorEnv, got {type(venv)}")
            self.autoreset_mode = _autoreset_mode(venv)
            self.venv = venv
            # get_attr / set_attr / call are Sync's, Async's and the native batch's, not
            # VectorEnv's, and VectorWrapper does not forward them: the innermost has them
            self._copies = venv if hasattr(venv, "call") else venv.unwrapped
            self.vectorization_mode: str | None = None
            self._actions: np.ndarray | None = None
            super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
            self.metadata = dict(venv.metadata)  # render_fps for VecVideoRecorder

        # --- reset and step ------------------------------------------------------

        def _reset_arguments(self):
            seeds = self._seeds
            if all(s is None for s in seeds):
                seed = None
            elif all(isinstance(s, (int, np.integer)) for s in seeds) and all(
                    int(s) == int(seeds[0]) + i for i, s in enumerate(seeds)):
                seed = int(seeds[0])  # copy i gets seed + i, as VectorEnv.reset(seed=int) does
            else:
                seed = list(seeds)
            options = self._options
            if any(o != options[0] for o in options):
                raise ValueError(
                    "SB3VecEnv: a gymnasium VectorEnv resets every copy with the same options; "
                    f"got different options per copy: {options}"
                )
            return seed, (dict(options[0]) or None)

        def reset(self):
            seed, options = self._reset_arguments()
            obs, info = self.venv.reset(seed=seed, options=options)
            self.reset_infos = unbatch_info(info, self.num_envs)
            self._reset_seeds()
            self._reset_options()
            self._actions = None
            return np.array(obs, copy=True)

        def step_async(self, actions) -> None:
            actions = np.asarray(actions)
            expected = self.venv.action_space.shape
            if actions.shape != expected:
                raise ValueError(
                    f"actions must have shape {expected} ({self.num_envs} copies x action shape "
                    f"{self.action_space.shape}), got shape {actions.shape}"
                )
            self._actions = actions

        def step_wait(self):
            if self._actions is None:
                raise RuntimeError("step_wait() without step_async(actions) before it")
            actions, self._actions = self._actions, None
            obs, rewards, terminated, truncated, info = self.venv.step(actions)
            terminated = np.asarray(terminated, dtype=bool)
            truncated = np.asarray(truncated, dtype=bool)
            dones = terminated | truncated
            n = self.num_envs
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                info = dict(info)
                final_obs, has_final = info.get("final_obs"), info.get("_final_obs")
                final_infos = unbatch_info(info.get("final_info", {}), n)
                for key in _FINAL_KEYS:
                    info.pop(key, None)
                infos = unbatch_info(info, n)
                for i in np.flatnonzero(dones):
                    if has_final is None or not has_final[i]:
                        raise RuntimeError(f"copy {i} ended its episode without infos['final_obs']")
                    self.reset_infos[i] = infos[i]
                    infos[i] = final_infos[i]
                    infos[i]["terminal_observation"] = np.array(final_obs[i], copy=True)
                obs = np.array(obs, copy=True)
            else:  # DISABLED: reset the finished copies here
                infos = unbatch_info(info, n)
                obs = np.array(obs, copy=True)
                if dones.any():
                    reset_obs, reset_info = self.venv.reset(options={"reset_mask": dones.copy()})
                    reset_infos = unbatch_info(reset_info, n)
                    for i in np.flatnonzero(dones):
                        infos[i]["terminal_observation"] = obs[i].copy()
                        self.reset_infos[i] = reset_infos[i]
                    obs[dones] = np.asarray(reset_obs)[dones]
            for i in range(n):
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs, np.asarray(rewards, dtype=np.float32), dones, infos

        # --- the copies ----------------------------------------------------------

        def _indices(self, indices) -> list[int]:
            return [int(i) for i in self._get_indices(indices)]

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            values = self._copies.get_attr(attr_name)
            return [values[i] for i in self._indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            targets = self._indices(indices)
            if sorted(targets) == list(range(self.num_envs)):
                values = [value] * self.num_envs
            else:
                try:
                    values = list(self._copies.get_attr(attr_name))
                except AttributeError as exc:
                    raise AttributeError(
                        f"set_attr({attr_name!r}, indices={indices!r}): a gymnasium VectorEnv sets "
                        "an attribute on all copies at once, so the others keep their values, "
                        f"and they have none ({exc}); set it with indices=None first"
                    ) from exc
                for i in targets:
                    values[i] = value
            self._copies.set_attr(attr_name, values)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
            targets = self._indices(indices)
            if sorted(targets) != list(range(self.num_envs)):
                raise ValueError(
                    f"env_method({method_name!r}, indices={indices!r}): a gymnasium VectorEnv calls "
                    f"a method on all {self.num_envs} copies (VectorEnv.call), not on some; "
                    "call it with indices=None"
                )
            results = self._copies.call(method_name, *method_args, **method_kwargs)
            return [results[i] for i in targets]

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            envs = getattr(self.venv.unwrapped, "envs", None)
            targets = self._indices(indices)
            if not isinstance(envs, (list, tuple)) or len(envs) != self.num_envs:
                return [False for _ in targets]
            return [env_util.is_wrapped(envs[i], wrapper_class) for i in targets]

        # --- frames and closing --------------------------------------------------

        def get_images(self):
            if self.render_mode != "rgb_array":
                warnings.warn(
                    f"The render mode is {self.render_mode}, but get_images() needs 'rgb_array' "
                    "(make the vector env with render_mode='rgb_array')", stacklevel=2
                )
                return [None for _ in range(self.num_envs)]
            return list(self.venv.render())

        def close(self) -> None:
            self.venv.close()

        def __repr__(self) -> str:
            return f"SB3VecEnv({self.venv}, autoreset_mode={self.autoreset_mode.name})"

    SB3VecEnv.__module__ = __name__
    SB3VecEnv.__qualname__ = "SB3VecEnv"
    return SB3VecEnv


def _adapter_class():
    cls = globals().get("SB3VecEnv")
    if cls is None:
        cls = globals()["SB3VecEnv"] = _build_adapter()
    return cls


def __getattr__(name: str):
    # SB3VecEnv subclasses SB3's VecEnv: built (and SB3 imported) on first use only.
    if name == "SB3VecEnv":
        return _adapter_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

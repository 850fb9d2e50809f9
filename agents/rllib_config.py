"""Configs of the RLlib backend (``backend: rllib``): validation, and the ``PPOConfig``.

A config is the same kind of YAML mapping as an SB3 one (see :mod:`agents.config`):
the keys of :data:`RLLIB_RUN_KEYS` describe the run, shared with SB3 where they
mean the same (``env``, ``env_kwargs``, ``wrappers``, ``target_step_ms``,
``total_timesteps``, ``seed``, ``torch_threads``, ``eval_freq``, ``eval_episodes``,
``checkpoint_freq``), plus where it runs (``num_env_runners``,
``num_envs_per_env_runner``, ``num_cpus_per_env_runner``,
``rollout_fragment_length``), the observation filter (``normalize``) and the
network (``model``: fields of RLlib's ``DefaultModelConfig``). Every other
top-level key is a keyword of ``PPOConfig.training`` (:data:`PPO_KEYS`:
``lr``, ``train_batch_size_per_learner``, ``minibatch_size``, ``num_epochs``,
``lambda_``, ...); ``lr`` and ``entropy_coeff`` also take the schedules of
:data:`agents.config.SCHEDULES` (``lin_6e-4``: linear to 0 at ``total_timesteps``).

:func:`algorithm_config` turns a validated config into RLlib's current API stack:
``PPOConfig().environment(ENV_NAME, env_config=...)`` (the creator of
:mod:`agents.rllib_env`, registered with ``ray.tune.registry.register_env``),
``.env_runners(gym_env_vectorize_mode="vector_entry_point", ...)`` (each env runner
steps the id's native batch), ``.rl_module(model_config=DefaultModelConfig(...))``,
``.learners(num_learners=0)`` (the Learner in the driver's process), and
RLlib's ``MeanStdFilter`` as the env-to-module connector when ``normalize`` is on.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from typing import Any

from gradelastic_env.extras import require

from .config import (
    SCHEDULES,
    ConfigError,
    _int_key,
    _is_int,
    _is_number,
    check_common_int_keys,
    check_env_keys,
    check_normalize,
)

__all__ = ["RLLIB_RUN_KEYS", "PPO_KEYS", "validate_rllib_config", "algorithm_config",
           "ppo_training_kwargs", "register"]

RLLIB_RUN_KEYS: dict[str, tuple[Any, str]] = {
    "backend": ("rllib", "rllib (Ray RLlib; sb3 configs: agents.config.RUN_KEYS)"),
    "env": (None, "registered environment id, e.g. GradElastic/Push-v0"),
    "algo": ("ppo", "algorithm: ppo"),
    "env_kwargs": ({}, "keywords of gymnasium.make (scene parameters, element_budget)"),
    "wrappers": ([], "agent-side wrappers by name (agents.wrappers.WRAPPERS), vector forms"),
    "target_step_ms": (None, "target env step time [ms]; turned into an element budget"),
    "num_env_runners": (2, "RLlib env runners (Ray actors), each stepping a native batch; "
                           "0: sample in the driver"),
    "num_envs_per_env_runner": (16, "copies in each env runner's native batch"),
    "num_cpus_per_env_runner": (1, "CPUs an env runner reserves; its batch's kernels use as "
                                   "many threads"),
    "rollout_fragment_length": ("auto", "steps per copy in one sample; auto: "
                                        "train_batch_size_per_learner / (runners x copies)"),
    "normalize": (False, "false, true, or {clip_obs: X}: RLlib's MeanStdFilter on observations"),
    "model": ({}, "fields of RLlib's DefaultModelConfig (fcnet_hiddens, fcnet_activation, ...)"),
    "total_timesteps": (100_000, "env steps to train for (whole iterations: at least this)"),
    "seed": (0, "seed of the algorithm, the env runners' copies and the eval episodes"),
    "torch_threads": (1, "torch.set_num_threads for the learner (the driver)"),
    "eval_freq": (10_000, "env steps between evaluations (0: none)"),
    "eval_episodes": (10, "episodes per evaluation"),
    "checkpoint_freq": (50_000, "env steps between checkpoints (0: none)"),
}

# PPOConfig.training keywords a config may set (plain data).
PPO_KEYS = (
    "lr", "gamma", "train_batch_size_per_learner", "minibatch_size", "num_epochs",
    "shuffle_batch_per_epoch", "grad_clip", "grad_clip_by", "use_critic", "use_gae", "lambda_",
    "use_kl_loss", "kl_coeff", "kl_target", "vf_loss_coeff", "entropy_coeff", "clip_param",
    "vf_clip_param",
)
_SCHEDULED = ("lr", "entropy_coeff")
NORMALIZE_KEYS = ("clip_obs",)


def _ray(purpose: str = "the RLlib backend (backend: rllib)"):
    require("ray", purpose)
    return require("ray.rllib", purpose)


def _model_fields() -> tuple[str, ...]:
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return tuple(f.name for f in dataclasses.fields(DefaultModelConfig))


def _schedule(key: str, value, total_timesteps: int):
    """A number, or ``lin_<x>`` / ``const_<x>`` as RLlib's ``[[step, value], ...]``."""
    if _is_number(value):
        return value
    if isinstance(value, str) and "_" in value:
        name, _, number = value.partition("_")
        try:
            start = float(number)
        except ValueError:
            start = math.nan
        if name in SCHEDULES and math.isfinite(start):
            # the same values as SB3's progress schedules, interpolated by RLlib over the
            # env steps sampled so far
            end = 0.0 if name == "lin" else start
            return [[0, start], [int(total_timesteps), end]]
    raise ConfigError(
        f"{key} must be a number or a schedule '<name>_<number>' with name one of "
        f"{', '.join(SCHEDULES)} (e.g. lin_3e-4), got {value!r}"
    )


def validate_rllib_config(raw: dict[str, Any]) -> dict[str, Any]:
    """Fill defaults and check every key of a ``backend: rllib`` config (RLlib itself
    checks the combination: its errors come back as :class:`ConfigError`)."""
    _ray()
    cfg = {key: copy.deepcopy(default) for key, (default, _) in RLLIB_RUN_KEYS.items()}
    cfg.update(copy.deepcopy(raw))
    if cfg["backend"] != "rllib":
        raise ConfigError(f"backend must be rllib here, got {cfg['backend']!r}")
    if not isinstance(cfg["algo"], str) or cfg["algo"].lower() != "ppo":
        raise ConfigError(f"algo must be ppo for backend rllib, got {cfg['algo']!r}")
    cfg["algo"] = "ppo"
    unknown = sorted(set(cfg) - set(RLLIB_RUN_KEYS) - set(PPO_KEYS))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {', '.join(map(repr, unknown))} for backend rllib; "
            f"allowed run keys: {', '.join(RLLIB_RUN_KEYS)}; allowed ppo keys "
            f"(PPOConfig.training): {', '.join(PPO_KEYS)}"
        )
    check_env_keys(cfg)
    _int_key(cfg, "num_env_runners", 0)
    _int_key(cfg, "num_envs_per_env_runner", 1)
    _int_key(cfg, "num_cpus_per_env_runner", 1)
    check_common_int_keys(cfg)
    fragment = cfg["rollout_fragment_length"]
    if fragment != "auto" and not (_is_int(fragment) and fragment >= 1):
        raise ConfigError(f"rollout_fragment_length must be 'auto' or an integer >= 1, "
                          f"got {fragment!r}")

    norm = check_normalize(cfg, NORMALIZE_KEYS, " for backend rllib")
    if isinstance(norm, dict):
        clip = norm.get("clip_obs", 10.0)
        if clip is not None and (not _is_number(clip) or clip <= 0):
            raise ConfigError(f"normalize.clip_obs must be a positive number or null, got {clip!r}")

    model = cfg["model"]
    if model is None:
        model = cfg["model"] = {}
    if not isinstance(model, dict):
        raise ConfigError(f"model must be a mapping of DefaultModelConfig fields, got {model!r}")
    fields = _model_fields()
    bad = sorted(set(model) - set(fields))
    if bad:
        raise ConfigError(f"unknown model key(s) {', '.join(map(repr, bad))}; allowed "
                          f"(DefaultModelConfig): {', '.join(fields)}")
    for key in ("fcnet_activation", "head_fcnet_activation"):
        if key in model:
            from ray.rllib.models.utils import get_activation_fn

            try:
                get_activation_fn(model[key], framework="torch")
            except ValueError:
                raise ConfigError(f"model.{key} must be an activation RLlib knows (tanh, relu, "
                                  f"swish, elu, linear), got {model[key]!r}") from None
    for key in _SCHEDULED:
        if key in cfg:
            _schedule(key, cfg[key], cfg["total_timesteps"])
    try:
        algorithm_config(cfg).validate()
    except ValueError as exc:
        raise ConfigError(f"RLlib rejects the config: {exc}") from None
    return cfg


def ppo_training_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``PPOConfig.training`` keywords of a validated config, schedules built."""
    out = {}
    for key in PPO_KEYS:
        if key in cfg:
            value = cfg[key]
            if key in _SCHEDULED:
                value = _schedule(key, value, cfg["total_timesteps"])
            out[key] = value
    return out


def _observation_filter(clip_obs, env=None, spaces=None, device=None):
    """The env-to-module connector of ``normalize``: RLlib's MeanStdFilter."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return MeanStdFilter(clip_by_value=clip_obs)


def env_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """What :func:`agents.rllib_env.make_env` is given (RLlib adds ``num_envs``)."""
    return {"env_id": cfg["env"], "env_kwargs": dict(cfg["env_kwargs"]),
            "wrappers": list(cfg["wrappers"]), "threads": cfg["num_cpus_per_env_runner"],
            "seed": cfg["seed"]}


def register() -> str:
    """Register the env creator with Ray Tune's registry (in this process; RLlib
    registers it in each env runner from the config); returns its name."""
    from ray.tune.registry import register_env

    from .rllib_env import ENV_NAME, make_env

    register_env(ENV_NAME, make_env)
    return ENV_NAME


def algorithm_config(cfg: dict[str, Any]):
    """The ``PPOConfig`` of a validated config (see the module)."""
    _ray()
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from .rllib_env import EpisodeStats

    name = register()
    norm = cfg["normalize"]
    runners: dict[str, Any] = {
        "num_env_runners": cfg["num_env_runners"],
        "num_envs_per_env_runner": cfg["num_envs_per_env_runner"],
        "num_cpus_per_env_runner": cfg["num_cpus_per_env_runner"],
        "gym_env_vectorize_mode": "vector_entry_point",
        "rollout_fragment_length": cfg["rollout_fragment_length"],
    }
    if norm:
        clip = norm.get("clip_obs", 10.0) if isinstance(norm, dict) else 10.0
        runners["env_to_module_connector"] = functools.partial(_observation_filter, clip)
    return (
        PPOConfig()
        .environment(name, env_config=env_config(cfg))
        .env_runners(**runners)
        .training(**ppo_training_kwargs(cfg))
        .rl_module(model_config=DefaultModelConfig(**cfg["model"]))
        .learners(num_learners=0)
        .callbacks(EpisodeStats)
        .debugging(seed=cfg["seed"], log_level="WARN")
    )

"""Training configs: load a YAML file, apply ``key=value`` overrides, validate.

A config is an RL-Zoo-like mapping. The keys of :data:`RUN_KEYS` describe the
run (environment, vectorisation, normalisation, budget, callbacks); every other
top-level key is a keyword of the algorithm's constructor (``learning_rate``,
``n_steps``, ``gamma``, ...), checked against that constructor's signature.

Values are plain data (``yaml.safe_load``). Schedules (``lin_3e-4``) and
activation functions (``tanh``) are looked up by name in :data:`SCHEDULES` and
:data:`ACTIVATIONS`; nothing is ever evaluated. Every mistake raises
:class:`ConfigError` (a ``ValueError``) naming the key and what is allowed.
"""

from __future__ import annotations

import copy
import inspect
import math
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ConfigError",
    "RUN_KEYS",
    "BACKENDS",
    "ALGORITHMS",
    "VEC_ENVS",
    "OBSERVATIONS",
    "SCHEDULES",
    "ACTIVATIONS",
    "load_config",
    "apply_overrides",
    "validate_config",
    "check_env_keys",
    "algorithm_kwargs",
    "policy_kwargs",
]


class ConfigError(ValueError):
    """A training config has an unknown key or a value outside what is allowed."""


# key -> (default, description). ``env`` and ``algo`` have no default.
RUN_KEYS: dict[str, tuple[Any, str]] = {
    "backend": ("sb3", "training library: one of BACKENDS (rllib: agents.rllib_config's keys)"),
    "env": (None, "registered environment id, e.g. GradElastic/Push-v0"),
    "algo": ("ppo", "algorithm: one of ALGORITHMS"),
    "env_kwargs": ({}, "keywords of gymnasium.make (scene parameters, element_budget)"),
    "wrappers": ([], "agent-side wrappers by name (agents.wrappers.WRAPPERS)"),
    "observation": ("state", "what the policy sees: one of OBSERVATIONS (pixels: "
                             "agents.wrappers.Pixels, stacked pictures for a CnnPolicy)"),
    "pixels": ({}, "options of observation: pixels (agents.wrappers.PIXEL_DEFAULTS: size, "
                   "stack, frame, view, color)"),
    "target_step_ms": (None, "target env step time [ms]; turned into an element budget"),
    "n_envs": (1, "parallel environments"),
    "vec_env": ("native", "native (the env's vector batch through the SB3 adapter), "
                          "DummyVecEnv or SubprocVecEnv"),
    "normalize": (False, "false, true, or a mapping of VecNormalize keywords"),
    "policy": ("MlpPolicy", "SB3 policy name"),
    "policy_kwargs": ({}, "policy keywords (net_arch, activation_fn by name, ...)"),
    "total_timesteps": (100_000, "env steps to train for"),
    "seed": (0, "seed of the model, the training envs and the eval env"),
    "device": ("cpu", "torch device"),
    "torch_threads": (1, "torch.set_num_threads for the learner"),
    "eval_freq": (10_000, "env steps between evaluations (0: no eval callback)"),
    "eval_episodes": (10, "episodes per evaluation"),
    "checkpoint_freq": (50_000, "env steps between checkpoints (0: none)"),
    "log_interval": (1, "SB3 log_interval (rollouts for PPO, episodes for SAC)"),
}

# sb3: Stable-Baselines3 in this process (the keys here); rllib: Ray RLlib's PPO on
# env runners (agents.rllib_config.RLLIB_RUN_KEYS).
BACKENDS = ("sb3", "rllib")

# native: gym.make_vec with the id's vector entry point (sync while an id registers
# none) under gradelastic_env.envs.sb3.SB3VecEnv, the wrappers' vector forms, VecMonitor;
# DummyVecEnv / SubprocVecEnv: SB3's own over single envs, each with Monitor.
VEC_ENVS = ("native", "DummyVecEnv", "SubprocVecEnv")
# state: the env's observation (through ``wrappers``); pixels: agents.wrappers.Pixels
# (its vector form PixelsVector under vec_env native), the last frames as a uint8 image.
OBSERVATIONS = ("state", "pixels")
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")

# Constructor arguments the training script sets itself, or that need Python
# objects a YAML file cannot name.
_RESERVED_ALGO_ARGS = {
    "self", "policy", "env", "seed", "device", "tensorboard_log", "verbose",
    "policy_kwargs", "_init_setup_model", "action_noise", "replay_buffer_class",
    "rollout_buffer_class", "rollout_buffer_kwargs", "stats_window_size",
}
_SCHEDULED_ARGS = ("learning_rate", "clip_range", "clip_range_vf")


def _algorithms():
    from stable_baselines3 import A2C, PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "a2c": A2C, "td3": TD3}


ALGORITHMS = ("ppo", "sac", "a2c", "td3")


def _linear(initial: float):
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _constant(value: float):
    def schedule(progress_remaining: float) -> float:
        return value

    return schedule


SCHEDULES = {"lin": _linear, "const": _constant}


def _activations():
    from torch import nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU,
            "gelu": nn.GELU, "silu": nn.SiLU}


ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")


# ---------------------------------------------------------------------------------
# loading and overrides
# ---------------------------------------------------------------------------------


def _numbers(value):
    """YAML 1.1 reads ``3e-4`` (no dot) as a string: make such strings floats."""
    if isinstance(value, dict):
        return {k: _numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return value
        if math.isfinite(number) and any(ch.isdigit() for ch in value):
            return number
    return value


def load_config(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of keys")
    return _numbers(data)


def apply_overrides(config: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``key=value`` overrides; ``a.b=value`` sets a nested key; values are YAML."""
    config = copy.deepcopy(config)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. n_envs=4)")
        key, text = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override {item!r} has an empty key")
        try:
            value = _numbers(yaml.safe_load(text)) if text.strip() else None
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML: {exc}") from None
        parts = key.split(".")
        node = config
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: {part!r} is not a mapping")
            node = child
        node[parts[-1]] = value
    return config


# ---------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _int_key(cfg, key, minimum):
    value = cfg[key]
    if not _is_int(value) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}")


# The integer run keys both backends take, with their smallest allowed values.
COMMON_INT_KEYS = (("total_timesteps", 1), ("seed", 0), ("torch_threads", 1), ("eval_freq", 0),
                   ("eval_episodes", 1), ("checkpoint_freq", 0))


def check_common_int_keys(cfg: dict[str, Any]) -> None:
    """The integer run keys of :data:`COMMON_INT_KEYS` (either backend)."""
    for key, minimum in COMMON_INT_KEYS:
        _int_key(cfg, key, minimum)


def check_normalize(cfg: dict[str, Any], allowed, where: str = ""):
    """``cfg["normalize"]``: a bool, or a mapping of the ``allowed`` keys (``where``
    follows "unknown normalize key(s) ..." in the error). Returns it."""
    norm = cfg["normalize"]
    if isinstance(norm, dict):
        bad = sorted(set(norm) - set(allowed))
        if bad:
            raise ConfigError(f"unknown normalize key(s) {', '.join(map(repr, bad))}{where}; "
                              f"allowed: {', '.join(allowed)}")
    elif not isinstance(norm, bool):
        raise ConfigError(f"normalize must be true, false or a mapping, got {norm!r}")
    return norm


def parse_schedule(key: str, value):
    """A number, or ``<name>_<number>`` with ``name`` in :data:`SCHEDULES`."""
    if _is_number(value):
        return value
    if isinstance(value, str) and "_" in value:
        name, _, number = value.partition("_")
        if name in SCHEDULES:
            try:
                start = float(number)
            except ValueError:
                start = math.nan
            if math.isfinite(start):
                return SCHEDULES[name](start)
    raise ConfigError(
        f"{key} must be a number or a schedule '<name>_<number>' with name one of "
        f"{', '.join(SCHEDULES)} (e.g. lin_3e-4), got {value!r}"
    )


def check_env_keys(cfg: dict[str, Any]) -> None:
    """The keys every backend shares that say what to train on: ``env``, ``env_kwargs``,
    ``wrappers``, ``target_step_ms`` (``cfg`` filled with defaults; fixed in place)."""
    if not isinstance(cfg["env"], str) or not cfg["env"]:
        raise ConfigError(f"env must be a registered environment id, got {cfg['env']!r}")
    import gymnasium as gym

    import gradelastic_env  # noqa: F401  (registers the ids)

    if cfg["env"] not in gym.registry:
        ours = ", ".join(gradelastic_env.ENV_IDS)
        raise ConfigError(f"env {cfg['env']!r} is not a registered id (this package's: {ours})")

    if cfg["env_kwargs"] is None:
        cfg["env_kwargs"] = {}
    if not isinstance(cfg["env_kwargs"], dict):
        raise ConfigError(f"env_kwargs must be a mapping, got {cfg['env_kwargs']!r}")
    if "render_mode" in cfg["env_kwargs"]:
        raise ConfigError("env_kwargs.render_mode is set by the scripts; remove it")
    from .wrappers import WRAPPERS

    if cfg["wrappers"] is None:
        cfg["wrappers"] = []
    if not isinstance(cfg["wrappers"], list) or any(w not in WRAPPERS for w in cfg["wrappers"]):
        raise ConfigError(
            f"wrappers must be a list of names from {', '.join(WRAPPERS)}, got {cfg['wrappers']!r}"
        )
    budget = cfg["env_kwargs"].get("element_budget")
    if budget is not None and (not _is_int(budget) or budget < 1):
        raise ConfigError(
            f"env_kwargs.element_budget must be an integer >= 1 or null, got {budget!r}"
        )
    target = cfg["target_step_ms"]
    if target is not None:
        if not _is_number(target) or target <= 0:
            raise ConfigError(f"target_step_ms must be a positive number or null, got {target!r}")
        if budget is not None:
            raise ConfigError(
                "give either env_kwargs.element_budget or target_step_ms, not both "
                f"(got element_budget={budget!r}, target_step_ms={target!r})"
            )


def validate_config(raw: dict[str, Any]) -> dict[str, Any]:
    """Fill defaults and check every key; returns the resolved (plain-data) config."""
    if not isinstance(raw, dict):
        raise ConfigError("a config must be a mapping of keys")
    backend = raw.get("backend", RUN_KEYS["backend"][0])
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "rllib":
        from .rllib_config import validate_rllib_config

        return validate_rllib_config(raw)
    cfg = {key: copy.deepcopy(default) for key, (default, _) in RUN_KEYS.items()}
    cfg.update(copy.deepcopy(raw))

    if not isinstance(cfg["algo"], str) or cfg["algo"].lower() not in ALGORITHMS:
        raise ConfigError(f"algo must be one of {', '.join(ALGORITHMS)}, got {cfg['algo']!r}")
    cfg["algo"] = cfg["algo"].lower()
    algo_cls = _algorithms()[cfg["algo"]]
    allowed_algo = sorted(set(inspect.signature(algo_cls.__init__).parameters) - _RESERVED_ALGO_ARGS)
    unknown = sorted(set(cfg) - set(RUN_KEYS) - set(allowed_algo))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {', '.join(map(repr, unknown))} for algo {cfg['algo']!r}; "
            f"allowed run keys: {', '.join(RUN_KEYS)}; allowed {cfg['algo']} keys: "
            f"{', '.join(allowed_algo)}"
        )

    check_env_keys(cfg)

    _int_key(cfg, "n_envs", 1)
    check_common_int_keys(cfg)
    _int_key(cfg, "log_interval", 1)
    if cfg["vec_env"] not in VEC_ENVS:
        raise ConfigError(f"vec_env must be one of {', '.join(VEC_ENVS)}, got {cfg['vec_env']!r}")

    check_normalize(cfg, NORMALIZE_KEYS)
    check_observation(cfg)

    if not isinstance(cfg["policy"], str) or cfg["policy"] not in algo_cls.policy_aliases:
        raise ConfigError(
            f"policy must be one of {', '.join(algo_cls.policy_aliases)} for {cfg['algo']}, "
            f"got {cfg['policy']!r}"
        )
    pk = cfg["policy_kwargs"]
    if pk is None:
        pk = cfg["policy_kwargs"] = {}
    if not isinstance(pk, dict):
        raise ConfigError(f"policy_kwargs must be a mapping, got {pk!r}")
    policy_cls = algo_cls.policy_aliases[cfg["policy"]]
    allowed_pk = sorted(
        set(inspect.signature(policy_cls.__init__).parameters)
        - {"self", "observation_space", "action_space", "lr_schedule"}
    )
    bad = sorted(set(pk) - set(allowed_pk))
    if bad:
        raise ConfigError(
            f"unknown policy_kwargs key(s) {', '.join(map(repr, bad))} for "
            f"{cfg['algo']} {cfg['policy']}; allowed: {', '.join(allowed_pk)}"
        )
    if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
        raise ConfigError(
            f"policy_kwargs.activation_fn must be one of {', '.join(ACTIVATIONS)}, "
            f"got {pk['activation_fn']!r}"
        )
    from .cnn import FEATURE_EXTRACTORS

    extractor = pk.get("features_extractor_class")
    if extractor is not None and extractor not in FEATURE_EXTRACTORS:
        raise ConfigError(
            f"policy_kwargs.features_extractor_class must be one of "
            f"{', '.join(FEATURE_EXTRACTORS)} (agents.cnn), got {extractor!r}"
        )
    for key in ("optimizer_class", "net_arch_class"):
        if key in pk:
            raise ConfigError(f"policy_kwargs.{key} names a Python class; it cannot be set from YAML")
    for key in _SCHEDULED_ARGS:
        if key in cfg and cfg[key] is not None:
            parse_schedule(key, cfg[key])
    return cfg


def check_observation(cfg: dict[str, Any]) -> None:
    """``observation`` and ``pixels`` (``cfg`` filled with defaults; ``pixels`` gets its
    defaults filled in place when ``observation`` is ``pixels``)."""
    from .wrappers import PIXEL_DEFAULTS, PIXEL_ENVS, pixel_wrappers

    obs = cfg["observation"]
    if obs not in OBSERVATIONS:
        raise ConfigError(f"observation must be one of {', '.join(OBSERVATIONS)}, got {obs!r}")
    pixels = cfg["pixels"]
    if pixels is None:
        pixels = cfg["pixels"] = {}
    if not isinstance(pixels, dict):
        raise ConfigError(f"pixels must be a mapping of {', '.join(PIXEL_DEFAULTS)}, got {pixels!r}")
    if obs != "pixels":
        if pixels:
            raise ConfigError(f"pixels options are for observation: pixels (got observation: "
                              f"{obs}, pixels: {pixels!r})")
        return
    try:
        pixel_wrappers(pixels)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    cfg["pixels"] = {**PIXEL_DEFAULTS, **pixels}
    if cfg["env"] not in PIXEL_ENVS:
        raise ConfigError(f"observation: pixels draws {', '.join(PIXEL_ENVS)}'s scene; "
                          f"env must be one of {', '.join(PIXEL_ENVS)}, got {cfg['env']!r}")
    if cfg["wrappers"]:
        raise ConfigError("observation: pixels draws the env's own observation (frame: goal "
                          "turns the picture and the action itself); wrappers must be [], "
                          f"got {cfg['wrappers']!r}")
    norm = cfg["normalize"]
    if norm is True or (isinstance(norm, dict) and norm.get("norm_obs", True)):
        raise ConfigError("observation: pixels needs normalize.norm_obs: false (the policy "
                          "scales the uint8 frames by 1/255 itself), e.g. normalize: "
                          f"{{norm_obs: false, norm_reward: true}}; got normalize: {norm!r}")


def observation_wrappers(cfg: dict[str, Any]):
    """``(single, vector)`` lists of the callables that give a validated config's
    ``observation`` (none for ``state``), applied after its ``wrappers``."""
    if cfg.get("observation", "state") != "pixels":
        return [], []
    from .wrappers import pixel_wrappers

    single, vector = pixel_wrappers(cfg.get("pixels"))
    return [single], [vector]


def algorithm_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """The algorithm's constructor keywords of a validated config, schedules built."""
    out = {}
    for key, value in cfg.items():
        if key in RUN_KEYS:
            continue
        if key in _SCHEDULED_ARGS and value is not None:
            value = parse_schedule(key, value)
        elif key == "train_freq" and isinstance(value, list):
            value = tuple(value)
        out[key] = value
    return out


def policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    pk = dict(cfg["policy_kwargs"])
    if "activation_fn" in pk:
        pk["activation_fn"] = _activations()[pk["activation_fn"]]
    if "features_extractor_class" in pk:
        from .cnn import features_extractor

        pk["features_extractor_class"] = features_extractor(pk["features_extractor_class"])
    return pk

"""An RLlib checkpoint as a policy that acts on one single env's observations.

:class:`RLlibPolicy` loads from an Algorithm checkpoint (``algo.save_to_path``; a
run's ``model/``, ``best/best_model/`` or ``checkpoints/model_<N>_steps/``) what
RLlib's env runners apply between an observation and an action, and applies it to
one observation at a time, without Ray workers:

1. the observation filter: RLlib's ``MeanStdFilter`` connector with the running
   statistics of ``env_runner/env_to_module_connector/MeanStdFilter`` (the env
   runners' merged statistics), frozen (``update_stats=False``); none when the run
   had ``normalize: false``;
2. the network: ``RLModule.from_checkpoint`` of the learner's module
   (``learner_group/learner/rl_module/default_policy``) and its
   ``forward_inference``;
3. the action: the module's action distribution, its mode
   (``to_deterministic()``) with ``deterministic=True``, else a sample from the
   exploration distribution; then, as the module-to-env connector does, unsquashed
   to the action space (the config's ``normalize_actions``) or clipped to it
   (``clip_actions``).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

from gradelastic_env.extras import require

__all__ = ["RLlibPolicy", "MODULE_PATH", "FILTER_PATH"]

# where the pieces are inside an Algorithm checkpoint (single-agent, one learner)
MODULE_PATH = Path("learner_group") / "learner" / "rl_module" / "default_policy"
FILTER_PATH = Path("env_runner") / "env_to_module_connector" / "MeanStdFilter"


class RLlibPolicy:
    """The policy of an RLlib Algorithm checkpoint at ``path`` for observations of
    ``observation_space`` and actions of ``action_space`` (the single env's, after
    the run's wrappers)."""

    def __init__(self, path, observation_space, action_space, seed: int | None = None):
        require("ray.rllib", "loading an RLlib checkpoint (backend: rllib)")
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        self.path = Path(path).resolve()  # RLlib reads through pyarrow, which wants it absolute
        if not (self.path / "rllib_checkpoint.json").exists():
            raise FileNotFoundError(f"no RLlib checkpoint at {self.path}")
        self.observation_space = observation_space
        self.action_space = action_space
        with open(self.path / "class_and_ctor_args.pkl", "rb") as f:
            config = pickle.load(f)["ctor_args_and_kwargs"][0][0]  # the AlgorithmConfig's dict
        self.normalize_actions = bool(config.get("normalize_actions", True))
        self.clip_actions = bool(config.get("clip_actions", False))
        self.module = RLModule.from_checkpoint(self.path / MODULE_PATH)
        self.module.eval()
        self.obs_filter = None
        if (self.path / FILTER_PATH).exists():
            from ray.rllib.connectors.env_to_module import MeanStdFilter

            self.obs_filter = MeanStdFilter(update_stats=False)
            # the spaces after construction, as a connector pipeline sets them (the
            # filter's output space needs its clip value, set after ConnectorV2.__init__)
            self.obs_filter.input_observation_space = observation_space
            self.obs_filter.input_action_space = action_space
            self.obs_filter.restore_from_path(self.path / FILTER_PATH)
        self._torch = torch
        if seed is not None:
            torch.manual_seed(seed)

    def filter(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the module sees it (the frozen MeanStdFilter)."""
        if self.obs_filter is None:
            return np.asarray(obs, dtype=np.float32)
        from ray.rllib.env.single_agent_episode import SingleAgentEpisode

        episode = SingleAgentEpisode(observations=[np.asarray(obs)],
                                     observation_space=self.observation_space,
                                     action_space=self.action_space)
        self.obs_filter(rl_module=self.module, batch={}, episodes=[episode])
        return np.asarray(episode.get_observations(-1), dtype=np.float32)

    def __call__(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        from ray.rllib.core.columns import Columns
        from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

        torch = self._torch
        batch = {Columns.OBS: torch.from_numpy(self.filter(obs)[None])}
        with torch.no_grad():
            out = self.module.forward_inference(batch)
            inputs = out[Columns.ACTION_DIST_INPUTS]
            if deterministic:
                dist = self.module.get_inference_action_dist_cls().from_logits(inputs)
                action = dist.to_deterministic().sample()
            else:
                action = self.module.get_exploration_action_dist_cls().from_logits(inputs).sample()
        action = action[0].numpy()
        if self.normalize_actions:
            action = unsquash_action(action, self.action_space)
        elif self.clip_actions:
            action = clip_action(action, self.action_space)
        return np.asarray(action, dtype=self.action_space.dtype)

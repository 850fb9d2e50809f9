# PPO on GradElastic/Push-v0 with Ray RLlib (its current API stack: RLModule and
# Learner, env runners, connectors): python -m agents.train --config
# configs/agents/push_rllib.yaml [--address HOST:PORT]. The scene, wrapper and
# PPO settings follow push_ppo.yaml (SB3): 24 elements, the goal_frame wrapper,
# batches of 4096 steps in 4 minibatches of 1024, 10 epochs, lr linear from 6e-4.
# Each env runner (a Ray actor, 1 CPU) steps 16 copies in the env's native batch;
# the learner runs in the driver. RLlib has no reward normalisation: the value
# function learns the raw returns (vf_clip_param off).
backend: rllib
env: GradElastic/Push-v0
algo: ppo
env_kwargs:
  element_budget: 24
wrappers: [goal_frame]
num_env_runners: 2
num_envs_per_env_runner: 16
num_cpus_per_env_runner: 1
rollout_fragment_length: 128
normalize: {clip_obs: 10.0}   # RLlib's MeanStdFilter on observations
# free_log_std: the policy's log std is one free parameter, as in SB3's MlpPolicy, not
# an output of the network (RLlib's default); with the network's std the entropy
# fell from 2.9 to -1.9 by 1.2M steps and the deterministic success stayed at 0.41.
model:
  fcnet_hiddens: [64, 64]
  fcnet_activation: tanh
  vf_share_layers: false
  free_log_std: true
total_timesteps: 1200000
seed: 0
torch_threads: 1
eval_freq: 100000
eval_episodes: 10
checkpoint_freq: 250000
# PPOConfig.training
lr: lin_6e-4
train_batch_size_per_learner: 4096
minibatch_size: 1024
num_epochs: 10
gamma: 0.99
lambda_: 0.95
clip_param: 0.2
use_kl_loss: false
vf_loss_coeff: 0.5
vf_clip_param: .inf
entropy_coeff: 0.0
grad_clip: 0.5
grad_clip_by: global_norm

# PPO on GradElastic/Push-v0: >= 90% success in under 4 minutes (2 cores).
# The element budget keeps steps fast: 24 elements is a 10-voxel ball (75
# vertices, 40 on the surface, 4 sub-steps per control step). vec_env native
# steps the 32 copies in one call (the ids' vector entry point); PPO's learner is
# the larger cost, so the rollout of 32 x 128 steps is cut into 4 minibatches of
# 1024 (a minibatch of 1024 costs about 1.8x one of 256 on this CPU; the learning
# rate doubled for the larger batch). The goal_frame wrapper (agents/wrappers.py)
# shows the policy the scene in the body-to-goal frame; without it PPO stays at a
# few % success after 500k steps (it learns to touch the body, not to go round).
env: GradElastic/Push-v0
algo: ppo
env_kwargs:
  element_budget: 24
wrappers: [goal_frame]
n_envs: 32
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [64, 64]
  activation_fn: tanh
  log_std_init: -0.5
total_timesteps: 1200000
seed: 0
torch_threads: 1
eval_freq: 100000
eval_episodes: 10
checkpoint_freq: 250000
# PPO hyperparameters
n_steps: 128
batch_size: 1024
n_epochs: 10
learning_rate: lin_6e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
max_grad_norm: 0.5

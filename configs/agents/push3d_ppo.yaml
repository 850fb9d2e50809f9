# PPO on GradElastic/Push3D-v0: a soft ball (8 voxels across, 56 elements) on a table,
# pushed by a vertical cylinder to a goal on the table. The goal_frame_3d wrapper
# (agents/wrappers.py) shows the policy the scene in the body-to-goal frame turned
# about the vertical, as goal_frame does for Push-v0; vec_env native steps the 32
# copies in one call.
env: GradElastic/Push3D-v0
algo: ppo
env_kwargs:
  surface_points: 32
wrappers: [goal_frame_3d]
n_envs: 32
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [64, 64]
  activation_fn: tanh
  log_std_init: -0.5
total_timesteps: 1500000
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

# PPO on GradElastic/Push3D-v0: a soft ball on a table, pushed by a vertical
# cylinder to a goal on the table. The goal_frame_3d wrapper (agents/wrappers.py)
# shows the policy the scene in the body-to-goal frame turned about the vertical, as
# goal_frame does for Push-v0; vec_env native steps the 32 copies in one call.
# As push_ppo.yaml takes a coarser mesh (element_budget), this takes a ball 6 voxels
# across (27 elements) instead of the scene's 8 (56): the same 0.4 m ball, about 3x
# the steps/s while the cylinder pushes; and 8 observed surface points instead of 64.
# An entropy bonus and a wider start (log_std_init 0) keep it exploring: without
# them PPO settled on touching the ball's side (0.0-0.2 in evaluation to 1.5M steps).
env: GradElastic/Push3D-v0
algo: ppo
env_kwargs:
  size: 6
  surface_points: 8
wrappers: [goal_frame_3d]
n_envs: 32
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: 0.0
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
ent_coef: 0.01
max_grad_norm: 0.5

# PPO on GradElastic/Shape3D-v0: a firm clay ball (8 voxels across, 56 elements) on a
# table, pressed by a sphere that moves in 3D into a target (a flat top, dents of two
# depths, a squeeze), success at a voxel IoU of success_threshold. The raw observation
# (32 surface points, the sphere, the body's centre, the target's extent along 32
# directions); vec_env native steps the 16 copies in one call.
env: GradElastic/Shape3D-v0
algo: ppo
env_kwargs:
  surface_points: 32
n_envs: 16
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -0.5
total_timesteps: 1000000
seed: 0
torch_threads: 1
eval_freq: 100000
eval_episodes: 10
checkpoint_freq: 200000
# PPO hyperparameters
n_steps: 256
batch_size: 1024
n_epochs: 10
learning_rate: lin_3e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
max_grad_norm: 0.5

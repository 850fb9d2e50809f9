# PPO on GradElastic/Shape3D-v0: a firm clay ball (8 voxels across, 56 elements) on a
# table, pressed by a sphere that moves in 3D into a target (a flat top, dents of two
# depths, a squeeze), success at a voxel IoU of success_threshold. The shape3d_press
# wrapper (agents/wrappers.py) reads the action as a press: one of 9 sites of the
# target's frame (5 on the top, 4 on the sides) and a level (5, of the body's height or
# radius); it drives the sphere over, in, holds and withdraws, and shows the policy the
# press in progress and the presses made per site. It changes neither dynamics, reward
# nor success. vec_env native steps the 16 copies in one call.
env: GradElastic/Shape3D-v0
algo: ppo
wrappers: [shape3d_press]
n_envs: 16
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: tanh
total_timesteps: 300000
seed: 0
torch_threads: 1
eval_freq: 50000
eval_episodes: 20
checkpoint_freq: 100000
# PPO hyperparameters
n_steps: 128
batch_size: 512
n_epochs: 10
learning_rate: lin_3e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.01
max_grad_norm: 0.5

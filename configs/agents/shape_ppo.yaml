# PPO on GradElastic/Shape-v0. The mesh comes from a target step time: the
# script measures this machine's per-vertex cost and picks the most accurate
# mesh whose predicted env step (physics + the IoU raster) fits 0.35 ms (on an idle 2-core machine: ~68 elements).
env: GradElastic/Shape-v0
algo: ppo
target_step_ms: 0.35
n_envs: 8
vec_env: DummyVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -0.5
total_timesteps: 400000
seed: 0
torch_threads: 1
eval_freq: 50000
eval_episodes: 10
checkpoint_freq: 100000
# PPO hyperparameters
n_steps: 256
batch_size: 256
n_epochs: 10
learning_rate: lin_3e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
max_grad_norm: 0.5

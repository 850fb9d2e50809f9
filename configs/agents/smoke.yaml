# A tiny run for the tests: a few hundred steps on the smallest Push mesh.
env: GradElastic/Push-v0
algo: ppo
env_kwargs:
  element_budget: 16
n_envs: 2
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [16, 16]
  activation_fn: tanh
total_timesteps: 256
seed: 0
eval_freq: 128
eval_episodes: 1
checkpoint_freq: 128
# PPO
n_steps: 64
batch_size: 64
n_epochs: 2
learning_rate: lin_3e-4
gamma: 0.99

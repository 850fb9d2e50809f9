# SAC on GradElastic/Push-v0 (off-policy; fewer env steps, more compute per step:
# about 60-75 steps/s once the gradient steps begin on this project's 2 idle cores,
# about 50 beside two busy processes; see the README's learning curves). Same mesh
# and wrapper as push_ppo.yaml.
env: GradElastic/Push-v0
algo: sac
env_kwargs:
  element_budget: 24
wrappers: [goal_frame]
n_envs: 1
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [256, 256]
  activation_fn: relu
total_timesteps: 200000
seed: 0
torch_threads: 1
eval_freq: 20000
eval_episodes: 10
checkpoint_freq: 50000
log_interval: 10
# SAC hyperparameters
learning_rate: 3.0e-4
buffer_size: 300000
learning_starts: 2000
batch_size: 256
tau: 0.005
gamma: 0.98
train_freq: 1
gradient_steps: 1
ent_coef: auto

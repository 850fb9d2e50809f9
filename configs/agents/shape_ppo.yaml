# PPO on GradElastic/Shape-v0 (defaults of gradelastic_env/envs/scenes/shape.yaml: a firm
# clay disk (young_modulus 15 kPa at 1500 kg/m^3), pressed by a broad circle, radius 0.12; one-sided
# targets flat_0.4 / flat_0.5 / dent_0.7 / dent_0.9 at a random orientation,
# success at IoU 0.88). 40 elements is the default mesh (size-16 ball, 64 surface
# vertices, 13 sub-steps per control step, ~0.26 ms per env step). The
# shape_frame wrapper (agents/wrappers.py) shows the policy the scene in the
# target's frame, plus where the body sticks out of the target (the "excess"
# per direction), and reads the action as (toward the body, round it); it
# changes neither dynamics, reward nor success.
env: GradElastic/Shape-v0
algo: ppo
env_kwargs:
  element_budget: 40
wrappers: [shape_frame]
n_envs: 8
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
batch_size: 256
n_epochs: 10
learning_rate: lin_3e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
max_grad_norm: 0.5

# PPO on GradElastic/Shape-v0 (defaults of gradelastic_env/envs/scenes/shape.yaml: a firm
# clay disk (young_modulus 15 kPa at 1500 kg/m^3), pressed by a broad circle, radius 0.12;
# the default family of two-sided (ellipse_1.4/1.5, squeeze_0.65/0.7) and one-sided
# (flat_0.4/0.5, dent_0.7/0.9) targets at a random orientation, success at IoU 0.88).
# 40 elements is the default mesh (size-16 ball, 64 surface vertices, 13 sub-steps per
# control step). The shape_press wrapper (agents/wrappers.py) shows the policy the scene
# in the target's frame, with where the body sticks out of the target (the "excess" per
# direction, also seen from the circle), and reads the action as a press: from which
# side (a turn round the body from where the circle is, 0 "here", 1 "the far side")
# and how deep; it steers the circle round the body to that side and in. It changes
# neither dynamics, reward nor success. gSDE (use_sde) holds the exploration noise
# for sde_sample_freq steps, so a press elsewhere is explored as a press, not jitter.
env: GradElastic/Shape-v0
algo: ppo
env_kwargs:
  element_budget: 40
wrappers: [shape_press]
n_envs: 16
vec_env: native   # the env's vector batch via the SB3 adapter; also DummyVecEnv, SubprocVecEnv
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -2.5
total_timesteps: 800000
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
ent_coef: 0.0
max_grad_norm: 0.5
use_sde: true
sde_sample_freq: 32

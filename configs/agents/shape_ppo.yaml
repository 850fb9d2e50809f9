# PPO on GradElastic/Shape-v0 (defaults of gradelastic_env/envs/scenes/shape.yaml: a firm
# clay disk (young_modulus 15 kPa at 1500 kg/m^3), pressed by a broad circle, radius 0.12;
# the default family of two-sided (ellipse_1.4/1.5, squeeze_0.65/0.7) and one-sided
# (flat_0.4/0.5, dent_0.7/0.9) targets at a random orientation, success at IoU 0.88).
# 40 elements is the default mesh (size-16 ball, 64 surface vertices, 13 sub-steps per
# control step). The shape_press wrapper (agents/wrappers.py) shows the policy the scene
# in the target's frame, with where the body sticks out of the target (the "excess" per
# direction), and reads the action as a press: which of 8 sides of the target's frame
# and how deep (3 depths, a MultiDiscrete action). It steers the circle round the body
# to that side and in, and holds the side until the circle has pressed there for 3
# steps, so a policy that hesitates between sides still gets one pressed. It changes
# neither dynamics, reward nor success.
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
total_timesteps: 250000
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

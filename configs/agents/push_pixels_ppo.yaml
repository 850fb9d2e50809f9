# PPO on GradElastic/Push-v0 from pictures: observation: pixels (agents.wrappers.Pixels)
# draws the scene at 64 x 64 in gray (each pixel the sum of the levels of what covers
# it: body 128, circle 80, goal 40, outside the walls 24), the last 4 frames stacked
# along the channels (velocities only show as motion between frames). frame: goal
# draws it in goal_frame's frame (centred on the body, the goal straight to the
# right) and rotates the action back, as goal_frame does for the state observation;
# frame: world draws the arena as it is; color: rgb gives each thing a channel (3
# channels a frame, about 1.7x the CNN's cost). The CNN is agents.cnn's small_cnn
# (4x4 stride 4 and 3x3 stride 2 convolutions, 128 features): SB3's NatureCNN costs
# about 2x as much a sample (python -m agents.bench_pixels). The scene, batch and
# learning rate are push_ppo.yaml's; 4 epochs a rollout instead of 10, since the
# learner (a CNN now) is the cost. The README's "Pixels" section has the measured run.
env: GradElastic/Push-v0
algo: ppo
env_kwargs:
  element_budget: 24
observation: pixels
pixels: {size: 64, stack: 4, frame: goal, view: 1.0, color: gray}
n_envs: 32
vec_env: native   # also DummyVecEnv, SubprocVecEnv (the wrapper's single-env form)
normalize: {norm_obs: false, norm_reward: true}
policy: CnnPolicy
policy_kwargs:
  features_extractor_class: small_cnn
  features_extractor_kwargs: {features_dim: 128}
  net_arch: [64, 64]
  activation_fn: tanh
  log_std_init: -0.5
total_timesteps: 500000
seed: 0
torch_threads: 1
eval_freq: 100000
eval_episodes: 10
checkpoint_freq: 100000
# PPO hyperparameters
n_steps: 128
batch_size: 1024
n_epochs: 4
learning_rate: lin_6e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
max_grad_norm: 0.5

scenario_overrides:
  reward:
    precision_bonus: 1.0
    error_scale: 0.002
obs_mode: segmented
num_worlds: 64
total_timesteps: 1200000
max_minutes: 30
seed: 0
device: cpu
torch_threads: 1
lr_final: 1.0e-05
residual_scale: 0.05
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
policy:
  net_arch:
  - 64
  - 64
  activation: tanh
  log_std_init: -3.0
ppo:
  learning_rate: 0.0003
  n_steps: 64
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
eval:
  freq: 300000
  seeds: 4
  seed_start: 1000
  transient: 10.0
checkpoint_freq: 0
tensorboard: false
memory:
  kind: filter
scenario: random_leader
recipe: random_leader_segmented_filtered_residual
checkpoint:
  evaluation:
    image_error_after_transient: 0.0013112036856917904
    world_error_after_transient: 0.6417871365215454
    success_rate: 1.0
    terminations: 0
    timesteps: 1204224
    ratio_to_reference: 0.69789012050038
  wall_seconds: 277.81550251000226
  timesteps: 1204224

scenario_overrides:
  reward:
    precision_bonus: 1.0
    error_scale: 0.0001
obs_mode: null
num_worlds: 32
total_timesteps: 8000000
max_minutes: 15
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
  log_std_init: -1.0
ppo:
  learning_rate: 0.0003
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
eval:
  freq: 500000
  seeds: 4
  seed_start: 1000
  transient: 10.0
checkpoint_freq: 0
tensorboard: false
scenario: random_leader
checkpoint:
  evaluation:
    image_error_after_transient: 6.011781144218019e-05
    world_error_after_transient: 0.6405438115149904
    success_rate: 1.0
    terminations: 0
    timesteps: 8003584
    ratio_to_reference: 0.25852566255714593
  wall_seconds: 587.2152709930006
  timesteps: 8003584

scenario_overrides:
  sensor:
    image_size: 64
  reward:
    precision_bonus: 1.0
    error_scale: 0.002
obs_mode: image
num_worlds: 32
total_timesteps: 600000
max_minutes: 30
seed: 0
device: cpu
torch_threads: 1
lr_final: 1.0e-05
residual_scale: null
normalize:
  obs: false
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
  batch_size: 512
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
eval:
  freq: 150000
  seeds: 4
  seed_start: 1000
  transient: 10.0
checkpoint_freq: 0
tensorboard: false
scenario: random_leader
recipe: random_leader_image_cnn
checkpoint:
  evaluation:
    image_error_after_transient: 0.29966176814487394
    world_error_after_transient: 5.741908638239185
    success_rate: 0.0
    terminations: 8
    timesteps: 606208
    ratio_to_reference: 0.757090949357942
  wall_seconds: 1002.1268943620016
  timesteps: 606208

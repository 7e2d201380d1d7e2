scenario_overrides:
  reward:
    precision_bonus: 1.0
    error_scale: 0.002
obs_mode: segmented
num_worlds: 64
total_timesteps: 3000000
max_minutes: 30
seed: 0
device: cpu
torch_threads: 1
lr_final: 1.0e-05
residual_scale: null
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
  lstm_hidden_size: 64
ppo:
  learning_rate: 0.0003
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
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
algorithm: recurrent_ppo
scenario: random_leader
recipe: random_leader_segmented_lstm
checkpoint:
  evaluation:
    image_error_after_transient: 0.0020145822667129876
    world_error_after_transient: 0.6405105379206742
    success_rate: 1.0
    terminations: 0
    timesteps: 3006464
    ratio_to_reference: 1.0722644210174512
  timesteps: 3006464

scenario_overrides:
  reward:
    precision_bonus: 1.0
    error_scale: 0.002
obs_mode: features
num_worlds: 64
total_timesteps: 8192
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
  log_std_init: -3.0
  features_extractor: deep_sets
  features_extractor_kwargs:
    point_net:
    - 32
    pooling:
    - mean
    - max
ppo:
  learning_rate: 0.0003
  n_steps: 64
  batch_size: 2048
  n_epochs: 3
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
eval:
  freq: 0
  seeds: 4
  seed_start: 1000
  transient: 10.0
checkpoint_freq: 0
tensorboard: false
cloning:
  timesteps: 131072
  dagger_from: 0.5
scenario: random_leader
recipe: random_leader_features

scenario_overrides:
  reward:
    precision_bonus: 1.0
    error_scale: 0.002
obs_mode: features
num_worlds: 64
total_timesteps: 2000000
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
ppo:
  learning_rate: 0.0001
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
  freq: 250000
  seeds: 4
  seed_start: 1000
  transient: 10.0
checkpoint_freq: 0
tensorboard: false
memory:
  kind: estimator
  path: baselines/pretrained/estimator_random_leader_features
init_from: baselines/pretrained/ppo_random_leader
scenario: random_leader
recipe: random_leader_features_estimator
checkpoint:
  evaluation:
    image_error_after_transient: 0.0019252402526572015
    world_error_after_transient: 0.6408354021233216
    success_rate: 1.0
    terminations: 0
    timesteps: 1000064
    ratio_to_reference: 1.031616784430667
  timesteps: 1000064

scenario:
  name: random_leader
  id: RandomLeader-v0
  description: 'Two followers hold a V behind a leader whose (v, omega) schedule is
    drawn anew at every reset; followers start near their slots with random pose errors;
    actuators saturate.

    '
  dt: 0.1
  substeps: 1
  duration: 40.0
  camera:
    z_ground: -1.0
    r_min: 0.1
    r_max: 0.9
  robot_radius: 0.15
  leaders:
  - pose:
    - 0.0
    - 0.0
    - 0.0
    schedule: random
  random_schedule:
    segment_duration:
    - 3.0
    - 10.0
    v:
    - 0.2
    - 0.6
    omega:
    - -0.15
    - 0.15
  followers:
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: 30.0
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: -30.0
  init_noise:
    xy: 0.4
    theta: 0.3
  controller:
    k1: 2.5
    k2: 1.76
  actuators:
    v_max: 1.5
    omega_max: 1.5
    limits: true
  reward:
    effort_weight: 0.01
    termination_penalty: 100.0
    precision_bonus: 1.0
    error_scale: 0.002
  termination:
    lost: true
    collision: true
  sensor:
    image_size: 64
scenario_source: configs/scenarios/random_leader.yaml
obs_mode: image
checkpoint: baselines/pretrained/ppo_image_cnn_random_leader
checkpoint_kind: ppo
checkpoint_config:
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
checkpoints:
- folder: baselines/pretrained/ppo_image_cnn_random_leader
  kind: ppo
  label: ppo
  config:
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
also: []
seeds:
- 100
- 101
- 102
- 103
- 104
- 105
- 106
- 107
- 108
- 109
settings:
  transient: 10.0
  settle_tol: 0.01
  success_tol: 0.05
baseline: zero

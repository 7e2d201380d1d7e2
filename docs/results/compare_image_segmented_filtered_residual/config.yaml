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
  termination:
    lost: true
    collision: true
scenario_source: configs/scenarios/random_leader.yaml
obs_mode: image_segmented
checkpoint: /work/main/baselines/pretrained/ppo_filtered_residual_random_leader_segmented
checkpoint_kind: ppo
checkpoint_config:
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
checkpoints:
- folder: /work/main/baselines/pretrained/ppo_filtered_residual_random_leader_segmented
  kind: ppo
  label: ppo
  config:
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
also:
- filtered_reference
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

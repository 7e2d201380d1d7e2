scenario:
  name: v_formation
  id: VFormation-v0
  description: 'Two followers hold a V behind a leader that drives straight, circles
    (omega = 0.1 for 10 <= t < 88) and drives straight again. The followers start
    in each other''s slots and flip sides in the first seconds. Faithful reproduction:
    no actuator limits, the paper''s gains.

    '
  dt: 0.05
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
  followers:
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: 30.0
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: -30.0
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
    error_scale: 3.0e-05
  termination:
    lost: true
    collision: false
  random_schedule:
    segment_duration:
    - 5.0
    - 30.0
    v:
    - 0.4
    - 0.6
    omega:
    - -0.03
    - 0.13
  init_noise:
    xy: 0.4
    theta: 0.3
scenario_source: configs/scenarios/v_formation.yaml
obs_mode: oracle
checkpoint: baselines/pretrained/ppo_v_formation
checkpoint_kind: ppo
checkpoint_config:
  scenario_overrides:
    leaders:
    - pose:
      - 0.0
      - 0.0
      - 0.0
      schedule: random
    random_schedule:
      segment_duration:
      - 5.0
      - 30.0
      v:
      - 0.4
      - 0.6
      omega:
      - -0.03
      - 0.13
    duration: 40.0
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
    actuators:
      limits: true
      v_max: 1.5
      omega_max: 1.5
    reward:
      precision_bonus: 1.0
      error_scale: 3.0e-05
  obs_mode: null
  num_worlds: 32
  total_timesteps: 12000000
  max_minutes: 45
  seed: 0
  device: cpu
  torch_threads: 1
  lr_final: 1.0e-06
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
    freq: 1000000
    seeds: 4
    seed_start: 1000
    transient: 10.0
  checkpoint_freq: 0
  tensorboard: false
  scenario: v_formation
  checkpoint:
    evaluation:
      image_error_after_transient: 1.622469955570207e-05
      world_error_after_transient: 0.3386425169440723
      success_rate: 1.0
      terminations: 0
      timesteps: 12001280
      ratio_to_reference: 0.4600662487907536
    wall_seconds: 591.467921726
    timesteps: 12001280
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
- 6
- 7
- 8
- 9
settings:
  transient: 10.0
  settle_tol: 0.01
  success_tol: 0.05

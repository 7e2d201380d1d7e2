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
scenario_source: configs/scenarios/random_leader.yaml
obs_mode: segmented
checkpoint: baselines/pretrained_marl/mappo_random_leader_segmented
checkpoint_kind: mappo
checkpoint_config:
  algorithm: mappo
  scenario: random_leader
  obs_mode: segmented
  scenario_overrides:
    reward:
      precision_bonus: 1.0
      error_scale: 0.002
  num_worlds: 64
  total_timesteps: 1200000
  max_minutes: 14
  seed: 0
  torch_threads: 1
  rollout_steps: 64
  epochs: 10
  minibatch_size: 1024
  learning_rate: 0.0003
  lr_final: 1.0e-05
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coef: 0.0
  critic_coef: 0.5
  max_grad_norm: 0.5
  reward_scale: 0.1
  hidden:
  - 64
  - 64
  norm_steps: 200
  eval_freq: 81920
  eval_seeds: 4
  eval_seed_start: 1000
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

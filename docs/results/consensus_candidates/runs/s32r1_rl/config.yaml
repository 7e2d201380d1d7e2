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
obs_mode: segmented
policy: reference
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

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
  duration: 120.0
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
    schedule:
    - t: 0.0
      v: 0.5
      omega: 0.0
    - t: 10.0
      v: 0.5
      omega: 0.1
    - t: 88.0
      v: 0.5
      omega: 0.0
  followers:
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: 30.0
    init:
      slot_of: follower_1
  - follows: leader_0
    r_d: 0.7071067811865476
    alpha_d_deg: -30.0
    init:
      slot_of: follower_0
  controller:
    k1: 2.5
    k2: 1.76
  actuators:
    v_max: 2.0
    omega_max: 2.0
    limits: false
  reward:
    effort_weight: 0.01
    termination_penalty: 100.0
  termination:
    lost: true
    collision: false
scenario_source: configs/scenarios/v_formation.yaml
obs_mode: segmented
policy: reference
seeds:
- 0
- 1
- 2
- 3
- 4
settings:
  transient: 10.0
  settle_tol: 0.01
  success_tol: 0.05

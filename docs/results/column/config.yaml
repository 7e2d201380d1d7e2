scenario:
  name: column
  id: Column-v0
  description: Three followers in single file, each following the one ahead; the leader
    weaves.
  dt: 0.05
  substeps: 1
  duration: 80.0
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
      v: 0.4
      omega: 0.0
    - t: 15.0
      v: 0.4
      omega: 0.08
    - t: 40.0
      v: 0.4
      omega: -0.08
    - t: 65.0
      v: 0.4
      omega: 0.0
  followers:
  - follows: leader_0
    r_d: 0.618034
    alpha_d_deg: 0.0
  - follows: follower_0
    r_d: 0.618034
    alpha_d_deg: 0.0
  - follows: follower_1
    r_d: 0.618034
    alpha_d_deg: 0.0
  init_noise:
    xy: 0.2
    theta: 0.1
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
scenario_source: configs/scenarios/column.yaml
obs_mode: oracle
policy: reference
seeds:
- 0
- 1
- 2
settings:
  transient: 10.0
  settle_tol: 0.01
  success_tol: 0.05

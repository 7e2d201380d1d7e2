scenario:
  name: wedge
  id: Wedge-v0
  description: Four followers in a two-row wedge behind one leader that turns left,
    then right.
  dt: 0.05
  substeps: 1
  duration: 60.0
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
      omega: 0.06
    - t: 30.0
      v: 0.5
      omega: -0.06
    - t: 50.0
      v: 0.5
      omega: 0.0
  followers:
  - follows: leader_0
    r_d: 0.5
    alpha_d_deg: 20.0
  - follows: leader_0
    r_d: 0.5
    alpha_d_deg: -20.0
  - follows: leader_0
    r_d: 0.75
    alpha_d_deg: 40.0
  - follows: leader_0
    r_d: 0.75
    alpha_d_deg: -40.0
  init_noise:
    xy: 0.3
    theta: 0.15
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
scenario_source: configs/scenarios/wedge.yaml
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

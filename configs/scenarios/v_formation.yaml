# The paper's section 4 simulation (Figure 4), as read in docs/paper.md (schedule, initial condition, errata).
name: v_formation
id: VFormation-v0
description: >
  Two followers hold a V behind a leader that drives straight, circles (omega = 0.1 for
  10 <= t < 88) and drives straight again. The followers start in each other's slots and
  flip sides in the first seconds. Faithful reproduction: no actuator limits, the paper's gains.
dt: 0.05                  # [s] control period (zero-order hold)
substeps: 1               # integration substeps per step (exact arcs)
duration: 120.0           # [s] truncation time
camera:
  z_ground: -1.0          # ground plane height in the camera frame [mirror heights]
  r_min: 0.1              # blind disk of the robot's own body (image radius)
  r_max: 0.9              # sensor's outer image radius, below the horizon (r = 1)
robot_radius: 0.15        # [mirror heights], for collisions and drawing
leaders:
  - pose: [0.0, 0.0, 0.0]
    schedule:             # piecewise constant (v, omega) from time t on
      - {t: 0.0, v: 0.5, omega: 0.0}
      - {t: 10.0, v: 0.5, omega: 0.1}
      - {t: 88.0, v: 0.5, omega: 0.0}
followers:
  - follows: leader_0     # paper's Follower1 (green)
    r_d: 0.7071067811865476
    alpha_d_deg: 30.0
    init: {slot_of: follower_1}
  - follows: leader_0     # paper's Follower2 (blue)
    r_d: 0.7071067811865476
    alpha_d_deg: -30.0
    init: {slot_of: follower_0}
controller: {k1: 2.5, k2: 1.76}
actuators:
  v_max: 2.0              # action scale: command = action * (v_max, omega_max)
  omega_max: 2.0
  limits: false           # the paper's unsaturated controller: actions beyond [-1, 1] are applied
reward: {effort_weight: 0.01, termination_penalty: 100.0}
termination:
  lost: true              # followed robot leaves the sensor annulus
  collision: false        # the paper's robots are points: the flip crosses paths

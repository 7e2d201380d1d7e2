# The RL training task: a V behind a leader with a random schedule, actuator limits.
name: random_leader
id: RandomLeader-v0
description: >
  Two followers hold a V behind a leader whose (v, omega) schedule is drawn anew at every
  reset; followers start near their slots with random pose errors; actuators saturate.
dt: 0.1
substeps: 1
duration: 40.0
camera: {z_ground: -1.0, r_min: 0.1, r_max: 0.9}
robot_radius: 0.15
leaders:
  - pose: [0.0, 0.0, 0.0]
    schedule: random
random_schedule:
  segment_duration: [3.0, 10.0]   # [s] each segment's length, uniform
  v: [0.2, 0.6]                   # leader speed per segment, uniform
  omega: [-0.15, 0.15]            # leader turn rate per segment, uniform
followers:
  - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: 30.0}
  - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: -30.0}
init_noise: {xy: 0.4, theta: 0.3}
controller: {k1: 2.5, k2: 1.76}
actuators: {v_max: 1.5, omega_max: 1.5, limits: true}
reward: {effort_weight: 0.01, termination_penalty: 100.0}
termination: {lost: true, collision: true}

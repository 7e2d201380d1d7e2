methods:
- ego_consensus
seeds: 10
seed_start: 0
scene:
  flow_noise: 0.005
  num_frames: 5
  n_robots: 2
  robot_radius: 0.25
sweeps:
  flow_noise:
  - 0.0
  - 0.0025
  - 0.005
  - 0.01
  - 0.02
  num_frames:
  - 3
  - 5
  - 8
  - 12
  n_robots:
  - 1
  - 2
  - 3
  robot_radius:
  - 0.1
  - 0.25
  - 0.5

recipe: random_leader_features
training:
  scenario: random_leader
  num_worlds: 32
  rollouts: 30
  teacher_rollouts: 4
  action_noise: 0.3
  learning_rate: 0.001
  seed: 0
network:
  hidden:
  - 64
  - 64
evaluation:
  seed_start: 1000
  seeds: 10
  transient: 10.0

# Recipes of the learned estimator (omniform_env/rl/estimator.py): `python -m omniform_env estimator --recipe NAME`.
# training: ESTIMATOR_TRAINING_DEFAULTS, network: ESTIMATOR_DEFAULTS, evaluation: the seeds it is measured on
# after training (disjoint from the comparison seeds 100-109 and from the training stream).
random_leader_features:
  training:
    scenario: random_leader
    num_worlds: 32
    rollouts: 30               # 30 x 400 steps x 64 cameras; ~15 s a rollout on one core
    teacher_rollouts: 4
    action_noise: 0.3
    learning_rate: 1.0e-3
    seed: 0
  network:
    hidden: [64, 64]
  evaluation: {seed_start: 1000, seeds: 10, transient: 10.0}

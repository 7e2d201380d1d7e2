# MAPPO / IPPO through TorchRL (omniform_env/rl/torchrl_marl.py), keyed by recipe; every key of a
# recipe overrides MARL_DEFAULTS there (an unknown key is an error). The resolved config is saved
# beside every checkpoint (marl.json). baselines/train_marl.py flags override what is here.
random_leader:               # MAPPO: a centralised critic on state(); the shipped baselines/pretrained_marl policy
  algorithm: mappo
  scenario: random_leader
  scenario_overrides:        # + exp(-|e| / 1e-3) per step rewards precision (PPO's 1e-4: 3x the eval error in 14 min)
    reward: {precision_bonus: 1.0, error_scale: 1.0e-3}
  num_worlds: 64
  total_timesteps: 6000000
  max_minutes: 14
  lr_final: 1.0e-5
random_leader_ippo:          # the same with a decentralised critic (each follower's observation)
  algorithm: ippo
  scenario: random_leader
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 1.0e-3}
  num_worlds: 64
  total_timesteps: 6000000
  max_minutes: 14
  lr_final: 1.0e-5
random_leader_segmented:     # MAPPO on the perception pipeline's summary observations
  algorithm: mappo
  scenario: random_leader
  obs_mode: segmented
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 1200000
  max_minutes: 14
  lr_final: 1.0e-5

# PPO hyper-parameters in rl_zoo3's format, for the centralised Gymnasium view (the default view of
# every id): one agent commands every follower. configs/ppo.yaml's random_leader recipe, translated:
# one zoo env is one world (its 2 followers' commands in one action), so n_timesteps counts world-steps.
#   python -m rl_zoo3.train --algo ppo --env omniform_env/RandomLeader-v0 --gym-packages omniform_env \
#       --conf-file configs/rl_zoo3/ppo_centralised.yml
omniform_env/RandomLeader-v0:
  env_kwargs:
    view: centralised
    reward: {precision_bonus: 1.0, error_scale: 1.0e-4}   # + exp(-|e| / 1e-4) per step: precision pays
  n_envs: 32
  n_timesteps: !!float 4e6       # = the recipe's 8M follower-steps (2 followers per world)
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True, clip_obs=10.0)"
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"
omniform_env/VFormation-v0:       # the paper's V at dt 0.05, leader schedule drawn around the paper's
  env_kwargs:
    view: centralised
    leaders: [{pose: [0.0, 0.0, 0.0], schedule: random}]
    random_schedule: {segment_duration: [5.0, 30.0], v: [0.4, 0.6], omega: [-0.03, 0.13]}
    duration: 40.0
    followers:
      - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: 30.0}
      - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: -30.0}
    init_noise: {xy: 0.4, theta: 0.3}
    actuators: {limits: true, v_max: 1.5, omega_max: 1.5}
    reward: {precision_bonus: 1.0, error_scale: 3.0e-5}
  n_envs: 32
  n_timesteps: !!float 6e6       # = the recipe's 12M follower-steps
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True, clip_obs=10.0)"
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"

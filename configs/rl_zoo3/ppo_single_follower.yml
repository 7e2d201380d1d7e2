# PPO hyper-parameters in rl_zoo3's format, for the single-follower Gymnasium view: follower 0 learns,
# the others run the reference policy, eq. (13). configs/ppo.yaml's random_leader recipe, translated
# (one zoo env is one world whose one learning follower gives one step per world-step).
#   python -m rl_zoo3.train --algo ppo --env omniform_env/RandomLeader-v0 --gym-packages omniform_env \
#       --conf-file configs/rl_zoo3/ppo_single_follower.yml
omniform_env/RandomLeader-v0:
  env_kwargs:
    view: single_follower
    learner: 0
    reward: {precision_bonus: 1.0, error_scale: 1.0e-4}
  n_envs: 64
  n_timesteps: !!float 8e6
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

# PPO hyper-parameters, keyed by scenario; each scenario block is merged over `default`.
# baselines/train_ppo.py flags override what is here; the resolved config is saved
# beside every checkpoint (config.yaml). Keys are checked: an unknown key is an error.
default:
  scenario_overrides: {}     # scenario keys merged into configs/scenarios/<scenario>.yaml
  obs_mode: null             # null: the scenario's
  num_worlds: 32             # worlds in the FormationBatch; VecEnv slots = num_worlds * followers
  total_timesteps: 1000000   # follower-steps (summed over slots)
  max_minutes: null          # stop earlier at this wall-clock budget
  seed: 0
  device: cpu
  torch_threads: 1          # 2 threads: ~8x slower when another process holds a core; ~equal when idle
  lr_final: null             # set: learning rate decays linearly from ppo.learning_rate to this
  residual_scale: null       # set: residual policy, applied action = eq. (13)'s + residual_scale * PPO's
  normalize:                 # VecNormalize, saved with every checkpoint (vecnormalize.pkl)
    obs: true
    reward: true
    clip_obs: 10.0
  policy:                    # MlpPolicy policy_kwargs
    net_arch: [64, 64]
    activation: tanh
    log_std_init: -1.0
  ppo:                       # stable_baselines3.PPO keyword arguments
    learning_rate: 3.0e-4
    n_steps: 128
    batch_size: 2048
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
  eval:                      # periodic evaluation with the harness, against the reference policy
    freq: 200000             # [follower-steps]; 0: only at the end
    seeds: 4
    seed_start: 1000         # evaluation seeds are disjoint from the training stream
    transient: 10.0
  checkpoint_freq: 0         # [follower-steps] extra checkpoints/step_<n>/; 0: final and best only
  tensorboard: false         # needs the tensorboard package

random_leader:               # the shipped pretrained policy: 8M follower-steps, ~9 min on 2 cores
  scenario_overrides:        # reward shaping: + exp(-|e| / 1e-4) per step rewards precision below 1e-4
    reward: {precision_bonus: 1.0, error_scale: 1.0e-4}
  total_timesteps: 8000000
  max_minutes: 15
  lr_final: 1.0e-5
  eval: {freq: 500000}

v_formation:                 # plain PPO for the paper's V-formation at dt 0.05, limits 1.5 (task-specific: at
                             # random_leader's dt 0.1 its gain is unstable); baselines/pretrained/ppo_v_formation
  scenario_overrides:        # the leader's schedule is drawn around the paper's (v 0.5, omega 0 / 0.1), so the
    leaders:                 # worlds of a rollout are not all in the same phase of the paper's one schedule
      - {pose: [0.0, 0.0, 0.0], schedule: random}
    random_schedule: {segment_duration: [5.0, 30.0], v: [0.4, 0.6], omega: [-0.03, 0.13]}
    duration: 40.0
    followers:               # each starts near its own slot (the evaluation's swapped start is a 0.65 error)
      - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: 30.0}
      - {follows: leader_0, r_d: 0.7071067811865476, alpha_d_deg: -30.0}
    init_noise: {xy: 0.4, theta: 0.3}
    actuators: {limits: true, v_max: 1.5, omega_max: 1.5}
    reward: {precision_bonus: 1.0, error_scale: 3.0e-5}   # precision rewarded at the target's scale
  total_timesteps: 12000000  # 435-591 s on the shared 2-core machine; 8M steps gave 2.13x, 12M 0.67x
  max_minutes: 45            # a safety cap only: the run stops on its step budget
  lr_final: 1.0e-6
  eval: {freq: 1000000}

# --- vision recipes ---
# Named recipes (`train --recipe NAME`): each block's `scenario:` key is the scenario it trains on.
# Under sensor noise the image error cannot go below ~2e-3 (README, Vision observations), so the
# precision bonus exp(-|e| / error_scale) uses 2e-3: at 1e-4 it is ~0 on every step and says nothing.
random_leader_segmented:     # plain PPO on the perception pipeline's summary observations
  scenario: random_leader
  obs_mode: segmented
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64             # the pipeline is cheaper per camera in larger batches
  total_timesteps: 1200000   # ~9 min on the idle 2-core machine
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64}         # 64 worlds x 2 followers x 64 steps = 8192 per rollout, as the default
  eval: {freq: 300000}
random_leader_segmented_residual:   # the same, residual: eq. (13)'s action + 0.05 x PPO's
  scenario: random_leader
  obs_mode: segmented
  residual_scale: 0.05
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 1200000   # ~9 min on the idle 2-core machine
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64}
  eval: {freq: 300000}
random_leader_features:      # PPO on the raw tracked points: a Deep Sets extractor (omniform_env/rl/extractors.py)
  scenario: random_leader
  obs_mode: features
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  normalize: {obs: false}    # VecNormalize would shift the valid flag and the zero padding: the extractor scales
  policy:
    features_extractor: deep_sets
    features_extractor_kwargs: {point_net: [32], pooling: [mean, max]}
  total_timesteps: 500000    # ~1000 follower-steps/s on the idle 2-core machine (the per-point network's updates)
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_epochs: 3}         # the per-point network makes each epoch ~K = 256 times dearer than an MLP's
  eval: {freq: 125000}
random_leader_segmented_finetune:   # plain PPO started from the oracle-trained policy, then trained on segmented
  scenario: random_leader
  obs_mode: segmented
  init_from: baselines/pretrained/ppo_random_leader   # same layout (summary) and network: its weights and statistics
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 1200000   # ~9 min on the idle 2-core machine
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64, learning_rate: 1.0e-4}
  eval: {freq: 300000}
random_leader_segmented_residual_lownoise:   # the residual recipe with PPO's exploration noise at the correction's scale
  scenario: random_leader
  obs_mode: segmented
  residual_scale: 0.05
  policy: {log_std_init: -3.0}   # std 0.05 x 0.05: a correction of ~1e-3 (eq. 13 at half gain) is not buried in noise
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 1200000   # ~9 min on the idle 2-core machine
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64}
  eval: {freq: 300000}
random_leader_features_residual:   # residual on features: eq. (13) through the pipeline on the features obs + 0.05 x Deep Sets'
  scenario: random_leader
  obs_mode: features
  residual_scale: 0.05       # the base action reads the pipeline's summary of the points; the correction reads the points
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  normalize: {obs: false}    # as random_leader_features: the extractor scales the fields, the valid flag is read raw
  policy:
    log_std_init: -3.0       # as the segmented low-noise residual: exploration noise at the correction's scale
    features_extractor: deep_sets
    features_extractor_kwargs: {point_net: [32], pooling: [mean, max]}
  num_worlds: 64             # the reference's pipeline is cheaper per camera in larger batches
  total_timesteps: 1200000   # 890 s with its evaluations on the idle 2-core machine (load 1.0)
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64, n_epochs: 3}
  eval: {freq: 300000}

# --- memory recipes (omniform_env/rl/memory.py): the policy's action alone, no eq. (13) inside ---
random_leader_segmented_filtered:   # plain PPO behind the Kalman filter (memory: filter), from the oracle policy
  scenario: random_leader
  obs_mode: segmented
  memory: {kind: filter}     # the policy reads the filtered pixel, error, G d and flow (same layout as oracle)
  init_from: baselines/pretrained/ppo_random_leader   # summary layout and network as the oracle policy's
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 2000000
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64, learning_rate: 1.0e-4}
  eval: {freq: 250000}
random_leader_segmented_filtered_residual:   # residual behind the filter: eq. (13) on the filtered estimates + 0.05 x PPO's
  scenario: random_leader
  obs_mode: segmented
  memory: {kind: filter}     # the policy and its base action read the filter's estimates (the filtered reference)
  residual_scale: 0.05
  policy: {log_std_init: -3.0}   # exploration noise at the correction's scale, as the low-noise residual
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 1200000
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64}
  eval: {freq: 300000}
random_leader_features_estimator:   # plain PPO behind the learned estimator (memory: estimator), from the oracle policy
  scenario: random_leader
  obs_mode: features         # the policy reads the tracked points only: no perception pipeline anywhere in it
  memory: {kind: estimator, path: baselines/pretrained/estimator_random_leader_features}   # `estimator` command
  init_from: baselines/pretrained/ppo_random_leader   # the estimator gives the summary layout the oracle policy reads
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 2000000
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64, learning_rate: 1.0e-4}
  eval: {freq: 250000}
random_leader_segmented_lstm:   # recurrent PPO (sb3-contrib RecurrentPPO: an LSTM state per follower) on the raw estimates
  scenario: random_leader
  obs_mode: segmented
  algorithm: recurrent_ppo   # extra recurrent; the LSTM sees exactly the feed-forward policy's observations
  policy: {lstm_hidden_size: 64, net_arch: [64, 64]}
  scenario_overrides:
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  num_worlds: 64
  total_timesteps: 3000000
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 64, batch_size: 1024, n_epochs: 5}
  eval: {freq: 500000}

# --- pixel recipes ---
random_leader_image_cnn:     # PPO on the camera images (obs_mode image: the current and previous frame + the header)
  scenario: random_leader
  obs_mode: image            # a Dict: SB3's MultiInputPolicy, NatureCNN on the two frames (as channels), the header flat
  scenario_overrides:
    sensor: {image_size: 64} # 64 px, not 128: ~6x the follower-steps per second of NatureCNN at 128 px on one core
    reward: {precision_bonus: 1.0, error_scale: 2.0e-3}
  normalize: {obs: false}    # the images are scaled by 1/255 in the policy; the header's numbers are ~1 already
  total_timesteps: 600000    # 606,208 steps in 1,002 s on the shared 2-core machine (load 2.4-4.3), torch on one core
  max_minutes: 30            # a cap for a shared machine only: the run stops on its step budget
  lr_final: 1.0e-5
  ppo: {n_steps: 128, batch_size: 512, n_epochs: 4}   # 32 worlds x 2 followers x 128 steps = 8192 per rollout
  eval: {freq: 150000}

# Segmentation benchmark (baselines/segmentation_benchmark.py): synthetic multibody flow scenes
# from omniform_env.synthetic.synthetic_flow_scene; every key is checked by
# omniform_env.synthetic.resolve_benchmark_config.
methods: [paper, shape_interaction, ego_consensus]
seeds: 10
seed_start: 0
scene:                    # the base scene: default noise, m = 5, background + two robots
  flow_noise: 0.005       # std of each flow component [image units / s]
  num_frames: 5           # m
  n_robots: 2             # motions = n_robots + 1
  robot_radius: 0.25      # footprint radius [mirror heights]
sweeps:                   # one factor at a time around the base scene
  flow_noise: [0.0, 0.0025, 0.005, 0.01, 0.02]
  num_frames: [3, 5, 8, 12]
  n_robots: [1, 2, 3]
  robot_radius: [0.1, 0.25, 0.5]

"""Train a parameter-shared PPO policy on a scenario (stable-baselines3 over SB3VecEnv).

    python baselines/train_ppo.py --scenario random_leader --out runs/ppo_random_leader \
        --max-minutes 15
    python baselines/train_ppo.py --recipe random_leader_segmented_residual_lownoise \
        --out runs/ppo_residual_lownoise_random_leader_segmented    # a named block of configs/ppo.yaml

The same command as ``python -m omniform_env train`` (:mod:`omniform_env.cli.train`,
whose ``--help`` lists the flags): configs/ppo.yaml plus flags and ``--set`` overrides;
writes <out>/final/, <out>/best/, <out>/evaluations.json and <out>/config.yaml. A user
error prints one line, exit status 2.
"""

import sys

from omniform_env.cli import run
from omniform_env.cli.train import main

if __name__ == "__main__":
    sys.exit(run(main))

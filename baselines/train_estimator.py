"""Train the learned estimator of the followed robot on features observations (a recipe of configs/estimator.yaml).

    python baselines/train_estimator.py --recipe random_leader_features \
        --out baselines/pretrained/estimator_random_leader_features

The same command as ``python -m omniform_env estimator`` (:mod:`omniform_env.cli.estimator`).
"""

import sys

from omniform_env.cli import run
from omniform_env.cli.estimator import main

if __name__ == "__main__":
    sys.exit(run(main))

"""Compare a trained checkpoint with the reference policy (eq. 13) on the same seeds.

    python baselines/compare.py --checkpoint baselines/pretrained/ppo_random_leader \
        --seeds 10 --out results/compare_random_leader

The same command as ``python -m omniform_env compare`` (:mod:`omniform_env.cli.compare`,
whose ``--help`` lists the flags): PPO or RLlib checkpoints, side-by-side table,
results.json, config.yaml and overlaid plots in --out. A user error prints one line,
exit status 2.
"""

import sys

from omniform_env.cli import run
from omniform_env.cli.compare import main

if __name__ == "__main__":
    sys.exit(run(main))

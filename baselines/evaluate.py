"""Evaluate a policy (the reference policy by default) on a scenario over several seeds.

    python baselines/evaluate.py --scenario v_formation --seeds 3 --out results/v_formation

The same command as ``python -m omniform_env evaluate`` (:mod:`omniform_env.cli.evaluate`,
whose ``--help`` lists the flags): prints the metrics table and writes results.json,
config.yaml and Figure-4 style plots into --out. A user error prints one line, exit status 2.
"""

import sys

from omniform_env.cli import run
from omniform_env.cli.evaluate import main

if __name__ == "__main__":
    sys.exit(run(main))

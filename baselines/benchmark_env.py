"""Stepping speed and peak memory of omniform_env beside mpe2 and VMAS, in one run (figures only).

    python baselines/benchmark_env.py --ppo --out docs/results/benchmark_env      # the full grid, ~7 min on 2 cores
    python baselines/benchmark_env.py --quick                             # shorter time boxes

The same command as ``python -m omniform_env benchmark``: the code, its documentation
and every flag are in :mod:`omniform_env.cli.benchmark`, re-exported here.
"""

import sys

from omniform_env.cli import run
from omniform_env.cli.benchmark import *  # noqa: F401,F403
from omniform_env.cli.benchmark import MPE2_ENV, QUICK, Budget, _Episodes, main  # noqa: F401

if __name__ == "__main__":
    sys.exit(run(main))

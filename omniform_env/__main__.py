"""``python -m omniform_env <command>``: the package's command line (:mod:`omniform_env.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())

"""Driver: set the consensus candidate's module constants, then run the evaluate CLI."""
import os
import sys

from omniform_env.perception import estimators, tracker

sp = os.environ.get("CAND_SCORE_POINTS")
nr = os.environ.get("CAND_N_REFITS")
if sp:
    tracker.SCORE_POINTS = int(sp)
if nr:
    estimators.N_REFITS = int(nr)
print("candidate: SCORE_POINTS", getattr(tracker, "SCORE_POINTS", "n/a"), "N_REFITS", estimators.N_REFITS,
      file=sys.stderr)
from omniform_env.cli import main  # noqa: E402 (after the constants are set)

sys.exit(main(sys.argv[1:]))

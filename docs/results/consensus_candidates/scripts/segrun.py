"""Driver: the segmentation benchmark under a consensus candidate (N_REFITS; SCORE_POINTS handed to
static_ground_consensus's consensus by a wrapper in this driver only, as the tracker would)."""
import functools
import os
import sys

from omniform_env.perception import estimators

sp, nr = os.environ.get("CAND_SCORE_POINTS"), os.environ.get("CAND_N_REFITS")
if nr:
    estimators.N_REFITS = int(nr)
if sp:
    estimators.consensus_from_moments = functools.partial(estimators.consensus_from_moments, score_points=int(sp))
print("candidate: SCORE_POINTS", sp, "N_REFITS", estimators.N_REFITS, file=sys.stderr)
from omniform_env.cli import main  # noqa: E402 (after the constants are set)

sys.exit(main(sys.argv[1:]) and 0)

"""Evaluation: one harness for any policy (same seeds, same metrics), its reports and its plots.

Imports :mod:`omniform_env.env` and :mod:`omniform_env.policies`; knows nothing
of RL libraries or checkpoints (those are :mod:`omniform_env.rl`'s).
"""

from .harness import (
                      POLICIES,
                      EvalSettings,
                      RandomPolicy,
                      Trace,
                      ZeroPolicy,
                      compare,
                      episode_metrics,
                      evaluate,
                      make_policy,
                      run_episode,
)
from .plots import plot_traces
from .reports import (
    TABLE_ROWS,
    comparison_columns,
    format_table,
    jsonable,
    paired_difference,
    save_results,
    summary_columns,
)
from .video import RolloutRecorder, record_episode, write_video

__all__ = ["POLICIES", "EvalSettings", "RandomPolicy", "Trace", "ZeroPolicy", "compare", "episode_metrics",
           "evaluate", "make_policy", "run_episode", "plot_traces", "TABLE_ROWS", "comparison_columns",
           "format_table", "jsonable", "save_results", "summary_columns", "record_episode", "write_video",
           "RolloutRecorder", "paired_difference"]

"""Reports of evaluations: plain-text tables and ``results.json`` with the resolved config beside it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TABLE_ROWS", "format_table", "summary_columns", "comparison_columns", "jsonable", "save_results",
           "paired_difference"]


def paired_difference(a: dict[str, Any], b: dict[str, Any], metric: str = "image_error_after_transient") -> dict:
    """``a`` minus ``b`` paired by seed and follower: ``{"mean", "se", "n"}`` (standard error of the mean).

    ``a``, ``b``: the evaluation results of two policies on the same seeds (``evaluate``'s or
    ``compare``'s ``results[name]``). Pairs where either value is not finite are left out;
    ``se`` is NaN with fewer than two pairs.

    >>> r = lambda *v: {"episodes": [{"seed": 0, "x": list(v)}]}
    >>> paired_difference(r(3.0, 5.0), r(1.0, 2.0), "x")
    {'mean': 2.5, 'se': 0.5, 'n': 2}
    """
    by_seed = {e["seed"]: e[metric] for e in b["episodes"]}
    diffs = []
    for e in a["episodes"]:
        if e["seed"] in by_seed:
            diffs += [x - y for x, y in zip(e[metric], by_seed[e["seed"]])]
    d = np.asarray([v for v in diffs if v is not None and math.isfinite(v)], dtype=np.float64)
    if d.size == 0:
        return {"mean": math.nan, "se": math.nan, "n": 0}
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan
    return {"mean": float(d.mean()), "se": se, "n": int(d.size)}


def comparison_columns(results: dict[str, dict[str, Any]], per_follower: bool = False) -> dict[str, dict[str, Any]]:
    """Side-by-side table columns: one per policy (all followers), or per policy and follower."""
    cols = {}
    for label, res in results.items():
        sc = summary_columns(res)
        if per_follower:
            for a in res["agents"]:
                cols[f"{label}:{a.replace('follower_', 'f')}"] = sc[a]
        cols[label] = sc["all"]
    return cols


def _fmt(x: float, sci: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.2e}" if sci else f"{x:.3f}"


TABLE_ROWS = [
    ("image error, after transient", "image_error_after_transient", True),
    ("image error, final", "image_error_final", True),
    ("settling time [s]", "settling_time", False),
    ("world error, after transient", "world_error_after_transient", False),
    ("control effort |u|^2", "control_effort", False),
]


def format_table(columns: dict[str, dict[str, Any]]) -> str:
    """A plain-text table: one row per metric, one column per labelled summary."""
    names = list(columns)
    width = max(30, *(len(r[0]) for r in TABLE_ROWS))
    colw = max(12, *(len(n) + 2 for n in names))
    lines = ["metric".ljust(width) + "".join(n.rjust(colw) for n in names)]
    lines.append("-" * len(lines[0]))
    for label, key, sci in TABLE_ROWS:
        lines.append(label.ljust(width) + "".join(_fmt(columns[n][key], sci).rjust(colw) for n in names))
    lines.append("success rate".ljust(width) + "".join(_fmt(columns[n]["success_rate"]).rjust(colw) for n in names))
    reasons = sorted({r for n in names for r in columns[n]["terminations"]})
    for r in reasons:
        lines.append(f"terminations: {r}".ljust(width)
                     + "".join(str(columns[n]["terminations"].get(r, 0)).rjust(colw) for n in names))
    return "\n".join(lines)


def summary_columns(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Table columns of one evaluation: each follower, then all followers."""
    s = results["summary"]
    cols = {}
    for i, a in enumerate(results["agents"]):
        cols[a] = {k: s[k]["per_follower"][i] for _, k, _ in TABLE_ROWS}
        cols[a]["success_rate"] = float(np.mean([ep["success"][i] for ep in results["episodes"]]))
        cols[a]["terminations"] = {}
        for ep in results["episodes"]:
            r = ep["termination_reason"][i]
            if r is not None:
                cols[a]["terminations"][r] = cols[a]["terminations"].get(r, 0) + 1
    cols["all"] = {k: s[k]["mean"] for _, k, _ in TABLE_ROWS}
    cols["all"]["success_rate"] = s["success_rate"]
    cols["all"]["terminations"] = s["terminations"]
    return cols


def jsonable(obj):
    """``obj`` with NumPy scalars and arrays turned into JSON types and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    return obj


def save_results(out_dir: Path, results: dict[str, Any], config: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``results.json`` and the resolved ``config.yaml`` into ``out_dir``."""
    import yaml

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = out_dir / "results.json"
    res.write_text(json.dumps(jsonable({"config": config, **results}), indent=2))
    cfg = out_dir / "config.yaml"
    cfg.write_text(yaml.safe_dump(jsonable(config), sort_keys=False))
    return res, cfg

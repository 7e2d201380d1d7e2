"""Figure-4 style plots of evaluated episodes (matplotlib, extra ``plots``).

:func:`plot_traces` draws one figure per quantity of Figure 4 (world
trajectories, image error, commands), each from the first episode of every
labelled run, overlaid with one line style per label.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..env.parallel import FormationEnv
from ..env.rendering import follower_colour
from ..extras import require
from .harness import Trace

__all__ = ["plot_traces", "trace_figures", "COMMAND_LABELS"]

STYLES = ["-", "--", ":", "-."]  # one per labelled run, in order


def _suffix(label: str, traces: dict) -> str:
    """`` (label)`` in a legend entry when several runs are overlaid."""
    return f" ({label})" if len(traces) > 1 else ""


def _plot_trajectories(ax, traces: dict[str, list[Trace]], env: FormationEnv) -> None:
    """World trajectories; leaders move the same in every run of a seed, so they are drawn once."""
    L, names = env.world.num_leaders, list(env.scenario.robot_names)
    longest = max(range(len(traces)), key=lambda k: len(list(traces.values())[k][0].poses))
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for j in range(tr.poses.shape[1]):
            colour = "tab:red" if j < L else follower_colour(j - L)
            if j < L and k != longest:
                continue
            ax.plot(tr.poses[:, j, 0], tr.poses[:, j, 1], STYLES[k % 4], color=colour, lw=1.2,
                    label=f"{names[j]}" + (_suffix(label, traces) if j >= L else ""))
            ax.plot(*tr.poses[0, j, :2], "o", color=colour, ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("X [mirror heights]")
    ax.set_ylabel("Y [mirror heights]")
    ax.set_title(f"{env.scenario.name}: world trajectories (seed {next(iter(traces.values()))[0].seed}; "
                 f"dots: start)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _plot_image_error(ax, traces: dict[str, list[Trace]], env: FormationEnv) -> None:
    """|image error| per follower on a log scale, the leader's schedule switches dotted."""
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for i, a in enumerate(tr.agents):
            ax.semilogy(tr.time, tr.image_error[:, i], STYLES[k % 4], color=follower_colour(i), lw=1.0,
                        label=a + _suffix(label, traces))
    for seg in env.scenario.leaders[0].schedule or ():
        if seg[0] > 0:
            ax.axvline(seg[0], color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|image error| [image units]")
    ax.set_title("image error of the followed robot (dotted: leader schedule switches)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")


COMMAND_LABELS = ("v_f [mirror heights / s]", "omega_f [rad / s]")


def _readable_limits(ax, time, values, late_from: float) -> None:
    """y-limits that fit the signal after ``late_from`` [s]; an initial peak beyond them is noted, not drawn to scale.

    The paper's gains ask for large commands in the first second (v ~ 9 in the V
    formation) and small ones afterwards: at full scale the rest is a flat line.
    """
    late = values[time >= late_from]
    late, every = late[np.isfinite(late)], values[np.isfinite(values)]
    if late.size == 0 or every.size == 0:
        return
    lo, hi = float(late.min()), float(late.max())
    pad = max(0.15 * (hi - lo), 0.05 * max(abs(lo), abs(hi)), 1e-3)
    lo, hi = lo - pad, hi + pad
    full_lo, full_hi = float(every.min()), float(every.max())
    if full_hi - full_lo > 1.5 * (hi - lo) and (full_lo < lo or full_hi > hi):
        ax.set_ylim(lo, hi)
        ax.text(0.01, 0.97, f"initial peak off scale: {full_lo:.3g} ... {full_hi:.3g}", transform=ax.transAxes,
                va="top", ha="left", fontsize=7, color="0.3")


def _plot_commands(axes, traces: dict[str, list[Trace]]) -> None:
    """(v_f, omega_f) per follower, one axis each, scaled to the signal after the initial peak."""
    late_from = 0.0
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        late_from = max(late_from, 0.1 * float(tr.time[-1]) if tr.time.size else 0.0)
        for i, a in enumerate(tr.agents):
            for row in range(2):
                axes[row].plot(tr.time, tr.command[:, i, row], STYLES[k % 4], color=follower_colour(i), lw=1.0,
                               label=a + _suffix(label, traces))
    for row, name in enumerate(COMMAND_LABELS):
        axes[row].set_ylabel(name)
        time = np.concatenate([trs[0].time for trs in traces.values()])
        values = np.concatenate([trs[0].command[:, :, row].max(axis=1) for trs in traces.values()]
                                + [trs[0].command[:, :, row].min(axis=1) for trs in traces.values()])
        _readable_limits(axes[row], np.concatenate([time, time]), values, late_from)
    axes[0].set_title("commands (v_f, omega_f) applied by each follower")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    for a in axes:
        a.grid(alpha=0.3)


def trace_figures(traces: dict[str, list[Trace]], env: FormationEnv) -> dict:
    """The Figure-4 style figures of :func:`plot_traces`, by file name (matplotlib ``Figure`` objects, not shown)."""
    require("matplotlib", "plots")
    from matplotlib.figure import Figure

    layouts = {  # file: (figure size, subplots layout, drawing)
        "trajectories.png": ((7, 6), {}, lambda ax: _plot_trajectories(ax, traces, env)),
        "image_error.png": ((8, 4), {}, lambda ax: _plot_image_error(ax, traces, env)),
        "commands.png": ((8, 5), {"nrows": 2, "sharex": True}, lambda axes: _plot_commands(axes, traces)),
    }
    figures = {}
    for name, (size, layout, draw) in layouts.items():
        fig = Figure(figsize=size)
        draw(fig.subplots(**layout))
        figures[name] = fig
    return figures


def plot_traces(traces: dict[str, list[Trace]], env: FormationEnv, out_dir: Path) -> list[Path]:
    """Figure-4 style plots of the first episode of each labelled run; returns the files written.

    ``traces``: label -> traces. Writes ``trajectories.png``, ``image_error.png``
    and ``commands.png``; several labels are overlaid (solid, dashed, ...). Every
    axis is labelled with its units; the commands are scaled to the signal after
    the initial peak (noted on the plot when off scale).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for name, fig in trace_figures(traces, env).items():
        files.append(out_dir / name)
        fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    return files

"""Figure-4 style plots of evaluated episodes (matplotlib, extra ``plots``).

:func:`plot_traces` draws one figure per quantity of Figure 4 (world
trajectories, image error, commands), each from the first episode of every
labelled run, overlaid with one line style per label.
"""

from __future__ import annotations

from pathlib import Path

from ..env.parallel import FormationEnv
from ..env.rendering import follower_colour
from ..extras import require
from .harness import Trace

__all__ = ["plot_traces"]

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
    ax.set_title(f"{env.scenario.name}: world trajectories (seed {next(iter(traces.values()))[0].seed})")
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
    ax.set_ylabel("|image error|")
    ax.set_title("image error of the followed robot")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")


def _plot_commands(axes, traces: dict[str, list[Trace]]) -> None:
    """(v_f, omega_f) per follower, one axis each."""
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for i, a in enumerate(tr.agents):
            for row, name in enumerate(["v_f", "omega_f"]):
                axes[row].plot(tr.time, tr.command[:, i, row], STYLES[k % 4], color=follower_colour(i), lw=1.0,
                               label=a + _suffix(label, traces))
                axes[row].set_ylabel(name)
    axes[0].set_title("commands")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)


def plot_traces(traces: dict[str, list[Trace]], env: FormationEnv, out_dir: Path) -> list[Path]:
    """Figure-4 style plots of the first episode of each labelled run; returns the files written.

    ``traces``: label -> traces. Writes ``trajectories.png``, ``image_error.png``
    and ``commands.png``; several labels are overlaid (solid, dashed, ...).
    """
    require("matplotlib", "plots")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {  # file: (subplots layout, drawing)
        "trajectories.png": ({"figsize": (7, 6)}, lambda ax: _plot_trajectories(ax, traces, env)),
        "image_error.png": ({"figsize": (8, 4)}, lambda ax: _plot_image_error(ax, traces, env)),
        "commands.png": ({"nrows": 2, "figsize": (8, 5), "sharex": True}, lambda axes: _plot_commands(axes, traces)),
    }
    files = []
    for name, (layout, draw) in figures.items():
        fig, ax = plt.subplots(**layout)
        draw(ax)
        files.append(out_dir / name)
        fig.savefig(files[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return files

"""Plots and the rendered frame: every axis labelled with units, a legend for the inset markers, readable commands."""

from __future__ import annotations

import numpy as np
import pytest

import omniform_env
from omniform_env import FeedbackLinearizationPolicy
from omniform_env.evaluation import evaluate

pytest.importorskip("matplotlib")
from omniform_env.evaluation.plots import COMMAND_LABELS, trace_figures  # noqa: E402


@pytest.fixture(scope="module")
def v_formation_figures():
    env = omniform_env.make("v_formation", duration=30.0)
    _, traces = evaluate(env, FeedbackLinearizationPolicy(env), [0])
    return trace_figures({"reference": traces}, env), traces[0]


def test_every_plot_axis_is_labelled_with_units(v_formation_figures):
    figures, _ = v_formation_figures
    assert set(figures) == {"trajectories.png", "image_error.png", "commands.png"}
    for name, fig in figures.items():
        for ax in fig.axes:
            labels = [ax.get_ylabel()] + ([ax.get_xlabel()] if ax.get_xlabel() or ax is fig.axes[-1] else [])
            for label in labels:
                assert "[" in label and "]" in label, (name, label)
        assert fig.axes[0].get_title()
        assert fig.axes[0].get_legend() is not None, name
    assert [ax.get_ylabel() for ax in figures["commands.png"].axes] == list(COMMAND_LABELS)


def test_commands_are_scaled_to_the_signal_after_the_initial_peak(v_formation_figures):
    """The paper's gains ask v ~ 9 at t = 0 and ~0.5 afterwards: the axis fits the latter, the peak is noted."""
    figures, trace = v_formation_figures
    v_axis = figures["commands.png"].axes[0]
    late = trace.command[trace.time >= 3.0, :, 0]
    lo, hi = v_axis.get_ylim()
    assert trace.command[:, :, 0].max() > 5.0  # the spike is there...
    assert hi < 2.0 and lo <= late.min() and hi >= late.max()  # ...but the axis fits the rest
    assert any("initial peak off scale" in t.get_text() for t in v_axis.texts)


def test_rendered_frame_has_labelled_axes_and_a_legend_for_the_insets():
    env = omniform_env.make("wedge", render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    frame = env.render()
    renderer = env._renderer
    assert renderer.ax.get_xlabel() == "X [mirror heights]" and renderer.ax.get_ylabel() == "Y [mirror heights]"
    (legend,) = renderer.fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts[:3] == ["desired pixel (r_d, alpha_d)", "followed robot, true pixel", "followed robot, observed pixel"]
    assert any("r_min = 0.1" in t for t in texts) and any("r_max = 0.9" in t for t in texts)
    assert frame.shape == (640, 960, 3)
    env.close()

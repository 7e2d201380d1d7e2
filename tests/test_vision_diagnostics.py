"""The vision diagnostics (``baselines/vision_diagnostics.py``) on tiny budgets: each runs and says what it should."""

from __future__ import annotations

import json

import numpy as np
import pytest
from baseline_scripts import load_baseline

from omniform_env.evaluation import diagnostics


def test_pixel_error_of_the_oracle_mode_is_zero():
    """On oracle observations the 'estimate' is the truth: every error statistic is zero."""
    r = diagnostics.pixel_error_statistics(obs_mode="oracle", num_worlds=2, steps=12, skip=2)
    assert r["pixel_error_mean"] == 0.0 and r["flow_error_std"] == 0.0
    assert all(f["radial_std"] == 0.0 for f in r["followers"])


def test_pixel_error_on_segmented_is_small_and_nonzero():
    r = diagnostics.pixel_error_statistics(num_worlds=2, steps=30, skip=10)
    assert 0.0 < r["pixel_error_mean"] < 0.05
    assert set(r["radial_autocorrelation"]) == {1, 5}  # lag 20 needs more than 20 kept steps


def test_exact_fields_on_oracle_observations_change_nothing():
    r = diagnostics.with_exact_fields(["none", "pixel"], [0], scenario="column", obs_mode="oracle")
    error = r["pixel"]["image_error_after_transient"]
    assert r["none"]["image_error_after_transient"] == pytest.approx(error, rel=1e-6)


def test_unit_gain_and_unit_beta_are_the_reference_itself():
    from omniform_env import FeedbackLinearizationPolicy, FormationEnv
    from omniform_env.evaluation.harness import EvalSettings, evaluate

    env = FormationEnv("column", obs_mode="oracle")
    ref = evaluate(env, FeedbackLinearizationPolicy(env), [0], EvalSettings(transient=10.0))[0]["summary"]
    gains = diagnostics.with_scaled_gains([1.0], [0], scenario="column", obs_mode="oracle")[1.0]
    beta = diagnostics.low_passed([1.0], [0], scenario="column", obs_mode="oracle")[1.0]
    expected = ref["image_error_after_transient"]["mean"]
    assert gains["image_error_after_transient"] == pytest.approx(expected, rel=1e-12)
    assert beta["image_error_after_transient"] == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("call, message", [
    (lambda: diagnostics.with_exact_fields(["everything"], [0]), "everything"),
    (lambda: diagnostics.with_scaled_gains([np.nan], [0]), "gain scale"),
    (lambda: diagnostics.low_passed([0.0], [0]), "beta"),
    (lambda: diagnostics.pixel_error_statistics(steps=5, skip=5), "skip"),
])
def test_bad_arguments_name_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_script_writes_its_json(tmp_path):
    result = load_baseline("vision_diagnostics").main(
        ["gains", "--scenario", "column", "--obs-mode", "oracle", "--seeds", "1", "--seed-start", "0",
         "--values", "1.0", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "gains.json").read_text())
    assert saved["settings"]["seeds"] == [0] and set(result) == {1.0}

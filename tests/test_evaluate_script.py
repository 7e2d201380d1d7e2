"""Smoke test: baselines/evaluate.py runs for real on a tiny budget and writes what it says."""

import importlib.util
import json
import sys

import pytest
import yaml
from baseline_scripts import load_baseline

HAS_MPL = importlib.util.find_spec("matplotlib") is not None


def test_evaluate_script_writes_results_config_and_plots(tmp_path, capsys):
    evaluate = load_baseline("evaluate")
    results = evaluate.main(["--scenario", "v_formation", "--seeds", "2", "--out", str(tmp_path),
                             "--set", "duration=12.0", "--transient", "9"])
    out = capsys.readouterr().out
    assert "image error, after transient" in out and "terminations: lost_horizon" in out
    for name in ["results.json", "config.yaml"] + (["trajectories.png", "image_error.png", "commands.png"]
                                                   if HAS_MPL else []):
        assert (tmp_path / name).stat().st_size > 0, name
    if not HAS_MPL:  # the numbers are written, the plots skipped with a note naming the extra
        assert "plots skipped: matplotlib is needed here: pip install 'omniform_env[plots]'" in out
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["config"]["scenario"]["duration"] == 12.0 and saved["config"]["seeds"] == [0, 1]
    assert len(saved["episodes"]) == 2
    err = saved["summary"]["image_error_after_transient"]["mean"]
    assert err == pytest.approx(results["summary"]["image_error_after_transient"]["mean"]) and err < 1e-3
    config = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert config["policy"] == "reference" and config["scenario"]["name"] == "v_formation"


def test_evaluate_script_zero_policy_and_bad_override(tmp_path):
    evaluate = load_baseline("evaluate")
    results = evaluate.main(["--scenario", "random_leader", "--policy", "zero", "--seeds", "1",
                             "--out", str(tmp_path), "--no-plots", "--set", "duration=20.0"])
    # standing still loses the leader: the harness counts the termination
    assert sum(results["summary"]["terminations"].values()) >= 1
    assert results["summary"]["success_rate"] == 0.0
    with pytest.raises(ValueError, match="unknown key actuators.vmax"):
        evaluate.main(["--out", str(tmp_path), "--set", "actuators.vmax=2"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        evaluate.main(["--out", str(tmp_path), "--set", "dt"])


def test_evaluate_script_without_matplotlib_writes_numbers_and_says_why_no_plots(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    results = load_baseline("evaluate").main(["--scenario", "v_formation", "--seeds", "1", "--out", str(tmp_path),
                                              "--set", "duration=1.0", "--transient", "0"])
    out = capsys.readouterr().out
    assert "plots skipped: matplotlib is needed here: pip install 'omniform_env[plots]'" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.yaml", "results.json"]
    assert results["summary"]["episodes"] == 1

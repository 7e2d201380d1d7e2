"""Smoke test: baselines/segmentation_benchmark.py for real on a tiny budget."""

import json

import pytest
import yaml
from baseline_scripts import load_baseline

from omniform_env.perception.synthetic import resolve_benchmark_config, segmentation_benchmark


@pytest.mark.slow
def test_segmentation_benchmark_smoke(tmp_path):
    pytest.importorskip("matplotlib")
    cfg = {"seeds": 1, "scene": {"n_background": 80, "points_per_robot": 10},
           "sweeps": {"flow_noise": [0.0, 0.01], "n_robots": [1, 3]}}
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(cfg))
    argv = ["--config", str(tmp_path / "tiny.yaml"), "--out", str(tmp_path / "out"), "--set", "scene.num_frames=4"]
    result = load_baseline("segmentation_benchmark").main(argv)
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["config"]["scene"]["num_frames"] == 4 and saved["config"]["seeds"] == 1
    for name in ("config.yaml", "misclassification.png", "figure2.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    # the file holds what the library computes for the resolved config, the same numbers
    again = segmentation_benchmark(saved["config"])
    assert len(saved["sweeps"]["n_robots"]) == 2
    base = saved["base"]
    for m in saved["config"]["methods"]:
        assert base[m]["error"] == result["base"][m]["error"] == again["base"][m]["error"]
        # one scene (seeds = 1): the mean is that scene's error, a whole number of its points
        assert base[m]["error"] == base[m]["error_max"]
        assert abs(base[m]["error"] * base["points"] - round(base[m]["error"] * base["points"])) < 1e-9
    assert base["ego_consensus"]["error"] < 0.02 and base["paper"]["error"] > base["ego_consensus"]["error"]


def test_benchmark_config_rejects_unknown_keys():
    with pytest.raises(ValueError, match="bogus"):
        resolve_benchmark_config({"bogus": 1})
    with pytest.raises(ValueError, match="noise"):
        resolve_benchmark_config({"scene": {"noise": 0.1}})
    with pytest.raises(ValueError, match="magic"):
        resolve_benchmark_config({"methods": ["magic"]})


def test_benchmark_best_method_misclassifies_under_two_percent():
    # the target: default noise, m = 5, background + two robots: best method < 2 % misclassified
    res = segmentation_benchmark({"seeds": 5, "sweeps": {}, "methods": ["ego_consensus"]})
    assert res["base"]["ego_consensus"]["error"] < 0.02


def test_shipped_benchmark_config_resolves():
    module = load_baseline("segmentation_benchmark")
    cfg = resolve_benchmark_config(yaml.safe_load(module.DEFAULT_CONFIG.read_text()))
    assert cfg["scene"]["num_frames"] == 5 and cfg["scene"]["n_robots"] == 2
    assert set(cfg["methods"]) == {"paper", "shape_interaction", "ego_consensus"}

"""The side-by-side benchmark (omniform_env.cli.benchmark, baselines/benchmark_env.py), for real on a tiny budget.

No timing thresholds: a benchmark reports figures.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from baseline_scripts import load_baseline

from omniform_env import FormationBatch
from omniform_env.backend import BACKEND_VARIABLE
from omniform_env.cli import benchmark as bench
from omniform_env.env.layouts import HEADER_SIZE
from omniform_env.extras import THREADS_VARIABLE


def test_the_script_is_the_package_command():
    script = load_baseline("benchmark_env")
    assert script.main is bench.main and script.Budget is bench.Budget and script.cell_specs is bench.cell_specs
TINY = bench.Budget(max_steps=3, max_seconds=5.0, warmup_steps=1, warmup_seconds=1.0)


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.mark.slow
def test_benchmark_runs_every_cell_and_saves_every_figure(tmp_path):
    returned = bench.main(["--worlds", "1", "2", "--followers", "3", "--steps", "3", "--seconds", "5",
                           "--warmup-steps", "1", "--warmup-seconds", "1", "--episode-steps", "2", "--no-peers",
                           "--backends", "numpy", "--points", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(returned))
    assert saved["settings"]["worlds"] == [1, 2] and saved["settings"]["followers"] == [3]
    assert saved["settings"]["budget"] == {"max_steps": 3, "max_seconds": 5.0, "warmup_steps": 1,
                                           "warmup_seconds": 1.0, "episode_steps": 2}
    assert saved["settings"]["scenarios"]["column_3"]["termination"] == {"lost": False, "collision": False}
    machine = saved["machine"]
    assert machine["cpus"] >= 1 and machine["versions"]["numpy"] == np.__version__ and "thread_env" in machine
    cells = saved["cells"]
    # 3 modes x (single + batch at W = 1, 2 + column of 3 followers)
    assert [(c["group"], c["num_worlds"]) for c in cells] == (
        [("single", 1)] * 3 + [("batch", 1)] * 3 + [("batch", 2)] * 3 + [("followers", 1)] * 3)
    assert [c["obs_mode"] for c in cells] == ["oracle", "features", "segmented"] * 4
    for c in cells:
        assert "error" not in c, c
        for key in ("env_steps_per_s", "agent_steps_per_s", "batch_steps_per_s", "seconds", "build_s",
                    "reset_s", "peak_rss_mb", "import_rss_mb"):
            assert _positive(c[key]), (key, c)
        assert math.isfinite(c["net_rss_mb"]) and c["net_rss_mb"] >= 0  # may not rise above the imports' peak
        assert c["net_rss_per_world_mb"] == pytest.approx(c["net_rss_mb"] / c["num_worlds"])
        assert 1 <= c["steps"] <= 3 and c["warmup_steps"] == 1
        assert c["resets"] == (c["warmup_steps"] + c["steps"] - 1) // 2  # off the clock, every 2 steps
        assert c["agents_per_world"] == (3 if c["group"] == "followers" else 2)
        assert c["env_steps_per_s"] == pytest.approx(c["steps"] / c["seconds"] * c["num_worlds"])
        assert c["agent_steps_per_s"] == pytest.approx(c["env_steps_per_s"] * c["agents_per_world"])
        assert 0.0 <= c["in_view"] <= 1.0
    assert saved["skipped"] == ["peers: skipped (--no-peers)"]
    r = saved["ratios"]
    assert r["batch2_segmented_peak_rss_gb"]["value"] == pytest.approx(cells[8]["peak_rss_mb"] / 1024)
    assert r["single_segmented_vs_mpe2"]["value"] is None  # no peer measured
    assert r["segmented_follower_scaling"]["value"] is None  # one follower count
    table = (tmp_path / "table.txt").read_text()
    assert table.count("FormationBatch column_3") == 3 and table.count("FormationEnv random_leader") == 3


def test_episodes_reset_off_the_clock_every_episode_steps():
    calls = []
    episodes = bench._Episodes(lambda: calls.append("reset"), lambda: calls.append("step"), episode_steps=2)
    assert episodes.run(max_steps=1, max_seconds=60.0)[0] == 1
    steps, seconds = episodes.run(max_steps=4, max_seconds=60.0)
    assert steps == 4 and seconds > 0 and episodes.resets == 2
    assert calls == ["step", "step", "reset", "step", "step", "reset", "step"]


def test_a_failing_cell_is_reported_not_raised():
    cell = bench.run_cell({"group": "batch", "kind": "warp_drive", "name": "x", "num_worlds": 1,
                           "budget": vars(TINY)})
    assert "warp_drive" in cell["error"] and cell["kind"] == "warp_drive"


def test_peers_measure_zero_action_steps():
    torch = pytest.importorskip("torch")
    pytest.importorskip("vmas")
    pytest.importorskip("mpe2")
    threads = torch.get_num_threads()
    try:
        nav = bench.measure({"kind": "vmas", "name": "navigation", "num_worlds": 2, "torch_threads": 1,
                             "budget": vars(TINY)})
    finally:
        torch.set_num_threads(threads)
    mpe = bench.measure({"kind": "mpe2", "name": bench.MPE2_ENV, "num_worlds": 1, "max_cycles": 10,
                         "budget": vars(TINY)})
    assert (nav["num_worlds"], nav["agents_per_world"]) == (2, 4)
    assert (mpe["num_worlds"], mpe["agents_per_world"]) == (1, 3)
    for out in (nav, mpe):
        assert all(_positive(out[k]) for k in ("env_steps_per_s", "agent_steps_per_s", "peak_rss_mb"))
        assert out["agent_steps_per_s"] == pytest.approx(out["env_steps_per_s"] * out["agents_per_world"])


def test_missing_peers_are_skipped_with_a_line_naming_the_extra(monkeypatch):
    monkeypatch.setattr(bench, "peers_available", lambda: {"mpe2": False, "vmas": True})
    specs, skipped = bench.cell_specs(worlds=(1, 4), followers=(2,), budget=TINY)
    assert not any(s["kind"] == "mpe2" for s in specs)
    assert [(s["name"], s["num_worlds"]) for s in specs if s["kind"] == "vmas"] == [
        ("navigation", 1), ("simple_spread", 1), ("navigation", 4), ("simple_spread", 4)]
    assert len(skipped) == 1 and "mpe2" in skipped[0] and "omniform_env[bench]" in skipped[0]


def test_column_scenario_is_a_chain_of_f_followers():
    data = bench.benchmark_scenario(bench.column_scenario(8), TINY)
    batch = FormationBatch(data, 2)
    assert batch.num_followers == 8
    assert batch.world.parent.tolist() == list(range(8))  # follower_i follows robot i: the leader, then follower_i-1
    assert batch.scenario.num_steps >= TINY.warmup_steps + TINY.max_steps
    assert not batch.scenario.terminate_lost and not batch.scenario.terminate_collision


def test_ratios_divide_the_cells_the_issue_compares():
    def cell(**kw):
        return {"net_rss_per_world_mb": 0.1, **kw}

    cells = [cell(group="single", kind="formation_env", name="rl", obs_mode="segmented", num_worlds=1,
                  env_steps_per_s=50.0),
             cell(group="peer", kind="mpe2", name=bench.MPE2_ENV, num_worlds=1, env_steps_per_s=200.0),
             cell(group="batch", kind="formation_batch", name="rl", obs_mode="oracle", num_worlds=64,
                  env_steps_per_s=1000.0),
             cell(group="peer", kind="vmas", name="simple_spread", num_worlds=64, env_steps_per_s=400.0),
             cell(group="batch", kind="formation_batch", name="rl", obs_mode="segmented", num_worlds=64,
                  env_steps_per_s=10.0, peak_rss_mb=512.0),
             cell(group="peer", kind="vmas", name="navigation", num_worlds=64, error="boom", env_steps_per_s=1.0),
             cell(group="followers", obs_mode="segmented", num_followers=32, agent_steps_per_s=40.0),
             cell(group="followers", obs_mode="segmented", num_followers=2, agent_steps_per_s=100.0)]
    r = bench.ratios(cells, "rl", big_world=64)
    assert (r["single_segmented_vs_mpe2"]["value"], r["single_segmented_vs_mpe2"]["met"]) == (0.25, False)
    assert (r["batch64_oracle_vs_vmas_simple_spread"]["value"], r["batch64_oracle_vs_vmas_simple_spread"]["met"]) \
        == (2.5, True)
    assert r["batch64_segmented_vs_vmas_navigation"]["value"] is None  # the peer cell failed
    assert r["single_features_vs_mpe2"]["value"] is None
    assert (r["single_segmented_vs_mpe2"]["target"], r["single_features_vs_mpe2"]["target"]) == (2.0, 3.0)
    assert r["batch64_segmented_vs_vmas_navigation"]["target"] == 0.5
    assert r["batch32_segmented_vs_vmas_navigation"] == {"what": r["batch32_segmented_vs_vmas_navigation"]["what"],
                                                         "value": None, "op": ">=", "target": 1.0, "met": None}
    assert (r["batch64_segmented_peak_rss_gb"]["value"], r["batch64_segmented_peak_rss_gb"]["met"]) == (0.5, True)
    assert (r["segmented_follower_scaling"]["value"], r["segmented_follower_scaling"]["met"]) == (2.5, False)


def test_vision_cells_run_once_per_backend_and_ratios_take_the_fastest():
    specs, _ = bench.cell_specs(worlds=(4,), followers=(2,), peers=False, budget=TINY, backends=("numba", "numpy"))
    keys = [(s["group"], s["obs_mode"], bench.cell_label(s)) for s in specs]
    assert keys == [("single", "oracle", "-"), ("single", "features", "numba"), ("single", "features", "numpy"),
                    ("single", "segmented", "numba"), ("single", "segmented", "numba/np"),
                    ("single", "segmented", "numpy"),
                    ("batch", "oracle", "-"), ("batch", "features", "numba"), ("batch", "features", "numpy"),
                    ("batch", "segmented", "numba"), ("batch", "segmented", "numba/np"),
                    ("batch", "segmented", "numpy"),
                    ("followers", "oracle", "-"), ("followers", "features", "numba"),
                    ("followers", "segmented", "numba")]
    numpy_only, _ = bench.cell_specs(worlds=(4,), followers=(2,), peers=False, budget=TINY, backends=("numpy",))
    assert not any(s.get("pipeline") for s in numpy_only)            # the pipeline variant is numba's
    cells = [{"group": "single", "kind": "formation_env", "name": "rl", "obs_mode": "features", "num_worlds": 1,
              "backend": k, "env_steps_per_s": v} for k, v in (("numpy", 10.0), ("numba", 30.0))]
    cells.append({"group": "peer", "kind": "mpe2", "name": bench.MPE2_ENV, "num_worlds": 1, "env_steps_per_s": 20.0})
    assert bench.ratios(cells, "rl")["single_features_vs_mpe2"]["value"] == 1.5
    cells += [{"group": "single", "kind": "formation_env", "name": "rl", "obs_mode": "segmented", "num_worlds": 1,
               "backend": "numba", **p, "env_steps_per_s": v} for p, v in (({}, 40.0), ({"pipeline": "numpy"}, 10.0))]
    seg = bench.ratios(cells, "rl")["single_segmented_vs_mpe2"]
    assert seg["value"] == 2.0 and "[numba]" in seg["what"]
    with pytest.raises(ValueError, match="'cuda'"):
        bench.cell_specs(peers=False, budget=TINY, backends=("cuda",))


def _spy_batches(monkeypatch, read):
    """Make the benchmark build spying batches; returns the list ``read(batch)`` of each is appended to."""
    monkeypatch.setenv(BACKEND_VARIABLE, "auto")                       # restored after the test
    built = []

    class Spy(FormationBatch):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(read(self))

    monkeypatch.setattr(bench, "FormationBatch", Spy)
    return built


def test_a_cell_measures_with_the_backend_it_names(monkeypatch):
    built = _spy_batches(monkeypatch, lambda b: b.obs_model.tracker.backend.name)
    spec = {"group": "batch", "kind": "formation_batch", "name": "v", "obs_mode": "features", "num_worlds": 1,
            "scenario": bench.benchmark_scenario("v_formation", TINY), "budget": vars(TINY), "backend": "numpy"}
    assert bench.measure(spec)["env_steps_per_s"] > 0 and built == ["numpy"]


@pytest.mark.slow
def test_a_numpy_pipeline_cell_measures_with_the_numpy_pipeline(monkeypatch):
    pytest.importorskip("numba")
    built = _spy_batches(monkeypatch, lambda b: b.obs_model.pipeline.compiled)
    scenario = bench.benchmark_scenario("v_formation", TINY)
    spec = {"group": "batch", "kind": "formation_batch", "name": "v", "obs_mode": "segmented", "num_worlds": 1,
            "scenario": scenario, "budget": vars(TINY), "backend": "numba"}
    assert bench.measure(dict(spec, pipeline="numpy"))["env_steps_per_s"] > 0
    assert bench.measure(spec)["env_steps_per_s"] > 0 and built == [False, True]     # the default: compiled
    assert "compiled_pipeline" not in scenario.get("sensor", {})      # the spec's scenario is left as it was


def test_a_parts_cell_times_each_kernel_and_puts_the_kernels_back(monkeypatch):
    pytest.importorskip("numba")
    from omniform_env.extras import kernel_module

    monkeypatch.setenv(BACKEND_VARIABLE, "numba")
    kernels = {(m, n): getattr(kernel_module(m), n) for m, names in bench.PART_KERNELS.items() for n in names}
    spec = {"group": "parts", "kind": "formation_batch", "name": "v", "obs_mode": "segmented", "num_worlds": 1,
            "scenario": bench.benchmark_scenario("v_formation", TINY), "budget": vars(TINY), "backend": "numba",
            "parts": True}
    out = bench.measure(spec)
    parts, calls = out["parts_us_per_step"], out["parts_calls_per_step"]
    for key in ("vision.measure_frame", "vision.store_frame", "vision.assign_rows", "vision.update_rows",
                "perception.pipeline_update", "sim.advance_world", "env.estimates_summary"):
        assert parts[key] > 0 and calls[key] == 1, key                   # one world: one call per step each
    for key in ("env.oracle_summary", "vision.assemble_rows", "vision.track_rows"):      # kernels the step did not call
        assert key not in parts, key
    assert all(v >= 0 for v in parts.values())
    assert sum(parts.values()) == pytest.approx(1e6 / out["batch_steps_per_s"])    # the rest makes up the step
    assert all(getattr(kernel_module(m), n) is fn for (m, n), fn in kernels.items())   # the kernels put back
    text = bench.format_parts([{**spec, **out}])
    assert "perception.pipeline_update" in text and "us/camera" in text


def test_parts_cells_are_the_vision_cells_of_the_ratios():
    specs, _ = bench.cell_specs(worlds=(1, 8), followers=(2,), peers=False, budget=TINY, backends=("numba", "numpy"))
    parts = bench.parts_specs(specs)
    assert [(p["kind"], p["obs_mode"], p.get("pipeline"), p["num_worlds"]) for p in parts] == [
        ("formation_env", "features", None, 1), ("formation_env", "segmented", None, 1),
        ("formation_batch", "features", None, 8), ("formation_batch", "segmented", None, 8)]
    assert all(p["parts"] and p["group"] == "parts" and p["backend"] == "numba" for p in parts)


def test_points_cells_rerun_the_largest_batch_with_fewer_points_per_camera(monkeypatch):
    pytest.importorskip("numba")
    specs, _ = bench.cell_specs(worlds=(1, 8), followers=(2,), peers=False, budget=TINY, backends=("numba", "numpy"),
                                points=(32,))
    fewer = [s for s in specs if s["group"] == "points"]
    assert [(s["obs_mode"], s.get("pipeline"), s["backend"], s["num_worlds"]) for s in fewer] == [
        ("features", None, "numba", 8), ("segmented", None, "numba", 8)]
    assert all(s["scenario"]["sensor"]["max_features"] == 32 for s in fewer)
    assert all(s["scenario"].get("sensor", {}).get("max_features") is None for s in specs if s["group"] != "points")
    built = _spy_batches(monkeypatch, lambda b: b.obs_model.space().shape)
    out = bench.measure(fewer[0])
    assert built == [(HEADER_SIZE + 32 * 13,)]                         # the header and 32 rows of 2 + 2m + 1
    results = {"settings": {"budget": vars(TINY), "torch_threads": 1}, "machine": {"cpus": 2}, "skipped": [],
               "ratios": {}, "cells": [{**fewer[0], **out},
                                       {"group": "peer", "kind": "vmas", "name": "navigation", "num_worlds": 8,
                                        "agents_per_world": 4, "env_steps_per_s": out["env_steps_per_s"] / 4,
                                        "agent_steps_per_s": 1.0, "peak_rss_mb": 1.0, "net_rss_mb": 1.0,
                                        "net_rss_per_world_mb": 1.0, "reset_s": 0.0, "steps": 1}]}
    table = bench.format_table(results)
    assert "random_leader K=32: " in table and ": 4 x VMAS navigation" in table
    with pytest.raises(ValueError, match="points"):
        bench.cell_specs(peers=False, budget=TINY, points=(0,))


def test_random_actions_are_drawn_once_in_each_space_and_cycled():
    random = bench._policy("random", [(-1.0, 1.0, (3, 2)), (np.zeros(2), np.array([1.0, 2.0]), (2,))])
    sets = [random() for _ in range(2 * bench.RANDOM_SETS)]
    assert sets[0] is sets[bench.RANDOM_SETS] and sets[0] is not sets[1]
    first, second = np.stack([s[0] for s in sets]), np.stack([s[1] for s in sets])
    assert first.shape == (32, 3, 2) and first.min() >= -1.0 and first.max() <= 1.0 and first.std() > 0.4
    assert second.min() >= 0.0 and second[:, 1].max() > 1.0 and second[:, 0].max() <= 1.0
    zero = bench._policy("zero", [(-1.0, 1.0, (3, 2))], lambda x: x[0])
    assert zero() is zero() and not zero().any()
    with pytest.raises(ValueError, match="sideways"):
        bench._policy("sideways", [])
    specs, _ = bench.cell_specs(worlds=(2,), followers=(2,), peers=False, budget=TINY, backends=("numpy",),
                                actions="random")
    assert {s["actions"] for s in specs} == {"random"}
    with pytest.raises(ValueError, match="sideways"):
        bench.cell_specs(peers=False, budget=TINY, actions="sideways")


def test_random_actions_drive_the_followers(monkeypatch):
    built = _spy_batches(monkeypatch, lambda b: b)
    spec = {"group": "batch", "kind": "formation_batch", "name": "v", "obs_mode": "oracle", "num_worlds": 2,
            "scenario": bench.benchmark_scenario("v_formation", TINY), "budget": vars(TINY), "backend": "numpy"}
    moved = {}
    for actions in ("zero", "random"):
        bench.measure({**spec, "actions": actions})
        batch = built.pop()
        moved[actions] = float(np.abs(batch.world.follower_inputs()).max())      # the followers' last commands
    assert moved["zero"] == 0.0 and moved["random"] > 0.1


def test_threads_reach_our_cells_and_the_peers_torch(monkeypatch):
    pytest.importorskip("numba")
    specs, _ = bench.cell_specs(worlds=(4,), followers=(2,), peers=False, budget=TINY, backends=("numba",),
                                threads=2)
    assert specs and all(s["threads"] == 2 for s in specs)
    monkeypatch.setenv(THREADS_VARIABLE, "1")                          # restored after the test
    built = _spy_batches(monkeypatch, lambda b: (b.obs_model.tracker.threads, b.obs_model.pipeline.threads))
    spec = {"group": "batch", "kind": "formation_batch", "name": "v", "obs_mode": "segmented", "num_worlds": 4,
            "scenario": bench.benchmark_scenario("v_formation", TINY), "budget": vars(TINY), "backend": "numba",
            "threads": 2}
    assert bench.measure(spec)["env_steps_per_s"] > 0 and built == [(2, 2)]


def test_bad_settings_raise_naming_the_value():
    with pytest.raises(ValueError, match="sgmented"):
        bench.cell_specs(obs_modes=("sgmented",), peers=False, budget=TINY)
    with pytest.raises(ValueError, match="worlds"):
        bench.cell_specs(worlds=(0,), peers=False, budget=TINY)
    with pytest.raises(ValueError, match="max_steps"):
        bench.Budget(max_steps=0)


def test_interleave_takes_turns_and_divides_each_rounds_rates():
    now = [0.0]
    order = []

    def clock():
        return now[0]

    def run(name, cost):
        def reset():
            order.append(f"reset {name}")

        def step():
            now[0] += cost[0]
            order.append(name)
        return reset, step

    peer_cost = [2.0 ** -10]                            # the peer's cost per step drifts from round to round
    runs = {"ours": run("ours", [2.0 ** -11]), "peer": run("peer", peer_cost)}
    rates = []
    for cost in (2.0 ** -10, 2.0 ** -9, 2.0 ** -8):     # one round at a time, the peer slower each round
        peer_cost[0] = cost
        r = bench.interleave(runs, 1, seconds=2.0 ** -6, episode_steps=10, clock=clock)
        rates.append(r["median_ratio"]["ours"])
    assert rates == pytest.approx([2.0, 4.0, 8.0])
    # 32 steps of ours (episodes of 10, each reset first), then the peer's turn
    first = order[:order.index("reset peer")]
    assert first.count("ours") == 32 and first.count("reset ours") == 4
    both = bench.interleave(runs, 3, seconds=2.0 ** -6, episode_steps=10, clock=clock)
    assert both["against"] == "peer" and both["median_ratio"]["ours"] == pytest.approx(8.0)
    assert len(both["rates"]["ours"]) == 3 and both["ratio_range"]["ours"] == pytest.approx([8.0, 8.0])
    assert "ours / peer" in bench.format_interleaved(both)


def test_interleave_goes_on_with_an_episode_across_rounds():
    """A round may end inside an episode: the next round steps on without a reset."""
    now, order = [0.0], []

    def step():
        now[0] += 2.0 ** -4
        order.append("step")

    def peer_step():
        now[0] += 2.0 ** -4

    runs = {"ours": (lambda: order.append("reset"), step), "peer": (lambda: None, peer_step)}
    bench.interleave(runs, 2, seconds=2.0 ** -2, episode_steps=6, clock=lambda: now[0])
    # 4 steps a round: reset, 4 steps | 2 steps, reset, 2 steps
    assert order == ["reset"] + ["step"] * 6 + ["reset"] + ["step"] * 2
    result = {"rounds": 1, "seconds": 1.0, "against": "peer", "median_ratio": {"single segmented [numba]": 2.5},
              "ratio_range": {"single segmented [numba]": [2.0, 3.0]}, "targets": {"single segmented [numba]": 2.0}}
    assert "target >= 2: met" in bench.format_interleaved(result)

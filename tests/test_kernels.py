"""The compiled sensor kernels (omniform_env.vision.kernels, extra ``fast``) against the NumPy path, bit for bit."""

import sys

import numpy as np
import pytest
from vision_fixtures import drive_sensors

from omniform_env.backend import BACKEND_VARIABLE, NUMBA, NUMPY, resolve_backend
from omniform_env.extras import MissingExtra
from omniform_env.sim.scenario import load_scenario
from omniform_env.sim.world import FormationWorld
from omniform_env.vision import FeatureSensor, SensorConfig

pytest.importorskip("numba")

NOISY = {"dropout": 0.05, "outlier_fraction": 0.05}


def _drive(scenario, num_worlds=4, steps=24, seed=0, float32_first=False, **sensor):
    """Step the NumPy and the compiled sensor on one world through random commands, jumps and partial resets.

    Compares both outputs (float64, and float32 into a buffer), the frame counts and the tracked
    masks after every measure; returns counts of the events that make the comparison meaningful.
    ``float32_first``: the compiled sensor measures into the float32 buffer first (its kept rows,
    updated from frame to frame, are then float32 ones; else float64).
    """
    sc = load_scenario(scenario)
    cfg = SensorConfig.from_dict({**sc.sensor, **sensor})
    world = FormationWorld(sc, num_worlds)
    ref, fast = FeatureSensor(world, cfg, backend="numpy"), FeatureSensor(world, cfg, backend="numba")
    assert (ref.backend.name, fast.backend.name) == ("numpy", "numba")
    rng_world, rng_ref, rng_fast = (np.random.default_rng(seed + k) for k in (0, 1, 1))
    events = {"occluded": 0, "cell_changes": 0, "resets": 0, "tracked": 0, "partial": 0, "full": 0}
    occluded = ref._hide_occluded

    def count_occluded(*args):
        seen = args[-1]
        before = int(seen.sum())
        occluded(*args)
        events["occluded"] += before - int(seen.sum())

    ref._hide_occluded = count_occluded

    def check():
        buffer = np.full(ref._point_hash.shape[:2] + (cfg.max_features, 2 + 2 * cfg.window + 1), np.nan, np.float32)
        if float32_first:
            fast.measure(out=buffer)
        (a, fa), (b, fb) = ref.measure(), fast.measure()
        np.testing.assert_array_equal(a, b)
        assert np.array_equal(np.signbit(a), np.signbit(b))                 # the zeros too
        np.testing.assert_array_equal(fa, fb)
        np.testing.assert_array_equal(ref.last_tracked, fast.last_tracked)
        for state in ("_floor_xy", "_point_hash", "_priority", "_run", "_hist", "_base", "_head",   # cell changes too
                      "_row_point"):
            np.testing.assert_array_equal(getattr(ref, state), getattr(fast, state), err_msg=state)
        np.testing.assert_array_equal(fast._by_priority, np.argsort(fast._priority, axis=-1))
        if not float32_first:
            fast.measure(out=buffer)
        np.testing.assert_array_equal(buffer, a.astype(np.float32))
        assert np.array_equal(np.signbit(buffer), np.signbit(a.astype(np.float32)))
        events["tracked"] += int(ref.last_tracked.sum())
        events["partial"] += int(np.sum((fa > 0) & (fa < ref.m)))
        events["full"] += int(np.sum(fa == ref.m))

    base = [ref._base.copy()]

    def after_step(t):
        check()                                          # after every step, not only after resets
        events["cell_changes"] += int(np.any(ref._base != base[0], -1).sum())
        base[0] = ref._base.copy()

    drive_sensors(world, (ref, fast), (rng_ref, rng_fast), rng_world, steps, check, events, after_step)
    return events


@pytest.mark.parametrize("float32_first", [False, True])
@pytest.mark.parametrize("scenario", ["v_formation", "random_leader", "wedge"])
def test_compiled_sensor_matches_numpy_bit_for_bit(scenario, float32_first):
    events = _drive(scenario, float32_first=float32_first, **NOISY)
    assert events["occluded"] > 500 and events["cell_changes"] >= 4 and events["resets"] >= 3
    assert events["tracked"] > 1000 and events["partial"] > 0 and events["full"] > 0


@pytest.mark.parametrize("sensor", [{"max_features": 1000},                    # K > P: padding rows
                                    {"max_features": 32, "window": 2},
                                    {"window": 1, "body_height": 0.5, "texture_density": 2.0},   # short bodies
                                    {"max_range": 3.0},                          # the range limit binds
                                    {"flow_noise": 0.01},                        # the NumPy rows, compiled frames
                                    {"row_order": "shuffled"},                   # the rows of old
                                    {"row_order": "shuffled", "max_features": 1000},
                                    {"row_order": "shuffled", "max_features": 32, "window": 2}])
def test_compiled_sensor_matches_numpy_with_other_settings(sensor):
    _drive("wedge", num_worlds=3, steps=12, **sensor)


def test_backend_is_chosen_by_argument_or_environment(monkeypatch):
    monkeypatch.delenv(BACKEND_VARIABLE, raising=False)
    assert resolve_backend() == "numba" == resolve_backend("auto")
    assert resolve_backend("numpy") == "numpy"
    monkeypatch.setenv(BACKEND_VARIABLE, "numpy")
    assert resolve_backend() == "numpy" and resolve_backend("numba") == "numba"
    monkeypatch.setenv(BACKEND_VARIABLE, "cuda")
    with pytest.raises(ValueError, match=f"{BACKEND_VARIABLE} must be one of auto, numpy, numba, got 'cuda'"):
        resolve_backend()
    with pytest.raises(ValueError, match="backend must be one of"):
        resolve_backend("fortran")


def test_without_numba_auto_falls_back_and_numba_names_the_extra(monkeypatch):
    monkeypatch.delenv(BACKEND_VARIABLE, raising=False)
    monkeypatch.setitem(sys.modules, "numba", None)                      # import numba fails
    assert resolve_backend("auto") == "numpy"
    with pytest.raises(MissingExtra, match=r"omniform_env\[fast\]"):
        resolve_backend("numba")


def _segmented_run(monkeypatch, backend, scenario, steps=15, num_worlds=3):
    from omniform_env.env import FormationBatch

    monkeypatch.setenv(BACKEND_VARIABLE, backend)
    b = FormationBatch(scenario, num_worlds, "segmented")
    assert b.obs_model.tracker.backend.name == backend
    obs = [b.reset(seed=3).copy()]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs.append(b.step(rng.uniform(-1.0, 1.0, (num_worlds, b.num_followers, 2)))[0].copy())
    return np.stack(obs)


def test_features_observations_are_the_same_with_either_backend(monkeypatch):
    # the header (desired pixel, last command, cue at reset, frames) and the points, partial resets included
    from omniform_env.env import FormationBatch

    runs = []
    for backend in ("numpy", "numba"):
        monkeypatch.setenv(BACKEND_VARIABLE, backend)
        b = FormationBatch("wedge", 4, "features")
        obs, rng = [b.reset(seed=3)], np.random.default_rng(0)
        for t in range(12):
            obs.append(b.step(rng.uniform(-1.0, 1.0, (4, b.num_followers, 2)))[0])
            if t == 5:
                obs.append(b.reset(mask=np.array([True, False, True, False])))
        runs.append(np.stack(obs))
    np.testing.assert_array_equal(*runs)
    cue_valid = runs[0][..., 6]
    assert cue_valid[0].all() and cue_valid[7][[0, 2]].all() and not cue_valid[7][[1, 3]].any()


@pytest.mark.parametrize("scenario", ["v_formation", "wedge"])
def test_segmented_observations_are_the_same_with_either_backend(monkeypatch, scenario):
    # the compiled default (sensor, moments, pipeline) against NumPy everywhere: the pipeline's rounding
    # differences (to 1e-12, docs/backends.md) stay below the float32 observations' resolution here
    a, b = (_segmented_run(monkeypatch, k, scenario) for k in ("numpy", "numba"))
    np.testing.assert_array_equal(a, b)
    valid = a[..., 12]
    assert valid.mean() > 0.5                                   # the pipeline found the robots: not a vacuous check


def test_compiled_moments_match_numpy_in_both_precisions(monkeypatch):
    from omniform_env.perception import estimators

    rng = np.random.default_rng(1)
    for dtype in (np.float32, np.float64):
        x, y, fx, fy = (rng.normal(0.0, 0.5, (3, 40, 5)).astype(dtype) for _ in range(4))
        x, fx = x[:, ::2], fx[:, ::2]                           # non-contiguous, as the pipeline passes them
        y, fy = y[:, :20], fy[:, :20]
        keep = rng.random((3, 20, 5)) < 0.8
        ref = estimators._moments(x, y, fx, fy, -1.0, keep, NUMPY)
        assert estimators._compiled(x, y, fx, fy, keep, NUMBA) and not estimators._compiled(x, y, fx, fy, keep, NUMPY)
        out = estimators._moments(x, y, fx, fy, -1.0, keep, NUMBA)
        np.testing.assert_array_equal(out, ref)
        assert np.array_equal(np.signbit(out), np.signbit(ref))


def test_measure_of_some_worlds_writes_theirs_and_the_stepped_ones():
    """``measure(out, worlds=...)``: the compiled rows of those worlds (and of every world that stepped) only."""
    sc = load_scenario("random_leader")
    world = FormationWorld(sc, 3)
    ref, fast = (FeatureSensor(world, SensorConfig.from_dict(sc.sensor), backend=k) for k in ("numpy", "numba"))
    rng = np.random.default_rng(0)
    world.reset(rng)
    ref.reset(np.random.default_rng(1)), fast.reset(np.random.default_rng(1))
    for _ in range(3):
        world.step(rng.uniform(-0.5, 0.5, (3, 2, 2)))
        every = ref.measure()[0]
        stepped = np.full(every.shape, np.nan, np.float32)
        fast.measure(out=stepped, worlds=np.array([1]))               # every world stepped: all written
        np.testing.assert_array_equal(stepped, every.astype(np.float32))
    mask = np.array([False, True, False])
    world.reset(rng, mask)
    ref.reset(np.random.default_rng(2), mask), fast.reset(np.random.default_rng(2), mask)
    after = ref.measure()[0].astype(np.float32)
    some = np.full(after.shape, np.nan, np.float32)
    fast.measure(out=some, worlds=np.array([1]))
    np.testing.assert_array_equal(some[1], after[1])
    assert np.isnan(some[[0, 2]]).all()                                # the others' rows are left as they were
    np.testing.assert_array_equal(fast.last_tracked, ref.last_tracked)

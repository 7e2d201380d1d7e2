"""Rows that are track slots (``sensor.row_order: tracks``, the default): a track keeps its row while it lives, a new
track takes a random free row, a lost track's row is zeroed, and a row index carries no label."""

import importlib.util

import numpy as np
import pytest
from vision_fixtures import drive_sensors

from omniform_env.sim.scenario import load_scenario
from omniform_env.sim.world import FormationWorld
from omniform_env.vision import FeatureSensor, SensorConfig

NO_NUMBA = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")
BACKENDS = ["numpy", pytest.param("numba", marks=NO_NUMBA)]
CHI2_7DOF_999 = 24.32
"""The 0.999 quantile of chi-square with 7 degrees of freedom (8 bins of row indices)."""


def _world(num_worlds, scenario="random_leader"):
    return FormationWorld(load_scenario(scenario), num_worlds)


def _sensor(world, backend="numpy", **sensor):
    """The sensor of ``world`` (rows are track slots unless ``sensor`` says otherwise)."""
    return FeatureSensor(world, SensorConfig.from_dict({**world.scenario.sensor, **sensor}), backend=backend)


def _held(sensor):
    """The feature each row holds, by its hash (a floor feature keeps it when its camera changes cell), 0: none."""
    point = sensor._row_point
    h = np.take_along_axis(sensor._point_hash, np.maximum(point, 0), -1)
    return np.where(point >= 0, h, np.uint64(0))


def _drive(world, sensors, steps, seed, check):
    """Reset, then ``steps`` random commands (every seventh a jump of several cells in world 0, every ninth a
    partial reset: :func:`vision_fixtures.drive_sensors`). ``check(stepped, reset)`` after every measure:
    whether the world stepped and which worlds were reset since the last check. Returns the cell changes."""
    rng_world = np.random.default_rng(seed)
    rngs = [np.random.default_rng(seed + 1) for _ in sensors]
    events = {"resets": 0, "cell_changes": 0}
    since = {"stepped": False, "reset": np.zeros(world.num_worlds, dtype=bool)}
    base = [None]
    step, reset = world.step, world.reset

    def stepping(u):
        step(u)
        since["stepped"] = True

    def resetting(rng, mask=None):
        reset(rng, mask)
        since["reset"] |= True if mask is None else mask

    def measure():
        check(since["stepped"], since["reset"].copy())
        since["stepped"], since["reset"][:] = False, False
        if base[0] is not None:
            events["cell_changes"] += int(np.any(sensors[0]._base != base[0], -1).sum())
        base[0] = sensors[0]._base.copy()

    world.step, world.reset = stepping, resetting
    drive_sensors(world, sensors, rngs, rng_world, steps, measure, events)
    return events


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_live_tracks_row_holds_it_from_one_step_to_the_next(backend):
    world = _world(6)
    sensor = _sensor(world, backend, dropout=0.05)
    dt = world.scenario.dt
    counts = {"kept": 0, "reused": 0, "steps": 0}
    last = {}
    ever_valid = np.zeros((world.num_worlds, world.num_followers, sensor.config.max_features), dtype=bool)

    def check(stepped, reset):
        pts, frames = sensor.measure()
        valid = pts[..., -1] == 1
        if stepped:
            both = last["valid"] & valid & ~reset[:, None, None] & (frames >= 1)[:, None, None]
            now, before = pts[both], last["pts"][both]
            # the newest flow is (x_t - x_{t-1}) / dt of the float32 measurements: back to the last pixel to
            # float64 rounding (another track in the row would be off by a pixel or far more)
            np.testing.assert_allclose(now[:, :2] - dt * now[:, -3:-1], before[:, :2], rtol=0, atol=1e-12)
            counts["kept"] += int(both.sum())
            counts["reused"] += int((valid & ~last["valid"] & ever_valid & ~reset[:, None, None]).sum())
            counts["steps"] += 1
        ever_valid[reset] = False
        ever_valid[...] |= valid
        last.update(pts=pts.copy(), valid=valid)

    events = _drive(world, (sensor,), 40, 3, check)
    assert counts["steps"] >= 39 and counts["kept"] > 10_000
    assert counts["reused"] > 100                     # rows freed by lost tracks are taken by new ones
    assert events["cell_changes"] >= 20                # the floor's re-indexing keeps a feature's row


def test_shuffled_rows_fail_the_track_check():
    # the check above can fail: with the rows of old a row holds another point from one step to the next
    world = _world(2)
    sensor = _sensor(world, row_order="shuffled")
    rng = np.random.default_rng(0)
    world.reset(rng)
    sensor.reset(rng)
    pts = []
    for _ in range(3):
        world.step(np.zeros((2, world.num_followers, 2)))
        pts.append(sensor.measure()[0].copy())
    before, now = pts[-2:]
    both = (before[..., -1] == 1) & (now[..., -1] == 1)
    off = np.abs(now[both][:, :2] - world.scenario.dt * now[both][:, -3:-1] - before[both][:, :2]).max(-1)
    assert np.mean(off > 1e-3) > 0.9


def _admissions(backend, same_keys=False, **sensor):
    """(rows, kinds, K) of every track that took a row, kind 0 floor, 1 another robot's point, 2 the followed
    robot's, over 48 worlds and 40 steps with resets. ``same_keys``: every row the same key (a broken draw)."""
    world = _world(48)
    s = _sensor(world, backend, **sensor)
    if same_keys:
        s._row_ids[:] = s._row_ids[0]
    held = {}
    rows, kinds = [], []

    def check(stepped, reset):
        s.measure()
        point, feature = s._row_point, _held(s)
        prev = held.get("feature", np.zeros_like(feature))
        prev[reset] = 0
        w, f, k = np.nonzero((point >= 0) & (feature != prev))
        owner = s._owner[point[w, f, k]]
        rows.append(k)
        kinds.append(np.where(owner < 0, 0, np.where(owner == world.parent[f], 2, 1)))
        held["feature"] = feature

    _drive(world, (s,), 40, 11, check)
    return np.concatenate(rows), np.concatenate(kinds), s.config.max_features


def _chi2_uniform(rows, K, bins=8):
    counts = np.bincount(rows * bins // K, minlength=bins)
    expected = len(rows) / bins
    return float(((counts - expected) ** 2 / expected).sum())


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_rows_index_says_nothing_of_its_point(backend):
    rows, kinds, K = _admissions(backend)
    for kind in (0, 1, 2):                            # floor, robots, the followed robot: each uniform over rows
        r = rows[kinds == kind]
        assert len(r) > 2000, kind
        assert _chi2_uniform(r, K) < CHI2_7DOF_999, kind
        # and the same mean: within 4 standard errors of (K - 1) / 2
        assert abs(r.mean() - (K - 1) / 2) < 4 * K / np.sqrt(12 * len(r)), kind


@NO_NUMBA
def test_rows_taken_lowest_first_would_fail_the_check():
    # the check above can fail: with every row the same key the compiled draw gives the lowest free rows, in
    # point order (the floor's first, the robots' last)
    rows, kinds, K = _admissions("numba", same_keys=True)
    assert max(_chi2_uniform(rows[kinds == kind], K) for kind in (0, 1, 2)) > 10 * CHI2_7DOF_999


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_lost_tracks_row_is_zero_and_a_new_track_starts_clean(backend):
    # every valid row is its point's row as a sensor that reports every point gives it, bit for bit (no flow
    # left over from the row's last track), and a row whose track ends is all zero in that step
    world = _world(4)
    noisy = {"dropout": 0.05, "outlier_fraction": 0.05}
    slots = _sensor(world, backend, **noisy)
    every = _sensor(world, backend, row_order="shuffled", max_features=1000, **noisy)
    assert every._hist.shape[3] < 1000
    counts = {"ended": 0, "checked": 0}
    last = {}

    def check(stepped, reset):
        a, _ = slots.measure()
        b, _ = every.measure()
        point, feature = slots._row_point, _held(slots)
        for w in range(world.num_worlds):
            for f in range(world.num_followers):
                rows = {r.tobytes() for r in b[w, f][b[w, f, :, -1] == 1]}
                valid = a[w, f, :, -1] == 1
                assert all(r.tobytes() in rows for r in a[w, f][valid])
                counts["checked"] += int(valid.sum())
        assert np.all(a[point < 0] == 0) and np.all(a[point >= 0][:, -1] == 1)
        if "feature" in last:
            ended = (last["feature"] != 0) & (feature != last["feature"]) & ~reset[:, None, None]
            assert np.all(point[ended] == -1)                  # freed, taken again from the next step on
            counts["ended"] += int(ended.sum())
        last["feature"] = feature

    _drive(world, (slots, every), 30, 5, check)
    assert counts["ended"] > 200 and counts["checked"] > 20_000


@NO_NUMBA
def test_rows_written_block_by_block_are_the_rows_written_after_every_frame(monkeypatch):
    """One thread, a batch of several blocks of worlds: each block's rows written right after its frame (the
    default) give the observations of every frame first and the rows after (as with threads), bit for bit; and
    the blocks share work arrays kept from step to step (no megabyte arrays made per block and step)."""
    from omniform_env.backend import BACKEND_VARIABLE
    from omniform_env.env.batch import FormationBatch
    from omniform_env.extras import THREADS_VARIABLE
    from omniform_env.vision import sensor as sensor_module

    monkeypatch.setenv(BACKEND_VARIABLE, "numba")                        # the compiled blocks, whatever CI's run
    monkeypatch.setenv(THREADS_VARIABLE, "1")
    W = 160
    fused, apart = FormationBatch("random_leader", W, "features"), FormationBatch("random_leader", W, "features")
    sensor = fused.obs_model.tracker
    assert W * fused.num_followers * sensor._hist.shape[3] > 2 * sensor_module._CHUNK_POINTS      # 3 blocks
    apart.obs_model.tracker._rows_after_frame = lambda out, start: None                          # rows after
    rng = np.random.default_rng(4)
    assert np.array_equal(fused.reset(seed=2), apart.reset(seed=2))
    work = None
    for t in range(24):
        a = rng.uniform(-1, 1, (W, fused.num_followers, 2))
        obs, other = fused.step(a)[0], apart.step(a)[0]
        assert np.array_equal(obs, other), t
        if t == 10:                                                   # a partial reset between steps
            mask = np.arange(W) % 7 == 0
            assert np.array_equal(fused.reset(seed=5, mask=mask), apart.reset(seed=5, mask=mask))
        if t == 2:
            work = sensor._work
        elif t > 2:
            assert sensor._work is work                               # the same arrays every step

"""Tests of the simulated feature tracker (omniform_env.vision): settings, layout, measurements, occlusion."""

import numpy as np
import pytest
from vision_fixtures import EXACT, drive_sensors, features_layout, vision_batch

from omniform_env import make
from omniform_env.backend import BACKEND_VARIABLE
from omniform_env.env import FormationBatch
from omniform_env.env.layouts import HEADER_FIELDS, HEADER_SIZE
from omniform_env.geometry.camera import interaction_matrices
from omniform_env.vision import SENSOR_DEFAULTS, FeatureSensor, SensorConfig


def test_sensor_config_defaults_and_validation():
    cfg = SensorConfig.from_dict({})
    assert cfg.as_dict() == {k: v for k, (v, _) in SENSOR_DEFAULTS.items()}
    with pytest.raises(ValueError, match="sensor.bogus"):
        SensorConfig.from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="sensor.window"):
        SensorConfig.from_dict({"window": 0})
    with pytest.raises(ValueError, match="sensor.dropout"):
        SensorConfig.from_dict({"dropout": 1.5})
    with pytest.raises(ValueError, match="sensor.window"):
        SensorConfig.from_dict({"window": 2.5})
    with pytest.raises(ValueError, match="unknown key sensor.bogus"):
        make("v_formation", obs_mode="segmented", sensor={"bogus": 1})


def test_features_layout_shapes_and_padding():
    b = vision_batch()
    obs = b.obs_model.observe()
    K, per = features_layout(b.obs_model.config)
    assert obs.shape == (1, 2, HEADER_SIZE + K * per) and obs.dtype == np.float32
    assert b.obs_model.space().shape == (HEADER_SIZE + K * per,)
    for _ in range(7):
        obs, *_ = b.step(np.zeros((1, 2, 2)))
    pts = obs[0, :, HEADER_SIZE:].reshape(2, K, per)
    assert np.all(obs[0, :, HEADER_FIELDS["frames"]] == 5)
    assert np.all(obs[0, :, HEADER_FIELDS["cue_valid"]] == 0)
    valid = pts[..., -1] == 1
    assert valid.sum(1).min() > 50
    assert np.all(pts[~valid] == 0)                                  # explicit zero padding
    r = np.linalg.norm(pts[valid][:, :2], axis=-1)
    sc = b.scenario
    assert r.min() >= sc.r_min - 0.01 and r.max() < sc.r_max + 0.01   # the sensor annulus
    assert np.all(np.isfinite(obs))


def test_features_cue_is_given_only_after_reset():
    b = vision_batch()
    obs0 = b.reset(seed=1)
    np.testing.assert_allclose(obs0[0, :, HEADER_FIELDS["cue"]], b.world.followed_pixel()[0], atol=1e-6)
    assert np.all(obs0[0, :, HEADER_FIELDS["cue_valid"]] == 1)
    obs1, *_ = b.step(np.zeros((1, 2, 2)))
    assert np.all(obs1[0, :, HEADER_FIELDS["cue"]] == 0) and np.all(obs1[0, :, HEADER_FIELDS["frames"]] == 1)


def test_exact_sensor_flows_match_eq_12_on_the_floor():
    b = vision_batch(**EXACT)
    u = np.array([0.4, 0.3])
    for _ in range(6):
        obs, *_ = b.step(np.broadcast_to(u / b.action_scale, (1, 2, 2)))
    K, per = features_layout(b.obs_model.config)
    pts = obs[0, 0, HEADER_SIZE:].reshape(K, per).astype(np.float64)
    pts = pts[pts[:, -1] == 1]
    flow = pts[:, 2 + 2 * 4: 2 + 2 * 5]                                # newest frame
    mid = pts[:, :2] - 0.5 * b.scenario.dt * flow
    H, _ = interaction_matrices(mid, -1.0)
    resid = np.linalg.norm(flow - H @ u, axis=-1)
    # most points are floor: eq. (12) with d = 0 holds up to the finite difference (and float32)
    assert np.median(resid) < 1e-3
    assert np.median(resid) < 0.02 * np.median(np.linalg.norm(flow, axis=-1))


def test_shuffled_point_order_is_drawn_anew_every_step():
    b = vision_batch(row_order="shuffled", **EXACT)
    seen_positions = []
    K, per = features_layout(b.obs_model.config)
    for _ in range(8):
        obs, *_ = b.step(np.zeros((1, 2, 2)))
        pts = obs[0, 0, HEADER_SIZE:].reshape(K, per)
        seen_positions.append(np.argsort(pts[:, 0])[:5])
    assert len({tuple(p) for p in seen_positions}) > 1             # reshuffled every step


def test_body_hides_floor_behind_it():
    counts = []
    for height in (0.0, 1.0):
        b = vision_batch(body_height=height, **EXACT)
        # put follower_1 one mirror height in front of follower_0
        b.world.poses[0, 2] = b.world.poses[0, 1] + [np.cos(b.world.poses[0, 1, 2]), np.sin(b.world.poses[0, 1, 2]), 0]
        b.obs_model.reset(np.random.default_rng(0))
        b.obs_model.tracker.measure()
        counts.append(int(b.obs_model.tracker.last_tracked[0, 0].sum()))
    assert counts[1] < counts[0]


# ----------------------------------------------------------------------------- against the slow reference


def _sensor_pair(scenario, num_worlds, **sensor):
    """The production sensor (its NumPy path; test_kernels.py checks the compiled one against it) and the slow
    reference on one world, reset alike; the reference's rows are shuffled (``sensor.row_order``), and so are
    the sensor's unless ``sensor`` says otherwise (tests/test_tracks.py)."""
    from reference_sensor import ReferenceSensor

    from omniform_env.sim.scenario import load_scenario
    from omniform_env.sim.world import FormationWorld

    sc = load_scenario(scenario)
    cfg = SensorConfig.from_dict({**sc.sensor, "row_order": "shuffled", **sensor})
    world = FormationWorld(sc, num_worlds)
    return world, FeatureSensor(world, cfg, backend="numpy"), ReferenceSensor(world, cfg)


def _drive_pair(scenario, num_worlds=4, steps=30, seed=0, compare=None, **sensor):
    """Step both sensors through random commands, big jumps and partial resets; compare after every measure.

    Returns counts of the events that make the comparison meaningful.
    """
    world, new, ref = _sensor_pair(scenario, num_worlds, **sensor)
    rng_world = np.random.default_rng(seed)
    rng_new, rng_ref = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    events = {"occluded": 0, "cell_changes": 0, "resets": 0, "tracked": 0}
    occluded, shift = new._hide_occluded, new._shift_tracks

    def count_occluded(*args):
        seen = args[-1]
        before = int(seen.sum())
        occluded(*args)
        events["occluded"] += before - int(seen.sum())

    def count_shifts(ws, s, which):
        events["cell_changes"] += int(which.sum())
        return shift(ws, s, which)

    new._hide_occluded, new._shift_tracks = count_occluded, count_shifts

    def check():
        (a, fa), (b, fb) = new.measure(), ref.measure()
        (compare or np.testing.assert_array_equal)(a, b)
        np.testing.assert_array_equal(fa, fb)
        np.testing.assert_array_equal(new.last_tracked, ref.last_tracked)
        events["tracked"] += int(new.last_tracked.sum())

    drive_sensors(world, (new, ref), (rng_new, rng_ref), rng_world, steps, check, events)
    return events


NOISY = {"dropout": 0.05, "outlier_fraction": 0.05, "flow_noise": 0.01}


@pytest.mark.parametrize("scenario", ["v_formation", "random_leader", "column", "wedge"])
def test_sensor_matches_the_reference_bit_for_bit(scenario):
    events = _drive_pair(scenario, **NOISY)
    assert events["occluded"] > 1000 and events["cell_changes"] >= 5 and events["resets"] >= 4
    assert events["tracked"] > 1000


@pytest.mark.parametrize("sensor", [{"max_features": 1000}, {"max_features": 32, "window": 2},
                                    {"window": 1, "body_height": 0.5, "texture_density": 2.0}])
def test_sensor_matches_the_reference_with_other_settings(sensor):
    _drive_pair("wedge", num_worlds=3, steps=16, **sensor)


def _same_rows_in_any_order(a, b):
    """Each camera's valid rows of ``a`` and ``b`` the same bit for bit, as sets; the others all zero."""
    assert a.shape == b.shape
    for w, f in np.ndindex(a.shape[:2]):
        rows = []
        for x in (a[w, f], b[w, f]):
            valid = x[:, -1] == 1
            assert np.all(x[~valid] == 0)
            rows.append(x[valid][np.lexsort(x[valid].T[::-1])])
        np.testing.assert_array_equal(*rows)


@pytest.mark.parametrize("scenario", ["v_formation", "wedge"])
def test_track_slots_hold_the_references_points(scenario):
    # K > P: every usable track holds a row, so the rows are the reference's, in the track slots' order
    events = _drive_pair(scenario, compare=_same_rows_in_any_order, row_order="tracks", max_features=1000, **NOISY)
    assert events["cell_changes"] >= 5 and events["tracked"] > 1000


def test_float32_track_window_error_is_far_below_the_pixel_noise():
    # float32 storage is exact on the default 1/8 px grid (above); off that grid it rounds
    px = SensorConfig().pixel

    def close(a, b):
        assert np.abs(a[..., :2] - b[..., :2]).max() < 1e-7 < 1e-3 * 0.1 * px   # pixels: < 1/1000 of the noise
        assert np.abs(a[..., 2:-1] - b[..., 2:-1]).max() < 4e-6                  # flows: 2e-7 / dt
        np.testing.assert_array_equal(a[..., -1], b[..., -1])

    _drive_pair("v_formation", num_worlds=2, steps=12, compare=close, quantization_px=0.1)
    _drive_pair("v_formation", num_worlds=2, steps=12, compare=close, quantization_px=0.0)


def test_measure_before_reset_is_an_error():
    world, new, _ = _sensor_pair("v_formation", 1)
    with pytest.raises(RuntimeError, match="before reset"):
        new.measure()


def _measure_after(steps, **sensor):
    """Features of one world (same seed, so same world and key) after ``steps`` straight steps."""
    b = FormationBatch("v_formation", 1, "features", sensor={**EXACT, **sensor})
    b.reset(seed=3)
    for _ in range(steps):
        b.step(np.zeros((1, 2, 2)))
    return b.obs_model.tracker


def test_pixel_noise_and_dropout_have_the_configured_sizes():
    px = SensorConfig().pixel
    clean, noisy = _measure_after(6), _measure_after(6, pixel_noise_px=1.0)
    a, b = clean.measure()[0], noisy.measure()[0]
    assert np.array_equal(a[..., -1], b[..., -1])                    # noise moves points, never loses them
    valid = a[..., -1] == 1
    d = (b[valid][:, :2] - a[valid][:, :2]) / px                      # pixel noise in px, (n, 2)
    assert d.shape[0] > 400
    assert abs(d.std() - 1.0) < 0.05 and abs(np.corrcoef(d.T)[0, 1]) < 0.1
    # a track of m + 1 frames survives each frame's drop-out independently
    dropped = _measure_after(6, dropout=0.2)
    dropped.measure()
    kept = dropped.last_tracked.sum() / clean.last_tracked.sum()
    assert abs(kept - 0.8 ** 6) < 0.03


def test_memory_per_world_and_temporaries_are_bounded():
    import tracemalloc

    extra = {}
    for W in (64, 256):
        world, sensor, _ = _sensor_pair("v_formation", W)
        rng = np.random.default_rng(0)
        world.reset(rng)
        sensor.reset(rng)
        for _ in range(2):
            world.step(np.zeros((W, 2, 2)))
            sensor.measure()
        world.step(np.zeros((W, 2, 2)))
        tracemalloc.start()
        out, _ = sensor.measure()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        state = sum(v.nbytes for v in vars(sensor).values() if isinstance(v, np.ndarray))
        assert state / W < 80e3                      # O(S F P): the track window is 44 kB of it
        extra[W] = peak - out.nbytes - sensor.last_tracked.nbytes
    # work in blocks of worlds: what measure() allocates beyond its output does not grow with W
    assert extra[256] < 8e6 and extra[256] < 1.5 * extra[64]


def test_floor_features_beyond_max_range_are_not_detected():
    b = vision_batch(max_range=3.0, **EXACT)
    for _ in range(3):
        b.step(np.zeros((1, 2, 2)))
    sensor = b.obs_model.tracker
    sensor.measure()
    floor = sensor.last_tracked[0, :, :sensor.num_floor]                 # (F, Pf) tracked floor features
    cams = b.world.poses[0, b.world.follower_index, :2]
    xy = np.moveaxis(sensor._floor_xy[0], 1, 2)                          # (F, Pf, 2) in the world
    dist = np.linalg.norm(xy - cams[:, None], axis=-1)
    assert floor.sum() > 20 and dist[floor].max() < 3.0
    full = vision_batch(**EXACT).obs_model.tracker
    assert floor.sum() < 0.2 * full.last_tracked[0, :, :full.num_floor].sum()   # pi 3^2 of about pi 9.5^2


@pytest.mark.parametrize("steps, flow_noise", [(4, 0.0), (7, 0.0), (7, 0.01)])   # window part full / full
def test_measure_into_a_float32_buffer_is_the_float64_output_rounded_once(steps, flow_noise):
    # no quantisation (the EXACT settings): float32 flows are not exact, so a second rounding would show
    a, b = (_measure_after(steps, flow_noise=flow_noise, pixel_noise_px=0.3) for _ in range(2))
    ref, frames = a.measure()
    buffer = np.full(ref.shape, np.nan, np.float32)
    out, frames32 = b.measure(out=buffer)
    assert out is buffer and np.array_equal(frames, frames32)
    assert np.array_equal(out, ref.astype(np.float32))              # bit for bit, padding included
    with pytest.raises(ValueError, match="out must be"):
        b.measure(out=np.zeros(ref.shape[:-1] + (ref.shape[-1] + 1,)))
    with pytest.raises(ValueError, match="out must be"):
        b.measure(out=np.zeros(ref.shape, np.int32))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("steps", [2, 7])                                         # window part full / full
def test_measure_with_start_writes_the_rows_into_a_larger_array(monkeypatch, backend, steps):
    # the features observation's way: the rows go straight after its header, the rest untouched
    if backend == "numba":
        pytest.importorskip("numba")
    monkeypatch.setenv(BACKEND_VARIABLE, backend)
    a, b, c = (_measure_after(steps, pixel_noise_px=0.3, max_features=64) for _ in range(3))
    ref, frames = a.measure()
    W, F, K, D = ref.shape
    obs = np.full((W, F, 5 + K * D + 3), -7.0, np.float32)
    points, frames_b = b.measure(out=obs, start=5)
    assert np.array_equal(frames, frames_b) and np.shares_memory(points, obs)
    assert np.array_equal(points, ref.astype(np.float32))
    assert np.array_equal(obs[..., 5:5 + K * D].reshape(ref.shape), ref.astype(np.float32))
    assert (obs[..., :5] == -7.0).all() and (obs[..., 5 + K * D:] == -7.0).all()
    # a view whose rows do not follow each other (every other row of a larger array): the same values
    big = np.full((W, F, 2 * K, D), -7.0)
    out, _ = c.measure(out=big[:, :, ::2])
    assert np.array_equal(out, ref) and (big[:, :, 1::2] == -7.0).all()
    for bad in ({"out": obs, "start": obs.shape[-1] - K * D + 1}, {"out": obs, "start": -1},
                {"out": obs[..., 0], "start": 0}, {"out": None, "start": 0}):
        with pytest.raises(ValueError, match="with start, out must be"):
            b.measure(**bad)


@pytest.mark.parametrize("sensor", [{}, {"max_range": 3.0}])
def test_floor_disk_holds_every_feature_a_camera_can_see(sensor):
    """The sensor tracks the cells within reach + sqrt(2) cells: a sensor tracking a wider disk sees the same.

    Its extra features are never measured and its observations are the same bit for bit, through
    random drives, jumps of several cells and partial resets.
    """
    from omniform_env.sim.scenario import load_scenario
    from omniform_env.sim.world import FormationWorld

    class WideDisk(FeatureSensor):
        floor_margin = 4.0

    sc = load_scenario("random_leader")
    cfg = SensorConfig.from_dict({**sc.sensor, **sensor})
    world = FormationWorld(sc, 4)
    exact, wide = FeatureSensor(world, cfg, backend="numpy"), WideDisk(world, cfg, backend="numpy")
    assert wide.num_floor > exact.num_floor + 50
    extra = np.ones(wide.num_floor, bool)                             # the wide disk's features beyond the exact one
    extra[[wide._offset_index[tuple(o + wide._box)] for o in exact.offsets]] = False
    events = {"resets": 0, "tracked": 0}

    def check():
        (a, fa), (b, fb) = exact.measure(), wide.measure()
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(fa, fb)
        assert not wide._run[..., :wide.num_floor][..., extra].any()     # never measured
        events["tracked"] += int(exact.last_tracked.sum())

    drive_sensors(world, (exact, wide), (np.random.default_rng(1), np.random.default_rng(1)),
                  np.random.default_rng(0), 30, check, events)
    assert events["tracked"] > 10000 and events["resets"] >= 3

"""Tests of the perception pipeline on tracked points: static-ground consensus and the VisionPipeline.

The second half checks that the fast paths (moments, warm start, local grouping,
float32 geometry, chunks) compute what the direct ones do, within tolerances
stated against the sensor's noise.
"""

import tracemalloc

import numpy as np
import pytest
from vision_fixtures import pipeline_stream

from omniform_env.geometry.camera import interaction_matrices
from omniform_env.numerics import connected_components, masked_quantile
from omniform_env.perception import ego_motion, static_ground_consensus
from omniform_env.perception.estimators import ego_motion_from_moments, flow_moments, moment_residuals
from omniform_env.perception.synthetic import synthetic_flow_scene
from omniform_env.perception.tracker import CANDIDATES, VisionPipeline, track_geometry
from omniform_env.vision import SensorConfig, point_size


def features_layout(cfg):
    """(K, numbers per point) of a features observation."""
    return cfg.max_features, point_size(cfg)

EXACT = {"pixel_noise_px": 0.0, "quantization_px": 0.0, "outlier_fraction": 0.0, "dropout": 0.0}




def _features_from_scene(sc, dt):
    """The FeatureSensor layout from a synthetic scene: current pixel, m flows, valid.

    The scene's pixels are fixed over its frames (the infinitesimal model of eq. 3), so the
    pipeline is run with a tiny frame interval dt, for which its per-frame pixels match.
    """
    m = sc.flows.shape[1]
    # the scene's pixels are frame 0's: the current pixel is at the end of the last frame
    current = sc.pixels + dt * sc.flows.sum(1)
    pts = np.concatenate([current, sc.flows.reshape(len(sc.labels), 2 * m), np.ones((len(sc.labels), 1))], -1)
    return pts[None]


def test_static_ground_consensus_batched_matches_truth_and_ignores_masked_frames():
    scenes = [synthetic_flow_scene(s, n_background=150, points_per_robot=15) for s in (0, 1)]
    n = min(len(s.labels) for s in scenes)
    pix = np.stack([s.pixels[:n] for s in scenes])
    flows = np.stack([s.flows[:n] for s in scenes])
    truth = np.stack([s.labels[:n] == 0 for s in scenes])
    inlier, u, tau2 = static_ground_consensus(pix, flows, -1.0, rng=0)
    assert inlier.shape == (2, n) and u.shape == (2, 5, 2) and tau2.shape == (2,)
    assert np.mean(inlier == truth) > 0.98
    for b, sc in enumerate(scenes):
        np.testing.assert_allclose(u[b], sc.follower_motion, atol=0.02)
    # a garbage frame that is masked out changes nothing; a masked point is never an inlier
    bad = flows.copy()
    bad[:, :, 2] = 10.0
    fm = np.ones((2, 5), bool)
    fm[:, 2] = False
    mask = np.ones((2, n), bool)
    mask[:, 0] = False
    inl2, u2, _ = static_ground_consensus(pix, bad, -1.0, mask=mask, frame_mask=fm, rng=0)
    assert np.mean(inl2[:, 1:] == truth[:, 1:]) > 0.98 and not inl2[:, 0].any()
    np.testing.assert_allclose(u2[:, [0, 1, 3, 4]], u[:, [0, 1, 3, 4]], atol=0.01)


def test_static_ground_consensus_degenerate():
    inlier, u, _ = static_ground_consensus(np.full((1, 2), 0.5), np.zeros((1, 3, 2)), -1.0)
    assert inlier.tolist() == [True] and np.all(u == 0)
    inlier, u, _ = static_ground_consensus(np.zeros((0, 2)), np.zeros((0, 3, 2)), -1.0)
    assert inlier.shape == (0,) and u.shape == (3, 2)


def test_pipeline_finds_followed_robot_from_cue_and_estimates_eq_15():
    sc = synthetic_flow_scene(3, flow_noise=0.005, robot_radius=0.15)   # the scenarios' robot size
    cfg = SensorConfig.from_dict({"window": 5})
    pipe = VisionPipeline(-1.0, 1e-3, cfg, batch=1, rng=0)
    pts = _features_from_scene(sc, 1e-3)
    robot = sc.labels == 1
    cue = pts[0, robot, :2].mean(0) + 0.01
    est = pipe.update(pts, [5], cue[None], [True])
    assert est["valid"].tolist() == [True]
    np.testing.assert_allclose(est["pixel"][0], pts[0, robot, :2].mean(0), atol=2e-3)
    np.testing.assert_allclose(est["own_motion"][0], sc.follower_motion[-1], atol=0.05)
    H, G = interaction_matrices(est["pixel"][0], -1.0)
    true_gd = sc.true_flows[robot, -1].mean(0) - H @ sc.follower_motion[-1]
    assert np.linalg.norm(est["leader_term"][0] - true_gd) < 0.01
    # next call without the cue keeps the association by tracking
    est2 = pipe.update(pts, [5], np.zeros((1, 2)), [False])
    np.testing.assert_allclose(est2["pixel"], est["pixel"], atol=1e-3)


def test_pipeline_without_points_is_invalid_and_finite():
    cfg = SensorConfig.from_dict({})
    K, per = features_layout(cfg)
    pipe = VisionPipeline(-1.0, 0.05, cfg, batch=2, rng=0)
    est = pipe.update(np.zeros((2, K, per)), [5, 0], np.full((2, 2), 0.5), [True, True])
    assert est["valid"].tolist() == [False, True]          # at reset the given association counts
    np.testing.assert_allclose(est["pixel"][1], [0.5, 0.5])
    est = pipe.update(np.zeros((2, K, per)), [5, 5], np.zeros((2, 2)), [False, False])
    assert est["valid"].tolist() == [False, False]
    for v in est.values():
        assert np.all(np.isfinite(v))


# ----------------------------------------------------------------------------- the fast paths compute the same

PIXEL_NOISE = 0.1 * 2.0 / 512          # the default sensor's tracking noise, image units (0.1 px)
FLOW_NOISE = 0.01                      # about sqrt(2) x PIXEL_NOISE / dt: its flow noise, image units / s


@pytest.fixture(scope="module")
def sensor_stream():
    """The default sensor's output on the V-formation (2 worlds, 2 followers each, 40 steps): update() inputs."""
    return pipeline_stream(2, 40)


def _run(stream, sc, **options):
    options.setdefault("compiled", False)                      # the NumPy reference unless asked
    pipe = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict({}), batch=4, rng=5, **options)
    return [pipe.update(*step) for step in stream], pipe


def test_flow_moments_are_the_least_squares_of_eq_14():
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.6, 0.6, (3, 7, 4, 2))
    f = rng.normal(size=(3, 7, 4, 2))
    u = rng.normal(size=(3, 5, 4, 2))                                  # 5 hypotheses per batch entry
    H, _ = interaction_matrices(p, -1.3)
    M = flow_moments(p, f, -1.3)
    np.testing.assert_allclose(M[..., 0], (f ** 2).sum(-1), rtol=1e-12)
    np.testing.assert_allclose(M[..., 1:3], np.einsum("...ki,...k->...i", H, f), rtol=1e-12, atol=1e-14)
    HtH = np.einsum("...ki,...kj->...ij", H, H)
    np.testing.assert_allclose(M[..., [3, 4, 5]], HtH[..., [0, 0, 1], [0, 1, 1]], rtol=1e-12, atol=1e-14)
    direct = ((f[:, None] - np.einsum("bnmij,btmj->btnmi", H, u)) ** 2).sum((-1, -2))
    np.testing.assert_allclose(moment_residuals(M, u), direct, rtol=1e-10, atol=1e-12)
    w = rng.random((3, 7))
    np.testing.assert_allclose(ego_motion_from_moments(M[:, :, 1], w), ego_motion(p[:, :, 1], f[:, :, 1], -1.3, w),
                               rtol=1e-10)
    # float32 geometry: the moments of a model perturbed by float32 rounding, nothing more
    M32 = flow_moments(p.astype(np.float32), f.astype(np.float32), -1.3)
    assert M32.dtype == np.float64
    np.testing.assert_allclose(M32, M, rtol=1e-6, atol=1e-7)
    # masked points and frames contribute nothing
    mask, frames = np.ones((3, 7), bool), np.ones((3, 4), bool)
    mask[0, 2], frames[1, 3] = False, False
    Mm = flow_moments(p, f, -1.3, mask, frames)
    assert not Mm[0, 2].any() and not Mm[1, :, 3].any() and np.array_equal(Mm[2], M[2])


def test_consensus_in_float32_geometry_matches_float64_on_the_sensor_output(sensor_stream):
    # float32 pixels, flows and H: u within 1e-7 (the noise of u is about 1e-3), same inliers
    stream, sc = sensor_stream
    for pts, frames, _, _ in stream[5::5]:
        out = []
        for dtype in (np.float64, np.float32):
            _, fl, ok, fm, mid = track_geometry(pts.astype(dtype), frames, 5, sc.dt)
            out.append(static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=1,
                                               n_hypotheses=64))
        assert np.array_equal(out[0][0], out[1][0])
        np.testing.assert_allclose(out[1][1], out[0][1], rtol=0, atol=1e-7)
        np.testing.assert_allclose(out[1][2], out[0][2], rtol=1e-5)


def test_warm_started_consensus_matches_the_64_hypothesis_cold_one(sensor_stream):
    # last step's u shifted by one frame + 8 random pairs vs 64 random pairs, on every step's real output
    stream, sc = sensor_stream
    last, disagree, same = None, [], 0
    for pts, frames, _, _ in stream[1:]:
        _, fl, ok, fm, mid = track_geometry(pts, frames, 5, sc.dt)
        cold = static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=2, n_hypotheses=64)
        if last is not None:
            start = np.concatenate([last[:, 1:], np.full((len(pts), 1, 2), np.nan)], 1)
            warm = static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=3, n_hypotheses=8,
                                           warm_start=start)
            disagree.append(((warm[0] != cold[0]) & ok).sum(1) / ok.sum(1))
            one = (warm[0] == cold[0]).all(1)
            same += one.sum()
            # same inliers: the same u up to where the refits stopped (a fixed point, or N_REFITS reached)
            np.testing.assert_allclose(warm[1][one], cold[1][one], rtol=0, atol=0.1 * FLOW_NOISE)
            np.testing.assert_allclose(warm[1], cold[1], rtol=0, atol=0.5 * FLOW_NOISE)
        last = cold[1]
    disagree = np.concatenate(disagree)
    assert disagree.mean() < 1e-3 and disagree.max() < 0.02          # at most a few borderline points
    assert same >= 0.9 * disagree.size


def test_warm_start_fills_its_newest_frame_and_recovers_from_a_bad_start(sensor_stream):
    stream, sc = sensor_stream
    pts, frames, _, _ = stream[20]
    _, fl, ok, fm, mid = track_geometry(pts, frames, 5, sc.dt)
    cold = static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=2, n_hypotheses=64)
    start = cold[1].copy()
    start[:, -1] = np.nan                                              # the newest frame: filled by eq. (14)
    warm = static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=3, n_hypotheses=1,
                                   warm_start=start)
    np.testing.assert_array_equal(warm[0], cold[0])
    # a wrong start (another robot's motion) loses to the random pairs: the same estimate
    bad = np.full_like(cold[1], 3.0)
    again = static_ground_consensus(mid, fl, sc.z_ground, mask=ok, frame_mask=fm, rng=3, n_hypotheses=8,
                                    warm_start=bad)
    assert ((again[0] != cold[0]) & ok).mean() < 0.01
    np.testing.assert_allclose(again[1], cold[1], rtol=0, atol=0.5 * FLOW_NOISE)


def _all_pairs_group(p, ok, moving, dpred, gate, fresh, sensor_gate):
    """The grouping before the local one (K x K distances over every unexplained point), for comparison."""
    B, K = moving.shape
    p, dpred = p.astype(np.float64), dpred.astype(np.float64)
    d = np.sqrt((p[:, :, None, 0] - p[:, None, :, 0]) ** 2 + (p[:, :, None, 1] - p[:, None, :, 1]) ** 2)
    both = moving[:, :, None] & moving[:, None, :]
    kth = np.sort(np.where(both & ~np.eye(K, dtype=bool), d, np.inf), axis=-1)[..., 2]
    comp = connected_components(both & (d <= 2.5 * masked_quantile(kth, moving, 0.5, empty=0.0)[:, None, None]))
    dmov = np.where(moving, dpred, np.inf)
    j = np.argmin(dmov, axis=1)
    rows = np.arange(B)
    group = moving & (comp == comp[rows, j][:, None]) & (dmov[rows, j] < gate)[:, None] & (d[rows, j] < sensor_gate)
    return np.where(fresh[:, None], ok & (dpred < gate[:, None]), group)


def test_local_grouping_finds_the_all_pairs_group(sensor_stream):
    stream, sc = sensor_stream
    pipe = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict({}), batch=4, rng=5, compiled=False)
    found, local = [], pipe._local_group

    def compare(p, ok, moving, dpred, pred, gate, fresh):
        cand, group = local(p, ok, moving, dpred, pred, gate, fresh)
        mine = np.zeros_like(ok)
        np.put_along_axis(mine, cand, group, 1)
        ref = _all_pairs_group(p, ok, moving, dpred, gate, fresh, pipe.config.gate)
        found.append(((mine == ref).all(1), moving.sum(1), mine.sum(1)))
        return cand, group

    pipe._local_group = compare
    for step in stream:
        pipe.update(*step)
    same, n_moving, size = (np.concatenate(x) for x in zip(*found))
    assert same[n_moving <= CANDIDATES].all()                  # every unexplained point a candidate: exact
    assert same.mean() >= 0.99 and (size >= 3).mean() > 0.9
    assert n_moving.max() > 16                                 # the comparison saw more than one robot's points


def test_pipeline_float32_matches_float64_far_below_the_noise(sensor_stream):
    stream, sc = sensor_stream
    (r32, _), (r64, _) = _run(stream, sc), _run(stream, sc, dtype=np.float64)
    for a, b in zip(r32, r64):
        assert np.array_equal(a["valid"], b["valid"])
        np.testing.assert_allclose(a["pixel"], b["pixel"], rtol=0, atol=1e-4 * PIXEL_NOISE)
        np.testing.assert_allclose(a["flow"], b["flow"], rtol=0, atol=1e-4 * FLOW_NOISE)
        np.testing.assert_allclose(a["own_motion"], b["own_motion"], rtol=0, atol=1e-5)
        np.testing.assert_allclose(a["leader_term"], b["leader_term"], rtol=0, atol=1e-4 * FLOW_NOISE)


def test_pipeline_warm_start_matches_cold_starts_every_step(sensor_stream):
    stream, sc = sensor_stream
    (warm, pipe), (cold, cold_pipe) = _run(stream, sc), _run(stream, sc, warm_hypotheses=None)
    assert pipe.counts["warm"] > 0.9 * sum(pipe.counts.values()) and cold_pipe.counts["warm"] == 0
    for a, b in zip(warm, cold):
        assert np.array_equal(a["valid"], b["valid"])
        np.testing.assert_allclose(a["pixel"], b["pixel"], rtol=0, atol=PIXEL_NOISE)
        np.testing.assert_allclose(a["leader_term"], b["leader_term"], rtol=0, atol=0.1 * FLOW_NOISE)
        np.testing.assert_allclose(a["own_motion"], b["own_motion"], rtol=0, atol=0.01)


def test_pipeline_chunks_change_nothing(sensor_stream):
    stream, sc = sensor_stream
    (whole, _), (split, _) = _run(stream, sc), _run(stream, sc, chunk=3)
    for a, b in zip(whole, split):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


def test_pipeline_working_memory_is_bounded_by_the_chunk(sensor_stream):
    stream, sc = sensor_stream
    peaks = []
    for tile in (4, 32):                                       # 16 and 128 cameras, chunks of 16
        pipe = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict({}), batch=4 * tile, rng=0, chunk=16,
                              compiled=False)                  # chunks are the NumPy pipeline's
        peak = 0
        for step in stream[:8]:
            args = [np.concatenate([a] * tile) for a in step]
            tracemalloc.start()
            pipe.update(*args)
            peak = max(peak, tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
        peaks.append(peak)
    assert peaks[1] < 1.5 * peaks[0]                           # 8 x the cameras, not 8 x the memory


def test_pipeline_rejects_bad_options_and_shapes():
    cfg = SensorConfig.from_dict({})
    with pytest.raises(ValueError, match="warm_hypotheses"):
        VisionPipeline(-1.0, 0.05, cfg, warm_hypotheses=0)
    with pytest.raises(ValueError, match="chunk"):
        VisionPipeline(-1.0, 0.05, cfg, chunk=0)
    with pytest.raises(ValueError, match="dtype"):
        VisionPipeline(-1.0, 0.05, cfg, dtype=np.int32)
    with pytest.raises(ValueError, match="points"):
        VisionPipeline(-1.0, 0.05, cfg).update(np.zeros((1, 5, 4)), [0], np.zeros((1, 2)), [True])


def test_pipeline_reads_the_consensus_constants_when_built(monkeypatch):
    from omniform_env.perception import estimators, tracker

    cfg = SensorConfig.from_dict({})
    default = VisionPipeline(-1.0, 0.05, cfg)
    assert (default.constants.score_points, default.constants.n_refits) == (0, 3)       # 0: every point
    monkeypatch.setattr(tracker, "SCORE_POINTS", 64)
    monkeypatch.setattr(estimators, "N_REFITS", 1)
    pipe = VisionPipeline(-1.0, 0.05, cfg, compiled=False)
    assert (pipe.constants.score_points, pipe.constants.n_refits) == (64, 1)
    assert pipe._consensus_options()["score_points"] == 64 and default.constants.score_points == 0
    monkeypatch.setattr(tracker, "SCORE_POINTS", 0)
    with pytest.raises(ValueError, match="SCORE_POINTS"):
        VisionPipeline(-1.0, 0.05, cfg)
    monkeypatch.setattr(tracker, "SCORE_POINTS", None)
    monkeypatch.setattr(estimators, "N_REFITS", -1)
    with pytest.raises(ValueError, match=r"estimators\.N_REFITS must be an integer >= 0, got -1"):
        VisionPipeline(-1.0, 0.05, cfg)
    monkeypatch.setattr(estimators, "N_REFITS", 3)
    moments, ok, frames = np.zeros((1, 4, 2, 6)), np.ones((1, 4), bool), np.ones((1, 2), bool)
    for bad, match in (({"score_points": 0}, "score_points must be an integer >= 1, got 0"),
                       ({"n_refits": 1.5}, "n_refits must be an integer >= 0, got 1.5")):
        with pytest.raises(ValueError, match=match):
            estimators.consensus_from_moments(moments, ok, frames, rng=0, **bad)


@pytest.mark.parametrize("compiled", [False, True])
def test_pipeline_update_of_some_rows_gives_them_the_full_updates_estimates(sensor_stream, compiled):
    """update(rows=...) of seeded cameras: those rows get what a full update gives them, the others are untouched."""
    if compiled:
        pytest.importorskip("numba")
    stream, sc = sensor_stream

    def pipeline():
        pipe = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict({}), batch=4, compiled=compiled)
        pipe.seed_rows(np.arange(4), np.arange(4, dtype=np.uint64) + 11)
        return pipe

    full, part = pipeline(), pipeline()
    rows, others = np.array([3, 1]), np.array([0, 2])
    for step in stream[:12]:
        a = full.update(*step)
        before = {name: np.copy(getattr(part, name)) for name in ("pred", "own", "u_last", "draw_count", "lost")}
        b = part.update(*(np.asarray(x)[rows] for x in step), rows=rows)
        for key in a:
            np.testing.assert_array_equal(a[key][rows], b[key])
        for name, value in before.items():                       # the other cameras' state is as it was
            np.testing.assert_array_equal(getattr(part, name)[others], value[others])
        for name in ("pred", "own", "u_last", "draw_count", "lost"):
            np.testing.assert_array_equal(getattr(part, name)[rows], getattr(full, name)[rows])
    assert full.counts["warm"] > 0 and part.counts["warm"] > 0
    with pytest.raises(ValueError, match="rows"):
        part.update(*(np.asarray(x)[[1, 1]] for x in stream[3]), rows=np.array([1, 1]))
    with pytest.raises(ValueError, match="rows"):
        part.update(*(np.asarray(x)[[1]] for x in stream[3]), rows=np.array([4]))

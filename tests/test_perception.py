"""Tests of omniform_env.perception on synthetic scenes built with omniform_env.geometry.camera."""

import numpy as np
import pytest

from omniform_env.geometry.camera import ground_depth, interaction_matrices, planar_flow
from omniform_env.perception import (
    SEGMENTATION_METHODS,
    ego_motion,
    flow_matrix,
    leader_term,
    matrix_flows,
    misclassification_rate,
    segment_motions,
)
from omniform_env.perception.synthetic import synthetic_flow_scene

DEFAULT_NOISE = 0.005


# ----------------------------------------------------------------------------- W


def test_flow_matrix_layout_and_round_trip():
    flows = np.random.default_rng(0).normal(size=(2, 3, 7, 4, 2))
    W = flow_matrix(flows)
    assert W.shape == (2, 3, 7, 8)
    assert W[1, 2, 5, 6] == flows[1, 2, 5, 3, 0] and W[1, 2, 5, 7] == flows[1, 2, 5, 3, 1]
    np.testing.assert_array_equal(matrix_flows(W), flows)


def test_flow_matrix_rejects_bad_shapes():
    with pytest.raises(ValueError, match="flows"):
        flow_matrix(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="W"):
        matrix_flows(np.zeros((4, 3)))


def test_static_scene_W_has_rank_four_of_eq_3():
    # eq. (3): W = S M^T, rank <= 5; a nonholonomic follower has V_y = 0, leaving 4
    sc = synthetic_flow_scene(1, n_robots=0, flow_noise=0.0, num_frames=6)
    s = np.linalg.svd(sc.W, compute_uv=False)
    assert s[3] > 1e-3 * s[0] and s[4] < 1e-10 * s[0]


# ----------------------------------------------------------------------------- eq. (14)


def _frames_first(sc, mask):
    """Background pixels (n, 2) and flows as (m, n, 2): one ego_motion per frame."""
    return sc.pixels[mask], np.swapaxes(sc.flows[mask], 0, 1)


def test_ego_motion_noise_free_recovers_follower_velocities():
    sc = synthetic_flow_scene(2, flow_noise=0.0)
    p, f = _frames_first(sc, sc.labels == 0)
    u = ego_motion(p, f, sc.z_ground)
    assert u.shape == (sc.flows.shape[1], 2)
    np.testing.assert_allclose(u, sc.follower_motion, rtol=0, atol=1e-9)


def test_ego_motion_single_point_is_eq_14_exactly():
    H, _ = interaction_matrices([0.4, -0.2], -1.0)
    f = H @ [0.7, -0.3]
    np.testing.assert_allclose(ego_motion([[0.4, -0.2]], [f], -1.0), [0.7, -0.3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.solve(H, f), [0.7, -0.3], atol=1e-12)   # the H^-1 of (14)


def test_ego_motion_with_noise_within_least_squares_covariance():
    # bound: 4 standard deviations of the LS estimate, sigma^2 (sum H^T H)^-1, per frame and axis
    sc = synthetic_flow_scene(3, flow_noise=DEFAULT_NOISE, n_background=200)
    p, f = _frames_first(sc, sc.labels == 0)
    u = ego_motion(p, f, sc.z_ground)
    H, _ = interaction_matrices(p, sc.z_ground)
    cov = DEFAULT_NOISE ** 2 * np.linalg.inv(np.einsum("nki,nkj->ij", H, H))
    err = np.abs(u - sc.follower_motion)
    assert np.all(err < 4.0 * np.sqrt(np.diag(cov)))
    assert err.max() > 0.0


def test_ego_motion_mask_excludes_moving_points():
    sc = synthetic_flow_scene(4, flow_noise=0.0)
    p, f = sc.pixels, np.swapaxes(sc.flows, 0, 1)
    masked = ego_motion(p, f, sc.z_ground, weights=(sc.labels == 0).astype(float))
    everything = ego_motion(p, f, sc.z_ground)
    np.testing.assert_allclose(masked, sc.follower_motion, atol=1e-9)
    assert np.abs(everything - sc.follower_motion).max() > 1e-3     # robots bias plain LS


@pytest.mark.parametrize("batch", [(), (1,), (2, 3)])
def test_ego_motion_batch_shapes(batch):
    rng = np.random.default_rng(5)
    p = rng.uniform(-0.6, 0.6, batch + (10, 2))
    u_true = rng.normal(size=batch + (2,))
    H, _ = interaction_matrices(p, -1.0)
    f = np.einsum("...nij,...j->...ni", H, u_true)
    u = ego_motion(p, f, -1.0)
    assert u.shape == batch + (2,)
    np.testing.assert_allclose(u, u_true, atol=1e-9)


def test_ego_motion_degenerate_inputs_are_nan_not_errors():
    p = np.array([[0.3, 0.2], [0.0, 0.5], [0.0, -0.4]])
    f = np.full((3, 2), 0.1)
    assert np.isnan(ego_motion(p, f, -1.0, weights=np.zeros(3))).all()          # no points
    assert np.isnan(ego_motion(p[1:2], f[1:2], -1.0)).all()                      # one point on x = 0
    assert np.isfinite(ego_motion(p[1:], f[1:], -1.0)).all()     # two on x = 0 (different y) suffice
    assert np.isfinite(ego_motion(p, f, -1.0, weights=[1, 0, 0])).all()          # one point suffices


# ----------------------------------------------------------------------------- eq. (15)


def test_leader_term_single_point_is_G_d():
    # flow of a leader point = H u_f + G d (eq. 12), with d = (F_lf, omega_l)
    rng = np.random.default_rng(6)
    p = np.array([[0.45, 0.25]])
    u_f, d = np.array([0.5, 0.2]), np.array([0.3, -0.1, 0.15])
    H, G = interaction_matrices(p, -1.0)
    f = H @ u_f + G @ d
    pix, Gd = leader_term(p, f, u_f, -1.0)
    np.testing.assert_allclose(pix, p[0])
    np.testing.assert_allclose(Gd, (G @ d)[0], atol=1e-12)
    # cross-check with the general eq. (2): G d is the flow of the leader's own world motion
    lam = ground_depth(p, -1.0)
    np.testing.assert_allclose(Gd, planar_flow(p, lam, d[2], d[:2])[0], atol=1e-12)
    del rng


def test_leader_term_mean_of_footprint_is_second_order_in_its_size():
    # the mean flow of the footprint vs the exact G d at the mean pixel: halving the footprint
    # (same centre, same random points scaled) must shrink the error about fourfold
    errs = []
    for radius in (0.25, 0.125):
        sc = synthetic_flow_scene(7, flow_noise=0.0, robot_radius=radius)
        robot = sc.labels == 1
        u = sc.follower_motion[0]
        pix, Gd = leader_term(sc.pixels[robot], sc.true_flows[robot, 0], u, sc.z_ground)
        _, G = interaction_matrices(sc.pixels[robot], sc.z_ground)
        theta = np.linalg.lstsq(G.reshape(-1, 3), sc.true_flows[robot, 0].reshape(-1),
                                rcond=None)[0]                  # the rigid motion: flow = G theta
        Hm, Gm = interaction_matrices(pix, sc.z_ground)
        exact = Gm @ theta - Hm @ u
        errs.append(np.linalg.norm(Gd - exact) / np.linalg.norm(exact))
    assert errs[0] < 0.05
    assert 2.5 < errs[0] / errs[1] < 6.0


def test_leader_term_batched_and_masked():
    rng = np.random.default_rng(8)
    p = rng.uniform(0.2, 0.6, (2, 3, 4, 2))
    f = rng.normal(size=(2, 3, 4, 2))
    w = np.ones((2, 3, 4))
    w[1, 2] = 0.0
    pix, Gd = leader_term(p, f, np.zeros((2, 3, 2)), -1.0, weights=w)
    assert pix.shape == Gd.shape == (2, 3, 2)
    np.testing.assert_allclose(Gd[0, 0], f[0, 0].mean(0))      # u_f = 0: G d is the mean flow
    assert np.isnan(Gd[1, 2]).all() and np.isfinite(Gd[:1]).all()


# ----------------------------------------------------------------------------- segmentation


def _errors(method, n_seeds, n_motions=None, **scene):
    out = []
    for seed in range(n_seeds):
        sc = synthetic_flow_scene(100 + seed, **scene)
        lab = segment_motions(sc.W, n_motions, method=method, pixels=sc.pixels,
                              z_ground=sc.z_ground, rng=seed)
        out.append(misclassification_rate(sc.labels, lab))
    return np.array(out)


def test_ego_consensus_misclassifies_under_two_percent():
    # the target: default noise, m = 5, three motions (background + two robots): < 2 % misclassified
    err = _errors("ego_consensus", 10, flow_noise=DEFAULT_NOISE, num_frames=5, n_robots=2)
    assert err.mean() < 0.02


def test_ego_consensus_estimates_number_of_motions():
    for n_robots in (1, 2, 3):
        sc = synthetic_flow_scene(10 + n_robots, n_robots=n_robots, flow_noise=DEFAULT_NOISE)
        lab = segment_motions(sc.W, method="ego_consensus", pixels=sc.pixels, rng=0)
        assert lab.max() + 1 == n_robots + 1
        assert misclassification_rate(sc.labels, lab) < 0.02


def test_ego_consensus_separates_robots_with_identical_motion_by_proximity():
    # a kept formation: every robot at rest relative to the follower (zero flow), far apart
    sc = synthetic_flow_scene(20, n_robots=2, flow_noise=DEFAULT_NOISE)
    flows = sc.flows.copy()
    flows[sc.labels > 0] = DEFAULT_NOISE * np.random.default_rng(0).normal(
        size=flows[sc.labels > 0].shape)
    lab = segment_motions(flow_matrix(flows), method="ego_consensus", pixels=sc.pixels, rng=0)
    assert misclassification_rate(sc.labels, lab) < 0.02


def test_ego_consensus_accepts_per_frame_pixels():
    sc = synthetic_flow_scene(21, flow_noise=DEFAULT_NOISE)
    m = sc.flows.shape[1]
    lab = segment_motions(sc.W, method="ego_consensus",
                          pixels=np.repeat(sc.pixels[:, None], m, axis=1), rng=0)
    assert misclassification_rate(sc.labels, lab) < 0.02


def test_shape_interaction_exact_without_noise_and_good_with_default_noise():
    assert _errors("shape_interaction", 4, n_motions=3, flow_noise=0.0).max() == 0.0
    assert _errors("shape_interaction", 8, flow_noise=DEFAULT_NOISE).mean() < 0.05


def test_paper_criterion_works_for_point_like_groups():
    # easy special case: every row of a group identical (point-like objects), two groups
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=10), rng.normal(size=10)
    W = np.concatenate([np.tile(a, (30, 1)), np.tile(b, (8, 1))])
    W = W + 1e-4 * rng.normal(size=W.shape)
    truth = np.repeat([0, 1], [30, 8])
    assert misclassification_rate(truth, segment_motions(W, 2, method="paper", rng=0)) == 0.0
    assert misclassification_rate(truth, segment_motions(W, method="paper", rng=0)) == 0.0


def test_paper_criterion_fails_on_realistic_scene_as_notes_say():
    # docs/paper.md, errata (the leading-singular-vector criterion): u_1 varies within the
    # background, so the criterion splits the floor
    err = _errors("paper", 6, n_motions=3, flow_noise=0.0)
    assert err.mean() > 0.2
    sc = synthetic_flow_scene(0, flow_noise=0.0)
    u1 = np.linalg.svd(sc.W, full_matrices=False)[0][:, 0]
    spread_bg = np.ptp(u1[sc.labels == 0])
    assert spread_bg > 0.5 * np.ptp(u1)          # not "the same value" on the background


@pytest.mark.parametrize("method", SEGMENTATION_METHODS)
def test_segmentation_too_few_points(method):
    for n in (0, 1, 2, 3):
        W = np.random.default_rng(n).normal(size=(n, 10))
        lab = segment_motions(W, method=method, pixels=np.full((n, 2), 0.5), rng=0)
        assert lab.shape == (n,) and lab.dtype.kind == "i"
        assert (lab >= 0).all() and (lab < max(n, 1)).all()


@pytest.mark.parametrize("method", ["shape_interaction", "ego_consensus"])
def test_segmentation_all_static_is_one_motion(method):
    for seed in range(3):
        sc = synthetic_flow_scene(30 + seed, n_robots=0, flow_noise=DEFAULT_NOISE)
        lab = segment_motions(sc.W, method=method, pixels=sc.pixels, rng=seed)
        assert (lab == 0).mean() > 0.95


def test_ego_consensus_all_static_noise_free_is_exactly_one_motion():
    sc = synthetic_flow_scene(33, n_robots=0, flow_noise=0.0)
    lab = segment_motions(sc.W, method="ego_consensus", pixels=sc.pixels, rng=0)
    assert (lab == 0).all()


def test_segmentation_every_point_on_one_robot_is_one_motion():
    for seed in range(3):
        sc = synthetic_flow_scene(40 + seed, n_background=0, n_robots=1, points_per_robot=30,
                                  flow_noise=DEFAULT_NOISE)
        lab = segment_motions(sc.W, method="ego_consensus", pixels=sc.pixels, rng=seed)
        assert (lab == 0).all()


def test_shape_interaction_may_split_a_lone_robot():
    # documented limitation: one small robot's rows span a thin (rank 2-3) subspace whose rows
    # are not spread evenly, so Q's affinity can look like two blocks (seed 41: r = 2, split)
    fractions = []
    for seed in range(40, 43):
        sc = synthetic_flow_scene(seed, n_background=0, n_robots=1, points_per_robot=30,
                                  flow_noise=DEFAULT_NOISE)
        lab = segment_motions(sc.W, method="shape_interaction", rng=0)
        fractions.append((lab == 0).mean())
    assert min(fractions) >= 0.5 and max(fractions) == 1.0 and min(fractions) < 1.0


def test_segmentation_zero_flow_is_one_motion():
    lab = segment_motions(np.zeros((20, 10)), method="shape_interaction")
    assert (lab == 0).all()


def test_background_is_largest_group():
    sc = synthetic_flow_scene(50, flow_noise=DEFAULT_NOISE)
    for method in SEGMENTATION_METHODS:
        lab = segment_motions(sc.W, 3, method=method, pixels=sc.pixels, rng=0)
        counts = np.bincount(lab)
        assert counts[0] == counts.max()


def test_segmentation_argument_errors():
    W = np.zeros((5, 4))
    with pytest.raises(ValueError, match="unknown method"):
        segment_motions(W, method="magic")
    with pytest.raises(ValueError, match="pixels"):
        segment_motions(W + 1, method="ego_consensus")
    with pytest.raises(ValueError, match="2m"):
        segment_motions(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="n_motions"):
        segment_motions(W, 0)
    with pytest.raises(ValueError, match="finite"):
        segment_motions(np.full((5, 4), np.nan))
    with pytest.raises(TypeError):
        segment_motions(W, bogus=1)


def test_segmentation_reproducible_with_seed():
    sc = synthetic_flow_scene(60, flow_noise=DEFAULT_NOISE)
    for method in SEGMENTATION_METHODS:
        a = segment_motions(sc.W, method=method, pixels=sc.pixels, rng=7)
        b = segment_motions(sc.W, method=method, pixels=sc.pixels, rng=7)
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- metric


def test_misclassification_is_permutation_invariant():
    t = np.array([0, 0, 0, 1, 1, 2, 2, 2])
    assert misclassification_rate(t, np.array([2, 2, 2, 0, 0, 1, 1, 1])) == 0.0
    assert misclassification_rate(t, np.zeros(8, int)) == pytest.approx(5 / 8)
    assert misclassification_rate(t, np.arange(8)) == pytest.approx(5 / 8)   # extra groups cost
    rng = np.random.default_rng(0)
    for _ in range(20):                                                      # brute-force cross-check
        a, b = rng.integers(0, 3, 12), rng.integers(0, 4, 12)
        from itertools import permutations
        best = max(sum(int(np.sum((a == i) & (b == perm[i]))) for i in range(3))
                   for perm in permutations(range(4), 3))
        assert misclassification_rate(a, b) == pytest.approx(1 - best / 12)

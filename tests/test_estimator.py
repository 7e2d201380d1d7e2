"""The learned estimator of the followed robot (omniform_env/rl/estimator.py) and its memory kind."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from omniform_env.env.batch import FormationBatch  # noqa: E402
from omniform_env.env.layouts import HEADER_SIZE, SUMMARY_FIELDS  # noqa: E402
from omniform_env.env.modes import OracleObservation  # noqa: E402
from omniform_env.rl.config import ConfigError, load_train_config  # noqa: E402
from omniform_env.rl.estimator import (  # noqa: E402  # noqa: E402
    PointMembershipEstimator,
    _labels,
    evaluate_estimator,
    load_estimator,
    save_estimator,
    train_estimator,
)
from omniform_env.rl.memory import EstimatorMemory, check_memory_config, memory_space  # noqa: E402

POINT = 13          # pixel, 5 flows, valid


def _features(seed=0, worlds=2, steps=5):
    batch = FormationBatch("random_leader", worlds, "features")
    obs = [batch.reset(seed=seed)]
    for _ in range(steps):
        obs.append(batch.step(np.zeros((worlds, batch.num_followers, 2)))[0])
    return batch, [o.reshape(-1, o.shape[-1]) for o in obs]


def _estimator(seed=0):
    torch.manual_seed(seed)
    return PointMembershipEstimator(0.1, -1.0)


def _permute(obs, perm):
    pts = obs[:, HEADER_SIZE:].reshape(len(obs), -1, POINT)
    return np.concatenate([obs[:, :HEADER_SIZE], pts[:, perm].reshape(len(obs), -1)], axis=1)


def test_the_estimate_is_invariant_to_the_rows_order_and_ignores_padding():
    _, seq = _features()
    a, b = _estimator(), _estimator()
    K = (seq[0].shape[1] - HEADER_SIZE) // POINT
    perm = np.random.default_rng(0).permutation(K)          # the same slots, renamed, all along the sequence
    for o in seq:
        out_a = a.step(o)
        out_b = b.step(_permute(o, perm))
        np.testing.assert_allclose(out_a, out_b, atol=1e-6)
    # padding rows (valid 0) do not count, whatever they hold
    o = seq[-1].copy()
    pts = o[:, HEADER_SIZE:].reshape(len(o), -1, POINT)
    pad = pts[..., -1] < 0.5
    assert pad.any()
    noisy = pts.copy()
    noisy[pad, :-1] = 7.0
    c, d = _estimator(), _estimator()
    for prev in seq[:-1]:
        c.step(prev), d.step(prev)
    np.testing.assert_allclose(c.step(o), d.step(np.concatenate([o[:, :HEADER_SIZE], noisy.reshape(len(o), -1)], 1)),
                               atol=1e-6)


def test_memberships_are_kept_only_while_a_row_holds_its_track():
    _, seq = _features(steps=2)
    est = _estimator()
    est.step(seq[0])
    est.step(seq[1])
    mem = est._memory
    pts = seq[1][:, HEADER_SIZE:].reshape(len(seq[1]), -1, POINT)
    np.testing.assert_array_equal(mem["was_valid"].numpy(), pts[..., -1] > 0.5)
    assert (mem["member"].numpy()[pts[..., -1] < 0.5] == 0).all()        # a row without a track remembers nothing
    # a row that loses its track starts again: its age is 0 when it is valid next
    o = seq[2].copy()
    p = o[:, HEADER_SIZE:].reshape(len(o), -1, POINT)
    row = int(np.flatnonzero((pts[0, :, -1] > 0.5) & (p[0, :, -1] > 0.5))[0])
    assert float(mem["age"][0, row]) >= 0
    est2 = _estimator()
    est2.step(seq[0]), est2.step(seq[1])
    est2._memory["was_valid"][0, row] = False             # as if the row had been zeroed in between
    est.step(o), est2.step(o)
    assert float(est._memory["age"][0, row]) > 0 and float(est2._memory["age"][0, row]) == 0


def test_rows_not_stepped_keep_their_memory_and_output_and_reset_forgets():
    _, seq = _features(steps=3)
    est, alone = _estimator(), _estimator()
    first = est.step(seq[0])
    alone.step(seq[0][:1])
    out = est.step(seq[1], rows=np.array([True, False, False, False]))
    np.testing.assert_array_equal(out[1:], first[1:])
    np.testing.assert_allclose(out[:1], alone.step(seq[1][:1]), atol=1e-6)
    est.reset()
    again = est.step(seq[0])
    np.testing.assert_allclose(again, first, atol=1e-6)
    with pytest.raises(ValueError, match="call reset"):
        est.step(seq[1][:2])
    with pytest.raises(ValueError, match="features observations"):
        est.step(np.zeros((2, 15), np.float32))


def test_the_output_is_the_summary_layout_started_from_the_cue():
    _, seq = _features(steps=1)
    est = _estimator()
    out = est.step(seq[0])
    header = seq[0][:, :HEADER_SIZE]
    np.testing.assert_array_equal(out[:, SUMMARY_FIELDS["desired"]], header[:, 0:2])
    np.testing.assert_array_equal(out[:, SUMMARY_FIELDS["last_command"]], header[:, 2:4])
    np.testing.assert_array_equal(out[:, SUMMARY_FIELDS["own_motion"]], header[:, 2:4])
    np.testing.assert_allclose(out[:, SUMMARY_FIELDS["error"]],
                               out[:, SUMMARY_FIELDS["pixel"]] - out[:, SUMMARY_FIELDS["desired"]], atol=1e-6)
    # an untrained network still starts from the cue: the prediction is the cue when nothing is measured
    valid = out[:, SUMMARY_FIELDS["valid"].start] > 0.5
    np.testing.assert_allclose(out[~valid][:, SUMMARY_FIELDS["pixel"]], header[~valid][:, 4:6], atol=1e-6)


def test_the_labels_are_the_followed_robots_points():
    batch, seq = _features(steps=3)
    labels = _labels(batch)
    o = seq[-1]
    pts = o[:, HEADER_SIZE:].reshape(len(o), -1, POINT)
    valid = pts[..., -1] > 0.5
    truth = OracleObservation(batch.world).observe().reshape(len(o), -1)[:, SUMMARY_FIELDS["pixel"]]
    dist = np.linalg.norm(pts[..., :2] - truth[:, None, :], axis=-1)
    assert (labels & valid).sum() >= 8
    assert dist[labels & valid].max() < 0.08                  # on the followed robot's footprint
    assert np.median(dist[~labels & valid]) > 0.2             # the floor lies all around


@pytest.mark.slow
def test_save_load_round_trip_and_a_short_training_run(tmp_path):
    est, record = train_estimator({"num_worlds": 1, "rollouts": 2, "teacher_rollouts": 1}, out=tmp_path / "est",
                                  log=None)
    assert len(record["losses"]) == 2 and np.isfinite(record["losses"]).all()
    meta = json.loads((tmp_path / "est" / "estimator.json").read_text())
    assert meta["training"]["rollouts"] == 2 and meta["dt"] == 0.1
    loaded = load_estimator(tmp_path / "est")
    est.reset()
    _, seq = _features(steps=4)
    for o in seq:
        np.testing.assert_array_equal(est.step(o), loaded.step(o))
    report = evaluate_estimator(loaded, seeds=range(1000, 1001), transient=35.0)
    assert set(report) == {"estimator", "pipeline"}
    assert report["pipeline"]["pixel_error_mean"] < 0.05
    with pytest.raises(FileNotFoundError, match="memory.path"):
        load_estimator(tmp_path / "nothing")


def test_estimator_memory_settings_and_errors(tmp_path):
    folder = save_estimator(_estimator(), tmp_path / "e")
    block = check_memory_config({"kind": "estimator", "path": str(folder)})
    assert block == {"kind": "estimator", "frames": 4, "path": str(folder)}
    assert check_memory_config({"kind": "filter"}) == {"kind": "filter", "frames": 4}   # no path added
    for bad, message in [({"kind": "estimator"}, "memory.path"), ({"kind": "filter", "path": "x"}, "memory.path")]:
        with pytest.raises(ValueError, match=message):
            check_memory_config(bad)
    batch = FormationBatch("random_leader", 1, "features")
    space = batch.obs_model.space()
    assert memory_space(block, space).shape == (15,)
    mem = EstimatorMemory(str(folder), batch, space)
    assert mem.step(batch.reset(seed=0).reshape(2, -1)).shape == (2, 15)
    with pytest.raises(ValueError, match="features observations"):
        EstimatorMemory(str(folder), batch, memory_space(block, space))
    with pytest.raises(ConfigError, match="memory.kind estimator reads features"):
        load_train_config(overrides={"memory": block, "obs_mode": "segmented"})
    with pytest.raises(ConfigError, match="memory.path"):
        load_train_config(overrides={"memory": {"kind": "estimator", "path": str(tmp_path / "no")},
                                     "obs_mode": "features"})


def test_the_shipped_estimator_is_its_recipes_and_reads_a_features_episode():
    from pathlib import Path

    from omniform_env.cli.estimator import load_estimator_recipe
    from omniform_env.rl.estimator import ESTIMATOR_DEFAULTS, ESTIMATOR_TRAINING_DEFAULTS

    folder = Path(__file__).resolve().parents[1] / "baselines" / "pretrained" / "estimator_random_leader_features"
    meta = json.loads((folder / "estimator.json").read_text())
    recipe = load_estimator_recipe("random_leader_features")
    assert meta["training"] == dict(ESTIMATOR_TRAINING_DEFAULTS, **recipe["training"])
    assert meta["settings"] == dict(ESTIMATOR_DEFAULTS, **recipe["network"])
    report = meta["report"]["evaluation"]
    assert report["estimator"]["pixel_error_mean"] < report["pipeline"]["pixel_error_mean"]
    est = load_estimator(folder)
    batch, seq = _features(seed=100, steps=30)
    out = [est.step(o) for o in seq]
    truth = OracleObservation(batch.world).observe().reshape(len(seq[0]), -1)
    err = np.linalg.norm(out[-1][:, SUMMARY_FIELDS["pixel"]] - truth[:, SUMMARY_FIELDS["pixel"]], axis=-1)
    assert (out[-1][:, SUMMARY_FIELDS["valid"].start] == 1).all() and err.max() < 0.02
    with pytest.raises(ValueError, match="unknown estimator recipe"):
        load_estimator_recipe("nope")

"""The compiled perception pipeline (the default backend's) against the NumPy reference.

Same algorithm and random pairs; only the order of sums differs, so the estimates
must agree to rounding wherever the two take the same inlier decisions, and those
decisions must agree on nearly every camera-step.
"""

import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from vision_fixtures import reference_image_errors  # noqa: E402

from omniform_env import make  # noqa: E402
from omniform_env.env import FormationBatch  # noqa: E402
from omniform_env.extras import MissingExtra  # noqa: E402
from omniform_env.perception import estimators, tracker  # noqa: E402
from omniform_env.perception.tracker import WARM_HYPOTHESES, VisionPipeline  # noqa: E402
from omniform_env.vision import SensorConfig  # noqa: E402

KEYS = ("pixel", "flow", "own_motion", "leader_term")
PIXEL_NOISE = 0.1 * 2.0 / 512          # the default sensor's tracking noise, image units (0.1 px)


def _record(scenario, num_worlds, steps, seed, actions):
    """Every ``seed_rows`` and ``update`` call of a segmented batch's pipeline, in order, with partial resets."""
    b = FormationBatch(scenario, num_worlds, "segmented")
    pipe, calls = b.obs_model.pipeline, []
    update, seed_rows = pipe.update, pipe.seed_rows

    def rec_update(*args, rows=None):
        calls.append(("update", tuple(np.array(a) for a in args) + ((None if rows is None else np.array(rows)),)))
        return update(*args, rows=rows)

    def rec_seed(rows, keys):
        calls.append(("seed", (np.array(rows), np.array(keys))))
        return seed_rows(rows, keys)

    pipe.update, pipe.seed_rows = rec_update, rec_seed
    rng = np.random.default_rng(seed)
    b.reset(seed=seed)
    for t in range(steps):
        b.step(actions(rng, t, (num_worlds, b.num_followers, 2)))
        if t % 23 == 11:                                       # a partial reset: cues and cold starts
            mask = np.zeros(num_worlds, bool)
            mask[t % num_worlds] = True
            b.reset(mask=mask)
    return calls, b.scenario, num_worlds * b.num_followers


def _replay(calls, sc, cameras, **options):
    pipe = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict(sc.sensor), batch=cameras, **options)
    out = []
    for kind, args in calls:
        if kind == "seed":
            pipe.seed_rows(*args)
        else:
            out.append(pipe.update(*args[:-1], rows=args[-1]))
    return out, pipe


def _driving(rng, t, shape):
    a = np.zeros(shape)
    a[..., 0], a[..., 1] = 0.3, 0.1 * np.sin(0.2 * t)
    return a


def _random(rng, t, shape):
    return rng.uniform(-0.4, 0.4, shape)


@pytest.fixture(scope="module", params=[("v_formation", 2, _driving), ("random_leader", 4, _random)],
                ids=["v_formation", "random_leader"])
def stream(request):
    scenario, worlds, actions = request.param
    return _record(scenario, worlds, 90, 7, actions)


def _compare(a_steps, b_steps):
    """Share of camera-steps whose valid flags agree, and the estimates' differences where they do."""
    agree, diffs = [], []
    for a, b in zip(a_steps, b_steps):
        same = a["valid"] == b["valid"]
        agree.append(same)
        diffs.append(np.max([np.abs(a[k] - b[k]).max(-1) for k in KEYS], 0)[same])
    return np.concatenate(agree).mean(), np.concatenate(diffs)


@pytest.mark.parametrize("options", [{}, {"warm_hypotheses": None}, {"dtype": np.float64}],
                         ids=["default", "cold_every_step", "float64"])
def test_compiled_pipeline_matches_numpy_to_rounding(stream, options):
    calls, sc, cameras = stream
    (ref, ref_pipe), (fast, fast_pipe) = _replay(calls, sc, cameras, compiled=False, **options), \
        _replay(calls, sc, cameras, compiled=True, **options)
    agree, diff = _compare(ref, fast)
    assert agree >= 0.995
    assert np.quantile(diff, 0.99) < 1e-12                        # the same decisions: rounding only
    assert diff.max() < 0.1 * PIXEL_NOISE
    assert ref_pipe.counts == fast_pipe.counts                    # warm, cold and refitted starts alike
    assert np.mean([r["valid"].mean() for r in ref]) > 0.8        # the comparison saw the robot found


def test_cheaper_consensus_settings_keep_the_twins_alike(stream, monkeypatch):
    """Hypotheses scored on 64 points, one refit: the compiled pipeline and the NumPy one agree as at the defaults,
    and their estimates are not the defaults' (both read the setting)."""
    calls, sc, cameras = stream
    default, _ = _replay(calls, sc, cameras, compiled=True)
    monkeypatch.setattr(tracker, "SCORE_POINTS", 64)
    monkeypatch.setattr(estimators, "N_REFITS", 1)
    (ref, ref_pipe), (fast, fast_pipe) = _replay(calls, sc, cameras, compiled=False), \
        _replay(calls, sc, cameras, compiled=True)
    assert ref_pipe.constants.score_points == fast_pipe.constants.score_points == 64
    agree, diff = _compare(ref, fast)
    assert agree >= 0.995
    assert np.quantile(diff, 0.99) < 1e-12
    assert diff.max() < 0.1 * PIXEL_NOISE
    assert ref_pipe.counts == fast_pipe.counts
    _, changed = _compare(default, fast)
    assert changed.max() > 1e-9


def test_compiled_pipeline_without_keys_draws_from_the_same_generator(stream):
    calls, sc, cameras = stream
    calls = [c for c in calls if c[0] == "update"]                # never seeded: pairs from rng
    (ref, _), (fast, _) = _replay(calls, sc, cameras, rng=3, compiled=False), \
        _replay(calls, sc, cameras, rng=3, compiled=True)
    agree, diff = _compare(ref, fast)
    assert agree >= 0.995 and np.quantile(diff, 0.99) < 1e-12


def test_keyed_draws_are_the_numpy_draws():
    from omniform_env.perception import compiled

    cfg = SensorConfig.from_dict({})
    ref = VisionPipeline(-1.0, 0.1, cfg, batch=5, compiled=False)
    keys = np.random.default_rng(1).integers(0, 2 ** 63, 5, dtype=np.uint64)
    ref.seed_rows(np.arange(5), keys)
    ref._draws(5)                                                  # a later update's draws, too
    want = ref._draws(5)
    count = np.ones(5, dtype=np.uint64)
    got = np.full_like(want, np.nan)
    compiled.keyed_draws(keys, count, got)                         # what the compiled update draws first
    np.testing.assert_array_equal(want, got)
    assert want.shape == (5, WARM_HYPOTHESES + cfg.n_hypotheses, 2) and np.all(count == 2)


def test_a_compiled_update_draws_as_the_numpy_one_and_counts_them(monkeypatch):
    from omniform_env.backend import BACKEND_VARIABLE

    monkeypatch.setenv(BACKEND_VARIABLE, "numba")                        # the compiled pipeline, whatever CI's run
    b = FormationBatch("v_formation", 2, "segmented")
    b.reset(seed=3)
    for _ in range(3):
        b.step(np.zeros((2, b.num_followers, 2)))
    pipe = b.obs_model.pipeline
    assert pipe.compiled and np.all(pipe.draw_count == 4)             # the reset's update and three steps'
    ref = VisionPipeline(-1.0, 0.1, SensorConfig.from_dict({}), batch=pipe.batch, compiled=False)
    ref.seed_rows(np.arange(pipe.batch), pipe.keys)
    ref.draw_count[:] = 3
    np.testing.assert_array_equal(ref._draws(pipe.batch), pipe._draw_work)   # the kernel's draws of the last one


def test_segmented_env_with_compiled_pipeline_observes_what_numpy_does():
    obs = []
    for flag in (0, 1):
        b = FormationBatch("random_leader", 3, "segmented", sensor={"compiled_pipeline": flag})
        o = b.reset(seed=4)
        rng, run = np.random.default_rng(0), [o]
        for _ in range(60):
            run.append(b.step(rng.uniform(-0.3, 0.3, (3, b.num_followers, 2)))[0])
        obs.append(np.array(run))
    assert np.abs(obs[0] - obs[1]).max() < 1e-6                  # float32 observations: the same numbers


def test_reference_policy_closes_the_loop_on_the_compiled_pipeline():
    errors = {flag: reference_image_errors(make("random_leader", obs_mode="segmented",
                                                sensor={"compiled_pipeline": flag}), 3, 150) for flag in (0, 1)}
    assert np.mean(errors[1][80:]) < 0.01
    np.testing.assert_allclose(errors[1], errors[0], rtol=0, atol=1e-6)


def test_compiled_pipeline_key_is_validated_and_needs_the_fast_extra(monkeypatch):
    with pytest.raises(ValueError, match=r"sensor.compiled_pipeline must be 0 or 1 \(or true or false\), got 2"):
        SensorConfig.from_dict({"compiled_pipeline": 2})
    monkeypatch.setitem(sys.modules, "numba", None)               # import numba fails
    with pytest.raises(MissingExtra, match=r"omniform_env\[fast\]"):
        VisionPipeline(-1.0, 0.1, SensorConfig.from_dict({}), compiled=True)

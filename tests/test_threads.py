"""Blocks of worlds on several threads (OMNIFORM_ENV_THREADS): the same observations bit for bit."""

import copy

import numpy as np
import pytest

from omniform_env.backend import BACKEND_VARIABLE
from omniform_env.env.batch import FormationBatch
from omniform_env.extras import THREADS_VARIABLE, resolve_threads, row_blocks, run_in_threads
from omniform_env.sim.scenario import load_scenario

pytest.importorskip("numba")


def _rollout(monkeypatch, threads, mode, sensor=None, W=20, steps=30, backend="numba"):
    monkeypatch.setenv(THREADS_VARIABLE, str(threads))
    monkeypatch.setenv(BACKEND_VARIABLE, backend)
    data = copy.deepcopy(load_scenario("random_leader").raw)
    data["termination"] = {"lost": False, "collision": False}
    data["sensor"] = {**data.get("sensor", {}), **(sensor or {})}
    batch = FormationBatch(data, W, mode)
    tracker = batch.obs_model.tracker
    assert tracker.threads == (threads if backend == "numba" else 1)                  # NumPy: one thread
    blocks = len(list(tracker._chunks(np.arange(W), tracker.threads)))
    assert blocks == (1 if tracker.threads == 1 else min(threads, 3))                 # really cut: 10 + 10, 8 + 8 + 4
    rng = np.random.default_rng(5)
    out = [batch.reset(seed=3)]
    for t in range(steps):
        out.append(batch.step(rng.uniform(-1.0, 1.0, (W, batch.num_followers, 2)))[0])
        if t % 12 == 11:                                           # partial resets: blocks of unequal work
            out.append(batch.reset(mask=rng.random(W) < 0.5))
    extra = getattr(batch.obs_model, "pipeline", None)
    return np.array(out), (dict(extra.counts) if extra is not None else None)


@pytest.mark.parametrize("mode, sensor", [("features", None), ("segmented", {"compiled_pipeline": 1}),
                                          ("features", {"dropout": 0.1, "outlier_fraction": 0.1})])
def test_threads_give_the_same_observations(monkeypatch, mode, sensor):
    one, counts_one = _rollout(monkeypatch, 1, mode, sensor)
    for threads in (2, 3):                                         # 20 worlds, 40 cameras: blocks of unequal sizes
        many, counts_many = _rollout(monkeypatch, threads, mode, sensor)
        np.testing.assert_array_equal(one, many)
        assert counts_one == counts_many                           # the consensus paths, summed over blocks
    assert np.count_nonzero(one) > one.size // 10                  # observations with content, not padding
    if mode == "features":                                         # and the NumPy reference's, bit for bit
        np.testing.assert_array_equal(one, _rollout(monkeypatch, 1, mode, sensor, backend="numpy")[0])


def test_resolve_threads_names_the_bad_value(monkeypatch):
    monkeypatch.delenv(THREADS_VARIABLE, raising=False)
    assert resolve_threads() == 1
    assert resolve_threads("auto") >= 1
    monkeypatch.setenv(THREADS_VARIABLE, "4")
    assert resolve_threads() == 4
    for bad in (0, -2, 1.5, "two", True):
        with pytest.raises(ValueError, match="threads must be an integer"):
            resolve_threads(bad)
    monkeypatch.setenv(THREADS_VARIABLE, "0")
    with pytest.raises(ValueError, match=THREADS_VARIABLE):
        resolve_threads()


def test_run_in_threads_keeps_the_blocks_order():
    assert run_in_threads(lambda b: b * b, range(7), 3) == [b * b for b in range(7)]
    assert run_in_threads(lambda b: -b, [4], 2) == [-4]
    a, b = np.arange(40), np.arange(80).reshape(40, 2)
    blocks = row_blocks((a, b), 3, 10)                               # 14 + 14 + 12 rows, views
    assert [len(x) for x, _ in blocks] == [14, 14, 12] and np.shares_memory(blocks[1][1], b)
    assert np.array_equal(np.concatenate([y for _, y in blocks]), b)
    assert [len(x) for x, _ in row_blocks((a, b), 3, 16)] == [16, 16, 8]        # 14 < 16: blocks of 16
    arrays = (a, b)
    assert len(row_blocks(arrays, 3, 40)) == 1 and row_blocks(arrays, 3, 40)[0] is arrays   # one block: themselves


_FORK_CHECK = """
import multiprocessing, sys
from omniform_env.extras import run_in_threads

def in_child():
    return run_in_threads(lambda b: 2 * b, range(4), 2)

if __name__ == "__main__":
    assert run_in_threads(lambda b: b + 1, range(4), 2) == [1, 2, 3, 4]      # the parent's pool exists now
    with multiprocessing.get_context("fork").Pool(1) as pool:
        print(pool.apply_async(in_child).get(timeout=30))                 # a stale pool would hang, then time out
"""


def test_a_forked_worker_gets_its_own_pool(tmp_path):
    """In a fresh interpreter: forking the test process itself, with whatever threads other tests left
    running (torch's, tqdm's), can deadlock the child on a lock one of them held, which says nothing
    of the pool."""
    import multiprocessing
    import subprocess
    import sys

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    script = tmp_path / "fork_check.py"
    script.write_text(_FORK_CHECK)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[0, 2, 4, 6]"

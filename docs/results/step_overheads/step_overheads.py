"""The single env's step and its overheads, measured in one process (how the speed page's figures were taken).

``python step_overheads.py single``: the fastest of 40 runs of 50 steps of the single ``random_leader``
``segmented`` env (run it under ``PYTHONPATH`` of each code version, alternated). ``python step_overheads.py
calls``: a numba call's cost by its arguments, and ``ndarray.any()`` against ``np.count_nonzero``.
``python step_overheads.py world``: the world's step on the compiled kernels as it was before (the substep
kernels and NumPy's cosines and sines), as ``step``, and ``advance`` against ``step`` then
``update_terminations``, alternated in one process (min and median of 40-60 blocks of 500 calls).
"""
import sys
import time
import timeit

import numpy as np

from omniform_env import FormationEnv
from omniform_env.cli.benchmark import Budget, benchmark_scenario


def _env():
    env = FormationEnv(benchmark_scenario("random_leader", Budget(episode_steps=100)), obs_mode="segmented")
    env.reset(seed=0)
    return env


def single():
    env = _env()
    acts = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
    for _ in range(50):
        env.step(acts)

    def run(n=50):
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(n):
            env.step(acts)
        return (time.perf_counter() - t) / n

    best = min(run() for _ in range(40))
    print(f"single env segmented: {best * 1e6:.1f} us/step (fastest of 40 runs of 50 steps)")


def calls():
    import numba

    @numba.njit
    def one(a):
        return 0

    @numba.njit
    def many(*args):
        return 0

    arrays = [np.zeros(3)] * 21
    numbers = [0.5] * 22
    a = np.zeros(3)
    one(a)
    many(*arrays, *numbers)
    t1 = min(timeit.repeat(lambda: one(a), number=20000, repeat=5)) / 20000
    t43 = min(timeit.repeat(lambda: many(*arrays, *numbers), number=20000, repeat=5)) / 20000
    print(f"numba call, 1 array: {t1 * 1e6:.2f} us; 21 arrays and 22 numbers: {t43 * 1e6:.2f} us")
    flags = np.zeros((1, 2), bool)
    t_any = min(timeit.repeat(lambda: flags.any(), number=20000, repeat=5)) / 20000
    t_count = min(timeit.repeat(lambda: np.count_nonzero(flags), number=20000, repeat=5)) / 20000
    print(f"(1, 2) flags: .any() {t_any * 1e6:.2f} us, np.count_nonzero {t_count * 1e6:.2f} us")


def world():
    import omniform_env.sim.kernels as kn

    w = _env().batch.world
    cmd = np.zeros((1, w.num_followers, 2))

    def before():                               # the compiled step before its one kernel
        sc = w.scenario
        h = sc.dt / sc.substeps
        for k in range(sc.substeps):
            kn.robot_inputs(w.seg_start, w.seg_input, w.time + k * h if k else w.time, w._segments(), cmd, w.alive,
                            h, w.inputs, w._wh)
            cos_t, sin_t = w.pose_trig()
            poses = w.poses.copy()
            kn.advance_poses(poses, w.inputs, h, np.sin(w._wh), np.cos(w._wh), cos_t, sin_t)
            w.poses = poses
        w.time = np.empty(w.num_worlds)
        kn.count_steps(w.step_count, sc.dt, w.time)
        w._refresh()

    def two():
        w.step(cmd)
        return w.update_terminations()

    for label, pair in (("step", (("before", before), ("step", lambda: w.step(cmd)))),
                        ("advance", (("step + update_terminations", two), ("advance", lambda: w.advance(cmd))))):
        res = {name: [] for name, _ in pair}
        for _ in range(50):
            for name, f in pair:
                w.step_count[:] = 0
                w.time[:] = 0
                t0 = time.perf_counter()
                for _ in range(500):
                    f()
                res[name].append((time.perf_counter() - t0) / 500 * 1e6)
        print(label + ": " + "; ".join(f"{k} min {min(v):.2f} median {np.median(v):.2f} us" for k, v in res.items()))


if __name__ == "__main__":
    {"single": single, "calls": calls, "world": world}[sys.argv[1]]()

"""Optional dependencies: import one where it is used, or say which extra installs it."""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
from concurrent.futures import ThreadPoolExecutor
from types import ModuleType

__all__ = ["MissingExtra", "require", "THREADS_VARIABLE", "resolve_threads", "run_in_threads", "row_blocks",
           "kernel_module", "one_torch_thread"]

THREADS_VARIABLE = "OMNIFORM_ENV_THREADS"


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtra` naming the extra to install (``pip install
    'omniform_env[extra]'``)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{module} is needed here: pip install 'omniform_env[{extra}]'") from exc


@functools.cache
def kernel_module(name: str) -> ModuleType:
    """The compiled kernels' module ``name`` (it imports numba), imported on first use, then looked up.

    Objects call this rather than keep the module as an attribute: a module does not pickle,
    and environments must (``copy.deepcopy``, worker processes).
    """
    return importlib.import_module(name)


MAX_THREADS = 1024
"""The most threads the compiled kernels may be asked for: far beyond any machine this runs on, so a larger
count is a mistake (a thread pool that size would cost memory and gain nothing)."""


def resolve_threads(threads: int | str | None = None) -> int:
    """How many threads the compiled kernels of a large batch run on (None: ``$OMNIFORM_ENV_THREADS``, else 1).

    An integer from 1 to :data:`MAX_THREADS`, or ``"auto"`` for every CPU of the machine. More than one thread splits
    the batch into blocks of worlds (or cameras) that the kernels, which release the GIL,
    work on at once; each block writes only its own rows, so the results are the same bit for
    bit whatever the count. The default is one thread: a process among several (a
    ``SubprocVecEnv``, RLlib's workers) should not take every core.
    """
    source = "threads"
    if threads is None:
        threads, source = os.environ.get(THREADS_VARIABLE, "1"), THREADS_VARIABLE
    if threads == "auto":
        return max(1, os.cpu_count() or 1)
    try:
        n = int(threads)
        ok = 1 <= n <= MAX_THREADS and float(threads) == n and not isinstance(threads, bool)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{source} must be an integer from 1 to {MAX_THREADS} or 'auto', got {threads!r}")
    return n


_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}


def run_in_threads(fn, blocks, threads: int) -> list:
    """``[fn(b) for b in blocks]``, on ``threads`` threads when there are that many (one pool per count, kept).

    Pools are kept per process: a forked worker (``SubprocVecEnv``) starts its own rather
    than wait on threads that exist only in its parent.
    """
    blocks = list(blocks)
    if threads <= 1 or len(blocks) <= 1:
        return [fn(b) for b in blocks]
    key = (os.getpid(), threads)
    pool = _POOLS.get(key)
    if pool is None:
        pool = _POOLS[key] = ThreadPoolExecutor(threads, thread_name_prefix="omniform_env")
    return list(pool.map(fn, blocks))


def row_blocks(arrays, threads: int, min_rows: int) -> list:
    """``arrays`` (sharing a first axis) cut into one block per thread, lists of views.

    Blocks hold at least ``min_rows`` rows (the last may hold fewer), so there may be fewer
    blocks than threads; a single block is ``arrays`` itself.
    """
    rows = len(arrays[0])
    n = max(min_rows, -(-rows // threads))
    return [arrays] if n >= rows else [[a[lo:lo + n] for a in arrays] for lo in range(0, rows, n)]


@contextlib.contextmanager
def one_torch_thread():
    """Run a small network's forward pass on one torch thread, then restore the count.

    A 2 x 64 MLP gains nothing from more threads, and on a busy machine they contend: a call
    took 9 ms on 2 busy cores against 0.6 ms on one.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)

"""The one seam between the compiled kernels (numba, the default) and the NumPy reference.

A :class:`Backend` is chosen once, by :func:`get_backend` (an explicit name, else
``$OMNIFORM_ENV_BACKEND``, else ``"auto"``), and handed to the code that needs it: a
:class:`~omniform_env.sim.world.FormationWorld` holds one, and its sensor, observation
mode and perception pipeline take the world's. Both backends answer the same questions
(:attr:`Backend.compiled`, :meth:`Backend.kernels`); no other module reads the
environment variable or compares a backend's name.

What the compiled path computes, and how it agrees with the NumPy reference:

- the simulator, the sensor, the environment's bookkeeping and the flow moments
  (:data:`KERNEL_MODULES` but the last): the same numbers bit for bit;
- the perception pipeline (``omniform_env.perception.compiled``, the segmented and
  features modes): the same algorithm and random pairs, its sums added in a loop's
  order rather than NumPy's pairwise and BLAS order, so the estimates agree to rounding
  (about 1e-12), not bit for bit (``tests/test_compiled_pipeline.py`` bounds it).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from types import ModuleType

from .extras import MissingExtra, require

__all__ = ["Backend", "NUMPY", "NUMBA", "BACKENDS", "BACKEND_VARIABLE", "KERNEL_MODULES", "get_backend",
           "resolve_backend"]

BACKENDS = ("auto", "numpy", "numba")
"""The names :func:`get_backend` accepts; ``"auto"`` is numba where it imports, else NumPy."""
BACKEND_VARIABLE = "OMNIFORM_ENV_BACKEND"

KERNEL_MODULES: dict[str, tuple[str, ...]] = {
    "omniform_env.sim.kernels": ("advance_world", "step_world", "followed_view", "schedule_inputs", "leader_inputs_of",
                                 "slot_distance", "end_followers"),
    "omniform_env.env.kernels": ("begin_step", "applied_actions", "oracle_summary", "estimates_summary",
                                 "linear_reward", "episode_ends", "end_step", "info_table", "features_header"),
    "omniform_env.vision.kernels": ("next_frames", "camera_cells", "measure_frame", "store_frame", "assign_rows",
                                    "track_rows", "update_rows", "assemble_rows"),
    "omniform_env.perception.kernels": ("flow_moments_into",),
    "omniform_env.perception.compiled": ("pipeline_update",),
}
"""Every module of compiled kernels, with the kernels a step calls from Python (the benchmark times these)."""


_LOADED: dict[str, ModuleType] = {}
"""The kernel modules imported so far: :meth:`Backend.kernels` is called on every step, so one dict lookup."""


@dataclass(frozen=True)
class Backend:
    """Which implementation runs: ``"numba"`` (compiled kernels) or ``"numpy"`` (the reference).

    A small value object (it pickles and compares by name); the kernel modules are looked up
    on use, never held, so that environments holding a backend deep-copy and pickle.
    """

    name: str
    compiled: bool = field(init=False)
    """True where the compiled kernels run (``"numba"``)."""

    def __post_init__(self):
        if self.name not in ("numpy", "numba"):
            raise ValueError(f"backend must be 'numpy' or 'numba', got {self.name!r}")
        object.__setattr__(self, "compiled", self.name == "numba")

    def kernels(self, module: str) -> ModuleType:
        """The compiled kernels' module ``module`` (one of :data:`KERNEL_MODULES`), imported on first use.

        ``ValueError`` on the NumPy backend or for a module not in :data:`KERNEL_MODULES`.
        """
        found = _LOADED.get(module) if self.compiled else None
        if found is not None:
            return found
        if module not in KERNEL_MODULES:
            raise ValueError(f"unknown kernel module {module!r} (known: {', '.join(KERNEL_MODULES)})")
        if not self.compiled:
            raise ValueError(f"the {self.name} backend has no compiled kernels (asked for {module})")
        found = _LOADED[module] = importlib.import_module(module)
        return found

    def __str__(self) -> str:
        return self.name


NUMPY = Backend("numpy")
NUMBA = Backend("numba")


def get_backend(backend: str | Backend | None = None) -> Backend:
    """The :class:`Backend` for ``backend``: a name of :data:`BACKENDS`, a Backend, or None (``$OMNIFORM_ENV_BACKEND``).

    Unset, the variable means ``"auto"``: numba (a core dependency) where it imports, else
    the NumPy reference. ``"numba"`` without numba raises
    :class:`~omniform_env.extras.MissingExtra`; an unknown name raises ``ValueError``
    naming where it came from.

    >>> get_backend("numpy").compiled
    False
    """
    if isinstance(backend, Backend):
        return backend
    source = "backend"
    if backend is None:
        backend, source = os.environ.get(BACKEND_VARIABLE, "auto"), BACKEND_VARIABLE
    if backend not in BACKENDS:
        raise ValueError(f"{source} must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "numpy":
        return NUMPY
    try:
        require("numba", "fast")
    except MissingExtra:
        if backend == "numba":
            raise
        return NUMPY
    return NUMBA


def resolve_backend(backend: str | Backend | None = None) -> str:
    """The name (``"numpy"`` or ``"numba"``) of :func:`get_backend`'s backend for ``backend``.

    >>> resolve_backend("numpy")
    'numpy'
    """
    return get_backend(backend).name

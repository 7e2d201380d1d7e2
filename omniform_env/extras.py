"""Optional dependencies: import one where it is used, or say which extra installs it."""

from __future__ import annotations

import importlib
import os
from types import ModuleType

__all__ = ["MissingExtra", "require", "BACKENDS", "BACKEND_VARIABLE", "resolve_backend"]

BACKENDS = ("auto", "numpy", "numba")
BACKEND_VARIABLE = "OMNIFORM_ENV_BACKEND"


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtra` naming the extra to install (``pip install 'omniform_env[extra]'``)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{module} is needed here: pip install 'omniform_env[{extra}]'") from exc


def resolve_backend(backend: str | None = None) -> str:
    """``"numpy"`` or ``"numba"``: which kernels to run for ``backend`` (None: ``$OMNIFORM_ENV_BACKEND``, else auto).

    The compiled kernels (``omniform_env.vision.kernels``, ``omniform_env.perception.kernels``)
    give the same results as the NumPy code bit for bit, so this is a choice of speed only.
    ``"auto"`` takes numba when it is installed (the ``fast`` extra), else NumPy; ``"numba"``
    without numba raises :class:`MissingExtra`.
    """
    source = "backend"
    if backend is None:
        backend, source = os.environ.get(BACKEND_VARIABLE, "auto"), BACKEND_VARIABLE
    if backend not in BACKENDS:
        raise ValueError(f"{source} must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "numpy":
        return "numpy"
    try:
        require("numba", "fast")
    except MissingExtra:
        if backend == "numba":
            raise
        return "numpy"
    return "numba"

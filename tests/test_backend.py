"""The one seam between the compiled kernels and the NumPy reference (omniform_env.backend)."""

import copy
import pickle
import re
from pathlib import Path

import pytest

from omniform_env.backend import BACKEND_VARIABLE, KERNEL_MODULES, NUMBA, NUMPY, Backend, get_backend

PACKAGE = Path(__file__).resolve().parent.parent / "omniform_env"


def test_get_backend_takes_a_name_a_backend_or_the_variable(monkeypatch):
    monkeypatch.delenv(BACKEND_VARIABLE, raising=False)
    assert get_backend() is get_backend("auto")
    assert get_backend("numpy") is NUMPY and get_backend(NUMBA) is NUMBA
    monkeypatch.setenv(BACKEND_VARIABLE, "numpy")
    assert get_backend() is NUMPY and not NUMPY.compiled
    with pytest.raises(ValueError, match="backend must be one of auto, numpy, numba, got 'gpu'"):
        get_backend("gpu")
    with pytest.raises(ValueError, match="backend must be 'numpy' or 'numba', got 'auto'"):
        Backend("auto")


def test_a_backend_pickles_and_compares_by_name():
    for b in (NUMPY, NUMBA):
        assert pickle.loads(pickle.dumps(b)) == b == copy.deepcopy(b) and str(b) == b.name


def test_kernels_are_the_compiled_backends_and_name_the_module():
    pytest.importorskip("numba")
    for module, names in KERNEL_MODULES.items():
        found = NUMBA.kernels(module)
        assert all(callable(getattr(found, n)) for n in names), module
    with pytest.raises(ValueError, match="the numpy backend has no compiled kernels"):
        NUMPY.kernels("omniform_env.sim.kernels")
    with pytest.raises(ValueError, match="unknown kernel module 'os'"):
        NUMBA.kernels("os")


def test_no_module_but_the_backend_compares_a_backend_name_or_reads_the_variable():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "backend.py" and path.parent == PACKAGE:
            continue
        text = path.read_text()
        compares = re.search(r"backend(\(\))?(\.name)?\)? *[!=]= *[\"'](numba|numpy)", text)
        if compares or re.search(r"environ\S*\(?\s*BACKEND_VARIABLE|OMNIFORM_ENV_BACKEND\"\)", text):
            offenders.append(path.relative_to(PACKAGE).as_posix())
    assert offenders == ["cli/benchmark.py"]           # the benchmark sets the variable for its child processes


def test_no_function_of_the_compiled_pipeline_is_longer_than_100_lines():
    import ast

    tree = ast.parse((PACKAGE / "perception" / "compiled.py").read_text())
    lengths = {f.name: f.end_lineno - f.lineno + 1 for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
    assert max(lengths.values()) <= 100, max(lengths, key=lengths.get)

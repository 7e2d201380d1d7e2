"""Load a ``baselines/<name>.py`` script as a module, so smoke tests can call its ``main``."""

import importlib.util
from pathlib import Path

BASELINES = Path(__file__).resolve().parents[1] / "baselines"


def load_baseline(name: str):
    spec = importlib.util.spec_from_file_location(name, BASELINES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

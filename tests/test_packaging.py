"""The package outside the repository: what pip installs, the command line, the declared lower bounds.

The install itself, at the lower bounds and not editable, is checked by .ci/lower_bounds
(in CI: a fresh virtual environment, then this suite against the installed package).
"""

from __future__ import annotations

import fnmatch
import importlib
import json
import re
from pathlib import Path

import pytest
import tomllib

from omniform_env import cli

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_subpackage_and_config_file_is_installed():
    tool = PYPROJECT["tool"]["setuptools"]
    packages = set(tool["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "omniform_env").rglob("__init__.py")}
    assert found - packages == set(), f"subpackages pip would leave out: {sorted(found - packages)}"
    assert tool["package-dir"]["omniform_env.configs"] == "configs"
    globs = tool["package-data"]["omniform_env.configs"]
    configs = [p.relative_to(ROOT / "configs").as_posix() for p in (ROOT / "configs").rglob("*") if p.is_file()]
    missing = [c for c in configs if not any(fnmatch.fnmatch(c, g) and c.count("/") == g.count("/") for g in globs)]
    assert not missing, f"config files pip would leave out: {missing}"
    assert "benchmarks/segmentation.yaml" in configs


def test_console_script_and_python_m_run_the_same_dispatcher(capsys):
    assert PYPROJECT["project"]["scripts"] == {"omniform-env": "omniform_env.cli:main"}
    module, _, name = PYPROJECT["project"]["scripts"]["omniform-env"].partition(":")
    assert getattr(importlib.import_module(module), name) is cli.main
    assert "from .cli import main" in (ROOT / "omniform_env" / "__main__.py").read_text()
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(command in out for command in cli.COMMANDS)
    assert cli.main([]) == 2
    for command in cli.COMMANDS:  # each command is a module with main(argv)
        assert callable(importlib.import_module(f"omniform_env.cli.{command}").main)


@pytest.mark.parametrize("script, command", [("evaluate", "evaluate"), ("compare", "compare"),
                                             ("train_ppo", "train"), ("benchmark_env", "benchmark")])
def test_baseline_scripts_are_the_package_commands(script, command):
    from baseline_scripts import load_baseline

    assert load_baseline(script).main is importlib.import_module(f"omniform_env.cli.{command}").main


def test_segmentation_command_runs_the_shipped_config(tmp_path, capsys):
    from omniform_env.cli.segmentation import DEFAULT_CONFIG, main

    assert DEFAULT_CONFIG.is_file() and DEFAULT_CONFIG.parent.name == "benchmarks"
    result = main(["--seeds", "1", "--set", "sweeps={}", "--set", "methods=[paper, ego_consensus]",
                   "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["config"]["seeds"] == 1 and saved["config"]["sweeps"] == {}
    assert set(saved["base"]) >= {"paper", "ego_consensus"} and saved == json.loads(json.dumps(result))
    out = capsys.readouterr().out
    assert re.search(r"base, k estimated: \d+\.\d, \d+\.\d", out)


def test_declared_lower_bounds_cover_what_the_package_uses():
    """pettingzoo.register / make (used at import, env/registration.py) exist from PettingZoo 1.27."""
    deps = {re.match(r"[A-Za-z0-9_.-]+", d).group(0): d for d in PYPROJECT["project"]["dependencies"]}
    bound = re.search(r">=\s*([0-9.]+)", deps["pettingzoo"]).group(1)
    assert tuple(int(x) for x in bound.split(".")) >= (1, 27)
    assert "pettingzoo.register(" in (ROOT / "omniform_env" / "env" / "registration.py").read_text()
    assert "tensorboard" in " ".join(PYPROJECT["project"]["optional-dependencies"]["train"])


@pytest.mark.slow
def test_the_wheel_carries_the_license_and_the_metadata(tmp_path):
    """The MIT licence file is in the wheel's metadata folder, with the licence expression and the classifiers."""
    import subprocess
    import sys
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True)
    (wheel,) = tmp_path.glob("omniform_env-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        licence = [n for n in names if n.endswith("licenses/LICENSE")]
        assert licence, f"no LICENSE in the wheel: {[n for n in names if 'dist-info' in n]}"
        assert "MIT License" in z.read(licence[0]).decode()
        metadata = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: MIT" in metadata
    assert "Classifier: Programming Language :: Python :: 3.10" in metadata
    assert PYPROJECT["project"]["license"] == "MIT"

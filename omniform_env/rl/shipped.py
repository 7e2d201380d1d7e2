"""Where the shipped policies and estimators are: installed package data, or the clone's ``baselines/``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["shipped_dir", "PRETRAINED_DIR"]


def shipped_dir(name: str) -> Path:
    """A folder of shipped policies: ``omniform_env/<name>`` when installed, ``baselines/<name>`` in a clone."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / name, package.parent / "baselines" / name):
        if candidate.is_dir():
            return candidate
    return package / name


PRETRAINED_DIR = shipped_dir("pretrained")
"""Where the shipped policies are: installed package data, or the clone's ``baselines/pretrained``."""

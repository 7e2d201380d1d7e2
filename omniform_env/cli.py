"""Shared command-line pieces of the ``baselines/`` scripts: ``--set key.sub=value`` overrides."""

from __future__ import annotations

import argparse

import yaml

__all__ = ["parse_overrides", "add_override_argument"]


def add_override_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key, dotted for nested keys, value in YAML "
                             "(e.g. --set actuators.limits=true --set dt=0.1); repeatable")


def parse_overrides(items: list[str]) -> dict:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": 1}, "c": "x"}``; a malformed item raises ``ValueError``."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"override {item!r} must look like KEY=VALUE")
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {item!r} conflicts with another override of {part!r}")
        node[parts[-1]] = yaml.safe_load(value)
    return out

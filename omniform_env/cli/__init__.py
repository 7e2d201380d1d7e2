"""The command line: ``python -m omniform_env <command>`` (or ``omniform-env <command>``), and the scripts'
shared pieces.

=================  =====================================================================
Command            What it runs (the same function as the ``baselines/`` script)
=================  =====================================================================
``evaluate``       a policy on a scenario over seeds (:mod:`.evaluate`, ``baselines/evaluate.py``)
``compare``        a PPO checkpoint beside the reference policy (:mod:`.compare`, ``baselines/compare.py``)
``train``          PPO with parameter sharing (:mod:`.train`, ``baselines/train_ppo.py``)
``benchmark``      stepping speed and memory beside mpe2 and VMAS (:mod:`.benchmark`, ``baselines/benchmark_env.py``)
``segmentation``   the motion-segmentation benchmark, results only (:mod:`.segmentation`)
``estimator``      the learned estimator on features observations (:mod:`.estimator`, ``baselines/train_estimator.py``)
=================  =====================================================================

A user error (a bad flag value, an unknown scenario key, a missing file, a missing
optional dependency) prints one line naming the value and exits with status 2;
set ``OMNIFORM_TRACEBACK=1`` to see the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
from collections.abc import Callable

import yaml

from ..extras import MissingExtra

__all__ = ["COMMANDS", "USER_ERRORS", "parse_overrides", "add_override_argument", "positive_int", "nonnegative_int",
           "positive_float", "nonnegative_float", "seed_count", "MAX_SEEDS", "CommandParser", "command_parser",
           "plots_or_note", "prepare_out", "run", "main"]

COMMANDS = {
    "evaluate": "evaluate a policy on a scenario over seeds",
    "compare": "compare a trained checkpoint with the reference policy on the same seeds",
    "train": "train a parameter-shared PPO policy (stable-baselines3)",
    "benchmark": "stepping speed and peak memory beside mpe2 and VMAS",
    "segmentation": "the motion-segmentation benchmark on synthetic flow scenes",
    "estimator": "train the learned estimator of the followed robot on features observations",
}

USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError, MissingExtra)
"""What a command reports in one line (exit status 2): bad values, bad files, a missing extra."""


def add_override_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key, dotted for nested keys, value in YAML "
                             "(e.g. --set actuators.limits=true --set dt=0.1); repeatable")


def parse_overrides(items: list[str]) -> dict:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": 1}, "c": "x"}``; a malformed item raises ``ValueError`` naming it."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"override {item!r} must look like KEY=VALUE")
        parts = key.strip().split(".")
        if not all(parts):
            raise ValueError(f"override {item!r}: empty key part in {key.strip()!r}")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
            raise ValueError(f"override {item!r}: the value {value!r} is not valid YAML ({problem})") from None
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {item!r} conflicts with another override of {part!r}")
        node[parts[-1]] = parsed
    return out


def _number_type(kind: type, test: Callable[[float], bool], words: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}") from None
        if not (math.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}")
        return value

    parse.__name__ = words
    return parse


positive_int = _number_type(int, lambda x: x >= 1, "an integer >= 1")
nonnegative_int = _number_type(int, lambda x: x >= 0, "an integer >= 0")
positive_float = _number_type(float, lambda x: x > 0, "a finite number > 0")
nonnegative_float = _number_type(float, lambda x: x >= 0, "a finite number >= 0")

MAX_SEEDS = 10_000
"""The most episodes one ``--seeds`` runs (each keeps its trace in memory; ~1 s per oracle episode)."""
seed_count = _number_type(int, lambda x: 1 <= x <= MAX_SEEDS, f"an integer from 1 to {MAX_SEEDS}")


def prepare_out(out, overwrite: bool, produces: tuple[str, ...] = ("results.json", "config.yaml"), flag="--out"):
    """Check a command's output folder before any work, so a bad ``--out`` costs nothing and changes nothing.

    Refused with ``ValueError`` naming the path: a file in its place, a folder already
    holding one of ``produces`` (unless ``overwrite``: ``--overwrite``), a folder that
    cannot be created or written (tried, then removed again).
    """
    import shutil
    from pathlib import Path

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out} is a file, not a folder")
    held = [name for name in produces if (out / name).exists()]
    if held and not overwrite:
        raise ValueError(f"{flag} {out} already holds results ({', '.join(held)}): pass --overwrite to replace them, "
                         f"or choose another folder")
    created = next((q for q in [out, *out.parents][::-1] if not q.exists()), None)  # the first folder to make
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{flag} {out} cannot be written: {exc.strerror or exc}") from None
    finally:  # the check leaves no trace: the command makes the folder when it writes
        if created is not None and created.is_dir():
            shutil.rmtree(created, ignore_errors=True)
    return out


class CommandParser(argparse.ArgumentParser):
    """``argparse`` with a one-line error (a bad flag value names the flag and the value; exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (--help lists the flags)\n")


def command_parser(command: str, doc: str) -> argparse.ArgumentParser:
    """The parser of ``command``, named as it was invoked (``python -m omniform_env evaluate``)."""
    script = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    prog = script if script.endswith(".py") and script != "__main__.py" else f"python -m omniform_env {command}"
    return CommandParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


def plots_or_note(draw: Callable[[], list]) -> list:
    """The files ``draw()`` writes, or none and a printed note when matplotlib (extra ``plots``) is missing."""
    try:
        return list(draw())
    except MissingExtra as exc:
        print(f"plots skipped: {exc}")
        return []


def run(main: Callable[[list[str] | None], object], argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run a command's ``main(argv)``; a user error (:data:`USER_ERRORS`) prints one line and returns 2.

    Returns 0 otherwise. ``OMNIFORM_TRACEBACK=1`` lets the error through with its traceback.
    """
    prog = prog or os.path.basename(sys.argv[0])
    try:
        main(argv)
    except USER_ERRORS as exc:
        if os.environ.get("OMNIFORM_TRACEBACK"):
            raise
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m omniform_env <command> [flags]``: dispatch to the command's ``main`` (``<command> --help``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    me = "omniform-env" if os.path.basename(sys.argv[0] or "").startswith("omniform-env") else "python -m omniform_env"
    usage = f"usage: {me} {{" + ",".join(COMMANDS) + "} [--help] [flags]"
    if not argv or argv[0] in ("-h", "--help"):
        lines = [usage, "", "commands:"] + [f"  {name:<14}{what}" for name, what in COMMANDS.items()]
        print("\n".join(lines + ["", f"{me} <command> --help: the command's flags"]))
        return 0 if argv else 2
    if argv[0] not in COMMANDS:
        print(f"{usage}\nomniform_env: error: unknown command {argv[0]!r} (commands: {', '.join(COMMANDS)})",
              file=sys.stderr)
        return 2
    module = importlib.import_module(f"{__name__}.{argv[0]}")
    return run(module.main, argv[1:], prog=f"omniform_env {argv[0]}")

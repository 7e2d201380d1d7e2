"""Print the lower bounds of the core dependencies of pyproject.toml as pip pins (``numpy>=2.0`` -> ``numpy==2.0.*``).

numpy's and numba's bounds are raised to the first release with wheels for the running Python
where the declared one has none (numpy 3.13: 2.1, 3.14: 2.3; numba 3.13: 0.61, 3.14: 0.63),
since pip would otherwise build it from source.
"""

import re
import sys
from pathlib import Path

import tomllib

FIRST_NUMPY = {(3, 12): "1.26", (3, 13): "2.1", (3, 14): "2.3"}
FIRST_NUMBA = {(3, 13): "0.61", (3, 14): "0.63"}
FIRST_WHEELS = {"numpy": FIRST_NUMPY, "numba": FIRST_NUMBA}


def pins() -> list[str]:
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    out = []
    for dep in deps:
        m = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*>=\s*([0-9.]+)\s*(,.*)?", dep)
        if not m:
            raise SystemExit(f"no lower bound in dependency {dep!r}")
        name, low = m.group(1), m.group(2)
        if name in FIRST_WHEELS:
            floor = max((v for k, v in FIRST_WHEELS[name].items() if sys.version_info[:2] >= k), default=None,
                        key=lambda v: tuple(map(int, v.split("."))))
            if floor and tuple(map(int, floor.split("."))) > tuple(map(int, low.split("."))):
                low = floor
        out.append(f"{name}=={low}.*")
    return out


if __name__ == "__main__":
    print(" ".join(pins()))

"""The package's layers import one way only, with no cycle and no private name crossing modules.

Walks every module's ``import`` statements (those inside functions too) with
:mod:`ast`, so it tests what the code does, not what a docstring says.
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "omniform_env"

# docs/architecture.md: each layer may import itself and the layers before it
LAYERS = ["numerics", "extras", "checks", "geometry", "sim", "vision", "perception", "env", "policies", "evaluation",
          "rl"]
RANK = {"numerics": 0, "extras": 0, "checks": 0, "backend": 0,
        **{name: i - 2 for i, name in enumerate(LAYERS) if i >= 3}}
TOP = len(LAYERS)               # omniform_env/__init__.py, __main__.py, cli, wrappers.py: the package's front door


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path):
    """(imported module, names) for every import of an omniform_env module in ``path``."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("omniform_env"):
                    yield alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("omniform_env"):
                yield target, [a.name for a in node.names]


def _rank(module: str) -> int:
    parts = module.split(".")
    return RANK.get(parts[1], TOP) if len(parts) > 1 else TOP


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def test_every_module_is_in_a_layer():
    for name in MODULES:
        parts = name.split(".")
        if len(parts) > 1 and parts[1] not in RANK:
            assert parts[1] in ("cli", "wrappers", "__main__"), f"{name} is in no layer of docs/architecture.md"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_go_down_the_layers_only(name):
    for target, names in _imports(MODULES[name]):
        assert _rank(target) <= _rank(name), f"{name} (layer {_rank(name)}) imports {target} ({_rank(target)})"
        private = [n for n in names if n.startswith("_") and n != "__future__"]
        assert not private, f"{name} imports private {private} from {target}"


def test_no_import_cycle():
    graph = {}
    for name, path in MODULES.items():
        deps = set()
        for target, names in _imports(path):
            for n in names:                 # "from .pkg import module" imports the module
                if f"{target}.{n}" in MODULES:
                    deps.add(f"{target}.{n}")
            if target in MODULES:
                deps.add(target)
        # a package's __init__ importing its own modules is not a cycle through them
        graph[name] = {d for d in deps if d != name and not name.startswith(d + ".")}
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for dep in graph.get(node, ()):
            if state.get(dep) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack + [node, dep]))
            if dep not in state:
                visit(dep, stack + [node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


def test_docs_cite_tests_and_results_that_exist():
    """docs/paper.md, architecture.md and reliability.md give evidence by test name and by path: each must exist."""
    for doc in ("paper.md", "architecture.md", "reliability.md"):
        text = (ROOT / "docs" / doc).read_text()
        cited = re.findall(r"tests/(test_\w+\.py)::(\w+)", text)
        assert cited or doc != "paper.md", "docs/paper.md cites no test"
        for file, name in cited:
            assert f"def {name}(" in (ROOT / "tests" / file).read_text(), f"docs/{doc} cites missing {file}::{name}"
        for path in re.findall(r"`((?:docs|omniform_env|configs|tests)/[\w/.]+)`", text):
            assert (ROOT / path).exists(), f"docs/{doc} cites missing {path}"


def test_readme_links_and_images_point_at_files_that_exist():
    """Every relative link and image of the README names a file or folder of the repository (no generated page)."""
    text = (ROOT / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    relative = [t for t in targets if "://" not in t]
    assert len(relative) > 20
    missing = [t for t in relative if not (ROOT / t).exists()]
    assert not missing, f"README links to missing paths: {missing}"

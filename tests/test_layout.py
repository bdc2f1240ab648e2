"""The package's layout rules that the import-linter layer contract (pyproject, run by
scripts/test) does not cover: no product module imports the tests, the benchmarks or a private
name of another module, and private modules are used only inside their own subpackage."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import musdisc

PACKAGE = Path(musdisc.__file__).resolve().parent
MODULES = sorted(PACKAGE.rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []


def test_the_package_has_modules():
    assert len(MODULES) > 30


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_tests_benchmarks_or_private_names(path: Path):
    me = _module_name(path)
    for line, module, names in _imports(path):
        where = f"{path.relative_to(PACKAGE.parent)}:{line}"
        root = module.split(".")[0]
        assert root not in ("tests", "oracles", "benchmarks", "conftest"), f"{where} imports {module}"
        if root != "musdisc":
            continue
        private = [n for n in names if n.startswith("_") and not n.startswith("__") and n != "_core"]
        assert not private, f"{where} imports private {private} from {module}"
        for i, part in enumerate(module.split(".")):
            if part.startswith("_") and not part.startswith("__") and part != "_core":
                owner = ".".join(module.split(".")[:i])
                assert me == owner or me.startswith(owner + "."), (
                    f"{where}: private module {module} used outside {owner}"
                )

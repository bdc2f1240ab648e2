"""The shipped type stubs (_core.pyi) describe the compiled module: every public function, class
and method of musdisc._core has a stub, and every stub exists."""

from __future__ import annotations

import ast
from pathlib import Path

import musdisc
from musdisc import _core

PYI = Path(musdisc.__file__).with_name("_core.pyi")


def _stubs() -> tuple[set[str], dict[str, set[str]]]:
    tree = ast.parse(PYI.read_text())
    funcs, classes = set(), {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            funcs.add(node.name)
        elif isinstance(node, ast.ClassDef):
            classes[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)} - {"__init__"}
    return funcs, classes


def test_every_public_name_has_a_stub_and_back():
    funcs, classes = _stubs()
    public = {n for n in dir(_core) if not n.startswith("_")}
    module_classes = {n for n in public if isinstance(getattr(_core, n), type)}
    module_funcs = {n for n in public if callable(getattr(_core, n)) and n not in module_classes}
    assert module_funcs == funcs
    assert module_classes == set(classes)
    for c, methods in classes.items():
        members = {n for n in dir(getattr(_core, c)) if not n.startswith("_")}
        assert members == methods, c
    assert (PYI.parent / "py.typed").is_file()

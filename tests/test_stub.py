"""The hand-written stub of the extension lists exactly its functions, and the package is typed."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import tailwncs
from tailwncs import _tailcore

PKG = Path(tailwncs.__file__).parent


def test_stub_lists_exactly_the_extension_functions() -> None:
    tree = ast.parse((PKG / "_tailcore.pyi").read_text())
    stubs = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    funcs = {n for n in dir(_tailcore) if not n.startswith("__") and callable(getattr(_tailcore, n))}
    assert set(stubs) == funcs
    for name, node in stubs.items():
        obj = getattr(_tailcore, name)
        if isinstance(node, ast.ClassDef):  # the class's public methods and getters, and their arguments
            methods = {m.name: m for m in node.body if isinstance(m, ast.FunctionDef) and not m.name.startswith("__")}
            assert set(methods) == {m for m in dir(obj) if not m.startswith("_")}, name
            for m, fn in methods.items():
                if callable(getattr(obj, m)):
                    params = [p for p in inspect.signature(getattr(obj, m)).parameters if p != "self"]
                    assert [a.arg for a in fn.args.args[1:]] == params, f"{name}.{m}"
            init = next(m for m in node.body if isinstance(m, ast.FunctionDef) and m.name == "__init__")
            assert [a.arg for a in init.args.args[1:]] == list(inspect.signature(obj).parameters), name
            continue
        sig = inspect.signature(obj)
        assert [a.arg for a in node.args.args] == list(sig.parameters), name


def test_package_is_typed() -> None:
    assert (PKG / "py.typed").exists()

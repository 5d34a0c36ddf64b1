"""python/grainca/_core.pyi describes grainca._core: every public name of the module
(and of its Simulation) is in the stub, every public name of the stub is in the
module, and the stub is installed beside the module, where type checkers look."""

import ast
from pathlib import Path

import grainca
from grainca import _core

STUB = Path(grainca.__file__).with_name("_core.pyi")


def _public(names):
    return {n for n in names if not n.startswith("_")}


def _stub():
    tree = ast.parse(STUB.read_text(encoding="utf-8"))

    def names(body):
        out = set()
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                out.add(node.name)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                out.add(node.target.id)
            elif isinstance(node, ast.Assign):
                out.update(t.id for t in node.targets if isinstance(t, ast.Name))
        return out

    classes = {n.name: names(n.body) for n in tree.body if isinstance(n, ast.ClassDef)}
    return _public(names(tree.body)), classes


def test_the_stub_is_installed_beside_the_module():
    assert STUB.is_file()
    assert Path(_core.__file__).parent == STUB.parent


def test_every_public_name_of_the_module_is_in_the_stub_and_back():
    stub, _ = _stub()
    module = _public(dir(_core))
    assert module - stub == set(), "in grainca._core but not in _core.pyi"
    assert stub - module == set(), "in _core.pyi but not in grainca._core"


def test_every_member_of_simulation_is_in_the_stub_and_back():
    _, classes = _stub()
    stub = _public(classes["Simulation"])
    module = _public(dir(_core.Simulation))
    assert module - stub == set()
    assert stub - module == set()

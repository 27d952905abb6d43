"""The house stays as issue 27 left it: tools/house.py reads the import graph from the source and finds no import
cycle, no private name imported across modules, no NFMPMethod check above ``nfmp.methods``, no module over 450
lines, and ``import nfmp.data`` (and ``nfmp.codecs``) without torch. The checker is tested on a package made here
that breaks each rule."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parent.parent / "tools" / "house.py"


def _house():
    spec = importlib.util.spec_from_file_location("house", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_house_has_no_cycle_no_private_import_no_method_check_and_no_long_module():
    result = subprocess.run([sys.executable, str(TOOL)], capture_output=True, text=True)
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    for fact in ("import cycles: 0", "private names imported across modules: 0", "NFMPMethod references outside nfmp.methods: 0",
                 "modules over 450 lines: 0", "torch-free layers that load torch: 0"):
        assert fact in result.stdout


def test_the_checker_finds_each_kind_of_violation(tmp_path):
    root = tmp_path / "nfmp"
    (root / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "from nfmp.b import _helper\n",
        "b.py": "def _helper():\n    from nfmp import a\n    return a\n",  # a function-level import closes the cycle
        "sub/__init__.py": "from nfmp.sub.c import C\n",
        "sub/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from nfmp.d import D\nC = 1\n",
        "d.py": "import importlib\nimportlib.import_module('nfmp.sub.c')\n" + "x = 1\n" * 460,
        "e.py": "from nfmp.methods import NFMPMethod\n",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    house = _house()
    modules = house.module_names(root)
    graph, private, checks = house.read_imports(modules)
    found = house.cycles(graph)
    assert ["nfmp.a", "nfmp.b"] in found
    assert ["nfmp.d", "nfmp.sub", "nfmp.sub.c"] in found  # TYPE_CHECKING, a lazy import by name and a package's __init__
    assert private == ["nfmp.a: _helper from nfmp.b"]
    assert checks == ["nfmp.e: imports NFMPMethod"]
    assert house.main(["--root", str(root)]) == 1

"""Facts about the house, read from the source: import cycles, private names imported across modules, method
checks above ``nfmp.methods``, module sizes, and whether ``import nfmp.data`` loads torch.

    python tools/house.py [--root src/nfmp]

Prints one line per fact and every violation below it; exits 1 if there is any. The import graph counts every
import: module level, inside functions and under ``TYPE_CHECKING``, relative ones, and module names given as
strings (lazy imports through :mod:`importlib`). An import of ``nfmp.a.b`` from outside ``nfmp.a`` also runs
``nfmp/a/__init__.py``, so it counts as an import of ``nfmp.a`` too. tests/test_house.py runs it.
"""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path

MAX_LINES = 450
METHOD_CLASS = "NFMPMethod"
METHODS_PACKAGE = "nfmp.methods"
TORCH_FREE = ("nfmp.data", "nfmp.codecs", "nfmp.kinematics", "nfmp.kinematics.tool_space", "nfmp.interop.cli",
              "nfmp.interop.lerobot_import", "nfmp.interop.lerobot_export", "nfmp.interop.robomimic", "nfmp.interop.rosbag_depth")


def module_names(root: Path) -> dict[str, Path]:
    """Every module of the package at ``root`` by dotted name (a package by its own name)."""
    names = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def _imported(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The dotted module an ``ImportFrom`` reads from, relative imports resolved."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def read_imports(modules: dict[str, Path]) -> tuple[dict[str, set[str]], list[str], list[str]]:
    """The import graph (module -> modules it imports), the private names imported across modules and the
    references to :data:`METHOD_CLASS` outside :data:`METHODS_PACKAGE`, as ``module: what`` lines."""
    graph: dict[str, set[str]] = {name: set() for name in modules}
    private, method_checks = [], []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                for alias in node.names:
                    targets.append(alias.name)
                    if alias.name in modules:
                        aliases[alias.asname or alias.name] = alias.name
            elif isinstance(node, ast.ImportFrom):
                source = _imported(name, path, node)
                for alias in node.names:
                    full = f"{source}.{alias.name}"
                    if full in modules:
                        targets.append(full)
                        aliases[alias.asname or alias.name] = full
                    else:
                        targets.append(source)
                        if source in modules and source != name and _is_private(alias.name):
                            private.append(f"{name}: {alias.name} from {source}")
                    if alias.name == METHOD_CLASS and not _inside(name, METHODS_PACKAGE):
                        method_checks.append(f"{name}: imports {METHOD_CLASS}")
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in modules and not _inside(name, node.value):
                targets.append(node.value)  # a lazy import by name (a package's own name is a label, e.g. "generator")
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
                if _is_private(node.attr) and aliases[node.value.id] != name and f"{aliases[node.value.id]}.{node.attr}" not in modules:
                    private.append(f"{name}: {node.attr} of {aliases[node.value.id]}")
            for target in targets:
                graph[name] |= _executed(target, name, modules)
    return graph, private, method_checks


def _is_private(attribute: str) -> bool:
    return attribute.startswith("_") and not (attribute.startswith("__") and attribute.endswith("__"))


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _executed(target: str, importer: str, modules: dict[str, Path]) -> set[str]:
    """The package modules that importing ``target`` from ``importer`` runs: it and the packages above it that do
    not hold the importer (the root package excluded: it is run by every import)."""
    parts = target.split(".")
    runs = set()
    for end in range(2, len(parts) + 1):
        candidate = ".".join(parts[:end])
        if candidate in modules and not (end < len(parts) and _inside(importer, candidate)):
            runs.add(candidate)
    runs.discard(importer)
    return runs


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def loads_torch(module: str, source_root: Path) -> bool:
    """Whether importing ``module`` in a fresh interpreter loads torch."""
    code = f"import sys, {module}; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=source_root, check=True)
    return result.stdout.strip() == "True"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent / "src" / "nfmp", help="the package folder")
    args = parser.parse_args(argv)
    modules = module_names(args.root)
    graph, private, method_checks = read_imports(modules)
    found = cycles(graph)
    long = [f"{name}: {count} lines" for name, path in modules.items() if (count := len(path.read_text().splitlines())) > MAX_LINES]
    heavy = [module for module in TORCH_FREE if module in modules and loads_torch(module, args.root.parent)]
    facts = [
        (f"import cycles: {len(found)}", [" <-> ".join(c) for c in found]),
        (f"private names imported across modules: {len(private)}", private),
        (f"{METHOD_CLASS} references outside {METHODS_PACKAGE}: {len(method_checks)}", method_checks),
        (f"modules over {MAX_LINES} lines: {len(long)}", long),
        (f"torch-free layers that load torch: {len(heavy)} of {', '.join(TORCH_FREE)}", heavy),
    ]
    print(f"{len(modules)} modules, {sum(len(v) for v in graph.values())} imports between them")
    for line, problems in facts:
        print(line)
        for problem in problems:
            print(f"  {problem}")
    return 1 if any(problems for _, problems in facts) else 0


if __name__ == "__main__":
    sys.exit(main())

"""The one-way dependencies of docs/design.md, enforced by import-linter's contracts in pyproject.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--config", str(tree / "pyproject.toml"), "--no-cache"], cwd=tree,
                          env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                          timeout=120)


def _copy(tmp_path: Path) -> Path:
    tree = tmp_path / "tree"
    for name in ("dgform", "app"):
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return tree


def test_the_layer_contracts_hold(tmp_path):
    out = _lint(_copy(tmp_path))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "BROKEN" not in out.stdout and out.stdout.count("KEPT") == 2


def test_a_simulator_module_reaching_up_into_learning_breaks_them(tmp_path):
    tree = _copy(tmp_path)
    (tree / "dgform" / "sim" / "scratch.py").write_text("from dgform.learn import train  # noqa: F401\n")
    out = _lint(tree)
    assert out.returncode != 0 and "dgform.sim is not allowed to import dgform.learn" in out.stdout


def test_the_library_importing_the_app_breaks_them(tmp_path):
    tree = _copy(tmp_path)
    (tree / "dgform" / "scratch.py").write_text("def f():\n    import app.studio  # noqa: F401\n")
    out = _lint(tree)
    assert out.returncode != 0 and "BROKEN" in out.stdout


def _import_graph():
    import grimp

    return grimp.build_graph("dgform", "app", cache_dir=None)


def import_circles(graph) -> list[list[str]]:
    """Every set of modules that import each other, directly or round a loop (Tarjan's strongly
    connected components of the import graph; imports inside functions count too)."""
    adjacent = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in sorted(graph.modules)}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []
    for root in adjacent:  # iterative, so deep import chains cannot exhaust the recursion limit
        if root in index:
            continue
        work = [(root, iter(adjacent[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    work.append((child, iter(adjacent.get(child, ()))))
                elif child in stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    m = stack.pop()
                    component.append(m)
                    if m == node:
                        break
                if len(component) > 1:
                    circles.append(sorted(component))
    return circles


def test_no_module_imports_itself_round_a_circle():
    assert import_circles(_import_graph()) == []


def test_the_circle_finder_finds_a_circle(tmp_path):
    class Graph:
        modules = {"a", "b", "c"}

        @staticmethod
        def find_modules_directly_imported_by(m):
            return {"a": {"b"}, "b": {"a"}, "c": {"a"}}[m]

    assert import_circles(Graph()) == [["a", "b"]]


def test_the_package_root_holds_only_its_init_and_every_subcommand_lives_under_cli():
    import importlib

    from dgform.cli.command import Command
    from dgform.cli.main import COMMANDS

    assert sorted(p.name for p in (ROOT / "dgform").glob("*.py")) == ["__init__.py"]
    modules = [spec[0] for _, spec in COMMANDS if isinstance(spec, tuple)]
    modules += [sub[0] for _, group in COMMANDS if isinstance(group, list) for _, sub in group]
    for module in modules:
        assert module.startswith("dgform.cli."), module
    for module in {m.name for m in __import__("pkgutil").walk_packages(
            [str(ROOT / "dgform")], "dgform.") if not m.name.startswith("dgform.cli")}:
        for value in vars(importlib.import_module(module)).values():
            if isinstance(value, type) and issubclass(value, Command) and value.__module__ == module:
                raise AssertionError(f"{value.__name__} is a subcommand defined outside dgform.cli ({module})")

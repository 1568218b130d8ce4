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

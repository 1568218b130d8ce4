"""The CLI as a user meets it: every subcommand is there, --json is one object, bad input exits 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dgform.cli.main import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def _names(entries, prefix=()):
    for name, spec in entries:
        if isinstance(spec, list):
            yield from _names(spec, prefix + (name,))
        else:
            yield prefix + (name,)


@pytest.mark.parametrize("path", list(_names(COMMANDS)), ids=" ".join)
def test_every_subcommand_has_help(path, capsys):
    with pytest.raises(SystemExit) as e:
        main([*path, "--help"])
    assert e.value.code == 0
    assert "usage" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_code_2(tmp_path):
    missing = tmp_path / "nope.png"
    proc = subprocess.run([sys.executable, "-m", "dgform.cli.main", "graph", "--rgb", str(missing), "--depth",
                           str(tmp_path / "d.npy"), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0]


@pytest.mark.parametrize("flag, value, names", [("--alpha-decay", "0", "alpha_decay"), ("--clip", "-1", "clip"),
                                                ("--envs", "0", "envs")])
def test_a_bad_training_setting_is_one_line_naming_it(tmp_path, flag, value, names):
    """Nested settings (imitation, PPO) are refused like top-level ones: one line, exit 2, nothing run."""
    proc = subprocess.run([sys.executable, "-m", "dgform.cli.main", "train", flag, value, "--out", str(tmp_path / "run"),
                           "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], proc.stderr
    assert not (tmp_path / "run").exists()


def test_json_output_is_exactly_one_object(tmp_path):
    import numpy as np

    w = np.zeros((50, 2, 3))
    w[:, 0, 0], w[:, 1, 0] = -0.15, 0.15
    w[:, :, 1] = np.linspace(-0.1, 0.1, 50)[:, None]
    w[:, :, 2] = 0.08
    np.save(tmp_path / "w.npy", w)
    proc = subprocess.run([sys.executable, "-m", "dgform.cli.main", "plan", "--waypoints", str(tmp_path / "w.npy"),
                           "--points", "2000", "--out", str(tmp_path / "traj.npz"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["points"] == 2000 and (tmp_path / "traj.npz").exists()


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """The project's metadata as ``pip install -e .`` writes it from this checkout's pyproject.toml
    (the shared test venv may hold an older install's): its entry points come first on sys.path."""
    import importlib
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    info = tmp_path / "site" / "dgform_studio-0.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: 0.0\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items())
        for group, eps in project["entry-points"].items()))
    monkeypatch.syspath_prepend(str(info.parent))
    importlib.invalidate_caches()
    return project["entry-points"]


def test_serve_is_the_apps_command_found_through_its_entry_point(installed, capsys):
    from app.serve_command import Serve
    from dgform.cli import main as cli

    assert installed[cli.PLUGIN_GROUP] == {"serve": "app.serve_command:Serve"}
    assert dict(cli.plugin_commands())["serve"].load() is Serve
    with pytest.raises(SystemExit) as e:
        main(["serve", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--host" in out and "--import-root" in out


def test_the_cli_works_without_the_plugin_and_leaves_out_a_broken_one(monkeypatch, capsys):
    from importlib.metadata import EntryPoint

    from dgform.cli import main as cli

    monkeypatch.setattr(cli, "entry_points", lambda group: [
        EntryPoint("serve", "app.no_such_module:Serve", group), EntryPoint("plan", "app.x:Plan", group)])
    assert [name for name, _ in cli.plugin_commands()] == ["serve"]  # a plugin cannot replace a built-in
    with pytest.raises(SystemExit) as e:
        main(["plan", "--help"])
    assert e.value.code == 0
    assert "command 'serve' (app.no_such_module:Serve) is left out" in capsys.readouterr().err
    monkeypatch.setattr(cli, "entry_points", lambda group: [])
    with pytest.raises(SystemExit) as e:
        main(["serve"])
    assert e.value.code == 2  # no such subcommand: tyro's usage error
    assert "serve" in capsys.readouterr().err


def test_server_py_is_serve_from_any_directory(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "server.py"), "--help"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "--host" in proc.stdout and "--port" in proc.stdout

"""The CLI as a user meets it: every subcommand is there, --json is one object, bad input exits 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dgform.cli import COMMANDS, main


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
    proc = subprocess.run([sys.executable, "-m", "dgform.cli", "graph", "--rgb", str(missing), "--depth",
                           str(tmp_path / "d.npy"), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0]


def test_json_output_is_exactly_one_object(tmp_path):
    import numpy as np

    w = np.zeros((50, 2, 3))
    w[:, 0, 0], w[:, 1, 0] = -0.15, 0.15
    w[:, :, 1] = np.linspace(-0.1, 0.1, 50)[:, None]
    w[:, :, 2] = 0.08
    np.save(tmp_path / "w.npy", w)
    proc = subprocess.run([sys.executable, "-m", "dgform.cli", "plan", "--waypoints", str(tmp_path / "w.npy"),
                           "--points", "2000", "--out", str(tmp_path / "traj.npz"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["points"] == 2000 and (tmp_path / "traj.npz").exists()

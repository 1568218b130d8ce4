"""``dgform sim`` and ``dgform bench sim`` through the real CLI plumbing (dgform.cli.main.main)."""

from __future__ import annotations

import json

import pytest

from dgform.cli import main as cli

SIM_KEYS = {"particles", "envs", "steps", "wall_s", "substeps_per_s", "particle_substeps_per_s", "mass_drift",
            "nan_resets", "iou_start", "iou_end", "binary_iou_start", "binary_iou_end", "sdf_start", "sdf_end",
            "density_start", "density_end", "reward", "area_ratio", "height_ratio"}


@pytest.fixture
def sim_cli(monkeypatch):
    """The CLI with only the simulator's subcommands (other areas are tested on their own)."""
    monkeypatch.setattr(cli, "COMMANDS", [
        ("sim", ("dgform.cli.sim", "Sim")),
        # Two entries keep "bench" a choice of subcommands, as in the full CLI (tyro collapses one).
        ("bench", [("sim", ("dgform.cli.bench.sim", "BenchSim")), ("sim-again", ("dgform.cli.bench.sim", "BenchSim"))]),
    ])
    return cli.main


def test_sim_json_prints_one_object_with_the_contract_keys(sim_cli, capsys, taichi_cpu):
    rc = sim_cli(["sim", "--preset", "quick", "--envs", "4", "--steps", "6", "--seed", "1", "--arch", "cpu", "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    data = json.loads(out)
    assert SIM_KEYS <= set(data)
    assert data["envs"] == 4 and data["steps"] == 6 and data["particles"] == 2000
    assert data["nan_resets"] == 0 and data["mass_drift"] < 1e-6
    assert data["particle_substeps_per_s"] == pytest.approx(
        data["substeps_per_s"] * data["envs"] * data["particles"], rel=1e-6)


@pytest.mark.parametrize("argv, flag", [
    (["sim", "--envs", "0", "--json"], "--envs"),
    (["bench", "sim", "--batch-sizes", "0", "--json"], "--batch-sizes"),
])
def test_bad_input_is_one_line_and_exit_2(sim_cli, capsys, argv, flag):
    assert sim_cli(argv) == 2
    err = capsys.readouterr()
    assert err.out == "" and len(err.err.strip().splitlines()) == 1 and flag in err.err


@pytest.mark.slow
def test_bench_sim_reports_rates_and_the_batching_ratio(sim_cli, capsys, taichi_cpu):
    # B = 4 reuses the quick solvers the other sim tests compiled; the default is B = 1 and 8.
    rc = sim_cli(["bench", "sim", "--presets", "quick", "--batch-sizes", "1", "4", "--seconds", "0.3", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert data["quick_b1"] > 0 and data["quick_b4"] > 0 and data["quick_b4_per_cpu_s"] > 0
    assert data["quick_b4_over_b1"] == pytest.approx(data["quick_b4"] / data["quick_b1"])
    assert len(data["load_before"]) == 3 and data["cpus"] >= 1

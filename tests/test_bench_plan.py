"""``dgform bench plan --json``: its keys, and a split of the decision time that adds to 1."""

from __future__ import annotations

import json

import pytest

from dgform.cli.main import main


@pytest.mark.slow
def test_bench_plan_keys_and_split(taichi_cpu, capsys):
    assert main(["bench", "plan", "--presets", "quick", "--candidates", "2", "--decisions", "1",
                 "--no-gradient", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("rows", "state_copy_ms_per_env", "step_ms", "backward_over_forward"):
        assert key in data
    row = data["rows"][0]
    for key in ("planner", "preset", "decisions_per_s", "sim_steps_per_decision", "split"):
        assert key in row
    assert set(row["split"]) == {"sim", "copy", "metrics", "optimiser", "other"}
    assert sum(row["split"].values()) == pytest.approx(1.0)
    assert row["split"]["sim"] > row["split"]["copy"]
    assert row["sim_steps_per_decision"] == 2 * 2 * (5 + 5)  # candidates x rounds x (steps held + released)
    assert 0 < data["state_copy_ms_per_env"] < data["step_ms"]


@pytest.mark.slow
def test_bench_plan_times_a_trained_policy_on_the_same_scenes(taichi_cpu, capsys):
    assert main(["bench", "plan", "--presets", "quick", "--candidates", "2", "--decisions", "1", "--no-gradient",
                 "--checkpoint", "demos/checkpoints/dgform-il-quick.pt", "--policy-horizons", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    planner, learned = data["rows"]
    assert learned["planner"] == "policy:dgform-il" and learned["scenes"] == planner["scenes"]
    assert learned["acts_every"] == 25  # DGform imagines a whole short horizon from one observation
    assert learned["ms_per_step"] > 0 and planner["ms_per_step"] > 0
    assert data["policy_speedup_per_step"] == pytest.approx(planner["ms_per_step"] / learned["ms_per_step"])


def test_bench_plan_refuses_zero_decisions(capsys):
    assert main(["bench", "plan", "--decisions", "0"]) == 2
    assert "--decisions" in capsys.readouterr().err

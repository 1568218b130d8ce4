"""``dgform bench learn``: training rates per method and batch size, a wall-time split that adds to 1,
memory per env, and one-line refusals of bad arguments."""

from __future__ import annotations

import json

import pytest

from dgform.cli.main import main

pytestmark = pytest.mark.slow


def test_bench_learn_reports_rate_split_and_memory(taichi_cpu, capsys):
    assert main(["bench", "learn", "--methods", "dgform-il", "ppo-f", "--envs", "2", "--warmup", "0",
                 "--json"]) == 0
    # the JSON object is the last line (an earlier test's viser server may print as it stops)
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["device"] == "cpu" and data["baseline"] is None and data["load_avg"] >= 0
    assert data["pinned_workers"] in (0, data["usable_cores"])  # the workers pinned, one per core, or none
    assert [(r["method"], r["envs"]) for r in data["rows"]] == [("dgform-il", 2), ("ppo-f", 2)]
    for r in data["rows"]:
        assert r["env_steps"] == 2 * 25 * 2 and r["env_steps_per_s"] > 0
        assert set(r["split"]) == {"sim", "render", "metrics", "graph", "learner", "other"}
        assert sum(r["split"].values()) == pytest.approx(1.0)
        assert r["split"]["sim"] > 0.05 and r["split"]["learner"] > 0.0
        # quick: 2,000 particles x (x, v, C, F) = 24 floats, a 32^3 grid x 4 floats, and the pin
        assert r["mb_per_env"] * 2**20 == pytest.approx(4 * (2000 * 24 + 32 ** 3 * 4), rel=0.01)
        assert r["rss_mb"] > 100
        # the CPU it used: no more cores than the machine has, and a rate bound at least the rate
        assert 0 < r["cpu_cores"] <= data["usable_cores"] + 0.1
        assert set(r["cores"]) == set(r["split"]) and r["cores"]["sim"] > 0
        assert r["cpu_bound_env_steps_per_s"] >= 0.95 * r["env_steps_per_s"]
    il, f = data["rows"]
    # (without warm-up a kernel compiled on this machine for the first time can take most of the row)
    assert il["split"]["graph"] > 0.002 and il["split"]["render"] > 0.002
    # PPO-f observes the particles and has no dynamics target: only the goals' graphs are rendered
    assert f["split"]["graph"] < il["split"]["graph"] and f["split"]["render"] < il["split"]["render"]


@pytest.mark.parametrize("args, says", [
    (["--methods", "nope"], "unknown method"),
    (["--envs", "0"], "batch sizes"),
    (["--iterations", "0"], "iterations"),
    (["--baseline-commit", "not-a-commit-xyz"], "not a commit"),
])
def test_bench_learn_refuses_bad_arguments(args, says, capsys):
    assert main(["bench", "learn", "--methods", "ppo-he", "--envs", "1", *args]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1


def test_baseline_commit_trains_both_checkouts_alike_and_leaves_no_worktree():
    import subprocess

    from dgform.cli.bench.learn import _check_commit, baseline_speedup

    out = baseline_speedup("HEAD", env_steps=2400, repeats=1)
    assert out["commit"] == "HEAD" and out["repeats"] == 1
    assert out["baseline_env_steps_per_s"] > 0 and out["current_env_steps_per_s"] > 0
    assert out["speedup_vs_baseline"] == pytest.approx(out["current_env_steps_per_s"] / out["baseline_env_steps_per_s"])
    assert 0.5 < out["speedup_vs_baseline"] < 2.0  # the same code on both sides
    worktrees = subprocess.run(["git", "-C", str(_check_commit("HEAD")), "worktree", "list"], capture_output=True,
                               text=True, check=True).stdout
    assert "dgform-baseline-" not in worktrees

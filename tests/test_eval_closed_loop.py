"""``dgform eval --closed-loop``: a model-based checkpoint acts on every step's observation instead of
executing the horizon its dynamics imagined, so a user can see what the open-loop plan costs it."""

import json
from pathlib import Path

import pytest

from dgform.cli.main import main
from dgform.learn import rollout

SHIPPED = Path(__file__).resolve().parents[1] / "demos" / "checkpoints" / "dgform-il-quick.pt"


def _eval(capsys, *extra: str) -> dict:
    assert main(["eval", "--checkpoint", str(SHIPPED), "--scenes", "1", "--rollouts", "1", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_closed_loop_never_imagines_and_acts_differently(taichi_cpu, capsys, monkeypatch):
    open_loop = _eval(capsys)
    assert open_loop["closed_loop"] is False

    def no_imagining(*args, **kwargs):
        raise AssertionError("a closed-loop policy must not execute an imagined horizon")

    monkeypatch.setattr(rollout, "imagine", no_imagining)
    closed = _eval(capsys, "--closed-loop")
    assert closed["closed_loop"] is True and closed["algo"].endswith("(closed loop)")
    assert closed["shape_iou"]["mean"] != pytest.approx(open_loop["shape_iou"]["mean"], abs=1e-9)
    with pytest.raises(AssertionError, match="imagined"):
        _eval(capsys)

"""Rerun recordings of the deployment loop: written atomically, readable, one step per waypoint."""

from __future__ import annotations

import re

import numpy as np
import pytest

from dgform.learn.evaluate import InferenceResult, RolloutRecord
from dgform.graph.rerun_log import record_inference


def _result(K=2, H=5) -> InferenceResult:
    rng = np.random.default_rng(0)
    res = InferenceResult("dgform-il", rng.normal(size=(9, 4)))
    for k in range(K):
        ok = np.ones(H, bool)
        ok[1] = False  # a frame whose graph failed: nothing observed is logged for it
        res.rollouts.append(RolloutRecord(rng.normal(size=(H, 2, 7)), rng.normal(size=(H, 9, 4)),
                                          rng.normal(size=(H, 9, 4)), ok, rng.normal(size=(9, 4)),
                                          {"reward": 1.0 + k, "binary_iou": 0.4, "prediction_error_m": None}))
    return res


def _rows(summary: str, entity: str) -> int:
    m = re.search(rf"^{re.escape(entity)} rows=(\d+)", summary, re.M)
    return int(m.group(1)) if m else 0


def test_recording_holds_every_step_and_rollout(tmp_path):
    from rerun.chunk import RrdReader

    path = record_inference(_result(K=2, H=5), tmp_path / "rollouts.rrd")
    assert path.exists() and not list(tmp_path.glob(".*tmp"))
    summary = str(RrdReader(path).store().summary())
    assert _rows(summary, "/board/pin") == 10
    assert _rows(summary, "/board/predicted/nodes") == 10
    assert _rows(summary, "/board/observed/nodes") == 8  # the two failed frames are skipped
    assert _rows(summary, "/metrics/reward") == 2
    assert _rows(summary, "/metrics/prediction_error_m") == 0  # None is not logged


def test_infer_cli_refuses_a_wrong_suffix(tmp_path):
    from dgform.core.errors import InputError
    from dgform.cli.learn import Infer

    with pytest.raises(InputError, match="rrd"):
        Infer(record=tmp_path / "x.txt").run()

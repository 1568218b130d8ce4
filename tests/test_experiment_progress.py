"""``dgform experiment``'s progress: off a terminal one line per change (the Ray loop polls every
second, which used to print "[ 16.7%] 1/6 runs done" hundreds of times); on a terminal a bar redrawn
in place; a cancel still stops the runs in flight."""

from __future__ import annotations

import io
import sys
import types

import pytest

from dgform.core.errors import Cancelled
from dgform.learn.experiment import ExperimentConfig, _run_all, experiment_progress
from dgform.core.progress import Progress


class FakeRay(types.ModuleType):
    """Ray's calls ``_run_all`` makes, with runs that finish after ``polls`` one-second waits each."""

    def __init__(self, polls: int):
        super().__init__("ray")
        self.polls, self.waits, self.cancelled = polls, 0, []
        self.exceptions = types.SimpleNamespace(RayTaskError=RuntimeError)

    def is_initialized(self):
        return True

    def remote(self, **_):
        return lambda fn: types.SimpleNamespace(remote=lambda spec, *a: ("ref", spec))

    def wait(self, pending, num_returns, timeout):
        self.waits += 1
        if self.waits % self.polls == 0:
            return pending[:1], pending[1:]
        return [], pending

    def get(self, ref):
        return {"spec": ref[1]}

    def cancel(self, ref, force):
        self.cancelled.append(ref)


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_one_line_per_change(monkeypatch):
    fake = FakeRay(polls=100)
    monkeypatch.setitem(sys.modules, "ray", fake)
    err = io.StringIO()
    results = _run_all(["a", "b", "c"], ExperimentConfig(), experiment_progress(err))
    assert [r[1]["spec"] for r in results] == ["a", "b", "c"]
    assert fake.waits == 300  # the loop really polled hundreds of times
    assert err.getvalue().splitlines() == ["[  0.0%] 0/3 runs done", "[ 33.3%] 1/3 runs done",
                                           "[ 66.7%] 2/3 runs done", "[100.0%] 3/3 runs done"]


def test_the_ray_loop_reports_each_change_once(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", FakeRay(polls=100))
    calls = []
    _run_all(["a", "b", "c"], ExperimentConfig(), Progress(lambda f, m: calls.append(m)))
    assert calls == ["0/3 runs done", "1/3 runs done", "2/3 runs done", "3/3 runs done"]


def test_the_line_printer_skips_repeats_but_not_changes():
    err = io.StringIO()
    p = experiment_progress(err)
    for done in (0, 0, 0, 1, 1, 2, 2, 2):
        p.update(done, 2, f"{done}/2 runs done")
    p.update(2, 2, "writing the table")
    assert len(err.getvalue().splitlines()) == 4


def test_on_a_terminal_a_bar_redrawn_in_place(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", FakeRay(polls=50))
    tty = Tty()
    _run_all(["a", "b"], ExperimentConfig(), experiment_progress(tty))
    out = tty.getvalue()
    assert "\r" in out and "2/2 runs done" in out and "100.0%" in out
    assert out.count("\n") <= 1  # redrawn in place; one newline when the bar closes


def test_cancel_while_runs_are_in_flight_cancels_them(monkeypatch):
    fake = FakeRay(polls=1000)
    monkeypatch.setitem(sys.modules, "ray", fake)
    progress = experiment_progress(io.StringIO())
    polls = []

    def cancel_on_tenth_poll(*a, **k):
        polls.append(1)
        if len(polls) == 10:
            progress.cancel()
        return [], a[0]

    fake.wait = cancel_on_tenth_poll
    with pytest.raises(Cancelled):
        _run_all(["a", "b"], ExperimentConfig(), progress)
    assert len(polls) == 10 and fake.cancelled == [("ref", "a"), ("ref", "b")]

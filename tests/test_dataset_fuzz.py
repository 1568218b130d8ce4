"""Property test: a damaged demonstration file loads as a valid Demo or raises InputError, never else."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dgform.demos.dataset import DemoRecord, list_demos, load_demo, write_demo
from dgform.core.errors import InputError


@pytest.fixture(scope="module")
def demo_bytes(tmp_path_factory) -> bytes:
    n = 10
    rng = np.random.default_rng(0)
    handles = np.zeros((n, 2, 7))
    handles[..., 3] = 1.0
    rec = DemoRecord(np.arange(n) / 15.0, rng.normal(size=(n, 9, 4)), rng.normal(size=(n, 9, 3)),
                     np.ones(n, bool), [""] * n, np.zeros(n), handles, [(0, n)], {0: b"\xff\xd8x"}, {})
    return write_demo(tmp_path_factory.mktemp("demo") / "d", rec).read_bytes()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=6),
       st.floats(0.1, 1.0))
def test_damaged_demo_file(tmp_path_factory, demo_bytes, flips, keep):
    data = bytearray(demo_bytes[: max(1, int(keep * len(demo_bytes)))])
    for pos, value in flips:
        data[int(pos * (len(data) - 1))] = value
    root = tmp_path_factory.mktemp("bad")
    (root / "d.mcap").write_bytes(bytes(data))
    try:
        demo = load_demo(root / "d")
    except InputError as e:
        assert "d.mcap" in str(e)
        assert list_demos(root)[0].status == "error"
        return
    T = demo.frames
    assert demo.graph.obj.shape == (T, 9, 4) and demo.graph.manip.shape == (T, 2, 7)
    assert np.all(np.isfinite(demo.graph.obj)) and np.all(np.isfinite(demo.graph.manip))

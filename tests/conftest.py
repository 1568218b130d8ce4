"""Shared fixtures: one Taichi init per test session (kernels compile once and are reused)."""

from __future__ import annotations

import pytest

from dgform.runtime import init_taichi


@pytest.fixture(scope="session")
def taichi_cpu() -> str:
    return init_taichi("cpu")

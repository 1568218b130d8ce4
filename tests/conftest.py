"""Shared fixtures: one Taichi init per test session (kernels compile once and are reused)."""

from __future__ import annotations

import pytest

from dgform.core.runtime import init_taichi


@pytest.fixture(scope="session")
def taichi_cpu() -> str:
    return init_taichi("cpu")


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

"""Process-wide runtime choices: the Taichi arch (initialised once, never at import) and torch device."""

from __future__ import annotations

import contextlib
import sys
import threading
from typing import Literal

Arch = Literal["cpu", "cuda"]

_lock = threading.Lock()
_taichi_arch: str | None = None


def init_taichi(arch: Arch = "cpu", *, debug: bool = False, threads: int | None = None) -> str:
    """Initialise Taichi once for this process and return the arch in use.

    Later calls with the same arch are free; asking for another arch after init is an error,
    because Taichi fields and kernels compiled for one arch cannot be moved to another.
    ``threads`` caps Taichi's CPU threads (parallel experiment runs get one core each).
    """
    global _taichi_arch
    with _lock:
        if _taichi_arch is not None:
            if arch != _taichi_arch:
                raise RuntimeError(f"Taichi already initialised on {_taichi_arch!r}; cannot switch to {arch!r}")
            return _taichi_arch
        # Taichi prints its banner on stdout; keep stdout for `--json` output alone.
        with contextlib.redirect_stdout(sys.stderr):
            import taichi as ti

            ti_arch = {"cpu": ti.cpu, "cuda": ti.cuda}[arch]
            extra = {"cpu_max_num_threads": threads} if threads else {}
            ti.init(arch=ti_arch, debug=debug, default_fp=ti.f32, fast_math=True,
                    offline_cache=True, log_level=ti.WARN, **extra)
        _taichi_arch = arch
        return arch


def taichi_arch() -> str | None:
    return _taichi_arch


def torch_device(name: str = "cpu"):
    import torch

    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("torch device 'cuda' was asked for but CUDA is not available")
    return torch.device(name)

"""Progress reporting and cancellation for long jobs (training, import, evaluation, planning).

A job receives a ``Progress``; the CLI passes one that prints, the app one that drives a progress bar
and a cancel button. Jobs call ``progress.update(done, total, message)``, which raises ``Cancelled``
once the user asked to stop.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from dgform.core.errors import Cancelled

Listener = Callable[[float, str], None]


@dataclass
class Progress:
    listener: Listener | None = None
    _cancel: threading.Event = field(default_factory=threading.Event)

    def update(self, done: float, total: float, message: str = "") -> None:
        if self._cancel.is_set():
            raise Cancelled(message or "cancelled")
        if self.listener is not None:
            self.listener(min(1.0, done / total) if total else 1.0, message)

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()


def stderr_progress(min_interval_s: float = 0.5) -> Progress:
    """A Progress that prints a line to stderr at most every ``min_interval_s`` (stdout stays JSON)."""
    last = [0.0]

    def show(fraction: float, message: str) -> None:
        now = time.monotonic()
        if now - last[0] >= min_interval_s or fraction >= 1.0:
            last[0] = now
            print(f"[{fraction * 100:5.1f}%] {message}", file=sys.stderr, flush=True)

    return Progress(show)


def silent() -> Progress:
    return Progress(None)

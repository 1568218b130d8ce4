"""The live view: a running simulation drawn in the browser at a fixed frame rate, whatever its step rate.

An action step runs ``cfg.substeps`` MPM substeps (10 on ``quick``, 19 on ``paper``); drawing once
per step ties what the user sees to how fast steps go, and drawing every step costs more than the
step itself on ``quick``. Instead a job passes ``LiveView.hook(env)`` to ``DoughEnv.step``: after
every substep it asks whether a frame is due (``1 / fps`` since the last one) and only then copies
the dough and draws it (dough, pin, graph overlay). So each frame the browser gets is a new
simulator state, between steps or at their end, and a fast simulator is shown at ``fps`` while a
slow one (``paper``, a loaded machine) is shown at every state it can draw. A frame's messages go
out together (``viser``'s ``atomic``), as one websocket message. An episode run by the task's loop
(``dgform.task.episode``) steps a ``LiveEnv``, which passes the hook for it.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import viser

from app.viser_compat import SendQueue

LIVE_FPS = 30.0
"""Frames per second the live view draws at most (the browser has 60 Hz; 30 keeps the drawing cost,
mostly the graph overlay's render + extraction, well under the simulator's share of the CPU)."""
SEND_WAIT_S = 0.05
"""How long a frame waits for viser to take it before the simulator goes on regardless."""
STALL_S = 0.5
"""Draw anyway when viser has not taken the last frame for this long (a client that reads slowly)."""


class LiveView:
    def __init__(self, server: viser.ViserServer, draw: Callable[[np.ndarray, np.ndarray], None],
                 fps: float = LIVE_FPS):
        self.server = server
        self.draw = draw
        """Draws one state: particles [N, 3] and handles [2, 7]."""
        self.period_s = 1.0 / fps
        self.frames = 0
        """Frames drawn so far (each a simulator state not drawn before)."""
        self._last = -np.inf
        self._queue = SendQueue(server)
        self._mark: int | None = None
        """The id of the last frame's last message."""
        self._end_shown = True  # whether the last state a hook saw (or was shown) is on screen

    def due(self) -> bool:
        """A frame is due ``1 / fps`` after the last one, once viser has taken that one to send: a newer
        frame queued before would replace it unsent (viser keeps only the latest of each update)."""
        now = time.monotonic()
        return now - self._last >= self.period_s and (self._taken() or now - self._last > STALL_S)

    def show(self, particles: np.ndarray, handles: np.ndarray) -> None:
        """Draw one state now, its messages as one websocket message."""
        self._last = time.monotonic()
        with self.server.atomic():
            self.draw(particles, handles)
        self._mark = self._queue.last_id()
        self.server.flush()  # send it now, not after viser's 1/60 s window
        # Wait (GIL released) until viser's event loop has taken the frame: the simulator holds the GIL
        # through its kernels, so otherwise the sender gets it only in 5 ms switch intervals, turn by
        # turn of its loop, and the next frame would replace this one unsent.
        deadline = self._last + SEND_WAIT_S
        while not self._taken() and time.monotonic() < deadline:
            time.sleep(0.0005)
        self.frames += 1
        self._end_shown = True

    def _taken(self) -> bool:
        """Whether every connected client's sender has read the last frame's messages."""
        return self._mark is None or self._queue.sent(self._mark)

    def hook(self, env) -> Callable[[int, int], None]:
        """``on_substep`` for one ``env.step`` (env 0 is drawn); call it right before the step. The pin
        between steps is drawn where the solver has it: moved evenly over the substeps."""
        before = env.handle_poses()[0]

        def on_substep(done: int, n: int) -> None:
            if not self.due():
                self._end_shown = False
                return
            after = env.handle_poses()[0]
            f = done / n
            handles = after.copy()
            handles[:, :3] = (1.0 - f) * before[:, :3] + f * after[:, :3]
            self.show(env.particles()[0], handles)

        return on_substep

    def finish(self, env) -> None:
        """Draw the env's current state unless it is already on screen (the end of a run)."""
        if not self._end_shown:
            self.show(env.particles()[0], env.handle_poses()[0])


class LiveEnv:
    """A ``DoughEnv`` whose every ``step`` is drawn live, between and at the end of its substeps, and
    runs under ``lock`` (the one of ``StudioState``: GUI callbacks get in between steps). Everything
    else is the env's own, so ``dgform.task.world.World`` can step it like the env itself."""

    def __init__(self, env, live: LiveView, lock: threading.RLock):
        self._env, self._live, self._lock = env, live, lock

    def step(self, handle_targets: np.ndarray) -> np.ndarray:
        with self._lock:
            return self._env.step(handle_targets, on_substep=self._live.hook(self._env))

    def __getattr__(self, name: str):
        return getattr(self._env, name)

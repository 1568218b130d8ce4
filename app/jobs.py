"""Run one long job at a time off viser's callback threads, with a progress bar and a cancel button.

Callbacks only call ``JobRunner.start``; the work runs on a worker thread with a
``dgform.core.progress.Progress`` wired to the GUI. Errors become notifications (bad input shows the
file and place from ``InputError``); the server keeps serving whatever a job raises.
"""

from __future__ import annotations

import threading
import traceback
from typing import Callable

import viser

from dgform.core.errors import Cancelled, InputError
from dgform.core.progress import Progress

JobFn = Callable[[Progress], str | None]


def notify_all(server: viser.ViserServer, title: str, body: str, colour: str | None = None) -> None:
    for client in server.get_clients().values():
        client.add_notification(title, body, auto_close_seconds=8.0, color=colour)


class JobRunner:
    def __init__(self, server: viser.ViserServer):
        self._server = server
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._progress: Progress | None = None
        self.last_error: str | None = None
        self.last_result: str | None = None
        with server.gui.add_folder("Job", order=1000):
            self._status = server.gui.add_markdown("Idle.")
            self._bar = server.gui.add_progress_bar(0.0, animated=False)
            self._cancel = server.gui.add_button("Cancel job", color="red", disabled=True)
        self._cancel.on_click(lambda _: self.cancel())

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._thread is not None and self._thread.is_alive()

    def start(self, name: str, fn: JobFn) -> bool:
        """Start ``fn`` on a worker thread; returns False (and says so) when another job runs."""
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                notify_all(self._server, "Busy", "Another job is running; cancel it or wait.", "yellow")
                return False
            self._progress = Progress(lambda f, msg: self._show(name, f, msg))
            self._thread = threading.Thread(target=self._run, args=(name, fn, self._progress), daemon=True,
                                            name=f"job:{name}")
            self._cancel.disabled = False
            self._status.content = f"**{name}**: starting"
            self._thread.start()
            return True

    def cancel(self) -> None:
        with self._lock:
            if self._progress is not None:
                self._progress.cancel()

    def wait(self, timeout: float | None = None) -> None:
        thread = self._thread
        if thread is not None:
            thread.join(timeout)

    def _show(self, name: str, fraction: float, message: str) -> None:
        self._bar.value = 100.0 * fraction
        self._status.content = f"**{name}**: {message}"

    def _run(self, name: str, fn: JobFn, progress: Progress) -> None:
        try:
            result = fn(progress)
            self.last_result = result or f"{name} done"
            self.last_error = None
            self._status.content = f"**{name}**: {self.last_result}"
            self._bar.value = 100.0
        except Cancelled:
            self._status.content = f"**{name}**: cancelled"
        except InputError as e:
            self.last_error = str(e)
            self._status.content = f"**{name}** failed: {e}"
            notify_all(self._server, f"{name}: bad input", str(e), "red")
        except Exception as e:  # a job's bug must not take the server down
            self.last_error = f"{type(e).__name__}: {e}"
            traceback.print_exc()
            self._status.content = f"**{name}** failed: {self.last_error}"
            notify_all(self._server, f"{name} failed", self.last_error, "red")
        finally:
            self._cancel.disabled = True

"""``dgform serve``: start the browser app (same as ``python server.py``)."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from dgform.command import Command, CommandResult


@dataclass
class Serve(Command):
    """Start the browser app (viser) on HOST:PORT."""

    host: str = "127.0.0.1"
    port: int = 8080
    arch: str = "cpu"
    """Taichi arch for the simulator: cpu or cuda."""
    demos: str | None = None
    """Folder of demonstration datasets to browse (default: the repository's demos/)."""

    def run(self) -> CommandResult:
        # The app depends on dgform, never the reverse: it is looked up by name only when serving.
        app_main = importlib.import_module("app.main")
        app_main.serve(host=self.host, port=self.port, arch=self.arch, demos=self.demos or app_main.DEMOS)
        return CommandResult({"host": self.host, "port": self.port}, "server stopped")

"""``dgform serve`` (and ``python server.py``): start the browser app.

The library never imports the app: this command reaches ``dgform``'s CLI as a plugin, through the
``dgform.commands`` entry point that pyproject.toml declares (see ``dgform.cli.main.plugin_commands``).
It stays light to import (the CLI loads it on every call); viser and the studio load when it runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dgform.cli.command import Command, CommandResult


@dataclass
class Serve(Command):
    """Start the browser app (viser) on HOST:PORT. All browsers connected share one studio state."""

    host: str = "127.0.0.1"
    """Any host other than loopback warns and requires the token printed in the URL."""
    port: int = 8080
    arch: str = "cpu"
    """Taichi arch for the simulator: cpu or cuda."""
    demos: Path | None = None
    """Folder of demonstration datasets to browse (default: ./demos)."""
    allow_origin: tuple[str, ...] = ()
    """Web origins besides the app's own whose pages may connect, e.g. http://lab-pc:8080 (their host
    names are also accepted in requests' Host headers)."""
    no_auth: bool = False
    """Serve a non-loopback host without the token (anyone on the network can use the studio)."""
    import_root: tuple[Path, ...] = ()
    """Folders the browser may import captures from (default: the current directory and your home);
    every file of a capture folder must lie inside that folder (symlinks resolved)."""

    def run(self) -> CommandResult:
        from app.main import serve

        serve(host=self.host, port=self.port, arch=self.arch, demos=self.demos, allow_origins=self.allow_origin,
              auth=not self.no_auth, import_roots=self.import_root or None)
        return CommandResult({"host": self.host, "port": self.port}, "server stopped")

"""Entry point of the browser app: ``serve()`` builds the studio on a guarded viser server and blocks.

``demos/`` and ``runs/`` are the current directory's, as for the CLI. The server refuses requests
for host names it does not serve, cross-origin websockets (``app.handshake``), and GUI messages
outside what an element offers: out-of-range values, clicks and holds on disabled elements, uploads
to anything but an upload button (``app.gui_guard``); served beyond loopback it needs the token it
prints. docs/security.md describes the whole model.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import viser

from app import gui_guard, viser_compat
from app.handshake import Access, is_loopback
from app.studio import Studio


def make_server(host: str = "127.0.0.1", port: int = 8080, allow_origins: tuple[str, ...] = (),
                auth: bool = True) -> tuple[viser.ViserServer, Access]:
    """A viser server with the handshake and GUI-value guards in place."""
    access = Access.for_host(host, allow_origins, auth)
    with viser_compat.requests_checked(access.wrap):
        server = viser.ViserServer(host=host, port=port, label="DGform Studio")
    gui_guard.install(server)
    return server, access


def build(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu", demos: str | Path | None = None,
          runs: str | Path | None = None, allow_origins: tuple[str, ...] = (), auth: bool = True,
          import_roots: tuple[str | Path, ...] | None = None) -> Studio:
    server, access = make_server(host, port, allow_origins, auth)
    roots = tuple(Path(r) for r in import_roots) if import_roots is not None else (Path.cwd(), Path.home())
    return Studio(server, arch=arch, demos_root=Path(demos or Path.cwd() / "demos"),
                  runs_root=Path(runs or Path.cwd() / "runs"), import_roots=roots, access=access)


def url(studio: Studio, host: str) -> str:
    # viser moves to the next free port when the asked one is taken: the URL has the one in use
    shown = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    token = studio.access.token
    return f"http://{shown}:{studio.server.get_port()}/" + (f"?token={token}" if token else "")


def serve(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu", demos: str | Path | None = None,
          allow_origins: tuple[str, ...] = (), auth: bool = True,
          import_roots: tuple[str | Path, ...] | None = None) -> None:
    """Serve until SIGINT/SIGTERM (both arrive as KeyboardInterrupt), then cancel the running job
    (a training child stops with its run folder resumable) and stop the server."""
    if not is_loopback(host):
        print(f"warning: serving on {host}: anyone who can reach this machine on port {port} can use the "
              "studio (browse demos, train, import files)" +
              (", and authentication is off (--no-auth)" if not auth else "; they need the token in the URL"),
              file=sys.stderr, flush=True)
    studio = build(host, port, arch, demos, None, allow_origins, auth, import_roots)
    print(f"DGform Studio on {url(studio, host)}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        studio.shutdown()

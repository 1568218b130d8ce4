"""Entry point of the browser app: ``serve()`` builds the studio on a viser server and blocks."""

from __future__ import annotations

import time

import viser

from app.studio import Studio


def build(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu") -> Studio:
    server = viser.ViserServer(host=host, port=port, label="DGform Studio")
    return Studio(server, arch=arch)


def serve(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu") -> None:
    studio = build(host, port, arch)
    print(f"DGform Studio on http://{host}:{port}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        studio.server.stop()

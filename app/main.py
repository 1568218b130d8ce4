"""Entry point of the browser app: ``serve()`` builds the studio on a viser server and blocks."""

from __future__ import annotations

import time
from pathlib import Path

import viser

from app.studio import Studio

ROOT = Path(__file__).resolve().parents[1]
DEMOS = ROOT / "demos"
RUNS = ROOT / "runs"


def build(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu", demos: str | Path = DEMOS) -> Studio:
    server = viser.ViserServer(host=host, port=port, label="DGform Studio")
    return Studio(server, arch=arch, demos_root=Path(demos), runs_root=RUNS)


def serve(host: str = "127.0.0.1", port: int = 8080, arch: str = "cpu", demos: str | Path = DEMOS) -> None:
    studio = build(host, port, arch, demos)
    # viser moves to the next free port when the asked one is taken: print the one in use
    print(f"DGform Studio on http://{host}:{studio.server.get_port()}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        studio.server.stop()

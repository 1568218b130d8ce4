"""``python server.py [--host H] [--port P]`` is ``dgform serve``: the DGform Studio browser app."""

import tyro

from dgform.serve_command import Serve

if __name__ == "__main__":
    tyro.cli(Serve).run()

"""``python server.py [--host H] [--port P] ...`` is ``dgform serve``: the DGform Studio browser app.

It takes the command from the app itself, so it works from a checkout whether or not the project is
installed (``dgform serve`` finds the same command through its entry point)."""

import sys

from app.serve_command import Serve
from dgform.cli.main import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], Serve))

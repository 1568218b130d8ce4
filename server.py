"""``python server.py [--host H] [--port P] ...`` is ``dgform serve``: the DGform Studio browser app."""

import sys

from dgform.cli import main

if __name__ == "__main__":
    sys.exit(main(["serve", *sys.argv[1:]]))

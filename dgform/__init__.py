"""DGform Studio library: simulator, graphs, demonstrations, learning, planning and robot.

Nothing under this package imports viser; the browser app lives in ``app/``.
"""

__version__ = "0.1.0"

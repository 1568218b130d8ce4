"""What every panel is given: the studio's shared parts, built before any panel (``app.studio``).

A panel knows this context and nothing of the other panels: what one changes that others show goes
through ``StudioState`` (the picked checkpoint, the last episode) or a ``Signal`` here (a new
demonstration on disk), so panels can be built in any order. Nothing here imports a panel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import viser

from app.jobs import JobRunner
from app.live import LiveView
from app.sim_view import SimView
from app.state import StudioState

if TYPE_CHECKING:
    from dgform.robot.curi import CuriScene
    from dgform.task.planners.sampling import SamplingPlanner


class Signal:
    """Something happened that other panels react to: they ``connect`` a handler, the changer ``emit``s."""

    def __init__(self) -> None:
        self._handlers: list[Callable[[], None]] = []

    def connect(self, handler: Callable[[], None]) -> None:
        self._handlers.append(handler)

    def emit(self) -> None:
        for handler in list(self._handlers):
            handler()


@dataclass
class Paths:
    demos: Path
    """The demonstrations folder: browsed, recorded and imported into; Bi-RP's model learns from it."""
    runs: Path
    """Where training runs go (their checkpoints are listed for inference)."""
    imports: tuple[Path, ...]
    """The folders the browser may import captures from."""


@dataclass
class StudioContext:
    server: viser.ViserServer
    state: StudioState
    jobs: JobRunner
    paths: Paths
    sim: SimView
    """The simulator and the scene layers drawing it: ``make_env``, ``set_goal``, ``show_frame``, ..."""
    live: LiveView
    curi: CuriScene
    """The robot: the robot panel poses and drives it, teleoperation records through its head camera."""
    planners: dict[str, SamplingPlanner]
    """Per preset, the sampling planner of the Inference panel (privileged: the true state)."""
    demos_changed: Signal = field(default_factory=Signal)
    """A demonstration was saved (recorded or imported) under ``paths.demos``."""

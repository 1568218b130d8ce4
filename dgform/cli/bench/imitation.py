"""CLI: ``dgform bench imitation``: how close the policy network gets to the expert by imitation alone
(``dgform.learn.cloning``)."""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.learn.cloning import CloningStudy, imitation_ceiling


@dataclass
class BenchImitation(Command, CloningStudy):
    """Behaviour cloning of the graph-reading expert by the policy network, closed loop beside the expert."""

    def run(self) -> CommandResult:
        t0 = time.perf_counter()
        data = {k: v for k, v in dataclasses.asdict(self).items() if k != "json"}
        data.update(imitation_ceiling(self), wall_s=time.perf_counter() - t0, load_avg=os.getloadavg()[0])
        head = {k: data[k] for k in ("best_binary_iou", "best_over_expert", "wall_s")}
        head["expert_binary_iou"] = data["expert"]["binary_iou"]
        return CommandResult(data, summary_lines("dgform bench imitation (behaviour cloning vs the expert)", head))


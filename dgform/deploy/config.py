"""The deployment loop's settings, apart from ``dgform.deploy.loop`` so the CLI reads its defaults without
loading the loop (torch, MuJoCo, the simulator)."""

from __future__ import annotations

from dataclasses import dataclass

from dgform.core.errors import InputError
from dgform.core.rig import FromRig, rig_field


@dataclass(frozen=True)
class DeployConfig(FromRig):
    rollouts: int = 5                  # the paper's real-robot experiment
    points: int = 10_000               # 1 kHz plan points per rollout (paper: 50 waypoints -> 10,000)
    rate_hz: float = rig_field(lambda rig: rig.control_rate_hz)   # CURI's control loop
    camera_width: int = 640            # simulated head camera (the ZED's field of view at 16:9)
    camera_height: int = 360
    frame_stride: int = 1              # recordings: rollout k reads frame k * frame_stride

    def __post_init__(self) -> None:
        if self.rollouts < 1 or self.points < 2 or self.rate_hz <= 0 or self.frame_stride < 1:
            raise InputError("dgform deploy", "--rollouts/--points/--rate/--frame-stride",
                             "need rollouts >= 1, points >= 2, rate > 0 and frame_stride >= 1")

"""The one rig description: the physical set-up that the simulator, renderer, importer, planner, robot
and task all share (the paper's Fig. 2): the rolling pin, the dough and the board on the table, the
control rate and CURI's joint groups.

Each number is written here once. A config that needs one declares the field with ``rig_field`` and
derives from ``FromRig``: its default then comes from ``RIG`` and ``Config.from_rig(rig)`` builds it
from another rig, so a different pin or dough changes every config together.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Self

from dgform.core.errors import require

HANDS = ("left", "right")
"""The two hands, in the order of every per-hand array (handle poses, arms)."""


@dataclass(frozen=True)
class Rig:
    pin_radius_m: float = 0.03
    pin_length_m: float = 0.30
    """Distance between the two handles, which sit at -+ length / 2 along the pin's axis."""
    dough_box_m: tuple[float, float, float] = (0.3, 0.3, 0.1)
    """PlasticineLab's initial dough: a box (x, y, height) at the board centre; its volume is kept."""
    board_size_m: tuple[float, float] = (0.8, 0.6)
    """The board's x and y extent, centred on the board frame's origin."""
    control_rate_hz: float = 1000.0
    """CURI's 1 kHz control loop: the plan's rate and the MuJoCo step."""
    torso_joints: tuple[str, ...] = ("torso_joint1", "torso_joint2", "torso_joint3")
    head_joints: tuple[str, ...] = ("head_joint1", "head_joint2")
    arm_joints: tuple[tuple[str, ...], ...] = tuple(tuple(f"{h}_joint{i}" for i in range(1, 8)) for h in HANDS)
    """One tuple per hand (``HANDS`` order), shoulder to wrist."""

    def __post_init__(self) -> None:
        o = "Rig"
        for name in ("pin_radius_m", "pin_length_m", "control_rate_hz"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, o, name, f"must be finite and > 0, got {value}")
        for name, n in (("dough_box_m", 3), ("board_size_m", 2)):
            size = getattr(self, name)
            require(len(size) == n and all(math.isfinite(s) and s > 0 for s in size), o, name,
                    f"must be {n} finite sizes > 0, got {size}")
        require(len(self.arm_joints) == len(HANDS) and len({len(a) for a in self.arm_joints}) == 1, o,
                "arm_joints", f"must name one arm per hand ({', '.join(HANDS)}), all of one length")

    @property
    def pin_half_length_m(self) -> float:
        return self.pin_length_m / 2

    @property
    def dough_volume_m3(self) -> float:
        return math.prod(self.dough_box_m)

    @property
    def pin_rest_height_m(self) -> float:
        """Height of the pin's axis when it rests on the initial dough."""
        return self.dough_box_m[2] + self.pin_radius_m

    @property
    def joint_names(self) -> tuple[str, ...]:
        """CURI's actuated joints in scene order: torso, head, then each arm."""
        return self.torso_joints + self.head_joints + sum(self.arm_joints, ())

    @property
    def torso_slice(self) -> slice:
        return slice(0, len(self.torso_joints))

    @property
    def body_slice(self) -> slice:
        """Torso and head, which hold a posture while the arms track."""
        return slice(0, len(self.torso_joints) + len(self.head_joints))

    @property
    def arm_slice(self) -> slice:
        return slice(self.body_slice.stop, len(self.joint_names))

    def split_joints(self, values):
        """A per-joint array in scene order -> (torso + head [5], arms [2, 7])."""
        return values[self.body_slice], values[self.arm_slice].reshape(len(self.arm_joints), -1)


RIG = Rig()
"""The rig of the paper's set-up: every config's default."""


def rig_field(derive: Callable[[Rig], Any]):
    """A config field whose value ``derive(rig)`` comes from the rig: ``RIG``'s by default."""
    return dataclasses.field(default_factory=lambda: derive(RIG), metadata={"rig": derive})


class FromRig:
    """For a config dataclass with ``rig_field``s: ``from_rig`` builds it from any rig."""

    @classmethod
    def from_rig(cls, rig: Rig) -> Self:
        return cls(**{f.name: f.metadata["rig"](rig) for f in dataclasses.fields(cls) if "rig" in f.metadata})

"""Goal shapes for the goal-conditioned task: a seeded distribution, held-out seeds, and ``--goal`` specs.

Every goal is a flat disc or ellipse holding the dough's volume (its thickness follows from the area).
Train and held-out goals come from disjoint seed sets, as the initial scenes do
(``dgform.sim.initial_dough.scene_seeds``), so a held-out evaluation never sees a training goal.

``--goal`` syntax (board frame, metres, degrees): ``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.core.errors import InputError, require
from dgform.sim.goals import GoalShape
from dgform.sim.initial_dough import scene_seeds


@dataclass(frozen=True)
class GoalDistribution:
    """Where goals come from. Ranges are inclusive (low, high) pairs; the defaults keep every goal on
    the simulated board and inside the pin's workspace, and 4-7 cm thick for the default dough."""

    kinds: tuple[Literal["disc", "ellipse"], ...] = ("disc", "ellipse")
    disc_radius_m: tuple[float, float] = (0.2, 0.26)
    ellipse_major_m: tuple[float, float] = (0.24, 0.3)
    ellipse_minor_m: tuple[float, float] = (0.16, 0.21)
    yaw: tuple[float, float] = (-math.pi, math.pi)
    """Ellipse orientation (rad); discs have none."""
    centre_radius_m: float = 0.08
    """Goal centres lie within this distance of the board centre (the dough starts within 7 cm of it)..."""
    max_reach_m: float = 0.36
    """...and no goal reaches farther than this from it (the simulated board's half-width is 0.406 m)."""

    def __post_init__(self) -> None:
        o = "GoalDistribution"
        require(len(self.kinds) > 0 and set(self.kinds) <= {"disc", "ellipse"}, o, "kinds",
                f"must be a non-empty subset of disc, ellipse, got {self.kinds}")
        for name in ("disc_radius_m", "ellipse_major_m", "ellipse_minor_m", "yaw"):
            lo, hi = getattr(self, name)
            require(math.isfinite(lo) and math.isfinite(hi) and lo <= hi, o, name, f"must be (low, high), got {(lo, hi)}")
        require(min(self.disc_radius_m + self.ellipse_minor_m) > 0, o, "radii", "must be > 0")
        require(self.ellipse_minor_m[1] <= self.ellipse_major_m[0], o, "ellipse_minor_m",
                "the minor radius range must lie below the major one")
        require(self.centre_radius_m >= 0, o, "centre_radius_m", "must be >= 0")
        largest = max(self.disc_radius_m[1], self.ellipse_major_m[1])
        require(largest <= self.max_reach_m, o, "max_reach_m", f"a {largest} m goal cannot fit within {self.max_reach_m} m")

    def sample(self, seed: int) -> GoalShape:
        """The goal of one seed, the same on every machine."""
        rng = np.random.default_rng([int(seed), 0x60A15])
        kind = self.kinds[int(rng.integers(len(self.kinds)))]
        if kind == "disc":
            radii = (float(rng.uniform(*self.disc_radius_m)),) * 2
        else:
            radii = (float(rng.uniform(*self.ellipse_major_m)), float(rng.uniform(*self.ellipse_minor_m)))
        yaw = float(rng.uniform(*self.yaw)) if kind == "ellipse" else 0.0
        room = min(self.centre_radius_m, self.max_reach_m - radii[0])
        r, phi = room * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
        return GoalShape(kind, centre=(r * math.cos(phi), r * math.sin(phi)), radii=radii, yaw=yaw)

    def sample_split(self, split: Literal["train", "test"], n: int, start: int = 0) -> list[GoalShape]:
        """n goals of the train or held-out seed set."""
        return [self.sample(int(s)) for s in goal_seeds(split, n, start)]

    def check(self, shape: GoalShape) -> None:
        """Raise ``InputError`` if ``shape`` lies outside what this distribution can produce (a goal a
        user sets by hand, e.g. a click in the app, must be one the policy was trained for)."""
        where = "goal"
        if shape.kind not in self.kinds:
            raise InputError(where, "kind", f"{shape.kind} goals are not in the training distribution {self.kinds}")
        reach = math.hypot(*shape.centre) + max(shape.radii)
        if reach > self.max_reach_m + 1e-9:
            raise InputError(where, "centre", f"the goal reaches {reach:.3f} m from the board centre; "
                             f"goals reach at most {self.max_reach_m} m")
        if shape.kind == "disc":
            _within(shape.radii[0], self.disc_radius_m, "radius")
        else:
            _within(max(shape.radii), self.ellipse_major_m, "major radius")
            _within(min(shape.radii), self.ellipse_minor_m, "minor radius")


def _within(value: float, lo_hi: tuple[float, float], what: str) -> None:
    lo, hi = lo_hi
    if not lo - 1e-9 <= value <= hi + 1e-9:
        raise InputError("goal", what, f"{value:.3f} m lies outside the trained range [{lo:.3f}, {hi:.3f}] m")


def goal_seeds(split: Literal["train", "test"], n: int, start: int = 0) -> np.ndarray:
    """Goal seeds of a split: the scene seed sets (train below 2^30, held-out above), drawn from a
    different stream (``sample`` mixes its own constant), so goal and scene seeds never correlate."""
    return scene_seeds(split, n, start)


def parse_goal(spec: str) -> GoalShape:
    """``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]`` -> a ``GoalShape`` (metres, degrees)."""
    where = ("--goal", spec)
    parts = spec.strip().split(":")
    kind, args = parts[0].lower(), parts[1:]
    try:
        nums = [float(a) for a in args]
    except ValueError:
        raise InputError(*where, "numbers expected after the kind, e.g. disc:0.22 or ellipse:0.28:0.18:30") from None
    if not all(math.isfinite(v) for v in nums):
        raise InputError(*where, "every number must be finite")
    if kind == "disc" and len(nums) in (1, 3):
        centre = tuple(nums[1:3]) if len(nums) == 3 else (0.0, 0.0)
        return GoalShape("disc", centre=centre, radii=(nums[0], nums[0]))
    if kind == "ellipse" and len(nums) in (3, 5):
        centre = tuple(nums[3:5]) if len(nums) == 5 else (0.0, 0.0)
        return GoalShape("ellipse", centre=centre, radii=(nums[0], nums[1]), yaw=math.radians(nums[2]))
    raise InputError(*where, "expected disc:R[:X:Y] or ellipse:A:B:YAW_DEG[:X:Y]")

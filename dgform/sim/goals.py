"""Goal shapes (a flat disc or ellipse of the dough's volume) and their simulator targets.

A ``Goal`` holds volume-conserving target particles (board frame); on the host, when asked for, the
target grid mass (the same B-spline as the simulator's P2G) and the exact Euclidean distance of
every grid node to the nearest node the target's mass reaches (``scipy.ndimage.distance_transform_edt``,
sim units). The metric kernels make both on the simulator's arch from the particles instead
(``metric_kernels``), so a new goal costs the host a sample of particles only.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import distance_transform_edt

from dgform.core.errors import InputError
from dgform.sim.config import SimConfig
from dgform.sim.units import to_sim
from dgform.sim.metrics.gridmass import grid_mass

GOAL_PARTICLE_SEED = 0x60A1


@dataclass(frozen=True)
class GoalShape:
    """A flat elliptic cylinder on the board: centre (x, y) m, radii (along its own x, y) m, yaw rad."""

    kind: Literal["disc", "ellipse"] = "disc"
    centre: tuple[float, float] = (0.0, 0.0)
    radii: tuple[float, float] = (0.2, 0.2)
    yaw: float = 0.0

    def __post_init__(self) -> None:
        o = "GoalShape"
        if self.kind not in ("disc", "ellipse"):
            raise InputError(o, "kind", f"must be 'disc' or 'ellipse', got {self.kind!r}")
        if len(self.radii) != 2 or not all(math.isfinite(r) and r > 0 for r in self.radii):
            raise InputError(o, "radii", f"must be two positive finite radii, got {self.radii}")
        if self.kind == "disc" and not math.isclose(self.radii[0], self.radii[1], rel_tol=1e-9):
            raise InputError(o, "radii", f"a disc needs equal radii, got {self.radii}")
        if len(self.centre) != 2 or not all(math.isfinite(c) for c in self.centre):
            raise InputError(o, "centre", f"must be a finite (x, y), got {self.centre}")
        if not math.isfinite(self.yaw):
            raise InputError(o, "yaw", "must be finite")

    def height(self, volume_m3: float) -> float:
        return volume_m3 / (math.pi * self.radii[0] * self.radii[1])

    def sample_particles(self, n: int, volume_m3: float, rng: np.random.Generator) -> np.ndarray:
        """n points uniform in the shape of the given volume, [n, 3] float64, board frame."""
        a, b = self.radii
        r = np.sqrt(rng.uniform(0.0, 1.0, n))
        t = rng.uniform(0.0, 2.0 * math.pi, n)
        lx, ly = a * r * np.cos(t), b * r * np.sin(t)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        z = rng.uniform(0.0, self.height(volume_m3), n)
        return np.stack([self.centre[0] + c * lx - s * ly, self.centre[1] + s * lx + c * ly, z], axis=1)


@dataclass(frozen=True, eq=False)
class Goal:
    shape: GoalShape
    volume_m3: float
    particles: np.ndarray  # [N, 3] float32, board frame, m
    p_mass: float
    cfg: SimConfig

    @functools.cached_property
    def grid_mass(self) -> np.ndarray:
        """[n, n, n] float64 target mass on the grid, sim units."""
        return grid_mass(to_sim(self.particles, self.cfg)[None], self.cfg.n_grid, self.p_mass)[0]

    @functools.cached_property
    def sdf(self) -> np.ndarray:
        """[n, n, n] float64, sim units: distance to the nearest node with target mass."""
        return distance_transform_edt(self.grid_mass <= 0.0) * self.cfg.dx

    @classmethod
    def from_shape(cls, shape: GoalShape, cfg: SimConfig, volume: float | None = None) -> "Goal":
        """Targets for a shape; ``volume`` (m^3) defaults to the configured dough volume."""
        vol = cfg.scene.volume_m3 if volume is None else float(volume)
        if not (math.isfinite(vol) and vol > 0):
            raise InputError("Goal", "volume", f"must be a positive volume in m^3, got {volume}")
        half = cfg.domain_half_m
        reach = math.hypot(*shape.centre) + max(shape.radii)
        if reach >= half:
            raise InputError("GoalShape", "radii", f"the goal reaches {reach:.3f} m from the board centre; "
                             f"the simulated board's half-width is {half:.3f} m")
        pts = shape.sample_particles(cfg.n_particles, vol, np.random.default_rng(GOAL_PARTICLE_SEED))
        p_mass = cfg.material.density * vol / cfg.m_per_unit ** 3 / cfg.n_particles
        return cls(shape=shape, volume_m3=vol, particles=pts.astype(np.float32), p_mass=p_mass, cfg=cfg)


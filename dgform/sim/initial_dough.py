"""Initial dough scenes: a seeded sampler of shapes and the particles that fill them (board frame, m).

Train and test scenes come from disjoint seed sets (``scene_seeds("train" | "test", n)``), so a
generalisation test never sees a training scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.core.errors import InputError
from dgform.sim.config import SceneConfig, ShapeKind

TEST_SEED_OFFSET = 1 << 30
"""Test scene seeds start here; train seeds lie below it."""


def scene_seeds(split: Literal["train", "test"], n: int, start: int = 0) -> np.ndarray:
    """Seeds of n scenes of a split; train seeds lie in [0, TEST_SEED_OFFSET), test seeds above."""
    if split not in ("train", "test"):
        raise InputError("scene seeds", "split", f"must be 'train' or 'test', got {split!r}")
    if start < 0 or n < 0 or start + n > TEST_SEED_OFFSET:
        raise InputError("scene seeds", "start", f"indices must lie in [0, {TEST_SEED_OFFSET})")
    return np.arange(start, start + n, dtype=np.int64) + (TEST_SEED_OFFSET if split == "test" else 0)


@dataclass(frozen=True)
class Scene:
    """One dough shape: ``size`` is (x, y, z) extents for a box, (r, r, h) for a cylinder,
    (r, r, r) for a ball; the shape sits on the board at ``centre_xy`` rotated by ``yaw``."""

    kind: ShapeKind
    size: tuple[float, float, float]
    centre_xy: tuple[float, float]
    yaw: float

    @property
    def height(self) -> float:
        return 2.0 * self.size[2] if self.kind == "ball" else self.size[2]

    def _inside(self, local: np.ndarray) -> np.ndarray:
        sx, sy, sz = self.size
        if self.kind == "box":
            return np.ones(len(local), dtype=bool)
        if self.kind == "cylinder":
            return local[:, 0] ** 2 + local[:, 1] ** 2 <= sx * sx
        return np.sum((local - np.array([0.0, 0.0, sz])) ** 2, axis=1) <= sx * sx

    def sample_particles(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points uniform in the shape, [n, 3] float64, board frame."""
        if self.kind == "box":
            half = np.array([self.size[0] / 2, self.size[1] / 2, 0.0])
            lo, hi = -half, half + np.array([0.0, 0.0, self.size[2]])
        else:
            r = self.size[0]
            lo, hi = np.array([-r, -r, 0.0]), np.array([r, r, self.height])
        chunks, have = [], 0
        while have < n:
            cand = rng.uniform(lo, hi, size=(2 * n, 3))
            cand = cand[self._inside(cand)]
            chunks.append(cand)
            have += len(cand)
        local = np.concatenate(chunks)[:n]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return local @ rot.T + np.array([self.centre_xy[0], self.centre_xy[1], 0.0])


class SceneSampler:
    """Seeded scenes of the configured volume: one seed -> one scene, on every machine."""

    def __init__(self, cfg: SceneConfig):
        self.cfg = cfg

    def sample(self, seed: int) -> Scene:
        c = self.cfg
        rng = np.random.default_rng([int(seed), 0x5CE])
        kind = c.kinds[int(rng.integers(len(c.kinds)))]
        h = float(rng.uniform(*c.height_m))
        aspect = float(rng.uniform(*c.aspect))
        centre = (float(rng.uniform(*c.centre_xy_m)), float(rng.uniform(*c.centre_xy_m)))
        yaw = float(rng.uniform(*c.yaw))
        area = c.volume_m3 / h
        if kind == "box":
            size = (math.sqrt(area * aspect), math.sqrt(area / aspect), h)
        elif kind == "cylinder":
            r = math.sqrt(area / math.pi)
            size = (r, r, h)
        else:
            r = (3.0 * c.volume_m3 / (4.0 * math.pi)) ** (1.0 / 3.0)
            size = (r, r, r)
        return Scene(kind=kind, size=size, centre_xy=centre, yaw=yaw)

    def particles(self, seed: int, n: int) -> tuple[Scene, np.ndarray]:
        scene = self.sample(seed)
        return scene, scene.sample_particles(n, np.random.default_rng([int(seed), 0xD0]))

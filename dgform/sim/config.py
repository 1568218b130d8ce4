"""Typed configuration of the dough simulator: every PlasticineLab / paper number lives here, once.

Units: the simulator works in "sim units" inside a unit cube; ``SimConfig.m_per_unit`` metres per sim
unit (default 1.0, as PlasticineLab) converts at the env boundary. Fields documented in metres are
converted by the env; fields documented in sim units are used by the kernels as they are.
Construction validates every field and raises ``InputError`` naming the bad one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from dgform.core.errors import InputError, require
from dgform.core.rig import FromRig, rig_field

ShapeKind = Literal["box", "cylinder", "ball"]
KernelKind = Literal["auto", "env_serial", "parallel"]


def _check_range(owner: str, name: str, lo_hi: tuple[float, float], lo: float = -math.inf) -> None:
    a, b = lo_hi
    require(len(lo_hi) == 2 and math.isfinite(a) and math.isfinite(b) and a <= b, owner, name,
           f"must be a finite (low, high) pair with low <= high, got {lo_hi}")
    require(a >= lo, owner, name, f"low end must be >= {lo}, got {a}")


@dataclass(frozen=True)
class MaterialConfig:
    """Fixed-corotated elasticity + von Mises plasticity on Hencky strain (PlasticineLab's dough)."""

    youngs_modulus: float = 5e3
    poisson_ratio: float = 0.2
    yield_stress: float = 50.0
    density: float = 1.0
    min_singular_value: float = 0.05
    """Singular values are clamped to at least this before taking the log (return mapping)."""

    def __post_init__(self) -> None:
        o = "MaterialConfig"
        require(self.youngs_modulus > 0, o, "youngs_modulus", "must be > 0")
        require(0.0 <= self.poisson_ratio < 0.5, o, "poisson_ratio", "must be in [0, 0.5)")
        require(self.yield_stress > 0, o, "yield_stress", "must be > 0")
        require(self.density > 0, o, "density", "must be > 0")
        require(0 < self.min_singular_value < 1, o, "min_singular_value", "must be in (0, 1)")

    @property
    def mu(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lam(self) -> float:
        nu = self.poisson_ratio
        return self.youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))


@dataclass(frozen=True)
class PinConfig(FromRig):
    """The rolling pin: a capsule with its axis horizontal, rolling without slipping.

    Per-step limits (``max_roll``, ``max_yaw``, ``max_dz``) are PlasticineLab's action scale; a
    low-level action in [-1, 1] is multiplied by them and spread evenly over the substeps.
    """

    radius_m: float = rig_field(lambda rig: rig.pin_radius_m)
    half_length_m: float = rig_field(lambda rig: rig.pin_half_length_m)
    friction: float = 0.9
    softness: float = 666.0
    """Grid nodes within about 3/softness sim units outside the surface are blended toward the pin."""
    start_depth_m: float = 0.007
    """At reset the pin's lowest point is this far below the top of the dough, centred over it."""
    max_roll: float = 0.667
    """Barrel rotation per step (rad); the pin translates max_roll * radius per step at most."""
    max_yaw: float = 0.0667
    """Rotation about the board's z axis per step (rad)."""
    max_dz_m: float = 0.005
    """Vertical motion per step (m). PlasticineLab's scale is 1 mm; at that rate a pin that starts on a
    10 cm dough needs ~30 of a 25-step horizon's steps just to reach a 7 cm goal's thickness, so no
    policy can gain much in one episode (measured: +0.02 binary IoU for the scripted stroke on random
    scenes, vs +0.19 at 5 mm; see docs/task.md, "Leverage")."""
    reset_over_dough: bool = True
    """``DoughEnv.reset_pin`` places the pin over the dough as it is now (True) or as it was when the
    scene was reset (PlasticineLab's fixed initial pose, which a flattened dough soon lies below)."""
    workspace_half_m: float = 0.3
    """The pin centre stays within |x|, |y| <= this on the board."""
    max_height_m: float = 0.4
    """The pin centre stays below this; its lowest point never goes below the board."""

    def __post_init__(self) -> None:
        o = "PinConfig"
        for name in ("radius_m", "half_length_m", "max_roll", "max_yaw", "max_dz_m",
                     "workspace_half_m", "max_height_m"):
            require(getattr(self, name) > 0, o, name, "must be > 0")
        require(self.friction >= 0, o, "friction", "must be >= 0")
        require(self.softness >= 0, o, "softness", "must be >= 0")
        require(self.start_depth_m >= 0, o, "start_depth_m", "must be >= 0")
        require(self.max_height_m > self.radius_m, o, "max_height_m", "must exceed radius_m")


@dataclass(frozen=True)
class SceneConfig(FromRig):
    """Initial dough: a shape of fixed volume with sampled kind, proportions, position and yaw.

    The volume is fixed (the dough's mass does not change between scenes), so a goal of the
    dough's volume is always reachable. Degenerate ranges (the default) give the rig's box (PlasticineLab's
    0.3 x 0.3 x 0.1 m) at the board centre; ``SceneConfig.random()`` is the generalisation set.
    """

    kinds: tuple[ShapeKind, ...] = ("box",)
    volume_m3: float = rig_field(lambda rig: rig.dough_volume_m3)
    height_m: tuple[float, float] = rig_field(lambda rig: (rig.dough_box_m[2],) * 2)
    """Box and cylinder height; a ball's size follows from the volume."""
    aspect: tuple[float, float] = rig_field(lambda rig: (rig.dough_box_m[0] / rig.dough_box_m[1],) * 2)
    """Box footprint x/y side ratio."""
    centre_xy_m: tuple[float, float] = (0.0, 0.0)
    """Range of each of the centre's x and y on the board."""
    yaw: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        o = "SceneConfig"
        require(len(self.kinds) > 0 and all(k in ("box", "cylinder", "ball") for k in self.kinds),
               o, "kinds", f"must be a non-empty subset of box, cylinder, ball, got {self.kinds}")
        require(self.volume_m3 > 0, o, "volume_m3", "must be > 0")
        _check_range(o, "height_m", self.height_m, lo=1e-3)
        _check_range(o, "aspect", self.aspect, lo=1e-2)
        _check_range(o, "centre_xy_m", self.centre_xy_m)
        _check_range(o, "yaw", self.yaw)

    @property
    def max_footprint_radius_m(self) -> float:
        """Radius of a circle around the centre that holds any sampled footprint."""
        area = self.volume_m3 / self.height_m[0]
        a = max(self.aspect[1], 1.0 / self.aspect[0])
        radii = {"box": 0.5 * math.sqrt(area * (a + 1.0 / a)), "cylinder": math.sqrt(area / math.pi),
                 "ball": (3.0 * self.volume_m3 / (4.0 * math.pi)) ** (1.0 / 3.0)}
        return max(radii[k] for k in self.kinds)

    @classmethod
    def random(cls) -> "SceneConfig":
        """Random initial states for the generalisation experiments (paper Table 2)."""
        return cls(kinds=("box", "cylinder", "ball"), height_m=(0.07, 0.13), aspect=(0.7, 1.4),
                   centre_xy_m=(-0.05, 0.05), yaw=(-math.pi, math.pi))


@dataclass(frozen=True)
class SimConfig(FromRig):
    """One simulator setup. ``SimConfig.preset("paper" | "quick")``; override with dataclasses.replace."""

    n_particles: int = 10_000
    n_grid: int = 64
    dt: float = 1e-4
    substeps: int = 19
    horizon: int = 50
    gravity: float = 30.0
    """Sim units / s^2, along -z."""
    floor_friction: float = 1.5
    bound: int = 3
    """Grid cells at each wall; the board surface z = 0 is at bound * dx."""
    m_per_unit: float = 1.0
    arch: Literal["cpu", "cuda"] = "cpu"
    kernel: KernelKind = "auto"
    """env_serial: one thread owns each env's grid (no atomics; CPU). parallel: atomics (GPU).
    auto: env_serial on cpu, parallel on cuda."""
    material: MaterialConfig = field(default_factory=MaterialConfig)
    pin: PinConfig = rig_field(PinConfig.from_rig)
    scene: SceneConfig = rig_field(SceneConfig.from_rig)

    def __post_init__(self) -> None:
        o = "SimConfig"
        require(isinstance(self.n_particles, int) and self.n_particles > 0, o, "n_particles", "must be an int > 0")
        require(isinstance(self.n_grid, int) and 16 <= self.n_grid <= 256, o, "n_grid", "must be an int in [16, 256]")
        require(0 < self.dt <= 1e-2, o, "dt", "must be in (0, 0.01]")
        require(isinstance(self.substeps, int) and self.substeps > 0, o, "substeps", "must be an int > 0")
        require(isinstance(self.horizon, int) and self.horizon > 0, o, "horizon", "must be an int > 0")
        require(self.gravity >= 0, o, "gravity", "must be >= 0")
        require(self.floor_friction >= 0, o, "floor_friction", "must be >= 0")
        require(isinstance(self.bound, int) and 2 <= self.bound < self.n_grid // 4, o, "bound",
               "must be an int >= 2 and well below n_grid")
        require(self.m_per_unit > 0, o, "m_per_unit", "must be > 0")
        require(self.arch in ("cpu", "cuda"), o, "arch", f"must be cpu or cuda, got {self.arch!r}")
        require(self.kernel in ("auto", "env_serial", "parallel"), o, "kernel",
               f"must be auto, env_serial or parallel, got {self.kernel!r}")
        # Elastic wave CFL: dt * sqrt(E / rho) must stay well below one cell.
        c = math.sqrt(self.material.youngs_modulus / self.material.density)
        require(self.dt * c * self.n_grid < 0.6, o, "dt",
               f"too large for n_grid={self.n_grid} (CFL number {self.dt * c * self.n_grid:.2f} >= 0.6)")
        half = self.domain_half_m
        extent = max(abs(c) for c in self.scene.centre_xy_m) * math.sqrt(2) + self.scene.max_footprint_radius_m
        require(extent < half, o, "scene",
               f"the dough reaches {extent:.3f} m from the board centre; the domain half-width is {half:.3f} m")
        require(self.pin.workspace_half_m < half, o, "pin",
               f"workspace_half_m {self.pin.workspace_half_m} exceeds the domain half-width {half:.3f} m")

    @property
    def dx(self) -> float:
        return 1.0 / self.n_grid

    @property
    def kernel_resolved(self) -> Literal["env_serial", "parallel"]:
        if self.kernel == "auto":
            return "env_serial" if self.arch == "cpu" else "parallel"
        return self.kernel

    @property
    def domain_half_m(self) -> float:
        """Half-width of the usable board area (inside the boundary cells), metres."""
        return (0.5 - self.bound * self.dx) * self.m_per_unit

    @property
    def particle_volume_m3(self) -> float:
        return self.scene.volume_m3 / self.n_particles

    @classmethod
    def preset(cls, name: str) -> "SimConfig":
        """``paper``: PlasticineLab's Rollingpin numbers. ``quick``: small, for tests and CI."""
        if name == "paper":
            return cls()
        if name == "quick":
            # Coarser grid allows twice the time step (same CFL number); 2e-3 s per action as paper.
            return cls(n_particles=2000, n_grid=32, dt=2e-4, substeps=10, horizon=25)
        raise InputError("SimConfig", "preset", f"unknown preset {name!r} (expected 'paper' or 'quick')")

    def replace(self, **changes) -> "SimConfig":
        return dataclasses.replace(self, **changes)

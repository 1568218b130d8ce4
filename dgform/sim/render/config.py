"""The renderer's settings: the top-down observation camera and its jitter, CURI's head camera, and the
scene's look. Apart from ``rgbd`` so that the kernels take them without importing the renderer."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dgform.core.rig import FromRig, rig_field


@dataclass(frozen=True)
class CameraConfig:
    """The top-down observation camera (paper: 128 x 128 RGB-D from above) and its jitter ranges."""

    width: int = 128
    height: int = 128
    height_m: float = 1.0
    """Camera height above the board plane."""
    fov_deg: float = 50.0
    """Vertical field of view (square pixels)."""
    jitter_xy_m: float = 0.03
    """Uniform +- offset of the camera position in board x and y."""
    jitter_height_m: float = 0.1
    jitter_tilt_deg: float = 5.0
    """Uniform +- tilt of the optical axis away from straight down, about board x and y."""
    jitter_yaw_deg: float = 10.0
    """Uniform +- rotation of the image about the optical axis."""

    @property
    def meters_per_pixel(self) -> float:
        """Board-plane size of one pixel for the unjittered camera."""
        return 2.0 * self.height_m * math.tan(math.radians(self.fov_deg) / 2) / self.height


@dataclass(frozen=True)
class HeadCameraConfig:
    """CURI's head camera (a ZED 2i: 72 x 44 deg field of view at 16:9) looking at the board."""

    width: int = 640
    height: int = 360
    fov_deg: float = 44.0
    """Vertical field of view."""
    eye: tuple[float, float, float] = (0.0, -0.75, 0.65)
    """Camera position in the board frame: behind the near board edge (y < 0), above it."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    jitter_eye_m: float = 0.05
    jitter_target_m: float = 0.03


@dataclass(frozen=True)
class RenderConfig(FromRig):
    """Scene look: colours chosen so dough, board, table and pin separate cleanly in HSV."""

    board_size_m: tuple[float, float] = rig_field(lambda rig: rig.board_size_m)
    board_rgb: tuple[int, int, int] = (165, 180, 200)
    """Light grey-blue board."""
    table_rgb: tuple[int, int, int] = (95, 95, 100)
    dough_rgb: tuple[int, int, int] = (225, 190, 120)
    """Warm yellow-beige dough (HSV hue about 20 on OpenCV's 0..180 scale)."""
    pin_rgb: tuple[int, int, int] = (120, 45, 35)
    """Dark red-brown rolling pin."""
    dough_volume_m3: float = rig_field(lambda rig: rig.dough_volume_m3)
    """Volume the particles fill (the default dough), to derive their spacing from their count."""
    splat_spacing: float = 0.75
    """Sphere radius per particle as a fraction of the particle spacing (V / N)^(1/3): large enough
    that neighbours overlap into a solid surface (7.2 mm for 10k particles, 12.4 mm for 2k)."""
    splat_radius_m: float | None = None
    """Fixed sphere radius instead of the spacing rule."""

    def splat_radius(self, n_particles: int) -> float:
        if self.splat_radius_m is not None:
            return self.splat_radius_m
        return self.splat_spacing * (self.dough_volume_m3 / max(n_particles, 1)) ** (1 / 3)
    max_splat_px: int = 12
    """Cap on the splat radius in pixels (keeps close-up head-camera renders bounded)."""
    close_px: int = 1
    """Radius of the morphological closing that fills holes between splats."""
    light_dir: tuple[float, float, float] = (0.3, -0.5, 1.0)
    """Direction towards the light, board frame."""
    ambient: float = 0.55
    height_gain: float = 0.8
    """Extra brightness per metre of dough height (taller dough is a little lighter)."""
    splat_chunk: int = 8
    """Frames the NumPy renderer splats together: one vectorised pass over a few frames keeps its
    arrays in cache (a pass over a whole batch of 64 is slower)."""

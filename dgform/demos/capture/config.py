"""Every tunable of the demonstration import in one place (typed dataclasses with the defaults used).

Numbers come from the paper's setup (four board markers, two wrist marker groups, a head-mounted
ZED 2i, up to 10 rollouts) and from REFERENCE.md (Motive and ZED wrapper conventions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dgform.core.rig import FromRig, rig_field

# Motive length units -> metres.
UNIT_SCALE = {"millimeters": 1e-3, "centimeters": 1e-2, "meters": 1.0}

# ZED ROS 2 wrapper topic suffixes, newest first (wrapper >= 5.1, then <= 5.0; namespace varies).
COLOR_SUFFIXES = ("rgb/color/rect/image", "rgb/image_rect_color", "left/image_rect_color",
                  "rgb/color/rect/image/raw")
DEPTH_SUFFIXES = ("depth/depth_registered",)
INFO_SUFFIXES = ("rgb/color/rect/camera_info", "rgb/camera_info", "left/camera_info",
                 "depth/camera_info")


@dataclass
class BoardConfig:
    """How the four board markers become the board frame."""

    marker_names: tuple[str, ...] = ()
    """Four board marker names (suffix match, e.g. "Board:Marker1"); empty: find four static markers."""
    static_max_std_m: float = 0.002
    """A marker is static when its position's standard deviation stays below this."""
    rectangle_tolerance: float = 0.05
    """Largest allowed rectangle defect (diagonal mismatch / diagonal length) for auto-detection."""
    motive_up_axis: int = 1
    """Motive's world up axis (1: y-up, the default; 2: z-up) used to orient the board normal."""
    x_hint_axis: int = 0
    """Of the two long-edge directions, board +x is the one closest to this Motive axis."""


@dataclass
class WristConfig:
    """Wrist streams (rigid bodies or marker clusters) and the wrist-to-handle offsets."""

    left_name: str = "LeftWrist"
    right_name: str = "RightWrist"
    left_to_handle: tuple[float, ...] = (0.0, 0.0, -0.04, 1.0, 0.0, 0.0, 0.0)
    """Pose of the left handle in the left wrist frame (x, y, z, qw, qx, qy, qz)."""
    right_to_handle: tuple[float, ...] = (0.0, 0.0, -0.04, 1.0, 0.0, 0.0, 0.0)


@dataclass
class SyncConfig:
    """Clock alignment of the camera to the mocap (mocap_time = camera_time + offset)."""

    clock_offset_s: float = 0.0
    """Manual offset between the two streams' starts; the automatic search is centred on it."""
    auto: bool = True
    search_s: float = 1.0
    """Automatic offset search range around clock_offset_s (+-)."""
    resample_hz: float = 200.0
    window_s: float = 2.0
    """Window length of the per-window offsets whose spread is the reported residual."""
    min_signal_frames: int = 8
    """Frames that must see the pin for an automatic estimate; fewer keeps the manual offset."""


@dataclass
class RolloutConfig:
    """A rollout ends where the pin leaves the dough (lifted above the rolling height)."""

    lift_m: float = 0.012
    """The pin is off the dough when its axis is this far above its contact height on both sides."""
    lift_start_fraction: float = 0.25
    """A lift begins (and ends) where the pin is this fraction of lift_m above contact."""
    window_s: float = 1.5
    """How far before and after a frame the contact height is looked for (longer than a lift)."""
    min_duration_s: float = 0.3
    max_rollouts: int = 10


@dataclass
class RGBDConfig:
    """Per-frame processing of the RGB-D stream."""

    graph_width: int = 640
    """Frames are downscaled (integer stride) to at most this width before graph extraction (at
    320 px a tilted view's near-side crossings drift by up to 1 cm; at 640 they stay within 3 mm)."""
    graph_mode: str = "best"
    """Dough segmentation (``GraphConfig.mode``): ``height`` above the board plane, ``auto``
    learned colours, ``hsv`` the simulator's colours; ``best`` = height where a frame has depth."""
    thumbnail_width: int = 160
    thumbnail_every: int = 3
    thumbnail_quality: int = 70
    region_half_m: float = 0.25
    """Half-size of the board square around the centre where the pin's passage is looked for."""
    pin_margin_m: float = 0.02
    """A pixel is the pin (or a hand) when it is this far above the dough's top face."""
    pin_top_pixels: int = 40
    """The sync signal is the centroid of this many highest raised pixels (the pin's top)."""
    min_pin_pixels: int = 20
    """Raised pixels (at graph resolution) needed before a frame counts as seeing the pin."""
    hand_radius_m: float = 0.07
    """Imported captures: a hand and its forearm lie within this distance of a vertical segment
    ``hand_reach_m`` long rising from each handle (the wrists are tracked, the arms are not)."""
    hand_reach_m: float = 0.3
    min_pin_seen: float = 0.3
    """Imported captures: a frame trusts its synced pin pose when at least this share of the pixels the
    pin projects to stand ``pin_margin_m`` above the dough's top. Otherwise (wrist offsets or camera
    pose off) the frame takes everything standing that high for the pin or hands, as without a pose."""
    pair_tolerance_s: float = 0.02
    """Colour and depth frames pair when their stamps differ by less than this."""
    camera_body: str = ""
    """Name of a rigid body on the camera; used for the camera pose when no calibration is given."""
    body_to_optical: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    """Pose of the optical (OpenCV) frame in the camera rigid body frame."""


@dataclass
class ImportConfig(FromRig):
    board: BoardConfig = field(default_factory=BoardConfig)
    wrists: WristConfig = field(default_factory=WristConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    rollouts: RolloutConfig = field(default_factory=RolloutConfig)
    rgbd: RGBDConfig = field(default_factory=RGBDConfig)
    pin_radius_m: float = rig_field(lambda rig: rig.pin_radius_m)

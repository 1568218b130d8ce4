"""CLI: ``dgform graph`` (one RGB-D frame -> object graph).

Heavy imports (cv2, torch) stay inside ``run`` so ``dgform --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from dgform.cli.command import Command, CommandResult


@dataclass(kw_only=True)
class Graph(Command):
    """Extract the 9-node object graph (board frame, metres) from one RGB-D frame."""

    rgb: Path
    """Colour image (8-bit PNG/JPEG)."""
    depth: Path
    """Depth: .npy float metres, or 16-bit PNG millimetres (0 = unknown); same size as the image."""
    camera: Path | None = None
    """Camera JSON with K (3x3) and T_board_camera (4x4). Without it the image is read as top-down
    orthographic at --meters-per-pixel, image centre at the board origin."""
    meters_per_pixel: float | None = None
    """Orthographic scale without --camera (default: the sim top-down camera's, 7.29 mm)."""
    mode: Literal["best", "height", "auto", "hsv"] = "best"
    """Segmentation: ``height`` = what stands above the board plane (needs --camera and depth),
    colour refining the outline; ``auto`` = board colours learned from the image border; ``hsv`` =
    the simulator's fixed dough colour; ``best`` = height with --camera and depth, else auto."""

    def run(self) -> CommandResult:
        from dgform.core.camera import Camera
        from dgform.graph.abstraction import EDGES_OO, GraphConfig, extract_object_graph
        from dgform.graph.frame_io import load_depth, load_rgb
        from dgform.core.errors import InputError

        rgb = load_rgb(self.rgb)
        depth = load_depth(self.depth, rgb.shape[:2])
        camera = None
        if self.camera is not None:
            camera = Camera.load(self.camera, width=rgb.shape[1], height=rgb.shape[0])
            if (camera.width, camera.height) != (rgb.shape[1], rgb.shape[0]):
                raise InputError(self.camera, "width/height", f"camera is {camera.width}x{camera.height} but "
                                                              f"{self.rgb} is {rgb.shape[1]}x{rgb.shape[0]}")
        if self.meters_per_pixel is not None and self.meters_per_pixel <= 0:
            raise InputError("--meters-per-pixel", "", "must be positive")
        if self.mode == "height" and camera is None:
            raise InputError("--mode height", "", "needs --camera (K and T_board_camera of the frame)")
        cfg = GraphConfig(mode=self.mode, meters_per_pixel=self.meters_per_pixel)
        g = extract_object_graph(rgb, depth, camera, cfg)
        data = {
            "ok": g.ok, "reason": g.reason,
            "nodes": g.nodes.tolist() if g.ok else None,
            "features": g.features.tolist() if g.ok else None,
            "pixels": g.pixels.tolist() if g.ok else None,
            "edges": [list(e) for e in EDGES_OO],
            "area_m2": g.area_m2 if g.ok else None,
            "centre_px": list(g.centre_px) if g.ok else None,
            "mode": "camera" if camera is not None else "orthographic",
            "segmentation": g.segmentation,
        }
        if g.ok:
            lines = [f"object graph of {self.rgb.name} ({data['mode']}): area {g.area_m2 * 1e4:.1f} cm^2, "
                     f"centre pixel ({g.centre_px[0]:.1f}, {g.centre_px[1]:.1f})",
                     "  node        x [m]     y [m]  height [m]"]
            lines += [f"  {i:4d}  {x:9.4f} {y:9.4f} {h:9.4f}" for i, (x, y, h) in enumerate(g.nodes)]
            summary = "\n".join(lines)
        else:
            summary = f"no object graph for {self.rgb.name}: {g.reason}"
        return CommandResult(data, summary)

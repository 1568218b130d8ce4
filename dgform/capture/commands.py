"""CLI: ``dgform demos inspect|import|list|curate|synth``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError


@dataclass
class DemosInspect(Command):
    """Summarise an OptiTrack Motive CSV export (streams, rate, occlusion)."""

    capture: tyro.conf.Positional[Annotated[Path, tyro.conf.arg(metavar="CAPTURE.csv")]] = field(kw_only=True)

    def run(self) -> CommandResult:
        from dgform.capture.optitrack import read_motive_csv

        take = read_motive_csv(self.capture)
        data = {"format_version": take.format_version, "rate_hz": take.rate_hz, "frames": len(take.times),
                "units": take.units, "duration_s": take.duration_s,
                "rigid_bodies": take.names("Rigid Body"),
                "markers": take.names("Marker", "Rigid Body Marker"),
                "occluded_fraction": take.occluded_fraction, "header_frames": take.header_frames,
                "warnings": take.warnings}
        return CommandResult(data, summary_lines(f"Motive {take.format_version} export {self.capture}", data))


@dataclass
class DemosImport(Command):
    """Import a capture (Motive CSV + ZED recording) as a demonstration dataset ``OUT.mcap``."""

    optitrack: Path = field(kw_only=True)
    zed: Path = field(kw_only=True)
    """rosbag2 directory, bare .mcap, or a folder of exported frames."""
    out: Path = field(kw_only=True)
    """Dataset path without suffix: writes OUT.mcap and OUT.curation.json."""
    camera_calib: Path | None = None
    """JSON with T_board_camera (4x4); without it a rigid body on the camera gives the pose."""
    clock_offset_ms: float = 0.0
    """Manual offset (mocap time = camera time + offset); the automatic search is centred on it."""
    no_auto_sync: bool = False
    board_markers: tuple[str, ...] = ()
    """The four board marker names; empty: found as four static markers forming a rectangle."""
    left_wrist: str = "LeftWrist"
    right_wrist: str = "RightWrist"
    overwrite: bool = False
    """Replace a dataset imported from a different capture (its curation is reset)."""
    mode: Literal["best", "height", "auto", "hsv"] = "best"
    """Dough segmentation: ``height`` = what stands above the board plane (colour refines the
    outline); ``auto`` = colours learned per frame; ``hsv`` = the simulator's dough colour;
    ``best`` = height in frames with depth, else auto."""

    def run(self) -> CommandResult:
        from dgform.capture.config import ImportConfig
        from dgform.capture.importer import import_capture
        from dgform.progress import stderr_progress

        cfg = ImportConfig()
        cfg.sync.clock_offset_s = self.clock_offset_ms * 1e-3
        cfg.sync.auto = not self.no_auto_sync
        cfg.board.marker_names = tuple(self.board_markers)
        cfg.wrists.left_name, cfg.wrists.right_name = self.left_wrist, self.right_wrist
        cfg.rgbd.graph_mode = self.mode
        r = import_capture(self.optitrack, self.zed, self.out, self.camera_calib, cfg, self.overwrite,
                           stderr_progress() if not self.json else None)
        data = asdict(r)
        title = f"{'unchanged (already imported)' if r.unchanged else 'imported'} {r.path}"
        return CommandResult(data, summary_lines(title, data))


@dataclass
class DemosList(Command):
    """List the demonstration datasets under ROOT with their curation state."""

    root: Path = Path("demos")

    def run(self) -> CommandResult:
        from dgform.dataset import list_demos

        demos = [asdict(d) for d in list_demos(self.root)]
        lines = [f"{len(demos)} demonstrations in {self.root}"]
        lines += [f"  {d['name']}: {d['frames']} frames, {d['rollouts']} rollouts, {d['duration_s']:.1f} s, "
                  f"{d['source']}, {d['status']}" + (f", trim {d['trim']}" if d["trim"] else "")
                  + (f": {d['error']}" if d["error"] else "") for d in demos]
        return CommandResult({"demos": demos}, "\n".join(lines))


@dataclass
class DemosCurate(Command):
    """Accept, reject, trim or annotate a demonstration (NAME under ROOT, or a path)."""

    name: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="NAME")]] = field(kw_only=True)
    accept: bool = False
    """Mark it accepted (used for training)."""
    reject: bool = False
    """Mark it rejected (never used for training)."""
    pending: bool = False
    """Back to undecided."""
    trim: tuple[int, int] | None = None
    """Keep frames [A, B) for training."""
    untrim: bool = False
    """Drop the trim range (keep every frame)."""
    note: str | None = None
    """Append a note."""
    root: Path = Path("demos")

    def run(self) -> CommandResult:
        from dgform.dataset import demo_paths, save_curation

        chosen = [s for s, on in (("accepted", self.accept), ("rejected", self.reject),
                                  ("pending", self.pending)) if on]
        if len(chosen) > 1:
            raise InputError("demos curate", "options", "give at most one of --accept, --reject, --pending")
        path = Path(self.name) if Path(self.name).suffix == ".mcap" else self.root / self.name
        cur = save_curation(path, status=chosen[0] if chosen else None, trim=self.trim,
                            clear_trim=self.untrim, note=self.note)
        data = {"name": demo_paths(path)[0].stem, **cur.to_json()}
        return CommandResult(data, summary_lines(f"curation of {data['name']}", data))


@dataclass
class DemosSynth(Command):
    """Simulate the shipped sample captures and import them (demos/captures/NAME + demos/NAME.mcap)."""

    out: Path = Path("demos")
    names: tuple[str, ...] = ()
    """Which samples (default all: rolling_a, rolling_b, rolling_c)."""
    preset: str = "paper"
    no_import: bool = False
    overwrite: bool = False
    """Also replace datasets that were curated."""

    def run(self) -> CommandResult:
        from dataclasses import replace

        from dgform.capture.importer import import_capture
        from dgform.capture.synth import SAMPLES, write_capture
        from dgform.dataset import demo_paths, load_curation
        from dgform.progress import stderr_progress

        known = {s.name: s for s in SAMPLES}
        unknown = [n for n in self.names if n not in known]
        if unknown:
            raise InputError("demos synth", "names", f"unknown samples {unknown}; expected some of {sorted(known)}")
        rows = []
        for name in self.names or tuple(known):
            cfg = replace(known[name], preset=self.preset)
            cap = write_capture(cfg, self.out / "captures" / name, stderr_progress() if not self.json else None)
            row = {"name": name, "capture": str(cap.directory), "rgbd_frames": cap.frames,
                   "mocap_frames": cap.mocap_frames, "true_offset_ms": cap.clock_offset_s * 1e3}
            if not self.no_import:
                target = self.out / name
                curated = demo_paths(target)[0].exists() and load_curation(target).curated
                r = import_capture(cap.optitrack, cap.zed, target, cap.camera_calib,
                                   overwrite=self.overwrite or not curated)
                row.update(path=r.path, frames=r.frames, rollouts=r.rollouts, sync_offset_ms=r.sync_offset_ms,
                           sync_residual_ms=r.sync_residual_ms, unchanged=r.unchanged)
            rows.append(row)
        lines = [f"{len(rows)} sample captures under {self.out}"]
        lines += [f"  {r['name']}: {r['rgbd_frames']} RGB-D frames, {r['mocap_frames']} mocap frames"
                  + (f", imported {r['frames']} frames / {r['rollouts']} rollouts, offset "
                     f"{r['sync_offset_ms']:.0f} ms (true {r['true_offset_ms']:.0f})" if "frames" in r else "")
                  for r in rows]
        return CommandResult({"captures": rows}, "\n".join(lines))

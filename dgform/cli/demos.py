"""CLI: ``dgform demos inspect|import|list|curate|synth|record``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError


@dataclass
class DemosInspect(Command):
    """Summarise an OptiTrack Motive CSV export (streams, rate, occlusion)."""

    capture: tyro.conf.Positional[Annotated[Path, tyro.conf.arg(metavar="CAPTURE.csv")]] = field(kw_only=True)

    def run(self) -> CommandResult:
        from dgform.demos.capture.optitrack import read_motive_csv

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
        from dgform.demos.capture.config import ImportConfig
        from dgform.demos.capture.importer import import_capture
        from dgform.core.progress import stderr_progress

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
        from dgform.demos.dataset import list_demos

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
        from dgform.demos.dataset import demo_paths, save_curation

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

        from dgform.demos.capture.importer import import_capture
        from dgform.demos.capture.synth import SAMPLES, write_capture
        from dgform.demos.dataset import demo_paths, load_curation
        from dgform.core.progress import stderr_progress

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


@dataclass
class DemosRecord(Command):
    """Record a teleoperated demonstration headless: a script of handle targets drives the simulated pin
    (as the app's Record toggle does), written as ``OUT.mcap`` in the imported captures' format."""

    out: Path = field(kw_only=True)
    """Dataset path without suffix: writes OUT.mcap and OUT.curation.json."""
    script: Path | None = None
    """Handle targets per step: .npy [T, 2, 3], or JSON {"steps": [[[x, y, z], [x, y, z]] | "reset", ...]}."""
    scripted_goal: str | None = None
    """Instead of a script: the task's scripted stroke toward this goal (``disc:R[:X:Y]`` or
    ``ellipse:A:B:YAW_DEG[:X:Y]``) for ``--horizons`` short horizons, a pin reset after each."""
    demonstrator: str = "scripted"
    """Who rolls toward ``--scripted-goal``: ``scripted`` (the task's scripted stroke, clocked by its step
    index), ``expert`` (decides from the observed graphs alone, so imitation can learn it) or
    ``planner`` (the sampling planner with the simulator's true state: privileged, simulation only)."""
    horizons: int = 2
    preset: str = "paper"
    seed: int = 0
    """Scene seed of the initial dough (training scenes)."""
    batch: int = 0
    """With ``--demonstrator planner`` and no ``--scripted-goal``: record this many training scenes
    (random initial shapes, seeds ``seed`` on) toward training goals, planned in one batch, as the
    datasets ``OUT/planner_SEED`` (a folder ``dgform train --demos`` reads)."""
    candidates: int = 16
    """planner: candidates per scene and round."""
    overwrite: bool = False

    def _check(self) -> None:
        from dgform.task.controllers import DEMONSTRATORS

        name = "dgform demos record"
        names = (*DEMONSTRATORS, "planner")
        if self.demonstrator not in names:
            raise InputError(name, "--demonstrator", f"must be one of {names}, got {self.demonstrator!r}")
        if self.batch:
            if self.demonstrator != "planner" or self.script is not None or self.scripted_goal is not None:
                raise InputError(name, "--batch", "records the planner toward training goals: use it with "
                                 "--demonstrator planner and neither --script nor --scripted-goal")
            if self.batch < 1:
                raise InputError(name, "--batch", f"must be >= 1, got {self.batch}")
        elif (self.script is None) == (self.scripted_goal is None):
            raise InputError(name, "--script/--scripted-goal", "give exactly one of them")
        if self.script is not None and self.demonstrator != "scripted":
            raise InputError(name, "--demonstrator", "applies to --scripted-goal, not to --script")
        if self.horizons < 1 or self.candidates < 1:
            raise InputError(name, "--horizons/--candidates", f"must be >= 1, got {self.horizons}/{self.candidates}")

    def run(self) -> CommandResult:
        from dgform.sim.config import SimConfig
        from dgform.task.goal_distribution import GoalDistribution, parse_goal
        from dgform.task.planners.sampling import CEMConfig
        from dgform.demos.teleop import load_script, planner_demonstrations, scripted_demonstration

        self._check()
        sim = SimConfig.preset(self.preset)
        if self.batch:
            return self._record_batch(sim)
        info = {"script": str(self.script or f"{self.demonstrator}:{self.scripted_goal}")}
        if self.script is not None:
            steps = load_script(self.script)
        elif self.demonstrator == "planner":
            goal = parse_goal(self.scripted_goal)
            GoalDistribution().check(goal)
            (steps,), cost = planner_demonstrations(sim, [self.seed], [goal], self.horizons,
                                                    CEMConfig(candidates=self.candidates))
            info.update(source="planner", planner=cost)
        else:
            steps = scripted_demonstration(sim, self.seed, parse_goal(self.scripted_goal), self.horizons,
                                           self.demonstrator)
        rec = self._record(sim, self.seed, steps, self.out, info)
        data = {"path": str(self.out.with_name(self.out.name + ".mcap")), "frames": rec.frames,
                "rollouts": len(rec.rollouts()), "graph_ok_fraction": float(sum(rec.proc.ok)) / rec.frames,
                "source": info.get("source", "teleop")}
        return CommandResult(data, summary_lines(f"recorded demonstration {data['path']}", data))

    def _record(self, sim, seed: int, steps, out: Path, info: dict):
        from dgform.core.progress import stderr_progress
        from dgform.robot.curi import CuriScene
        from dgform.sim.env import DoughEnv
        from dgform.demos.teleop import TeleopConfig, record_script

        cfg = TeleopConfig()
        env = DoughEnv(sim, 1, seed=seed)
        camera = CuriScene().head_camera(cfg.camera_width, cfg.camera_height)
        return record_script(env, camera, steps, out, cfg, self.overwrite, info, None if self.json else stderr_progress())

    def _record_batch(self, sim) -> CommandResult:
        from dgform.demos.dataset import demo_paths
        from dgform.sim.config import SceneConfig
        from dgform.task.goal_distribution import GoalDistribution
        from dgform.task.planners.sampling import CEMConfig
        from dgform.demos.teleop import planner_demonstrations

        sim = sim.replace(scene=SceneConfig.random())
        seeds = list(range(self.seed, self.seed + self.batch))
        outs = [self.out / f"planner_s{s}" for s in seeds]
        for out in outs:  # refuse before planning, not after
            if demo_paths(out)[0].exists() and not self.overwrite:
                raise InputError(demo_paths(out)[0], "", "a dataset exists here; pass --overwrite to replace it")
        goals = GoalDistribution().sample_split("train", self.batch, start=self.seed)
        scripts, cost = planner_demonstrations(sim, seeds, goals, self.horizons, CEMConfig(candidates=self.candidates))
        frames = 0
        for seed, goal, steps, out in zip(seeds, goals, scripts, outs):
            info = {"script": f"planner:train seed {seed}", "source": "planner", "goal": goal.kind,
                    "goal_radii": list(goal.radii), "goal_centre": list(goal.centre), "goal_yaw": goal.yaw,
                    "planner": cost}
            frames += self._record(sim, seed, steps, out, info).frames
        data = {"path": str(self.out), "datasets": [str(demo_paths(o)[0]) for o in outs], "frames": frames,
                "source": "planner", "sim_steps": cost["sim_steps"], "planner_wall_s": cost["wall_s"]}
        return CommandResult(data, summary_lines(f"recorded {self.batch} planner demonstrations in {self.out}", data))

"""CLI: ``dgform solve``: how close to its goal a held-out scene can be rolled by a planner that sees
the simulator's true state (privileged: simulation only).

It runs the task's own episode (K horizons, the pin reset after each, the per-step limits every
policy has) on ``draw_split``'s scenes, cameras and goals, and writes per scene and rollout the
executed handle poses [H, 2, 7] (``scene_NN/rollout_KK/waypoints.npy``, what ``dgform plan`` reads, as
in a ``dgform deploy`` rollout) and the pin actions [H, 3] it commanded, then ``solve.json``. Files are written when the run is done, each
atomically: an interrupted or refused run leaves nothing.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dgform.core import atomic
from dgform.cli.command import Command, CommandResult, jsonable, summary_lines
from dgform.core.errors import InputError
from dgform.core.progress import stderr_progress
from dgform.task.splits import Split

PIN_LIMITS = {"pin_max_yaw": "max_yaw", "pin_max_roll": "max_roll", "pin_max_dz": "max_dz_m"}
"""The options that relax a per-step limit of the pin, and the PinConfig field each sets."""


@dataclass
class Solve(Command):
    """Roll held-out scenes toward their goals with a planner that sees the true state (privileged)."""

    method: str = "cem"
    """``cem`` (sampling over copies of the state on the batched simulator) or ``adam`` (gradient
    through the differentiable MLS-MPM step)."""
    split: Split = "all"
    scenes: int = 8
    horizons: int = 10
    """Short horizons K per scene (the pin is reset after each)."""
    goal: str | None = None
    """One goal for every scene (``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]``), inside the
    task's goal distribution; default: the split's goals."""
    seed: int = 0
    preset: Literal["quick", "paper"] = "quick"
    candidates: int = 16
    """cem: candidates per scene and round."""
    rounds: int = 2
    """cem: sampling rounds per decision."""
    lookahead: int = 1
    """cem: decisions of 5 steps each candidate simulates before it is scored (only the first is
    executed); 2 costs twice the simulator steps and, with the outline penalty, gains nothing at K = 10
    (0.691 vs 0.698 shape IoU, docs/results/planners.md)."""
    release_steps: int = 5
    """cem: steps each candidate lifts the pin before it is scored (the shape kept once the pin has
    left; 0 scores the pressed dough, which springs back)."""
    outside_weight: float = 1.0
    """cem: subtracted from a candidate's score per unit share of dough it leaves outside the goal's
    outline (a pin cannot gather it back)."""
    restarts: int = 1
    """cem: search each scene's whole episode this many times (seeds ``seed`` on) and keep, per scene,
    the episode with the best shape IoU once the pin has lifted off (chosen on the simulator's true
    final state: privileged). Per decision the greedy search is no better with more candidates; across
    whole episodes it differs by up to 0.5 on a scene (docs/results/planners.md)."""
    beam: int = 1
    """cem: roll each scene in this many copies at once and, after every rollout, copy the one closest
    to the goal onto the others (``dgform.task.planners.beam``): a search over whole episodes that
    keeps the best dough after each rollout rather than only at the end. Costs ``beam`` times the
    simulator steps."""
    keep: int = 1
    """cem, with ``--beam`` >= N: after every rollout the N copies of a scene closest to the goal go
    on, each continued by some of the others (with ``--start-yaws`` Y and a beam of N x Y, each in
    one copy per yaw; 1: only the best), so a lineage that looked worse after one rollout can still
    end best; the kept path is the best final copy's lineage."""
    start_yaws: int = 1
    """cem, with ``--beam`` >= N: relax the task's pin reset, which starts every rollout at yaw 0:
    copy w of each scene starts each rollout at 180 (w mod N) / N degrees, and the beam keeps the best
    copy after the rollout (the pin or the dough turned between strokes, as a person does). With 4 and
    a beam of 4: 0.673 normalised IoU at K = 10 against the plain beam of 3's 0.606
    (docs/results/planners.md); the result is then not reachable by a policy of the task."""
    goal_on_dough: bool = False
    """Relax the task's goals: move every goal onto its dough's start centroid (shape, size and yaw
    kept; the task draws goals up to 15 cm off the dough, and a pin cannot carry dough across the
    board); the result is then not reachable by a policy of the task."""
    pin_max_yaw: float | None = None
    """Relax (or tighten) the pin's yaw limit per step (rad; the task's is 0.0667) to see what a
    limit costs; the result is then not reachable by a policy of the task."""
    pin_max_roll: float | None = None
    """The same for the barrel's rotation per step (rad; the task's is 0.667: the pin translates at
    most max_roll x radius per step)."""
    pin_max_dz: float | None = None
    """The same for the vertical motion per step (m; the task's is 0.005)."""
    out: Path = Path("runs/solve")

    def _check(self) -> None:
        from dgform.task.goal_distribution import GoalDistribution, parse_goal
        from dgform.task.planners.registry import METHODS
        from dgform.task.splits import SPLITS

        if self.method not in METHODS:
            raise InputError("dgform solve", "--method", f"must be one of {METHODS}, got {self.method!r}")
        if self.split not in SPLITS:
            raise InputError("dgform solve", "--split", f"must be one of {SPLITS}, got {self.split!r}")
        for name in ("scenes", "horizons", "candidates", "rounds", "lookahead", "restarts", "beam", "keep", "start_yaws"):
            if getattr(self, name) < 1:
                raise InputError("dgform solve", f"--{name.replace('_', '-')}", f"must be >= 1, got {getattr(self, name)}")
        if self.release_steps < 0:
            raise InputError("dgform solve", "--release-steps", f"must be >= 0, got {self.release_steps}")
        if self.restarts > 1 and self.method != "cem":
            raise InputError("dgform solve", "--restarts", f"only cem's searches differ between restarts, got {self.method!r}")
        if self.beam > 1 and self.method != "cem":
            raise InputError("dgform solve", "--beam", f"only cem's copies differ between them, got {self.method!r}")
        if self.keep > self.beam:
            raise InputError("dgform solve", "--keep", f"keeps some of the beam's copies: --beam must be "
                             f">= --keep ({self.keep}), got {self.beam}")
        if self.start_yaws > self.beam:
            raise InputError("dgform solve", "--start-yaws", f"each start yaw needs its own copy: --beam must be "
                             f">= --start-yaws ({self.start_yaws}), got {self.beam}")
        if not self.outside_weight >= 0:
            raise InputError("dgform solve", "--outside-weight", f"must be >= 0, got {self.outside_weight}")
        for option, value in self._pin_options().items():
            if not value > 0:
                raise InputError("dgform solve", f"--{option.replace('_', '-')}", f"must be > 0, got {value}")
        if self.goal is not None:
            GoalDistribution().check(parse_goal(self.goal))
        if self.out.exists() and not self.out.is_dir():
            raise InputError(self.out, "", "is a file; --out names a folder")

    def run(self) -> CommandResult:
        from dgform.sim.config import SimConfig
        from dgform.task.episode import RELEASE_STEPS, best_per_env, run_episode
        from dgform.task.planners.beam import run_beam_episode, widen
        from dgform.task.planners.registry import make_planner
        from dgform.task.splits import draw_split

        self._check()
        sim = SimConfig.preset(self.preset)
        relaxed = {PIN_LIMITS[option]: value for option, value in self._pin_options().items()}
        sim = sim.replace(pin=dataclasses.replace(sim.pin, **relaxed))
        options = ({"candidates": self.candidates, "rounds": self.rounds, "lookahead": self.lookahead,
                    "release_steps": self.release_steps, "outside_weight": self.outside_weight}
                   if self.method == "cem" else {})
        draw = draw_split(self.split, self.scenes, self.seed, self.goal)
        moved = None
        if self.goal_on_dough:
            draw, moved = draw.goals_on_dough(sim)
        start_yaws = np.pi * np.arange(self.start_yaws) / self.start_yaws if self.start_yaws > 1 else None
        if self.beam > 1:
            draw = widen(draw, self.beam)
        world = draw.world(sim)
        progress = stderr_progress()
        t0 = time.perf_counter()
        results, kept, sim_steps = [], [], 0
        for r in range(self.restarts):
            planner = make_planner(self.method, self.seed + r, **options)
            draw.reset(world)
            on_step = (lambda s, n, r=r: progress.update(r * n + s, self.restarts * n,
                                                         f"{self.method}: restart {r + 1}, step {s}/{n}"))
            if self.beam > 1:
                result, picks = run_beam_episode(world, planner, self.beam, self.horizons, sim.horizon, on_step,
                                                 release_steps=RELEASE_STEPS, start_yaws=start_yaws, keep=self.keep)
                results.append(result), kept.append(picks)
            else:
                results.append(run_episode(world, planner, self.horizons, sim.horizon, on_step,
                                           release_steps=RELEASE_STEPS))
            sim_steps += int(planner.cost.sim_steps)
        result, chosen = best_per_env(results)
        wall = time.perf_counter() - t0
        final = result.per_horizon[-1]
        data = {
            "method": self.method, "privileged": True, "split": self.split, "scenes": self.scenes,
            "horizons": self.horizons, "preset": self.preset, "pin_max_yaw": sim.pin.max_yaw,
            "pin_max_roll": sim.pin.max_roll, "pin_max_dz": sim.pin.max_dz_m, "outside_weight": self.outside_weight,
            "start_yaws_deg": [0.0] if start_yaws is None else np.degrees(start_yaws).tolist(),
            "goal_on_dough": self.goal_on_dough, "goal_moved_m": moved,
            "start_shape_iou": float(result.start["shape_iou"].mean()),
            "iou_per_horizon": [float(h["shape_iou"].mean()) for h in result.per_horizon],
            "normalized_iou_per_horizon": [float(h["normalized_iou"].mean()) for h in result.per_horizon],
            "shape_iou": float(final["shape_iou"].mean()),
            "normalized_iou": float(final["normalized_iou"].mean()),
            "normalized_iou_std": float(final["normalized_iou"].std()),
            "footprint_iou": float(final["footprint_iou"].mean()),
            "binary_iou_grid": float(final["binary_iou_grid"].mean()),
            **{f"{key}_released": float(result.released[key].mean()) for key in ("shape_iou", "normalized_iou", "footprint_iou")},
            "per_scene_shape_iou": final["shape_iou"],
            "per_scene_iou_per_horizon": np.stack([h["shape_iou"] for h in result.per_horizon], axis=1),
            "restarts": self.restarts, "per_scene_restart": chosen, "beam": self.beam, "keep": self.keep,
            "beam_kept_copy": (np.stack([kept[r][:, b] for b, r in enumerate(chosen)], axis=1)
                               if kept else None),
            "sim_steps": sim_steps,
            "wall_s": wall, "wall_s_per_horizon": wall / (self.horizons * self.scenes),
            "actions": self._write(result),
        }
        return CommandResult(data, summary_lines(f"dgform solve ({self.method}, privileged: the simulator's "
                                                 f"true state; {self.scenes} scenes x {self.horizons} horizons)",
                                                 data, ["start_shape_iou", "iou_per_horizon", "normalized_iou",
                                                        "footprint_iou", "shape_iou_released", "normalized_iou_released",
                                                        "footprint_iou_released", "sim_steps", "wall_s", "actions"]))

    def _pin_options(self) -> dict[str, float]:
        """The ``--pin-*`` options given, by field name."""
        return {option: getattr(self, option) for option in PIN_LIMITS if getattr(self, option) is not None}

    def _write(self, result) -> list[list[str]]:
        """Per scene and rollout: the executed handle poses [H, 2, 7] (``waypoints.npy``, as a
        ``dgform deploy`` rollout holds them) and the commanded pin actions [H, 3]."""
        executed = result.executed  # [K, H, B, 2, 7]
        commands = np.stack([h.commands for h in result.horizons])  # [K, H, B, 3]
        paths = []
        for e in range(executed.shape[2]):
            paths.append([])
            for k in range(executed.shape[0]):
                folder = self.out / f"scene_{e:02d}" / f"rollout_{k:02d}"
                for name, array in (("waypoints.npy", executed[k, :, e]), ("pin_actions.npy", commands[k, :, e])):
                    buf = io.BytesIO()
                    np.save(buf, np.ascontiguousarray(array))
                    atomic.write_bytes(folder / name, buf.getvalue())
                paths[-1].append(str(folder / "waypoints.npy"))
        atomic.write_text(self.out / "solve.json", json.dumps(jsonable({"per_horizon": result.per_horizon}), indent=1))
        return paths

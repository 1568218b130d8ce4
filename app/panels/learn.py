"""Learning panel: train DGform or a baseline with live curves, and run the deployment loop.

Inference is the paper's loop in simulation: observe (render -> graph) -> the policy's H waypoints
(for DGform from its own model-based rollout) -> execute -> reset the pin -> next rollout. The
timeline then shows, step by step, the graph the model predicted next to the one the simulator gave;
it opens on the last step, the state the dough is shown in.

The checkpoint dropdown names checkpoints relative to the folders they live in (``runs/NAME/...``,
``demos/checkpoints/...``): the same on every machine, and no absolute path of the server's checkout
is sent to browsers.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from viser import uplot

from app.context import StudioContext
from app.scene_layers import GraphLayer, PinLayer
from app.state import Episode
from dgform.demos.dataset import named_path


class MetricsTail:
    """Reads the rows a training run appends to its metrics.jsonl, a complete line at a time."""

    def __init__(self, path: Path):
        self.path = path
        self.offset = 0

    def new_rows(self) -> list[dict]:
        if not self.path.exists():
            return []
        with open(self.path, "rb") as f:
            f.seek(self.offset)
            data = f.read()
        complete = data[: data.rfind(b"\n") + 1]
        self.offset += len(complete)
        return [json.loads(line) for line in complete.decode("utf-8").splitlines() if line.strip()]


def stop_child(proc: subprocess.Popen, grace_s: float = 30.0) -> None:
    """SIGTERM (the child's CLI turns it into a clean cancel), then SIGKILL if it does not exit."""
    proc.terminate()
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def demo_folders(root: Path) -> tuple[str, ...]:
    """Where a training run can read demonstrations: the demos root and each folder in it that holds
    datasets (the shipped expert demonstrations, ``demos/expert``, are one)."""
    subs = sorted(p for p in root.iterdir() if p.is_dir() and any(p.glob("*.mcap"))) if root.is_dir() else []
    return tuple(str(p) for p in (root, *subs))


def checkpoints(demos_root: Path, runs_root: Path) -> list[Path]:
    """Shipped checkpoints first (demos/checkpoints), then the user's training runs, newest first."""
    shipped = sorted((demos_root / "checkpoints").glob("*.pt"))
    runs = sorted(runs_root.glob("*/checkpoint.pt"), key=lambda p: p.stat().st_mtime, reverse=True)
    return shipped + runs


def checkpoint_label(path: Path, roots: tuple[Path, ...]) -> str:
    """``ROOT/relative/path`` for a checkpoint under one of ``roots`` (ROOT its folder's own name, e.g.
    ``runs/dgform-il-20250101-120000/checkpoint.pt``); a path under none keeps its own text."""
    resolved = Path(path).resolve()
    for root in roots:
        r = Path(root).resolve()
        if resolved.is_relative_to(r):
            return (Path(r.name) / resolved.relative_to(r)).as_posix()
    return str(path)


def experiment_tables(roots: tuple[Path, ...] = (Path("exp"), Path(__file__).resolve().parents[2] / "static" / "results")):
    """Table files of the experiments under ``roots`` (the user's exp/ and the shipped results)."""
    return sorted(t for root in roots if root.is_dir() for t in root.glob("*/table.md"))


class LearnPanel:
    def __init__(self, ctx: StudioContext):
        from dgform.graph.abstraction import EDGES_OO
        from dgform.learn.registry import POLICIES

        self.ctx = ctx
        self.inference = None
        self.policy_scores: list[float] = []
        """The learned policy's shape score per rollout in its last inference, shown beside a planner's."""
        self.history: list[dict] = []
        gui, scene = ctx.server.gui, ctx.server.scene
        edges = np.asarray(EDGES_OO)
        self.observed_layer = GraphLayer(scene, edges, name="/world/infer/observed", colour=(220, 40, 40))
        self.predicted_layer = GraphLayer(scene, edges, name="/world/infer/predicted", colour=(30, 170, 80),
                                          lift=0.008)
        self.waypoint_pin = PinLayer(scene, ctx.state.env.pin_radius * 0.4, name="/world/infer/waypoint")
        self.waypoint_pin.visible = False
        with gui.add_folder("Train", order=60, expand_by_default=False):
            self.algo = gui.add_dropdown("Algorithm", tuple(sorted(POLICIES)), initial_value="dgform-il")
            self.iterations = gui.add_number("Iterations", initial_value=10, min=1, max=10_000, step=1)
            self.envs = gui.add_number("Envs", initial_value=2, min=1, max=16, step=1)
            self.demos = gui.add_dropdown("Demonstrations", demo_folders(ctx.paths.demos))
            self.train_button = gui.add_button("Train", color="blue")
            self.curves = gui.add_uplot(self._curve_data(), self._series(), title="Training", aspect=1.6)
            self.train_info = gui.add_markdown("")
        with gui.add_folder("Experiments", order=65, expand_by_default=False):
            self.experiments = {str(p.parent): p.parent for p in experiment_tables()}
            self.experiment = gui.add_dropdown("Experiment", tuple(self.experiments) or ("(none)",))
            self.experiment_plot = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="Learning curves")
            self.experiment_table = gui.add_markdown("")
        self.experiment.on_update(lambda _: self.show_experiment())
        self.show_experiment()
        with gui.add_folder("Inference", order=70, expand_by_default=False):
            self.checkpoints: dict[str, Path] = {}
            """Dropdown label -> checkpoint file."""
            for p in checkpoints(ctx.paths.demos, ctx.paths.runs):
                self._label(p)
            self.checkpoint = gui.add_dropdown("Checkpoint", tuple(self.checkpoints) or ("(none)",))
            self.rollouts = gui.add_slider("Rollouts K", min=1, max=10, step=1, initial_value=10)
            self.infer_button = gui.add_button("Run inference", color="green")
            self.plan_button = gui.add_button("Run the planner (true state, privileged)")
            self.step = gui.add_slider("Timeline step", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.infer_info = gui.add_markdown("Red: simulated graph. Green: the model's prediction.")
            self.result_info = gui.add_markdown("")
        self.train_button.on_click(lambda _: ctx.jobs.start("Train", self._train_job))
        self.infer_button.on_click(lambda _: ctx.jobs.start("Inference", self._infer_job))
        self.plan_button.on_click(lambda _: ctx.jobs.start("Planner", self._planner_job))
        self.step.on_update(lambda _: self.show_step(int(self.step.value)))
        self.checkpoint.on_update(lambda _: self._publish_checkpoint())
        self._publish_checkpoint()
        ctx.demos_changed.connect(self._refresh_demo_folders)

    def _label(self, path: str | Path) -> str:
        """The dropdown label of a checkpoint (relative to runs/ or demos/), remembered for lookup."""
        roots = (self.ctx.paths.runs, self.ctx.paths.demos)
        label = checkpoint_label(Path(path), roots)
        self.checkpoints[label] = Path(path)
        return label

    def checkpoint_path(self) -> Path | None:
        """The file of the picked checkpoint; None when there is none (or the value is not one listed)."""
        return self.checkpoints.get(self.checkpoint.value)

    def _publish_checkpoint(self) -> None:
        """The picked checkpoint is the studio's (``StudioState.checkpoint``): the robot panel deploys it."""
        self.ctx.state.checkpoint = self.checkpoint_path()

    def _refresh_demo_folders(self) -> None:
        """A demonstration was saved: list the folders again (one may hold datasets now)."""
        self.demos.options = demo_folders(self.ctx.paths.demos)

    # -- experiments --------------------------------------------------------------------------
    def show_experiment(self) -> None:
        """The picked experiment's Fig. 4 curves and Table 2 (``dgform experiment`` wrote both)."""
        import cv2

        folder = self.experiments.get(self.experiment.value)
        if folder is None:
            self.experiment_table.content = "No experiment yet: run `dgform experiment --out exp/NAME`."
            return
        png = cv2.imread(str(folder / "curves.png"), cv2.IMREAD_COLOR)
        if png is not None:
            self.experiment_plot.image = png[:, :, ::-1]
        self.experiment_table.content = (folder / "table.md").read_text()

    # -- training -----------------------------------------------------------------------------
    @staticmethod
    def _series() -> tuple:
        return (uplot.Series(label="iteration"),
                uplot.Series(label="reward", stroke="#1f77b4", width=2),
                uplot.Series(label="binary IoU x100", stroke="#2ca02c", width=2))

    def _curve_data(self) -> tuple[np.ndarray, ...]:
        rows = self.history or [{"iteration": 0, "reward": 0.0, "binary_iou": 0.0}]
        it = np.array([r["iteration"] for r in rows], float)
        return (it, np.array([r["reward"] for r in rows], float), 100 * np.array([r["binary_iou"] for r in rows], float))

    def _on_metrics(self, row: dict) -> None:
        self.history.append(row)
        self.curves.data = self._curve_data()
        alpha = "" if row.get("alpha") is None else f", alpha {row['alpha']:.3g}"
        self.train_info.content = (f"iteration {row['iteration'] + 1}: reward {row['reward']:.3g}, "
                                   f"binary IoU {row['binary_iou']:.3f}{alpha}")

    def _train_job(self, progress) -> str:
        """Train in a child process (``dgform train``): Taichi allocates fields only on a process's
        main thread, and a separate process keeps the server responsive. Curves follow metrics.jsonl."""
        from dgform.core.errors import Cancelled

        from dgform.core import atomic
        from dgform.learn.config import TrainConfig
        from dgform.task.config import TaskConfig

        state = self.ctx.state
        algo, iterations = self.algo.value, int(self.iterations.value)
        out = named_path(self.ctx.paths.runs, f"{algo}-{time.strftime('%Y%m%d-%H%M%S')}", "run")
        # the same typed config the CLI parses, handed over as the run's own config.json
        cfg = TrainConfig(algo=algo, iterations=iterations, envs=int(self.envs.value), demos=self.demos.value, arch=state.arch, task=TaskConfig(preset=state.preset))
        out.mkdir(parents=True, exist_ok=True)
        config_file = atomic.write_json(out / "config.json", cfg.to_dict())
        cmd = [sys.executable, "-m", "dgform.cli.main", "train", "--config-file", str(config_file), "--out", str(out),
               "--json"]
        self.history = []
        # Its own session: Ctrl-C on the server's terminal reaches the server only, which cancels this
        # job and stops the child here with SIGTERM (the child's CLI treats it as Ctrl-C: the last whole
        # iteration's checkpoint stays, the run resumes). stderr goes to a file, not a pipe nobody drains.
        with tempfile.TemporaryFile("w+") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True)
            metrics = MetricsTail(out / "metrics.jsonl")
            try:
                while proc.poll() is None:
                    for row in metrics.new_rows():
                        self._on_metrics(row)
                    progress.update(len(self.history), iterations, f"iteration {len(self.history)}/{iterations}")
                    time.sleep(0.3)
            except Cancelled:
                stop_child(proc)
                raise
            stdout = proc.stdout.read()
            err.seek(0)
            stderr = err.read()
        for row in metrics.new_rows():
            self._on_metrics(row)
        if proc.returncode != 0:
            lines = stderr.strip().splitlines() or [f"exit code {proc.returncode}"]
            raise RuntimeError(f"dgform train failed: {lines[-1]}")
        label = self._label(json.loads(stdout)["checkpoint"])
        options = tuple(o for o in self.checkpoint.options if o not in ("(none)", label))
        self.checkpoint.options = (label, *options)
        self.checkpoint.value = label
        return f"trained {len(self.history)} iterations; checkpoint {label}"

    # -- inference ------------------------------------------------------------------------------
    def _infer_job(self, progress) -> str:
        from dgform.core.errors import InputError
        from dgform.learn.checkpoint import load_policy
        from dgform.learn.evaluate import run_inference

        if self.checkpoint.value == "(none)":
            raise InputError("inference", "checkpoint", "no checkpoint: train one first")
        if self.checkpoint_path() is None:
            raise InputError("inference", "checkpoint", f"{self.checkpoint.value!r} is not a listed checkpoint")
        path = self.checkpoint_path().resolve()
        roots = (self.ctx.paths.demos / "checkpoints", self.ctx.paths.runs)
        if not any(path.is_relative_to(root.resolve()) for root in roots):
            raise InputError("inference", "checkpoint", "not under demos/checkpoints or the runs folder")
        policy = load_policy(path)
        state = self.ctx.state
        with state.lock:
            state.env.reset_pin()
            result = run_inference(policy, state.env, state.goal_shape, int(self.rollouts.value), progress)
        self.policy_scores = [r.metrics["shape_iou"] for r in result.rollouts]
        return self._show_result(result)

    def _planner_job(self, progress) -> str:
        """The sampling planner on the current scene and goal, drawn live: how close to the goal the
        task lets anyone get (it sees the simulator's true state, which no policy or robot does)."""
        from dgform.learn.evaluate import run_planner_inference

        state = self.ctx.state
        planner = self.ctx.planners[state.preset]
        planner.reset()  # a new episode: no warm start from the last one
        with state.lock:
            state.env.reset_pin()
            result = run_planner_inference(planner, state.env, state.goal_shape, int(self.rollouts.value),
                                           progress, on_step=lambda w: self.ctx.sim.show_frame(
                                               w.env.particles()[0], w.env.handle_poses()[0]))
        return self._show_result(result)

    def _show_result(self, result) -> str:
        """Keep a deployment loop's result for the timeline and the robot panel; the timeline ends on
        the last step, where the dough now is. Returns the job's summary (shape score per rollout, with
        the learned policy's beside a planner's)."""
        state = self.ctx.state
        with state.lock:
            particles, handles = state.env.particles()[0], state.env.handle_poses()[0]
            waypoints = result.waypoints  # [K, H, 2, 7]
            state.episode = Episode(waypoints.reshape(-1, 2, 7), result.rollouts[-1].metrics,
                                    rollout_steps=waypoints.shape[1])
        self.inference = result
        self.ctx.sim.show_frame(particles, handles)
        last = waypoints.shape[0] * waypoints.shape[1] - 1
        self.step.max = max(last, 1)
        self.step.disabled = False
        self.step.value = last  # the timeline ends where the dough is: after the last step
        self.waypoint_pin.visible = True
        self.show_step(last)
        m = result.rollouts[-1].metrics
        scores = ", ".join(f"{r.metrics['shape_iou']:.2f}" for r in result.rollouts)
        text = (f"{result.algo}, {len(result.rollouts)} rollouts: shape IoU per rollout {scores}; footprint IoU "
                f"{m['footprint_iou']:.2f}, reward {m['reward']:.3g}")
        if result.prediction_error_m is not None:
            text += f", prediction error {1000 * result.prediction_error_m:.1f} mm"
        if result.rollouts[0].predicted_obj is None and self.policy_scores:
            text += "; the learned policy's last run: " + ", ".join(f"{v:.2f}" for v in self.policy_scores)
        self.result_info.content = text
        return text

    def show_step(self, i: int) -> None:
        """Timeline: the simulated and predicted graphs after step i, and the commanded handles."""
        result = self.inference
        if result is None:
            return
        H = len(result.rollouts[0].waypoints)
        k, t = divmod(i, H)
        if k >= len(result.rollouts):
            return
        r = result.rollouts[k]
        self.observed_layer.update(r.observed_obj[t, :, :3] if r.observed_ok[t] else None)
        self.predicted_layer.update(None if r.predicted_obj is None else r.predicted_obj[t, :, :3])
        self.waypoint_pin.update(r.waypoints[t])
        self.infer_info.content = (f"rollout {k + 1}/{len(result.rollouts)}, step {t + 1}/{H}; "
                                   f"shape IoU after the rollout {r.metrics['shape_iou']:.3f}")

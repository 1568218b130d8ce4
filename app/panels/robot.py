"""Robot panel: turn the last rollout's handle path into a 1 kHz bimanual plan (Bi-RP + LQT) and
step CURI through it in MuJoCo with the Cartesian impedance controller; or run the paper's closed
loop (``dgform.deploy.loop``) live, rollout by rollout, CURI's hands driving the simulated pin."""

from __future__ import annotations

import numpy as np

from app.context import StudioContext
from app.robot_layer import RobotLayer

REPLAY_HZ = 50  # frames per second of robot replay on the slider


class RobotPanel:
    def __init__(self, ctx: StudioContext):
        self.ctx = ctx
        self.layer = RobotLayer(ctx.server.scene, ctx.curi)
        self.tracking = None
        gui = ctx.server.gui
        with gui.add_folder("Robot (CURI)", order=50, expand_by_default=False):
            self.show = gui.add_checkbox("Show CURI", initial_value=True)
            self.points = gui.add_slider("Trajectory points", min=1000, max=10000, step=1000, initial_value=10000)
            self.birp = gui.add_checkbox("Bi-RP coordination from demonstrations", initial_value=True,
                                         hint="off: the rigid pin length is the relative reference")
            self.plan_button = gui.add_button("Plan + execute last rollout", color="violet")
            self.rollouts = gui.add_slider("Deploy rollouts", min=1, max=10, step=1, initial_value=5)
            self.deploy_button = gui.add_button("Deploy: head camera -> policy -> CURI", color="violet",
                                                hint="the learning panel's checkpoint, the current goal")
            self.head_image = gui.add_image(np.zeros((180, 320, 3), np.uint8), label="Head camera")
            self.time = gui.add_slider("Time (s)", min=0.0, max=1.0, step=1.0 / REPLAY_HZ, initial_value=0.0,
                                       disabled=True)
            self.drag = gui.add_checkbox("Drag CURI's hands (IK on the pin)", initial_value=False)
            self.info = gui.add_markdown("Run a scripted episode or inference, then plan its last rollout for CURI.")
        self.show.on_update(lambda _: setattr(self.layer, "visible", self.show.value))
        self.plan_button.on_click(lambda _: ctx.jobs.start("Plan + execute", self._plan_job))
        self.deploy_button.on_click(lambda _: ctx.jobs.start("Deploy", self._deploy_job))
        self.time.on_update(lambda _: self.seek(float(self.time.value)))
        self.drag.on_update(lambda _: self._toggle_drag())
        self._gizmos: list = []
        with ctx.state.lock:
            self.hold(ctx.state.env.handle_poses()[0])
        self.show_head_view()

    def show_head_view(self) -> None:
        """What CURI's head camera sees of the simulated dough now: the deploy loop's input (each of
        its rollouts then shows its own frame)."""
        from dgform.deploy.config import DeployConfig
        from dgform.sim.render.rgbd import render_rgbd

        cfg = DeployConfig()
        camera = self.ctx.curi.head_camera(cfg.camera_width, cfg.camera_height)
        with self.ctx.state.lock:
            env = self.ctx.state.env
            particles, pin_ends = env.particles()[0], env.handle_poses()[0, :, :3]
        self.head_image.image = render_rgbd(particles, camera, pin_ends=pin_ends, pin_radius=env.pin_radius).rgb

    def _plan_job(self, progress) -> str:
        from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual
        from dgform.robot.controller import track

        with self.ctx.state.lock:
            episode = self.ctx.state.episode
        if episode is None:
            return "no episode yet: run the scripted rolling or inference first"
        self.show_head_view()
        model = self.relative_model() if self.birp.value else None
        progress.update(0, 2, "planning (Bi-RP + LQT)")
        plan = plan_bimanual(episode.last_rollout, PlanConfig(points=int(self.points.value)), relative_model=model)
        progress.update(1, 2, "tracking on CURI (1 kHz Cartesian impedance control)")
        self.tracking = track(plan, scene=self.ctx.curi, progress=progress)
        duration = float(plan.times[-1])
        self.time.max = duration
        self.time.disabled = False
        self.time.value = duration
        s = self.tracking.stats
        self.info.content = (f"{len(plan.times)} points over {duration:.1f} s; tracking RMS "
                             f"{s['tracking_rms_mm']:.2f} mm, max {s['tracking_max_mm']:.2f} mm; joint-limit "
                             f"violations {s['joint_limit_violations']}; IK failures {s['ik_failures']}")
        return f"CURI tracked the plan: RMS {s['tracking_rms_mm']:.2f} mm"

    def relative_model(self):
        """Bi-RP's relative-motion GMM from the demonstration datasets the demos panel browses (an
        InputError, shown by the job, when there are none: untick Bi-RP for the rigid pin)."""
        from dgform.demos.robot_plans import relative_model_from_demos

        return relative_model_from_demos(self.ctx.paths.demos).model

    def hold(self, handles: np.ndarray) -> bool:
        """Put CURI's hands at the simulated pin's handle poses [2, 7] (one frame for sim and robot)."""
        from dgform.robot.ik import solve_ik

        result = solve_ik(self.ctx.curi, handles, q_init=self.ctx.curi.joint_positions())
        if result.ok:
            self.ctx.curi.reset(result.q)
            self.layer.update()
        return result.ok

    def _deploy_job(self, progress) -> str:
        """The closed loop on the app's simulator: after each rollout the head camera's frame, its
        graph, the dough CURI rolled and CURI where it stopped are shown."""
        from dgform.deploy.loop import Deployment, SimFrames
        from dgform.deploy.config import DeployConfig
        from dgform.core.errors import InputError
        from dgform.learn.checkpoint import load_policy

        state, curi = self.ctx.state, self.ctx.curi
        checkpoint = state.checkpoint  # the one picked in the Inference panel
        if checkpoint is None:
            raise InputError("deploy", "checkpoint", "no checkpoint: train one first")
        cfg = DeployConfig(rollouts=int(self.rollouts.value), points=int(self.points.value))
        model = self.relative_model() if self.birp.value else None
        with state.lock:
            frames = SimFrames(state.env, state.goal_shape, curi.head_camera(cfg.camera_width, cfg.camera_height))
        deployment = Deployment(load_policy(checkpoint), frames, cfg, model, scene=curi)
        rms = []
        for k in range(cfg.rollouts):
            with state.lock:
                r = deployment.rollout(k, progress)
                particles, handles = state.env.particles()[0], state.env.handle_poses()[0]
            self.tracking = r.tracking
            self.head_image.image = r.frame.rgb
            self.ctx.sim.show_frame(particles, handles)
            self.layer.update(r.tracking.qpos[-1])
            rms.append(r.tracking.stats["tracking_rms_mm"])
            self.info.content = (f"rollout {k + 1}/{cfg.rollouts}: binary IoU {r.metrics['binary_iou']:.3f}, "
                                 f"reward {r.metrics['reward']:.2f} % of the initial loss, plan "
                                 f"{r.plan.stats['solve_ms']:.0f} ms, tracking RMS {rms[-1]:.2f} mm")
        return f"deployed {cfg.rollouts} rollouts; tracking RMS up to {max(rms):.2f} mm"

    def _toggle_drag(self) -> None:
        """A gizmo on the pin between CURI's hands: the hands follow it rigidly, by IK."""
        for g in self._gizmos:
            g.remove()
        self._gizmos = []
        if not self.drag.value:
            return
        grip = self.ctx.curi.handle_poses()
        gizmo = self.ctx.server.scene.add_transform_controls(
            "/robot_target", scale=0.15, position=grip[:, :3].mean(axis=0), wxyz=grip[0, 3:])
        gizmo.on_update(lambda event: self.move_pin(np.concatenate([event.target.position, event.target.wxyz])))
        self._gizmos.append(gizmo)

    def move_pin(self, pose: np.ndarray) -> bool:
        """Move both hands so the pin's centre frame goes to ``pose`` [7]; False (and CURI unchanged) if
        IK cannot reach it."""
        from dgform.core.geometry import pose_to_transform, transform_to_pose
        from dgform.robot.ik import solve_ik

        if not np.isfinite(pose).all() or np.linalg.norm(pose[3:]) < 1e-6:
            return False  # a crafted gizmo pose
        hands = self.ctx.curi.handle_poses()
        centre = np.concatenate([hands[:, :3].mean(axis=0), hands[0, 3:]])
        delta = pose_to_transform(pose) @ np.linalg.inv(pose_to_transform(centre))
        targets = transform_to_pose(delta @ pose_to_transform(hands))
        result = solve_ik(self.ctx.curi, targets, q_init=self.ctx.curi.joint_positions())
        if result.ok:
            self.ctx.curi.reset(result.q)
            self.layer.update()
        pos_mm = 1000 * result.error[:, 0].max()
        self.info.content = (f"IK {'reached' if result.ok else 'cannot reach'} the pin target "
                             f"(position error {pos_mm:.2f} mm, {result.iterations} iterations)")
        return result.ok

    def seek(self, t: float) -> None:
        if self.tracking is None:
            return
        qpos = self.tracking.qpos
        k = int(np.clip(round(t * self.ctx.curi.rig.control_rate_hz), 0, len(qpos) - 1))
        self.layer.update(qpos[k])

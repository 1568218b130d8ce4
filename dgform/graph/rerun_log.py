"""Rerun (.rrd) recordings of inference and deployment runs, to inspect rollouts in the rerun viewer.

One timeline ``step`` runs over all rollouts: per step the simulated object graph, the graph the model
predicted, the commanded handles and the pin between them; per rollout the Table-2 metrics as scalars.
The goal graph is static. Files are written atomically (temp file, then rename). Pinned rerun 0.41:
.rrd files are readable one version forward only.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np

from dgform.core.atomic import atomic_path
from dgform.graph.abstraction import EDGES_OO
from dgform.core.rig import RIG

EDGES = np.asarray(EDGES_OO)


def _log_graph(rec, path: str, nodes: np.ndarray, colour) -> None:
    import rerun as rr

    p = np.asarray(nodes, np.float32)[:, :3]
    rec.log(f"{path}/nodes", rr.Points3D(p, colors=colour, radii=0.006))
    rec.log(f"{path}/edges", rr.LineStrips3D(p[EDGES], colors=colour, radii=0.002))


@contextmanager
def _recording(path: str | Path, application_id: str, recording_id: str, goal_obj: np.ndarray):
    """A rerun stream saved atomically to ``path``, the goal graph logged static; flushed on exit."""
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    with atomic_path(path) as tmp:
        rec.save(tmp)
        rec.log("board/goal", rr.Points3D(np.asarray(goal_obj)[:, :3], colors=(30, 200, 90), radii=0.006),
                static=True)
        yield rec
        rec.flush()
        rec.disconnect()


def record_inference(result, path: str | Path, application_id: str = "dgform") -> Path:
    """Write a ``dgform.learn.evaluate.InferenceResult`` to ``path`` (.rrd)."""
    import rerun as rr

    with _recording(path, application_id, f"{result.algo}-{Path(path).stem}", result.goal_obj) as rec:
        step = 0
        for rollout in result.rollouts:
            for t, waypoint in enumerate(rollout.waypoints):
                rec.set_time("step", sequence=step)
                if rollout.observed_ok[t]:
                    _log_graph(rec, "board/observed", rollout.observed_obj[t], (220, 40, 40))
                if rollout.predicted_obj is not None:
                    _log_graph(rec, "board/predicted", rollout.predicted_obj[t], (30, 170, 80))
                handles = np.asarray(waypoint, np.float32)[:, :3]
                rec.log("board/pin", rr.LineStrips3D([handles], colors=(150, 70, 40), radii=RIG.pin_radius_m))
                step += 1
            for key, value in rollout.metrics.items():
                if value is not None and np.isfinite(value):
                    rec.log(f"metrics/{key}", rr.Scalars(float(value)))
    return Path(path)


def record_deployment(result, path: str | Path, application_id: str = "dgform") -> Path:
    """Write a ``dgform.deploy.loop.DeployResult`` to ``path`` (.rrd): per rollout (timeline ``rollout``) the
    head camera's frame and its graph, the plan and the handle path CURI reached, the metrics; per
    waypoint (timeline ``step``) the predicted graph, the simulated one (sim only) and the pin."""
    import rerun as rr

    with _recording(path, application_id, f"deploy-{Path(path).stem}", result.goal_obj) as rec:
        step = 0
        for r in result.rollouts:
            rec.set_time("rollout", sequence=r.index)
            rec.set_time("step", sequence=step)  # the rollout's frame and plan sit at its first step
            rec.log("camera/head/rgb", rr.Image(r.frame.rgb))
            rec.log("camera/head/depth", rr.DepthImage(np.nan_to_num(r.frame.depth), meter=1.0))
            _log_graph(rec, "board/observed", r.frame.graph.features, (220, 40, 40))
            every = max(1, len(r.plan.times) // 500)  # the paths, not every millisecond
            for name, poses, colour in (("planned", r.plan.poses, (90, 90, 230)),
                                        ("reached", r.tracking.handle_poses, (240, 160, 30))):
                rec.log(f"board/robot/{name}", rr.LineStrips3D(np.asarray(poses[::every, :, :3], np.float32)
                                                               .transpose(1, 0, 2), colors=colour, radii=0.002))
            metrics = {**r.metrics, "plan_ms": r.plan.stats["solve_ms"],
                       "tracking_rms_mm": r.tracking.stats["tracking_rms_mm"]}
            for key, value in metrics.items():
                if value is not None and np.isfinite(value):
                    rec.log(f"metrics/{key}", rr.Scalars(float(value)))
            for t, waypoint in enumerate(r.waypoints[1:]):
                rec.set_time("step", sequence=step)
                _log_graph(rec, "board/predicted", r.predicted_obj[t], (30, 170, 80))
                if r.sim_ok is not None and r.sim_ok[t]:
                    _log_graph(rec, "board/simulated", r.sim_obj[t], (200, 60, 200))
                rec.log("board/pin", rr.LineStrips3D([np.asarray(waypoint, np.float32)[:, :3]], colors=(150, 70, 40),
                                                     radii=RIG.pin_radius_m))
                step += 1
    return Path(path)

"""Rerun (.rrd) recordings of the deployment loop, to inspect rollouts in the rerun viewer.

One timeline ``step`` runs over all rollouts: per step the simulated object graph, the graph the model
predicted, the commanded handles and the pin between them; per rollout the Table-2 metrics as scalars.
The goal graph is static. Files are written atomically (temp file, then rename). Pinned rerun 0.41:
.rrd files are readable one version forward only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dgform.atomic import atomic_path
from dgform.graph.abstraction import EDGES_OO

EDGES = np.asarray(EDGES_OO)


def _log_graph(rec, path: str, nodes: np.ndarray, colour) -> None:
    import rerun as rr

    p = np.asarray(nodes, np.float32)[:, :3]
    rec.log(f"{path}/nodes", rr.Points3D(p, colors=colour, radii=0.006))
    rec.log(f"{path}/edges", rr.LineStrips3D(p[EDGES], colors=colour, radii=0.002))


def record_inference(result, path: str | Path, application_id: str = "dgform") -> Path:
    """Write a ``dgform.learn.evaluate.InferenceResult`` to ``path`` (.rrd)."""
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=f"{result.algo}-{Path(path).stem}")
    with atomic_path(path) as tmp:
        rec.save(tmp)
        rec.log("board/goal", rr.Points3D(np.asarray(result.goal_obj)[:, :3], colors=(30, 200, 90), radii=0.006),
                static=True)
        step = 0
        for rollout in result.rollouts:
            for t, waypoint in enumerate(rollout.waypoints):
                rec.set_time("step", sequence=step)
                if rollout.observed_ok[t]:
                    _log_graph(rec, "board/observed", rollout.observed_obj[t], (220, 40, 40))
                if rollout.predicted_obj is not None:
                    _log_graph(rec, "board/predicted", rollout.predicted_obj[t], (30, 170, 80))
                handles = np.asarray(waypoint, np.float32)[:, :3]
                rec.log("board/pin", rr.LineStrips3D([handles], colors=(150, 70, 40), radii=0.03))
                step += 1
            for key, value in rollout.metrics.items():
                if value is not None and np.isfinite(value):
                    rec.log(f"metrics/{key}", rr.Scalars(float(value)))
        rec.flush()
        rec.disconnect()
    return Path(path)

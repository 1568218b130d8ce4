"""The joint trajectory CURI executed, as an MCAP file a robot-side driver can replay.

One JSON-schema channel ``/curi/joint_trajectory`` (Foxglove opens it): per control step a message
shaped like ROS' sensor_msgs/JointState (timestamp, joint names, positions in rad, velocities in
rad/s), logged at its time from the start of the motion. Written atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dgform.core import atomic

TOPIC = "/curi/joint_trajectory"
SCHEMA = {"type": "object", "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "name": {"type": "array", "items": {"type": "string"}},
    "position": {"type": "array", "items": {"type": "number"}},
    "velocity": {"type": "array", "items": {"type": "number"}}}}


def write_joint_trajectory(path: str | Path, times: np.ndarray, names: tuple[str, ...], positions: np.ndarray,
                           velocities: np.ndarray) -> Path:
    """Times [T] (s), positions and velocities [T, J] for joints ``names`` -> ``path`` (.mcap)."""
    from mcap.writer import CompressionType, Writer

    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="dgform-studio")
        sid = w.register_schema(name="dgform.JointState", encoding="jsonschema", data=json.dumps(SCHEMA).encode())
        ch = w.register_channel(topic=TOPIC, message_encoding="json", schema_id=sid)
        names = list(names)
        for t, q, qd in zip(times, np.round(positions, 7).tolist(), np.round(velocities, 6).tolist()):
            ns = int(round(float(t) * 1e9))
            msg = {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}, "name": names,
                   "position": q, "velocity": qd}
            w.add_message(ch, log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
        w.finish()
    return Path(path)

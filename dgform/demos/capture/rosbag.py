"""Writing ZED-style rosbag2 recordings (MCAP storage, ros2msg schemas) as the ROS 2 wrapper does.

``dgform demos synth`` and the import benchmark use this to produce what a real ZED 2i recording
holds: colour (bgra8), depth (32FC1 metres) and CameraInfo, plus the rosbag2 ``metadata.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from mcap.writer import CompressionType

from dgform.core import atomic

_TIME = "builtin_interfaces/Time"
_TIME_DEF = "int32 sec\nuint32 nanosec"
_HEADER_DEF = "builtin_interfaces/Time stamp\nstring frame_id"
_SEP = "=" * 80
_ROI_DEF = "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify"

IMAGE_MSGDEF = "\n".join([
    "std_msgs/Header header", "uint32 height", "uint32 width", "string encoding", "uint8 is_bigendian",
    "uint32 step", "uint8[] data",
    _SEP, "MSG: std_msgs/Header", _HEADER_DEF, _SEP, f"MSG: {_TIME}", _TIME_DEF])
CAMERA_INFO_MSGDEF = "\n".join([
    "std_msgs/Header header", "uint32 height", "uint32 width", "string distortion_model", "float64[] d",
    "float64[9] k", "float64[9] r", "float64[12] p", "uint32 binning_x", "uint32 binning_y",
    "sensor_msgs/RegionOfInterest roi",
    _SEP, "MSG: std_msgs/Header", _HEADER_DEF, _SEP, f"MSG: {_TIME}", _TIME_DEF,
    _SEP, "MSG: sensor_msgs/RegionOfInterest", _ROI_DEF])

ZED_NS = "/zed/zed_node"
COLOR_TOPIC = f"{ZED_NS}/rgb/image_rect_color"
DEPTH_TOPIC = f"{ZED_NS}/depth/depth_registered"
INFO_TOPIC = f"{ZED_NS}/rgb/camera_info"


def _header(stamp_ns: int, frame_id: str) -> dict:
    return {"stamp": {"sec": int(stamp_ns // 1_000_000_000), "nanosec": int(stamp_ns % 1_000_000_000)},
            "frame_id": frame_id}


def image_msg(stamp_ns: int, image: np.ndarray, encoding: str, frame_id: str = "zed_left_camera_optical_frame") -> dict:
    image = np.ascontiguousarray(image)
    h, w = image.shape[:2]
    return {"header": _header(stamp_ns, frame_id), "height": h, "width": w, "encoding": encoding,
            "is_bigendian": 0, "step": image.strides[0], "data": image.tobytes()}


def camera_info_msg(stamp_ns: int, K: np.ndarray, width: int, height: int,
                    frame_id: str = "zed_left_camera_optical_frame") -> dict:
    K = np.asarray(K, float)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {"header": _header(stamp_ns, frame_id), "height": height, "width": width,
            "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": K.ravel().tolist(),
            "r": np.eye(3).ravel().tolist(), "p": P.ravel().tolist(), "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


@dataclass
class Rosbag2Writer:
    """A rosbag2 directory (``metadata.yaml`` + one ``.mcap``); use as a context manager."""

    directory: Path
    compression: CompressionType = CompressionType.ZSTD
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    stamps: list[int] = field(default_factory=list)

    def __enter__(self) -> "Rosbag2Writer":
        from mcap_ros2.writer import Writer

        self.directory = Path(self.directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._file = open(self.mcap_path, "wb")
        self._writer = Writer(self._file, compression=self.compression)
        self._schemas = {
            "sensor_msgs/msg/Image": self._writer.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSGDEF),
            "sensor_msgs/msg/CameraInfo": self._writer.register_msgdef("sensor_msgs/msg/CameraInfo",
                                                                       CAMERA_INFO_MSGDEF),
        }
        return self

    @property
    def mcap_path(self) -> Path:
        return self.directory / f"{self.directory.name}_0.mcap"

    def write(self, topic: str, msg_type: str, msg: dict, stamp_ns: int) -> None:
        self._writer.write_message(topic, self._schemas[msg_type], msg, log_time=stamp_ns, publish_time=stamp_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.types[topic] = msg_type
        self.stamps.append(stamp_ns)

    def __exit__(self, exc_type, exc, tb) -> None:
        self._writer.finish()
        self._file.close()
        if exc_type is None:
            self._write_metadata()

    def _write_metadata(self) -> None:
        start = min(self.stamps) if self.stamps else 0
        duration = (max(self.stamps) - start) if self.stamps else 0
        total = sum(self.counts.values())
        info = {"rosbag2_bagfile_information": {
            "version": 8, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": self.types[t], "serialization_format": "cdr",
                                    "offered_qos_profiles": "", "type_description_hash": ""},
                 "message_count": c} for t, c in self.counts.items()],
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.mcap_path.name],
            "files": [{"path": self.mcap_path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {}, "ros_distro": "humble"}}
        atomic.write_text(self.directory / "metadata.yaml", yaml.safe_dump(info, sort_keys=False))

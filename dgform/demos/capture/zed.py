"""ZED 2i RGB-D input: rosbag2 MCAP recordings (directory or bare .mcap) and folders of exported frames.

Topics are found by suffix (REFERENCE.md): the wrapper's namespace and names changed across versions.
Colour and depth pair by header stamp. Frames stream one at a time (a 60 s 720p recording does not fit
in memory). Frame folders hold ``camera.json`` (K, width, height, optional T_board_camera and fps),
``color_NNNN.png|jpg`` and ``depth_NNNN.png`` (uint16 mm) or ``depth_NNNN.npy`` (float32 m), either
beside it or in ``color/`` and ``depth/``, and optionally ``timestamps.csv`` (frame,time_s).

Every file a folder's import opens (bag files a ``metadata.yaml`` lists, frames, ``camera.json``,
``timestamps.csv``) must resolve inside that folder: a symlink or ``../`` path pointing elsewhere is
refused, so the app's import roots (``app.panels.demos.import_path``) bound everything an import reads.
Frame times must increase and span at most ``MAX_SPAN_S``: a corrupt stamp is refused, not waited on.
"""

from __future__ import annotations

import abc
import math
import re
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml

from dgform.core.camera import Camera, parse_intrinsics
from dgform.demos.capture.cdr import ImageMsg, parse_image
from dgform.demos.capture.config import COLOR_SUFFIXES, DEPTH_SUFFIXES, INFO_SUFFIXES
from dgform.core.errors import InputError
from dgform.graph.frame_io import _imread, load_rgb  # both check an image's size before decoding it
from dgform.core.npio import read_json, read_numpy

IMAGE_TYPE = "sensor_msgs/msg/Image"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
# encoding -> (bytes per pixel, cv2 conversion code name to RGB or None)
COLOR_ENCODINGS = {"bgra8": (4, "COLOR_BGRA2RGB"), "bgr8": (3, "COLOR_BGR2RGB"), "rgb8": (3, None),
                   "rgba8": (4, "COLOR_RGBA2RGB")}
MAX_SPAN_S = 24 * 3600.0
"""Longest time from a recording's first frame to its last: a capture lasts minutes; more is a bad stamp."""


def inside(folder: Path, path: Path) -> Path:
    """``path`` if it resolves (symlinks followed) inside ``folder``; else the import is refused."""
    if not path.resolve().is_relative_to(folder.resolve()):
        raise InputError(path, "", f"points outside the capture folder {folder} (a symlink or '..' path); "
                         "expected the capture's files inside it")
    return path


@dataclass
class RGBDFrame:
    index: int
    t: float
    """Seconds since the source's first frame."""
    rgb: np.ndarray | None
    """None when the frames were read for their depth only (``frames(colour=False)``)."""
    depth: np.ndarray


@dataclass
class RGBDSource(abc.ABC):
    """A stream of paired RGB-D frames plus what is known about the camera."""

    path: Path
    K: np.ndarray | None = None
    width: int = 0
    height: int = 0
    T_board_camera: np.ndarray | None = None
    expected_frames: int = 0
    unpaired: int = 0
    topics: dict[str, str] = field(default_factory=dict)

    @abc.abstractmethod
    def frames(self, stride: int = 1, colour: bool = True) -> Iterator[RGBDFrame]:
        """Paired frames in time order, every ``stride``-th pixel (K scales by 1/stride); without
        ``colour`` only the depth images are decoded (a pass that needs no colours, as the sync's)."""


def open_rgbd(path: str | Path, pair_tolerance_s: float = 0.02) -> RGBDSource:
    """A rosbag2 directory, a bare .mcap file, or a folder of exported frames."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "", "not found (expected a rosbag2 directory, an .mcap file or a frame folder)")
    if path.is_file():
        if path.suffix != ".mcap":
            raise InputError(path, "", "expected an .mcap file, a rosbag2 directory or a frame folder")
        return McapSource.open(path, [path], pair_tolerance_s)
    meta = path / "metadata.yaml"
    if meta.exists():
        return McapSource.open(path, _bag_files(path, inside(path, meta)), pair_tolerance_s)
    mcaps = [inside(path, p) for p in sorted(path.glob("*.mcap"))]
    if mcaps:
        return McapSource.open(path, mcaps, pair_tolerance_s)
    if (path / "camera.json").exists():
        return FolderSource.open(path)
    raise InputError(path, "", "no metadata.yaml, .mcap file or camera.json in this folder")


def _bag_files(path: Path, meta: Path) -> list[Path]:
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        storage = info.get("storage_identifier", "")
        rel = info.get("relative_file_paths") or []
    except (yaml.YAMLError, UnicodeDecodeError, TypeError, KeyError, AttributeError, RecursionError) as e:
        raise InputError(meta, "", f"not a rosbag2 metadata.yaml ({type(e).__name__})") from None
    if storage != "mcap":
        raise InputError(meta, "storage_identifier", f"{storage!r}; expected 'mcap' "
                         "(convert sqlite3 bags with `ros2 bag convert`)")
    files = [inside(path, path / str(r)) for r in rel]
    missing = [f.name for f in files if not f.exists()]
    if not files or missing:
        raise InputError(meta, "relative_file_paths", f"missing bag files {missing or '(none listed)'}")
    return files


def _mcap_error(path: Path, where: str, e: Exception) -> InputError:
    return InputError(path, where, f"unreadable MCAP data ({type(e).__name__}: {e}); "
                      "expected a complete rosbag2 MCAP recording")


@dataclass
class McapSource(RGBDSource):
    files: list[Path] = field(default_factory=list)
    pair_tolerance_s: float = 0.02

    @classmethod
    def open(cls, path: Path, files: list[Path], pair_tolerance_s: float) -> "McapSource":
        from mcap.reader import make_reader

        channels: dict[str, str] = {}
        counts: dict[str, int] = {}
        for f in files:
            try:
                with open(f, "rb") as fh:
                    summary = make_reader(fh).get_summary()
            except Exception as e:  # the mcap reader raises many types on corrupt input
                raise _mcap_error(f, "summary", e) from None
            if summary is None:
                raise InputError(f, "summary", "no MCAP summary section (file truncated?)")
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                channels[ch.topic] = schema.name if schema else ""
                if summary.statistics:
                    counts[ch.topic] = counts.get(ch.topic, 0) + summary.statistics.channel_message_counts.get(cid, 0)
        topics = {
            "color": _by_suffix(path, channels, COLOR_SUFFIXES, IMAGE_TYPE, "colour image"),
            "depth": _by_suffix(path, channels, DEPTH_SUFFIXES, IMAGE_TYPE, "depth image"),
            "info": _by_suffix(path, channels, INFO_SUFFIXES, INFO_TYPE, "camera_info"),
        }
        src = cls(path, topics=topics, expected_frames=counts.get(topics["color"], 0), files=files,
                  pair_tolerance_s=pair_tolerance_s)
        first_info = next((m for _, m in src._messages([topics["info"]], decode=True)), None)
        if first_info is None:
            raise InputError(path, topics["info"], "no CameraInfo message; expected the camera intrinsics")
        src._set_info(first_info)
        return src

    def _messages(self, wanted: list[str], decode: bool = False) -> Iterator[tuple[str, object]]:
        """(topic, message) in log-time order: ROS-decoded, or images parsed without copying pixels."""
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        for f in self.files:
            with open(f, "rb") as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                it = (reader.iter_decoded_messages if decode else reader.iter_messages)(
                    topics=wanted, log_time_order=True)
                k = 0
                while True:
                    try:
                        item = next(it)
                        msg = item[3] if decode else parse_image(item[2].data)
                    except StopIteration:
                        break
                    except Exception as e:  # corrupt chunk, bad CDR, bad schema
                        raise _mcap_error(f, f"message {k}", e) from None
                    k += 1
                    yield item[1].topic, msg

    def frames(self, stride: int = 1, colour: bool = True) -> Iterator[RGBDFrame]:
        tol = int(self.pair_tolerance_s * 1e9)
        pending = {"color": deque(), "depth": deque()}
        role = {v: k for k, v in self.topics.items()}
        t0 = last = None
        index = 0
        self.unpaired = 0
        for topic, msg in self._messages([self.topics["color"], self.topics["depth"]]):
            kind = role[topic]
            stamp = msg.stamp_ns
            other = pending["depth" if kind == "color" else "color"]
            while other and other[0][0] < stamp - tol:
                other.popleft()
                self.unpaired += 1
            if other and abs(other[0][0] - stamp) <= tol:
                o_stamp, o_msg = other.popleft()
                color, depth = (msg, o_msg) if kind == "color" else (o_msg, msg)
                t = min(stamp, o_stamp)
                t0 = t if t0 is None else t0
                if last is not None and t <= last:
                    raise InputError(self.path, f"frame {index}", f"header stamp {t} ns is not after the previous "
                                     f"frame's {last} ns; expected increasing stamps")
                if (t - t0) * 1e-9 > MAX_SPAN_S:
                    raise InputError(self.path, f"frame {index}", f"header stamp {t} ns is {(t - t0) * 1e-9:.3g} s "
                                     f"after the first frame's; expected a recording of at most {MAX_SPAN_S:.0f} s")
                last = t
                rgb = self._color(color, index, stride) if colour else None
                d = self._depth(depth, index, stride)
                if rgb is not None and d.shape != rgb.shape[:2]:
                    raise InputError(self.path, f"frame {index}", f"depth is {d.shape[1]}x{d.shape[0]} but colour "
                                     f"is {rgb.shape[1]}x{rgb.shape[0]}; expected registered images of one size")
                yield RGBDFrame(index, (t - t0) * 1e-9, rgb, d)
                index += 1
            else:
                pending[kind].append((stamp, msg))
        self.unpaired += len(pending["color"]) + len(pending["depth"])
        if index == 0:
            raise InputError(self.path, "frames", f"no colour/depth pairs on {self.topics['color']} and "
                             f"{self.topics['depth']}; expected matching header stamps")

    def _set_info(self, msg) -> None:
        try:  # a mangled schema can decode to a message without these fields, or of other types
            K = np.asarray(msg.k, float).reshape(3, 3)
            width, height = int(msg.width), int(msg.height)
        except (AttributeError, TypeError, ValueError) as e:
            raise InputError(self.path, self.topics["info"], f"CameraInfo lacks k/width/height ({e})") from None
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or width == 0 or height == 0:
            raise InputError(self.path, self.topics["info"], "CameraInfo has no valid intrinsics "
                             "(k[0], k[4] > 0 and a non-zero size expected)")
        self.K, self.width, self.height = K, width, height

    def _image_bytes(self, msg: ImageMsg, index: int, bpp: int) -> np.ndarray:
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        data = msg.data
        if h == 0 or w == 0 or step < w * bpp or len(data) < step * h:
            raise InputError(self.path, f"frame {index}", f"{msg.encoding} image {w}x{h} step {step} has "
                             f"{len(data)} bytes; expected at least {w * bpp * h}")
        if (w, h) != (self.width, self.height):
            raise InputError(self.path, f"frame {index}", f"image is {w}x{h} but CameraInfo says "
                             f"{self.width}x{self.height}; expected one size")
        return np.frombuffer(data, np.uint8, count=step * h).reshape(h, step)[:, : w * bpp]

    def _color(self, msg: ImageMsg, index: int, stride: int) -> np.ndarray:
        import cv2

        enc = COLOR_ENCODINGS.get(msg.encoding)
        if enc is None:
            raise InputError(self.path, f"frame {index}", f"colour encoding {msg.encoding!r}; expected one of "
                             f"{sorted(COLOR_ENCODINGS)}")
        bpp, code = enc
        img = self._image_bytes(msg, index, bpp).reshape(msg.height, msg.width, bpp)[::stride, ::stride]
        return cv2.cvtColor(img, getattr(cv2, code)) if code is not None else np.ascontiguousarray(img)

    def _depth(self, msg: ImageMsg, index: int, stride: int) -> np.ndarray:
        if msg.encoding == "32FC1":
            raw = self._image_bytes(msg, index, 4)
            d = raw.view(">f4" if msg.is_bigendian else "<f4")[::stride, ::stride].astype(np.float32)
        elif msg.encoding == "16UC1":
            raw = self._image_bytes(msg, index, 2)
            mm = raw.view(">u2" if msg.is_bigendian else "<u2")[::stride, ::stride]
            d = np.where(mm > 0, mm.astype(np.float32) * 1e-3, np.nan).astype(np.float32)
        else:
            raise InputError(self.path, f"frame {index}", f"depth encoding {msg.encoding!r}; expected 32FC1 or 16UC1")
        d[~np.isfinite(d) | (d <= 0)] = np.nan
        return d


def _by_suffix(path: Path, channels: dict[str, str], suffixes: tuple[str, ...], msg_type: str, what: str) -> str:
    for suffix in suffixes:
        for topic, schema in channels.items():
            if topic.rstrip("/").endswith(suffix) and schema == msg_type:
                return topic
    raise InputError(path, "topics", f"no {what} topic (expected a {msg_type} topic ending in "
                     f"{' or '.join(suffixes)}); found {sorted(channels) or 'none'}")


@dataclass
class FolderSource(RGBDSource):
    pairs: list[tuple[Path, Path]] = field(default_factory=list)
    times: np.ndarray | None = None

    @classmethod
    def open(cls, path: Path) -> "FolderSource":
        cam_path = inside(path, path / "camera.json")
        obj = read_json(cam_path, "a camera.json (K, width, height)")
        if not isinstance(obj, dict) or "width" not in obj or "height" not in obj:
            raise InputError(cam_path, "", "expected a JSON object with K (3x3, positive focal lengths), width, height")
        K, width, height = parse_intrinsics(obj, cam_path)
        T = Camera.from_json(obj, cam_path).T_board_camera if "T_board_camera" in obj else None
        colors = _indexed(path, ("color", "rgb"), (".png", ".jpg"))
        depths = _indexed(path, ("depth",), (".png", ".npy"))
        common = sorted(set(colors) & set(depths))
        if not common:
            raise InputError(path, "frames", "no colour/depth pairs (expected color_NNNN.png + depth_NNNN.png|npy)")
        times = _folder_times(path, obj, common)
        src = cls(path, K, width, height, T, len(common), len(colors) + len(depths) - 2 * len(common),
                  pairs=[(colors[i], depths[i]) for i in common], times=times)
        return src

    def frames(self, stride: int = 1, colour: bool = True) -> Iterator[RGBDFrame]:
        for k, (cpath, dpath) in enumerate(self.pairs):
            rgb = load_rgb(cpath) if colour else None
            if dpath.suffix == ".npy":
                d = read_numpy(dpath, "a .npy depth array (float32 metres)")
                real = not isinstance(d, dict) and (np.issubdtype(d.dtype, np.floating) or
                                                    np.issubdtype(d.dtype, np.integer))
                if not real or d.ndim != 2:
                    raise InputError(dpath, f"frame {k}", "expected a 2-D array of depths in metres")
                depth = d.astype(np.float32)
            else:
                raw = _imread(dpath, "a 16-bit PNG")
                if raw.dtype != np.uint16 or raw.ndim != 2:
                    raise InputError(dpath, f"frame {k}", "expected a single-channel 16-bit PNG (millimetres)")
                depth = np.where(raw > 0, raw.astype(np.float32) * 1e-3, np.nan).astype(np.float32)
            shape = (self.height, self.width) if rgb is None else rgb.shape[:2]
            if depth.shape != shape or depth.shape != (self.height, self.width):
                raise InputError(dpath, f"frame {k}", f"depth {depth.shape[::-1]} and colour {shape[::-1]} "
                                 f"differ or are not {self.width}x{self.height}; expected one size")
            depth = np.ascontiguousarray(depth[::stride, ::stride])
            depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
            rgb = None if rgb is None else np.ascontiguousarray(rgb[::stride, ::stride])
            yield RGBDFrame(k, float(self.times[k]), rgb, depth)


def _indexed(path: Path, prefixes: tuple[str, ...], exts: tuple[str, ...]) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for prefix in prefixes:
        for p in list(path.glob(f"{prefix}_*")) + list((path / prefix).glob("*")):
            m = re.search(r"(\d+)$", p.stem)
            if p.suffix.lower() in exts and m:
                out.setdefault(int(m.group(1)), inside(path, p))
    return out


def _folder_times(path: Path, obj: dict, indices: list[int]) -> np.ndarray:
    ts_path = path / "timestamps.csv"
    if ts_path.exists():
        try:
            table = np.loadtxt(inside(path, ts_path), delimiter=",", skiprows=1, ndmin=2)
        except (ValueError, UnicodeDecodeError) as e:
            raise InputError(ts_path, "", f"expected rows 'frame,time_s' of numbers ({e})") from None
        if table.shape[1] < 2:
            raise InputError(ts_path, "", f"{table.shape[1]} column(s); expected rows 'frame,time_s'")
        bad = ~np.isfinite(table[:, :2]).all(axis=1) | (table[:, 0] != np.round(table[:, 0]))
        if bad.any():
            raise InputError(ts_path, f"row {int(np.argmax(bad)) + 1} after the header",
                             "expected a whole frame number and a finite time (no NaN or infinity)")
        lookup = dict(zip(table[:, 0].astype(int), table[:, 1]))
        missing = [i for i in indices if i not in lookup]
        if missing:
            raise InputError(ts_path, f"frame {missing[0]}", "no time for this frame")
        t = np.array([lookup[i] for i in indices], float)
    else:
        ts_path = path / "camera.json"
        fps = obj.get("fps")
        if type(fps) not in (int, float) or not math.isfinite(fps) or fps <= 0:
            raise InputError(ts_path, "fps", "no timestamps.csv and no positive 'fps'")
        t = np.asarray(indices, float) / float(fps)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise InputError(ts_path, "", "frame times do not increase")
    if t[-1] - t[0] > MAX_SPAN_S:
        raise InputError(ts_path, "", f"frames span {t[-1] - t[0]:.3g} s; expected a recording of at most "
                         f"{MAX_SPAN_S:.0f} s")
    return t - t[0]

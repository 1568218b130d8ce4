"""Demonstration datasets on disk: one MCAP per demonstration plus its curation JSON beside it.

``demos/<name>.mcap`` holds JSON-schema channels Foxglove can open: ``/demo/info`` (one message:
source, sync, camera), ``/graph/object`` (the 9-node object graph per frame), ``/handles``
(foxglove.PosesInFrame, left then right handle, board frame), ``/thumbnails``
(foxglove.CompressedImage, every k-th frame) and ``/rollouts`` (frame ranges). ``demos/<name>.curation.json``
holds status (pending/accepted/rejected), trim range [start, end) in frames, and notes. Both are
written atomically. ``usable_demos`` is the one curation filter every consumer applies (imitation,
Bi-RP's relative motion); ``trimmed_rollouts`` the frame ranges a demonstration contributes and
``transitions`` which frame pairs a learner may use (same rollout, inside the trim, both graphs good).
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from dgform.core import atomic
from dgform.core.errors import InputError
from dgform.core.npio import read_json

FORMAT = "dgform-demo-1"
STATUSES = ("pending", "accepted", "rejected")
T_INFO, T_GRAPH, T_HANDLES, T_THUMBS, T_ROLLOUTS = "/demo/info", "/graph/object", "/handles", "/thumbnails", "/rollouts"

_STAMP = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
SCHEMAS: dict[str, tuple[str, dict]] = {
    T_INFO: ("dgform.DemoInfo", {"type": "object", "properties": {"format": {"type": "string"},
                                                                  "frames": {"type": "integer"}}}),
    T_GRAPH: ("dgform.ObjectGraph", {"type": "object", "properties": {
        "timestamp": _STAMP, "frame": {"type": "integer"}, "ok": {"type": "boolean"},
        "reason": {"type": "string"}, "area_m2": {"type": "number"},
        "nodes": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        "features": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}}}),
    T_HANDLES: ("foxglove.PosesInFrame", {"type": "object", "properties": {
        "timestamp": _STAMP, "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": {"type": "object", "properties": {
            "position": _VEC3, "orientation": _QUAT}}}}}),
    T_THUMBS: ("foxglove.CompressedImage", {"type": "object", "properties": {
        "timestamp": _STAMP, "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"}, "format": {"type": "string"}}}),
    T_ROLLOUTS: ("dgform.Rollouts", {"type": "object", "properties": {
        "rollouts": {"type": "array", "items": {"type": "array", "items": {"type": "integer"}}}}}),
}


@dataclass
class Curation:
    status: str = "pending"
    trim: tuple[int, int] | None = None
    """Frames [start, end) kept for training; None keeps all."""
    notes: list[str] = field(default_factory=list)
    updated_utc: str = ""

    @property
    def curated(self) -> bool:
        return self.status != "pending" or self.trim is not None or bool(self.notes)

    def to_json(self) -> dict:
        d = asdict(self)
        d["trim"] = list(self.trim) if self.trim is not None else None
        return d


@dataclass
class DemoInfo:
    name: str
    path: str
    frames: int
    rollouts: int
    duration_s: float
    status: str
    trim: tuple[int, int] | None
    notes: list[str]
    error: str | None = None
    """Why the demonstration could not be read (status "error"); one bad file does not hide the rest."""
    source: str = "capture"
    """Where it came from: an imported "capture", or "teleop" (recorded in the simulator)."""


@dataclass
class DemoRecord:
    """What an importer hands to ``write_demo``: per-frame arrays in the board frame."""

    times: np.ndarray          # [T] seconds from the first frame
    obj: np.ndarray            # [T,9,4] object node features
    nodes: np.ndarray          # [T,9,3] node positions
    ok: np.ndarray             # [T] graph extraction succeeded
    reasons: list[str]         # [T] why not, where not ok
    area_m2: np.ndarray        # [T]
    handles: np.ndarray        # [T,2,7] left/right handle pose (x, y, z, qw, qx, qy, qz)
    rollouts: list[tuple[int, int]]
    thumbnails: dict[int, bytes]
    info: dict[str, Any]


@dataclass
class Demo:
    name: str
    path: Path
    graph: Any                 # dgform.graph.dynamic.DynamicGraph
    nodes: np.ndarray
    rollouts: list[tuple[int, int]]
    curation: Curation
    thumbnails: dict[int, bytes]
    info: dict[str, Any]

    @property
    def frames(self) -> int:
        return len(self.graph.times)


NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")


def named_path(root: str | Path, name: str, what: str = "dataset") -> Path:
    """``root / name`` for a plain name (letters, digits, ``._-``; no separators, no leading dot), so
    a name from the browser cannot reach outside ``root`` (``../../x`` is refused)."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or ".." in name:
        raise InputError(f"{what} name", repr(name)[:80], "expected a plain name: letters, digits, '.', '_' or "
                                                          "'-', not starting with '.', at most 128 characters")
    return Path(root) / name


def demo_paths(path: str | Path) -> tuple[Path, Path]:
    """(``NAME.mcap``, ``NAME.curation.json``) for ``demos/NAME`` or ``demos/NAME.mcap``."""
    p = Path(path)
    base = p.with_suffix("") if p.suffix == ".mcap" else p
    return base.with_name(base.name + ".mcap"), base.with_name(base.name + ".curation.json")


def _stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def write_demo(path: str | Path, rec: DemoRecord) -> Path:
    """Write the demonstration MCAP atomically (deterministic bytes for identical input)."""
    from mcap.writer import CompressionType, Writer

    mcap_path, _ = demo_paths(path)
    with atomic.atomic_path(mcap_path) as tmp, open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="dgform-studio")
        ch = {}
        for topic, (name, schema) in SCHEMAS.items():
            sid = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)

        def put(topic: str, t: float, obj: dict) -> None:
            ns = int(round(t * 1e9))
            w.add_message(ch[topic], log_time=ns, publish_time=ns, data=json.dumps(obj).encode())

        t0 = float(rec.times[0]) if len(rec.times) else 0.0
        put(T_INFO, t0, {"format": FORMAT, "frames": len(rec.times),
                         "rollouts": [list(r) for r in rec.rollouts], **rec.info})
        put(T_ROLLOUTS, t0, {"rollouts": [list(r) for r in rec.rollouts]})
        for k, t in enumerate(rec.times):
            stamp = _stamp(t)
            put(T_GRAPH, t, {"timestamp": stamp, "frame": k, "ok": bool(rec.ok[k]), "reason": rec.reasons[k],
                             "area_m2": float(rec.area_m2[k]), "nodes": np.round(rec.nodes[k], 6).tolist(),
                             "features": np.round(rec.obj[k], 6).tolist()})
            poses = [{"position": dict(zip("xyz", np.round(h[:3], 6).tolist())),
                      "orientation": dict(zip("wxyz", np.round(h[3:], 7).tolist()))} for h in rec.handles[k]]
            put(T_HANDLES, t, {"timestamp": stamp, "frame_id": "board", "poses": poses})
            if k in rec.thumbnails:
                put(T_THUMBS, t, {"timestamp": stamp, "frame_id": "zed_left_camera_optical_frame",
                                  "format": "jpeg", "data": base64.b64encode(rec.thumbnails[k]).decode()})
        w.finish()
    return mcap_path


def _read_messages(mcap_path: Path, topics: list[str] | None = None) -> Iterator[tuple[str, dict]]:
    from mcap.reader import make_reader

    try:
        with open(mcap_path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=topics):
                yield channel.topic, json.loads(message.data)
    except FileNotFoundError:
        raise InputError(mcap_path, "", "demonstration file not found") from None
    except Exception as e:  # corrupt MCAP or JSON: the reader raises many types
        raise InputError(mcap_path, "messages", f"unreadable demonstration ({type(e).__name__}: {e})") from None


def read_info(path: str | Path) -> dict:
    mcap_path, _ = demo_paths(path)
    for _, msg in _read_messages(mcap_path, [T_INFO]):
        if isinstance(msg, dict) and msg.get("format") == FORMAT:
            if type(msg.get("frames")) is not int or msg["frames"] < 0:
                raise InputError(mcap_path, f"{T_INFO} frames", "expected a count of frames")
            return msg
    raise InputError(mcap_path, T_INFO, f"no {FORMAT} info message; expected a dgform demonstration")


def load_curation(path: str | Path, frames: int | None = None) -> Curation:
    """The curation beside a demonstration (pending when there is none); with ``frames``, the trim
    must also lie within them."""
    _, cur_path = demo_paths(path)
    if not cur_path.exists():
        return Curation()
    d = read_json(cur_path, "a curation file (status/trim/notes)")
    if not isinstance(d, dict):
        raise InputError(cur_path, "top level", f"{type(d).__name__}; expected a JSON object with status/trim/notes")
    status, trim, notes = d.get("status", "pending"), d.get("trim"), d.get("notes", [])
    if status not in STATUSES:
        raise InputError(cur_path, "status", f"{str(status)[:40]!r}; expected one of {STATUSES}")
    if trim is not None:
        ints = isinstance(trim, list) and len(trim) == 2 and all(type(x) is int for x in trim)
        if not ints or not 0 <= trim[0] < trim[1] or (frames is not None and trim[1] > frames):
            raise InputError(cur_path, "trim", f"{str(trim)[:40]}; expected [start, end] with 0 <= start < end"
                             + (f" <= {frames} frames" if frames is not None else ""))
        trim = (trim[0], trim[1])
    notes = [notes] if isinstance(notes, str) else notes
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        raise InputError(cur_path, "notes", "expected a list of texts")
    return Curation(status, trim, notes, str(d.get("updated_utc", "")))


def save_curation(path: str | Path, *, status: str | None = None, trim: tuple[int, int] | None = None,
                  clear_trim: bool = False, note: str | None = None) -> Curation:
    """Update a demonstration's curation (only the given fields) and write it atomically.

    The read-modify-write runs under a file lock, so concurrent curations (two CLI calls, the app and
    the CLI) each see the other's change: no note is lost.
    """
    mcap_path, cur_path = demo_paths(path)
    info = read_info(mcap_path)
    with atomic.locked(cur_path):
        cur = load_curation(mcap_path, info["frames"])
        if status is not None:
            if status not in STATUSES:
                raise InputError(cur_path, "status", f"{status!r}; expected one of {STATUSES}")
            cur.status = status
        if clear_trim:
            cur.trim = None
        if trim is not None:
            a, b = int(trim[0]), int(trim[1])
            if not 0 <= a < b <= info["frames"]:
                raise InputError(mcap_path, "trim", f"[{a}, {b}) outside the {info['frames']} frames; "
                                 "expected 0 <= start < end <= frames")
            cur.trim = (a, b)
        if note:
            cur.notes.append(note)
        cur.updated_utc = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        atomic.write_json(cur_path, cur.to_json())
    return cur


def list_demos(root: str | Path = "demos") -> list[DemoInfo]:
    """Every demonstration under ``root`` (not recursive), sorted by name. Each file is read whole, so
    one whose later messages are damaged is listed as ``error``, not as a dataset to train on."""
    out = []
    for p in sorted(Path(root).glob("*.mcap")):
        try:
            demo = load_demo(p)
            info, cur = demo.info, demo.curation
            out.append(DemoInfo(p.stem, str(p), info["frames"], len(info.get("rollouts", [])),
                                float(info.get("duration_s", 0.0)), cur.status, cur.trim, cur.notes,
                                source=str(info.get("source", "capture"))))
        except InputError as e:
            out.append(DemoInfo(p.stem, str(p), 0, 0, 0.0, "error", None, [], str(e)))
        except (TypeError, ValueError) as e:  # an info message with fields of the wrong type
            problem = InputError(p, T_INFO, f"malformed ({type(e).__name__}: {e})")
            out.append(DemoInfo(p.stem, str(p), 0, 0, 0.0, "error", None, [], str(problem)))
    return out


def load_demo(path: str | Path) -> Demo:
    from dgform.graph.dynamic import DynamicGraph

    mcap_path, _ = demo_paths(path)
    info, rollouts = None, []
    times, obj, nodes, ok, handles, thumbs_by_t = [], [], [], [], [], {}
    for topic, m in _read_messages(mcap_path):
        try:
            if topic == T_INFO:
                info = m
            elif topic == T_ROLLOUTS:
                rollouts = [(int(a), int(b)) for a, b in m["rollouts"]]
            elif topic == T_GRAPH:
                times.append(m["timestamp"]["sec"] + m["timestamp"]["nsec"] * 1e-9)
                obj.append(m["features"])
                nodes.append(m["nodes"])
                ok.append(bool(m["ok"]))
            elif topic == T_HANDLES:
                handles.append([[p["position"][k] for k in "xyz"] + [p["orientation"][k] for k in "wxyz"]
                                for p in m["poses"]])
            elif topic == T_THUMBS:
                key = (m["timestamp"]["sec"], m["timestamp"]["nsec"])
                thumbs_by_t[key] = base64.b64decode(m["data"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(mcap_path, f"{topic} message", f"malformed ({type(e).__name__}: {e})") from None
    if info is None or len(handles) != len(times) or info.get("frames") != len(times):
        raise InputError(mcap_path, T_INFO, "frames, graphs and handle poses do not match; expected one of each per frame")
    t = np.asarray(times, float)
    index = {(int(round(x * 1e9)) // 1_000_000_000, int(round(x * 1e9)) % 1_000_000_000): k for k, x in enumerate(t)}
    thumbs = {index[k]: v for k, v in thumbs_by_t.items() if k in index}
    try:
        arrays = {"times": t, "obj": np.asarray(obj, float), "manip": np.asarray(handles, float),
                  "ok": np.asarray(ok, bool)}
    except (TypeError, ValueError) as e:  # ragged lists, non-numbers
        raise InputError(mcap_path, T_GRAPH, f"graph arrays of the wrong shape ({e})") from None
    graph = DynamicGraph.from_dict(arrays, str(mcap_path))
    return Demo(mcap_path.stem, mcap_path, graph, np.asarray(nodes, float).reshape(len(t), 9, 3), rollouts,
                load_curation(mcap_path, len(t)), thumbs, info)


UNUSED_STATUSES = ("rejected", "error")
"""Curation statuses whose demonstrations nothing learns or plans from (``error``: ``list_demos``
could not read the file)."""


def usable_demos(root: str | Path) -> list[Demo]:
    """The demonstrations under ``root`` that learning and planning use, loaded: every readable
    dataset not rejected (pending or accepted). Each consumer then takes what it needs of them
    (``transitions``, ``trimmed_rollouts``)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "", "demonstration folder not found")
    return [load_demo(d.path) for d in list_demos(root) if d.status not in UNUSED_STATUSES]


def trimmed_rollouts(demo: Demo) -> list[tuple[int, int]]:
    """Each rollout's frame range [start, end) cut to the curation's trim; ranges left empty drop out."""
    lo, hi = demo.curation.trim or (0, demo.frames)
    cut = [(max(a, lo), min(b, hi, demo.frames)) for a, b in demo.rollouts]
    return [(a, b) for a, b in cut if b > a]


def transitions(demo: Demo) -> np.ndarray:
    """Frame indices t whose transition t -> t+1 is usable: same rollout, inside the trim, both graphs ok."""
    n = demo.frames
    keep = np.zeros(n, bool)
    for a, b in trimmed_rollouts(demo):
        keep[a:b - 1] = True
    ok = np.asarray(demo.graph.ok, bool)
    keep[:-1] &= ok[:-1] & ok[1:]
    keep[-1] = False
    return np.flatnonzero(keep)

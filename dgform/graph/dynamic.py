"""A dynamic graph: the time sequence of heterogeneous graphs that demonstrations, rollouts and the
app exchange (paper Section III-B: each static graph G_t is a snapshot of the dynamic graph).

Stored as plain numpy (times [T] s, obj [T,9,4], manip [T,2,7], ok [T]); frames where the graph
abstraction failed keep ok = False (their object features are not meaningful). ``batch()`` turns a
sequence into the one batched graph type, ``dgform.graph.batch.Obs`` (torch is imported only then, so
reading demonstrations stays torch-free).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dgform.core.errors import InputError
from dgform.graph.abstraction import N_FEATURES, N_OBJECT_NODES

_SHAPES = {"obj": (N_OBJECT_NODES, N_FEATURES), "manip": (2, 7)}


class GraphFrame(NamedTuple):
    time: float
    obj: np.ndarray
    manip: np.ndarray
    ok: bool


@dataclass
class DynamicGraph:
    times: np.ndarray
    obj: np.ndarray
    manip: np.ndarray
    ok: np.ndarray
    goal: np.ndarray | None = None
    """Optional [9,4] goal object graph the sequence works towards (rollouts have one)."""

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        T = len(self.times)
        self.obj = np.asarray(self.obj, dtype=np.float32).reshape((T,) + _SHAPES["obj"])
        self.manip = np.asarray(self.manip, dtype=np.float32).reshape((T,) + _SHAPES["manip"])
        self.ok = np.asarray(self.ok, dtype=bool).reshape(T)
        if self.goal is not None:
            self.goal = np.asarray(self.goal, dtype=np.float32).reshape(_SHAPES["obj"])
        if T > 1 and np.any(np.diff(self.times) < 0):
            raise InputError("DynamicGraph", "times", "timestamps must be non-decreasing")

    @classmethod
    def empty(cls, goal: np.ndarray | None = None) -> "DynamicGraph":
        return cls(np.zeros(0), np.zeros((0,) + _SHAPES["obj"]), np.zeros((0,) + _SHAPES["manip"]),
                   np.zeros(0, bool), goal)

    def __len__(self) -> int:
        return len(self.times)

    def __getitem__(self, idx) -> "DynamicGraph":
        """Slice (or index with an array/list) along time; an int gives a length-1 sequence."""
        if isinstance(idx, (int, np.integer)):
            idx = [int(idx)]
        return DynamicGraph(self.times[idx], self.obj[idx], self.manip[idx], self.ok[idx], self.goal)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self) else 0.0

    def index_at(self, t: float) -> int:
        """Index of the latest frame at or before time ``t`` (the first frame before the start)."""
        if not len(self):
            raise IndexError("DynamicGraph is empty")
        return int(max(np.searchsorted(self.times, t, side="right") - 1, 0))

    def at(self, t: float) -> GraphFrame:
        """The graph shown at time ``t`` (sample and hold)."""
        i = self.index_at(t)
        return GraphFrame(float(self.times[i]), self.obj[i], self.manip[i], bool(self.ok[i]))

    def between(self, t0: float, t1: float) -> "DynamicGraph":
        """Frames with t0 <= time <= t1 (for trimming and splitting into rollouts)."""
        return self[(self.times >= t0) & (self.times <= t1)]

    def append(self, time: float, obj: np.ndarray, manip: np.ndarray, ok: bool) -> "DynamicGraph":
        """A new sequence with one more frame (sequences are values; use ``concat`` for many)."""
        return DynamicGraph.concat([self, DynamicGraph([time], [obj], [manip], [ok], self.goal)])

    @staticmethod
    def concat(parts: list["DynamicGraph"]) -> "DynamicGraph":
        if not parts:
            raise ValueError("DynamicGraph.concat needs at least one part")
        return DynamicGraph(np.concatenate([p.times for p in parts]), np.concatenate([p.obj for p in parts]),
                            np.concatenate([p.manip for p in parts]), np.concatenate([p.ok for p in parts]),
                            parts[0].goal)

    def batch(self, goal: np.ndarray | None = None, device="cpu"):
        """All frames as one ``Obs`` batch (B = T) towards ``goal`` [9,4] (default: the sequence's own)."""
        import torch

        from dgform.graph.batch import Obs

        goal = self.goal if goal is None else np.asarray(goal, dtype=np.float32).reshape(_SHAPES["obj"])
        if goal is None:  # a programming error: demonstrations carry no goal, their user picks one
            raise ValueError("DynamicGraph.batch: the sequence has no goal; pass one")
        obj = torch.as_tensor(self.obj)
        return Obs(obj=obj, manip=torch.as_tensor(self.manip),
                   goal=torch.as_tensor(goal).expand_as(obj).contiguous()).to(device)

    def to_dict(self) -> dict[str, np.ndarray]:
        d = {"times": self.times, "obj": self.obj, "manip": self.manip, "ok": self.ok}
        if self.goal is not None:
            d["goal"] = self.goal
        return d

    @classmethod
    def from_dict(cls, d, source: str = "<dynamic graph>") -> "DynamicGraph":
        """Inverse of ``to_dict`` (e.g. an ``np.load``-ed npz); bad data raises InputError naming ``source``."""
        for key in ("times", "obj", "manip", "ok"):
            if key not in d:
                raise InputError(source, key, f"missing array {key!r}")
        times = np.asarray(d["times"])
        T = times.shape[0] if times.ndim == 1 else -1
        if T < 0:
            raise InputError(source, "times", f"expected a 1-D array of seconds, got shape {times.shape}")
        for key, shape in (("obj", _SHAPES["obj"]), ("manip", _SHAPES["manip"]), ("ok", ())):
            a = np.asarray(d[key])
            if a.shape != (T,) + shape:
                raise InputError(source, key, f"expected shape {(T,) + shape}, got {a.shape}")
        for key in ("times", "obj", "manip"):
            if not np.all(np.isfinite(np.asarray(d[key], dtype=np.float64))):
                raise InputError(source, key, "contains NaN or inf")
        if T > 1 and np.any(np.diff(times) < 0):
            raise InputError(source, "times", "timestamps must be non-decreasing")
        goal = d["goal"] if "goal" in d else None
        if goal is not None and np.asarray(goal).shape != _SHAPES["obj"]:
            raise InputError(source, "goal", f"expected shape {_SHAPES['obj']}, got {np.asarray(goal).shape}")
        return cls(times, d["obj"], d["manip"], d["ok"], goal)

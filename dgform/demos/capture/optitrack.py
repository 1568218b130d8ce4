"""OptiTrack Motive CSV exports (format 1.2x): read any layout into metre time series, and write them.

Layout (REFERENCE.md): a metadata row of key/value pairs, a blank row, then header rows
``,Type,...``, ``,Name,...``, ``,ID,...``, (1.24+) ``,Parent,...``, ``,,Position|Rotation|...`` and
``Frame,Time (Seconds),[TimeCode,]X,Y,Z[,W]...``. Columns come in any order; empty cells are
occlusions. Values stay in Motive's world frame (y-up); ``board.py`` converts to the board frame.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgform.core import atomic
from dgform.demos.capture.config import UNIT_SCALE
from dgform.core.errors import InputError
from dgform.core.geometry import quat_normalize, wxyz_to_xyzw, xyzw_to_wxyz

HEADER_KEYS = ("Type", "Name", "ID", "Parent")
ROTATING_TYPES = ("Rigid Body", "Bone")


@dataclass
class MocapStream:
    """One tracked thing: positions [T,3] in metres (Motive frame), valid [T], quat [T,4] wxyz or None."""

    name: str
    kind: str
    position: np.ndarray
    valid: np.ndarray
    quat: np.ndarray | None = None
    error_m: np.ndarray | None = None
    id: str = ""
    parent: str = ""


@dataclass
class MocapTake:
    path: str
    format_version: str
    rate_hz: float
    units: str
    times: np.ndarray
    frames: np.ndarray
    streams: dict[str, MocapStream]
    metadata: dict[str, str]
    header_frames: int | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) > 1 else 0.0

    def names(self, *kinds: str) -> list[str]:
        return [n for n, s in self.streams.items() if s.kind in kinds]

    @property
    def occluded_fraction(self) -> float:
        """Fraction of samples (over all streams and frames) with no value."""
        valid = [s.valid for s in self.streams.values()]
        return float(1.0 - np.mean(np.concatenate(valid))) if valid else 0.0

    def find(self, name: str) -> MocapStream | None:
        """A stream by exact name, else by unique suffix (Motive prefixes asset names, "Board:M1")."""
        if name in self.streams:
            return self.streams[name]
        hits = [s for n, s in self.streams.items() if n.endswith(name) or n.split(":")[-1] == name]
        return hits[0] if len(hits) == 1 else None


def read_motive_csv(path: str | Path) -> MocapTake:
    """Parse a Motive CSV export; any malformed input raises InputError naming the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except UnicodeDecodeError as e:
        raise InputError(path, f"byte {e.start}", "not a text file (expected a Motive CSV export)") from None
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as e:
        raise InputError(path, "", f"not valid CSV ({e})") from None
    return _parse_rows(path, rows)


def _parse_rows(path: Path, rows: list[list[str]]) -> MocapTake:
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        raise InputError(path, "line 1", "expected Motive's metadata row starting with 'Format Version'")
    meta_cells = rows[0]
    metadata = {meta_cells[i].strip(): meta_cells[i + 1].strip() for i in range(0, len(meta_cells) - 1, 2)}
    version = metadata.get("Format Version", "")
    if not version.startswith("1.2"):
        raise InputError(path, "line 1", f"Format Version {version!r}; expected a Motive 1.2x export")
    units = metadata.get("Length Units", "Meters")
    if units.lower() not in UNIT_SCALE:
        raise InputError(path, "line 1", f"Length Units {units!r}; expected Millimeters, Centimeters or Meters")
    scale = UNIT_SCALE[units.lower()]
    rate = _meta_float(path, metadata, "Export Frame Rate", metadata.get("Capture Frame Rate"))

    header: dict[str, list[str]] = {}
    props: list[str] | None = None
    comps: list[str] | None = None
    i = 1
    while i < len(rows):
        r = rows[i]
        i += 1
        if not any(c.strip() for c in r):
            continue
        if r[0].strip() == "" and len(r) > 1 and r[1].strip() in HEADER_KEYS:
            header[r[1].strip()] = r
        elif r[0].strip() == "" and len(r) > 1 and r[1].strip() == "":
            props = r
        elif r[0].strip() == "Frame":
            comps = r
            break
        else:
            raise InputError(path, f"line {i}", "expected a header row (,Type / ,Name / ,ID / ,Parent / "
                             "the property row / Frame,Time (Seconds),...)")
    if comps is None:
        raise InputError(path, f"line {i}", "file ends inside the header (no 'Frame,Time (Seconds),...' row)")
    if "Name" not in header or props is None:
        raise InputError(path, f"line {i}", "header lacks the ',Name,...' row or the property row")
    ncol = len(comps)
    if ncol < 2 or comps[1].strip() != "Time (Seconds)":
        raise InputError(path, f"line {i}", "expected 'Frame,Time (Seconds)' as the first two columns")
    data_start = i
    body = rows[data_start:]
    while body and not any(c.strip() for c in body[-1]):
        body.pop()
    if not body:
        raise InputError(path, f"line {data_start + 1}", "no frames after the header")
    for k, r in enumerate(body):
        if len(r) < ncol:
            raise InputError(path, f"line {data_start + k + 1}",
                             f"{len(r)} cells, expected {ncol} (file truncated?)")
        if len(r) > ncol and any(c.strip() for c in r[ncol:]):
            raise InputError(path, f"line {data_start + k + 1}", f"{len(r)} cells, expected {ncol}")
    cells = np.array([r[:ncol] for r in body], dtype=object)

    def hrow(key: str) -> list[str]:
        r = header.get(key, [])
        return [c.strip() for c in r] + [""] * (ncol - len(r))

    types, names, ids, parents = hrow("Type"), hrow("Name"), hrow("ID"), hrow("Parent")
    props_s = [c.strip() for c in props] + [""] * (ncol - len(props))
    comps_s = [c.strip() for c in comps]
    numeric = [j for j in range(ncol) if comps_s[j] != "TimeCode"]
    values = _to_float(path, cells, numeric, data_start)

    frames = values[:, 0]
    times = values[:, 1]
    if np.isnan(frames).any() or np.isnan(times).any():
        k = int(np.flatnonzero(np.isnan(frames) | np.isnan(times))[0])
        raise InputError(path, f"line {data_start + k + 1}", "empty Frame or Time cell; expected numbers")
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise InputError(path, f"line {data_start + k + 1}", "time does not increase; expected strictly increasing")

    groups: dict[tuple[str, str], dict[str, dict[str, int]]] = {}
    for j in range(2, ncol):
        if comps_s[j] == "TimeCode":
            continue
        key = (types[j], names[j])
        groups.setdefault(key, {}).setdefault(props_s[j], {})[comps_s[j]] = j
    streams: dict[str, MocapStream] = {}
    rotation_type = metadata.get("Rotation Type", "Quaternion")
    for (kind, name), cols in groups.items():
        first = min(j for c in cols.values() for j in c.values())
        stream = _make_stream(path, kind, name, cols, values, scale, rotation_type, data_start)
        stream.id, stream.parent = ids[first], parents[first]
        key = name if name not in streams else f"{name} ({kind})"
        streams[key] = stream

    take = MocapTake(str(path), version, rate, units, times, frames.astype(np.int64), streams, metadata)
    promised = metadata.get("Total Exported Frames") or metadata.get("Total Frames in Take")
    if promised and promised.isdigit():
        take.header_frames = int(promised)
        if take.header_frames > len(times):
            take.warnings.append(f"header promises {take.header_frames} frames but the file has "
                                 f"{len(times)} (truncated export); read the frames present")
    return take


def _meta_float(path: Path, metadata: dict, key: str, fallback: str | None) -> float:
    raw = metadata.get(key) or fallback
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise InputError(path, "line 1", f"{key} {raw!r}; expected a frame rate in Hz") from None
    if not np.isfinite(v) or v <= 0:
        raise InputError(path, "line 1", f"{key} {raw!r}; expected a positive frame rate")
    return v


def _to_float(path: Path, cells: np.ndarray, cols: list[int], data_start: int) -> np.ndarray:
    """Cells to float with NaN for empty cells; any other non-number (or NaN/inf text) is an error."""
    block = cells[:, cols].astype(str)
    stripped = np.char.strip(block)
    empty = stripped == ""
    try:
        out = np.where(empty, "nan", stripped).astype(float)
    except ValueError:
        out = None
    bad = None
    if out is not None:
        bad_mask = ~np.isfinite(out) & ~empty
        if bad_mask.any():
            bad = np.argwhere(bad_mask)[0]
    else:
        for r, c in np.argwhere(~empty):
            try:
                float(stripped[r, c])
            except ValueError:
                bad = (r, c)
                break
    if bad is not None:
        r, c = int(bad[0]), int(bad[1])
        raise InputError(path, f"line {data_start + r + 1}, column {cols[c] + 1}",
                         f"cell {stripped[r, c]!r}; expected a finite number or an empty cell")
    out = np.full(block.shape, np.nan) if out is None else out
    full = np.full((cells.shape[0], cells.shape[1]), np.nan)
    full[:, cols] = out
    return full


def _make_stream(path: Path, kind: str, name: str, cols: dict[str, dict[str, int]], values: np.ndarray,
                 scale: float, rotation_type: str, data_start: int) -> MocapStream:
    pos_cols = cols.get("Position", {})
    if set(pos_cols) != {"X", "Y", "Z"}:
        j = min(j for c in cols.values() for j in c.values())
        raise InputError(path, f"column {j + 1}", f"{kind} {name!r} lacks Position X,Y,Z columns")
    pos = values[:, [pos_cols["X"], pos_cols["Y"], pos_cols["Z"]]] * scale
    valid = np.all(np.isfinite(pos), axis=1)
    quat = None
    rot_cols = cols.get("Rotation")
    if rot_cols:
        if rotation_type != "Quaternion" or set(rot_cols) != {"X", "Y", "Z", "W"}:
            raise InputError(path, f"column {min(rot_cols.values()) + 1}",
                             f"Rotation Type {rotation_type!r} with columns {sorted(rot_cols)}; "
                             "expected Quaternion X,Y,Z,W")
        xyzw = values[:, [rot_cols["X"], rot_cols["Y"], rot_cols["Z"], rot_cols["W"]]]
        norm = np.linalg.norm(xyzw, axis=1)
        ok = np.isfinite(norm) & (norm > 1e-6)
        if np.any(ok & (np.abs(norm - 1.0) > 0.05)):
            k = int(np.flatnonzero(ok & (np.abs(norm - 1.0) > 0.05))[0])
            raise InputError(path, f"line {data_start + k + 1}",
                             f"{name!r} rotation has norm {norm[k]:.3f}; expected a unit quaternion")
        valid &= ok
        safe = np.where(ok[:, None], xyzw, [0.0, 0.0, 0.0, 1.0])
        quat = quat_normalize(xyzw_to_wxyz(safe))
    err = cols.get("Mean Marker Error", {})
    error_m = values[:, next(iter(err.values()))] * scale if err else None
    return MocapStream(name, kind, pos, valid, quat, error_m)


def write_motive_csv(path: str | Path, times: np.ndarray, streams: list[MocapStream], *,
                     version: str = "1.24", units: str = "Millimeters", rate_hz: float = 120.0,
                     timecode: bool = True, take_name: str = "Take") -> Path:
    """Write streams (metres, Motive frame) as a Motive export, atomically; invalid samples stay empty.

    ``version`` picks the layout: 1.24+ adds the Parent row. Used by ``dgform demos synth``.
    """
    scale = 1.0 / UNIT_SCALE[units.lower()]
    n = len(times)
    meta = ["Format Version", version, "Take Name", take_name, "Take Notes", "",
            "Capture Frame Rate", f"{rate_hz:.6f}", "Export Frame Rate", f"{rate_hz:.6f}",
            "Capture Start Time", "2026-01-01 12.00.00.000", "Capture Start Frame", "0",
            "Total Frames in Take", str(n), "Total Exported Frames", str(n),
            "Rotation Type", "Quaternion", "Length Units", units, "Coordinate Space", "Global"]
    lead = 3 if timecode else 2
    types, names, ids, parents, props, comps = ([""] * lead for _ in range(6))
    types[1], names[1], ids[1], parents[1] = "Type", "Name", "ID", "Parent"
    comps[:2] = ["Frame", "Time (Seconds)"]
    if timecode:
        comps[2] = "TimeCode"
    blocks = [np.arange(n)[:, None].astype(float), np.asarray(times, float)[:, None]]
    fmts = ["%d", "%.6f"]
    for k, s in enumerate(streams):
        parts: list[tuple[str, list[str], np.ndarray]] = []
        if s.quat is not None:
            parts.append(("Rotation", ["X", "Y", "Z", "W"], wxyz_to_xyzw(s.quat)))
        parts.append(("Position", ["X", "Y", "Z"], s.position * scale))
        if s.quat is not None and s.error_m is not None:
            parts.append(("Mean Marker Error", [""], (s.error_m * scale)[:, None]))
        for prop, cnames, arr in parts:
            for c in cnames:
                types.append(s.kind)
                names.append(s.name)
                ids.append(s.id or f"{k + 1}")
                parents.append(s.parent)
                props.append(prop)
                comps.append(c)
            blocks.append(np.where(s.valid[:, None], arr, np.nan))
            fmts.extend(["%.6f"] * len(cnames))
    data = np.concatenate(blocks, axis=1)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\r\n")
    w.writerow(meta)
    w.writerow([])
    w.writerow(types)
    w.writerow(names)
    w.writerow(ids)
    if version >= "1.24":
        w.writerow(parents)
    w.writerow(props)
    w.writerow(comps)
    text_cols = [np.char.mod(f, data[:, j]) for j, f in enumerate(fmts)]
    table = np.stack(text_cols, axis=1)
    table[np.isnan(data)] = ""
    if timecode:
        table = np.insert(table, 2, _timecodes(np.asarray(times, float), rate_hz), axis=1)
    w.writerows(table.tolist())
    return atomic.write_text(path, out.getvalue())


def _timecodes(times: np.ndarray, rate_hz: float) -> np.ndarray:
    """SMPTE-like hh:mm:ss:ff.sub strings as Motive writes them (30 fps timecode, subframes)."""
    sub = int(round(rate_hz / 30.0)) or 1
    total = np.floor(times * 30.0 * sub + 1e-6).astype(np.int64)
    ff, subf = np.divmod(total, sub)
    s, f = np.divmod(ff, 30)
    m, s = np.divmod(s, 60)
    h, m = np.divmod(m, 60)
    return np.array([f"{a:02d}:{b:02d}:{c:02d}:{d:02d}.{e:02d}" for a, b, c, d, e in zip(h, m, s, f, subf)])

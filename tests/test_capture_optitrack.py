"""Motive CSV import: the real 1.24 sample, every 1.2x layout we write, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dgform.demos.capture.optitrack import MocapStream, read_motive_csv, write_motive_csv
from dgform.core.errors import InputError

SAMPLE = Path("/work/shared/samples/optitrack/motive-1.24-markers-centimeters.csv")
if not SAMPLE.exists():  # CI checkouts keep the sample beside the repository
    SAMPLE = Path(__file__).resolve().parents[1] / "shared/samples/optitrack" / SAMPLE.name


@pytest.mark.skipif(not SAMPLE.exists(), reason="real Motive sample not available")
def test_real_motive_124_sample_reads_frames_present_and_warns_about_cut():
    take = read_motive_csv(SAMPLE)
    assert take.format_version == "1.24"
    assert take.rate_hz == 120.0
    assert take.units == "Centimeters"
    assert len(take.times) == 21 and take.times[-1] == pytest.approx(0.166667)
    assert take.header_frames == 8622
    assert any("8622" in w for w in take.warnings)
    m1 = take.streams["Oak-D-Kamera:Marker 001"]
    # centimetres -> metres; the TimeCode column is skipped, not read as a coordinate
    np.testing.assert_allclose(m1.position[0], [-0.92003639, 3.11561951, 1.34137253])
    assert m1.valid.all() and m1.id == "4CF0B31A900811F1794CD665D3A07481"
    assert not take.streams["Unlabeled 1189"].valid.any()
    assert take.occluded_fraction == pytest.approx(0.25)


def _streams(n: int, rng: np.random.Generator) -> list[MocapStream]:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    valid = rng.random(n) > 0.2
    return [
        MocapStream("Wrist", "Rigid Body", rng.normal(size=(n, 3)), valid, q, np.full(n, 1e-4)),
        MocapStream("Wrist:Marker1", "Rigid Body Marker", rng.normal(size=(n, 3)), rng.random(n) > 0.3),
        MocapStream("Corner", "Marker", rng.normal(size=(n, 3)), np.ones(n, bool)),
    ]


@pytest.mark.parametrize("version,units,timecode", [("1.21", "Meters", False), ("1.23", "Millimeters", True),
                                                    ("1.24", "Centimeters", True)])
def test_layouts_round_trip(tmp_path, version, units, timecode):
    rng = np.random.default_rng(0)
    n = 50
    times = np.arange(n) / 120.0
    streams = _streams(n, rng)
    path = write_motive_csv(tmp_path / "t.csv", times, streams, version=version, units=units, timecode=timecode)
    text = path.read_text()
    assert (",Parent," in text) == (version >= "1.24")
    take = read_motive_csv(path)
    assert take.format_version == version and take.units == units and not take.warnings
    np.testing.assert_allclose(take.times, times, atol=1e-6)
    for s in streams:
        got = take.streams[s.name]
        assert got.kind == s.kind
        np.testing.assert_array_equal(got.valid, s.valid)
        tol = {"Meters": 1e-6, "Centimeters": 1e-8, "Millimeters": 1e-9}[units]
        np.testing.assert_allclose(got.position[s.valid], s.position[s.valid], atol=tol * 2)
        if s.quat is not None:
            np.testing.assert_allclose(got.quat[s.valid], s.quat[s.valid], atol=1e-5)


def test_any_column_order(tmp_path):
    rng = np.random.default_rng(1)
    times = np.arange(10) / 120.0
    path = write_motive_csv(tmp_path / "t.csv", times, _streams(10, rng), version="1.23", timecode=False)
    lines = path.read_text().splitlines()
    rows = [ln.split(",") for ln in lines]
    header_start = 2
    perm = [0, 1] + list(np.random.default_rng(2).permutation(np.arange(2, len(rows[header_start]))))
    shuffled = lines[:2] + [",".join(r[j] for j in perm) for r in rows[header_start:]]
    (tmp_path / "s.csv").write_text("\n".join(shuffled) + "\n")
    a, b = read_motive_csv(path), read_motive_csv(tmp_path / "s.csv")
    for name, s in a.streams.items():
        np.testing.assert_array_equal(b.streams[name].valid, s.valid)
        np.testing.assert_allclose(b.streams[name].position[s.valid], s.position[s.valid])
        if s.quat is not None:
            np.testing.assert_allclose(b.streams[name].quat[s.valid], s.quat[s.valid])


def _good(tmp_path) -> list[str]:
    times = np.arange(5) / 120.0
    return write_motive_csv(tmp_path / "g.csv", times, _streams(5, np.random.default_rng(3)),
                            version="1.24").read_text().splitlines()


@pytest.mark.parametrize("mutate,where,expect", [
    (lambda L: ["Title,My CSV"] + L[1:], "line 1", "Format Version"),
    (lambda L: L[:9] + [L[9].replace(L[9].split(",")[4], "abc", 1)] + L[10:], "line 10", "'abc'"),
    (lambda L: L[:9] + [L[9].replace(L[9].split(",")[4], "NaN", 1)] + L[10:], "line 10", "finite number"),
    (lambda L: L[:-1] + [L[-1][: len(L[-1]) // 2]], "line 13", "truncated"),
    (lambda L: L[:5], "line", "header"),
    (lambda L: [L[0].replace("Millimeters", "Inches")] + L[1:], "line 1", "Length Units"),
    (lambda L: L[:9] + [L[10], L[9]] + L[11:], "line 11", "increas"),
])
def test_bad_input_names_file_line_and_expectation(tmp_path, mutate, where, expect):
    lines = mutate(_good(tmp_path))
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        read_motive_csv(bad)
    msg = str(e.value)
    assert str(bad) in msg and where in msg and expect in msg


def test_binary_file_is_input_error(tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError):
        read_motive_csv(p)

"""Crafted files and arguments: each is refused with exit 2 and one line naming the file and place,
no traceback and nothing written; checkpoints never run code; resuming survives a power cut;
concurrent curations lose no note."""

from __future__ import annotations

import contextlib
import io
import json
import multiprocessing
import os
import pickle
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from dgform.cli import main as cli
from dgform.robot.planning.synthetic import rolling_handles

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "demos" / "checkpoints" / "dgform-il-quick.pt"


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as e:  # tyro's own usage errors
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def assert_refused(argv: list, names: str, folder: Path | None = None) -> str:
    """Exit 2, one ``error:`` line on stderr naming ``names``, nothing new in ``folder``."""
    before = sorted(folder.rglob("*")) if folder else None
    rc, out, err = run_cli(argv)
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("[Taichi]")]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and names in lines[0], err
    assert "Traceback" not in err and out == ""
    if folder is not None:
        assert sorted(folder.rglob("*")) == before
    return lines[0]


def png_header(path: Path, width: int, height: int) -> None:
    """A PNG whose IHDR claims ``width`` x ``height`` (the pixel data is a few bytes)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16))
                     + chunk(b"IEND", b""))


def npy_header(path: Path, shape: tuple[int, ...], dtype: str = "<f8") -> None:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    path.write_bytes(buf.getvalue() + b"\0" * 64)


@pytest.fixture
def frame(tmp_path):
    cv2.imwrite(str(tmp_path / "rgb.png"), np.full((32, 32, 3), 200, np.uint8))
    np.save(tmp_path / "depth.npy", np.full((32, 32), 0.5, np.float32))
    np.save(tmp_path / "w.npy", rolling_handles(np.linspace(0.0, 10.0, 12)))
    return tmp_path


def test_image_header_of_100000_squared_pixels(frame):
    png_header(frame / "huge.png", 100_000, 100_000)
    line = assert_refused(["graph", "--rgb", frame / "huge.png", "--depth", frame / "depth.npy"], "huge.png", frame)
    assert "Mpx" in line
    png_header(frame / "big.png", 10_000, 10_000)  # under Pillow's own limit, over ours
    assert "10000x10000" in assert_refused(["graph", "--rgb", frame / "big.png", "--depth", frame / "depth.npy"],
                                           "big.png", frame)


def test_npy_header_claiming_37_gb(frame):
    npy_header(frame / "big.npy", (4_600_000_000,))
    assert_refused(["plan", "--waypoints", frame / "big.npy"], "big.npy", frame)
    npy_header(frame / "cut.npy", (1000, 2, 7))  # claims 112 kB, holds 64 bytes
    assert "truncated" in assert_refused(["plan", "--waypoints", frame / "cut.npy"], "cut.npy", frame)


@pytest.mark.parametrize("depth", [np.full((32, 32), np.nan, np.float32), np.full((32, 32), np.inf),
                                   np.full((32, 32), 0.5 + 0.1j)], ids=["nan", "inf", "complex"])
def test_depth_without_a_valid_value(frame, depth):
    np.save(frame / "bad.npy", depth)
    assert_refused(["graph", "--rgb", frame / "rgb.png", "--depth", frame / "bad.npy"], "bad.npy", frame)


def test_non_finite_numbers(frame):
    assert_refused(["graph", "--rgb", frame / "rgb.png", "--depth", frame / "depth.npy", "--meters-per-pixel",
                    "nan"], "--meters-per-pixel", frame)
    assert_refused(["plan", "--waypoints", frame / "w.npy", "--rate", "inf"], "--rate", frame)


def test_unwritable_out(frame):
    (frame / "a_file").write_text("")
    assert_refused(["plan", "--waypoints", frame / "w.npy", "--points", "200", "--out", frame / "a_file" / "t.npz"],
                   "a_file", frame)
    assert_refused(["plan", "--waypoints", frame / "w.npy", "--points", "200", "--out", frame], "is a folder", frame)


def test_truncated_npz(frame):
    buf = io.BytesIO()
    np.savez_compressed(buf, times=np.arange(50.0), poses=np.zeros((50, 2, 7)), velocities=np.zeros((50, 2, 6)))
    (frame / "traj.npz").write_bytes(buf.getvalue()[:300])
    assert_refused(["robot", "--trajectory", frame / "traj.npz"], "traj.npz", frame)


def test_demos_folder_without_a_usable_dataset(frame):
    demos = frame / "demos"
    demos.mkdir()
    (demos / "cut.mcap").write_bytes((ROOT / "demos" / "rolling_c.mcap").read_bytes()[:300])  # listed as error
    assert "no demonstrated rollouts" in assert_refused(
        ["plan", "--waypoints", frame / "w.npy", "--demos", demos], str(demos), frame)
    assert "not found" in assert_refused(["plan", "--waypoints", frame / "w.npy", "--demos", frame / "none"],
                                         "none", frame)


def test_waypoints_off_the_pins_length(frame):
    w = rolling_handles(np.linspace(0.0, 10.0, 12))
    centre = w[:, :, :3].mean(axis=1, keepdims=True)
    w[:, :, :3] = centre + (w[:, :, :3] - centre) * (0.40 / 0.30)  # handles 0.40 m apart
    np.save(frame / "long.npy", w)
    plan = ["plan", "--waypoints", frame / "long.npy", "--points", "3000", "--rate", "300"]
    line = assert_refused(plan, "long.npy", frame)
    assert "0.400 m apart" in line and "0.300 m long" in line
    rc, out, err = run_cli([*plan, "--pin-length-from-waypoints", "--json"])
    assert rc == 0, err
    stats = json.loads(out)
    assert stats["via_error_mm"] < 5.0 and stats["pin_length_error_mm"] < 5.0


class Payload:
    """Unpickling this runs code: it creates the marker file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_saved_checkpoint_loads_with_weights_only(tmp_path):
    from dgform.learn.checkpoint import build_agent, save_checkpoint
    from dgform.learn.config import TrainConfig

    cfg = TrainConfig(algo="ppo-he")
    agent = build_agent(cfg)
    opt = torch.optim.Adam(agent.parameters())
    save_checkpoint(tmp_path / "c.pt", cfg, agent, opt, {"iteration": 1, "env_steps": 8, "alpha": 0.1, "wall_s": 1.0})
    blob = torch.load(tmp_path / "c.pt", weights_only=True)
    assert TrainConfig.from_dict(json.loads(json.dumps(blob["config"]))) == cfg  # the config is plain JSON data
    assert torch.load(SHIPPED, weights_only=True)["format"] == "dgform-learn-1"


@pytest.mark.parametrize("command", ["eval", "infer", "train"])
def test_malicious_checkpoint_does_not_run(tmp_path, command):
    marker = tmp_path / "marker"
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"format": "dgform-learn-1", "config": {"algo": "ppo-he"}, "model": Payload(marker)},
               run / "checkpoint.pt")
    argv = {"eval": ["eval", "--checkpoint", run / "checkpoint.pt"],
            "infer": ["infer", "--checkpoint", run / "checkpoint.pt", "--out", tmp_path / "w.npy"],
            "train": ["train", "--algo", "ppo-he", "--resume", "--out", run]}[command]
    line = assert_refused(argv, "checkpoint.pt", tmp_path)
    assert "refused" in line
    assert not marker.exists()
    with pytest.raises(pickle.UnpicklingError):  # the payload is real: a plain pickle load runs it
        torch.load(run / "checkpoint.pt", weights_only=True)
    torch.load(run / "checkpoint.pt", weights_only=False)
    assert marker.exists()


def test_resume_after_a_power_cut(taichi_cpu, tmp_path):
    run = tmp_path / "run"
    common = ["train", "--algo", "ppo-he", "--envs", "2", "--horizon", "2", "--out", run, "--json"]
    assert_refused([*common, "--iterations", "1", "--resume"], "no checkpoint to resume", tmp_path)
    assert run_cli([*common, "--iterations", "1"])[0] == 0
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"iteration": 1, "rew')  # the line being written when the power went
    (run / ".checkpoint.pt.abc123.tmp").write_bytes(b"half a checkpoint")
    rc, out, err = run_cli([*common, "--iterations", "2", "--resume"])
    assert rc == 0, err
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1]
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.pt", "config.json", "metrics.jsonl", "tensorboard"]


def _curate(root: str, name: str, note: str) -> None:
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
        os._exit(cli.main(["demos", "curate", name, "--root", root, "--note", note]))


def test_concurrent_curations_lose_no_note(tmp_path):
    shutil.copy(ROOT / "demos" / "rolling_c.mcap", tmp_path / "d.mcap")
    run_cli(["demos", "curate", "d", "--root", tmp_path, "--note", "warm-up"])  # imports before forking
    ctx = multiprocessing.get_context("fork")
    expected = ["warm-up"]
    for r in range(20):
        procs = [ctx.Process(target=_curate, args=(str(tmp_path), "d", f"round {r} {side}")) for side in "ab"]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
            assert p.exitcode == 0
        expected += [f"round {r} a", f"round {r} b"]
    notes = json.loads((tmp_path / "d.curation.json").read_text())["notes"]
    assert sorted(notes) == sorted(expected)


def test_sigterm_cancels_a_command_and_cleans_its_temp_files(tmp_path):
    """What stopping the server does to its training child: SIGTERM ends the command like Ctrl-C,
    exit 130, and an atomic write in flight leaves no temp file."""
    import signal
    from dataclasses import dataclass

    from dgform.core import atomic
    from dgform.cli.command import Command

    @dataclass
    class Slow(Command):
        def run(self):
            with atomic.atomic_path(tmp_path / "checkpoint.pt") as tmp:
                tmp.write_bytes(b"partial")
                os.kill(os.getpid(), signal.SIGTERM)
                raise AssertionError("SIGTERM did not stop the command")

    before = signal.getsignal(signal.SIGTERM)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert cli.run_command(Slow()) == 130
    assert "cancelled: SIGTERM" in err.getvalue()
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) == before

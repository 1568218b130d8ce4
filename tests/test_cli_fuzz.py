"""Every CLI command that reads files, fed mutated and random files: exit 0 or 2, never a traceback.

Inputs are valid files (the seeds) truncated, with bytes overwritten, or replaced by random bytes;
the CLI runs in-process through ``dgform.cli.main.main``, as the ``dgform`` entry point does.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dgform.cli import main as cli
from dgform.robot.planning.synthetic import rolling_handles
from dgform.sim.render.rgbd import render_rgbd, topdown_camera

ROOT = Path(__file__).resolve().parents[1]


def _seeds() -> dict[str, bytes]:
    d = Path(tempfile.mkdtemp())
    rng = np.random.default_rng(0)
    r, a = 0.15 * np.sqrt(rng.uniform(0, 1, 3000)), rng.uniform(0, 2 * np.pi, 3000)
    frame = render_rgbd(np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, 0.04, 3000)]),
                        topdown_camera())
    ok, png = cv2.imencode(".png", frame.rgb[..., ::-1])
    topdown_camera().save(d / "camera.json")
    handles = rolling_handles(np.linspace(0.0, 2.0, 40))
    seeds = {"rgb": png.tobytes(), "camera": (d / "camera.json").read_bytes()}
    for name, array in (("depth", frame.depth), ("waypoints", handles[::4])):
        buf = io.BytesIO()
        np.save(buf, array)
        seeds[name] = buf.getvalue()
    buf = io.BytesIO()
    np.savez_compressed(buf, times=np.arange(40) / 1000.0, poses=handles, velocities=np.zeros((40, 2, 6)))
    seeds["trajectory"] = buf.getvalue()
    csv = (ROOT / "demos" / "captures" / "rolling_c" / "optitrack.csv").read_bytes()
    seeds["csv"] = csv[:csv.rfind(b"\n", 0, 40_000) + 1]  # the first ~300 frames, whole lines
    seeds["mcap"] = (ROOT / "demos" / "rolling_c.mcap").read_bytes()
    seeds["checkpoint"] = (ROOT / "demos" / "checkpoints" / "dgform-il-quick.pt").read_bytes()
    shutil.rmtree(d)
    return seeds


SEEDS = _seeds()

# command -> (argv with {placeholders} for files, {placeholder: seed}); a valid checkpoint would run a
# whole evaluation, so checkpoints are only ever truncated or random here.
CASES = {
    "graph": (["graph", "--rgb", "{rgb}.png", "--depth", "{depth}.npy", "--camera", "{camera}.json"],
              {"rgb": "rgb", "depth": "depth", "camera": "camera"}),
    "graph-png-depth": (["graph", "--rgb", "{rgb}.png", "--depth", "{depth}.png"], {"rgb": "rgb", "depth": "rgb"}),
    "plan": (["plan", "--waypoints", "{w}.npy", "--points", "300", "--rate", "100"], {"w": "waypoints"}),
    "plan-demos": (["plan", "--waypoints", "{w}.npy", "--demos", "{dir}", "--points", "300", "--rate", "100"],
                   {"w": "waypoints", "demo": "mcap"}),
    "robot": (["robot", "--trajectory", "{t}.npz"], {"t": "trajectory"}),
    "eval": (["eval", "--checkpoint", "{c}.pt", "--scenes", "1", "--rollouts", "1"], {"c": "checkpoint"}),
    "infer": (["infer", "--checkpoint", "{c}.pt", "--rollouts", "1"], {"c": "checkpoint"}),
    "train-resume": (["train", "--resume", "--iterations", "1", "--envs", "2", "--horizon", "2", "--out", "{run}"],
                     {"run": "checkpoint"}),
    "demos-inspect": (["demos", "inspect", "{csv}.csv"], {"csv": "csv"}),
    "demos-import": (["demos", "import", "--optitrack", "{csv}.csv", "--zed", "{zed}.mcap", "--out", "{out}"],
                     {"csv": "csv", "zed": "mcap"}),
    "demos-curate": (["demos", "curate", "d", "--root", "{dir}", "--note", "n"], {"demo": "mcap"}),
    "demos-list": (["demos", "list", "--root", "{dir}"], {"demo": "mcap"}),
}
WHOLE = {"rgb", "depth", "camera", "waypoints", "trajectory", "csv", "mcap"}  # safe to run unchanged


@st.composite
def content(draw, seed: str) -> bytes:
    data = SEEDS[seed]
    kind = draw(st.sampled_from(["random", "truncate", "overwrite", "intact"]))
    if kind == "intact" and seed in WHOLE:
        return data
    if kind == "random":
        return draw(st.binary(max_size=600))
    if kind == "truncate":
        return data[:draw(st.integers(0, len(data) if seed in WHOLE else len(data) - 1))]
    if seed not in WHOLE:
        return data[:draw(st.integers(0, len(data) - 1))]
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 6))):
        at = draw(st.integers(0, len(out) - 1))
        out[at:at + 4] = draw(st.binary(min_size=1, max_size=4))
    return bytes(out)


def _materialise(case: str, files: dict[str, bytes], d: Path) -> list[str]:
    argv, inputs = CASES[case]
    paths = {"dir": str(d), "out": str(d / "out")}
    for key, data in files.items():
        if key == "run":
            (d / "run").mkdir()
            (d / "run" / "checkpoint.pt").write_bytes(data)
            paths["run"] = str(d / "run")
        elif key == "demo":
            (d / "d.mcap").write_bytes(data)
        else:
            ext = next(a for a in argv if a.startswith("{" + key + "}")).split(".", 1)[1]
            (d / f"{key}.{ext}").write_bytes(data)
            paths[key] = str(d / key)
    return [a.format(**paths) for a in argv]


@pytest.mark.timeout(300)
@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_cli_file_inputs_exit_0_or_2_without_traceback(taichi_cpu, data):
    case = data.draw(st.sampled_from(sorted(CASES)), label="command")
    files = {key: data.draw(content(seed), label=key) for key, seed in CASES[case][1].items()}
    with tempfile.TemporaryDirectory() as tmp:
        argv = _materialise(case, files, Path(tmp))
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            rc = cli.main(argv)  # an uncaught exception fails the test with its traceback
    assert rc in (0, 2), err.getvalue()
    assert "Traceback" not in err.getvalue()

"""``dgform bench render``: the observation and metric kernels against their NumPy oracles.

Per preset and batch size, on one env of scripted-rolled doughs with a jittered camera per env,
milliseconds per batch (median of repeats after a warm-up call that compiles):

* ``render``: the view with the pin, ``render_rgbd_numpy(env.particles(), ...)`` vs ``render_env``;
* ``render_both``: the views with and without the pin, two NumPy renders vs one ``pin="both"``;
* ``metrics``: ``evaluate_numpy`` vs ``evaluate``.

Each ``*_speedup`` is NumPy time over kernel time measured in the same run, next to the load average.
"""

from __future__ import annotations

import os
import time

import numpy as np

from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics import evaluate, evaluate_numpy
from dgform.sim.render import render_env, topdown_camera
from dgform.sim.render_numpy import render_rgbd_numpy
from dgform.sim.scripted import RollingScript, scripted_rolling_targets


def median_ms(fn, repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3)


def bench_render_case(preset: str, n_envs: int, repeats: int, arch: str = "cpu") -> dict[str, float]:
    cfg = SimConfig.preset(preset).replace(arch=arch)
    env = DoughEnv(cfg, n_envs=n_envs, seed=0)
    shape = GoalShape(radii=(0.25, 0.25))
    goal = Goal.from_shape(shape, cfg)
    script = RollingScript(bottom_m=shape.height(goal.volume_m3))
    for s in range(3):
        env.step(scripted_rolling_targets(env.handle_poses(), s, env.pin_radius, shape.centre, script))
    rng = np.random.default_rng(0)
    cams = [topdown_camera(rng=rng) for _ in range(n_envs)]

    def numpy_view(pin: bool):
        ends = dict(pin_ends=env.handle_poses()[:, :, :3], pin_radius=env.pin_radius) if pin else {}
        return render_rgbd_numpy(env.particles(), cams, **ends)

    out = {
        "render_numpy_ms": median_ms(lambda: numpy_view(True), repeats),
        "render_kernel_ms": median_ms(lambda: render_env(env, cams, pin=True), repeats),
        "render_both_numpy_ms": median_ms(lambda: (numpy_view(True), numpy_view(False)), repeats),
        "render_both_kernel_ms": median_ms(lambda: render_env(env, cams, pin="both"), repeats),
        "metrics_numpy_ms": median_ms(lambda: evaluate_numpy(env, goal), repeats),
        "metrics_kernel_ms": median_ms(lambda: evaluate(env, goal), repeats),
    }
    for name in ("render", "render_both", "metrics"):
        out[f"{name}_speedup"] = out[f"{name}_numpy_ms"] / out[f"{name}_kernel_ms"]
    return out


def run_bench_render(presets: tuple[str, ...], batch_sizes: tuple[int, ...], repeats: int,
                     arch: str = "cpu") -> dict:
    out: dict = {"cpus": os.cpu_count(), "arch": arch, "repeats": repeats, "load_before": list(os.getloadavg())}
    for preset in presets:
        for b in batch_sizes:
            for k, v in bench_render_case(preset, b, repeats, arch).items():
                out[f"{preset}_b{b}_{k}"] = v
    out["load_after"] = list(os.getloadavg())
    return out

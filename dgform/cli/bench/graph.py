"""``dgform bench graph``: graph extraction on simulator renders (128 x 128 top-down, 720p head camera,
a batch of 64, also through the Taichi kernels of ``dgform.graph.kernels``), against the bare OpenCV
threshold-contour-moments steps in the same run."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from dgform.cli.command import Command, CommandResult, summary_lines


@dataclass
class BenchGraph(Command):
    """Time graph extraction on simulator renders: 128 x 128 top-down, 1280 x 720 head camera, and a
    batch of 64 jittered top-down frames (render and extract timed separately)."""

    repeats: int = 30
    """Timed repetitions per single-frame case (the median is reported)."""
    particles: int = 10_000
    seed: int = 0

    def run(self) -> CommandResult:
        import cv2
        import numpy as np
        import torch

        from dgform.graph.abstraction import extract_object_graph, extract_object_graphs
        from dgform.graph.kernels import extract_object_graphs_kernel
        from dgform.sim.render.config import HeadCameraConfig
        from dgform.sim.render.rgbd import head_camera, render_rgbd, topdown_camera

        rng = np.random.default_rng(self.seed)
        P = _rolled_dough(rng, self.particles)
        top = topdown_camera()
        head = head_camera(HeadCameraConfig(width=1280, height=720))
        f128 = render_rgbd(P, top)
        f720 = render_rgbd(P, head)

        def median_ms(fn, n):
            """Median wall time, and mean CPU time of this process (steadier on a shared machine)."""
            fn()
            ts = []
            c0 = time.process_time()
            for _ in range(n):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            return float(np.median(ts) * 1e3), (time.process_time() - c0) / n * 1e3

        def baseline():
            # the bare OpenCV steps the paper names: colour threshold, contour, moments
            hsv = cv2.cvtColor(f128.rgb, cv2.COLOR_RGB2HSV)
            m = cv2.inRange(hsv, (10, 60, 80), (32, 230, 255))
            cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.moments(max(cs, key=cv2.contourArea))

        n = max(self.repeats, 1)
        ms128, cpu128 = median_ms(lambda: extract_object_graph(f128.rgb, f128.depth, top), n)
        ms128_ortho, cpu128_ortho = median_ms(lambda: extract_object_graph(f128.rgb, f128.depth, None), n)
        ms720, cpu720 = median_ms(lambda: extract_object_graph(f720.rgb, f720.depth, head), max(n // 3, 1))
        ms_render128, _ = median_ms(lambda: render_rgbd(P, top), max(n // 3, 1))
        ms_base, cpu_base = median_ms(baseline, n)

        cams = [topdown_camera(rng=rng) for _ in range(64)]
        batch = np.repeat(P[None], 64, axis=0)
        frames = render_rgbd(batch, cams)
        ms_render64, cpu_render64 = median_ms(lambda: render_rgbd(batch, cams), 1)

        def extract64():
            feats, ok, _ = extract_object_graphs(frames.rgb, frames.depth, frames.camera)
            return torch.from_numpy(feats), ok

        ms_extract64, cpu_extract64 = median_ms(extract64, 1)
        ok = extract64()[1]

        def extract64_kernel():
            feats, ok, graphs = extract_object_graphs_kernel(frames.rgb, frames.depth, frames.camera)
            return torch.from_numpy(feats), ok, graphs

        ms_kernel64, cpu_kernel64 = median_ms(extract64_kernel, max(n // 3, 1))
        _, ok_kernel, graphs_kernel = extract64_kernel()
        _, _, graphs_ref = extract_object_graphs(frames.rgb, frames.depth, frames.camera)
        same = all(a.ok == b.ok and a.reason == b.reason for a, b in zip(graphs_ref, graphs_kernel))
        px_diff = max((float(np.abs(a.pixels - b.pixels).max()) for a, b in zip(graphs_ref, graphs_kernel) if a.ok),
                      default=0.0)

        data = {
            "ms_per_frame_128": ms128,
            "ms_per_frame_128_orthographic": ms128_ortho,
            "ms_per_frame_720p": ms720,
            "cpu_ms_per_frame_128": cpu128,
            "cpu_ms_per_frame_128_orthographic": cpu128_ortho,
            "cpu_ms_per_frame_720p": cpu720,
            "ms_render_128": ms_render128,
            "ms_per_batch64_extract": ms_extract64,
            "ms_per_batch64_render": ms_render64,
            "cpu_ms_per_batch64_extract": cpu_extract64,
            "cpu_ms_per_batch64_render": cpu_render64,
            "batch64_ok": int(ok.sum()),
            "ms_per_batch64_kernel": ms_kernel64,
            "cpu_ms_per_batch64_kernel": cpu_kernel64,
            "batch64_kernel_ok": int(ok_kernel.sum()),
            "batch64_kernel_same_pass_fail": same,
            "batch64_kernel_max_node_px_difference": px_diff,
            "ratio_batch64_extract_to_kernel": ms_extract64 / max(ms_kernel64, 1e-9),
            "baseline_ms_threshold_contour_moments_128": ms_base,
            "ratio_128_to_baseline": cpu128 / max(cpu_base, 1e-9),
            "particles": self.particles,
            "load_average_1min": os.getloadavg()[0],
            "note": "extraction in camera mode (deprojection onto the board plane) unless named "
                    "orthographic; ms = median wall time, cpu_ms = this process's CPU time (steadier "
                    "when the machine is shared; the ratio uses it); batch64 = 64 jittered top-down "
                    "128x128 sim frames, render and extract timed apart, extract includes the torch tensor; "
                    "kernel = the same batch through dgform.graph.kernels (Taichi, the simulator's arch), "
                    "compared with the reference's graphs",
        }
        return CommandResult(data, summary_lines("graph extraction benchmark", data))


def _rolled_dough(rng, n: int):
    """A flattened, slightly elliptical dough of n particles (board frame), like a few rolls in."""
    import numpy as np

    r = np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([0.2 * r * np.cos(a) + 0.01, 0.15 * r * np.sin(a) - 0.02, rng.uniform(0, 0.04, n)])

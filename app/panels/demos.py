"""Demonstrations panel: browse imported demos, play their graph sequence, and curate them.

Playback draws the demonstrated object graph and handle poses in the board frame next to the
simulated dough, with the capture's colour thumbnail; curation writes the demo's curation JSON
(accept, reject, trim range, notes) through ``dgform.demos.dataset``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from app.context import StudioContext
from app.jobs import notify_all
from app.scene_layers import GraphLayer, PinLayer
from dgform.demos.dataset import named_path
from dgform.core.errors import InputError

NO_DEMO = "(none)"


def import_path(text: str, roots: tuple[Path, ...], field: str) -> Path:
    """A path typed in the import form, if it lies under one of ``roots`` (symlinks resolved).

    Paths outside get the same answer whether or not anything exists there, so the form cannot be
    used to probe the machine's files.
    """
    path = Path(text).expanduser()
    resolved = (path if path.is_absolute() else Path.cwd() / path).resolve()
    if not any(resolved.is_relative_to(root.resolve()) for root in roots):
        raise InputError("import form", field, "outside the folders this server imports from "
                                               "(dgform serve --import-root)")
    return resolved


class DemosPanel:
    def __init__(self, ctx: StudioContext):
        from dgform.graph.abstraction import EDGES_OO

        self.ctx = ctx
        self.demo = None
        gui, scene = ctx.server.gui, ctx.server.scene
        self.graph_layer = GraphLayer(scene, np.asarray(EDGES_OO), name="/world/demo_graph", colour=(40, 90, 220))
        self.pin_layer = PinLayer(scene, ctx.state.env.pin_radius * 0.5, name="/world/demo_pin")
        self.pin_layer.visible = False
        with gui.add_folder("Demonstrations", order=40, expand_by_default=False):
            self.choice = gui.add_dropdown("Demo", self._names())
            self.refresh_button = gui.add_button("Refresh list")
            self.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.play_button = gui.add_button("Play", disabled=True)
            self.thumbnail = gui.add_image(np.zeros((90, 160, 3), np.uint8), label="Colour")
            self.info = gui.add_markdown("Pick a demonstration.")
            with gui.add_folder("Curate"):
                self.accept_button = gui.add_button("Accept", color="green", disabled=True)
                self.reject_button = gui.add_button("Reject", color="red", disabled=True)
                self.trim = gui.add_multi_slider("Trim (frames)", min=0, max=1, step=1, initial_value=(0, 1),
                                                 disabled=True)
                self.trim_button = gui.add_button("Save trim", disabled=True)
                self.note = gui.add_text("Note", initial_value="")
                self.note_button = gui.add_button("Add note", disabled=True)
            with gui.add_folder("Import a capture", expand_by_default=False):
                self.mocap_path = gui.add_text("Motive CSV", initial_value="")
                self.zed_path = gui.add_text("ZED recording", initial_value="", hint="rosbag2 folder, .mcap or frame folder")
                self.calib_path = gui.add_text("Camera calib", initial_value="", hint="optional JSON")
                self.import_name = gui.add_text("Name", initial_value="")
                self.import_button = gui.add_button("Import")
        self.refresh_button.on_click(lambda _: self._refresh())
        ctx.demos_changed.connect(self._refresh)
        self.choice.on_update(lambda _: self.load(self.choice.value))
        self.frame.on_update(lambda _: self.show(int(self.frame.value)))
        self.play_button.on_click(lambda _: ctx.jobs.start("Play demo", self._play_job))
        self.accept_button.on_click(lambda _: self.curate(status="accepted"))
        self.reject_button.on_click(lambda _: self.curate(status="rejected"))
        self.trim_button.on_click(lambda _: self.curate(trim=tuple(int(v) for v in self.trim.value)))
        self.note_button.on_click(lambda _: self.curate(note=self.note.value.strip() or None))
        self.import_button.on_click(lambda _: ctx.jobs.start("Import capture", self._import_job))

    @property
    def root(self) -> Path:
        """The demonstrations folder browsed: the context's, where recordings and imports go."""
        return self.ctx.paths.demos

    def _names(self) -> tuple[str, ...]:
        from dgform.demos.dataset import list_demos

        names = tuple(d.name for d in list_demos(self.root) if d.status != "error") if self.root.is_dir() else ()
        return (NO_DEMO, *names)

    def _refresh(self) -> None:
        self.choice.options = self._names()

    def load(self, name: str) -> None:
        """Load a demonstration and show its first frame (bad files become a notification)."""
        from dgform.demos.dataset import load_demo

        if name == NO_DEMO:
            self.demo = None
            self.graph_layer.update(None)
            self.pin_layer.visible = False
            return
        try:
            self.demo = load_demo(named_path(self.root, f"{name}.mcap"))
        except InputError as e:  # a corrupt or foreign file: report it, keep serving
            notify_all(self.ctx.server, f"Cannot load {name}", str(e), "red")
            return
        n = self.demo.frames
        self.frame.max = max(n - 1, 1)
        self.frame.value = 0
        self.trim.max = n
        self.trim.value = self.demo.curation.trim or (0, n)
        for h in (self.frame, self.play_button, self.accept_button, self.reject_button, self.trim,
                  self.trim_button, self.note_button):
            h.disabled = False
        self.pin_layer.visible = True
        self.show(0)

    def show(self, t: int) -> None:
        demo = self.demo
        if demo is None or not 0 <= t < demo.frames:
            return
        self.graph_layer.update(demo.nodes[t] if demo.graph.ok[t] else None)
        self.pin_layer.update(np.asarray(demo.graph.manip[t]))
        thumb = self._thumbnail(t)
        if thumb is not None:
            self.thumbnail.image = thumb
        cur = demo.curation
        rollout = next((k for k, (a, b) in enumerate(demo.rollouts) if a <= t < b), None)
        self.info.content = (f"**{demo.name}**: frame {t + 1}/{demo.frames}, t = {demo.graph.times[t]:.2f} s, "
                             f"rollout {'-' if rollout is None else rollout + 1}/{len(demo.rollouts)}, "
                             f"status **{cur.status}**, trim {cur.trim or 'none'}, notes {len(cur.notes)}")

    def _thumbnail(self, t: int) -> np.ndarray | None:
        """The nearest stored colour thumbnail at or before frame t."""
        import cv2

        keys = [k for k in self.demo.thumbnails if k <= t]
        if not keys:
            return None
        data = np.frombuffer(self.demo.thumbnails[max(keys)], np.uint8)
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
        return None if bgr is None else bgr[:, :, ::-1]

    def _play_job(self, progress) -> str:
        demo = self.demo
        start = int(self.frame.value)
        for t in range(start, demo.frames):
            self.frame.value = t  # triggers show() through the slider's callback
            progress.update(t - start + 1, demo.frames - start, f"frame {t + 1}/{demo.frames}")
            time.sleep(max(0.0, float(np.diff(demo.graph.times[t:t + 2]).sum()) if t + 1 < demo.frames else 0.0))
        return f"played {demo.name}"

    def _import_job(self, progress) -> str:
        """Import a capture from paths on this machine into ``root`` (same code as ``dgform demos import``)."""
        from dgform.demos.capture.importer import import_capture

        name = self.import_name.value.strip()
        target = named_path(self.root, name)
        roots = self.ctx.paths.imports
        mocap = import_path(self.mocap_path.value.strip(), roots, "Motive CSV")
        zed = import_path(self.zed_path.value.strip(), roots, "ZED recording")
        calib_text = self.calib_path.value.strip()
        calib = import_path(calib_text, roots, "Camera calib") if calib_text else None
        result = import_capture(mocap, zed, target, camera_calib=calib, progress=progress)
        self.ctx.demos_changed.emit()
        self.choice.value = name
        if result.unchanged:
            return f"{name}: the same capture was imported before; nothing rewritten"
        done = (f"imported {name}: {result.frames} frames, {result.rollouts} rollouts, "
                f"sync offset {result.sync_offset_ms:.1f} ms")
        return done + "".join(f"\n\nwarning: {w}" for w in result.warnings)

    def curate(self, **change) -> None:
        from dgform.demos.dataset import save_curation

        if self.demo is None:
            return
        try:
            self.demo.curation = save_curation(self.demo.path, **change)
        except InputError as e:
            notify_all(self.ctx.server, "Curation not saved", str(e), "red")
            return
        if change.get("note"):
            self.note.value = ""
        self.show(int(self.frame.value))

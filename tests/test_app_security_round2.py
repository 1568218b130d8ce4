"""The server under crafted clients, second round (issue 29): file-transfer messages, button holds
and form submits pass the GUI guard like value updates do (the server keeps serving and ignores
them, memory stays bounded); Host headers must name the server; IPv6 and IP-literal origins."""

from __future__ import annotations

import contextlib
import gc
import http.client
import socket
import time

import msgspec
import pytest
import viser
import websockets.exceptions
from viser import _messages
from websockets.sync.client import connect

from app import gui_guard
from app.handshake import Access, normalise_origin
from app.main import make_server
from tests.conftest import free_port

SUBPROTOCOL = f"viser-v{viser.__version__}"
FOREIGN_IP = "203.0.113.9"  # TEST-NET-3: never an address of this machine


class Served:
    def __init__(self):
        self.server, self.access = make_server(port=free_port())
        gui = self.server.gui
        self.calls: list[str] = []
        self.dropdown = gui.add_dropdown("Checkpoint", ("demos/checkpoints/a.pt", "runs/b/checkpoint.pt"))
        self.dropdown.on_update(lambda _: self.calls.append("dropdown"))
        self.button = gui.add_button("Deploy", disabled=True)
        self.button.on_click(lambda _: self.calls.append("click"))
        self.button.on_hold(lambda _: self.calls.append("hold"), callback_hz=10.0)
        self.upload = gui.add_upload_button("Upload")
        self.upload.on_upload(lambda _: self.calls.append("upload"))
        with gui.add_form("Form") as self.form:
            gui.add_text("Name", "")
        self.form.visible = False
        self.form.on_submit(lambda _: self.calls.append("submit"))
        self.marker = gui.add_dropdown("Marker", ("a", "b"), initial_value="a")

    @contextlib.contextmanager
    def ws(self):
        """A client the server has registered (viser runs no callbacks for a client before its first camera)."""
        port = self.server.get_port()
        known = set(self.server.get_clients())
        with connect(f"ws://127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                     open_timeout=10, max_size=None) as ws:
            send(ws, _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                                   (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))  # what a browser sends first
            deadline = time.time() + 10
            while set(self.server.get_clients()) <= known and time.time() < deadline:
                time.sleep(0.02)
            yield ws

    def sync(self, ws) -> None:
        """A valid update after the others, waited for: everything sent before it was handled."""
        value = "b" if self.marker.value == "a" else "a"
        send(ws, _messages.GuiUpdateMessage(self.marker._impl.uuid, {"value": value}))
        deadline = time.time() + 30
        while self.marker.value != value and time.time() < deadline:
            time.sleep(0.02)
        assert self.marker.value == value, "the server stopped serving"
        time.sleep(0.2)  # callbacks run on viser's thread pool


def send(ws, message) -> None:
    ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))


def start(handle, transfer: str, parts: int, size: int) -> _messages.FileTransferStartUpload:
    return _messages.FileTransferStartUpload(handle._impl.uuid, transfer, "x.pt", "application/octet-stream",
                                             parts, size)


def part(handle, transfer: str, index: int, content: bytes) -> _messages.FileTransferPart:
    return _messages.FileTransferPart(handle._impl.uuid, transfer, index, content)


@pytest.fixture(scope="module")
def served():
    s = Served()
    yield s
    s.server.stop()


def test_uploads_to_other_elements_run_nothing(served):
    s = served
    s.calls.clear()
    with s.ws() as ws:
        send(ws, start(s.button, "t1", 0, 0))  # a disabled button's click callback
        send(ws, start(s.dropdown, "t2", 0, 0))
        send(ws, start(s.dropdown, "t3", 1, 5))
        send(ws, part(s.dropdown, "t3", 0, b"/tmp/"))  # the dropdown's value would become this file
        s.sync(ws)
    assert s.calls == [] and s.dropdown.value == "demos/checkpoints/a.pt"
    assert s.server.gui._current_file_upload_states == {}


def test_an_upload_to_an_upload_button_still_arrives(served):
    s = served
    s.calls.clear()
    data = bytes(range(256)) * 4000  # 1,024,000 bytes: two parts of viser's 512 KiB
    n = gui_guard.UPLOAD_PART_BYTES
    with s.ws() as ws:
        send(ws, start(s.upload, "ok", 2, len(data)))
        send(ws, part(s.upload, "ok", 0, data[:n]))
        send(ws, part(s.upload, "ok", 1, data[n:] + b"extra"))  # more than declared: dropped
        send(ws, part(s.upload, "ok", 1, data[n:]))
        s.sync(ws)
    assert s.calls == ["upload"] and s.upload.value.content == data
    s.upload.disabled = True
    try:
        with s.ws() as ws:
            send(ws, start(s.upload, "off", 1, 3))
            send(ws, part(s.upload, "off", 0, b"abc"))
            s.sync(ws)
        assert s.calls == ["upload"]
    finally:
        s.upload.disabled = False


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


def test_a_billion_part_upload_leaves_memory_where_it_was(served):
    s = served
    chunk = b"\x01" * (10 << 20)
    with s.ws() as ws:  # warm up the path once, so the buffers of a 10 MB message count as before
        send(ws, part(s.upload, "none", 0, chunk))
        s.sync(ws)
    gc.collect()
    before = _rss_mb()
    with s.ws() as ws:
        send(ws, start(s.upload, "big", 10 ** 9, 10 ** 10))
        send(ws, start(s.upload, "lie", 10 ** 9, 1 << 20))  # a size within the cap, parts without bound
        for k in range(30):
            send(ws, part(s.upload, "big", k, chunk))
            send(ws, part(s.upload, "lie", k, chunk[:100]))
        s.sync(ws)
        during = _rss_mb()
    gc.collect()
    after = _rss_mb()
    print(f"RSS {before:.0f} MB before, {during:.0f} MB after 30 parts of 10 MB, {after:.0f} MB after the client left")
    assert during - before < 50 and after - before < 50, (before, during, after)
    assert s.server.gui._current_file_upload_states == {}


def test_held_buttons_and_hidden_forms_run_nothing(served):
    s = served
    s.calls.clear()
    with s.ws() as ws:
        send(ws, _messages.GuiButtonHoldMessage(s.button._impl.uuid, 10.0))  # disabled
        send(ws, _messages.GuiFormSubmitMessage(s.form._impl.uuid))  # hidden
        s.sync(ws)
        assert s.calls == []
        s.button.disabled = False
        s.form.visible = True
        send(ws, _messages.GuiButtonHoldMessage(s.button._impl.uuid, 10.0))
        send(ws, _messages.GuiFormSubmitMessage(s.form._impl.uuid))
        s.sync(ws)
    s.button.disabled, s.form.visible = True, False
    assert sorted(s.calls) == ["hold", "submit"]


def test_the_guard_refuses_to_serve_a_message_kind_it_does_not_check():
    server = viser.ViserServer(port=free_port())
    try:
        server.gui._websock_interface.register_handler(_messages.ViewerCameraMessage,
                                                       server.gui._handle_gui_updates)
        with pytest.raises(RuntimeError, match="ViewerCameraMessage"):
            gui_guard.install(server)
    finally:
        server.stop()


def _get(port: int, host_header: str, address: str = "127.0.0.1", upgrade: bool = False) -> int:
    conn = http.client.HTTPConnection(address, port, timeout=10)
    headers = {"Host": host_header}
    if upgrade:
        headers.update({"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
                        "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==", "Origin": f"http://{host_header}"})
    conn.request("GET", "/", headers=headers)
    status = conn.getresponse().status
    conn.close()
    return status


def test_host_header_must_name_the_server(served):
    port = served.server.get_port()
    assert _get(port, f"rebound.example:{port}") == 421  # DNS rebinding: not even the app's files
    assert _get(port, f"rebound.example:{port}", upgrade=True) == 421
    assert _get(port, f"{FOREIGN_IP}:{port}") == 421
    assert _get(port, f"127.0.0.1:{port}") == 200 and _get(port, f"localhost:{port}") == 200
    with served.ws() as ws:
        served.sync(ws)  # still serving


def _own_non_loopback_address() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # no packet is sent: this only picks the outgoing interface
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") or address == "0.0.0.0" else address


def test_on_0000_only_this_machines_addresses_are_origins():
    server, access = make_server(host="0.0.0.0", port=free_port(), auth=False)
    try:
        port = server.get_port()
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            connect(f"ws://127.0.0.1:{port}", origin=f"http://{FOREIGN_IP}:{port}", subprotocols=[SUBPROTOCOL],
                    open_timeout=10).close()
        assert refused.value.response.status_code == 403
        connect(f"ws://127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                open_timeout=10).close()
        own = _own_non_loopback_address()
        if own is not None:
            assert access.origin_ok(f"http://{own}:{port}", port) and _get(port, f"{own}:{port}", own) == 200
        assert _get(port, f"{FOREIGN_IP}:{port}") == 421
    finally:
        server.stop()


def test_ipv6_loopback_origin():
    assert normalise_origin("HTTP://[::1]:8080") == "http://[::1]:8080"
    assert Access("::1").origin_ok("http://[::1]:8080", 8080)
    assert Access("127.0.0.1").origin_ok("http://[::1]:8080", 8080)  # both loopback
    assert not Access("::1").origin_ok("http://[::1]:8081", 8080)
    if not socket.has_ipv6:
        pytest.skip("no IPv6 on this machine")
    server, _ = make_server(host="::1", port=free_port())
    try:
        port = server.get_port()
        connect(f"ws://[::1]:{port}", origin=f"http://[::1]:{port}", subprotocols=[SUBPROTOCOL],
                open_timeout=10).close()
        assert _get(port, f"[::1]:{port}", "::1") == 200
    finally:
        server.stop()

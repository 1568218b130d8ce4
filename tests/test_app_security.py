"""The server cannot be driven by a foreign web page or a crafted client: cross-origin websocket
handshakes are refused, GUI values outside a widget's options or bounds change nothing, and a server
on a non-loopback host needs its token."""

from __future__ import annotations

import time
import urllib.error
import urllib.request

import msgspec
import pytest
import viser
import websockets.exceptions
from viser import _messages
from websockets.sync.client import connect

from app.gui_guard import refusal
from app.main import make_server
from app.panels.demos import import_path
from dgform.demos.dataset import named_path
from dgform.core.errors import InputError
from tests.conftest import free_port

SUBPROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def served():
    server, access = make_server(port=free_port())
    dropdown = server.gui.add_dropdown("Checkpoint", ("demos/checkpoints/a.pt", "runs/b/checkpoint.pt"))
    slider = server.gui.add_slider("Rollouts K", min=1, max=10, step=1, initial_value=3)
    marker = server.gui.add_dropdown("Marker", ("before", "after"), initial_value="before")
    calls = []
    dropdown.on_update(lambda _: calls.append(dropdown.value))
    yield server, dropdown, slider, marker, calls
    server.stop()


def _ws(port: int, origin: str | None):
    return connect(f"ws://127.0.0.1:{port}", origin=origin, subprotocols=[SUBPROTOCOL], open_timeout=10)


def _send(ws, handle, value) -> None:
    ws.send(msgspec.msgpack.encode(_messages.GuiUpdateMessage(handle._impl.uuid, {"value": value})
                                   .as_serializable_dict()))


def _sync(ws, marker, value: str) -> None:
    """Send a valid update after the others and wait until it applied: the earlier ones were handled."""
    _send(ws, marker, value)
    deadline = time.time() + 10
    while marker.value != value and time.time() < deadline:
        time.sleep(0.02)
    assert marker.value == value


def test_cross_origin_websocket_handshake_is_refused(served):
    server = served[0]
    port = server.get_port()
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        _ws(port, "http://evil.example").close()
    assert refused.value.response.status_code == 403
    with pytest.raises(websockets.exceptions.InvalidStatus):  # DNS rebinding: a foreign name, our port
        _ws(port, f"http://evil.example:{port}").close()
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):
        _ws(port, origin).close()


def test_out_of_options_dropdown_value_is_refused_and_state_unchanged(served):
    server, dropdown, slider, marker, calls = served
    with _ws(server.get_port(), f"http://127.0.0.1:{server.get_port()}") as ws:
        _send(ws, dropdown, "/tmp/planted.pt")
        _send(ws, slider, 11)
        _send(ws, slider, float("nan"))
        ws.send(msgspec.msgpack.encode(_messages.GuiUpdateMessage(
            dropdown._impl.uuid, {"options": ["/tmp/planted.pt"]}).as_serializable_dict()))
        ws.send(msgspec.msgpack.encode(_messages.ShareUrlRequest().as_serializable_dict()))
        _sync(ws, marker, "after")
        assert server._share_tunnel is None  # no public tunnel was opened
        assert dropdown.value == "demos/checkpoints/a.pt" and dropdown.options[0] == "demos/checkpoints/a.pt"
        assert slider.value == 3 and calls == []
        _send(ws, dropdown, "runs/b/checkpoint.pt")  # a listed value still goes through
        _send(ws, slider, 7)
        _sync(ws, marker, "before")
    assert dropdown.value == "runs/b/checkpoint.pt" and slider.value == 7


def test_refusal_rules_per_widget(served):
    server = served[0]
    button = server.gui.add_button("Go", disabled=True)
    multi = server.gui.add_multi_slider("Trim", min=0, max=10, step=1, initial_value=(0, 10))
    text = server.gui.add_text("Note", initial_value="")
    assert refusal(button, {"value": True})  # disabled buttons cannot be clicked
    button.disabled = False
    assert refusal(button, {"value": True}) is None
    assert refusal(multi, {"value": [2, 5]}) is None
    assert refusal(multi, {"value": [5, 2]}) and refusal(multi, {"value": [0, 11]}) and refusal(multi, {"value": [1]})
    assert refusal(text, {"value": "ok"}) is None and refusal(text, {"value": "x" * 5000}) and refusal(text, {"value": 3})


def test_non_loopback_host_needs_the_token():
    server, access = make_server(host="0.0.0.0", port=free_port())
    try:
        port = server.get_port()
        assert access.token
        with pytest.raises(urllib.error.HTTPError) as denied:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10)
        assert denied.value.code == 401
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/?token={access.token}", timeout=10) as page:
            cookie = page.headers["Set-Cookie"]
        assert access.token in cookie and "HttpOnly" in cookie
        own = f"http://127.0.0.1:{port}"  # an address of this machine (a foreign IP is refused: round 2)
        assert access.origin_ok(own, port) and not access.origin_ok("http://127.0.0.1", port)
        assert not access.origin_ok(f"http://rebound.example:{port}", port)  # a foreign name resolving here
        with pytest.raises(websockets.exceptions.InvalidStatus):
            _ws(port, f"http://127.0.0.1:{port}").close()
        connect(f"ws://127.0.0.1:{port}/?token={access.token}", origin=f"http://127.0.0.1:{port}",
                subprotocols=[SUBPROTOCOL], open_timeout=10).close()
        connect(f"ws://127.0.0.1:{port}", additional_headers={"Cookie": cookie.split(";")[0]},
                subprotocols=[SUBPROTOCOL], open_timeout=10).close()
    finally:
        server.stop()


def test_names_and_import_paths_stay_in_their_roots(tmp_path):
    assert named_path(tmp_path, "rolling_a") == tmp_path / "rolling_a"
    for name in ("../../x", "..", ".hidden", "a/b", "", "x" * 200):
        with pytest.raises(InputError, match="plain name"):
            named_path(tmp_path, name)
    allowed = tmp_path / "allowed"
    (allowed / "cap").mkdir(parents=True)
    (tmp_path / "secret.csv").write_text("x")
    (allowed / "link.csv").symlink_to(tmp_path / "secret.csv")
    assert import_path(str(allowed / "cap"), (allowed,), "ZED recording") == allowed / "cap"
    answers = set()
    for outside in (tmp_path / "secret.csv", tmp_path / "no-such.csv", allowed / ".." / "secret.csv",
                    allowed / "link.csv"):
        with pytest.raises(InputError) as refused:
            import_path(str(outside), (allowed,), "Motive CSV")
        answers.add(str(refused.value))
    assert answers == {"import form: Motive CSV: outside the folders this server imports from "
                       "(dgform serve --import-root)"}  # the same whether a file exists there or not


def test_a_crafted_click_ray_hits_nothing():
    from app.scene_layers import ray_hits_board

    assert ray_hits_board((0.0, 0.0, 1.0), (float("nan"), 0.0, -1.0)) is None
    assert ray_hits_board((0.0, 0.0, float("inf")), (0.0, 0.0, -1.0)) is None
    assert ray_hits_board((0.0, 0.0, 1.0), (0.0, -1.0)) is None

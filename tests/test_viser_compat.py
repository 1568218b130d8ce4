"""``app.viser_compat`` is the app's one use of viser's private API. These tests run it against a
real ``viser.ViserServer`` and a websocket client, so a viser release that renames or changes any of
it (an attribute, a message field, how the server binds its socket or queues its messages) fails
here rather than quietly switching a guard or the live view's pacing off."""

from __future__ import annotations

import contextlib
import dataclasses
import http
import inspect
import time
import urllib.error
import urllib.request

import msgspec
import pytest
import viser
import websockets.asyncio.server
from websockets.sync.client import connect

from app import viser_compat as vc
from tests.conftest import free_port

SUBPROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture
def server():
    s = viser.ViserServer(port=free_port())
    yield s
    s.stop()


def send(ws, message) -> None:
    ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))


def wait_for(condition, timeout_s: float = 10.0) -> bool:
    deadline = time.time() + timeout_s
    while not condition() and time.time() < deadline:
        time.sleep(0.02)
    return condition()


@contextlib.contextmanager
def client(server: viser.ViserServer):
    """A websocket client the server has registered (a browser's first message is its camera)."""
    from viser import _messages

    known = set(server.get_clients())
    with connect(f"ws://127.0.0.1:{server.get_port()}", subprotocols=[SUBPROTOCOL], open_timeout=10,
                 max_size=None) as ws:
        send(ws, _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                               (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
        assert wait_for(lambda: set(server.get_clients()) > known)
        yield ws, (set(server.get_clients()) - known).pop()


def test_the_message_kinds_have_the_fields_the_guard_reads():
    from viser import _messages

    fields = {
        vc.GuiUpdateMessage: {"uuid", "updates"},
        vc.GuiButtonHoldMessage: {"uuid"},
        vc.GuiFormSubmitMessage: {"uuid"},
        vc.GuiFormDirtyMessage: {"uuid"},
        vc.CommandTriggerMessage: {"uuid"},
        vc.FileTransferStartUpload: {"source_component_uuid", "transfer_uuid", "size_bytes", "part_count"},
        vc.FileTransferPart: {"transfer_uuid", "content"},
        vc.ShareUrlRequest: set(),
    }
    for kind, needed in fields.items():
        assert issubclass(kind, _messages.Message), kind
        assert needed <= {f.name for f in dataclasses.fields(kind)}, kind.__name__


def _status(port: int, path: str) -> int:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=10) as response:
            return response.status
    except urllib.error.HTTPError as e:
        return e.code


def test_requests_checked_answers_every_request_before_viser_does():
    seen = []

    def wrap(inner):
        seen.append(inner)

        def process_request(connection, request):
            if request.path == "/teapot":
                return connection.respond(http.HTTPStatus.IM_A_TEAPOT, "refused here\n")
            return inner(connection, request)

        return process_request

    serve = websockets.asyncio.server.serve
    with vc.requests_checked(wrap):
        s = viser.ViserServer(port=free_port())  # binds before the constructor returns
    try:
        assert websockets.asyncio.server.serve is serve
        assert seen and all(callable(inner) for inner in seen)  # viser's own: it serves the page
        assert _status(s.get_port(), "/teapot") == 418
        assert _status(s.get_port(), "/") == 200
    finally:
        s.stop()


def test_elements_and_containers_are_found_by_their_id(server):
    gui = server.gui
    dropdown = gui.add_dropdown("Checkpoint", ("a", "b"))
    upload = gui.add_upload_button("Upload")
    with gui.add_form("Form") as form:
        gui.add_text("Name", "")
    assert vc.input_element(gui, dropdown._impl.uuid) is dropdown
    assert vc.input_element(gui, upload._impl.uuid) is upload
    assert vc.input_element(gui, "no such element") is None
    assert vc.container(gui, form._impl.uuid) is form
    assert vc.container(gui, "no such container") is None


def test_a_replaced_handler_receives_the_gui_messages(server):
    gui = server.gui
    dropdown = gui.add_dropdown("Checkpoint", ("a", "b"))
    handlers = vc.gui_handlers(gui)
    kinds = {kind for kind, _ in handlers}
    assert {vc.GuiUpdateMessage, vc.GuiButtonHoldMessage, vc.GuiFormSubmitMessage, vc.FileTransferStartUpload,
            vc.FileTransferPart} <= kinds  # what the guard checks is still dispatched to the GUI
    (old,) = [h for kind, h in handlers if kind is vc.GuiUpdateMessage]
    assert old.__self__ is gui
    seen = []

    async def spy(client_id, message):  # viser awaits async handlers, as the guard's wrappers are
        seen.append(message.uuid)
        handled = old(client_id, message)
        if inspect.isawaitable(handled):
            await handled

    vc.replace_handler(gui, vc.GuiUpdateMessage, old, spy)
    assert (vc.GuiUpdateMessage, old) not in vc.gui_handlers(gui)
    with client(server) as (ws, _):
        send(ws, vc.GuiUpdateMessage(dropdown._impl.uuid, {"value": "b"}))
        assert wait_for(lambda: dropdown.value == "b")
    assert seen == [dropdown._impl.uuid]


def test_dropped_handlers_are_gone(server):
    vc.drop_handlers(server.gui, vc.ShareUrlRequest)  # viser registers one: the share-URL tunnel
    with pytest.raises(AssertionError):  # none left to drop
        vc.drop_handlers(server.gui, vc.ShareUrlRequest)


def test_uploads_under_way_are_listed_with_their_client_and_bytes(server):
    gui = server.gui
    upload = gui.add_upload_button("Upload")
    assert vc.uploads(gui) == {}
    with client(server) as (ws, client_id):
        send(ws, vc.FileTransferStartUpload(upload._impl.uuid, "t", "x.bin", "application/octet-stream", 2, 10))
        assert wait_for(lambda: "t" in vc.uploads(gui))
        state = vc.uploads(gui)["t"]
        assert (state["client_id"], state["total_bytes"], state["transferred_bytes"]) == (client_id, 10, 0)
        send(ws, vc.FileTransferPart(upload._impl.uuid, "t", 0, b"01234"))
        assert wait_for(lambda: vc.uploads(gui)["t"]["transferred_bytes"] == 5)
        send(ws, vc.FileTransferPart(upload._impl.uuid, "t", 1, b"56789"))
        assert wait_for(lambda: "t" not in vc.uploads(gui))  # complete: no longer under way
    assert upload.value.content == b"0123456789"


def test_the_send_queue_numbers_messages_and_follows_each_sender(server):
    queue = vc.SendQueue(server)
    before = queue.last_id()
    server.gui.add_markdown("one")
    assert queue.last_id() > before
    assert queue.sent(queue.last_id())  # no client: nothing to wait for
    with client(server):
        with server.atomic():
            server.gui.add_markdown("two")
        server.flush()
        last = queue.last_id()
        assert not queue.sent(last + 1)  # no sender has read a message not queued yet
        assert wait_for(lambda: queue.sent(last))

"""Every use of viser's private API is here, in one place (viser is pinned ``>=1.1,<1.2``).

viser 1.1 offers no hook on the websocket handshake, none on the GUI messages clients send, and no
view of how far its senders have got through the broadcast queue; the handshake check
(``app.handshake``), the GUI guard (``app.gui_guard``) and the live view (``app.live``) need all
three. So the names of viser's insides they rely on appear only in this module, and
``tests/test_viser_compat.py`` fails when a viser release changes any of them.
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterator

import viser
import websockets.asyncio.server
from viser import _messages
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

# The client messages the GUI guard checks or lets pass (viser's wire protocol).
GuiUpdateMessage = _messages.GuiUpdateMessage
GuiButtonHoldMessage = _messages.GuiButtonHoldMessage
GuiFormSubmitMessage = _messages.GuiFormSubmitMessage
GuiFormDirtyMessage = _messages.GuiFormDirtyMessage
FileTransferStartUpload = _messages.FileTransferStartUpload
FileTransferPart = _messages.FileTransferPart
CommandTriggerMessage = _messages.CommandTriggerMessage
ShareUrlRequest = _messages.ShareUrlRequest

ProcessRequest = Callable[[ServerConnection, Request], Response | None]
Handler = Callable[[int, Any], Any]
"""A handler of client messages: ``(client_id, message)``, plain or async."""


# -- the handshake ----------------------------------------------------------------------------
@contextlib.contextmanager
def requests_checked(wrap: Callable[[ProcessRequest | None], ProcessRequest]) -> Iterator[None]:
    """While active, a ``ViserServer`` made here answers every HTTP request and websocket handshake
    with ``wrap(viser's own process_request)``: viser binds its socket, in its constructor, through
    ``websockets.asyncio.server.serve``, which is wrapped meanwhile."""
    serve = websockets.asyncio.server.serve

    def checked_serve(*args, process_request=None, **kwargs):
        return serve(*args, process_request=wrap(process_request), **kwargs)

    websockets.asyncio.server.serve = checked_serve
    try:
        yield
    finally:
        websockets.asyncio.server.serve = serve


# -- the GUI's elements and message handlers --------------------------------------------------
def input_element(gui: viser.GuiApi, uuid: str) -> Any | None:
    """The input element (a ``viser.Gui*Handle``) with this id, or None."""
    return gui._gui_input_handle_from_uuid.get(uuid)


def container(gui: viser.GuiApi, uuid: str) -> Any | None:
    """The container (folder, form, ...) with this id, or None."""
    return gui._container_handle_from_uuid.get(uuid)


def uploads(gui: viser.GuiApi) -> dict[str, dict[str, Any]]:
    """Uploads under way: transfer id -> viser's record of it, with ``client_id``, ``total_bytes`` and
    ``transferred_bytes``."""
    return gui._current_file_upload_states


def gui_handlers(gui: viser.GuiApi) -> list[tuple[type, Handler]]:
    """(message kind, handler) for every handler of client messages the GUI API registered itself."""
    registry = gui._websock_interface._incoming_handlers
    return [(kind, h) for kind, handlers in list(registry.items()) for h in handlers
            if getattr(h, "__self__", None) is gui]


def replace_handler(gui: viser.GuiApi, kind: type, old: Handler, new: Handler) -> None:
    interface = gui._websock_interface
    interface.unregister_handler(kind, old)
    interface.register_handler(kind, new)


def drop_handlers(gui: viser.GuiApi, kind: type) -> None:
    """Unregister every handler of ``kind`` on the server's interface: those messages do nothing."""
    gui._websock_interface.unregister_handler(kind)


# -- the broadcast queue ----------------------------------------------------------------------
class SendQueue:
    """viser's broadcast queue: messages take increasing ids, and each client's sender reads them in
    order."""

    def __init__(self, server: viser.ViserServer):
        self._buffer = server._websock_server.get_message_buffer()

    def last_id(self) -> int:
        """The id of the last message queued (-1 before the first)."""
        return self._buffer.message_counter - 1

    def sent(self, message_id: int) -> bool:
        """Whether every connected client's sender has read message ``message_id`` (with no client,
        True)."""
        return all(cursor >= message_id for cursor in list(self._buffer.generator_cursors.values()))

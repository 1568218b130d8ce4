"""Every GUI message a client sends is checked on the server before viser acts on it.

The browser UI only offers valid values, but anything can speak the websocket protocol: a dropdown
value outside its options (a planted checkpoint path), a slider past its bounds, a click on a
disabled button, a change to a property other than ``value``, a file upload aimed at a dropdown or
declaring a billion parts. ``install`` puts a check in front of each of viser's handlers that runs
element callbacks or stores client data (value updates, button holds, form submits, file uploads and
their parts), so a refused message leaves the state (and every callback) untouched; it refuses to
start if viser dispatches a message kind it does not know. Uploads go only to an enabled, visible
upload button, up to ``MAX_UPLOAD_BYTES``, in viser's own part size, ``MAX_UPLOADS_PER_CLIENT`` at
a time. viser's message kinds and handler registry come from ``app.viser_compat``.
"""

from __future__ import annotations

import inspect
import math
import sys
from typing import Any, Callable

import viser

from app import viser_compat as vc

MAX_TEXT = 4096
"""Longest text field value accepted (notes, names, paths)."""
MAX_UPLOAD_BYTES = 64 << 20
"""Largest file a client may upload (the studio has no upload element today)."""
UPLOAD_PART_BYTES = 512 << 10
"""The part size viser's browser client splits uploads into (client/src/components/UploadButton.tsx)."""
MAX_UPLOADS_PER_CLIENT = 2


def _number(v: Any, lo: float | None, hi: float | None, integral: bool) -> str | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return f"{v!r} is not a finite number"
    if integral and not float(v).is_integer():
        return f"{v!r} is not an integer"
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        return f"{v!r} is outside [{lo}, {hi}]"
    return None


def _scalar(h, v) -> str | None:
    return _number(v, h.min, h.max, isinstance(h.value, int))


def _multi(h, v) -> str | None:
    if not isinstance(v, (list, tuple)) or len(v) != len(h.value):
        return f"expected {len(h.value)} numbers"
    integral = bool(h.value) and isinstance(h.value[0], int)
    problems = [_number(x, h.min, h.max, integral) for x in v]
    if any(problems):
        return next(p for p in problems if p)
    return None if list(v) == sorted(v) else "values are not in increasing order"


def _vector(h, v) -> str | None:
    n = len(h.value)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        return f"expected {n} numbers"
    lo = h.min if h.min is not None else (None,) * n
    hi = h.max if h.max is not None else (None,) * n
    return next((p for p in (_number(x, a, b, False) for x, a, b in zip(v, lo, hi)) if p), None)


def _colour(h, v) -> str | None:
    n = len(h.value)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        return f"expected {n} colour channels"
    return next((p for p in (_number(x, 0, 255, True) for x in v) if p), None)


def _choice(h, v) -> str | None:
    return None if isinstance(v, str) and v in h.options else f"{str(v)[:80]!r} is not one of the options"


CHECKS: dict[type, Callable[[Any, Any], str | None]] = {
    viser.GuiButtonHandle: lambda h, v: None if v is True else "a button only sends True",
    viser.GuiCheckboxHandle: lambda h, v: None if isinstance(v, bool) else "expected true or false",
    viser.GuiTextHandle: lambda h, v: None if isinstance(v, str) and len(v) <= MAX_TEXT
    else f"expected text of at most {MAX_TEXT} characters",
    viser.GuiDropdownHandle: _choice,
    viser.GuiButtonGroupHandle: _choice,
    viser.GuiNumberHandle: _scalar,
    viser.GuiSliderHandle: _scalar,
    viser.GuiMultiSliderHandle: _multi,
    viser.GuiVector2Handle: _vector,
    viser.GuiVector3Handle: _vector,
    viser.GuiRgbHandle: _colour,
    viser.GuiRgbaHandle: _colour,
}


def refusal(handle: Any, updates: dict[str, Any]) -> str | None:
    """Why a client's update of ``handle`` is refused, or None if it is valid."""
    if set(updates) != {"value"}:
        return f"only the value may change, not {sorted(updates)}"
    if handle.disabled or not handle.visible:
        return "the element is disabled or hidden"
    check = CHECKS.get(type(handle))
    if check is None:
        return f"{type(handle).__name__} takes no values from clients"
    return check(handle, updates["value"])


def _live(handle: Any) -> str | None:
    return "the element is disabled or hidden" if getattr(handle, "disabled", False) or not handle.visible else None


def _whole(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def upload_refusal(gui: Any, client_id: int, m: vc.FileTransferStartUpload) -> str | None:
    """Why a client may not start this upload, or None."""
    handle = vc.input_element(gui, m.source_component_uuid)
    if not isinstance(handle, viser.GuiUploadButtonHandle):
        return "uploads go only to an upload button"
    if (problem := _live(handle)) is not None:
        return problem
    size, parts = m.size_bytes, m.part_count
    if not (_whole(size) and 0 <= size <= MAX_UPLOAD_BYTES):
        return f"declared size {str(size)[:20]} is outside [0, {MAX_UPLOAD_BYTES}] bytes"
    if not _whole(parts) or parts != math.ceil(size / UPLOAD_PART_BYTES):
        return f"{str(parts)[:20]} parts for {size} bytes; expected parts of {UPLOAD_PART_BYTES} bytes"
    states = vc.uploads(gui)
    if m.transfer_uuid in states:
        return "that transfer has already started"
    if sum(st["client_id"] == client_id for st in states.values()) >= MAX_UPLOADS_PER_CLIENT:
        return f"more than {MAX_UPLOADS_PER_CLIENT} uploads at once"
    return None


def part_refusal(gui: Any, client_id: int, m: vc.FileTransferPart) -> str | None:
    """Why a part is not buffered: another client's transfer, or more bytes than the upload declared."""
    state = vc.uploads(gui).get(m.transfer_uuid)
    if state is None:
        return None  # viser drops parts of unknown transfers itself (no log line per part of a refused upload)
    if state["client_id"] != client_id:
        return "the upload belongs to another client"
    if not isinstance(m.content, bytes) or len(m.content) > UPLOAD_PART_BYTES or \
            state["transferred_bytes"] + len(m.content) > state["total_bytes"]:
        return "the part is larger than the upload declared"
    return None


def _update(gui: Any, client_id: int, m: vc.GuiUpdateMessage) -> str | None:
    handle = vc.input_element(gui, m.uuid)
    return None if handle is None else refusal(handle, m.updates)  # viser ignores unknown elements too


def _hold(gui: Any, client_id: int, m: vc.GuiButtonHoldMessage) -> str | None:
    handle = vc.input_element(gui, m.uuid)
    return None if handle is None else _live(handle)


def _submit(gui: Any, client_id: int, m: vc.GuiFormSubmitMessage) -> str | None:
    handle = vc.container(gui, m.uuid)
    return None if handle is None else _live(handle)


GUARDS: dict[type, Callable[[Any, int, Any], str | None]] = {
    vc.GuiUpdateMessage: _update,
    vc.GuiButtonHoldMessage: _hold,
    vc.GuiFormSubmitMessage: _submit,
    vc.FileTransferStartUpload: upload_refusal,
    vc.FileTransferPart: part_refusal,
}
UNGUARDED = (vc.GuiFormDirtyMessage, vc.CommandTriggerMessage)
"""Kinds viser handles safely itself: a dirty flag it only relays; commands it checks for disabled."""


def _guarded(gui: Any, kind: type, handler: Callable, check: Callable) -> Callable:
    def problem(client_id: int, message: Any) -> str | None:
        why = check(gui, client_id, message)
        if why is not None:
            print(f"refused a {kind.__name__} from client {client_id}: {why}", file=sys.stderr)
        return why

    if inspect.iscoroutinefunction(handler):
        async def guarded(client_id: int, message: Any) -> None:
            if problem(client_id, message) is None:
                await handler(client_id, message)
    else:
        def guarded(client_id: int, message: Any) -> None:
            if problem(client_id, message) is None:
                handler(client_id, message)
    return guarded


def install(server: viser.ViserServer) -> None:
    """Put ``GUARDS`` in front of the server GUI's message handlers, and ignore clients' requests for a
    public share URL (a viser tunnel would put the studio on the internet)."""
    gui = server.gui
    vc.drop_handlers(gui, vc.ShareUrlRequest)
    for kind, handler in vc.gui_handlers(gui):
        if kind in UNGUARDED:
            continue
        if kind not in GUARDS:
            raise RuntimeError(f"viser dispatches {kind.__name__} to GUI callbacks, which app.gui_guard "
                               "does not check; add a check before serving")
        vc.replace_handler(gui, kind, handler, _guarded(gui, kind, handler, GUARDS[kind]))

"""Every GUI value a client sends is checked on the server before viser applies it.

The browser UI only offers valid values, but anything can speak the websocket protocol: a dropdown
value outside its options (a planted checkpoint path), a slider past its bounds, a click on a
disabled button, a change to a property other than ``value``. ``install`` puts ``refusal`` in
front of viser's one handler for client GUI updates, so a refused update leaves the state (and every
callback) untouched. This relies on viser 1.1's handler registry (pinned ``viser<1.2``).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Callable

import viser
from viser import _messages

MAX_TEXT = 4096
"""Longest text field value accepted (notes, names, paths)."""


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


def install(server: viser.ViserServer) -> None:
    """Route the server GUI's update messages through ``refusal``, and ignore clients' requests for a
    public share URL (a viser tunnel would put the studio on the internet)."""
    gui = server.gui
    interface = gui._websock_interface
    interface.unregister_handler(_messages.ShareUrlRequest)
    apply = gui._handle_gui_updates

    async def guarded(client_id: int, message: _messages.GuiUpdateMessage) -> None:
        handle = gui._gui_input_handle_from_uuid.get(message.uuid)
        if handle is None:
            return  # viser ignores unknown elements too
        problem = refusal(handle, message.updates)
        if problem is not None:
            label = getattr(handle, "label", type(handle).__name__)
            print(f"refused a GUI update from client {client_id} for {label!r}: {problem}", file=sys.stderr)
            return
        await apply(client_id, message)

    interface.unregister_handler(_messages.GuiUpdateMessage, apply)
    interface.register_handler(_messages.GuiUpdateMessage, guarded)

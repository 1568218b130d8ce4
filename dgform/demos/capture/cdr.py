"""Zero-copy decoding of sensor_msgs/msg/Image CDR payloads.

The generic ROS 2 decoder copies every pixel buffer into a new bytes object; a 60 s 720p recording
is gigabytes of them. The Image layout is fixed, so it is read here directly (XCDR1, either byte
order): header.stamp (int32 sec, uint32 nanosec), header.frame_id, height, width, encoding,
is_bigendian, step, data - strings and sequences as a uint32 length then bytes, fields aligned to
their size relative to the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

import struct
from typing import NamedTuple


class ImageMsg(NamedTuple):
    stamp_ns: int
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


class CdrError(ValueError):
    """The payload is not a well-formed sensor_msgs/Image."""


def parse_image(buf: bytes) -> ImageMsg:
    if len(buf) < 4 or buf[1] not in (0, 1):
        raise CdrError("missing CDR encapsulation header")
    order = "<" if buf[1] == 1 else ">"
    u32 = struct.Struct(order + "I")
    view = memoryview(buf)
    pos = 4

    def uint32() -> int:
        nonlocal pos
        pos += (-(pos - 4)) % 4
        if pos + 4 > len(buf):
            raise CdrError("payload ends inside a field")
        (v,) = u32.unpack_from(buf, pos)
        pos += 4
        return v

    def blob() -> memoryview:
        nonlocal pos
        n = uint32()
        if pos + n > len(buf):
            raise CdrError(f"a {n}-byte field runs past the {len(buf)}-byte payload")
        out = view[pos:pos + n]
        pos += n
        return out

    sec, nanosec = struct.unpack_from(order + "iI", buf, 4) if len(buf) >= 12 else (None, None)
    if sec is None:
        raise CdrError("payload ends inside the header stamp")
    pos = 12
    blob()  # frame_id
    height, width = uint32(), uint32()
    try:
        encoding = bytes(blob()).rstrip(b"\0").decode("ascii")
    except UnicodeDecodeError:
        raise CdrError("encoding is not ASCII") from None
    if pos >= len(buf):
        raise CdrError("payload ends before is_bigendian")
    is_bigendian = buf[pos]
    pos += 1
    step = uint32()
    data = blob()
    return ImageMsg(sec * 1_000_000_000 + nanosec, height, width, encoding, is_bigendian, step, data)

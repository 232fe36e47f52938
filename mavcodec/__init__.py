"""MAVLink 2 framing of the per-cycle messages, on pymavlink's own definitions.

A lockstep control loop sends and receives a few message types every control period (ODOMETRY,
SET_ACTUATOR_CONTROL_TARGET, ...). pymavlink's generic ``pack`` and ``decode`` build header and
checksum objects and walk every field in Python, which costs several times what the frame needs;
:class:`Codec` frames and unframes those types directly. Everything it knows comes from
pymavlink's generated dialect: each message class's id, ``crc_extra``, wire layout (``unpacker``,
the payload's struct format in wire order, with ``orders`` and ``lengths`` mapping it to the
declared fields) and the checksum (pymavlink's CRC-16/MCRF4XX). Its frames are byte for
byte what pymavlink packs and its records hold what pymavlink decodes; the tests hold it to that
both ways.

Whatever is not plain is left to pymavlink: :meth:`Codec.decode` returns None for another message
type, a MAVLink 1 or signed frame, a length or checksum that does not fit (pymavlink then decodes,
rejects and reports it as usual), and :meth:`Codec.pack` calls pymavlink's ``pack`` for another
type or when the link signs. A link that verifies signatures must not use :meth:`Codec.decode`.
Both ``offboard`` and ``sim_bridge`` use it: the two sides share the wire, and so its framing.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from collections.abc import Iterable
from functools import cache
from operator import itemgetter
from typing import Any

from pymavlink.generator import mavcrc

_MARKER_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id (24 bit)
_CRC = struct.Struct("<H")
_HEADER_LEN, _CRC_LEN = 10, 2
_MCRF4XX = mavcrc.mcrf4xx  # pymavlink's compiled CRC (from fastcrc), None without it


def _checksum(data: bytes, extra: bytes) -> int:
    """The MAVLink checksum (CRC-16/MCRF4XX) of ``data`` followed by the ``crc_extra`` byte, as
    pymavlink's ``x25crc`` computes it."""
    if _MCRF4XX is not None:
        return _MCRF4XX(data + extra, 0xFFFF)
    crc = mavcrc.x25crc(data)
    crc.accumulate(extra)
    return crc.crc


#: Names a record adds after the message's own fields.
HEADER_FIELDS = ("src_system", "src_component", "seq")


@cache
def record_type(cls: type) -> type:
    """The record of pymavlink message class ``cls``: a named tuple of its fields (declared
    order; arrays as tuples) and :data:`HEADER_FIELDS` (0 by default: a record built to be sent
    takes them from the sender), with the part of pymavlink's message interface that reads them.
    :meth:`Codec.decode` returns records; :meth:`Codec.pack` takes them as well as pymavlink's
    messages (cheaper to build)."""
    clash = set(HEADER_FIELDS) & set(cls.fieldnames)
    if clash:
        raise ValueError(f"{cls.msgname} has fields named {sorted(clash)}")
    base = namedtuple(cls.msgname, [*cls.fieldnames, *HEADER_FIELDS],
                      defaults=(0,) * len(HEADER_FIELDS))
    name, msg_id = cls.msgname, cls.id

    def get_type(self: Any) -> str:
        return name

    def get_msgId(self: Any) -> int:  # noqa: N802 (pymavlink's name)
        return msg_id

    def get_srcSystem(self: Any) -> int:  # noqa: N802
        return self.src_system

    def get_srcComponent(self: Any) -> int:  # noqa: N802
        return self.src_component

    def get_seq(self: Any) -> int:
        return self.seq

    return type(name, (base,), {"__slots__": (), "get_type": get_type, "get_msgId": get_msgId,
                                "get_srcSystem": get_srcSystem,
                                "get_srcComponent": get_srcComponent, "get_seq": get_seq,
                                "__doc__": f"{name} as a named tuple (see :func:`record_type`)."})


class _Layout:
    """One message class's wire layout, read off pymavlink's generated class."""

    def __init__(self, cls: type) -> None:
        if any(t == "char" for t in cls.fieldtypes):
            raise ValueError(f"{cls.msgname} has text fields, which the codec does not handle")
        self.cls = cls
        self.id = cls.id
        self.extra = bytes((cls.crc_extra,))
        self.struct = cls.unpacker
        starts = [sum(cls.lengths[:k]) for k in range(len(cls.lengths))]
        # declared field i sits at wire position orders[i]: one value or a run of them
        items = []
        self.wire: list[tuple[str, int]] = [("", 0)] * len(cls.fieldnames)
        for i, name in enumerate(cls.fieldnames):
            k = cls.orders[i]  # lengths and array_lengths are in wire order
            a, n = starts[k], cls.array_lengths[k]
            items.append(slice(a, a + n) if n else a)
            self.wire[k] = (name, n)
        get = itemgetter(*items)
        self.fields = get if len(items) > 1 else lambda t: (get(t),)
        self.record = record_type(cls)
        self.n_fields = len(cls.fieldnames)

    def payload(self, msg: Any) -> bytes:
        """The payload of message ``msg`` in wire order, trailing zero bytes cut as MAVLink 2
        does (at least one byte stays)."""
        flat: list[Any] = []
        for name, n in self.wire:
            if n:
                flat += getattr(msg, name)[:n]
            else:
                flat.append(getattr(msg, name))
        return self.struct.pack(*flat).rstrip(b"\0") or b"\0"


class Codec:
    """Pack and decode the MAVLink 2 message classes ``classes`` (pymavlink's generated
    ``MAVLink_*_message`` classes, none with text fields); see the module docstring."""

    def __init__(self, classes: Iterable[type]) -> None:
        layouts = [_Layout(cls) for cls in classes]
        self._by_class = {lay.cls: lay for lay in layouts}
        self._by_type = {**self._by_class, **{lay.record: lay for lay in layouts}}
        self._by_id = {lay.id: lay for lay in layouts}

    @property
    def classes(self) -> tuple[type, ...]:
        """The pymavlink message classes this codec frames."""
        return tuple(self._by_class)

    def pack(self, msg: Any, mav: Any) -> bytes:
        """The frame of ``msg`` (a pymavlink message or a record) as pymavlink's
        ``msg.pack(mav)`` gives it: sequence number and ids from ``mav`` (a pymavlink
        ``MAVLink``; as with ``pack``, the caller advances ``mav.seq``). Signing links and other
        types go through pymavlink itself."""
        lay = self._by_type.get(type(msg))
        if lay is None:
            return msg.pack(mav)
        if mav.signing.sign_outgoing:
            if type(msg) is lay.record:
                msg = lay.cls(*msg[:lay.n_fields])
            return msg.pack(mav)
        payload = lay.payload(msg)
        frame = _HEADER.pack(_MARKER_V2, len(payload), 0, 0, mav.seq, mav.srcSystem,
                             mav.srcComponent, lay.id & 0xFFFF, lay.id >> 16) + payload
        return frame + _CRC.pack(_checksum(frame[1:], lay.extra))

    def decode(self, frame: bytes) -> Any | None:
        """The record of one whole MAVLink 2 frame of a known type (unsigned, length and
        checksum right), else None: pymavlink decodes the rest."""
        n = len(frame)
        if n < _HEADER_LEN + _CRC_LEN or frame[0] != _MARKER_V2 or frame[2] != 0:
            return None
        lay = self._by_id.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        if lay is None or n != _HEADER_LEN + _CRC_LEN + frame[1]:
            return None
        if _checksum(frame[1:-_CRC_LEN], lay.extra) != frame[-2] | frame[-1] << 8:
            return None
        payload = frame[_HEADER_LEN:-_CRC_LEN]
        size = lay.struct.size
        if len(payload) != size:  # MAVLink 2 cuts trailing zeros; a newer sender adds fields
            payload = payload[:size] + bytes(max(0, size - len(payload)))
        return lay.record(*lay.fields(lay.struct.unpack(payload)), frame[5], frame[6], frame[4])

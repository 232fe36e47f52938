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

A reader may leave fields it never looks at undecoded (``skip``; ODOMETRY's two covariance
arrays, 42 of its 61 numbers, for a controller that takes the pose and velocity alone): its
records of that type hold None there. A sender may name array fields it fills with one
constant tuple (``constant``; the unknown covariances of ODOMETRY): their bytes are packed once
and reused whenever a record holds that very tuple; any other value is packed as usual.

Whatever is not plain is left to pymavlink: :meth:`Codec.decode` returns None for another message
type, a MAVLink 1 or signed frame, a length or checksum that does not fit (pymavlink then decodes,
rejects and reports it as usual), and :meth:`Codec.pack` calls pymavlink's ``pack`` for another
type or when the link signs. A link that verifies signatures must not use :meth:`Codec.decode`.
Both ``offboard`` and ``sim_bridge`` use it: the two sides share the wire, and so its framing.
"""

from __future__ import annotations

import re
import struct
from collections import namedtuple
from collections.abc import Iterable, Mapping
from functools import cache
from typing import Any

from pymavlink.generator import mavcrc

_MARKER_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id (24 bit)
_CRC = struct.Struct("<H")
_HEADER_LEN, _CRC_LEN = 10, 2
_MCRF4XX = mavcrc.mcrf4xx  # pymavlink's compiled CRC (from fastcrc), None without it


def checksum(data: bytes, extra: bytes) -> int:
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


def _function(name: str, source: str, scope: dict[str, Any]) -> Any:
    """The function ``name`` defined by ``source`` in ``scope``: the field accesses of one
    message type written out once, as :func:`collections.namedtuple` builds its ``__new__``."""
    exec(compile(source, f"<mavwire.codec {name}>", "exec"), scope)
    return scope[name]


class _Layout:
    """One message class's wire layout, read off pymavlink's generated class, and the
    functions that frame a record or a pymavlink message of it and decode its frames."""

    def __init__(self, cls: type, skip: Iterable[str] = (),
                 constant: Mapping[str, tuple] | None = None) -> None:
        if any(t == "char" for t in cls.fieldtypes):
            raise ValueError(f"{cls.msgname} has text fields, which the codec does not handle")
        skip, constant = set(skip), dict(constant or {})
        unknown = (skip | set(constant)) - set(cls.fieldnames)
        if unknown:
            raise ValueError(f"{cls.msgname} has no fields {sorted(unknown)}")
        self.cls = cls
        self.id = cls.id
        self.extra = bytes((cls.crc_extra,))
        self.struct = cls.unpacker
        self.record = record_type(cls)
        self.n_fields = len(cls.fieldnames)
        # one struct token per wire field ("Q", "4f", ...); a skipped field's bytes are padding
        tokens = re.findall(r"\d*[a-zA-Z?]", cls.unpacker.format.lstrip("<"))
        skipped = {cls.orders[i] for i, name in enumerate(cls.fieldnames) if name in skip}
        # a constant array field: its bytes packed once, taken while a record holds that very
        # tuple (the payload's struct then has a bytes slot there)
        # wire position -> names of the tuple, its bytes and its packer in the generated code,
        # and the tuple
        fixed: dict[int, tuple[str, str, str, tuple]] = {}
        for i, name in enumerate(cls.fieldnames):
            if name in constant:
                k = cls.orders[i]
                value = constant[name]
                if type(value) is not tuple or len(value) != cls.array_lengths[k]:
                    raise ValueError(f"{cls.msgname}.{name}: a constant must be a tuple of "
                                     f"{cls.array_lengths[k]} numbers")
                fixed[k] = (f"_o{k}", f"_b{k}", f"_p{k}", value)
        packer = struct.Struct("<" + "".join(
            f"{struct.calcsize('<' + tok)}s" if k in fixed else tok
            for k, tok in enumerate(tokens)))
        self.reader = struct.Struct("<" + "".join(
            f"{struct.calcsize('<' + tok)}x" if k in skipped else tok
            for k, tok in enumerate(tokens)))
        starts, at = [], 0  # where each wire field's values start in the reader's tuple
        for k, n in enumerate(cls.lengths):
            starts.append(at)
            at += 0 if k in skipped else n
        # declared field i sits at wire position orders[i]: one value or a run of them
        wire: list[tuple[int, str, int]] = [(0, "", 0)] * self.n_fields
        fields = []
        for i, name in enumerate(cls.fieldnames):
            k = cls.orders[i]  # lengths and array_lengths are in wire order
            a, n = starts[k], cls.array_lengths[k]
            fields.append("None" if k in skipped else f"v[{a}:{a + n}]" if n else f"v[{a}]")
            wire[k] = (i, name, n)
        scope = {"_pack": packer.pack, "_unpack": self.reader.unpack,
                 "_unpack_from": self.reader.unpack_from, "_new": tuple.__new__,
                 "_R": self.record, "_head": _HEADER.pack, "_crc": _CRC.pack,
                 "checksum": checksum, "_extra": self.extra, "_mcrf4xx": _MCRF4XX}
        # the checksum of data: with fastcrc one call of it, as checksum makes
        crc = ("_mcrf4xx({} + _extra, 0xFFFF)" if _MCRF4XX is not None
               else "checksum({}, _extra)")

        for k, (obj, raw, pack, const) in fixed.items():
            scope[obj], scope[raw] = const, struct.pack("<" + tokens[k], *const)
            scope[pack] = struct.Struct("<" + tokens[k]).pack

        def value(k: int, field: str, n: int) -> str:
            if k not in fixed:
                return f"*{field}[:{n}]" if n else field
            obj, raw, pack, _ = fixed[k]
            return f"({raw} if {field} is {obj} else {pack}(*{field}[:{n}]))"

        by_index = ", ".join(value(k, f"m[{i}]", n) for k, (i, _, n) in enumerate(wire))
        by_name = ", ".join(value(k, f"m.{name}", n) for k, (_, name, n) in enumerate(wire))
        frame = (f"    p = _pack({{}}).rstrip(b'\\0') or b'\\0'\n"
                 f"    f = _head({_MARKER_V2}, len(p), 0, 0, seq, src_system, src_component, "
                 f"{self.id & 0xFFFF}, {self.id >> 16}) + p\n"
                 f"    return f + _crc({crc.format('f[1:]')})\n")
        head = "(m, seq, src_system, src_component):\n"
        #: the frame of a record / of a pymavlink message of this type, unsigned
        self.frame_record = _function("frame_record", "def frame_record" + head
                                      + frame.format(by_index), scope)
        self.frame_message = _function("frame_message", "def frame_message" + head
                                       + frame.format(by_name), scope)
        size = self.struct.size
        #: the record of a whole unsigned frame of this type, or None (length or checksum)
        self.decode = _function(
            "decode", "def decode(frame):\n"
            f"    if len(frame) != {_HEADER_LEN + _CRC_LEN} + frame[1] or "
            f"{crc.format(f'frame[1:-{_CRC_LEN}]')} != frame[-2] | frame[-1] << 8:\n"
            "        return None\n"
            f"    if frame[1] == {size}:\n"
            f"        v = _unpack_from(frame, {_HEADER_LEN})\n"
            "    else:  # MAVLink 2 cuts trailing zeros; a newer sender adds fields\n"
            f"        p = frame[{_HEADER_LEN}:-{_CRC_LEN}]\n"
            f"        v = _unpack(p[:{size}] + bytes(max(0, {size} - len(p))))\n"
            f"    return _new(_R, ({', '.join(fields)}, frame[5], frame[6], frame[4]))\n",
            scope)


class Codec:
    """Pack and decode the MAVLink 2 message classes ``classes`` (pymavlink's generated
    ``MAVLink_*_message`` classes, none with text fields); ``skip``: per class, the names of
    fields its decoded records leave out (None); ``constant``: per class, array fields a sender
    fills with the same tuple again and again, by name (see the module docstring)."""

    def __init__(self, classes: Iterable[type],
                 skip: Mapping[type, Iterable[str]] | None = None,
                 constant: Mapping[type, Mapping[str, tuple]] | None = None) -> None:
        skip, constant = skip or {}, constant or {}
        layouts = [_Layout(cls, skip.get(cls, ()), constant.get(cls)) for cls in classes]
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
        frame = lay.frame_record if type(msg) is lay.record else lay.frame_message
        return frame(msg, mav.seq, mav.srcSystem, mav.srcComponent)

    def decode(self, frame: bytes) -> Any | None:
        """The record of one whole MAVLink 2 frame of a known type (unsigned, length and
        checksum right), else None: pymavlink decodes the rest."""
        n = len(frame)
        if n < _HEADER_LEN + _CRC_LEN or frame[0] != _MARKER_V2 or frame[2] != 0:
            return None
        lay = self._by_id.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        return None if lay is None else lay.decode(frame)

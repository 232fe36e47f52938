"""MAVLink 2 framing of the per-step messages, on pymavlink's own definitions.

A lockstep control loop sends and receives three message types every control period
(:data:`PER_STEP_TYPES`): ODOMETRY (the vehicle's and the load's samples) and the commands
SET_ACTUATOR_CONTROL_TARGET and SET_POSITION_TARGET_LOCAL_NED. pymavlink's generic ``pack`` and
``decode`` build header and checksum objects and walk every field in Python, which costs several
times what the frame needs; :class:`Codec` frames and unframes those three types directly, and
no others. Its frames are byte for byte what pymavlink packs and its records hold what pymavlink
decodes; the tests hold it to that both ways.

Everything it knows comes from pymavlink's generated dialect, whose internals (not its API) it
reads: each message class's ``id``, ``crc_extra``, ``fieldnames``, wire layout (``unpacker``,
the payload's struct in wire order, with ``orders``, ``lengths`` and ``array_lengths`` mapping
it to the declared fields) and pymavlink's compiled checksum function (``mcrf4xx``,
CRC-16/MCRF4XX, from fastcrc, which pymavlink requires from 2.4.49 on). The versions it is
tested with are :data:`PYMAVLINK_VERSIONS` (the dependency range of ``pyproject.toml``).
A codec checks, when it is made, that those internals are there and that it frames and decodes a
sample of each type as pymavlink does; if not, :class:`PymavlinkMismatchError` says so in one line
that names pymavlink's version.

A reader may leave fields it never looks at undecoded (``skip``; ODOMETRY's two covariance
arrays, 42 of its 61 numbers, for a controller that takes the pose and velocity alone): its
records of that type hold None there.

Whatever is not plain is left to pymavlink: :meth:`Codec.decode` returns None for another message
type, a MAVLink 1 or signed frame, a length or checksum that does not fit (pymavlink then decodes,
rejects and reports it as usual), and :meth:`Codec.pack` calls pymavlink's ``pack`` for another
type or when the link signs. A link that verifies signatures must not use :meth:`Codec.decode`.
Both ``offboard`` and ``sim_bridge`` use it: the two sides share the wire, and so its framing.
"""

from __future__ import annotations

import re
import struct
import sys
from collections import namedtuple
from collections.abc import Iterable, Mapping
from functools import cache
from importlib import metadata
from typing import Any

from pymavlink.generator import mavcrc

#: The message types a control step sends and receives: the only ones :class:`Codec` frames.
PER_STEP_TYPES = ("ODOMETRY", "SET_ACTUATOR_CONTROL_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
#: The pymavlink versions whose internals the codec is tested with (``pyproject.toml``).
PYMAVLINK_VERSIONS = ">=2.4.49,<2.5"

_MARKER_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id (24 bit)
_CRC = struct.Struct("<H")
_HEADER_LEN, _CRC_LEN = 10, 2
_MCRF4XX = getattr(mavcrc, "mcrf4xx", None)  # pymavlink's compiled CRC (fastcrc's function)
# what the codec reads off a generated message class
_INTERNALS = ("id", "crc_extra", "fieldnames", "fieldtypes", "unpacker", "orders", "lengths",
              "array_lengths")


class PymavlinkMismatchError(RuntimeError):
    """pymavlink's generated classes or checksum are not what :mod:`mavwire.codec` reads."""


def pymavlink_version() -> str:
    """The installed pymavlink's version.

    Returns
    -------
    str
        Its version string, "unknown" when its metadata is missing.
    """
    try:
        return metadata.version("pymavlink")
    except metadata.PackageNotFoundError:
        return "unknown"


def _changed(what: str) -> PymavlinkMismatchError:
    return PymavlinkMismatchError(
        f"mavwire.codec: pymavlink {pymavlink_version()} {what}; the codec reads pymavlink's "
        f"internals as pymavlink{PYMAVLINK_VERSIONS} has them")


def checksum(data: bytes, extra: bytes) -> int:
    """The MAVLink checksum (CRC-16/MCRF4XX), by pymavlink's compiled CRC function.

    Parameters
    ----------
    data : bytes
        The frame from its length byte to the end of the payload.
    extra : bytes
        The message type's ``crc_extra`` byte.

    Returns
    -------
    int
        The checksum of ``data`` followed by ``extra`` (16 bits).
    """
    return _MCRF4XX(data + extra, 0xFFFF)


#: Names a record adds after the message's own fields.
HEADER_FIELDS = ("src_system", "src_component", "seq")


@cache
def record_type(cls: type) -> type:
    """The record of a pymavlink message class, as :meth:`Codec.decode` returns them and
    :meth:`Codec.pack` takes them (as well as pymavlink's messages, and cheaper to build).

    Parameters
    ----------
    cls : type
        A generated ``MAVLink_*_message`` class.

    Returns
    -------
    type
        A named tuple of its fields (declared order; arrays as tuples) and
        :data:`HEADER_FIELDS` (0 by default: a record built to be sent takes them from the
        sender), with the part of pymavlink's message interface that reads them.
    """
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


def _wire_layout(cls: type) -> tuple[list[str], list[int], list[int]]:
    """The internals of ``cls`` the codec reads, checked for the shape it reads them in: the
    payload's struct tokens in wire order ("Q", "4f", ...), and for each declared field its
    wire position and array length (0 for a single value). :class:`PymavlinkMismatchError`
    otherwise."""
    if _MCRF4XX is None:
        raise _changed("has no compiled CRC (pymavlink.generator.mavcrc.mcrf4xx, from fastcrc)")
    missing = [a for a in _INTERNALS if not hasattr(cls, a)]
    if missing:
        raise _changed(f"has no {', '.join(missing)} in {cls.msgname}")
    names, orders, crc_extra = list(cls.fieldnames), list(cls.orders), cls.crc_extra
    lengths, arrays = list(cls.lengths), list(cls.array_lengths)
    tokens = re.findall(r"\d*[a-zA-Z?]", getattr(cls.unpacker, "format", "").lstrip("<"))
    if not (isinstance(cls.unpacker, struct.Struct)
            and isinstance(crc_extra, int) and 0 <= crc_extra <= 255
            and sorted(orders) == list(range(len(names)))
            and len(tokens) == len(lengths) == len(arrays) == len(names)
            and all(max(n, 1) == m for n, m in zip(arrays, lengths, strict=True))):
        raise _changed(f"describes {cls.msgname}'s wire layout otherwise")
    return tokens, orders, arrays


def _sample(cls: type) -> Any:
    """A message of ``cls`` with a distinct non-zero value in every field."""
    ints = ("uint8_t", "int8_t", "uint16_t", "int16_t", "uint32_t", "int32_t", "uint64_t")
    args: list[Any] = []
    for i, ftype in enumerate(cls.fieldtypes):
        n = cls.array_lengths[cls.orders[i]]
        vals = [(i + k) % 100 + 1 if ftype in ints else i + k + 0.25 for k in range(max(n, 1))]
        args.append(vals if n else vals[0])
    return cls(*args)


class _Layout:
    """One message class's wire layout, read off pymavlink's generated class, and the
    functions that frame a record or a pymavlink message of it and decode its frames."""

    def __init__(self, cls: type, skip: Iterable[str] = ()) -> None:
        if getattr(cls, "msgname", None) not in PER_STEP_TYPES:
            raise ValueError(f"{getattr(cls, 'msgname', cls)} is not a per-step message type "
                             f"({', '.join(PER_STEP_TYPES)})")
        tokens, orders, arrays = _wire_layout(cls)
        skip = set(skip)
        unknown = skip - set(cls.fieldnames)
        if unknown:
            raise ValueError(f"{cls.msgname} has no fields {sorted(unknown)}")
        self.cls = cls
        self.id = cls.id
        self.extra = bytes((cls.crc_extra,))
        self.record = record_type(cls)
        self.n_fields = len(cls.fieldnames)
        # a skipped field's bytes are padding to the reader
        skipped = {orders[i] for i, name in enumerate(cls.fieldnames) if name in skip}
        packer = cls.unpacker
        reader = struct.Struct("<" + "".join(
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
            k = orders[i]  # lengths and array_lengths are in wire order
            a, n = starts[k], arrays[k]
            fields.append("None" if k in skipped else f"v[{a}:{a + n}]" if n else f"v[{a}]")
            wire[k] = (i, name, n)
        scope = {"_pack": packer.pack, "_unpack": reader.unpack,
                 "_unpack_from": reader.unpack_from, "_new": tuple.__new__,
                 "_R": self.record, "_head": _HEADER.pack, "_crc": _CRC.pack,
                 "checksum": checksum, "_extra": self.extra}

        def value(field: str, n: int) -> str:
            return f"*{field}[:{n}]" if n else field

        by_index = ", ".join(value(f"m[{i}]", n) for i, _, n in wire)
        by_name = ", ".join(value(f"m.{name}", n) for _, name, n in wire)
        frame = ("    p = _pack({}).rstrip(b'\\0') or b'\\0'\n"
                 f"    f = _head({_MARKER_V2}, len(p), 0, 0, seq, src_system, src_component, "
                 f"{self.id & 0xFFFF}, {self.id >> 16}) + p\n"
                 "    return f + _crc(checksum(f[1:], _extra))\n")
        head = "(m, seq, src_system, src_component):\n"
        #: the frame of a record / of a pymavlink message of this type, unsigned
        self.frame_record = _function("frame_record", "def frame_record" + head
                                      + frame.format(by_index), scope)
        self.frame_message = _function("frame_message", "def frame_message" + head
                                       + frame.format(by_name), scope)
        size = packer.size
        #: the record of a whole unsigned frame of this type, or None (length or checksum)
        self.decode = _function(
            "decode", "def decode(frame):\n"
            f"    if len(frame) != {_HEADER_LEN + _CRC_LEN} + frame[1] or "
            f"checksum(frame[1:-{_CRC_LEN}], _extra) != frame[-2] | frame[-1] << 8:\n"
            "        return None\n"
            f"    if frame[1] == {size}:\n"
            f"        v = _unpack_from(frame, {_HEADER_LEN})\n"
            "    else:  # MAVLink 2 cuts trailing zeros; a newer sender adds fields\n"
            f"        p = frame[{_HEADER_LEN}:-{_CRC_LEN}]\n"
            f"        v = _unpack(p[:{size}] + bytes(max(0, {size} - len(p))))\n"
            f"    return _new(_R, ({', '.join(fields)}, frame[5], frame[6], frame[4]))\n",
            scope)
        self._check(skip)

    def _check(self, skip: set[str]) -> None:
        """Frame and decode a sample message as pymavlink does, or
        :class:`PymavlinkMismatchError`."""
        cls = self.cls
        try:
            mav = sys.modules[cls.__module__].MAVLink(None, srcSystem=7, srcComponent=9)
            msg = _sample(cls)
            want = bytes(msg.pack(mav))
            ref = mav.decode(bytearray(want))
        except Exception as exc:  # anything pymavlink raises here means it changed
            raise _changed(f"cannot pack and decode a sample {cls.msgname} ({exc})") from None
        got = self.decode(want)
        if (self.frame_message(msg, mav.seq, 7, 9) != want or got is None
                or any(getattr(got, n) != (None if n in skip else _plain(getattr(ref, n)))
                       for n in cls.fieldnames)):
            raise _changed(f"frames {cls.msgname} otherwise than the codec")


def _plain(value: Any) -> Any:
    """A decoded field as a record holds it (arrays as tuples)."""
    return tuple(value) if isinstance(value, list) else value


class Codec:
    """Pack and decode MAVLink 2 messages of the per-step types (:data:`PER_STEP_TYPES`).

    Parameters
    ----------
    classes : iterable of type
        pymavlink's generated ``MAVLink_*_message`` classes of per-step types.
    skip : mapping, optional
        Per class, the names of fields its decoded records leave out (None).

    Raises
    ------
    ValueError
        For a class of another type, or a skipped field the class does not have.
    PymavlinkMismatchError
        When pymavlink's internals are not what the codec reads (see the module docstring).
    """

    def __init__(self, classes: Iterable[type],
                 skip: Mapping[type, Iterable[str]] | None = None) -> None:
        skip = skip or {}
        layouts = [_Layout(cls, skip.get(cls, ())) for cls in classes]
        self._by_class = {lay.cls: lay for lay in layouts}
        self._by_type = {**self._by_class, **{lay.record: lay for lay in layouts}}
        self._by_id = {lay.id: lay for lay in layouts}

    @property
    def classes(self) -> tuple[type, ...]:
        """The pymavlink message classes this codec frames."""
        return tuple(self._by_class)

    def pack(self, msg: Any, mav: Any) -> bytes:
        """Frame a message as pymavlink's ``msg.pack(mav)`` does.

        Parameters
        ----------
        msg : pymavlink message or record
            What to frame; other types, and every message when ``mav`` signs, go through
            pymavlink itself.
        mav : pymavlink ``MAVLink``
            The sender: sequence number and ids (as with ``pack``, the caller advances
            ``mav.seq``).

        Returns
        -------
        bytes
            The frame.
        """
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
        """Decode one whole MAVLink 2 frame of a per-step type.

        Parameters
        ----------
        frame : bytes
            One frame, exactly.

        Returns
        -------
        record or None
            Its record when it is unsigned, of a type of this codec, with its length and
            checksum right; else None (pymavlink decodes the rest).
        """
        n = len(frame)
        if n < _HEADER_LEN + _CRC_LEN or frame[0] != _MARKER_V2 or frame[2] != 0:
            return None
        lay = self._by_id.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        return None if lay is None else lay.decode(frame)

"""A streaming writer of ULog files, the log format of PX4 (PX4 docs, "ULog File Format").

A file is a 16-byte header (magic ``ULog\\x01\\x12\\x35``, version 1, start time in µs), the
definitions section (FLAG_BITS first, then FORMAT, INFO and PARAMETER messages) and the data
section (ADD_LOGGED_MSG subscriptions, DATA samples, changed PARAMETERs). Every message is
``uint16 size, uint8 type`` and its payload, little-endian. :class:`ULogWriter` writes the
definitions when it opens the file, then appends messages as they come (buffered, 64 KiB), so what
was written before a crash can be read: pyulog (and Flight Review, which reads with it) and
PlotJuggler stop at a torn last message.

A :class:`Format` lists a topic's fields as PX4's message generator lays them out: the first is
``uint64_t timestamp``, and each field starts at a multiple of its element size. PX4 orders a
message's fields by size to get that, and so needs no padding inside a message; the padding that
rounds a message up to 8 bytes is never logged (the spec says so), and neither is it here.

pyulog's ``ULog.write_ulog`` writes a file back from a parsed log held whole in memory; this
writer streams, one sample at a time, and needs nothing beyond the standard library.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1

#: ULog's numeric types: struct code and size in bytes (``char`` strings are not written here)
TYPES: dict[str, tuple[str, int]] = {
    "int8_t": ("b", 1), "uint8_t": ("B", 1), "int16_t": ("h", 2), "uint16_t": ("H", 2),
    "int32_t": ("i", 4), "uint32_t": ("I", 4), "int64_t": ("q", 8), "uint64_t": ("Q", 8),
    "float": ("f", 4), "double": ("d", 8), "bool": ("?", 1),
}

# message types
_FLAG_BITS, _FORMAT, _INFO, _PARAMETER = b"B", b"F", b"I", b"P"
_ADD_LOGGED, _DATA = b"A", b"D"
_HEADER = struct.Struct("<HB")
_DATA_HEAD = "<HBH"  # message header and msg_id of a DATA message


class Format:
    """A topic's message format.

    Parameters
    ----------
    name : str
        The topic's name, e.g. ``vehicle_attitude``.
    fields : sequence of (str, str) or (str, str, int)
        ``(type, name)`` or ``(type, name, length)`` for an array, in order; types are those of
        :data:`TYPES`. The first field must be ``("uint64_t", "timestamp")``.

    Raises
    ------
    ValueError
        An unknown type, a repeated name, no leading timestamp, or a field that does not start
        at a multiple of its element size (reorder the fields by size, as PX4 does).
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, str] | tuple[str, str, int]]) -> None:
        self.name = name
        self.fields: list[tuple[str, str, int]] = []  # (type, name, length; 0 for a scalar)
        codes, offset = ["<"], 0
        for spec in fields:
            ftype, fname, length = (*spec, 0) if len(spec) == 2 else spec
            if ftype not in TYPES:
                raise ValueError(f"{name}.{fname}: unknown ULog type {ftype!r}")
            if any(f[1] == fname for f in self.fields):
                raise ValueError(f"{name}: field {fname!r} given twice")
            code, size = TYPES[ftype]
            if offset % size:
                raise ValueError(f"{name}.{fname}: {ftype} at byte {offset} is not aligned")
            codes.append(f"{length}{code}" if length else code)
            offset += size * max(length, 1)
            self.fields.append((ftype, fname, int(length)))
        if not self.fields or self.fields[0][:2] != ("uint64_t", "timestamp"):
            raise ValueError(f"{name}: the first field must be uint64_t timestamp")
        self.struct = struct.Struct("".join(codes))
        self._defaults = {fname: [0] * length if length else 0 for _, fname, length in self.fields}
        get = operator.itemgetter(*self._defaults)
        self._getter = get if len(self._defaults) > 1 else lambda d: (get(d),)
        self._arrays = any(length for _, _, length in self.fields)

    def text(self) -> str:
        """The FORMAT message's text, ``name:type field;type[n] field;...``.

        Returns
        -------
        str
            As the spec writes it.
        """
        parts = [f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in self.fields]
        return f"{self.name}:{''.join(parts)}"

    def flatten(self, values: Mapping[str, Any]) -> Sequence[Any]:
        """The values of one sample in field order, arrays expanded; missing fields are 0.

        Parameters
        ----------
        values : mapping of str to value
            Field name to value (a sequence of the field's length for an array).

        Returns
        -------
        sequence
            What :attr:`struct` packs.

        Raises
        ------
        ValueError
            A name that is not a field, or an array of the wrong length.
        """
        merged = {**self._defaults, **values}
        if len(merged) != len(self._defaults):
            unknown = sorted(values.keys() - self._defaults.keys())
            raise ValueError(f"{self.name}: no field {unknown[0]!r}")
        ordered = self._getter(merged)
        if not self._arrays:
            return ordered
        flat: list[Any] = []
        for v, (_, fname, length) in zip(ordered, self.fields):
            if length:
                if len(v) != length:
                    raise ValueError(f"{self.name}.{fname}: {len(v)} values for {length}")
                flat.extend(v)
            else:
                flat.append(v)
        return flat


def _info_payload(key: str, value: str | int | float) -> bytes:
    """An INFO or PARAMETER payload: key length, ``"type name"`` key, value."""
    if isinstance(value, str):
        data = value.encode()
        typed = f"char[{len(data)}] {key}"
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key}: an INFO value is a str, int or float, got {value!r}")
    elif isinstance(value, int):
        typed, data = f"int32_t {key}", struct.pack("<i", value)
    else:
        typed, data = f"float {key}", struct.pack("<f", value)
    k = typed.encode()
    if len(k) > 255:
        raise ValueError(f"{key}: key too long for ULog")
    return bytes([len(k)]) + k + data


class Topic:
    """One subscription of an open log (:meth:`ULogWriter.subscribe`): a topic instance that
    samples are written to.

    Parameters
    ----------
    writer : ULogWriter
        The open log the samples go to.
    fmt : Format
        The topic's format (its fields and their order on the file).
    msg_id : int
        The subscription's message id (uint16) of its ADD_LOGGED_MSG, stamped on each sample.
    """

    def __init__(self, writer: ULogWriter, fmt: Format, msg_id: int) -> None:
        self._writer = writer
        self.format = fmt
        self.msg_id = msg_id
        self._pack = struct.Struct(_DATA_HEAD + fmt.struct.format[1:]).pack
        self._head = (2 + fmt.struct.size, _DATA[0], msg_id)

    def write(self, **values: Any) -> None:
        """Append one sample.

        Parameters
        ----------
        **values
            Field values by name (``timestamp`` in µs of the log's clock); missing fields
            are 0.
        """
        self._writer.append(self._pack(*self._head, *self.format.flatten(values)))


class ULogWriter:
    """A ULog file being written (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The file (created or replaced).
    timestamp_us : int
        The log's start, µs of the clock its samples are stamped with.
    formats : iterable of Format
        Every topic the log may hold.
    info : mapping of str to str, int or float
        INFO messages (``sys_name``, ``ver_hw``, ...): ``char[n]``, ``int32_t`` or ``float``.
    params : mapping of str to int or float
        Parameters at the start (PARAMETER messages: ``int32_t`` or ``float``).

    Raises
    ------
    OSError
        The file cannot be written.
    """

    def __init__(self, path: str | Path, timestamp_us: int, formats: Iterable[Format],
                 info: Mapping[str, str | int | float] | None = None,
                 params: Mapping[str, int | float] | None = None) -> None:
        self.path = Path(path)
        self.formats = {f.name: f for f in formats}
        self._topics: list[Topic] = []
        self._f = self.path.open("wb", buffering=1 << 16)
        self.bytes_written = 0
        self.append(MAGIC + bytes([VERSION]) + struct.pack("<Q", int(timestamp_us)))
        # FLAG_BITS: no compatible or incompatible flags, no appended data
        self._message(_FLAG_BITS, bytes(16) + struct.pack("<3Q", 0, 0, 0))
        for fmt in self.formats.values():
            self._message(_FORMAT, fmt.text().encode())
        for key, value in (info or {}).items():
            self._message(_INFO, _info_payload(key, value))
        for name, value in (params or {}).items():
            self._message(_PARAMETER, _info_payload(name, _param(name, value)))

    @property
    def closed(self) -> bool:
        """The file is closed."""
        return self._f.closed

    def append(self, data: bytes) -> None:
        """Append bytes that are whole messages (or the header) to the file.

        Parameters
        ----------
        data : bytes
            Whole ULog messages (or the file header), written as they are; counted in
            :attr:`bytes_written`.
        """
        self._f.write(data)
        self.bytes_written += len(data)

    def _message(self, kind: bytes, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ValueError("ULog message over 65535 bytes")
        self.append(_HEADER.pack(len(payload), kind[0]) + payload)

    def subscribe(self, name: str, multi_id: int = 0) -> Topic:
        """Subscribe to a topic instance (an ADD_LOGGED_MSG message).

        Parameters
        ----------
        name : str
            A topic of ``formats``.
        multi_id : int
            The instance (0 for the first).

        Returns
        -------
        Topic
            Where its samples are written.
        """
        topic = Topic(self, self.formats[name], len(self._topics))
        self._message(_ADD_LOGGED, struct.pack("<BH", multi_id, topic.msg_id) + name.encode())
        self._topics.append(topic)
        return topic

    def parameter(self, name: str, value: int | float) -> None:
        """A parameter changed (a PARAMETER message in the data section).

        Parameters
        ----------
        name : str
            The parameter.
        value : int or float
            Its new value (``int32_t`` for an int, ``float`` otherwise).
        """
        self._message(_PARAMETER, _info_payload(name, _param(name, value)))

    def close(self) -> None:
        """Flush and close the file."""
        if not self._f.closed:
            self._f.close()


def _param(name: str, value: int | float) -> int | float:
    """A parameter's value as ULog holds it: a finite float or a 32-bit int."""
    if isinstance(value, int) and not isinstance(value, bool):
        if not -2**31 <= value < 2**31:
            raise ValueError(f"{name}: {value} does not fit an int32_t parameter")
        return value
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: parameter value {value} is not finite")
    return value

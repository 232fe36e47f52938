"""mavwire.codec against pymavlink: the same frames byte for byte, the same decoded fields, and
every frame it does not take (other types, MAVLink 1, signed, torn, corrupt) left to pymavlink."""

from __future__ import annotations

import math
import os
import random
import struct
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from mavwire.codec import (  # noqa: E402
    PER_STEP_TYPES,
    PYMAVLINK_VERSIONS,
    Codec,
    PymavlinkMismatchError,
    pymavlink_version,
    record_type,
)
from offboard.flight.link import CODEC as CLIENT_CODEC  # noqa: E402
from sim_bridge.link import CODEC as SIM_CODEC  # noqa: E402

CLASSES = sorted({*CLIENT_CODEC.classes, *SIM_CODEC.classes}, key=lambda c: c.msgname)
CODEC = Codec(CLASSES)
_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
               "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
               "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1)}
_SPECIAL = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-40, 3.4e38]


def _value(rng: random.Random, ftype: str, zero: bool) -> float | int:
    if zero:
        return 0 if ftype in _INT_RANGES else 0.0
    if ftype in _INT_RANGES:
        return rng.randint(*_INT_RANGES[ftype])
    return rng.choice(_SPECIAL) if rng.random() < 0.2 else rng.uniform(-1e4, 1e4)


def random_message(cls: type, rng: random.Random) -> mav.MAVLink_message:
    """An instance of ``cls`` with random field values; now and then a zero tail (MAVLink 2
    then cuts the payload short)."""
    zero_from = rng.randrange(len(cls.fieldnames) + 1) if rng.random() < 0.3 else 10**6
    args = []
    for i, ftype in enumerate(cls.fieldtypes):
        n = cls.array_lengths[cls.orders[i]]
        zero = cls.orders[i] >= zero_from
        args.append([_value(rng, ftype, zero) for _ in range(n)] if n else
                    _value(rng, ftype, zero))
    return cls(*args)


def encoder(rng: random.Random) -> mav.MAVLink:
    enc = mav.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(0, 255))
    enc.seq = rng.randint(0, 255)
    return enc


def same(a: object, b: object) -> bool:
    """Equal field values, NaN equal to NaN, arrays compared element by element."""
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(same, a, b))
    return a == b or (a != a and b != b)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.msgname)
def test_frames_are_pymavlinks_byte_for_byte(cls: type) -> None:
    rng = random.Random(cls.id)
    cut = 0
    for _ in range(300):
        msg, enc = random_message(cls, rng), encoder(rng)
        frame = CODEC.pack(msg, enc)
        assert frame == msg.pack(enc)
        cut += frame[1] < cls.unpacker.size
    assert cut > 0  # some payloads had their zero tail cut


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.msgname)
def test_records_pack_as_the_messages_they_hold(cls: type) -> None:
    rng = random.Random(cls.id + 2)
    for _ in range(100):
        msg, enc = random_message(cls, rng), encoder(rng)
        rec = record_type(cls)(*(getattr(msg, n) for n in cls.fieldnames))
        assert CODEC.pack(rec, enc) == msg.pack(enc)
    key = bytes(range(32))  # a signing link: pymavlink packs the record's message
    enc.signing.secret_key, enc.signing.sign_outgoing, enc.signing.timestamp = key, True, 5
    rx = mav.MAVLink(None)
    rx.signing.secret_key = key
    got = rx.decode(bytearray(CODEC.pack(rec, enc)))
    want = CODEC.decode(msg.pack(mav.MAVLink(None, 1, 1)))  # the same values, through float32
    assert all(same(getattr(got, n), getattr(want, n)) for n in cls.fieldnames)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.msgname)
def test_records_hold_what_pymavlink_decodes(cls: type) -> None:
    rng = random.Random(cls.id + 1)
    parser = mav.MAVLink(None)
    for _ in range(300):
        msg, enc = random_message(cls, rng), encoder(rng)
        frame = msg.pack(enc)
        rec, ref = CODEC.decode(frame), parser.decode(bytearray(frame))
        assert rec.get_type() == ref.get_type() == cls.msgname
        assert rec.get_msgId() == cls.id
        assert (rec.get_srcSystem(), rec.get_srcComponent(), rec.get_seq()) == (
            ref.get_srcSystem(), ref.get_srcComponent(), ref.get_seq())
        for name in cls.fieldnames:
            assert same(getattr(rec, name), getattr(ref, name)), name


def _frame(msg_id: int, payload: bytes, crc_extra: int, flags: int = 0) -> bytes:
    """A MAVLink 2 frame with a right checksum around any payload."""
    body = struct.pack("<BBBBBBHB", len(payload), flags, 0, 9, 1, 1, msg_id & 0xFFFF,
                       msg_id >> 16) + payload
    crc = mav.x25crc(body)
    crc.accumulate(bytes((crc_extra,)))
    return b"\xfd" + body + struct.pack("<H", crc.crc)


def test_short_and_long_payloads_as_pymavlink_reads_them() -> None:
    cls = mav.MAVLink_odometry_message
    full = random_message(cls, random.Random(3)).pack(mav.MAVLink(None, 1, 1))[10:-2]
    parser = mav.MAVLink(None)
    for payload in (full[:40], full + b"\x07\x08\x09"):  # a cut tail; a newer sender's fields
        frame = _frame(cls.id, payload, cls.crc_extra)
        rec, ref = CODEC.decode(frame), parser.decode(bytearray(frame))
        assert all(same(getattr(rec, n), getattr(ref, n)) for n in cls.fieldnames)


def test_what_it_does_not_take_is_left_to_pymavlink() -> None:
    cls = mav.MAVLink_set_actuator_control_target_message
    good = cls(1, 0, 1, 1, [0.5] * 8).pack(mav.MAVLink(None, 1, 1))
    assert CODEC.decode(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    torn = good[:-3]
    signed = _frame(cls.id, good[10:-2], cls.crc_extra, flags=mav.MAVLINK_IFLAG_SIGNED) + bytes(13)
    heartbeat = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav.MAVLink(None, 1, 1))
    v1 = mav.MAVLink_set_actuator_control_target_message(1, 0, 1, 1, [0.5] * 8).pack(
        mav.MAVLink(None, 1, 1), force_mavlink1=True)
    unknown = _frame(0xABCDE, b"\x01\x02", 0)
    for frame in (bad_crc, torn, signed, heartbeat, v1, unknown, b"", b"\xfd", good + b"\x00"):
        assert CODEC.decode(frame) is None


def test_a_signing_link_packs_through_pymavlink() -> None:
    key = bytes(range(32))
    enc = mav.MAVLink(None, 1, 1)
    enc.signing.secret_key, enc.signing.sign_outgoing = key, True
    enc.signing.timestamp = 1000
    frame = CODEC.pack(mav.MAVLink_set_actuator_control_target_message(1, 0, 1, 1, [0.5] * 8),
                       enc)
    assert frame[2] & mav.MAVLINK_IFLAG_SIGNED
    rx = mav.MAVLink(None)
    rx.signing.secret_key = key
    assert rx.decode(bytearray(frame)).get_type() == "SET_ACTUATOR_CONTROL_TARGET"


def test_only_the_per_step_types_are_taken() -> None:
    assert {cls.msgname for cls in CLASSES} == set(PER_STEP_TYPES)
    for cls in (mav.MAVLink_statustext_message, mav.MAVLink_attitude_message):
        with pytest.raises(ValueError, match="not a per-step message type"):
            Codec([cls])


def test_the_emulator_verifies_signatures_whatever_the_type() -> None:
    from sim_bridge.link import Endpoint

    key = bytes(range(32))
    ep = Endpoint("test", 0, 9, 1, signing_key=key)
    try:
        msg = mav.MAVLink_set_actuator_control_target_message(1, 0, 1, 1, [0.5] * 8)
        assert ep._parse(msg.pack(mav.MAVLink(None, 255, 190))) == []  # unsigned: refused
        signer = mav.MAVLink(None, 255, 190)
        signer.signing.secret_key, signer.signing.sign_outgoing = key, True
        signer.signing.timestamp = ep._parser.signing.timestamp + 1
        [got] = ep._parse(msg.pack(signer))
        assert got.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and got.controls[0] == 0.5
        assert ep.counters.bad_signature + ep.counters.bad_data >= 1
    finally:
        ep.close()


def test_skipped_fields_are_none_and_the_rest_as_pymavlink_decodes() -> None:
    cls = mav.MAVLink_odometry_message
    codec = Codec([cls], skip={cls: ("pose_covariance", "velocity_covariance")})
    rng = random.Random(11)
    for _ in range(200):
        msg = random_message(cls, rng)
        frame = bytes(msg.pack(encoder(rng)))
        want = mav.MAVLink(None).decode(bytearray(frame))
        got = codec.decode(frame)
        assert got.pose_covariance is None and got.velocity_covariance is None
        for name in cls.fieldnames:
            if "covariance" not in name:
                assert same(getattr(got, name), getattr(want, name)), name
        assert codec.pack(msg, mav.MAVLink(None, 1, 1)) == CODEC.pack(msg, mav.MAVLink(None, 1, 1))
    with pytest.raises(ValueError, match="no fields"):
        Codec([cls], skip={cls: ("covariance",)})


def test_the_pyproject_range_is_the_codecs() -> None:
    """pyproject.toml requires the pymavlink versions the codec is tested with."""
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert f'"pymavlink{PYMAVLINK_VERSIONS}"' in pyproject


def _assert_mismatch(excinfo: pytest.ExceptionInfo) -> None:
    text = str(excinfo.value)
    assert "\n" not in text and f"pymavlink {pymavlink_version()} " in text
    assert PYMAVLINK_VERSIONS in text


@pytest.mark.parametrize("name", ["unpacker", "orders", "lengths", "array_lengths",
                                  "crc_extra"])
def test_a_missing_internal_is_one_line_naming_pymavlinks_version(name: str) -> None:
    cls = mav.MAVLink_odometry_message
    kept = ("msgname", "id", "crc_extra", "fieldnames", "fieldtypes", "unpacker", "orders",
            "lengths", "array_lengths")
    changed = type(cls.__name__, (), {"__module__": cls.__module__,
                                      **{a: getattr(cls, a) for a in kept if a != name}})
    with pytest.raises(PymavlinkMismatchError, match=f"has no {name} in ODOMETRY") as excinfo:
        Codec([changed])
    _assert_mismatch(excinfo)


def test_a_changed_layout_or_checksum_is_one_line_naming_pymavlinks_version(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import mavwire.codec

    cls = mav.MAVLink_odometry_message
    reordered = type(cls.__name__, (cls,), {"orders": [*cls.orders[1:], cls.orders[0]]})
    other_extra = type(cls.__name__, (cls,), {"crc_extra": 256})
    for changed in (reordered, other_extra):
        with pytest.raises(PymavlinkMismatchError) as excinfo:
            Codec([changed])
        _assert_mismatch(excinfo)
    monkeypatch.setattr(mavwire.codec, "_MCRF4XX", lambda data, crc: 0)  # another checksum
    with pytest.raises(PymavlinkMismatchError, match="frames ODOMETRY otherwise") as excinfo:
        Codec([cls])
    _assert_mismatch(excinfo)
    monkeypatch.setattr(mavwire.codec, "_MCRF4XX", None)  # no fastcrc
    with pytest.raises(PymavlinkMismatchError, match="mcrf4xx") as excinfo:
        Codec([cls])
    _assert_mismatch(excinfo)

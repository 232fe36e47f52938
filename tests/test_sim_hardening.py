"""``sls sim`` under a lossy link, a second sender, a busy machine and bad input.

Link impairment (seeded loss, delay, jitter, duplication, reordering), peer latching, signing
that refuses replays on the same link, on the other link and after a restart, a lockstep clock
that waits for a slow controller, telemetry saturated to its fields' ranges, the command line's
numbers checked, non-finite motor commands held then failed safe, and the offboard-loss action
per ``COM_OBL_RC_ACT``. Simulators run as their own processes on instances 60-69 (loopback
ports 14580+N, 14540+N, 18570+N, and 18670+N for the GCS link's far end), each always stopped.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import stop_process

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from airframe import load_airframe  # noqa: E402
from mavwire.keyfile import KeyFileError, read_key_file  # noqa: E402
from mavwire.px4 import HOLD, LAND, MAIN_OFFBOARD, OFFBOARD, RTL  # noqa: E402
from sim_bridge.autopilot import Autopilot, StartOptions, param_float_to_int  # noqa: E402
from sim_bridge.cli import main  # noqa: E402
from sim_bridge.impair import Impairment, ImpairSpec, parse_spec  # noqa: E402
from sim_bridge.link import Endpoint  # noqa: E402
from sim_bridge.runner import SimRunner  # noqa: E402
from sim_bridge.snapshot import TELEMETRY_CLAMPS  # noqa: E402
from sim_bridge.streams import StreamTable  # noqa: E402
from sim_bridge.telemetry import ENCODERS, PAYLOAD_COMPID, global_position_int  # noqa: E402

AF = load_airframe(None)
TICK = 1 / 250
HOST = "127.0.0.1"
PURE_TICK = 0x0DFF
HOLD_POS = 0x0DF8


def ports(instance: int) -> dict[str, int]:
    """The loopback ports of instance ``instance`` (the GCS link sent to 18670 + N)."""
    return {"offboard": 14580 + instance, "client": 14540 + instance,
            "gcs": 18570 + instance, "gcs_client": 18670 + instance}


@contextmanager
def sim(instance: int, *args: str, gcs: bool = False) -> Iterator[subprocess.Popen]:
    """``sls sim --instance N ARGS`` (no GCS link unless ``gcs``); always stopped."""
    extra = ["--gcs-remote", str(ports(instance)["gcs_client"])] if gcs else ["--no-gcs"]
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", "--instance", str(instance),
                             "--quiet", *extra, *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        yield proc
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else "exited"
    finally:
        stop_process(proc)


class Client:
    """A pymavlink client on one of the emulator's links (it binds the port the link sends to).

    ``key``: sign everything and accept only signed frames.
    """

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=245,
                                               source_component=190)
        self.mav = self.conn.mav
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.sample_us = 0  # the latest payload tracker ODOMETRY time stamp
        self.samples: list[tuple] = []
        self.texts: list[str] = []
        self.mode = (0, 0)
        self.last: dict[str, object] = {}

    def recv(self, timeout: float):
        if timeout > 0:
            m = self.conn.recv_match(blocking=True, timeout=timeout)
        else:  # what has arrived, without waiting (mavutil's timeout 0 returns at once)
            m = self.conn.recv_match(blocking=False)
        if m is None:
            return None
        kind = m.get_type()
        if kind == "ODOMETRY" and m.get_srcComponent() == PAYLOAD_COMPID:
            if m.time_usec > self.sample_us:
                self.sample_us = m.time_usec
                self.samples.append((m.time_usec, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.mode = ((m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF)
        self.last[kind] = m
        return m

    def wait(self, pred, timeout: float = 5.0, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(0.1)
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out waiting for {what}")

    def heartbeat(self, timeout: float = 10.0):
        return self.wait(lambda m: m.get_type() == "HEARTBEAT", timeout, "a heartbeat")

    def ack(self, command: int, timeout: float = 2.0):
        """The COMMAND_ACK of ``command``, or None."""
        try:
            return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                             timeout, "ack")
        except AssertionError:
            return None

    def command(self, command: int, *params: float, sysid: int) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(sysid, 1, command, 0, *p)
        ack = self.ack(command)
        return None if ack is None else ack.result

    def param(self, name: str, sysid: int) -> float:
        self.mav.param_request_read_send(sysid, 1, name.encode(), -1)
        m = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                      what=f"PARAM_VALUE {name}")
        if m.param_type == mav.MAV_PARAM_TYPE_INT32:
            return param_float_to_int(m.param_value)
        return m.param_value

    def tick(self, sysid: int, stamp_ms: int | None = None, timeout: float = 3.0) -> None:
        """Lockstep: a pure tick stamped with the latest sample's time (as ``sls fly`` stamps
        its commands), then wait for a newer sample."""
        before = self.sample_us
        stamp = self.sample_us // 1000 if stamp_ms is None else stamp_ms
        self.mav.set_position_target_local_ned_send(
            stamp, sysid, 1, mav.MAV_FRAME_LOCAL_NED, PURE_TICK, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        self.wait(lambda m: self.sample_us > before, timeout, "a newer sample")

    def close(self) -> None:
        self.conn.close()


@contextmanager
def client(port: int, key: bytes | None = None) -> Iterator[Client]:
    c = Client(port, key)
    try:
        yield c
    finally:
        c.close()


def sysid_of(instance: int) -> int:
    return instance + 1


# ================================================================ 1. link impairment
def test_impair_specs_parse_and_bad_ones_are_refused() -> None:
    spec, seed = parse_spec("loss=0.2,delay=0.02,jitter=0.005,dup=0.01,reorder=0.05,seed=7")
    assert spec == ImpairSpec(loss=0.2, dup=0.01, reorder=0.05, delay=0.02, jitter=0.005)
    assert seed == 7 and spec.active and not ImpairSpec().active
    for bad in ("loss=2", "loss=-0.1", "delay=11", "jitter=nan", "dup=x", "foo=1", "loss",
                "loss=0.1,loss=0.2", "seed=-1", "seed=1.5"):
        with pytest.raises(ValueError):
            parse_spec(bad)


def _fates(seed: int, n: int, spec: ImpairSpec, interleave: bool = False) -> list:
    imp = Impairment(spec, seed, stream=1)
    out = []
    for k in range(n):
        if interleave and k % 7 == 0:  # a message of another kind, at another moment
            imp.push(("hb", k), key=0, now=k * 1e-3)
        imp.push(("cmd", k), key=(84 << 8) | 190, now=k * 1e-3)
        out += [item for item in imp.pop_due(k * 1e-3 + 10.0) if item[0] == "cmd"]
    return out


def test_impairment_rates_match_and_fates_are_reproducible() -> None:
    spec = ImpairSpec(loss=0.2, dup=0.1, reorder=0.05)
    imp = Impairment(spec, 3, stream=0)
    n = 20000
    got = []
    for k in range(n):
        imp.push(k, key=42, now=0.0)
        got += imp.pop_due(0.0)
    got += imp.pop_due(1e9)
    print(f"\nimpairment of {n}: dropped {imp.dropped}, doubled {imp.duplicated}, reordered "
          f"{imp.reordered}, delivered {len(got)}")
    assert imp.dropped / n == pytest.approx(0.2, abs=0.015)
    assert imp.duplicated / (n - imp.dropped) == pytest.approx(0.1, abs=0.015)
    assert imp.reordered / (n - imp.dropped) == pytest.approx(0.05, abs=0.01)
    late = sum(1 for a, b in zip(got, got[1:]) if b < a)
    assert late == pytest.approx(imp.reordered, rel=0.1)  # each held one comes one later
    a, b = _fates(11, 3000, spec), _fates(11, 3000, spec)
    assert a == b and a != _fates(12, 3000, spec)
    # a heartbeat sent in between shifts no other message's fate
    assert _fates(11, 3000, spec, interleave=True) == a


def test_delay_and_jitter_keep_the_order_in_the_clock_given() -> None:
    imp = Impairment(ImpairSpec(delay=0.02, jitter=0.005), 1, stream=0)
    sent = {}
    got: list[tuple[int, float]] = []
    for k in range(500):
        now = k * 0.004
        imp.push(k, key=1, now=now)
        sent[k] = now
        got += [(item, now) for item in imp.pop_due(now)]
    assert [k for k, _ in got] == sorted(k for k, _ in got)  # order kept
    lags = [t - sent[k] for k, t in got]
    assert min(lags) >= 0.02 - 1e-9 and max(lags) <= 0.025 + 0.004 + 1e-9
    untimed = Impairment(ImpairSpec(delay=5.0), 1, stream=0)
    untimed.push("ack", key=77 << 8, now=0.0, timed=False)  # taken no simulated time
    assert untimed.pop_due(0.0) == ["ack"]


def _impaired_lockstep_run(instance: int, impair: str, ticks: int) -> tuple[list, float]:
    sysid = sysid_of(instance)
    with client(ports(instance)["client"]) as c, \
            sim(instance, "--lockstep", "--start", "airborne", "--gust", "0.5", "--seed", "5",
                "--impair", impair):
        c.heartbeat()
        t0 = time.monotonic()
        for _ in range(ticks):
            c.tick(sysid)
        return c.samples, time.monotonic() - t0


def test_a_lockstep_flight_over_an_impaired_link_is_reproducible() -> None:
    impair = "loss=0.2,delay=0.02,jitter=0.005,dup=0.01,reorder=0.05,seed=3"
    a, wall = _impaired_lockstep_run(60, impair, 400)
    b, _ = _impaired_lockstep_run(60, impair, 400)
    assert a == b  # the same fates, the same simulated history
    stamps = [s[0] for s in a]
    steps = [(y - x) // 4000 for x, y in zip(stamps, stamps[1:])]
    # the first sample after the 20 ms delay (5 ticks) and some jitter; lost ones skipped
    print(f"\nimpaired lockstep: {len(a)} samples in {wall:.1f} s wall, simulated "
          f"{stamps[-1] * 1e-6:.3f} s; ticks between samples: max {max(steps)}, "
          f"{sum(s > 1 for s in steps)} gaps")
    assert stamps[0] >= 4000 and all(s >= 1 for s in steps) and max(steps) > 1


def test_real_time_downlink_delay_is_wall_clock() -> None:
    instance = 61
    with client(ports(instance)["client"]) as c, sim(instance, "--impair-down", "delay=0.3"):
        c.heartbeat()
        t0 = time.monotonic()
        assert c.command(31999, sysid=sysid_of(instance)) == mav.MAV_RESULT_UNSUPPORTED
        assert time.monotonic() - t0 >= 0.3


# ================================================================ 2. peer latching
def test_a_second_sender_does_not_divert_the_telemetry() -> None:
    instance = 62
    sysid = sysid_of(instance)
    p = ports(instance)
    with client(p["client"]) as c, sim(instance):
        c.heartbeat()
        c.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
            other.bind((HOST, 0))
            other.setblocking(False)
            enc = mav.MAVLink(None, srcSystem=250, srcComponent=190)
            frame = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(enc)
            got = 0
            stolen = 0
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.5:  # about 3000 heartbeats from another port
                for _ in range(20):
                    other.sendto(frame, (HOST, p["offboard"]))
                while c.recv(0.0) is not None:
                    got += 1
                try:
                    while other.recv(65535):
                        stolen += 1
                except BlockingIOError:
                    pass
                time.sleep(0.01)
        print(f"\nsecond sender: client received {got} messages in 1.5 s, the other sender "
              f"{stolen} datagrams")
        assert stolen == 0 and got > 100
        assert c.param("SLS_RX_FOREIGN", sysid) > 1000
    # the same address and port again (a restarted client): still the peer
    with client(p["client"]) as c2, sim(instance):
        c2.heartbeat()
        assert c2.command(31999, sysid=sysid) == mav.MAV_RESULT_UNSUPPORTED
        c2.close()
        with client(p["client"]) as c3:
            c3.wait(lambda m: True, what="telemetry")  # sent to the same port: the peer
            assert c3.command(31999, sysid=sysid) == mav.MAV_RESULT_UNSUPPORTED


# ================================================================ 3. signing
KEY = bytes(range(1, 33))


def _key_file(tmp_path: Path, content: bytes, mode: int = 0o600) -> Path:
    path = tmp_path / f"key{len(list(tmp_path.iterdir()))}"
    path.write_bytes(content)
    path.chmod(mode)
    return path


def test_key_files_as_ssh_reads_them(tmp_path: Path) -> None:
    assert read_key_file(_key_file(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    assert read_key_file(_key_file(tmp_path, KEY)) == KEY  # 32 raw bytes
    for content, mode, why in ((KEY.hex().encode(), 0o640, "too open"),
                               (KEY.hex().encode(), 0o604, "too open"),
                               (KEY.hex().encode()[:-2], 0o600, "neither"),
                               (b"zz" * 32, 0o600, "neither"),
                               (bytes(32), 0o600, "all zeros")):
        with pytest.raises(KeyFileError, match=why):
            read_key_file(_key_file(tmp_path, content, mode))
    with pytest.raises(KeyFileError):
        read_key_file(tmp_path / "missing")
    with pytest.raises(KeyFileError, match="regular"):
        read_key_file(tmp_path)


def _signed_command(key: bytes, link_id: int = 0, stamp: int | None = None) -> bytes:
    """A signed COMMAND_LONG 31999 (answered UNSUPPORTED) for system 64 / 65."""
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=191)  # a stream of its own
    enc.signing.secret_key, enc.signing.sign_outgoing = key, True
    enc.signing.link_id = link_id
    enc.signing.timestamp = stamp if stamp is not None else \
        int((time.time() - 1420070400) * 1e5)
    return bytes(mav.MAVLink_command_long_message(0, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
                 .pack(enc))


def _acks(c: Client, frames: list[bytes], port: int) -> int:
    """How many of ``frames``, sent to ``port`` from ``c``'s address (as a replay would come
    from the rightful sender's), got a COMMAND_ACK on ``c`` (within 0.5 s of the last)."""
    for f in frames:
        c.conn.port.sendto(f, (HOST, port))
        time.sleep(0.002)
    got = 0
    deadline = time.monotonic() + 0.5
    while got < len(frames) and time.monotonic() < deadline:
        m = c.recv(0.05)
        got += m is not None and m.get_type() == "COMMAND_ACK" and m.command == 31999
    return got


def test_signing_refuses_unsigned_wrong_key_and_every_replay(tmp_path: Path) -> None:
    instance = 64
    p = ports(instance)
    key_file = _key_file(tmp_path, KEY.hex().encode() + b"\n")
    n = 20
    rates = {}
    with client(p["client"], KEY) as c, client(p["gcs_client"], KEY) as g:
        with sim(instance, "--signing-key", str(key_file), gcs=True):
            for x in (c, g):  # the peers: their clocks set by the simulator's frames
                x.heartbeat()
                x.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                     mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            now = int((time.time() - 1420070400) * 1e5)
            fresh = [_signed_command(KEY, stamp=now + k) for k in range(n)]
            assert _acks(c, fresh, p["offboard"]) == n  # signed: all taken
            rates["unsigned"] = _acks(c, [bytes(mav.MAVLink_command_long_message(
                0, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav.MAVLink(None, 245, 190)))] * n,
                p["offboard"])
            rates["wrong key"] = _acks(c, [_signed_command(bytes(32 * [7]))
                                                for _ in range(n)], p["offboard"])
            rates["replayed, same link"] = _acks(c, fresh, p["offboard"])
            rates["replayed, other link"] = _acks(g, fresh, p["gcs"])
            # a forged frame with a far-future stamp must not lock the rightful sender out
            _acks(c, [_signed_command(bytes(32 * [9]), stamp=1 << 46)], p["offboard"])
            assert _acks(c, [_signed_command(KEY)], p["offboard"]) == 1
        with sim(instance, "--signing-key", str(key_file), gcs=True):  # restarted
            c.heartbeat()
            c.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                 0, 0, 4)
            rates["replayed, after a restart"] = _acks(c, fresh, p["offboard"])
            assert _acks(c, [_signed_command(KEY)], p["offboard"]) == 1
    print("\nsigning, accepted of", n, rates)
    assert rates == dict.fromkeys(rates, 0)


def test_a_hex_key_on_the_command_line_still_works_with_a_warning() -> None:
    instance = 65
    r = subprocess.run([sys.executable, "-m", "sim_bridge", "--instance", str(instance),
                        "--no-gcs", "--duration", "0.05", "--signing-key", KEY.hex()],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "warning: a signing key on the command line shows in ps" in r.stderr
    assert KEY.hex() not in r.stderr


# ================================================================ 4. a lockstep clock that waits
def _hog(seconds: float) -> list[subprocess.Popen]:
    """One process spinning on each core for at most ``seconds``."""
    spin = f"import time\nend = time.time() + {seconds}\nwhile time.time() < end:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(os.cpu_count() or 2)]


def _slow_controller_run(instance: int, hog: bool) -> list[tuple]:
    """A lockstep flight whose controller stalls 0.5 s (past the old 0.2 s grace) three times
    and repeats two of its commands, as a client does when an answer is late."""
    sysid = sysid_of(instance)
    hogs = _hog(20.0) if hog else []
    try:
        with client(ports(instance)["client"]) as c, \
                sim(instance, "--lockstep", "--start", "airborne", "--gust", "0.5",
                    "--seed", "9"):
            c.heartbeat()
            for k in range(500):
                if k in (100, 250, 400):
                    time.sleep(0.5)
                if k in (150, 300):  # the same command twice: the second is a repeat
                    c.mav.set_position_target_local_ned_send(
                        c.sample_us // 1000, sysid, 1, mav.MAV_FRAME_LOCAL_NED, PURE_TICK,
                        0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
                c.tick(sysid, timeout=10.0)
            repeats = c.param("SLS_RX_REPEAT", sysid)
        assert repeats == 2
        return c.samples
    finally:
        for p in hogs:
            p.kill()
            p.wait()


def test_lockstep_waits_for_a_slow_controller_beside_a_cpu_hog() -> None:
    a = _slow_controller_run(66, hog=False)
    b = _slow_controller_run(66, hog=True)
    assert [s[0] for s in a] == [4000 * (k + 1) for k in range(500)]  # one tick per command
    assert a == b  # sample by sample


# ================================================================ 5. numbers out and in
def test_every_telemetry_field_saturates_instead_of_failing() -> None:
    from sim_bridge.link import CODEC

    ap = Autopilot(AF, sysid=3, tick=TICK, options=StartOptions("airborne", 10000.0))
    ap._terminate()  # flight termination 10 km up: a free fall past 327.67 m/s
    before = TELEMETRY_CLAMPS.count
    enc = mav.MAVLink(None, 3, 1)
    for k in range(int(60.0 / TICK)):
        ap.tick()
        if k % 250 == 0:
            snap = ap.snapshot()
            for _, _, encode in ENCODERS.values():
                CODEC.pack(encode(snap), enc)  # never a struct.error
    assert ap.plant.vehicle_velocity()[2] > 330.0 or ap.landed
    assert TELEMETRY_CLAMPS.count > before
    snap = ap.snapshot()
    snap.velocity = (1e6, -1e6, math.nan)
    snap.position = (1e12, -1e12, math.nan)
    snap.quat = (math.nan,) * 4
    m = global_position_int(snap)
    assert (m.vx, m.vy, m.vz) == (32767, -32768, 0)
    assert m.hdg == 65535 and m.alt == 0 and m.lat == 2**31 - 1
    for _, _, encode in ENCODERS.values():
        CODEC.pack(encode(snap), enc)


def test_a_vehicle_blown_past_the_int16_range_keeps_its_link_and_says_so() -> None:
    instance = 67
    sysid = sysid_of(instance)
    with client(ports(instance)["client"]) as c, \
            sim(instance, "--lockstep", "--start", "airborne", "--wind", "1e3,0,0"):
        c.heartbeat()
        for _ in range(500):  # 2 s at 568 m/s²
            c.tick(sysid)
        deadline = time.monotonic() + 3.0
        while not any("saturated" in t for t in c.texts) and time.monotonic() < deadline:
            c.tick(sysid)
        assert any("saturated" in t for t in c.texts)
        assert c.param("SLS_TX_CLAMPED", sysid) > 0
        assert c.last["ODOMETRY"].vx > 1000.0  # float fields carry the value itself


def test_a_diverging_simulation_stops_with_one_line_naming_the_cause(
        capsys: pytest.CaptureFixture) -> None:
    ap = Autopilot(AF, sysid=3, tick=TICK, options=StartOptions("airborne", wind=(1e8, 0, 0)))
    ep = Endpoint("offboard", 0, 9, 3)
    try:
        runner = SimRunner(ap, [(ep, StreamTable("offboard", TICK))], lockstep=False,
                           grace=2.0, duration=5.0)
        assert runner.run() == 1
    finally:
        ep.close()
    assert "diverged" in runner.failure and "--wind" in runner.failure
    assert "\n" not in runner.failure


BAD_ARGUMENTS = [
    (["--wind", "1e8,0,0"], "--wind"), (["--wind", "0,0,nan"], "--wind"),
    (["--gust", "1e4"], "--gust"), (["--gust", "-1"], "--gust"),
    (["--heading", "1e300"], "--heading"), (["--heading", "inf"], "--heading"),
    (["--seed", "-1"], "--seed"), (["--seed", str(2**40)], "--seed"), (["--seed", "x"], "--seed"),
    (["--physics-rate", "1e9"], "--physics-rate"), (["--physics-rate", "500"], "--physics-rate"),
    (["--rate", "5"], "--rate"), (["--rate", "nan"], "--rate"),
    (["--duration", "1e300"], "--duration"), (["--duration", "-1"], "--duration"),
    (["--grace", "0"], "--grace"), (["--grace", "100"], "--grace"),
    (["--altitude", "0"], "--altitude"), (["--altitude", "2e4"], "--altitude"),
    (["--position", "2e4,0"], "--position"), (["--position", "1"], "--position"),
    (["--instance", "101"], "--instance"), (["--instance", "x"], "--instance"),
    (["--sysid", "0"], "--sysid"), (["--offboard-port", "70000"], "--offboard-port"),
    (["--gcs-remote", "0"], "--gcs-remote"),
    (["--impair", "loss=2"], "--impair"), (["--impair-up", "delay=nan"], "--impair-up"),
    (["--impair-down", "bogus=1"], "--impair-down"),
    (["--signing-key", "/nonexistent/key"], "--signing-key"),
    (["--signing-key", "abc"], "--signing-key"),
    (["--sitl", "--impair", "loss=0.1"], "--impair"),
    (["--start", "sideways"], "--start"),
]


@pytest.mark.parametrize("args, option", BAD_ARGUMENTS)
def test_every_bad_number_gives_one_line_naming_the_option(
        args: list[str], option: str, capsys: pytest.CaptureFixture) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sls sim: error:") and option in err, err


def test_an_open_key_file_is_refused_naming_the_option(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    path = _key_file(tmp_path, KEY.hex().encode(), 0o644)
    assert main(["--signing-key", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--signing-key" in err and "too open" in err
    assert KEY.hex() not in err


# ================================================================ 6. non-finite motor commands
class Vehicle:
    """An airborne :class:`Autopilot` driven in-process, messages handed over before ticks."""

    def __init__(self) -> None:
        self.ap = Autopilot(AF, sysid=3, tick=TICK, options=StartOptions("airborne", 3.0))
        self.streams = StreamTable("offboard", TICK)
        self.hover = [float(w) for w in self.ap.plant.state.motors]

    def send(self, msg) -> list:
        return [m for m, _ in self.ap.handle(msg, self.streams)]

    def fly(self, seconds: float, msg=None) -> None:
        for _ in range(round(seconds / TICK)):
            if msg is not None:
                self.send(msg)
            self.ap.tick()

    def motors(self, w: list[float]):
        return mav.MAVLink_set_actuator_control_target_message(0, 0, 3, 1, [*w, 0, 0, 0, 0])

    def offboard(self, msg) -> None:
        self.fly(1.2, msg)
        ack = self.send(mav.MAVLink_command_long_message(3, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1,
                                                         MAIN_OFFBOARD, 0, 0, 0, 0, 0))
        assert ack[0].result == mav.MAV_RESULT_ACCEPTED and self.ap.mode == OFFBOARD

    def texts(self, part: str) -> int:
        return sum(part in text for _, text in self.ap.statustext)


def test_a_non_finite_motor_command_holds_the_last_one_then_fails_safe() -> None:
    v = Vehicle()
    good = v.motors(v.hover)
    v.offboard(good)
    v.fly(0.2, good)
    z0 = float(v.ap.plant.vehicle_position()[2])
    bad = v.motors([math.nan, v.hover[1], math.inf, v.hover[3]])
    v.fly(0.08, bad)  # 20 ticks, within the 0.1 s hold: the last good command flies on
    vz = float(v.ap.plant.vehicle_velocity()[2])
    dz = float(v.ap.plant.vehicle_position()[2]) - z0
    print(f"\nnon-finite motor commands for 80 ms: vz {vz:+.3f} m/s, dz {100 * dz:+.2f} cm")
    assert abs(vz) < 0.05 and abs(dz) < 0.01 and v.ap.mode == OFFBOARD
    assert v.ap.counters["act_nonfinite"] == 20 and v.texts("not finite") == 1
    v.fly(0.5, good)  # a good one clears it
    assert v.ap.mode == OFFBOARD
    t_bad = v.ap.t
    for _ in range(100):
        v.send(bad)
        v.ap.tick()
        if v.ap.mode != OFFBOARD:
            break
    print(f"non-finite motor commands: failsafe {1e3 * (v.ap.t - t_bad):.0f} ms after the "
          f"first, mode {v.ap.mode}")
    assert v.ap.mode == LAND and v.ap.failsafe  # COM_OBL_RC_ACT 4
    assert v.ap.t - t_bad == pytest.approx(0.1, abs=TICK + 1e-9)
    assert v.texts("Failsafe: offboard motor commands not finite") == 1


# ================================================================ malformed datagrams
def test_malformed_datagrams_on_both_ports_cost_nothing() -> None:
    bench = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_malformed.py"
    r = subprocess.run([sys.executable, str(bench), "--count", "2000", "--instance", "69"],
                       capture_output=True, text=True, timeout=120)
    print("\n" + r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "answers a command after it: True" in r.stdout and "Traceback" not in r.stderr


# ================================================================ offboard loss per COM_OBL_RC_ACT
OBL_EXPECTED = {0: RTL, 1: RTL, 2: RTL, 3: RTL, 4: LAND, 5: HOLD, 6: OFFBOARD, 7: HOLD}


@pytest.mark.parametrize("action", range(8))
def test_offboard_loss_per_com_obl_rc_act(action: int) -> None:
    v = Vehicle()
    v.ap.params["COM_OBL_RC_ACT"].value = action
    x, y, z = (float(c) for c in v.ap.plant.vehicle_position())
    away = mav.MAVLink_set_position_target_local_ned_message(
        0, 3, 1, mav.MAV_FRAME_LOCAL_NED, HOLD_POS, x + 3.0, y, z, 0, 0, 0, 0, 0, 0, 0, 0)
    v.offboard(away)
    v.fly(4.0, away)  # 3 m from home
    t_last = v.ap.t
    while v.ap.mode == OFFBOARD and v.ap.armed and v.ap.t - t_last < 3.0:
        v.ap.tick()
    t_fs = v.ap.t - t_last
    mode = v.ap.mode
    for _ in range(round(40.0 / TICK)):  # what it does next
        v.ap.tick()
        if not v.ap.armed and v.ap.landed:
            break
    p = [float(c) for c in v.ap.plant.vehicle_position()]
    print(f"\nCOM_OBL_RC_ACT {action}: failsafe {t_fs:.3f} s after the last setpoint, mode "
          f"{mode}, then after {v.ap.t - t_last:.1f} s: armed {v.ap.armed}, landed "
          f"{v.ap.landed}, at {p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f} m")
    assert t_fs == pytest.approx(1.0, abs=TICK + 1e-9)
    assert mode == OBL_EXPECTED[action]
    if action in (0, 1, 2, 3):  # Return: home, then land there
        assert v.ap.landed and not v.ap.armed and math.hypot(p[0], p[1]) < 0.6
    elif action == 4:  # Land where it is
        assert v.ap.landed and not v.ap.armed and p[0] == pytest.approx(x + 3.0, abs=0.5)
    elif action == 5:  # Hold in the air
        assert v.ap.armed and not v.ap.landed
    else:  # 6 Terminate, 7 Disarm: motors off, it falls
        assert not v.ap.armed and v.ap.landed

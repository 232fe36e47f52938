"""``sls fly`` on a bad link, beside strangers, with bad input, with a wrong cable length.

Each flight is ``sls sim`` (instance 50–59, loopback) in its own process and ``sls fly
--connect`` in another, sometimes with a small UDP relay in between (:class:`Relay`) that drops
or strips datagrams and frames; all of it bounded in time, every process started here stopped.

- a lossy link: 20 % of the datagrams lost each way (the simulator's own seeded ``--impair``
  in lockstep; the relay at random in real time): the flight completes, the stream of
  setpoints never pauses for a command, commands are retried with backoff;
- strangers: a second vehicle and a ground station on the client's port (heartbeats, ODOMETRY,
  COMMAND_ACKs) change nothing; ACKs count only from the addressed component of the
  autopilot's system, addressed to the client, and a copied ACK does not count twice;
- stale sources: the vehicle's ODOMETRY or the load's stops mid-flight: the flight is aborted
  with that reason and the autopilot lands; a few lost heartbeats in a row do not abort;
- the outcome in ``summary.json`` matches the exit status (an abort that lands is ``aborted``);
- signing: ``--signing-key FILE`` flies against a signing simulator, the key never shows;
- bad numbers on the command line: one line naming the option, exit 2;
- a cable 10 % shorter or longer than the airframe file says: the take-off still ends.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from conftest import stop_process

from offboard.flight.link import UdpLink, mavlink
from offboard.flight.log import FlightLog, read_log
from offboard.flight.tlog import read_tlog

ROOT = Path(__file__).parents[1]
OFFBOARD_BIND = 14580  # sls sim --instance N binds 14580 + N
ODOMETRY_ID, HEARTBEAT_ID = 331, 0
AUTOPILOT, PAYLOAD = 1, 197
FLIGHT_TIMEOUT_S = 240.0
Filter = Callable[[bytes], bytes | None]


# --------------------------------------------------------------------------- helpers
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _sim(tmp: Path, instance: int, remote_port: int, *args: str) -> Iterator[subprocess.Popen]:
    """``sls sim --instance N`` sending to ``remote_port`` on loopback."""
    log = (tmp / f"sim{instance}.log").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge", "--instance", str(instance), "--offboard-remote",
         str(remote_port), "--no-gcs", "--quiet", *args],
        stdin=subprocess.DEVNULL, stdout=log, stderr=log, cwd=ROOT)
    try:
        yield proc
    finally:
        stop_process(proc)
        log.close()


def _fly(out: Path, *args: str, port: int | None = None,
         timeout: float = FLIGHT_TIMEOUT_S) -> subprocess.CompletedProcess:
    """``sls fly`` (``--connect udpin://127.0.0.1:port`` when a port is given)."""
    connect = ["--connect", f"udpin://127.0.0.1:{port}"] if port is not None else []
    cmd = [sys.executable, "-m", "offboard", "fly", "--out", str(out), "--no-plots", *connect,
           *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _frames(data: bytes) -> list[tuple[int, int, int, bytes]]:
    """(message id, system, component, frame) of each MAVLink 2 frame of a datagram."""
    out, i = [], 0
    while i + 12 <= len(data) and data[i] == 0xFD:
        end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        out.append((data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i + 5],
                    data[i + 6], data[i:end]))
        i = end
    return out


def _payload(frame: bytes, size: int) -> bytes:
    """The first ``size`` payload bytes of a frame (MAVLink 2 cuts trailing zeros)."""
    body = frame[10:10 + frame[1]]
    return body[:size] + bytes(max(0, size - len(body)))


class Relay(threading.Thread):
    """A UDP relay between ``sls fly`` and ``sls sim`` on loopback: each datagram from the
    simulator goes through ``down``, each from the client through ``up`` (a filter returns the
    datagram to pass on, changed or not, or None to drop it).

    It watches the simulator's clock (the load's ODOMETRY ``time_usec``) and when OFFBOARD was
    entered (the first heartbeat in main mode 6), for filters that act at a moment of the
    flight: :attr:`t` and :attr:`t_offboard`, simulated s.
    """

    def __init__(self, sim_port: int, client_port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.sim, self.client = ("127.0.0.1", sim_port), ("127.0.0.1", client_port)
        self.up: Filter = lambda d: d
        self.down: Filter = lambda d: d
        self.t = 0.0
        self.t_offboard = math.inf
        self._stop_event = threading.Event()

    def _watch(self, data: bytes) -> None:
        for msg_id, _, comp, frame in _frames(data):
            if msg_id == ODOMETRY_ID and comp == PAYLOAD:
                self.t = struct.unpack("<Q", _payload(frame, 8))[0] * 1e-6
            elif (msg_id == HEARTBEAT_ID and comp == AUTOPILOT and self.t_offboard == math.inf
                  and (struct.unpack("<I", _payload(frame, 4))[0] >> 16) & 0xFF == 6):
                self.t_offboard = self.t

    def run(self) -> None:
        while not self._stop_event.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if addr == self.sim:
                self._watch(data)
                data, to = self.down(data), self.client
            else:
                data, to = self.up(data), self.sim
            if data:
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, to)

    def stop(self) -> None:
        """Stop relaying and close the socket."""
        self._stop_event.set()
        self.join(2.0)
        self.sock.close()


@contextlib.contextmanager
def _relayed(tmp: Path, instance: int, *sim_args: str) -> Iterator[tuple[Relay, int]]:
    """A simulator behind a :class:`Relay`; yields the relay and the client's port."""
    client_port = _free_port()
    relay = Relay(OFFBOARD_BIND + instance, client_port)
    with _sim(tmp, instance, relay.port, *sim_args):
        relay.start()
        try:
            yield relay, client_port
        finally:
            relay.stop()


def _strip(keep: Callable[[int, int], bool], when: Callable[[], bool]) -> Filter:
    """A filter that, while ``when()``, leaves out the frames for which ``keep(message id,
    component)`` is False (and the datagram when nothing is left)."""
    def f(data: bytes) -> bytes | None:
        if not when():
            return data
        kept = [fr for msg_id, _, comp, fr in _frames(data) if keep(msg_id, comp)]
        return b"".join(kept) or None
    return f


def _stream_gaps(tlog: Path) -> list[float]:
    """Wall-clock gaps (s) between the stream messages the client sent, from its first tick
    message to its last."""
    kinds = ("SET_ACTUATOR_CONTROL_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
    times = [t for t, m in read_tlog(tlog) if m.get_type() in kinds]
    return [b - a for a, b in zip(times, times[1:])]


def _check_complete(res: subprocess.CompletedProcess, out: Path) -> dict:
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    s = _summary(out)
    assert s["outcome"] == "complete" and s["complete"] and s["landed"] and s["status"] == 0, s
    return s


# --------------------------------------------------------------------------- a lossy link
@pytest.mark.slow
def test_lockstep_flight_completes_at_20_percent_loss_each_way(tmp_path: Path) -> None:
    """The simulator's own impairment (seeded, lockstep): 20 % of the datagrams lost each way,
    commands and their ACKs included. The flight completes and lands; the error stays within
    a few centimetres."""
    port = _free_port()
    with _sim(tmp_path, 50, port, "--lockstep", "--impair", "loss=0.2,seed=3"):
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "6", port=port)
    s = _check_complete(res, tmp_path)
    assert s["rms_error_m"] < 0.05 and s["max_error_m"] < 0.15, s
    records = read_log(tmp_path / "flight.jsonl")
    tries = [r for r in records if r["kind"] == "cmd"]
    assert len(tries) > len({(r["command"], r.get("target")) for r in tries})  # some resent


@pytest.mark.slow
def test_real_time_flight_completes_at_20_percent_loss_each_way(tmp_path: Path) -> None:
    """The measured case: ``sls sim`` in real time behind a relay that drops 20 % of the
    datagrams each way at random. The flight completes, and the stream of setpoints never
    paused — not for a command either (before: 0.55 s gaps while it waited for an ACK)."""
    rng = random.Random(7)
    with _relayed(tmp_path, 51) as (relay, port):
        relay.up = relay.down = lambda d: None if rng.random() < 0.2 else d
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "5", port=port)
    s = _check_complete(res, tmp_path)
    assert s["rms_error_m"] < 0.1, s
    gaps = _stream_gaps(tmp_path / "flight.tlog")
    assert max(gaps) < 0.25, max(gaps)


def test_commands_are_retried_and_only_their_own_ack_counts(tmp_path: Path) -> None:
    """A fake autopilot ignores the first three COMMAND_LONGs, then answers the fourth after
    ACKs that must not count: from another system, from another component, addressed to
    another system, of another command. A second command meets a copy of the first ACK
    first."""
    from offboard.flight.client import MavlinkClient

    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(5.0)
    link = UdpLink(("127.0.0.1", 0), ap.getsockname())
    seen: list[tuple[int, int]] = []  # (command, confirmation) as received

    def autopilot() -> None:
        rx = mavlink.MAVLink(None)
        mav = {key: mavlink.MAVLink(None, srcSystem=key[0], srcComponent=key[1])
               for key in ((1, 1), (2, 1), (1, 197))}
        to = ("127.0.0.1", link.port)

        def ack(src: tuple[int, int], cmd: int, result: int, target: int = 1) -> bytes:
            enc = mav[src]
            frame = mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, target, 191).pack(enc)
            enc.seq = (enc.seq + 1) & 0xFF
            ap.sendto(frame, to)
            return frame

        last = b""
        with contextlib.suppress(OSError):
            while len(seen) < 5:
                msg = rx.parse_char(ap.recv(1024))
                if msg is None or msg.get_type() != "COMMAND_LONG":
                    continue
                seen.append((msg.command, msg.confirmation))
                if len(seen) == 4:
                    ack((2, 1), msg.command, mavlink.MAV_RESULT_DENIED)  # another system
                    ack((1, 197), msg.command, mavlink.MAV_RESULT_DENIED)  # another component
                    ack((1, 1), msg.command, mavlink.MAV_RESULT_DENIED, target=7)  # not to us
                    ack((1, 1), msg.command + 1, mavlink.MAV_RESULT_DENIED)  # another command
                    time.sleep(0.05)
                    last = ack((1, 1), msg.command, mavlink.MAV_RESULT_ACCEPTED)
                elif len(seen) == 5:
                    ap.sendto(last, to)  # the first ACK again (a duplicated datagram)
                    time.sleep(0.05)
                    ack((1, 1), msg.command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)

    fake = threading.Thread(target=autopilot, daemon=True)
    fake.start()
    try:
        with FlightLog(tmp_path / "log.jsonl") as log:
            client = MavlinkClient(link, log, cable_length=1.0)
            client.tel.sysid = client.target_system = link.mav.srcSystem = 1
            arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            assert client.command(arm, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert [c for _, c in seen] == [0, 1, 2, 3]  # confirmation counts the tries
            assert client.command(arm, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        link.close()
        ap.close()
        fake.join(2.0)


# --------------------------------------------------------------------------- strangers
@pytest.mark.slow
def test_other_systems_on_the_link_change_nothing(tmp_path: Path) -> None:
    """Once the client has found its autopilot, a second vehicle (system 2: PX4 heartbeats
    armed in OFFBOARD, vehicle and load ODOMETRY far away and far in the future, DENIED ACKs
    of every command), a ground station, and ACKs in the autopilot's own system from another
    component or to another system all arrive on the client's port. None of it is believed,
    and the client's commands still go to its autopilot."""
    instance = 52
    sysid = instance + 1  # sls sim --instance N is system N + 1
    port = _free_port()
    stop = threading.Event()

    def stranger() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        enc = {key: mavlink.MAVLink(None, srcSystem=key[0], srcComponent=key[1])
               for key in ((2, 1), (2, 197), (255, 190), (sysid, 42), (sysid, 1))}
        nan21 = [math.nan] + [0.0] * 20
        k = 0
        while not stop.is_set():
            k += 1
            t_us = 10**12 + 20_000 * k
            msgs = [
                ((2, 1), mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 128 | 1, 6 << 16,
                    mavlink.MAV_STATE_ACTIVE, 3)),
                ((255, 190), mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)),
                ((2, 1), mavlink.MAVLink_odometry_message(
                    t_us, 1, 12, 100.0, 100.0, -50.0, [0.7, 0.7, 0.0, 0.0], 5.0, 0, 0, 3, 3, 3,
                    nan21, nan21)),
                ((2, 197), mavlink.MAVLink_odometry_message(
                    t_us, 1, 12, -100.0, 100.0, -60.0, [math.nan] * 4, 5.0, 0, 0, 0, 0, 0,
                    nan21, nan21)),
                ((2, 1), mavlink.MAVLink_extended_sys_state_message(0, 1)),
            ]
            for cmd in (400, 22, 176, 21, 511, 512):
                msgs += [((2, 1), mavlink.MAVLink_command_ack_message(cmd, 2, 0, 0, sysid, 191)),
                         ((sysid, 42), mavlink.MAVLink_command_ack_message(cmd, 2, 0, 0, sysid,
                                                                           191)),
                         ((sysid, 1), mavlink.MAVLink_command_ack_message(cmd, 2, 0, 0, 99, 0))]
            for key, m in msgs:
                with contextlib.suppress(OSError):
                    sock.sendto(m.pack(enc[key]), ("127.0.0.1", port))
            stop.wait(0.02)
        sock.close()

    rogue = threading.Thread(target=stranger, daemon=True)
    log = tmp_path / "flight.jsonl"

    def start_once_connected() -> None:  # the first PX4 heartbeat names the autopilot
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not stop.is_set():
            if log.exists() and any(r["kind"] == "event" for r in read_log(log)):
                rogue.start()
                return
            time.sleep(0.05)

    with _sim(tmp_path, instance, port, "--lockstep"):
        watcher = threading.Thread(target=start_once_connected, daemon=True)
        watcher.start()
        try:
            res = _fly(tmp_path, "--trajectory", "hold", "--duration", "4", port=port)
        finally:
            stop.set()
            watcher.join(2.0)
            if rogue.is_alive():
                rogue.join(2.0)
    assert rogue.ident is not None, "the stranger never started"
    s = _check_complete(res, tmp_path)
    assert s["max_error_m"] < 0.05, s
    records = read_log(tmp_path / "flight.jsonl")
    assert any(r["kind"] == "event" and r["text"] == f"autopilot system {sysid} found"
               for r in records)
    steps = [r for r in records if r["kind"] == "step"]
    assert max(abs(v) for r in steps for v in r["x"][:3]) < 10.0  # no stranger's load


# --------------------------------------------------------------------------- stale sources
@pytest.mark.slow
@pytest.mark.parametrize(("source", "reason"), [
    ("vehicle", "vehicle state stale: no vehicle ODOMETRY for 0.25 s"),
    ("load", "load state stale: no load ODOMETRY for 0.25 s"),
])
def test_stale_source_aborts_with_its_reason_and_lands(tmp_path: Path, source: str,
                                                       reason: str) -> None:
    """Two seconds into OFFBOARD the relay strips the vehicle's ODOMETRY (heartbeats and the
    load's samples go on), or the load's: the flight is aborted with that reason (the load's:
    in wall-clock time, as the lockstep clock stands without it), the autopilot lands and
    disarms, and the summary says ``aborted``, not ``complete``, as the exit status does."""
    comp = AUTOPILOT if source == "vehicle" else PAYLOAD
    with _relayed(tmp_path, 53 if source == "vehicle" else 54, "--lockstep") as (relay, port):
        relay.down = _strip(lambda msg_id, c: not (msg_id == ODOMETRY_ID and c == comp),
                            lambda: relay.t > relay.t_offboard + 2.0)
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "8", port=port)
    assert res.returncode == 1, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    assert f"aborted: {reason}" in res.stderr, res.stderr
    s = _summary(tmp_path)
    assert s["outcome"] == "aborted" and s["reason"].startswith(reason), s
    assert s["landed"] and not s["complete"] and s["status"] == 1, s


@pytest.mark.slow
def test_a_few_lost_heartbeats_in_a_row_do_not_abort(tmp_path: Path) -> None:
    """Five heartbeats in a row lost in OFFBOARD (before: lost after three seconds)."""
    with _relayed(tmp_path, 55, "--lockstep") as (relay, port):
        relay.down = _strip(lambda msg_id, c: not (msg_id == HEARTBEAT_ID and c == AUTOPILOT),
                            lambda: relay.t_offboard + 0.5 < relay.t < relay.t_offboard + 5.8)
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "8", port=port)
    _check_complete(res, tmp_path)


def test_outcome_follows_the_exit_status() -> None:
    from offboard.flight.summary import format_outcome, outcome

    done = [{"kind": "event", "t": 1.0, "text": "phase done"}]
    assert outcome(0, None, done) == {"outcome": "complete", "reason": None, "landed": True,
                                      "complete": True, "status": 0}
    aborted = outcome(1, "vehicle state stale", done)
    assert aborted["outcome"] == "aborted" and aborted["landed"] and not aborted["complete"]
    assert format_outcome(aborted) == "flight aborted: vehicle state stale; landed and disarmed"
    stopped = outcome(143, "SIGTERM", [])
    assert (stopped["outcome"], stopped["reason"], stopped["landed"]) == (
        "interrupted", "SIGTERM", False)


# --------------------------------------------------------------------------- signing
def _key_file(tmp: Path, mode: int = 0o600) -> tuple[Path, str]:
    key = os.urandom(32).hex()
    path = tmp / "key"
    path.write_text(key + "\n")
    path.chmod(mode)
    return path, key


@pytest.mark.slow
def test_signed_flight_and_the_key_never_shows(tmp_path: Path) -> None:
    """``--signing-key FILE``: the embedded simulator signs and requires signatures too; the
    flight completes with every frame signed, and neither the key nor its file's path is in
    the log, the summary or the output."""
    key_path, key = _key_file(tmp_path)
    out = tmp_path / "out"
    res = _fly(out, "--trajectory", "hold", "--duration", "2", "--signing-key", str(key_path))
    _check_complete(res, out)
    header = read_log(out / "flight.jsonl")[0]
    assert header["signing"] is True and "<key file>" in header["argv"]
    for text in ((out / "flight.jsonl").read_text(), (out / "summary.json").read_text(),
                 res.stdout, res.stderr):
        assert key not in text and key.upper() not in text and str(key_path) not in text
    raw = (out / "flight.tlog").read_bytes()
    assert bytes.fromhex(key) not in raw
    frames = [fr for _, m in read_tlog(out / "flight.tlog") for fr in [m.get_msgbuf()]]
    assert frames and all(fr[2] & 1 for fr in frames)  # incompat flag SIGNED on every frame


@pytest.mark.slow
def test_unsigned_client_cannot_fly_a_signing_simulator(tmp_path: Path) -> None:
    key_path, _ = _key_file(tmp_path)
    port = _free_port()
    with _sim(tmp_path, 56, port, "--lockstep", "--signing-key", str(key_path)):
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "2", port=port, timeout=90)
    assert res.returncode == 1 and "no COMMAND_ACK" in res.stderr, res.stderr[-2000:]


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604])
def test_a_key_file_others_may_read_is_refused(tmp_path: Path, mode: int) -> None:
    key_path, key = _key_file(tmp_path, mode)
    res = _fly(tmp_path, "--signing-key", str(key_path), timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--signing-key" in lines[0] and "permissions" in lines[0], lines
    assert key not in res.stderr and not (tmp_path / "flight.jsonl").exists()


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("args", "option"), [
    (["--trajectory", "setpoint", "1e308", "0", "-2"], "--trajectory"),
    (["--trajectory", "setpoint", "0", "60", "-2"], "--trajectory"),
    (["--trajectory", "setpoint", "0", "0", "-1e6"], "--trajectory"),
    (["--trajectory", "setpoint", "nan", "0", "-2"], "--trajectory"),
    (["--trajectory", "setpoint", "0", "0", "-inf"], "--trajectory"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--duration", "1e308"], "--duration"),
    (["--duration", "0"], "--duration"),
    (["--rate", "nan"], "--rate"),
    (["--rate", "inf"], "--rate"),
    (["--rate", "1e9"], "--rate"),
    (["--rate", "-250"], "--rate"),
    (["--signing-key", "/no/such/key"], "--signing-key"),
])
def test_bad_numbers_are_one_line_naming_the_option(tmp_path: Path, args: list[str],
                                                    option: str) -> None:
    try:
        res = _fly(tmp_path, *args, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{args} was flown")
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "error" in lines[0], lines
    assert not (tmp_path / "flight.jsonl").exists()


# --------------------------------------------------------------------------- cable length
@pytest.mark.slow
@pytest.mark.parametrize("ratio", [0.9, 1.1])
def test_take_off_with_a_cable_unlike_the_airframe_files(tmp_path: Path, ratio: float) -> None:
    """The simulated vehicle's cable is 0.9 or 1.1 times the nominal length the client
    assumes: the take-off still ends (the load hangs lifted and steady) and the flight
    completes; the log says how far the load hung from the vehicle."""
    text = (ROOT / "airframe" / "files" / "default.toml").read_text("utf-8")
    assert "cable_length = 1.0 " in text
    airframe = tmp_path / "cable.toml"
    airframe.write_text(text.replace("cable_length = 1.0 ", f"cable_length = {ratio} "), "utf-8")
    port = _free_port()
    with _sim(tmp_path, 57 if ratio < 1 else 58, port, "--lockstep", "--airframe",
              str(airframe)):
        res = _fly(tmp_path, "--trajectory", "hold", "--duration", "4", port=port)
    s = _check_complete(res, tmp_path)
    assert s["rms_error_m"] < 0.1, s
    lifted = [r["text"] for r in read_log(tmp_path / "flight.jsonl")
              if r["kind"] == "event" and r["text"].startswith("load lifted")]
    assert len(lifted) == 1 and f"{ratio:.2f}" in lifted[0], lifted

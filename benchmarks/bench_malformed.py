"""Malformed datagrams: ``sls sim`` flooded on its offboard and GCS ports keeps answering.

Run:  .venv/bin/python benchmarks/bench_malformed.py [--count 100000] [--rate 20000]
      [--instance 68]

Starts ``sls sim`` (real time, instance N: offboard port 14580+N, GCS port 18570+N, the GCS link
sent to 18670+N), connects a client on each link, then sends ``--count`` malformed datagrams to
each port from that link's client at ``--rate`` datagrams per second, in turn: random bytes,
frames with a wrong checksum, frames torn short, unknown message ids, MAVLink 1 garbage, frames
flagged as signed on an unsigned link, commands for another system, commands with NaN
parameters, and every 5000th a 60 kB datagram. It prints how long the flood took, what the
simulator counted (its counter parameters and its exit summary: datagrams received, so the rest
were dropped by the kernel's socket buffer), the telemetry the client received during the flood,
and whether the simulator still answers a command on each link. Exit status 0 when it is still
running and answering on both links.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import struct
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

HOST = "127.0.0.1"
COUNTERS = ("SLS_RX_BAD_CRC", "SLS_RX_BAD_DATA", "SLS_RX_UNKNOWN", "SLS_RX_BAD_SIG",
            "SLS_RX_WRONG_TGT", "SLS_RX_FOREIGN")
KINDS = ("random bytes", "bad checksum", "torn frame", "unknown id", "MAVLink 1 garbage",
         "signed flag", "other system", "NaN parameters")


def malformed(rng: random.Random, sysid: int) -> list[bytes]:
    """One datagram of each kind of :data:`KINDS`, freshly drawn."""
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
    frame = bytearray(mav.MAVLink_param_request_read_message(
        sysid, 1, b"MPC_XY_P", -1).pack(enc))
    bad_crc = bytearray(frame)
    bad_crc[-1] ^= 1 + rng.randrange(255)
    unknown = bytearray(frame)
    unknown[7:10] = bytes((rng.randrange(256), 0x43, 0x21))
    signed_flag = bytearray(frame)
    signed_flag[2] = 0x01
    nan_cmd = mav.MAVLink_command_long_message(sysid, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               math.nan, math.nan, 0, 0, 0, 0, 0).pack(enc)
    other = mav.MAVLink_command_long_message((sysid + 1) % 256, 1, 400, 0, 1, 0, 0, 0, 0, 0,
                                             0).pack(enc)
    return [rng.randbytes(rng.randrange(1, 300)), bytes(bad_crc),
            bytes(frame[:rng.randrange(1, len(frame) - 1)]), bytes(unknown),
            b"\xfe" + rng.randbytes(rng.randrange(5, 40)), bytes(signed_flag), bytes(other),
            bytes(nan_cmd)]


class Link:
    """A client of one of the simulator's links."""

    def __init__(self, port: int, sysid: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=245,
                                               source_component=190)
        self.sysid = sysid

    def drain(self, seconds: float) -> int:
        """ODOMETRY messages (vehicle's and payload tracker's) received within ``seconds``."""
        n = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            n += m is not None and m.get_type() == "ODOMETRY"
        return n

    def wait(self, pred, timeout: float):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None and pred(m):
                return m
        return None

    def answers(self) -> bool:
        """A COMMAND_LONG is acknowledged within 2 s."""
        self.conn.mav.command_long_send(self.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31999,
                         2.0) is not None

    def param(self, name: str) -> int | None:
        """An INT32 counter parameter (three tries), or None."""
        for _ in range(3):
            while self.conn.recv_match(blocking=False) is not None:  # the backlog
                pass
            self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            m = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 2.0)
            if m is not None:
                return struct.unpack("<i", struct.pack("<f", m.param_value))[0]  # byte-wise
        return None


def flood(link: Link, port: int, count: int, rate: float,
          rng: random.Random) -> tuple[float, int]:
    """Send ``count`` malformed datagrams to ``port`` from the link's socket at ``rate`` per
    second; (wall s, ODOMETRY messages the client received meanwhile)."""
    sock = link.conn.port
    while link.conn.recv_match(blocking=False) is not None:  # what came before: not counted
        pass
    sent = 0
    received = 0
    t0 = time.perf_counter()
    while sent < count:
        for data in malformed(rng, link.sysid):
            if sent % 5000 == 0:
                data = rng.randbytes(60000)
            sock.sendto(data, (HOST, port))
            sent += 1
            if sent >= count:
                break
        ahead = sent / rate - (time.perf_counter() - t0)
        if ahead > 0.002:
            time.sleep(ahead)
            while (m := link.conn.recv_match(blocking=False)) is not None:
                received += m.get_type() == "ODOMETRY"
    return time.perf_counter() - t0, received


def main(argv: list[str] | None = None) -> int:
    """Run the flood; print the figures; the exit status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=100000, help="datagrams per port (100000)")
    p.add_argument("--rate", type=float, default=20000.0,
                   help="datagrams per second (20000)")
    p.add_argument("--instance", type=int, default=68, help="sls sim instance (68)")
    args = p.parse_args(argv)
    if not (1 <= args.count <= 10**7 and 0 <= args.instance <= 100 and 1 <= args.rate <= 1e7):
        p.error("--count must be in 1..10**7, --rate in 1..1e7 and --instance in 0..100")
    n = args.instance
    sysid = n + 1
    offboard, gcs = Link(14540 + n, sysid), Link(18670 + n, sysid)
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", "--instance", str(n),
                             "--gcs-remote", str(18670 + n)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ok = False
    try:
        for link in (offboard, gcs):
            if link.wait(lambda m: m.get_type() == "HEARTBEAT", 20.0) is None:
                print("no heartbeat from the simulator", file=sys.stderr)
                return 1
            link.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        quiet_rate = {"offboard": offboard.drain(1.0), "GCS": gcs.drain(1.0)}
        rng = random.Random(1)
        results = {}
        for name, link, port in (("offboard", offboard, 14580 + n), ("GCS", gcs, 18570 + n)):
            wall, got = flood(link, port, args.count, args.rate, rng)
            results[name] = (wall, got, link.answers())
        counters = {c: offboard.param(c) for c in COUNTERS}
        alive = proc.poll() is None
        print(f"malformed datagrams: {args.count} to each port ({', '.join(KINDS)}; a 60 kB "
              "one every 5000)")
        for name, (wall, got, answers) in results.items():
            print(f"  {name}: flood {wall:.1f} s ({args.count / wall:.0f} datagrams/s); "
                  f"ODOMETRY received {quiet_rate[name]}/s before, {got / wall:.0f}/s during "
                  f"it; answers a command after it: {answers}")
        print("  counters: " + ", ".join(f"{k} {v}" for k, v in counters.items()))
        print(f"  simulator running: {alive}")
        ok = alive and all(a for _, _, a in results.values())
    finally:
        offboard.conn.close()
        gcs.conn.close()
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    summary = [line for line in err.decode(errors="replace").splitlines() if "stopped" in line]
    if summary:
        print("  exit summary: " + summary[-1].removeprefix("sls sim: "))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

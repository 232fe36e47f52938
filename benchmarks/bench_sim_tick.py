"""In-process benchmark of one lockstep tick of the emulated autopilot (``sls sim --lockstep``).

Run:  .venv/bin/python benchmarks/bench_sim_tick.py [--rate 250] [--physics-rate 1000]
      [--ticks 5000] [--default-streams]

Sets up what ``sls fly`` flies against: the emulator's offboard link on UDP loopback, airborne
start, the message intervals the offboard client asks for (vehicle and payload ODOMETRY every
tick, EXTENDED_SYS_STATE 10 Hz, the other attitude and position streams off; ``--default-streams``
keeps the emulator's defaults instead), OFFBOARD with motor-level commands. Then, for each tick, a
SET_ACTUATOR_CONTROL_TARGET datagram is put on the emulator's socket and the time of the
emulator's whole answer is measured: receive and apply the command, state machine, controller,
RK4 substeps, STATUSTEXT and the telemetry due, encoded and sent. What the emulator sends is
drained outside the timed region.

Prints, from an uninstrumented pass, the critical path (from the tick message on the socket until
the tick's last telemetry datagram, the payload tracker's ODOMETRY, has been sent: what a lockstep
client waits for) and the whole answer (including what follows that send) per tick, then the
split, from a second pass with timers around the parts: command handling (receive, parse,
handle), tick (state machine, motors, physics) and telemetry (due streams, encode, send).
"""

from __future__ import annotations

import argparse
import socket
import statistics
import sys
import time
from collections.abc import Callable

from airframe import load_airframe
from mavwire.px4 import MAIN_OFFBOARD
from sim_bridge.autopilot import Autopilot, StartOptions
from sim_bridge.cli import SimRunner
from sim_bridge.link import LOCALHOST, Endpoint, mavlink
from sim_bridge.streams import StreamTable
from sim_bridge.telemetry import PAYLOAD_COMPID

CLIENT_SYSID, CLIENT_COMPID = 245, 191


class Client:
    """The controller's side: a plain UDP socket and a pymavlink encoder."""

    def __init__(self, emulator_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((LOCALHOST, 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.remote = (LOCALHOST, emulator_port)
        self.mav = mavlink.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=CLIENT_COMPID)

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """One encoded frame."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode and send one message."""
        self.sock.sendto(self.pack(msg), self.remote)

    def drain(self) -> int:
        """Discard what the emulator sent; the number of datagrams."""
        n = 0
        while True:
            try:
                self.sock.recv(65535)
            except BlockingIOError:
                return n
            n += 1


def actuator_target(motors: list[float]) -> mavlink.MAVLink_message:
    """SET_ACTUATOR_CONTROL_TARGET, group 0, ``motors`` in controls[0..3]."""
    return mavlink.MAVLink_set_actuator_control_target_message(
        0, 0, 1, 1, [*motors, 0.0, 0.0, 0.0, 0.0])


def command(cmd: int, *params: float, target_component: int = 1) -> mavlink.MAVLink_message:
    """COMMAND_LONG to the emulator."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(1, target_component, cmd, 0, *p)


def serve(runner: SimRunner, ep: Endpoint) -> bool:
    """Let the emulator handle what is waiting; True when a tick ran (retries until delivered)."""
    return any(runner._service([ep]) for _ in range(1000))


def setup(rate: float, physics_rate: float, default_streams: bool
          ) -> tuple[SimRunner, Endpoint, Client, list[float]]:
    """Emulator, its offboard link and a client, flying OFFBOARD on motor commands."""
    tick = 1.0 / rate
    ap = Autopilot(load_airframe(None), sysid=1, tick=tick, physics_rate_hz=physics_rate,
                   options=StartOptions(start="airborne", load_altitude=3.0))
    ep = Endpoint("offboard", 0, 9, 1)
    client = Client(ep.sock.getsockname()[1])
    ep._remote = (LOCALHOST, client.port)
    runner = SimRunner(ap, [(ep, StreamTable("offboard", tick))], lockstep=True, grace=0.2,
                       duration=0.0)
    C = mavlink
    period_us = 1e6 / rate
    cmds = [command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ODOMETRY, period_us),
            command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ODOMETRY, period_us,
                    target_component=PAYLOAD_COMPID)]
    if not default_streams:
        cmds.append(command(C.MAV_CMD_SET_MESSAGE_INTERVAL,
                            C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e5))
        cmds += [command(C.MAV_CMD_SET_MESSAGE_INTERVAL, m, -1) for m in (
            C.MAVLINK_MSG_ID_ATTITUDE, C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, C.MAVLINK_MSG_ID_HIGHRES_IMU,
            C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]
    for msg in cmds:
        client.send(msg)
    runner._service([ep])
    hover = ap.plant.state.motors.tolist()
    for _ in range(int(1.2 * rate)):  # the setpoint stream PX4 wants before OFFBOARD
        client.send(actuator_target(hover))
        serve(runner, ep)
    client.send(command(C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        MAIN_OFFBOARD))
    runner._service([ep])
    if ap.mode[0] != MAIN_OFFBOARD:
        raise RuntimeError("the emulator did not enter OFFBOARD")
    client.drain()
    return runner, ep, client, hover


def timed(fn: Callable, acc: list[float]) -> Callable:
    """``fn`` with its wall time added to ``acc[0]``."""

    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[0] += time.perf_counter() - t0

    return wrapper


def main(argv: list[str] | None = None) -> int:
    """Run both passes and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=250.0, help="control rate, Hz (250)")
    ap.add_argument("--physics-rate", type=float, default=1000.0, help="RK4 rate, Hz (1000)")
    ap.add_argument("--ticks", type=int, default=5000, help="ticks per pass (5000)")
    ap.add_argument("--default-streams", action="store_true",
                    help="keep the emulator's default message rates")
    ns = ap.parse_args(argv)
    runner, ep, client, hover = setup(ns.rate, ns.physics_rate, ns.default_streams)
    # slightly varying commands, as a controller sends; all near hover
    frames = [client.pack(actuator_target([w + 1e-4 * ((i + k) % 7 - 3) for k, w in
                                           enumerate(hover)])) for i in range(64)]
    sock, remote = client.sock, client.remote
    sent = [0.0]  # when the offboard link last put a datagram on its socket
    sendto = ep._sendto

    def stamped(data: bytes) -> None:
        sendto(data)
        sent[0] = time.perf_counter()

    ep._sendto = stamped  # every datagram the link sends goes through it
    critical: list[float] = []

    def one(i: int) -> float:
        sock.sendto(frames[i % 64], remote)
        t0 = time.perf_counter()
        if not serve(runner, ep):
            raise RuntimeError("tick message not delivered")
        dt = time.perf_counter() - t0
        if sent[0] < t0:
            raise RuntimeError("the tick sent no telemetry")
        critical.append(sent[0] - t0)  # until the tick's last datagram (the lockstep sample)
        client.drain()
        return dt

    for i in range(200):  # warm-up
        one(i)
    critical.clear()
    times = [one(i) for i in range(ns.ticks)]
    crit = critical[:]

    # second pass with timers around the parts
    cmd, tick, tel = [0.0], [0.0], [0.0]
    a = runner.ap
    a.tick = timed(a.tick, tick)
    ep.receive_datagram = timed(ep.receive_datagram, cmd)
    a.handle = timed(a.handle, cmd)
    runner._tick = timed(runner._tick, tel)  # tick + telemetry; tick subtracted below
    total = sum(one(i) for i in range(ns.ticks))
    tel[0] -= tick[0]
    n = ns.ticks
    med, mean = statistics.median(times), statistics.fmean(times)
    print(f"lockstep tick, {ns.rate:g} Hz control, {ns.physics_rate:g} Hz physics, "
          f"{'default' if ns.default_streams else 'client'} stream rates, {n} ticks:")
    print(f"  critical path (tick message on the socket -> its telemetry sent): median "
          f"{1e6 * statistics.median(crit):7.1f} us   mean {1e6 * statistics.fmean(crit):7.1f} us"
          f"   (p10 {1e6 * statistics.quantiles(crit, n=10)[0]:.1f} us)")
    print(f"  whole answer:  median {1e6 * med:7.1f} us   mean {1e6 * mean:7.1f} us   "
          f"(p90 {1e6 * statistics.quantiles(times, n=10)[-1]:.1f} us)")
    print("split (instrumented pass, mean per tick):")
    other = total - cmd[0] - tick[0] - tel[0]
    for name, v in (("command (receive, parse, handle)", cmd[0]),
                    ("tick (state machine, motors, physics)", tick[0]),
                    ("telemetry (due, snapshot, encode, send)", tel[0]), ("other", other)):
        print(f"  {name:<42} {1e6 * v / n:7.1f} us")
    print(f"  {'total':<42} {1e6 * total / n:7.1f} us")
    ep.close()
    client.sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

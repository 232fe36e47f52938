"""The companion computer on one link: heartbeat, the stream, commands and ACKs, the watchdog.

The client is a companion computer (HEARTBEAT as ``MAV_TYPE_ONBOARD_CONTROLLER``, component
``MAV_COMP_ID_ONBOARD_COMPUTER``) on one UDP link (:mod:`offboard.flight.link`) to a PX4
autopilot or the emulated one. It needs per control step the vehicle's ODOMETRY from the
autopilot and the load's ODOMETRY from the payload tracker, both of the autopilot's system
(:mod:`offboard.flight.telemetry`); it asks for both at the control rate and turns the other
high-rate streams of its link off.

**The stream never pauses.** Every new sample is answered with one message of the current
phase's stream: a control step's command while the guidance flies (pre-stream, OFFBOARD), a pure
tick (a SET_POSITION_TARGET_LOCAL_NED that sets nothing) while the autopilot flies — against a
PX4, which calls that setpoint invalid and has a clock of its own, a hold-position setpoint
instead (:attr:`Companion.pure_ticks`). Waiting for a
COMMAND_ACK does not stop it: the wait answers each sample as it comes. Against a lockstep
simulator each answer advances simulated time by one tick, so the loop runs as fast as both
sides compute; against a real-time autopilot it runs at the telemetry rate. When the sample
waited for does not come within :data:`RESEND_S` (a datagram lost on the way), the last message
is repeated (a lockstep simulator drops a repeat whose answer already went out).

**Commands** (COMMAND_LONG) are resent when no COMMAND_ACK of that command from the addressed
component comes: first after :data:`COMMAND_RETRY_S`, then backing off by
:data:`COMMAND_BACKOFF` up to :data:`COMMAND_RETRY_MAX_S` between tries, for at most
:data:`COMMAND_DEADLINE_S`, in the autopilot's clock once its samples flow (simulated time in
lockstep), in wall-clock time before.

**Watchdog.** The flight is aborted (to the autopilot's LAND) when the state the law runs on
is stale — no vehicle ODOMETRY, or no load ODOMETRY, for :attr:`Companion.stale_s` of the
autopilot clock —, the heartbeat is lost (:data:`HEARTBEAT_MISSES` in a row missed), nothing
that moves the loop on comes for :data:`SILENT_S` of wall clock (the link or the autopilot is
gone), or the autopilot leaves OFFBOARD.


The flight plan that runs on it (arm, take off, OFFBOARD, land) is
:class:`offboard.flight.client.MavlinkClient`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID, PAYLOAD_COMPID
from offboard.flight.estimation import Estimate, estimate_from_euler
from offboard.flight.link import UdpLink, mavlink
from offboard.flight.log import FlightLog
from offboard.flight.telemetry import Telemetry

if TYPE_CHECKING:
    from offboard.flight.cable import LoadCable

HEARTBEAT_PERIOD_S = 1.0  # PX4's heartbeat period (autopilot clock)
HEARTBEAT_MISSES = 8  # heartbeats missed in a row: the link is lost
STATE_STALE_S = 0.25  # autopilot clock: a vehicle or load state older than this is stale ...
STALE_PERIODS = 10  # ... or than this many control periods, whichever is longer
SILENT_S = 2.0  # wall clock without the sample waited for: the link or the autopilot is gone
RESEND_S = 0.005  # wall clock: repeat the last stream message when its sample did not come
COMMAND_RETRY_S = 0.2  # first COMMAND_LONG resend without an ACK (autopilot clock once it runs)
COMMAND_BACKOFF = 1.5  # each next wait this much longer ...
COMMAND_RETRY_MAX_S = 1.0  # ... up to this
COMMAND_DEADLINE_S = 10.0  # no ACK within this: the command failed
REQUEST_RETRY_S = 0.5  # connect: wall s between requests of the home position and load stream

#: A vehicle setpoint (:meth:`Companion.position_target`), NED: position (m), velocity
#: (m/s), acceleration (m/s²) — in SET_POSITION_TARGET_LOCAL_NED's field order — and yaw (rad).
SETPOINT_POS, SETPOINT_VEL, SETPOINT_ACC = slice(0, 3), slice(3, 6), slice(6, 9)
SETPOINT_PVA, SETPOINT_YAW, SETPOINT_SIZE = slice(0, 9), 9, 10
_IGNORE_ALL = 0x0DFF  # SET_POSITION_TARGET type_mask: no setpoint at all (a pure tick)
_HOLD = 0x09F8  # SET_POSITION_TARGET type_mask: position and yaw only


class FlightError(RuntimeError):
    """The flight could not go on (link lost, stale state, command refused, unsafe command)."""


class Companion:
    """The companion computer on one link (see the module docstring).

    Parameters
    ----------
    link : UdpLink
        The link to the autopilot; its frames go into ``log``'s tlog.
    log : FlightLog
        The flight log.
    cable_length : float
        L, m (for the state estimate).
    rate_hz : float
        Control rate, Hz: the rate asked of the ODOMETRY streams.
    pure_ticks : bool
        The keep-alive is a pure tick (a lockstep emulator's clock); False: a setpoint holding
        the vehicle where it is (a PX4, which runs on its own clock and refuses a setpoint that
        sets nothing).

    Attributes
    ----------
    stale_s : float
        Age (autopilot clock, s) past which the vehicle's or the load's state is stale:
        :data:`STATE_STALE_S`, or :data:`STALE_PERIODS` control periods when that is longer.
    cable : LoadCable or None
        When set, the cable's direction and rate come from the load's own motion
        (:mod:`offboard.flight.cable`) instead of the vehicle's and the load's positions.
    """

    def __init__(self, link: UdpLink, log: FlightLog, cable_length: float,
                 rate_hz: float = 250.0, pure_ticks: bool = True) -> None:
        self.link = link
        self.pure_ticks = pure_ticks
        self.cable: LoadCable | None = None
        self.log = log
        self.L = float(cable_length)
        self.rate_hz = float(rate_hz)
        self.stale_s = max(STATE_STALE_S, STALE_PERIODS / self.rate_hz)
        self.tel = Telemetry(log)
        self._handle = self.tel.update  # what poll() hands each received message to
        self.target_system = 1
        self._last_hb_sent = -math.inf
        # the stream (see the module docstring): what answers a new sample, what repeats the
        # last answer, which sample was answered last (its autopilot time), how a new sample is
        # counted, and whether the state must be fresh
        self._tick: Callable[[], None] | None = None
        self._resend: Callable[[], None] | None = None
        self._answered = math.nan
        self._on_load = False
        self._need_state = False
        self.phase = "connect"
        link.tlog = log.tlog
        log.tlog.follow(lambda: self.tel.now)  # stamps in the autopilot's clock (tlog module)

    # ------------------------------------------------------------------ wire
    def time_usec(self) -> int:
        """The autopilot clock of the latest sample: the stamp of what answers it (a lockstep
        simulator takes a second message with the same stamp as a repeat).

        Returns
        -------
        int
            Autopilot time, µs (0 before any sample).
        """
        t = self.tel.now
        return int(round(t * 1e6)) if math.isfinite(t) else 0

    def send(self, msg: mavlink.MAVLink_message, **logged: object) -> None:
        """Send a message (its frame goes into the tlog).

        Parameters
        ----------
        msg : pymavlink message
            What to send.
        **logged
            When given, written as a ``cmd`` record into the JSON-lines log.
        """
        self.link.send(msg)
        if logged:
            self.log.write("cmd", self.tel.t, msg=msg.get_type(), **logged)

    def heartbeat(self) -> None:
        """Our HEARTBEAT (1 Hz wall clock, as a companion computer)."""
        now = time.monotonic()
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self.link.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))  # mavlink_version 3

    def position_target(self, s: np.ndarray, type_mask: int) -> None:
        """Send SET_POSITION_TARGET_LOCAL_NED (yaw rate 0).

        Parameters
        ----------
        s : array (10,)
            The setpoint: [p (3) m, v (3) m/s, a (3) m/s², yaw rad], NED (:data:`SETPOINT_POS`,
            ...).
        type_mask : int
            The message's ``type_mask`` (which fields the autopilot ignores).
        """
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            int(self.time_usec() // 1000) & 0xFFFFFFFF, self.target_system, AUTOPILOT_COMPID,
            mavlink.MAV_FRAME_LOCAL_NED, type_mask, *(float(v) for v in s[SETPOINT_PVA]),
            float(s[SETPOINT_YAW]), 0.0))

    def keepalive(self) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED with everything ignored: no setpoint, but it keeps a
        lockstep simulator's clock moving while the autopilot flies (take-off, land). Without
        :attr:`pure_ticks`: the vehicle's latest position and heading (nothing before the first
        vehicle sample), which a PX4 takes as a valid setpoint and flies only in OFFBOARD."""
        if self.pure_ticks:
            self.position_target(np.zeros(SETPOINT_SIZE), _IGNORE_ALL)
        elif self.tel.vehicle_samples:
            hold = np.zeros(SETPOINT_SIZE)
            hold[SETPOINT_POS] = self.tel.p_vehicle
            hold[SETPOINT_YAW] = self.tel.euler[2]
            self.position_target(hold, _HOLD)
        self._resend = self.keepalive
        self._answered = self._latest()

    def poll(self, timeout: float) -> bool:
        """Receive and take in what comes (sending our heartbeat when due).

        Parameters
        ----------
        timeout : float
            Wall-clock seconds to receive for.

        Returns
        -------
        bool
            True as soon as what the client waits on came (:meth:`Telemetry.update`: a new
            load sample, a COMMAND_ACK, a vehicle sample that moves the clock while the
            autopilot flies).
        """
        self.heartbeat()
        fresh = False
        deadline = time.monotonic() + timeout
        while True:
            for m in self.link.receive(deadline - time.monotonic()):
                fresh = self._handle(m) or fresh
            if fresh:
                return True
            # past the deadline, what has arrived is still read (the sample may be waiting)
            if time.monotonic() >= deadline and not self.link.wait(0.0):
                return False

    # ------------------------------------------------------------------ the stream
    def _serve(self, tick: Callable[[], None], on_load: bool, need_state: bool) -> None:
        """From now on answer each new sample with ``tick``.

        Parameters
        ----------
        tick : callable
            Sends the answer to the latest sample (and records it as answered).
        on_load : bool
            A new sample is a new load sample (the guidance flies, or the load is watched);
            else any sample that moves the autopilot clock (the autopilot flies: the load's
            stream is not needed).
        need_state : bool
            The vehicle's and the load's state must be fresh (:meth:`check_state`).
        """
        self._tick = tick
        self._on_load = on_load
        self.tel.wake_on_vehicle = not on_load
        self._need_state = need_state

    def _latest(self) -> float:
        """The autopilot time of the latest sample of the stream's clock."""
        return self.tel.t if self._on_load else self.tel.now

    def _count(self) -> int:
        """How many samples of the stream's clock came so far."""
        return self.tel.load_samples if self._on_load else self.tel.ticks

    def _answer(self) -> None:
        """Answer the latest sample unless that was done."""
        if self._tick is not None and self._answered != self._latest():
            self._tick()

    def _silence(self) -> str:
        """The abort reason when no sample came for :data:`SILENT_S`."""
        if self._on_load:
            return f"load state stale: no load ODOMETRY for {SILENT_S:g} s (wall clock)"
        return f"link lost: no ODOMETRY from the autopilot for {SILENT_S:g} s (wall clock)"

    def check_link(self) -> None:
        """Raise :class:`FlightError` when the autopilot's heartbeat is lost
        (:data:`HEARTBEAT_MISSES` periods of the autopilot clock without one)."""
        if self.tel.now - self.tel.heartbeat_t > HEARTBEAT_MISSES * HEARTBEAT_PERIOD_S:
            raise FlightError(f"autopilot heartbeat lost: none for "
                              f"{HEARTBEAT_MISSES * HEARTBEAT_PERIOD_S:g} s")

    def check_state(self) -> None:
        """Raise :class:`FlightError` when the vehicle's or the load's state is older than
        :attr:`stale_s` (autopilot clock)."""
        tel = self.tel
        now = tel.now
        if now - tel.t_vehicle > self.stale_s:
            raise FlightError(f"vehicle state stale: no vehicle ODOMETRY for {self.stale_s:g} s")
        if now - tel.t > self.stale_s:
            raise FlightError(f"load state stale: no load ODOMETRY for {self.stale_s:g} s")

    def next_sample(self) -> None:
        """Wait for the next sample of the stream's clock, repeating the last answer every
        :data:`RESEND_S` while none comes; raise :class:`FlightError` when none comes for
        :data:`SILENT_S`, or the heartbeat or (where needed) the state is lost meanwhile."""
        count = self._count
        n = count()
        start = time.monotonic()
        while True:
            woke = self.poll(RESEND_S)
            if count() != n:
                return
            if time.monotonic() - start > SILENT_S:
                raise FlightError(self._silence())
            self.check_link()
            if self._need_state:
                self.check_state()
            if not woke and self._resend is not None:
                self._resend()

    def _run_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        """Answer sample after sample until ``done()``; :class:`FlightError` after ``timeout``
        s of the autopilot clock."""
        tel = self.tel
        t0 = tel.now
        while not done():
            if tel.now - t0 > timeout:
                raise FlightError(f"{what} not reached within {timeout:.0f} s")
            self._answer()
            self.next_sample()
            self.check_link()
            if self._need_state:
                self.check_state()

    def command(self, cmd: int, *params: float, component: int = AUTOPILOT_COMPID) -> int:
        """COMMAND_LONG, resent until its COMMAND_ACK comes (see the module docstring); the
        stream goes on meanwhile.

        Parameters
        ----------
        cmd : int
            MAV_CMD.
        *params : float
            param1.. (the rest 0).
        component : int
            The component addressed (the ACK must come from it).

        Returns
        -------
        int
            The MAV_RESULT of its COMMAND_ACK.

        Raises
        ------
        FlightError
            When no COMMAND_ACK comes within :data:`COMMAND_DEADLINE_S`.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        tel = self.tel
        key = (cmd, component)
        streaming = self._tick is not None and math.isfinite(tel.now)
        clock = (lambda: tel.now) if streaming else time.monotonic
        start = clock()
        retry, tries = COMMAND_RETRY_S, 0
        n, heard = self._count(), time.monotonic()
        while True:
            tel.acks.pop(key, None)
            self.send(mavlink.MAVLink_command_long_message(
                self.target_system, component, cmd, min(tries, 255), *p), command=cmd, params=p)
            tries += 1
            sent = clock()
            while key not in tel.acks:
                if clock() - start > COMMAND_DEADLINE_S:
                    raise FlightError(f"no COMMAND_ACK for command {cmd} within "
                                      f"{COMMAND_DEADLINE_S:g} s ({tries} tries)")
                if clock() - sent >= retry:
                    break
                woke = self.poll(RESEND_S)
                if key in tel.acks or not streaming:
                    continue
                if self._count() != n:
                    n, heard = self._count(), time.monotonic()
                elif time.monotonic() - heard > SILENT_S:
                    raise FlightError(self._silence())
                if self._answered != self._latest():
                    self._tick()  # type: ignore[misc]
                elif not woke and self._resend is not None:
                    self._resend()
                self.check_link()
            else:
                return tel.acks[key]
            retry = min(retry * COMMAND_BACKOFF, COMMAND_RETRY_MAX_S)

    def require(self, what: str, cmd: int, *params: float) -> None:
        """:meth:`command`, which must be ACCEPTED.

        Parameters
        ----------
        what : str
            What the command does, for the error message.
        cmd : int
            MAV_CMD.
        *params : float
            param1.. (the rest 0).

        Raises
        ------
        FlightError
            Unless the command is ACCEPTED (naming ``what`` and the latest STATUSTEXT), or
            when no COMMAND_ACK comes.
        """
        result = self.command(cmd, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            why = f" ({self.tel.statustext[-1]})" if self.tel.statustext else ""
            raise FlightError(f"{what} refused: MAV_RESULT {result}{why}")

    # ------------------------------------------------------------------ set-up
    def connect(self, timeout: float = 15.0, check: Callable[[], None] | None = None) -> None:
        """Wait for the autopilot's heartbeat, set the message intervals, get the home
        position and a first state (kicking a lockstep clock with pure ticks).

        Parameters
        ----------
        timeout : float
            Wall-clock seconds for the heartbeat, and again for the first state.
        check : callable, optional
            Called while waiting; may raise :class:`FlightError` (e.g. when the simulator's
            process has exited).

        Raises
        ------
        FlightError
            When the heartbeat or the first state does not come in time.
        """
        tel = self.tel
        deadline = time.monotonic() + timeout
        while tel.sysid == 0:
            if check is not None:
                check()
            if time.monotonic() > deadline:
                raise FlightError(f"no autopilot heartbeat within {timeout:.0f} s")
            self.poll(0.2)  # sends our own heartbeat; the autopilot's comes at 1 Hz
        self.target_system = tel.sysid
        self.link.mav.srcSystem = tel.sysid
        self.log.write("event", tel.t, text=f"autopilot system {tel.sysid} found")
        period_us = 1e6 / self.rate_hz
        C = mavlink
        intervals = [(C.MAVLINK_MSG_ID_ODOMETRY, period_us), (C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                     1e5)] + [(m, -1) for m in (
                         C.MAVLINK_MSG_ID_ATTITUDE, C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, C.MAVLINK_MSG_ID_HIGHRES_IMU,
                         C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]
        for msg_id, us in intervals:
            self.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        # the load's stream and the home position: asked again until they come (a tracker
        # that streams without answering commands is fine)
        self._serve(self.keepalive, on_load=False, need_state=False)
        deadline = time.monotonic() + timeout
        asked = -math.inf
        while not tel.has_state() or tel.home is None:
            if check is not None:
                check()
            now = time.monotonic()
            if now > deadline:
                missing = [what for what, ok in (
                    ("vehicle ODOMETRY", tel.vehicle_samples), ("load ODOMETRY", tel.load_samples),
                    ("HOME_POSITION", tel.home is not None)) if not ok]
                raise FlightError(f"no {' or '.join(missing)} from the autopilot within "
                                  f"{timeout:.0f} s")
            if now - asked >= REQUEST_RETRY_S:
                asked = now
                if not tel.load_samples:
                    self._payload_interval(period_us)
                if tel.home is None:
                    self.send(C.MAVLink_command_long_message(
                        self.target_system, AUTOPILOT_COMPID, C.MAV_CMD_REQUEST_MESSAGE, 0,
                        C.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0),
                        command=C.MAV_CMD_REQUEST_MESSAGE, params=[
                            C.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0])
            self._answer()
            if not self.poll(RESEND_S) and self._resend is not None:
                self._resend()
        if not math.isfinite(tel.heartbeat_t):  # it came before the first sample
            tel.heartbeat_t = tel.now

    def _payload_interval(self, period_us: float) -> None:
        self.send(mavlink.MAVLink_command_long_message(
            self.target_system, PAYLOAD_COMPID, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_ODOMETRY, period_us, 0, 0, 0, 0, 0),
            command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, target=PAYLOAD_COMPID)

    def estimate(self) -> Estimate:
        """The thesis state from the latest samples.

        Returns
        -------
        Estimate
            x16 and its flags; the cable from :attr:`cable` when set, else from the vehicle's
            and the load's positions.
        """
        t = self.tel
        if self.cable is not None:
            self.cable.update(t.t, t.v_load)
            return self.cable.estimate(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                       t.v_load)
        return estimate_from_euler(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                   t.v_load, self.L)

"""The offboard MAVLink client: the companion computer on one link, and the flight plan.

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
instead (:attr:`MavlinkClient.pure_ticks`). Waiting for a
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
is stale — no vehicle ODOMETRY, or no load ODOMETRY, for :attr:`MavlinkClient.stale_s` of the
autopilot clock —, the heartbeat is lost (:data:`HEARTBEAT_MISSES` in a row missed), nothing
that moves the loop on comes for :data:`SILENT_S` of wall clock (the link or the autopilot is
gone), or the autopilot leaves OFFBOARD.

:meth:`MavlinkClient.fly` is the flight plan: arm, take off (until the load hangs lifted and
settled, whatever the true cable length), stream the guidance's commands
(:mod:`offboard.flight.guidance`, sent by an output stage of :mod:`offboard.flight.outputs`) for
:data:`PRESTREAM_S`, OFFBOARD, the guidance for its duration, LAND, wait for the landed state,
disarm.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID, MAIN_OFFBOARD, PAYLOAD_COMPID, TAKEOFF
from offboard.flight.estimation import Estimate, estimate_from_euler
from offboard.flight.link import UdpLink, mavlink
from offboard.flight.log import FlightLog
from offboard.flight.telemetry import Telemetry

if TYPE_CHECKING:
    from offboard.flight.cable import LoadCable
    from offboard.flight.guidance import Guidance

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
ARM_TRIES, ARM_RETRY_S = 20, 0.25  # arming retried while pre-arm checks fail (autopilot clock)
MODE_LAG_S = 0.3  # autopilot s after the OFFBOARD ACK before a heartbeat must show it
PRESTREAM_S = 1.2  # autopilot s of setpoints before OFFBOARD (PX4 needs > 2 Hz for 1 s)
TAKEOFF_TIMEOUT_S = 30.0  # autopilot s
LAND_TIMEOUT_S = 40.0  # autopilot s
SETTLE_SPEED = 0.15  # m/s: the lifted load counts as settled below this speed ...
SETTLE_S = 1.0  # ... for this long (autopilot s) ...
STEADY_SPREAD_M = 0.02  # ... with its distance to the vehicle within this band
LIFT_MARGIN_M = 0.2  # the load is lifted this far above the ground it started on

#: A vehicle setpoint (:meth:`MavlinkClient.position_target`), NED: position (m), velocity
#: (m/s), acceleration (m/s²) — in SET_POSITION_TARGET_LOCAL_NED's field order — and yaw (rad).
SETPOINT_POS, SETPOINT_VEL, SETPOINT_ACC = slice(0, 3), slice(3, 6), slice(6, 9)
SETPOINT_PVA, SETPOINT_YAW, SETPOINT_SIZE = slice(0, 9), 9, 10
_IGNORE_ALL = 0x0DFF  # SET_POSITION_TARGET type_mask: no setpoint at all (a pure tick)
_HOLD = 0x09F8  # SET_POSITION_TARGET type_mask: position and yaw only

#: ``progress(t, mode_name, step_record)``, called after each control step.
Progress = Callable[[float, str, dict], None]


class FlightError(RuntimeError):
    """The flight could not go on (link lost, stale state, command refused, unsafe command)."""


class MavlinkClient:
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
        """The autopilot clock of the latest sample, µs (0 before any): the stamp of what
        answers it (a lockstep simulator takes a second message with the same stamp as a
        repeat)."""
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
        """:meth:`command`, raising :class:`FlightError` (naming ``what`` and the latest
        STATUSTEXT) unless it is ACCEPTED."""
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
        """The thesis state from the latest samples (the cable from :attr:`cable` when set)."""
        t = self.tel
        if self.cable is not None:
            self.cable.update(t.t, t.v_load)
            return self.cable.estimate(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                       t.v_load)
        return estimate_from_euler(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                   t.v_load, self.L)

    # ------------------------------------------------------------------ flight plan
    def _phase(self, name: str) -> None:
        self.phase = name
        self.log.write("event", self.tel.t, text=f"phase {name}")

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

    def _lifted(self) -> Callable[[], bool]:
        """The take-off's end: the autopilot holds in the air, the load is
        :data:`LIFT_MARGIN_M` above the ground it started on, and for :data:`SETTLE_S` it has
        moved slower than :data:`SETTLE_SPEED` at a distance from the vehicle steady within
        :data:`STEADY_SPREAD_M` — the vehicle carries it, whatever the cable's true length."""
        tel = self.tel
        ground = max(tel.p_load[2], float(tel.home[2]))  # NED z: the lower of the two
        window = [math.inf, math.inf, -math.inf]  # since when, shortest and longest distance
        in_air = mavlink.MAV_LANDED_STATE_IN_AIR

        def lifted() -> bool:
            d = math.dist(tel.p_vehicle, tel.p_load)
            if not (tel.mode != TAKEOFF and tel.landed_state == in_air
                    and tel.p_load[2] < ground - LIFT_MARGIN_M
                    and math.hypot(*tel.v_load) < SETTLE_SPEED):
                window[0] = math.inf
                return False
            lo, hi = min(window[1], d), max(window[2], d)
            if window[0] == math.inf or hi - lo > STEADY_SPREAD_M:
                window[:] = [tel.t, d, d]
            else:
                window[1], window[2] = lo, hi
            return tel.t - window[0] >= SETTLE_S

        return lifted

    def fly(self, guidance: Guidance, takeoff_rel_alt: float,
            progress: Progress | None = None) -> None:
        """The flight plan (see the module docstring).

        Parameters
        ----------
        guidance : Guidance
            What to fly in OFFBOARD (and pre-stream before it).
        takeoff_rel_alt : float
            Take-off altitude above home, m.
        progress : Progress, optional
            Called after each control step.

        Raises
        ------
        FlightError
            When the flight cannot go on; the caller hands the vehicle to the autopilot's LAND
            (:meth:`abort`).
        """
        C = mavlink
        tel = self.tel
        self._phase("arm")
        self._serve(self.keepalive, on_load=True, need_state=True)
        for _ in range(ARM_TRIES):
            if self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED:
                break
            self._run_until(lambda t0=tel.now: tel.now - t0 >= ARM_RETRY_S, 5.0,
                            "arming retry")
        else:
            texts = tel.statustext
            raise FlightError("arming refused" + (f": {texts[-1]}" if texts else ""))
        self._phase("takeoff")
        alt = tel.home_amsl + takeoff_rel_alt
        self.require("take-off", C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     alt)
        self._run_until(self._lifted(), TAKEOFF_TIMEOUT_S, "take-off (load lifted, settled)")
        d = math.dist(tel.p_vehicle, tel.p_load)
        self.log.write("event", tel.t, text=f"load lifted: {d:.3f} m from the vehicle "
                       f"(cable length {self.L:.3f} m)")
        self._phase("prestream")
        guidance.start(self.estimate())
        t_stream = tel.t
        self._serve(lambda: self._control(guidance, 0.0, progress), on_load=True,
                    need_state=True)
        self._run_until(lambda: tel.t - t_stream >= PRESTREAM_S, math.inf, "pre-stream")
        self.require("OFFBOARD", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     MAIN_OFFBOARD)
        self._phase("offboard")
        t_off = tel.t
        dt = 1.0 / self.rate_hz
        next_t = [t_off]

        def offboard_tick() -> None:
            t = tel.t
            if t >= next_t[0] - 1e-9:
                # the next sample's time as the autopilot stamps it (whole µs), when it
                # answers every control period as a lockstep simulator does
                t_next = round(t * 1e6 + 1e6 * dt) * 1e-6
                self._control(guidance, t - t_off, progress, t_next - t_off)
                next_t[0] += dt
            else:  # the autopilot ticks faster than we control: hold the last command
                self._resend()  # type: ignore[misc]
                self._answered = t

        self._serve(offboard_tick, on_load=True, need_state=True)
        while tel.t - t_off < guidance.duration - 1e-9:
            self._answer()
            self.next_sample()
            self.check_link()
            if tel.heartbeat_t > t_off + MODE_LAG_S and tel.mode != (MAIN_OFFBOARD, 0):
                raise FlightError(f"autopilot left OFFBOARD ({tel.mode_name})")
        self.land()

    def _control(self, guidance: Guidance, tau: float, progress: Progress | None,
                 next_tau: float | None = None) -> None:
        """One control step on the latest sample; the command goes out first, the
        bookkeeping (log, progress, the reference for ``next_tau``) overlaps the autopilot's
        work on the next sample."""
        self.check_state()
        est = self.estimate()
        cmd = guidance.step(tau, est)
        guidance.output.send(cmd)
        self._resend = lambda: guidance.output.send(cmd)
        self._answered = self.tel.t
        rec = guidance.record()
        self.log.write("step", self.tel.t, phase=self.phase, tau=tau, x=est.values,
                       cable_angle=est.cable_angle, slack=est.slack, singular=est.singular,
                       mode=self.tel.mode_name, **rec)
        if progress is not None:
            progress(self.tel.t, self.tel.mode_name, rec)
        if next_tau is not None:
            guidance.prepare(next_tau)

    def land(self) -> None:
        """LAND, wait for the landed state (EXTENDED_SYS_STATE), disarm. Until LAND is
        acknowledged the samples are answered as before (at the end of a flight: the guidance's
        control step), then with pure ticks, which need no state of the vehicle or the load."""
        C = mavlink
        tel = self.tel
        self._phase("land")
        if not tel.armed and tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND:
            self._phase("done")  # already down (never took off, or the autopilot landed)
            return
        self.require("LAND", C.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                     math.nan)
        self._serve(self.keepalive, on_load=False, need_state=False)
        self._run_until(lambda: tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND,
                        LAND_TIMEOUT_S, "landed state")
        self._phase("disarm")
        if tel.armed:
            result = self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            if result != C.MAV_RESULT_ACCEPTED and tel.armed:
                raise FlightError(f"disarm refused: MAV_RESULT {result}")
        self._run_until(lambda: not tel.armed, 5.0, "disarmed heartbeat")
        self._phase("done")

    def abort(self, reason: str) -> bool:
        """Hand the vehicle to the autopilot's LAND and see it down. Never raises.

        Parameters
        ----------
        reason : str
            Written to the log.

        Returns
        -------
        bool
            True if it landed and disarmed.
        """
        self.log.write("event", self.tel.t, text=f"abort: {reason}")
        # pure ticks from now on: they need neither the guidance nor the state (an abort's
        # landing goes on without the vehicle's or the load's samples)
        self._serve(self.keepalive, on_load=False, need_state=False)
        try:
            self.land()
            return True
        except FlightError as exc:
            self.log.write("event", self.tel.t, text=f"abort: landing not confirmed: {exc}")
            return False

"""The offboard MAVLink client: the companion computer on one link, and the flight plan.

The client is a companion computer (HEARTBEAT as ``MAV_TYPE_ONBOARD_CONTROLLER``, component
``MAV_COMP_ID_ONBOARD_COMPUTER``) on one UDP link (:mod:`offboard.flight.link`) to a PX4
autopilot or the emulated one. It needs per control step the vehicle's ODOMETRY from the
autopilot and the load's ODOMETRY from the payload tracker (:mod:`offboard.flight.telemetry`);
it asks for both at the control rate and turns the other high-rate streams of its link off.

The loop is driven by the load samples: each new sample (its ``time_usec`` is the clock) gives
one control step and one command. Against a lockstep simulator each command advances simulated
time by one tick, so the same loop runs as fast as both sides compute; against a real-time
autopilot it runs at the telemetry rate.

:meth:`MavlinkClient.fly` is the flight plan: arm, take off (the load lifts off the ground),
stream the guidance's commands (:mod:`offboard.flight.guidance`, sent by an output stage of
:mod:`offboard.flight.outputs`) for :data:`PRESTREAM_S`, OFFBOARD, the guidance for its
duration, LAND, wait for the landed state, disarm. The link watchdog aborts to the autopilot's
LAND when its heartbeat is lost (:data:`HEARTBEAT_TIMEOUT_S`), the state goes stale
(:data:`STALE_S`), or the autopilot leaves OFFBOARD.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID, MAIN_AUTO, MAIN_OFFBOARD, PAYLOAD_COMPID, SUB_TAKEOFF
from offboard.flight.estimation import Estimate, estimate_from_euler
from offboard.flight.link import UdpLink, mavlink
from offboard.flight.log import FlightLog
from offboard.flight.telemetry import Telemetry

if TYPE_CHECKING:
    from offboard.flight.guidance import Guidance

HEARTBEAT_TIMEOUT_S = 3.0  # s without an autopilot heartbeat (autopilot clock), or without
#                            any autopilot message (wall clock): link lost
STALE_S = 0.5  # wall clock without a new load sample: state stale
RESEND_S = 0.05  # wall clock: repeat the last command when no sample came (lost datagram)
COMMAND_TIMEOUT_S = 0.5  # wall clock per COMMAND_LONG attempt
COMMAND_TRIES = 3
ARM_TRIES, ARM_RETRY_S = 20, 0.25  # arming retried while pre-arm checks fail (autopilot clock)
MODE_LAG_S = 0.3  # simulated s after the OFFBOARD ACK before a heartbeat must show it
PRESTREAM_S = 1.2  # simulated s of setpoints before OFFBOARD (PX4 needs > 2 Hz for 1 s)
TAKEOFF_TIMEOUT_S = 30.0  # simulated s
LAND_TIMEOUT_S = 40.0  # simulated s
SETTLE_SPEED = 0.15  # m/s: load counts as settled after take-off below this speed
SETTLE_S = 1.0  # ... for this long (simulated s)

#: A vehicle setpoint (:meth:`MavlinkClient.position_target`), NED: position (m), velocity
#: (m/s), acceleration (m/s²) — in SET_POSITION_TARGET_LOCAL_NED's field order — and yaw (rad).
SETPOINT_POS, SETPOINT_VEL, SETPOINT_ACC = slice(0, 3), slice(3, 6), slice(6, 9)
SETPOINT_PVA, SETPOINT_YAW, SETPOINT_SIZE = slice(0, 9), 9, 10
_IGNORE_ALL = 0x0DFF  # SET_POSITION_TARGET type_mask: no setpoint at all (a pure tick)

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
    """

    def __init__(self, link: UdpLink, log: FlightLog, cable_length: float,
                 rate_hz: float = 250.0) -> None:
        self.link = link
        self.log = log
        self.L = float(cable_length)
        self.rate_hz = float(rate_hz)
        self.tel = Telemetry(log)
        self._handle = self.tel.update  # what poll() hands each received message to
        self.target_system = 1
        self._last_hb_sent = -math.inf
        self._resend: Callable[[], None] | None = None
        self.phase = "connect"
        link.tlog = log.tlog

    # ------------------------------------------------------------------ wire
    def time_usec(self) -> int:
        """The autopilot clock of the latest sample, µs (0 before any)."""
        t = self.tel.t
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
        lockstep simulator's clock moving while the autopilot flies (take-off, land)."""
        self.position_target(np.zeros(SETPOINT_SIZE), _IGNORE_ALL)

    def poll(self, timeout: float) -> bool:
        """Receive and take in what comes (sending our heartbeat when due).

        Parameters
        ----------
        timeout : float
            Wall-clock seconds to receive for.

        Returns
        -------
        bool
            True as soon as a new load sample came.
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

    def check_link(self) -> None:
        """Raise :class:`FlightError` when the autopilot's heartbeat is lost."""
        tel = self.tel
        if (time.monotonic() - tel.autopilot_wall > HEARTBEAT_TIMEOUT_S
                or tel.t - tel.heartbeat_t > HEARTBEAT_TIMEOUT_S):
            raise FlightError("autopilot heartbeat lost")

    def next_sample(self) -> None:
        """Wait for the next load sample, repeating the last command every :data:`RESEND_S`;
        raise :class:`FlightError` when none comes for :data:`STALE_S` or the link is lost."""
        start = time.monotonic()
        while not self.poll(RESEND_S):
            self.check_link()
            if time.monotonic() - start > STALE_S:
                raise FlightError(f"state stale: no load sample for {STALE_S} s")
            if self._resend is not None:
                self._resend()

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG to the autopilot, resent up to :data:`COMMAND_TRIES` times.

        Parameters
        ----------
        cmd : int
            MAV_CMD.
        *params : float
            param1.. (the rest 0).

        Returns
        -------
        int
            The MAV_RESULT of its COMMAND_ACK.

        Raises
        ------
        FlightError
            When no COMMAND_ACK comes.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for confirmation in range(COMMAND_TRIES):
            self.tel.acks.pop(cmd, None)
            self.send(mavlink.MAVLink_command_long_message(
                self.target_system, AUTOPILOT_COMPID, cmd, confirmation, *p),
                command=cmd, params=p)
            deadline = time.monotonic() + COMMAND_TIMEOUT_S
            while time.monotonic() < deadline:
                self.poll(deadline - time.monotonic())
                if cmd in self.tel.acks:
                    return self.tel.acks[cmd]
        raise FlightError(f"no COMMAND_ACK for command {cmd}")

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
        position and a first state (kicking a lockstep clock with keep-alives).

        Parameters
        ----------
        timeout : float
            Wall-clock seconds for the heartbeat, and again for the first state.
        check : callable, optional
            Called while waiting for the heartbeat; may raise :class:`FlightError` (e.g. when
            the simulator's process has exited).

        Raises
        ------
        FlightError
            When the heartbeat or the first state does not come in time.
        """
        deadline = time.monotonic() + timeout
        while self.tel.sysid == 0:
            if check is not None:
                check()
            if time.monotonic() > deadline:
                raise FlightError(f"no autopilot heartbeat within {timeout:.0f} s")
            self.poll(0.2)  # sends our own heartbeat; the autopilot's comes at 1 Hz
        self.target_system = self.tel.sysid
        self.link.mav.srcSystem = self.tel.sysid
        self.log.write("event", self.tel.t, text=f"autopilot system {self.tel.sysid} found")
        period_us = 1e6 / self.rate_hz
        C = mavlink
        intervals = [(C.MAVLINK_MSG_ID_ODOMETRY, period_us), (C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                     1e5)] + [(m, -1) for m in (
                         C.MAVLINK_MSG_ID_ATTITUDE, C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, C.MAVLINK_MSG_ID_HIGHRES_IMU,
                         C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]
        for msg_id, us in intervals:
            self.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        self._payload_interval(period_us)
        self.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
        self._resend = self.keepalive
        self.keepalive()
        deadline = time.monotonic() + timeout
        while not self.tel.has_state() or self.tel.home is None:
            if time.monotonic() > deadline:
                raise FlightError("no vehicle ODOMETRY or HOME_POSITION from the autopilot")
            self.next_sample()
            self.keepalive()

    def _payload_interval(self, period_us: float) -> None:
        self.send(mavlink.MAVLink_command_long_message(
            self.target_system, PAYLOAD_COMPID, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_ODOMETRY, period_us, 0, 0, 0, 0, 0),
            command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, target=PAYLOAD_COMPID)

    def estimate(self) -> Estimate:
        """The thesis state from the latest samples."""
        t = self.tel
        return estimate_from_euler(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                   t.v_load, self.L)

    # ------------------------------------------------------------------ flight plan
    def _phase(self, name: str) -> None:
        self.phase = name
        self.log.write("event", self.tel.t, text=f"phase {name}")

    def _fly_autopilot(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        """Keep the clock moving with keep-alives until ``done()`` (simulated ``timeout`` s)."""
        t0 = self.tel.t
        self._resend = self.keepalive
        while not done():
            if self.tel.t - t0 > timeout:
                raise FlightError(f"{what} not reached within {timeout:.0f} s")
            self.keepalive()
            self.next_sample()
            self.check_link()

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
        self._phase("arm")
        for _ in range(ARM_TRIES):
            if self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED:
                break
            self._fly_autopilot(lambda t0=self.tel.t: self.tel.t - t0 >= ARM_RETRY_S, 5.0,
                                "arming retry")
        else:
            texts = self.tel.statustext
            raise FlightError("arming refused" + (f": {texts[-1]}" if texts else ""))
        self._phase("takeoff")
        alt = self.tel.home_amsl + takeoff_rel_alt
        self.require("take-off", C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     alt)
        settled = [math.inf]

        def airborne() -> bool:
            tel = self.tel
            lifted = (tel.mode != (MAIN_AUTO, SUB_TAKEOFF)
                      and tel.landed_state == C.MAV_LANDED_STATE_IN_AIR
                      and not self.estimate().slack
                      and math.hypot(*tel.v_load) < SETTLE_SPEED)
            if not lifted:
                settled[0] = math.inf
                return False
            settled[0] = min(settled[0], tel.t)
            return tel.t - settled[0] >= SETTLE_S

        self._fly_autopilot(airborne, TAKEOFF_TIMEOUT_S, "take-off (load lifted, settled)")
        self._phase("prestream")
        guidance.start(self.estimate())
        t_stream = self.tel.t
        self._resend = None
        while self.tel.t - t_stream < PRESTREAM_S:
            self._step(guidance, 0.0, progress)
        self.require("OFFBOARD", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     MAIN_OFFBOARD)
        self._phase("offboard")
        t_off = self.tel.t
        dt = 1.0 / self.rate_hz
        next_t = t_off
        while self.tel.t - t_off < guidance.duration - 1e-9:
            if self.tel.t >= next_t - 1e-9:
                # the next sample's time as the autopilot stamps it (whole µs), when it
                # answers every control period as a lockstep simulator does
                t_next = round(self.tel.t * 1e6 + 1e6 * dt) * 1e-6
                self._step(guidance, self.tel.t - t_off, progress, t_next - t_off)
                next_t += dt
            else:  # the autopilot ticks faster than we control: hold the last command
                self._resend()
                self.next_sample()
            if self.tel.heartbeat_t > t_off + MODE_LAG_S and self.tel.mode != (MAIN_OFFBOARD, 0):
                raise FlightError(f"autopilot left OFFBOARD ({self.tel.mode_name})")
        self.land()

    def _step(self, guidance: Guidance, tau: float, progress: Progress | None,
              next_tau: float | None = None) -> None:
        """One control step; the command goes out first, the bookkeeping (log, progress, the
        reference for ``next_tau``) overlaps the autopilot's work on the next sample."""
        est = self.estimate()
        cmd = guidance.step(tau, est)
        guidance.output.send(cmd)
        self._resend = lambda: guidance.output.send(cmd)
        rec = guidance.record()
        self.log.write("step", self.tel.t, phase=self.phase, tau=tau, x=est.values,
                      cable_angle=est.cable_angle, slack=est.slack, singular=est.singular,
                      mode=self.tel.mode_name, **rec)
        if progress is not None:
            progress(self.tel.t, self.tel.mode_name, rec)
        if next_tau is not None:
            guidance.prepare(next_tau)
        self.check_link()  # before the wait, which checks it again when no sample comes
        self.next_sample()

    def land(self) -> None:
        """LAND, wait for the landed state (EXTENDED_SYS_STATE), disarm."""
        C = mavlink
        self._phase("land")
        if not self.tel.armed and self.tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND:
            self._phase("done")  # already down (never took off, or the autopilot landed)
            return
        self.require("LAND", C.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                     math.nan)
        self._fly_autopilot(lambda: self.tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND,
                            LAND_TIMEOUT_S, "landed state")
        self._phase("disarm")
        if self.tel.armed:
            result = self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            if result != C.MAV_RESULT_ACCEPTED and self.tel.armed:
                raise FlightError(f"disarm refused: MAV_RESULT {result}")
        self._fly_autopilot(lambda: not self.tel.armed, 5.0, "disarmed heartbeat")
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
        try:
            self.land()
            return True
        except FlightError as exc:
            self.log.write("event", self.tel.t, text=f"abort: landing not confirmed: {exc}")
            return False

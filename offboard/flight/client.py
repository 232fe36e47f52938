"""The offboard MAVLink client: the flight plan, flown by the companion computer on one link.

:class:`MavlinkClient` is a :class:`~offboard.flight.companion.Companion` (heartbeat, the stream
that never pauses, commands and their ACKs, the watchdog) with the flight plan
(:meth:`MavlinkClient.fly`): arm, take off (until the load hangs lifted and settled, whatever the
true cable length), stream the guidance's commands (:mod:`offboard.flight.guidance`, sent by an
output stage of :mod:`offboard.flight.outputs`) for :data:`PRESTREAM_S`, OFFBOARD, the guidance
for its duration (aborted when the autopilot leaves OFFBOARD), LAND, wait for the landed state,
disarm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavwire.px4 import MAIN_OFFBOARD, TAKEOFF
from offboard.flight.companion import Companion, FlightError
from offboard.flight.link import mavlink

if TYPE_CHECKING:
    from offboard.flight.guidance import Guidance

ARM_TRIES, ARM_RETRY_S = 20, 0.25  # arming retried while pre-arm checks fail (autopilot clock)
MODE_LAG_S = 0.3  # autopilot s after the OFFBOARD ACK before a heartbeat must show it
PRESTREAM_S = 1.2  # autopilot s of setpoints before OFFBOARD (PX4 needs > 2 Hz for 1 s)
TAKEOFF_TIMEOUT_S = 30.0  # autopilot s
LAND_TIMEOUT_S = 40.0  # autopilot s
SETTLE_SPEED = 0.15  # m/s: the lifted load counts as settled below this speed ...
SETTLE_S = 1.0  # ... for this long (autopilot s) ...
STEADY_SPREAD_M = 0.02  # ... with its distance to the vehicle within this band
LIFT_MARGIN_M = 0.2  # the load is lifted this far above the ground it started on

#: ``progress(t, mode_name, step_record)``, called after each control step.
Progress = Callable[[float, str, dict], None]


class MavlinkClient(Companion):
    """The companion computer on one link and the flight plan it flies (see the module
    docstring).

    Parameters
    ----------
    link, log, cable_length, rate_hz, pure_ticks
        As for :class:`~offboard.flight.companion.Companion`.
    """

    def _phase(self, name: str) -> None:
        self.phase = name
        self.log.write("event", self.tel.t, text=f"phase {name}")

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

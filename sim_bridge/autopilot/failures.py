"""MAV_CMD_INJECT_FAILURE as PX4 1.18 SITL answers it, with the failures this simulator can
simulate, a mixin of ``Autopilot``.

As PX4's commander, the command is DENIED while ``SYS_FAILURE_EN`` is 0 (PX4 SITL's default is
1). With it enabled, PX4 SIH accepts OFF and STUCK (and for some units WRONG) for its sensors,
GPS, airspeed, vision, battery and motors, and answers UNSUPPORTED for the rest
(``docs/conformance.md`` has the table). The emulator has no sensors of its own (its telemetry
is the plant's state), so it simulates, and ACCEPTS:

* GPS (unit 4, instance 0 or 1) OFF: GPS_RAW_INT without a fix (fix type 0, latitude and
  longitude 0, satellites unknown) and SYS_STATUS's GPS unhealthy, as PX4 sends it; STUCK:
  GPS_RAW_INT frozen at the position and altitude of the command, ground speed 0. The other
  position messages go on (they are the estimator's in PX4, which coasts on without GPS);
* a motor (unit 101; instance 1..4 one motor, 0 all) OFF: its command 0; STUCK: its command
  held at the value it had;
* the battery (unit 100) OFF: the charge falls to 0 in :data:`BATTERY_DRAIN_S` (PX4 SIH's falls
  in about 6 s), with "Low battery" at ``BATTERY_LOW``; arming is then refused ("Arming denied:
  Resolve system health failures first") and, in the air, the vehicle lands at
  ``BATTERY_EMERGENCY``;

and OK ends the failure. Every other unit and type, PX4's accepted gyro, accelerometer,
magnetometer, barometer, airspeed and vision failures included, is UNSUPPORTED.

Uses ``ModeMachine._enter`` (Land on an empty battery); extends ``ModeMachine.prearm_failure``
and ``ModeMachine._state_machine`` through ``super()``, so ``Autopilot`` lists it before
``Navigation`` and ``ModeMachine``.
"""

from __future__ import annotations

from collections.abc import Sequence

from mavwire.px4 import LAND
from sim_bridge.autopilot.modes import BATTERY_ENDURANCE_S
from sim_bridge.autopilot.replies import ACCEPTED, DENIED, UNSUPPORTED
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink

C = mavlink
UNIT_GPS = C.FAILURE_UNIT_SENSOR_GPS
UNIT_BATTERY = C.FAILURE_UNIT_SYSTEM_BATTERY
UNIT_MOTOR = C.FAILURE_UNIT_SYSTEM_MOTOR
OK, OFF, STUCK = C.FAILURE_TYPE_OK, C.FAILURE_TYPE_OFF, C.FAILURE_TYPE_STUCK
#: unit -> the failure types simulated (OK ends a failure)
SIMULATED = {UNIT_GPS: (OK, OFF, STUCK), UNIT_MOTOR: (OK, OFF, STUCK), UNIT_BATTERY: (OK, OFF)}
MOTORS = 4

BATTERY_DRAIN_S = 5.0  # s from the failure to an empty battery
BATTERY_LOW = 0.15  # PX4's BAT_LOW_THR
BATTERY_EMERGENCY = 0.05  # PX4's BAT_EMERGEN_THR


class Failures(AutopilotState):
    """Failure injection (module docstring)."""

    def inject_failure(self, p: list[float]) -> int:
        """MAV_CMD_INJECT_FAILURE: param1 unit, param2 type, param3 instance.

        Parameters
        ----------
        p : list of float
            param1..param7.

        Returns
        -------
        int
            MAV_RESULT: DENIED while ``SYS_FAILURE_EN`` is 0, UNSUPPORTED for what is not
            simulated (module docstring), else ACCEPTED.
        """
        if int(self.params["SYS_FAILURE_EN"].value) == 0:
            return DENIED
        unit, kind, instance = int(p[0]), int(p[1]), int(p[2])
        if kind not in SIMULATED.get(unit, ()):
            return UNSUPPORTED
        if unit == UNIT_GPS:
            if instance not in (0, 1):
                return UNSUPPORTED
            self.gps_failure = kind
            self._gps_stuck_at = tuple(float(c) for c in self.plant.vehicle_position()) \
                if kind == STUCK else None
        elif unit == UNIT_MOTOR:
            if not 0 <= instance <= MOTORS:
                return UNSUPPORTED
            for i in range(MOTORS) if instance == 0 else (instance - 1,):
                if kind == OK:
                    self._motor_failures.pop(i, None)
                else:
                    self._motor_failures[i] = (kind, float(self._motors[i]))
        else:
            if kind == OK:
                self._battery_off = None
            elif self._battery_off is None:
                self._battery_off = (self.t, self._battery_model())
            self._battery_said = False
        return ACCEPTED

    # ------------------------------------------------------------------ effects
    def failed_motors(self, motors: Sequence[float]) -> Sequence[float]:
        """The motor commands with the motor failures applied.

        Parameters
        ----------
        motors : sequence of float, shape (4,)
            The commands in [0, 1].

        Returns
        -------
        sequence of float, shape (4,)
            ``motors`` itself when no motor has failed, else a list: 0 for a motor OFF, the
            held value for one STUCK.
        """
        if not self._motor_failures:
            return motors
        out = [float(w) for w in motors]
        for i, (kind, held) in self._motor_failures.items():
            out[i] = 0.0 if kind == OFF else held
        return out

    def gps_position(self) -> tuple[float, float, float] | None:
        """Where GPS_RAW_INT puts the vehicle: None for its own position, or the position the
        GPS is stuck at (NED, m).

        Returns
        -------
        tuple of (float, float, float) or None
            The local NED position (m) where the GPS is stuck; None while it is not stuck.
        """
        return self._gps_stuck_at

    def _battery_model(self) -> float:
        """The charge by use alone (fraction): linear over the armed time."""
        return max(0.0, 1.0 - self._armed_time / BATTERY_ENDURANCE_S)

    def battery_fraction(self) -> float:
        """The battery's charge, fraction in [0, 1] (the battery failure drains it).

        Returns
        -------
        float
            Charge in [0, 1]: linear over the armed time (``BATTERY_ENDURANCE_S`` from full),
            and, after a battery failure, falling to 0 in :data:`BATTERY_DRAIN_S`.
        """
        charge = self._battery_model()
        if self._battery_off is None:
            return charge
        t0, c0 = self._battery_off
        return min(charge, max(0.0, c0 * (1.0 - (self.t - t0) / BATTERY_DRAIN_S)))

    def prearm_failure(self, mode: tuple[int, int] | None = None) -> str | None:
        """As :meth:`ModeMachine.prearm_failure`; a failed battery below ``BATTERY_LOW``
        refuses arming.

        Parameters
        ----------
        mode : tuple of (int, int) or None
            PX4 (main, sub) mode to check arming in; None: the current one.

        Returns
        -------
        str or None
            The STATUSTEXT PX4 would send, or None when arming would pass.
        """
        if self._battery_off is not None and self.battery_fraction() < BATTERY_LOW:
            return "Arming denied: Resolve system health failures first"
        return super().prearm_failure(mode)

    def _state_machine(self) -> None:
        """As :meth:`Navigation._state_machine`, then the battery failure's warning and, in the
        air, its landing."""
        super()._state_machine()
        if self._battery_off is None:
            return
        charge = self.battery_fraction()
        if charge < BATTERY_LOW and not self._battery_said:
            self._battery_said = True
            self.say("Low battery", C.MAV_SEVERITY_WARNING)
        if charge < BATTERY_EMERGENCY and self.armed and not self.landed and self.mode != LAND:
            self.say("Failsafe activated: battery emergency, landing",
                     C.MAV_SEVERITY_CRITICAL)
            self.failsafe = True
            self._enter(LAND)

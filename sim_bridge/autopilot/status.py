"""What the autopilot reports: the HEARTBEAT's modes and system status as PX4 sets them, the
landed state, and the :class:`~sim_bridge.snapshot.Snapshot` telemetry is encoded from.

Uses ``ModeMachine.prearm_failure`` (as the other jobs extend it),
``Failures.battery_fraction`` and ``Failures.gps_position``, and ``Navigation.mission_status``.
"""

from __future__ import annotations

from collections.abc import Iterator

from mavwire.px4 import (
    LAND,
    MAIN_ACRO,
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_MANUAL,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    MAIN_STABILIZED,
    TAKEOFF,
    pack_custom_mode,
)
from sim_bridge.autopilot.failures import OFF
from sim_bridge.autopilot.orbit import ORBIT
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink
from sim_bridge.physics import SlungLoadPlant
from sim_bridge.snapshot import Snapshot


class StatusReport(AutopilotState):
    """The vehicle's status as telemetry reports it (a mixin of ``Autopilot``)."""

    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode``.

        Returns
        -------
        int
            The mode packed as ``px4_custom_mode.h`` (main mode bits 16-23, sub mode 24-31).
        """
        return pack_custom_mode(*self.mode)

    def base_mode(self) -> int:
        """HEARTBEAT ``base_mode`` as PX4 sets it (``get_mavlink_navigation_mode``).

        Returns
        -------
        int
            CUSTOM_MODE_ENABLED, with AUTO, STABILIZE and GUIDED in the AUTO modes and OFFBOARD;
            MANUAL_INPUT and STABILIZE in Altitude, Manual (a multicopter's is stabilized) and
            Stabilized, and GUIDED too in Position; MANUAL_INPUT alone in Acro; STABILIZE alone
            in Orbit; SAFETY_ARMED when armed.
        """
        C = mavlink
        auto = (C.MAV_MODE_FLAG_AUTO_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
                | C.MAV_MODE_FLAG_GUIDED_ENABLED)
        manual = C.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
        flags = {MAIN_AUTO: auto, MAIN_OFFBOARD: auto, MAIN_ALTCTL: manual,
                 MAIN_POSCTL: manual | C.MAV_MODE_FLAG_GUIDED_ENABLED, MAIN_MANUAL: manual,
                 MAIN_STABILIZED: manual, MAIN_ACRO: C.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED}
        mode_flags = C.MAV_MODE_FLAG_STABILIZE_ENABLED if self.mode == ORBIT else \
            flags[self.mode[0]]
        m = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mode_flags
        if self.armed:
            m |= C.MAV_MODE_FLAG_SAFETY_ARMED
        return m

    def system_status(self) -> int:
        """HEARTBEAT ``system_status`` as PX4's.

        Returns
        -------
        int
            MAV_STATE: FLIGHT_TERMINATION after a termination, CRITICAL while armed in a
            failsafe, ACTIVE armed, STANDBY disarmed.
        """
        if self.terminated:
            return mavlink.MAV_STATE_FLIGHT_TERMINATION
        if not self.armed:
            return mavlink.MAV_STATE_STANDBY
        return mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE ``landed_state``.

        Returns
        -------
        int
            MAV_LANDED_STATE: ON_GROUND, TAKEOFF, LANDING or IN_AIR.
        """
        if self.landed and not (self.armed and self.mode == TAKEOFF):
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode == TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode == LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _status_fields(self) -> tuple[int, int, int, int]:
        """HEARTBEAT base mode, custom mode, system status and the landed state, recomputed
        only when what they depend on changed."""
        key = (self.armed, self.mode, self.failsafe, self.terminated, self.plant.vehicle_landed)
        cached_key, fields = self._status
        if key != cached_key:
            fields = (self.base_mode(), self.custom_mode(), self.system_status(),
                      self.landed_state())
            self._status = (key, fields)
        return fields

    def snapshot(self) -> Snapshot:
        """The vehicle as telemetry reports it now.

        Returns
        -------
        Snapshot
            Time, vehicle and load state, arming, HEARTBEAT fields, battery, home, pre-arm
            check, throttle, mission progress, the GPS's state.
        """
        plant = self.plant
        s = plant.raw_state()
        base, custom, status, landed = self._status_fields()
        return Snapshot(
            plant.t, s[0:3], s[3:6], s[6:10], s[10:13], _SpecificForce(plant), s[13:16],
            s[16:19], self.armed, base, custom, status, landed,
            self.battery_fraction(), self.home, self.opts.yaw, self.prearm_failure,
            float(sum(self._motors)) / len(self._motors), self.mission_status(),
            self.gps_failure != OFF, self.gps_position())


class _SpecificForce:
    """The plant's accelerometer reading as a lazy 3-sequence: evaluated when first read (only
    HIGHRES_IMU needs it), which telemetry does before the plant steps again."""

    def __init__(self, plant: SlungLoadPlant) -> None:
        self._plant = plant
        self._value: list[float] | None = None

    def _get(self) -> list[float]:
        if self._value is None:
            self._value = self._plant.specific_force().tolist()
        return self._value

    def __getitem__(self, i: int) -> float:
        return self._get()[i]

    def __len__(self) -> int:
        return 3

    def __iter__(self) -> Iterator[float]:
        return iter(self._get())

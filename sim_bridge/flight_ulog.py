"""The emulator's flight logs: one ULog file per armed period, with PX4's topics, in simulated
time.

As PX4's logger with its default ``SDLOG_MODE`` 0, a file is opened when the vehicle arms and
closed when it disarms (or when the simulator stops), named after the wall-clock time (UTC) of
arming as PX4 names its logs: ``DIR/YYYY-MM-DD/HH_MM_SS.ulg``. Every ``timestamp`` is µs of the
simulator's clock (the same clock as the MAVLink ``time_usec`` fields), the first sample at the
first tick of the armed period and the last at the tick that disarmed.

Topics (PX4's names, fields and units; ``docs/sim.md`` lists them), sampled at the end of a tick:

- at :data:`FAST_HZ`: ``vehicle_local_position``, ``vehicle_attitude``,
  ``vehicle_angular_velocity``, ``actuator_motors``, ``actuator_outputs``,
  ``vehicle_thrust_setpoint``, ``vehicle_torque_setpoint``, and ``slung_load``, the load's state
  (a topic of its own: PX4 has none for it);
- at :data:`SLOW_HZ`, and at once on a change of arming, mode, failsafe or landed state:
  ``vehicle_status``, ``vehicle_land_detected``, ``vehicle_global_position``, ``battery_status``.

The values are the simulation's truth (no estimator: the ``eph``/``epv`` error figures are 0).
The motor values are the plant's motors (the commands after the motor lag); thrust and torque are
their wrench by the mixer's forward map, normalized as PX4's setpoints (by the thrust of all
rotors at full command and by the largest torque about each axis).
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
import time
from pathlib import Path

from mavwire.px4 import ALTCTL, HOLD, LAND, MISSION, OFFBOARD, POSCTL, RTL, TAKEOFF
from mixer.mixer import mixer_for
from sim_bridge.autopilot import Autopilot
from sim_bridge.autopilot.orbit import NAV_STATE_ORBIT, ORBIT
from sim_bridge.autopilot.params import COUNTER_PARAMS, PARAM_INT32, counter_values
from sim_bridge.link import mavlink
from sim_bridge.snapshot import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG
from sim_bridge.ulog import Format, Topic, ULogWriter

FAST_HZ = 50.0  # attitude, position, rates, motors, wrench, load
SLOW_HZ = 10.0  # status, land detector, global position, battery

#: vehicle_status.nav_state of each emulated mode (PX4's NAVIGATION_STATE_*)
NAV_STATE: dict[tuple[int, int], int] = {
    ALTCTL: 1, POSCTL: 2, MISSION: 3, HOLD: 4, RTL: 5, OFFBOARD: 14, TAKEOFF: 17, LAND: 18,
    ORBIT: NAV_STATE_ORBIT,
}
NAV_STATE_TERMINATION = 13
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
_BATTERY_CELLS = 4
_MOTORS = 4

_U64, _F32, _F64, _U8, _BOOL = "uint64_t", "float", "double", "uint8_t", "bool"

#: the topics, each field as PX4's message generator lays it out (by size, then as declared)
FORMATS: tuple[Format, ...] = (
    Format("vehicle_local_position", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_U64, "ref_timestamp"),
        (_F64, "ref_lat"), (_F64, "ref_lon"),
        (_F32, "x"), (_F32, "y"), (_F32, "z"), (_F32, "vx"), (_F32, "vy"), (_F32, "vz"),
        (_F32, "z_deriv"), (_F32, "ax"), (_F32, "ay"), (_F32, "az"), (_F32, "heading"),
        (_F32, "ref_alt"), (_F32, "dist_bottom"), (_F32, "eph"), (_F32, "epv"), (_F32, "evh"),
        (_F32, "evv"),
        (_BOOL, "xy_valid"), (_BOOL, "z_valid"), (_BOOL, "v_xy_valid"), (_BOOL, "v_z_valid"),
        (_BOOL, "heading_good_for_control"), (_BOOL, "xy_global"), (_BOOL, "z_global"),
        (_BOOL, "dist_bottom_valid"),
    ]),
    Format("vehicle_attitude", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F32, "q", 4),
        (_F32, "delta_q_reset", 4), (_U8, "quat_reset_counter"),
    ]),
    Format("vehicle_angular_velocity", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F32, "xyz", 3),
        (_F32, "xyz_derivative", 3),
    ]),
    Format("actuator_motors", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F32, "control", 12),
        ("uint16_t", "reversible_flags"),
    ]),
    Format("actuator_outputs", [
        (_U64, "timestamp"), ("uint32_t", "noutputs"), (_F32, "output", 16),
    ]),
    Format("vehicle_thrust_setpoint", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F32, "xyz", 3),
    ]),
    Format("vehicle_torque_setpoint", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F32, "xyz", 3),
    ]),
    Format("slung_load", [
        (_U64, "timestamp"),
        (_F32, "x"), (_F32, "y"), (_F32, "z"), (_F32, "vx"), (_F32, "vy"), (_F32, "vz"),
        (_F32, "cable_alpha"), (_F32, "cable_beta"), (_F32, "distance"), (_F32, "tension"),
        (_BOOL, "taut"), (_BOOL, "grounded"),
    ]),
    Format("vehicle_status", [
        (_U64, "timestamp"), (_U64, "armed_time"), (_U64, "takeoff_time"),
        (_U64, "nav_state_timestamp"),
        ("uint32_t", "valid_nav_states_mask"), ("uint32_t", "can_set_nav_states_mask"),
        (_U8, "arming_state"), (_U8, "nav_state_user_intention"), (_U8, "nav_state"),
        (_U8, "hil_state"), (_U8, "vehicle_type"), (_BOOL, "failsafe"),
        (_U8, "system_type"), (_U8, "system_id"), (_U8, "component_id"),
    ]),
    Format("vehicle_land_detected", [
        (_U64, "timestamp"), (_BOOL, "freefall"), (_BOOL, "ground_contact"),
        (_BOOL, "maybe_landed"), (_BOOL, "landed"), (_BOOL, "at_rest"),
    ]),
    Format("vehicle_global_position", [
        (_U64, "timestamp"), (_U64, "timestamp_sample"), (_F64, "lat"), (_F64, "lon"),
        (_F32, "alt"), (_F32, "eph"), (_F32, "epv"), (_F32, "terrain_alt"),
        (_BOOL, "lat_lon_valid"), (_BOOL, "alt_valid"), (_BOOL, "terrain_alt_valid"),
        (_BOOL, "dead_reckoning"),
    ]),
    Format("battery_status", [
        (_U64, "timestamp"), (_F32, "voltage_v"), (_F32, "voltage_filtered_v"),
        (_F32, "current_a"), (_F32, "current_filtered_a"), (_F32, "current_average_a"),
        (_F32, "discharged_mah"), (_F32, "remaining"), (_F32, "scale"),
        (_F32, "time_remaining_s"), (_F32, "temperature"), (_F32, "voltage_cell_v", 14),
        (_BOOL, "connected"), (_U8, "cell_count"), (_U8, "source"), (_U8, "id"),
        (_U8, "warning"),
    ]),
)
FAST_TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity",
               "actuator_motors", "actuator_outputs", "vehicle_thrust_setpoint",
               "vehicle_torque_setpoint", "slung_load")
SLOW_TOPICS = ("vehicle_status", "vehicle_land_detected", "vehicle_global_position",
               "battery_status")
_NAV_MASK = sum(1 << n for n in NAV_STATE.values())
_NAN = math.nan
_NAN_CONTROLS = [_NAN] * (12 - _MOTORS)
_NO_OUTPUTS = [0.0] * (16 - _MOTORS)
_LOCAL_POSITION_VALID = dict.fromkeys(("xy_valid", "z_valid", "v_xy_valid", "v_z_valid",
                                      "heading_good_for_control", "xy_global", "z_global"), True)


def log_name(wall: float) -> Path:
    """A log's path under its folder, as PX4 names it: ``YYYY-MM-DD/HH_MM_SS.ulg`` (UTC).

    Parameters
    ----------
    wall : float
        Wall-clock time, s since the epoch.

    Returns
    -------
    Path
        The relative path.
    """
    utc = time.gmtime(wall)
    return Path(time.strftime("%Y-%m-%d", utc)) / time.strftime("%H_%M_%S.ulg", utc)


class FlightUlog:
    """Logs the armed periods of one emulated vehicle, one ULog file each (module docstring).

    Parameters
    ----------
    autopilot : Autopilot
        The vehicle.
    log_dir : str or Path
        Where the ``YYYY-MM-DD/HH_MM_SS.ulg`` files go (PX4's ``log`` folder); created if
        missing. The autopilot serves them over MAVLink's log protocol
        (:mod:`sim_bridge.autopilot.logs`).

    Attributes
    ----------
    paths : list of Path
        The files written so far, the open one last.

    Raises
    ------
    OSError
        ``log_dir`` cannot be created or written to.
    """

    def __init__(self, autopilot: Autopilot, log_dir: str | Path) -> None:
        self.ap = autopilot
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if not os.access(self.log_dir, os.W_OK | os.X_OK):
            raise PermissionError(f"cannot write to {self.log_dir}")
        autopilot.log_files.folder = self.log_dir  # served over MAVLink's log protocol
        self.paths: list[Path] = []
        self._w: ULogWriter | None = None
        self._topics: dict[str, Topic] = {}
        mixer = mixer_for(autopilot.airframe.rotors)
        self._B = mixer.B.tolist()  # [ū, τ] = B · W̃²
        self._thrust_max = mixer.thrust_max
        self._torque_max = [sum(max(v, 0.0) for v in row) for row in self._B[1:]]
        self._pwm = (mixer.pwm_min, mixer.pwm_span)
        self._fast_period, self._slow_period = 1.0 / FAST_HZ, 1.0 / SLOW_HZ
        self._next_fast = self._next_slow = 0.0
        self._status_key: tuple = ()
        self._params: dict[str, float] = {}
        self._armed_us = self._takeoff_us = self._nav_us = 0
        self._intention = 0
        self._mode = autopilot.mode
        self._failed = False

    def update(self) -> None:
        """After each tick: open, write or close the log as the vehicle's arming says."""
        ap = self.ap
        if self._failed:
            return
        if not ap.armed:
            if self._w is not None:
                self._finish()
            return
        try:
            if self._w is None:
                self._begin()
            t = ap.t
            key = (ap.mode, ap.failsafe, ap.landed)
            if t >= self._next_fast - 1e-9:
                self._fast(t)
                self._next_fast = max(self._next_fast + self._fast_period, t)
            if t >= self._next_slow - 1e-9 or key != self._status_key:
                self._slow(t)
                self._next_slow = max(self._next_slow + self._slow_period, t)
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        """End the open log, if any (the simulator stops): a last sample, then the file
        closed."""
        if self._w is not None:
            self._finish()

    # ------------------------------------------------------------------ files
    def _begin(self) -> None:
        """The vehicle armed: open a file, write its definitions and subscriptions."""
        ap = self.ap
        path = self.log_dir / log_name(time.time())
        path.parent.mkdir(parents=True, exist_ok=True)
        stem, n = path.stem, 1
        while path.exists():  # a second armed period within the same second
            path = path.with_name(f"{stem}.{n}.ulg")
            n += 1
        t_us = _us(ap.t)
        self._w = w = ULogWriter(path, t_us, FORMATS, info=self._info(), params=self._param_table())
        self.paths.append(path)
        self._topics = {f.name: w.subscribe(f.name) for f in FORMATS}
        self._params = {name: p.value for name, p in ap.params.items()}
        self._armed_us = self._nav_us = t_us
        self._takeoff_us = 0
        self._mode = ap.mode
        self._status_key = ()
        self._intention = self._nav_state()
        self._next_fast = self._next_slow = ap.t

    def _finish(self) -> None:
        """The vehicle disarmed (or the simulator stops): the last samples, then the file
        closed."""
        w, t = self._w, self.ap.t
        try:
            self._fast(t)
            self._slow(t)
            w.close()
        except OSError as exc:
            self._fail(exc)
        self._w = None

    def _fail(self, exc: OSError) -> None:
        """A file could not be written: say so once and log nothing more."""
        print(f"sls sim: ULog logging stopped: {exc}", file=sys.stderr, flush=True)
        self._failed = True
        if self._w is not None:
            with contextlib.suppress(OSError):  # the file is broken already
                self._w.close()
        self._w = None

    def _info(self) -> dict[str, str | int]:
        """The INFO messages of a file."""
        return {"sys_name": "sls sim", "ver_hw": "SLS_SIM", "sys_os_name": platform.system(),
                "sys_toolchain": platform.python_implementation(),
                "sys_toolchain_ver": platform.python_version(),
                "sls_airframe": self.ap.airframe.name, "time_ref_utc": 0}

    def _param_table(self) -> dict[str, int | float]:
        """The parameters at the start of a file (the counters with their current values)."""
        ap = self.ap
        live = counter_values(ap.link_counters, ap.counters)
        return {name: int(live.get(name, p.value)) if p.ptype == PARAM_INT32 else float(p.value)
                for name, p in ap.params.items()}

    # ------------------------------------------------------------------ samples
    def _nav_state(self) -> int:
        """vehicle_status.nav_state now (every mode the emulator enters is in the table)."""
        ap = self.ap
        return NAV_STATE_TERMINATION if ap.terminated else NAV_STATE.get(ap.mode, 0)

    def _fast(self, t: float) -> None:
        """The fast topics' samples at simulated time ``t``."""
        ap, tp = self.ap, self._topics
        plant = ap.plant
        s = ap.snapshot()  # vectors as lists of floats
        ps = plant.state
        acc, _, ang_acc = plant.accelerations()
        us = _us(t)
        x, y, z = s.position
        vz = s.velocity[2]
        ground = plant.ground_z is not None
        tp["vehicle_local_position"].write(
            timestamp=us, timestamp_sample=us, ref_timestamp=self._armed_us,
            ref_lat=HOME_LAT_DEG, ref_lon=HOME_LON_DEG, x=x, y=y, z=z, vx=s.velocity[0],
            vy=s.velocity[1], vz=vz, z_deriv=vz, ax=float(acc[0]), ay=float(acc[1]),
            az=float(acc[2]), heading=s.euler()[2], ref_alt=HOME_ALT_M,
            dist_bottom=float(ap.home[2]) - z if ground else 0.0, dist_bottom_valid=ground,
            **_LOCAL_POSITION_VALID)
        tp["vehicle_attitude"].write(timestamp=us, timestamp_sample=us, q=s.quat)
        tp["vehicle_angular_velocity"].write(timestamp=us, timestamp_sample=us, xyz=s.rates,
                                             xyz_derivative=ang_acc.tolist())
        W = ps.motors.tolist()
        tp["actuator_motors"].write(timestamp=us, timestamp_sample=us,
                                    control=W + _NAN_CONTROLS)
        lo, span = self._pwm
        tp["actuator_outputs"].write(timestamp=us, noutputs=_MOTORS,
                                     output=[lo + w * span for w in W] + _NO_OUTPUTS)
        # the wrench B · W̃² (mixer.forward), normalized as PX4's setpoints
        W2 = [w * w for w in W]
        thrust, *torque = (sum(b * y for b, y in zip(row, W2)) for row in self._B)
        tp["vehicle_thrust_setpoint"].write(timestamp=us, timestamp_sample=us,
                                            xyz=[0.0, 0.0, -thrust / self._thrust_max])
        tp["vehicle_torque_setpoint"].write(
            timestamp=us, timestamp_sample=us,
            xyz=[tau / m if m > 0 else 0.0 for tau, m in zip(torque, self._torque_max)])
        lx, ly, lz = s.load_position
        dx, dy, dz = lx - x, ly - y, lz - z
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        qx, qy, qz = (dx / dist, dy / dist, dz / dist) if dist > 0 else (0.0, 0.0, 1.0)
        lv = s.load_velocity
        tp["slung_load"].write(
            timestamp=us, x=lx, y=ly, z=lz, vx=lv[0], vy=lv[1], vz=lv[2],
            cable_alpha=math.atan2(-qy, qz), cable_beta=math.asin(max(-1.0, min(1.0, qx))),
            distance=dist, tension=ps.tension, taut=ps.cable_taut, grounded=ps.load_grounded)

    def _slow(self, t: float) -> None:
        """The slow topics' samples at simulated time ``t``, and changed parameters."""
        ap, tp, w = self.ap, self._topics, self._w
        us = _us(t)
        nav = self._nav_state()
        if ap.mode != self._mode:
            self._mode, self._nav_us = ap.mode, us
        if not ap.failsafe:
            self._intention = nav
        if not ap.landed and not self._takeoff_us:
            self._takeoff_us = us
        self._status_key = (ap.mode, ap.failsafe, ap.landed)
        tp["vehicle_status"].write(
            timestamp=us, armed_time=self._armed_us, takeoff_time=self._takeoff_us,
            nav_state_timestamp=self._nav_us, valid_nav_states_mask=_NAV_MASK,
            can_set_nav_states_mask=_NAV_MASK,
            arming_state=ARMING_STATE_ARMED if ap.armed else ARMING_STATE_DISARMED,
            nav_state_user_intention=self._intention, nav_state=nav,
            vehicle_type=VEHICLE_TYPE_ROTARY_WING, failsafe=ap.failsafe,
            system_type=mavlink.MAV_TYPE_QUADROTOR, system_id=ap.sysid, component_id=1)
        s = ap.snapshot()
        landed = s.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        tp["vehicle_land_detected"].write(timestamp=us, ground_contact=ap.landed,
                                          maybe_landed=landed, landed=landed,
                                          at_rest=landed)
        lat, lon, alt = s.geodetic(s.position)
        tp["vehicle_global_position"].write(
            timestamp=us, timestamp_sample=us, lat=lat * 1e-7, lon=lon * 1e-7, alt=alt,
            terrain_alt=HOME_ALT_M - float(ap.home[2]), lat_lon_valid=True, alt_valid=True,
            terrain_alt_valid=ap.plant.ground_z is not None)
        volts = s.battery_voltage()
        tp["battery_status"].write(
            timestamp=us, voltage_v=volts, voltage_filtered_v=volts, current_a=-1.0,
            current_filtered_a=-1.0, current_average_a=-1.0, discharged_mah=-1.0,
            remaining=s.battery_remaining, scale=1.0, time_remaining_s=_NAN,
            temperature=_NAN, voltage_cell_v=[volts / _BATTERY_CELLS] * _BATTERY_CELLS
            + [0.0] * (14 - _BATTERY_CELLS), connected=True, cell_count=_BATTERY_CELLS, id=1)
        for name, p in ap.params.items():
            if name not in COUNTER_PARAMS and p.value != self._params.get(name):
                self._params[name] = p.value
                w.parameter(name, int(p.value) if p.ptype == PARAM_INT32 else float(p.value))


def _us(t: float) -> int:
    """Simulated seconds as whole µs."""
    return int(round(t * 1e6))

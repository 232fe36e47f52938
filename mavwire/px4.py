"""PX4's wire constants: custom mode numbers and names, component ids, SITL ports.

The mode numbers are pymavlink's (``mavutil.PX4_CUSTOM_*``, from PX4's ``px4_custom_mode.h``):
in a HEARTBEAT's ``custom_mode`` the main mode is bits 16-23 and the sub mode (AUTO only) bits
24-31. A mode is written here as the pair ``(main, sub)``.
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

MAIN_MANUAL = mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL
MAIN_ALTCTL = mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL
MAIN_POSCTL = mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
MAIN_AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
MAIN_ACRO = mavutil.PX4_CUSTOM_MAIN_MODE_ACRO
MAIN_OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
MAIN_STABILIZED = mavutil.PX4_CUSTOM_MAIN_MODE_STABILIZED
SUB_READY = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY
SUB_TAKEOFF = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
SUB_LOITER = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
SUB_MISSION = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION
SUB_RTL = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
SUB_LAND = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND

HOLD = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
MISSION = (MAIN_AUTO, SUB_MISSION)
READY = (MAIN_AUTO, SUB_READY)
POSCTL = (MAIN_POSCTL, 0)
ALTCTL = (MAIN_ALTCTL, 0)
OFFBOARD = (MAIN_OFFBOARD, 0)

#: QGroundControl's names of the modes (what PX4's own messages call them)
MODE_NAMES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "Manual", ALTCTL: "Altitude", POSCTL: "Position",
    (MAIN_ACRO, 0): "Acro", OFFBOARD: "Offboard", (MAIN_STABILIZED, 0): "Stabilized",
    READY: "Ready", TAKEOFF: "Takeoff", HOLD: "Hold", MISSION: "Mission", RTL: "Return",
    LAND: "Land",
}


def pack_custom_mode(main: int, sub: int) -> int:
    """Pack a PX4 main and sub mode into a HEARTBEAT's ``custom_mode``.

    Parameters
    ----------
    main : int
        PX4 main mode (``MAIN_*``), bits 16-23.
    sub : int
        PX4 sub mode (``SUB_*``, AUTO only; 0 otherwise), bits 24-31.

    Returns
    -------
    int
        The ``custom_mode`` field.
    """
    return (main << 16) | (sub << 24)


def unpack_custom_mode(custom_mode: int) -> tuple[int, int]:
    """Unpack the PX4 ``(main, sub)`` mode of a HEARTBEAT's ``custom_mode``.

    Parameters
    ----------
    custom_mode : int
        The HEARTBEAT's ``custom_mode`` field.

    Returns
    -------
    tuple of int
        ``(main, sub)``, as the mode constants of this module (e.g. :data:`HOLD`).
    """
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
#: the component that reports the load's state (a tracker, like a motion-capture source)
PAYLOAD_COMPID = mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197
CLIENT_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

# PX4 SITL instance N: offboard API binds 14580+N and sends to 14540+N; GCS binds 18570+N and
# sends to 14550; the simulator API is TCP 4560+N (the simulator listens, PX4 connects).
OFFBOARD_BIND_PORT = 14580
OFFBOARD_REMOTE_PORT = 14540
GCS_BIND_PORT = 18570
GCS_REMOTE_PORT = 14550
SIMULATOR_PORT = 4560

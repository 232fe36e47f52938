"""PX4's own parameters that common clients read, with PX4 1.18 SITL's values.

MAVSDK reads ``RTL_RETURN_ALT`` (``action.get_return_to_launch_altitude``), ``MIS_TAKEOFF_ALT``
and ``MPC_XY_CRUISE``; QGroundControl and MAVProxy read the failsafe, geofence, arming and
airframe parameters below when they connect. The values are what a PX4 1.18 SITL quadrotor
answers to PARAM_REQUEST_READ (``run.sh sih``; docs/conformance.md), except ``SYS_AUTOSTART``:
4001, PX4's generic quadrotor X, the emulator's geometry, not a simulator's airframe
(``SYS_FAILURE_EN`` is SITL's 1; on a real vehicle PX4's default is 0).

All are writable, within PX4's ranges. The emulator acts on ``MPC_XY_CRUISE`` (the horizontal
speed of missions and DO_REPOSITION), ``NAV_ACC_RAD`` (a waypoint's acceptance radius when its
item gives none), ``NAV_MC_ALT_RAD`` (the vertical one), ``MC_ORBIT_*`` (DO_ORBIT),
``SYS_FAILURE_EN`` (failure injection) and ``COM_DISARM_PRFLT`` (the preflight auto-disarm);
the others are kept and answered, not acted on (the emulator has no RC, data-link or
low-battery failsafe, no geofence and no mount).
"""

from __future__ import annotations

from sim_bridge.link import mavlink

PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32

#: name -> (value, MAVLink type, lowest, highest), PX4 1.18's metadata
PX4_PARAMS: dict[str, tuple[float, int, float, float]] = {
    "RTL_RETURN_ALT": (30.0, PARAM_REAL32, 0.0, 150.0),
    "RTL_DESCEND_ALT": (10.0, PARAM_REAL32, 0.0, 500.0),
    "RTL_LAND_DELAY": (0.0, PARAM_REAL32, -1.0, 300.0),
    "RTL_MIN_DIST": (10.0, PARAM_REAL32, 0.0, 100.0),
    "RTL_TYPE": (0, PARAM_INT32, 0, 3),
    "MPC_XY_CRUISE": (5.0, PARAM_REAL32, 3.0, 20.0),
    "MPC_ACC_HOR": (3.0, PARAM_REAL32, 2.0, 15.0),
    "MPC_JERK_AUTO": (4.0, PARAM_REAL32, 1.0, 80.0),
    "MPC_YAWRAUTO_MAX": (60.0, PARAM_REAL32, 0.0, 360.0),
    "MPC_LAND_ALT1": (10.0, PARAM_REAL32, 0.0, 122.0),
    "MPC_LAND_ALT2": (5.0, PARAM_REAL32, 0.0, 122.0),
    "MPC_TKO_RAMP_T": (3.0, PARAM_REAL32, 0.1, 3.0),
    "MPC_POS_MODE": (4, PARAM_INT32, 0, 4),
    "NAV_ACC_RAD": (10.0, PARAM_REAL32, 0.05, 200.0),
    "NAV_MC_ALT_RAD": (0.8, PARAM_REAL32, 0.05, 200.0),
    "NAV_LOITER_RAD": (80.0, PARAM_REAL32, 25.0, 1000.0),
    "NAV_DLL_ACT": (0, PARAM_INT32, 0, 6),
    "NAV_RCL_ACT": (2, PARAM_INT32, 1, 6),
    "MIS_DIST_1WP": (10000.0, PARAM_REAL32, -1.0, 100000.0),
    "MIS_YAW_TMT": (-1.0, PARAM_REAL32, -1.0, 20.0),
    "MIS_MNT_YAW_CTL": (0, PARAM_INT32, 0, 1),
    "COM_RC_IN_MODE": (1, PARAM_INT32, 0, 4),
    "COM_RC_LOSS_T": (0.5, PARAM_REAL32, 0.0, 35.0),
    "COM_RCL_EXCEPT": (0, PARAM_INT32, 0, 31),
    "COM_DL_LOSS_T": (10, PARAM_INT32, 5, 300),
    "COM_ARM_WO_GPS": (1, PARAM_INT32, 0, 2),
    "COM_ARM_MAG_STR": (2, PARAM_INT32, 0, 2),
    "COM_ARM_CHK_ESCS": (0, PARAM_INT32, 0, 1),
    "COM_PREARM_MODE": (0, PARAM_INT32, 0, 1),
    "COM_DISARM_PRFLT": (10.0, PARAM_REAL32, -1.0, 20.0),
    "MC_ORBIT_RAD_MAX": (1000.0, PARAM_REAL32, 1.0, 10000.0),
    "MC_ORBIT_YAW_MOD": (0, PARAM_INT32, 0, 4),
    "SYS_FAILURE_EN": (1, PARAM_INT32, 0, 1),
    "COM_FAIL_ACT_T": (5.0, PARAM_REAL32, 0.0, 25.0),
    "COM_HOME_EN": (1, PARAM_INT32, 0, 1),
    "COM_LOW_BAT_ACT": (3, PARAM_INT32, 0, 3),
    "GF_ACTION": (2, PARAM_INT32, 0, 5),
    "GF_MAX_HOR_DIST": (0.0, PARAM_REAL32, 0.0, 10000.0),
    "GF_MAX_VER_DIST": (0.0, PARAM_REAL32, 0.0, 10000.0),
    "BAT1_N_CELLS": (4, PARAM_INT32, 1, 16),
    "CBRK_SUPPLY_CHK": (0, PARAM_INT32, 0, 894281),
    "SYS_AUTOSTART": (4001, PARAM_INT32, 0, 9999999),
    "SYS_AUTOCONFIG": (0, PARAM_INT32, 0, 2),
    "SYS_HITL": (0, PARAM_INT32, -1, 2),
    "MAV_COMP_ID": (1, PARAM_INT32, 1, 250),
    "MAV_TYPE": (2, PARAM_INT32, 0, 22),
}


"""Offboard setpoint messages as PX4 1.14's MAVLink receiver reads them:
SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET into the cascaded controller's setpoints."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from sim_bridge.link import mavlink
from sim_bridge.px4_control import AttitudeSetpoint, Setpoint

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED (bits 0..8: x y z vx vy vz afx afy afz)
_IGN_VEL, _IGN_ACC, _IGN_YAW, _IGN_YAW_RATE = 0x038, 0x1C0, 0x400, 0x800
_FORCE_SET = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
_NAN3 = (math.nan, math.nan, math.nan)
# type_mask bits of SET_ATTITUDE_TARGET
_ATT_IGN_ROLL_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_ATT_IGN_PITCH_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_ATT_IGN_YAW_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
_ATT_IGN_THROTTLE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_ATT_IGN_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


def position_setpoint(msg: mavlink.MAVLink_message, yaw: Callable[[], float],
                      quat: Callable[[], Sequence[float]]) -> Setpoint | str:
    """The setpoint of a SET_POSITION_TARGET_LOCAL_NED as PX4 1.14's receiver makes it.

    In LOCAL_NED each component whose type_mask bit is set is NaN; in BODY_NED the position is
    ignored, the velocity (turned by the heading) and the acceleration (turned by the attitude)
    are taken only when none of their bits is set. Any other frame, or FORCE with an
    acceleration, is refused.

    Parameters
    ----------
    msg : MAVLink_message
        The SET_POSITION_TARGET_LOCAL_NED.
    yaw : callable
        The vehicle's heading now, rad (read only for a BODY_NED velocity).
    quat : callable
        The vehicle's attitude quaternion now, (w, x, y, z) body FRD to NED (read only for a
        BODY_NED acceleration).

    Returns
    -------
    Setpoint or str
        The setpoint (NaN where a component is not set), or the STATUSTEXT refusing the message.
    """
    m, frame = msg.type_mask, msg.coordinate_frame
    vel, acc = (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz)
    if frame == mavlink.MAV_FRAME_LOCAL_NED:
        pos, vel, acc = (_masked(m, i, v) for i, v in ((0, (msg.x, msg.y, msg.z)), (3, vel),
                                                       (6, acc)))
    elif frame == mavlink.MAV_FRAME_BODY_NED:
        pos = _NAN3
        vel = _NAN3 if m & _IGN_VEL else _yaw_to_ned(yaw(), vel)
        acc = _NAN3 if m & _IGN_ACC else _body_to_ned(quat(), acc)
    else:
        return f"SET_POSITION_TARGET_LOCAL_NED frame {frame} unsupported"
    if m & _FORCE_SET and any(math.isfinite(a) for a in acc):
        return "SET_POSITION_TARGET_LOCAL_NED force not supported"
    return Setpoint(position=pos, velocity=vel, acceleration=acc,
                    yaw=math.nan if m & _IGN_YAW else float(msg.yaw),
                    yaw_rate=math.nan if m & _IGN_YAW_RATE else float(msg.yaw_rate))


def attitude_setpoint(msg: mavlink.MAVLink_message) -> AttitudeSetpoint | None:
    """The setpoint of a SET_ATTITUDE_TARGET as PX4 1.14's receiver reads it.

    The attitude unless ignored, else body rates when roll and pitch rate are both set; thrust 0
    when the throttle is ignored.

    Parameters
    ----------
    msg : MAVLink_message
        The SET_ATTITUDE_TARGET.

    Returns
    -------
    AttitudeSetpoint or None
        The setpoint; None when the message sets neither, or its quaternion has no direction.
    """
    m = msg.type_mask
    thrust = 0.0 if m & _ATT_IGN_THROTTLE else _unit_interval(msg.thrust)
    yaw_rate = math.nan if m & _ATT_IGN_YAW_RATE else float(msg.body_yaw_rate)
    if not m & _ATT_IGN_ATTITUDE:
        q = np.array(msg.q, float)
        norm = float(np.linalg.norm(q))
        if not (math.isfinite(norm) and norm > 1e-6):
            return None
        return AttitudeSetpoint(thrust, quat=tuple(q / norm), yaw_rate=yaw_rate)
    if m & (_ATT_IGN_ROLL_RATE | _ATT_IGN_PITCH_RATE):
        return None
    return AttitudeSetpoint(thrust, body_rates=(float(msg.body_roll_rate),
                                                float(msg.body_pitch_rate), yaw_rate))


def _masked(mask: int, first_bit: int, v: Sequence[float]) -> tuple[float, float, float]:
    """The three components of ``v``, NaN where their type_mask bit (from ``first_bit``) is set."""
    x, y, z = (math.nan if mask & (1 << (first_bit + i)) else float(c) for i, c in enumerate(v))
    return x, y, z


def _yaw_to_ned(yaw: float, v: Sequence[float]) -> tuple[float, float, float]:
    """A BODY_NED velocity in NED as PX4 takes it: x, y turned by the heading, z as is."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))


def _body_to_ned(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``R(q) v``: a body FRD vector in NED for the unit attitude quaternion ``q``."""
    w, x, y, z = map(float, q)
    a, b, c = map(float, v)
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def _unit_interval(x: float) -> float:
    """``x`` clamped to [0, 1]; NaN becomes 0."""
    return min(max(float(x), 0.0), 1.0) if math.isfinite(x) else 0.0

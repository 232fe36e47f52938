"""The parameter table and PX4's parameter protocol.

PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET are answered with PARAM_VALUE as PX4 answers
them: INT32 values travel byte-wise in the float field (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_
BYTEWISE``), an unknown name or a ``param_type`` other than the parameter's is dropped unanswered,
a refused PARAM_SET is echoed with the unchanged value. The counters (``SLS_RX_*``, ``SLS_ACT_*``)
are read-only INT32 parameters whose value is read live when sent.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from airframe import Airframe
from sim_bridge.autopilot.px4_params import PX4_PARAMS
from sim_bridge.link import LinkCounters, mavlink
from sim_bridge.px4_control import DEFAULT_GAINS
from sim_bridge.snapshot import TELEMETRY_CLAMPS

PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
_INT32_MAX = 2**31 - 1

# the counter parameters, in PARAM_VALUE index order
COUNTER_PARAMS = ("SLS_RX_BAD_CRC", "SLS_RX_BAD_DATA", "SLS_RX_UNKNOWN", "SLS_RX_BAD_SIG",
                  "SLS_RX_WRONG_TGT", "SLS_ACT_CLAMPED", "SLS_ACT_IGNORED", "SLS_ACT_NONFIN",
                  "SLS_RX_FOREIGN", "SLS_RX_REPEAT", "SLS_TX_CLAMPED")


def int_to_param_float(v: int) -> float:
    """PX4's byte-wise encoding of an INT32 parameter in PARAM_VALUE's float field.

    Parameters
    ----------
    v : int
        The parameter's integer value (32-bit signed range).

    Returns
    -------
    float
        The float whose four bytes are those of ``v``.
    """
    return struct.unpack("<f", struct.pack("<i", int(v)))[0]


def param_float_to_int(f: float) -> int:
    """Inverse of :func:`int_to_param_float`.

    Parameters
    ----------
    f : float
        A PARAM_VALUE or PARAM_SET float field carrying an INT32 byte-wise.

    Returns
    -------
    int
        The integer whose four bytes are those of ``f``.
    """
    return struct.unpack("<i", struct.pack("<f", f))[0]


@dataclass
class Param:
    """One parameter: value, MAVLink type, whether PARAM_SET may change it, allowed range.

    Attributes
    ----------
    value : float
        The value (an integer parameter's value as a float).
    ptype : int
        MAV_PARAM_TYPE (default REAL32).
    writable : bool
        PARAM_SET may change it.
    lo, hi : float
        Allowed range, in the parameter's units; a PARAM_SET outside it is refused.
    """

    value: float
    ptype: int = PARAM_REAL32
    writable: bool = True
    lo: float = -math.inf
    hi: float = math.inf


def make_params(airframe: Airframe, sysid: int, tick_s: float,
                hover: float) -> dict[str, Param]:
    """The emulated autopilot's parameter table, with the airframe's ``[px4]`` defaults applied.

    Parameters
    ----------
    airframe : Airframe
        The vehicle; its body and rotor constants become read-only ``SLS_*`` parameters.
    sysid : int
        MAVLink system id (``MAV_SYS_ID``).
    tick_s : float
        Control period, s (``SLS_TICK_US``).
    hover : float
        Normalized hover thrust of vehicle plus load (``MPC_THR_HOVER``), in (0, 1).

    Returns
    -------
    dict[str, Param]
        The parameters in PARAM_VALUE index order.

    Raises
    ------
    ValueError
        The airframe sets a parameter that is unknown or read-only, or a value out of range.
    """
    b, r = airframe.body, airframe.rotors
    p: dict[str, Param] = {k: Param(v, lo=0.0) for k, v in DEFAULT_GAINS.items()}
    p.update({
        "MPC_THR_HOVER": Param(hover, lo=0.05, hi=0.95),
        "MPC_TKO_SPEED": Param(1.5, lo=0.1, hi=5.0),
        "MPC_LAND_SPEED": Param(0.7, lo=0.1, hi=3.0),
        "MIS_TAKEOFF_ALT": Param(2.5, lo=0.0, hi=100.0),
        "COM_OF_LOSS_T": Param(1.0, lo=0.0, hi=60.0),
        "COM_OBL_RC_ACT": Param(4, PARAM_INT32, lo=0, hi=7),
        "COM_DISARM_LAND": Param(2.0, lo=-1.0, hi=20.0),
        "MAV_SYS_ID": Param(sysid, PARAM_INT32, writable=False),
        "SLS_MASS_Q": Param(b.m_q, writable=False),
        "SLS_MASS_P": Param(b.m_p, writable=False),
        "SLS_CABLE_L": Param(b.L, writable=False),
        "SLS_J1": Param(b.J[0], writable=False),
        "SLS_J2": Param(b.J[1], writable=False),
        "SLS_J3": Param(b.J[2], writable=False),
        "SLS_GRAVITY": Param(b.g, writable=False),
        "SLS_ARM_L": Param(r.arm_length, writable=False),
        "SLS_ARM_ANG": Param(r.arm_angle_deg, writable=False),
        "SLS_K_U": Param(r.k_u, writable=False),
        "SLS_K_TAU": Param(r.k_tau, writable=False),
        "SLS_PWM_MIN": Param(r.pwm_min, writable=False),
        "SLS_PWM_MAX": Param(r.pwm_max, writable=False),
        "SLS_MOT_TC": Param(r.time_constant, writable=False),
        "SLS_TICK_US": Param(int(round(tick_s * 1e6)), PARAM_INT32, writable=False),
    })
    for name, (value, ptype, lo, hi) in PX4_PARAMS.items():  # PX4's, read by common clients
        p[name] = Param(value, ptype, lo=lo, hi=hi)
    for name in COUNTER_PARAMS:
        p[name] = Param(0, PARAM_INT32, writable=False)
    for name, value in airframe.px4_params:  # the airframe's own defaults, as in PX4
        param = p.get(name)
        if param is None or not param.writable:
            raise ValueError(f"{airframe.source}: px4.{name}: not a settable parameter "
                             "of the emulated autopilot (PARAM_REQUEST_LIST lists them)")
        if not param.lo <= value <= param.hi:
            raise ValueError(f"{airframe.source}: px4.{name}: {value:g} is outside "
                             f"[{param.lo:g}, {param.hi:g}]")
        param.value = int(value) if param.ptype == PARAM_INT32 else value
    return p


def counter_values(link_counters: Sequence[LinkCounters],
                   counters: dict[str, int]) -> dict[str, int]:
    """The counter parameters' current values.

    Parameters
    ----------
    link_counters : sequence of LinkCounters
        What each link received and could not use.
    counters : dict[str, int]
        The autopilot's own counts (``wrong_target``, ``act_clamped``, ``act_ignored``,
        ``act_nonfinite``, ``rx_repeat``).

    Returns
    -------
    dict[str, int]
        Value of each name in :data:`COUNTER_PARAMS` (INT32: a count past 2**31 - 1 reads as
        that).
    """
    lc, c = link_counters, counters
    values = (sum(x.bad_crc for x in lc), sum(x.bad_data for x in lc),
              sum(x.unknown_id for x in lc), sum(x.bad_signature for x in lc),
              c.get("wrong_target", 0), c.get("act_clamped", 0), c.get("act_ignored", 0),
              c.get("act_nonfinite", 0), sum(getattr(x, "foreign", 0) for x in lc),
              c.get("rx_repeat", 0), TELEMETRY_CLAMPS.count)
    return {name: min(v, _INT32_MAX) for name, v in zip(COUNTER_PARAMS, values)}


def param_value(params: dict[str, Param], name: str,
                live: dict[str, int]) -> mavlink.MAVLink_message:
    """PARAM_VALUE of one parameter.

    Parameters
    ----------
    params : dict[str, Param]
        The table (its order gives ``param_index`` and its size ``param_count``).
    name : str
        A parameter in it.
    live : dict[str, int]
        Current values of the counter parameters (:func:`counter_values`).

    Returns
    -------
    MAVLink_message
        The PARAM_VALUE, an INT32 encoded byte-wise.
    """
    par = params[name]
    value = live.get(name, par.value)
    wire = int_to_param_float(int(value)) if par.ptype == PARAM_INT32 else float(value)
    names = list(params)
    return mavlink.MAVLink_param_value_message(name.encode(), wire, par.ptype, len(names),
                                               names.index(name))


def request_list(params: dict[str, Param], live: dict[str, int]) -> list[mavlink.MAVLink_message]:
    """The answer to PARAM_REQUEST_LIST: every parameter's PARAM_VALUE, in index order.

    Parameters
    ----------
    params : dict[str, Param]
        The table.
    live : dict[str, int]
        Current values of the counter parameters.

    Returns
    -------
    list of MAVLink_message
        One PARAM_VALUE per parameter.
    """
    return [param_value(params, name, live) for name in params]


def request_read(params: dict[str, Param], msg: mavlink.MAVLink_message,
                 live: dict[str, int]) -> list[mavlink.MAVLink_message]:
    """The answer to PARAM_REQUEST_READ, by ``param_index`` or (index < 0) by ``param_id``.

    Parameters
    ----------
    params : dict[str, Param]
        The table.
    msg : MAVLink_message
        The PARAM_REQUEST_READ.
    live : dict[str, int]
        Current values of the counter parameters.

    Returns
    -------
    list of MAVLink_message
        The PARAM_VALUE, or nothing for an unknown index or name (as PX4).
    """
    if msg.param_index >= 0:
        names = list(params)
        if msg.param_index >= len(names):
            return []
        name = names[msg.param_index]
    else:
        name = _param_name(msg.param_id)
        if name not in params:
            return []
    return [param_value(params, name, live)]


def apply_param_set(params: dict[str, Param],
                    msg: mavlink.MAVLink_message) -> tuple[str, str | None] | None:
    """Apply a PARAM_SET as PX4 does.

    Parameters
    ----------
    params : dict[str, Param]
        The table; the parameter's value changes when the set is accepted.
    msg : MAVLink_message
        The PARAM_SET.

    Returns
    -------
    tuple of (str, str or None), or None
        None when the message is dropped unanswered (unknown name, ``param_type`` other than the
        parameter's); else the parameter's name and, when the set is refused (read-only, not
        finite, out of range), the STATUSTEXT saying why (None when it was set). Either way the
        answer is the parameter's PARAM_VALUE.
    """
    name = _param_name(msg.param_id)
    par = params.get(name)
    if par is None or msg.param_type != par.ptype:
        return None
    if par.ptype == PARAM_INT32:
        new = float(param_float_to_int(msg.param_value))
    else:
        new = float(msg.param_value)
    if not par.writable:
        return name, f"{name} is read-only"
    if not (math.isfinite(new) and par.lo <= new <= par.hi):
        return name, f"{name}: {new} out of range"
    par.value = new
    return name, None


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]

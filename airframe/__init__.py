"""Airframe files: one TOML file holds every physical parameter of a vehicle and its load.

Both sides read the same file: the controller (``offboard``) takes masses, inertia and cable
length for its model; the simulator (``sim_bridge``) takes all of it; the mixer takes the rotor
geometry and constants. Everything is validated on load and a bad value raises
:class:`AirframeError` naming the field. A file must give every key the physics needs
(:data:`REQUIRED`); only keys whose default means "absent" or is a physical constant
(:data:`OPTIONAL`) may be left out, and :attr:`Airframe.defaulted` lists those that were.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_AIRFRAME = "default.toml"


class AirframeError(ValueError):
    """An airframe file or value is invalid; the message names the offending field."""


@dataclass(frozen=True)
class Body:
    """Rigid-body parameters of the slung-load system (thesis Table 3.1), SI units.

    Attributes
    ----------
    m_q : float
        Vehicle mass, kg.
    m_p : float
        Load mass, kg (a point mass).
    L : float
        Cable length, m.
    J : tuple of float, shape (3,)
        Vehicle inertia about the FRD body axes, kg m^2.
    g : float
        Gravity, m/s^2.
    drag_q, drag_p : float
        Linear drag coefficients of the vehicle and of the load, N s/m (simulator only).
    """

    m_q: float = 1.6
    m_p: float = 0.16
    L: float = 1.0
    J: tuple[float, float, float] = (0.03, 0.03, 0.05)
    g: float = 9.81
    drag_q: float = 0.0
    drag_p: float = 0.0


@dataclass(frozen=True)
class Rotors:
    """Rotor geometry and constants for the mixer (thesis eq. 2.4).

    Attributes
    ----------
    configuration : str
        ``"x"`` (PX4 quad X) or ``"+"``.
    arm_length : float
        Centre to rotor hub, m.
    arm_angle_deg : float
        Angle between each arm and the body x axis, degrees (quad X only).
    k_u : float
        Thrust of one rotor at normalized command 1, N (thrust = K_u W^2).
    k_tau : float
        Counter torque of one rotor at normalized command 1, N m.
    pwm_min, pwm_max : float
        PWM where thrust starts and full command, us.
    time_constant : float
        First-order motor lag, s (simulator only; 0: none).
    """

    configuration: str = "x"
    arm_length: float = 0.25
    arm_angle_deg: float = 45.0
    k_u: float = 8.0
    k_tau: float = 0.1
    pwm_min: float = 1000.0
    pwm_max: float = 2000.0
    time_constant: float = 0.0


@dataclass(frozen=True)
class Airframe:
    """A whole vehicle: name, rigid-body parameters and rotors.

    Attributes
    ----------
    name : str
        The airframe's name.
    body : Body
        Rigid-body parameters.
    rotors : Rotors
        Rotor geometry and constants.
    source : str
        Where it was read from: the file, ``<packaged default.toml>`` or ``<defaults>``.
    px4_params : tuple of (str, float)
        PX4 parameter defaults of this airframe (its ``[px4]`` table).
    defaulted : tuple of str
        The optional keys (``"section.key"``) the file left out, which took their defaults.
    """

    name: str = "thesis-table-3.1"
    body: Body = field(default_factory=Body)
    rotors: Rotors = field(default_factory=Rotors)
    source: str = "<defaults>"
    # PX4 parameter defaults of this airframe, as a PX4 airframe file's ``param set-default``
    # lines (the simulator's autopilot checks the names): (name, value) pairs
    px4_params: tuple[tuple[str, float], ...] = ()
    # keys ("section.key", "name") the data left out, which took the defaults above
    defaulted: tuple[str, ...] = ()


# (section, key) -> (target, attribute, kind); kind: "pos" > 0, "nonneg" >= 0, "vec3pos", "str"
_SCHEMA: dict[tuple[str, str], tuple[str, str, str]] = {
    ("vehicle", "mass"): ("body", "m_q", "pos"),
    ("vehicle", "inertia"): ("body", "J", "vec3pos"),
    ("vehicle", "linear_drag"): ("body", "drag_q", "nonneg"),
    ("load", "mass"): ("body", "m_p", "pos"),
    ("load", "cable_length"): ("body", "L", "pos"),
    ("load", "linear_drag"): ("body", "drag_p", "nonneg"),
    ("environment", "gravity"): ("body", "g", "pos"),
    ("rotors", "configuration"): ("rotors", "configuration", "str"),
    ("rotors", "arm_length"): ("rotors", "arm_length", "pos"),
    ("rotors", "arm_angle_deg"): ("rotors", "arm_angle_deg", "angle"),
    ("rotors", "k_u"): ("rotors", "k_u", "pos"),
    ("rotors", "k_tau"): ("rotors", "k_tau", "pos"),
    ("rotors", "pwm_min"): ("rotors", "pwm_min", "nonneg"),
    ("rotors", "pwm_max"): ("rotors", "pwm_max", "pos"),
    ("rotors", "time_constant"): ("rotors", "time_constant", "nonneg"),
}


# Keys an airframe file may leave out: their defaults mean "none" (drag, motor lag) or are a
# physical constant (gravity 9.81 m/s²). rotors.arm_angle_deg may be left out only with the "+"
# configuration, which ignores it; every other key of _SCHEMA is REQUIRED.
OPTIONAL: frozenset[str] = frozenset({
    "vehicle.linear_drag", "load.linear_drag", "environment.gravity", "rotors.time_constant"})
REQUIRED: tuple[str, ...] = tuple(f"{s}.{k}" for s, k in _SCHEMA if f"{s}.{k}" not in OPTIONAL)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AirframeError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise AirframeError(f"{name}: must be finite, got {value!r}")
    return v


def _check(name: str, kind: str, value: Any) -> Any:
    if kind == "str":
        if not isinstance(value, str):
            raise AirframeError(f"{name}: expected a string, got {value!r}")
        if name == "rotors.configuration" and value not in ("x", "+"):
            raise AirframeError(f"{name}: must be \"x\" or \"+\", got {value!r}")
        return value
    if kind == "vec3pos":
        if not isinstance(value, list) or len(value) != 3:
            raise AirframeError(f"{name}: expected a list of 3 numbers, got {value!r}")
        vals = tuple(_number(f"{name}[{i}]", v) for i, v in enumerate(value))
        for i, v in enumerate(vals):
            if v <= 0:
                raise AirframeError(f"{name}[{i}]: must be > 0, got {v}")
        return vals
    v = _number(name, value)
    if kind == "pos" and v <= 0:
        raise AirframeError(f"{name}: must be > 0, got {v}")
    if kind == "nonneg" and v < 0:
        raise AirframeError(f"{name}: must be >= 0, got {v}")
    if kind == "angle" and not 0 < v < 90:
        raise AirframeError(f"{name}: must be in (0, 90) degrees, got {v}")
    return v


def airframe_from_dict(data: dict[str, Any], source: str = "<dict>",
                       strict: bool = False) -> Airframe:
    """Build and validate an :class:`Airframe` from parsed TOML data (unknown keys are errors).

    Parameters
    ----------
    data : dict
        Sections ``vehicle``, ``load``, ``environment``, ``rotors``, ``px4`` and ``name``, as
        ``tomllib`` gives them.
    source : str
        Where the data comes from, for the missing-keys message.
    strict : bool
        Refuse data that leaves out a key of :data:`REQUIRED` (as a file must not); otherwise
        every key may default (data built in code).

    Returns
    -------
    Airframe
        With ``defaulted`` listing the keys left out.

    Raises
    ------
    AirframeError
        One line naming the bad field, or the source and the missing keys.
    """
    body: dict[str, Any] = {}
    rotors: dict[str, Any] = {}
    given: set[str] = set()
    name = data.get("name", "unnamed")
    if not isinstance(name, str):
        raise AirframeError(f"name: expected a string, got {name!r}")
    sections = {s for s, _ in _SCHEMA} | {"px4"}
    px4_params: tuple[tuple[str, float], ...] = ()
    for section, content in data.items():
        if section == "name":
            continue
        if section == "px4" and isinstance(content, dict):
            px4_params = _px4_params(content)
            continue
        if section not in sections:
            known = ", ".join(sorted(sections))
            raise AirframeError(f"{section}: unknown section (known: {known})")
        if not isinstance(content, dict):
            raise AirframeError(f"{section}: expected a table")
        for key, value in content.items():
            spec = _SCHEMA.get((section, key))
            if spec is None:
                known = sorted(k for s, k in _SCHEMA if s == section)
                raise AirframeError(f"{section}.{key}: unknown key (known: {', '.join(known)})")
            target, attr, kind = spec
            (body if target == "body" else rotors)[attr] = _check(f"{section}.{key}", kind, value)
            given.add(f"{section}.{key}")
    r = Rotors(**rotors)
    left_out = [f"{s}.{k}" for s, k in _SCHEMA if f"{s}.{k}" not in given]
    if strict:
        required = set(REQUIRED) - ({"rotors.arm_angle_deg"} if r.configuration == "+" else set())
        missing = [k for k in left_out if k in required]
        if missing:
            raise AirframeError(
                f"{source}: missing {', '.join(missing)} (an airframe file may leave out only "
                f"{', '.join(sorted(OPTIONAL))} and, for \"+\", rotors.arm_angle_deg)")
    if r.pwm_max <= r.pwm_min:
        raise AirframeError(
            f"rotors.pwm_max: must exceed rotors.pwm_min ({r.pwm_min}), got {r.pwm_max}")
    defaulted = tuple(left_out) + (() if "name" in data else ("name",))
    return Airframe(name=name, body=Body(**body), rotors=r, source=source,
                    px4_params=px4_params, defaulted=defaulted)


def _px4_params(table: dict[str, Any]) -> tuple[tuple[str, float], ...]:
    """The ``[px4]`` table: PX4 parameter names (at most 16 characters, upper case) to finite
    numbers."""
    out = []
    for key, value in table.items():
        if not (0 < len(key) <= 16 and key == key.upper() and key.replace("_", "").isalnum()):
            raise AirframeError(f"px4.{key}: not a PX4 parameter name (upper case, <= 16 chars)")
        out.append((key, _number(f"px4.{key}", value)))
    return tuple(out)


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Read and validate an airframe TOML file (UTF-8; every key of :data:`REQUIRED` given).

    Parameters
    ----------
    path : str, Path or None
        The file; ``None`` gives the packaged default (thesis Table 3.1).

    Returns
    -------
    Airframe
        ``source`` is the path; ``defaulted`` lists the optional keys the file left out.

    Raises
    ------
    AirframeError
        One line: unreadable or non-UTF-8 file, invalid TOML (with the file), a bad field, or
        the file and the required keys it lacks.
    """
    if path is None:
        text = resources.files("airframe.files").joinpath(DEFAULT_AIRFRAME).read_text("utf-8")
        source = f"<packaged {DEFAULT_AIRFRAME}>"
    else:
        p = Path(path)
        try:
            text = p.read_text("utf-8")
        except OSError as exc:
            raise AirframeError(f"{p}: cannot read airframe file ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise AirframeError(f"{p}: not UTF-8 text (byte {exc.start}); an airframe file is "
                                "TOML in UTF-8") from None
        source = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{source}: not valid TOML ({exc})") from None
    return airframe_from_dict(data, source=source, strict=True)

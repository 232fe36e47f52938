"""The ``sls fly`` command line: its options, their checks, and the command line as logged.

Every number of the command line is checked before anything starts (finite, in its range: a
setpoint within :data:`MAX_SETPOINT_DISTANCE_M` of the local origin; the distance from home is
checked once home is known); a bad one is one line naming the option, exit 2. So are options
that exclude each other, a PX4 build folder that is not one, an unreadable signing key and an
airframe file of ``--sim-airframe`` that does not load.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

from airframe import AirframeError, load_airframe
from mavwire.keyfile import KeyFileError, read_key_file
from offboard.cli.args import ArgumentParser, finite_float
from offboard.flight.link import parse_url
from offboard.flight.px4sitl import Px4SitlError, check_build

KINDS = ("figure8", "hold", "setpoint")
MIN_SETPOINT_HEIGHT = 0.5  # m above ground (NED z = 0) for --trajectory setpoint
MAX_SETPOINT_DISTANCE_M = 50.0  # m: farthest a setpoint may be from the local origin and home
MAX_DURATION_S = 3600.0
RATE_RANGE_HZ = (10.0, 1000.0)
MAX_INSTANCE = 99  # PX4 SITL instances searched (its ports are clear of each other up to here)


def build_parser() -> ArgumentParser:
    """The ``sls fly`` command line.

    Returns
    -------
    ArgumentParser
        Its parser (bad input: one line, exit 2).
    """
    p = ArgumentParser(prog="sls fly", description="Fly a load trajectory over MAVLink "
                       "(default: against the embedded lockstep simulator).")
    p.add_argument("--trajectory", nargs="+", default=["figure8"], metavar="KIND",
                   help="figure8 (thesis 3.19 shape), hold, or setpoint X Y Z (m, NED; a step)")
    p.add_argument("--duration", type=finite_float, default=20.0,
                   help="seconds of the trajectory after the transfer (default 20)")
    p.add_argument("--controller", choices=("dea", "dea-learned", "geometric", "cascaded"),
                   default="dea")
    p.add_argument("--policy", metavar="PATH",
                   help="dea-learned: policy file of sls train (default the shipped policy)")
    p.add_argument("--estimate-mass", action=argparse.BooleanOptionalAction, default=None,
                   help="dea, dea-learned: build the thrust on an online estimate of the "
                   "vehicle's mass (default: off for dea, on for dea-learned)")
    p.add_argument("--connect", metavar="URL",
                   help="autopilot link, e.g. udpin://0.0.0.0:14540 (PX4 SITL); default: start "
                   "the embedded simulator")
    p.add_argument("--rate", type=finite_float, default=250.0,
                   help="control rate, Hz (default 250)")
    p.add_argument("--realtime", action="store_true",
                   help="embedded simulator in real time instead of lockstep")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<timestamp>)")
    p.add_argument("--airframe", metavar="FILE", help="airframe TOML (default Table 3.1)")
    p.add_argument("--sim-airframe", metavar="FILE",
                   help="airframe TOML the embedded simulator flies, while the controller keeps "
                   "--airframe's model: a model mismatch (default: the same as --airframe; not "
                   "with --connect or --px4)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign the link (MAVLink 2) with the key in FILE: 64 hex digits or 32 "
                   "bytes, readable by its owner only (chmod 600); the embedded simulator "
                   "signs with it too")
    p.add_argument("--px4", metavar="DIR",
                   help="fly through a real PX4 SITL started from DIR (a folder with run.sh, or "
                   "a PX4 build folder with bin/px4 and etc/), with sls sim --sitl as its physics")
    p.add_argument("--px4-instance", type=int, metavar="N",
                   help=f"--px4: PX4 instance N (default: the first free one in 0..{MAX_INSTANCE})")
    p.add_argument("--output", choices=("motors", "rates"),
                   help="dea, geometric: motor commands (default without --px4) or body rates "
                   "and thrust (SET_ATTITUDE_TARGET; the default and only choice with --px4)")
    p.add_argument("--cable", choices=("geometry", "dynamics"),
                   help="the cable's direction from the vehicle's and the load's positions "
                   "(default without --px4) or from the load's own motion (default with --px4)")
    return p


def _setpoint(p: ArgumentParser, rest: list[str]) -> list[float]:
    """The X Y Z of ``--trajectory setpoint``, m, NED (a bad one exits through ``p.error``)."""
    try:
        target = [float(v) for v in rest]
    except ValueError:
        p.error(f"--trajectory setpoint needs 3 numbers, got {rest}")
    if len(target) != 3 or not all(math.isfinite(v) for v in target):
        p.error(f"--trajectory setpoint needs 3 finite numbers X Y Z, got {rest}")
    if target[2] > -MIN_SETPOINT_HEIGHT:
        p.error(f"--trajectory setpoint: Z = {target[2]} m (NED) is not "
                f"{MIN_SETPOINT_HEIGHT} m above ground")
    if math.hypot(*target) > MAX_SETPOINT_DISTANCE_M:
        p.error(f"--trajectory setpoint: ({', '.join(rest)}) m is farther than "
                f"{MAX_SETPOINT_DISTANCE_M:.0f} m from the local origin")
    return target


def _check_px4(p: ArgumentParser, ns: argparse.Namespace) -> None:
    """The ``--px4`` options: what excludes it, the instance, the build folder (made a Path)."""
    if ns.px4 is None:
        if ns.px4_instance is not None:
            p.error("--px4-instance needs --px4")
        return
    for given, name in ((ns.connect, "--connect"), (ns.realtime, "--realtime"),
                        (ns.signing_key, "--signing-key")):
        if given:
            p.error(f"--px4 and {name} exclude each other")
    if ns.output == "motors":
        p.error("--px4: a PX4 >= 1.14 has no motor-level MAVLink path; use --output rates")
    if ns.px4_instance is not None and not 0 <= ns.px4_instance <= MAX_INSTANCE:
        p.error(f"--px4-instance must be in [0, {MAX_INSTANCE}], got {ns.px4_instance}")
    try:
        ns.px4 = check_build(ns.px4)
    except Px4SitlError as exc:
        p.error(f"--px4: {exc}")


def _check_sim_airframe(p: ArgumentParser, ns: argparse.Namespace) -> None:
    """``--sim-airframe``: only with the embedded simulator, and a file that loads
    (``ns.sim_vehicle``: its :class:`~airframe.Airframe`, or None)."""
    ns.sim_vehicle = None
    if ns.sim_airframe is None:
        return
    for given, name, why in ((ns.connect, "--connect", "the vehicle is the autopilot's"),
                             (ns.px4, "--px4", "PX4's simulator flies --airframe")):
        if given:
            p.error(f"--sim-airframe sets the embedded simulator's vehicle; with {name} there "
                    f"is none ({why})")
    try:
        ns.sim_vehicle = load_airframe(ns.sim_airframe)
    except AirframeError as exc:
        p.error(f"--sim-airframe: {exc}")


def parse(argv: Sequence[str]) -> tuple[argparse.Namespace, str, list[float] | None]:
    """Parse and check the ``sls fly`` command line.

    Parameters
    ----------
    argv : sequence of str
        The arguments after ``sls fly``.

    Returns
    -------
    tuple of (argparse.Namespace, str, list of float or None)
        The options (with ``key``: the signing key's bytes or None; ``sim_vehicle``: the
        airframe of ``--sim-airframe`` or None; ``output`` and ``cable`` their defaults filled
        in; ``px4`` the build folder as a Path), the trajectory kind, and the setpoint target
        (m, NED, shape (3,)) or None. Bad input exits with status 2 after one line.
    """
    p = build_parser()
    ns = p.parse_args(list(argv))
    kind, *rest = ns.trajectory
    target = None
    if kind not in KINDS:
        p.error(f"--trajectory: unknown kind {kind!r} (figure8, hold, setpoint X Y Z)")
    if kind == "setpoint":
        target = _setpoint(p, rest)
    elif rest:
        p.error(f"--trajectory {kind} takes no values, got {rest}")
    if not (math.isfinite(ns.duration) and 0.0 < ns.duration <= MAX_DURATION_S):
        p.error(f"--duration must be in (0, {MAX_DURATION_S:.0f}] s, got {ns.duration}")
    lo, hi = RATE_RANGE_HZ
    if not lo <= ns.rate <= hi:
        p.error(f"--rate must be in [{lo:.0f}, {hi:.0f}] Hz, got {ns.rate}")
    if ns.connect:
        try:
            parse_url(ns.connect)
        except ValueError as exc:
            p.error(str(exc))
    _check_sim_airframe(p, ns)
    _check_px4(p, ns)
    if ns.estimate_mass is not None and ns.controller not in ("dea", "dea-learned"):
        p.error("--estimate-mass applies to dea and dea-learned")
    if ns.controller == "cascaded" and ns.output is not None:
        p.error("--output applies to dea, dea-learned and geometric (cascaded sends position "
                "setpoints)")
    ns.output = ns.output or ("rates" if ns.px4 else "motors")
    ns.cable = ns.cable or ("dynamics" if ns.px4 else "geometry")
    ns.key = None
    if ns.signing_key is not None:
        try:
            ns.key = read_key_file(ns.signing_key)
        except KeyFileError as exc:
            p.error(f"--signing-key: {exc}")
    return ns, kind, target


def recorded_argv(argv: Sequence[str]) -> list[str]:
    """The command line as the log records it: the signing key file's path left out.

    Parameters
    ----------
    argv : sequence of str
        The arguments after ``sls fly``.

    Returns
    -------
    list of str
        ``argv`` with the value of ``--signing-key`` (or of any prefix argparse takes for it)
        replaced by ``<key file>``.
    """
    out, hide = [], False
    for a in argv:
        name, eq, _ = a.partition("=")
        if hide:
            out.append("<key file>")
            hide = False
        elif len(name) > 2 and "--signing-key".startswith(name):  # argparse takes prefixes
            out.append(f"{name}=<key file>" if eq else a)
            hide = not eq
        else:
            out.append(a)
    return out

"""The number types of both command lines (``sls sim`` and the ``offboard`` commands).

Each is a ``type=`` of ``argparse``'s ``add_argument``: it returns the value or raises
``argparse.ArgumentTypeError`` with one line, which argparse prefixes with the option's name. Both
programs take them from here, as they take the key-file format from :mod:`mavwire.keyfile`:
``sim_bridge`` never imports ``offboard``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def finite_float(text: str) -> float:
    """An argument's finite number.

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    float
        Its value; NaN, infinities and non-numbers are refused with
        ``argparse.ArgumentTypeError``.
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """An argument's finite number > 0, refused otherwise as by :func:`finite_float`.

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    float
        Its value, > 0.
    """
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def finite_floats(names: str) -> Callable[[str], tuple[float, ...]]:
    """The type of an argument of comma-separated finite numbers, as many as ``names`` has.

    Parameters
    ----------
    names : str
        What the numbers are, comma-separated as they are given (e.g. ``"N,E"``), for the
        message.

    Returns
    -------
    callable
        Its ``type=``: ``text -> tuple of float``, of the length of ``names``; a wrong count,
        a non-number, NaN or an infinity is refused with ``argparse.ArgumentTypeError``.
    """
    count = len(names.split(","))

    def parse(text: str) -> tuple[float, ...]:
        try:
            parts = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {names} numbers, got {text!r}") from None
        if len(parts) != count:
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers, got {text!r}")
        if not all(math.isfinite(v) for v in parts):
            raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
        return parts

    return parse

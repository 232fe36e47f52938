"""Argument parsing for ``sls`` subcommands: a bad argument is one line on stderr, exit 2."""

from __future__ import annotations

import argparse
import math
import re
from typing import Any, NoReturn

#: What argparse takes for a negative number, not an option: its own ``-2`` and ``-2.5``, and
#: also ``-1e3``, ``-.5``, ``-inf`` and ``-nan`` (so that such a value reaches its option's check)
_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (``prog: error: ...``), exit 2,
    and which reads any negative number (``-1e3``, ``-inf``) as a value, not an option."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def finite_float(text: str) -> float:
    """An argument's finite number (``type=`` of ``add_argument``).

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    float
        Its value; NaN, infinities and non-numbers are refused with
        ``argparse.ArgumentTypeError`` (argparse names the option).
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """An argument's finite number > 0 (``type=`` of ``add_argument``).

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    float
        Its value; anything else is refused as :func:`finite_float` does.
    """
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def nonempty_str(text: str) -> str:
    """An argument's text with at least one non-blank character (``type=`` of ``add_argument``).

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    str
        ``text`` unchanged; an empty or blank one is refused with ``argparse.ArgumentTypeError``.
    """
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a non-empty value, got {text!r}")
    return text

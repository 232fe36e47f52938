"""Argument parsing for ``sls`` subcommands: a bad argument is one line on stderr, exit 2.

The number types (:func:`finite_float`, :func:`positive_float`) are those of
:mod:`mavwire.argtypes`, which ``sls sim`` takes too.
"""

from __future__ import annotations

import argparse
import re
from typing import Any, NoReturn

from mavwire.argtypes import finite_float, positive_float

#: What argparse takes for a negative number, not an option: its own ``-2`` and ``-2.5``, and
#: also ``-1e3``, ``-.5``, ``-inf`` and ``-nan`` (so that such a value reaches its option's check)
_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (``prog: error: ...``), exit 2,
    and which reads any negative number (``-1e3``, ``-inf``) as a value, not an option.

    Parameters
    ----------
    *args, **kwargs
        As for ``argparse.ArgumentParser``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        """Exit with status 2 after one line on stderr.

        Parameters
        ----------
        message : str
            What is wrong (argparse names the option).
        """
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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


__all__ = ["ArgumentParser", "finite_float", "nonempty_str", "positive_float"]

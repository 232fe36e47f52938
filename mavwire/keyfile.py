"""MAVLink 2 signing keys on disk: the one key-file format both ends of the link read.

A key file holds the 32-byte secret key either as 64 hexadecimal digits (surrounding whitespace,
a trailing newline included, is ignored) or as exactly 32 raw bytes. Like an ssh private key it
must be a regular file that neither its group nor other users may read, write or execute (mode
``0600`` or stricter): a key anyone on the machine can read signs nothing. A key of all zeros is
refused too (MAVLink reads it as "signing off").

Make one with ``python -c "import secrets; print(secrets.token_hex(32))" > key && chmod 600 key``.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

KEY_BYTES = 32
_HEX_DIGITS = 2 * KEY_BYTES
_MAX_FILE_BYTES = 4096  # a key file is small; anything larger is not one


class KeyFileError(ValueError):
    """A key file that cannot be used; the message says why (never the key)."""


def key_from_hex(text: str) -> bytes:
    """The key of 64 hexadecimal digits.

    Parameters
    ----------
    text : str
        The digits (surrounding whitespace ignored).

    Returns
    -------
    bytes
        The 32-byte key.

    Raises
    ------
    KeyFileError
        Not 64 hexadecimal digits, or all zeros.
    """
    digits = text.strip()
    if len(digits) != _HEX_DIGITS:
        raise KeyFileError(f"a signing key is {_HEX_DIGITS} hexadecimal digits")
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise KeyFileError(f"a signing key is {_HEX_DIGITS} hexadecimal digits") from None
    return _usable(key)


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The signing key in the file ``path`` (format and permissions: the module docstring).

    Parameters
    ----------
    path : str or PathLike
        The key file.

    Returns
    -------
    bytes
        The 32-byte key.

    Raises
    ------
    KeyFileError
        The file is missing, not a regular file, readable or writable by group or others,
        or holds neither 64 hexadecimal digits nor 32 bytes.
    """
    p = Path(path)
    try:
        _check_file(p, p.stat())  # before reading: a FIFO or a huge file is never read
        data = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"{p}: {exc.strerror or exc}") from None
    if len(data) == KEY_BYTES:  # too short for 64 digits: the raw key
        return _usable(data)
    try:
        return key_from_hex(data.decode("ascii"))
    except (UnicodeDecodeError, KeyFileError):
        raise KeyFileError(f"{p}: holds neither {_HEX_DIGITS} hexadecimal digits nor "
                           f"{KEY_BYTES} bytes") from None


def _check_file(p: Path, st: os.stat_result) -> None:
    """Raise :class:`KeyFileError` unless ``p`` is a regular, private file of a key's size."""
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{p}: not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(f"{p}: permissions {stat.S_IMODE(st.st_mode):04o} are too open "
                           "(group or others have access); chmod 600 it")
    if st.st_size > _MAX_FILE_BYTES:
        raise KeyFileError(f"{p}: {st.st_size} bytes is not a key file")


def _usable(key: bytes) -> bytes:
    if not any(key):
        raise KeyFileError("a signing key of all zeros turns signing off in MAVLink")
    return key

"""On-disk cache for derived models and generated code.

The folder is ``$SLS_CACHE_DIR`` if set, else ``~/.cache/slung-load`` (XDG_CACHE_HOME honoured).
"""

from __future__ import annotations

import os
import pickle
import tempfile
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """Return the cache folder, created on first use.

    Returns
    -------
    pathlib.Path
        ``$SLS_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/slung-load`` (``~/.cache/slung-load``
        without ``XDG_CACHE_HOME``).
    """
    root = os.environ.get("SLS_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base) / "slung-load"
    path.mkdir(parents=True, exist_ok=True)
    return path


def load_pickle(path: Path) -> Any | None:
    """Load a cached object.

    Parameters
    ----------
    path : pathlib.Path
        The cache entry (a pickle).

    Returns
    -------
    object or None
        The object, or None if the entry is absent or unreadable (a stale cache is ignored).
    """
    try:
        with path.open("rb") as fh:
            return pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError):
        return None


def store_pickle(path: Path, obj: Any) -> None:
    """Write ``obj`` to the cache atomically (a crash never leaves a half-written entry).

    Parameters
    ----------
    path : pathlib.Path
        The cache entry; its folder must exist.
    obj : object
        Any picklable object.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            pickle.dump(obj, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

"""Which telemetry streams are due when: per-link default rates and SET_MESSAGE_INTERVAL."""

from __future__ import annotations

import math

from mavwire.px4 import AUTOPILOT_COMPID
from sim_bridge.telemetry import ENCODERS, PAYLOAD_STREAM

# Default rates (Hz) per link kind; 0 = off. ``None`` for the payload tracker means "every tick".
DEFAULT_RATES: dict[str, dict[str, float | None]] = {
    "offboard": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "HOME_POSITION": 0.5,
        "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 10.0,
        "LOCAL_POSITION_NED": 30.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
        "HIGHRES_IMU": 50.0, "ODOMETRY": 30.0, "VFR_HUD": 10.0, "ALTITUDE": 10.0,
        "MISSION_CURRENT": 1.0, PAYLOAD_STREAM: None,
    },
    "gcs": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.5,
        "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 5.0,
        "LOCAL_POSITION_NED": 50.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
        "HIGHRES_IMU": 0.0, "ODOMETRY": 0.0, "VFR_HUD": 4.0, "ALTITUDE": 1.0,
        "MISSION_CURRENT": 1.0, PAYLOAD_STREAM: 10.0,
    },
}


def stream_for(msg_id: int, compid: int) -> str | None:
    """The stream a SET_MESSAGE_INTERVAL addressed to ``compid`` for ``msg_id`` changes.

    Parameters
    ----------
    msg_id : int
        MAVLink message id (the command's ``param1``).
    compid : int
        Component the command is addressed to; 0 (broadcast) means the autopilot.

    Returns
    -------
    str or None
        The stream's name (a key of :data:`ENCODERS`); None when no stream of that component
        sends that message.
    """
    for name, (mid, comp, _) in ENCODERS.items():
        if mid == msg_id and (comp == compid or (compid in (0, AUTOPILOT_COMPID)
                                                 and comp == AUTOPILOT_COMPID)):
            return name
    return None


class StreamTable:
    """Per-link message intervals in simulated time, never shorter than one physics substep
    (``substep``; one tick when not given). :attr:`intervals` is read-only: change it with
    :meth:`set_interval`; :attr:`fine` is True while some stream is due more often than a tick
    (then the tick's substeps are observed too).

    Parameters
    ----------
    kind : str
        Link kind, a key of :data:`DEFAULT_RATES` (``"offboard"`` or ``"gcs"``).
    tick : float
        Simulation tick (s).
    substep : float or None
        Physics substep (s), the shortest interval; None: one tick.
    """

    def __init__(self, kind: str, tick: float, substep: float | None = None) -> None:
        self.tick = tick
        self.substep = tick if substep is None else substep
        self._defaults = {k: self._interval(v) for k, v in DEFAULT_RATES[kind].items()}
        self.intervals: dict[str, float] = dict(self._defaults)
        self._next: dict[str, float] = dict.fromkeys(self.intervals, 0.0)
        self._streams_on()

    def _streams_on(self) -> None:
        """Note the streams that are on, ``(name, interval)`` in :data:`ENCODERS` order, and
        whether one of them is faster than the tick."""
        self._active = [(name, iv) for name, iv in self.intervals.items() if iv > 0]
        self.fine = any(iv < self.tick * (1.0 - 1e-9) for _, iv in self._active)

    def _interval(self, hz: float | None) -> float:
        if hz is None:
            return self.tick
        return 0.0 if hz <= 0 else max(1.0 / hz, self.substep)

    def set_interval(self, name: str, interval_us: float, now: float) -> float:
        """MAV_CMD_SET_MESSAGE_INTERVAL (-1 off, 0 default); returns the interval set (s).
        A ValueError for NaN or an infinity, leaving the stream as it was.

        Parameters
        ----------
        name : str
            Stream name, a key of :data:`ENCODERS`.
        interval_us : float
            Requested interval (µs, the command's ``param2``): negative turns the stream off,
            0 restores its default rate.
        now : float
            Simulated time (s); the stream is next due then.

        Returns
        -------
        float
            The interval set (s), at least one substep; 0.0 when off.

        Raises
        ------
        ValueError
            When ``interval_us`` is NaN or infinite.
        """
        if not math.isfinite(interval_us):
            raise ValueError(f"message interval must be finite, got {interval_us}")
        if interval_us < 0:
            self.intervals[name] = 0.0
        elif interval_us == 0:
            self.intervals[name] = self._defaults[name]
        else:
            self.intervals[name] = max(interval_us * 1e-6, self.substep)
        self._next[name] = now
        self._streams_on()
        return self.intervals[name]

    def interval_us(self, name: str) -> int:
        """The current interval (µs) of a stream; -1 when off.

        Parameters
        ----------
        name : str
            Stream name, a key of :data:`ENCODERS`.

        Returns
        -------
        int
            The interval (µs), as MESSAGE_INTERVAL reports it; -1 when off.
        """
        iv = self.intervals[name]
        return -1 if iv <= 0 else int(round(iv * 1e6))

    def due(self, now: float) -> list[str]:
        """Streams due at simulated time ``now`` (in :data:`ENCODERS` order); schedules the next.

        Parameters
        ----------
        now : float
            Simulated time (s).

        Returns
        -------
        list of str
            Names of the streams due, in :data:`ENCODERS` order.
        """
        t = now + 1e-9
        nxt = self._next
        out = []
        for name, iv in self._active:
            if t >= nxt[name]:
                out.append(name)
                n = nxt[name] + iv
                nxt[name] = n if n > t else now + iv
        return out

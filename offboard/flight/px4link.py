"""The client's links in a flight through a PX4: PX4's offboard link and the load link, as one.

A PX4 knows nothing of the load; its state comes from a tracker on a link of its own (``sls sim
--sitl``: ODOMETRY of the load, component :data:`mavwire.px4.PAYLOAD_COMPID` of the vehicle's
system, to UDP ``14700+N``; docs/px4-sitl.md). :class:`PairedLink` puts the two UDP links behind
the one-link interface the client uses (:class:`offboard.flight.link.UdpLink`): it sends on
PX4's link only, and receives from both, in turns when both have a datagram waiting (neither
can hold the other up), so that the client's telemetry takes the vehicle's and the load's
samples as from one autopilot link.
Every frame of both goes into the tlog. :func:`wait_ready` waits for PX4's pre-arm checks.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from mavwire.px4 import AUTOPILOT_COMPID
from offboard.flight.companion import FlightError
from offboard.flight.link import PolledLink, UdpLink, mavlink
from offboard.flight.tlog import Tlog

if TYPE_CHECKING:
    from offboard.flight.companion import Companion


class PairedLink(PolledLink):
    """PX4's offboard link and the load link as one (see the module docstring).

    Parameters
    ----------
    autopilot : UdpLink
        The link to PX4 (sends to PX4's offboard port; PX4 answers its first sender).
    load : UdpLink
        The load link, bound where the tracker sends (never sent on).
    """

    def __init__(self, autopilot: UdpLink, load: UdpLink) -> None:
        self.autopilot, self.load = autopilot, load
        super().__init__([autopilot.sock, load.sock])
        self._turn = 0  # which link is read first when both have a datagram waiting

    def __getattr__(self, name: str) -> Any:
        """Everything else is the autopilot link's (``mav``, ``remote``, ``port``, ...)."""
        return getattr(self.autopilot, name)

    @property
    def tlog(self) -> Tlog | None:
        """Where every frame of both links goes."""
        return self.autopilot.tlog

    @tlog.setter
    def tlog(self, tlog: Tlog | None) -> None:
        self.autopilot.tlog = self.load.tlog = tlog

    def send(self, msg: Any) -> None:
        """Send on PX4's link (:meth:`UdpLink.send`).

        Parameters
        ----------
        msg : pymavlink message or record
            What to send.
        """
        self.autopilot.send(msg)

    def _read(self, ready: list[tuple[int, int]]) -> list[Any]:
        """The next datagram of a link with one waiting, in turns when both have one."""
        fds = {fd for fd, _ in ready}
        links = [link for link in (self.autopilot, self.load) if link.sock.fileno() in fds]
        self._turn ^= 1
        return links[self._turn % len(links)].receive(0.0)

    def close(self) -> None:
        """Release both sockets."""
        self.autopilot.close()
        self.load.close()


def px4_link(offboard_port: int, load_port: int) -> PairedLink:
    """The client's links to PX4 SITL instance N on this machine: PX4's offboard link
    (sending first, from a port of our own, to ``offboard_port`` = 14580+N; PX4 answers its
    first sender, whatever N) and the load link (listening on ``load_port`` = 14700+N).

    Parameters
    ----------
    offboard_port : int
        PX4's offboard port, UDP.
    load_port : int
        The load link's port, UDP, bound here.

    Returns
    -------
    PairedLink
        Both links as one.

    Raises
    ------
    OSError
        When the load link's port cannot be bound (one line).
    """
    autopilot = UdpLink(("127.0.0.1", 0), ("127.0.0.1", offboard_port))
    try:
        load = UdpLink(("127.0.0.1", load_port), None)
    except OSError:
        autopilot.close()
        raise
    return PairedLink(autopilot, load)


def wait_ready(client: Companion, timeout: float) -> float:
    """Wait until PX4 would arm: SYS_STATUS with the pre-arm check healthy (PX4 gets there a
    few seconds after a cold start, once its estimator has aligned). What else comes goes to
    the client's telemetry; the client's heartbeat goes on.

    Parameters
    ----------
    client : Companion
        Connected to PX4.
    timeout : float
        Wall-clock seconds.

    Returns
    -------
    float
        PX4's clock when it was ready, s.

    Raises
    ------
    FlightError
        When PX4 is not ready in time (naming its latest STATUSTEXT).
    """
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        client.heartbeat()
        for m in client.link.receive(0.1):
            if (m.get_type() == "SYS_STATUS" and m.get_srcSystem() == client.target_system
                    and m.get_srcComponent() == AUTOPILOT_COMPID
                    and m.onboard_control_sensors_health & prearm):
                return client.tel.now
            client.tel.update(m)
    texts = client.tel.statustext
    raise FlightError(f"PX4 not ready for take-off within {timeout:.0f} s"
                      + (f" ({texts[-1]})" if texts else ""))

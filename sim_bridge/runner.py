"""The emulated autopilot on its links, with the real-time or the lockstep clock.

In real time the autopilot ticks every control period of wall-clock time and answers messages
as they arrive. In lockstep (``docs/sim.md`` states the protocol in full):

* Before the first *tick message* (SET_ACTUATOR_CONTROL_TARGET group 0 or
  SET_POSITION_TARGET_LOCAL_NED) from the offboard peer the simulated clock stands at 0; the
  autopilot sends its HEARTBEAT once a second of wall-clock time and answers commands, so that
  a client finds the vehicle and sets it up.
* Each tick message from the offboard peer is applied, then the simulation advances one control
  period and the telemetry due is sent. A tick message stamped with the same non-zero time as
  the previous one (``time_usec``; ``time_boot_ms`` at control periods of 2 ms and more) is a
  client's repeat of a command whose answer it has not seen yet: it is dropped and counted, so
  that a slow answer never costs a tick.
* The simulation waits for the controller as long as the offboard peer is alive; it free-runs in
  real time only after ``grace`` seconds of wall clock without any datagram from it (the
  controller is gone), so that failsafes still trigger, until the next tick message.
* With an impaired downlink (:mod:`sim_bridge.impair`) a tick message still advances the clock
  (it is the controller's turn, whatever happens to its content on the way), and the simulation
  advances tick by tick, the last command held, until the telemetry of a tick newer than any
  before has gone out to the client, at most :data:`FILL_MAX_S` of simulated time. A tick's
  telemetry travels as one unit (its datagrams share one fate), and one tick sends at most one
  new tick's telemetry (others due wait for the next ticks), so that a client answers each tick
  message once whatever the timing of its reads.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable, Mapping, Sequence

from mavwire.spin import lockstep_spin, spin
from sim_bridge.autopilot import Autopilot, SimulationDivergedError
from sim_bridge.impair import ImpairedLink
from sim_bridge.link import Endpoint, mavlink
from sim_bridge.snapshot import TELEMETRY_CLAMPS, Snapshot
from sim_bridge.streams import StreamTable
from sim_bridge.telemetry import (
    AUTOPILOT_COMPID,
    ENCODERS,
    ODOMETRY_PAIR,
    PAYLOAD_COMPID,
    OdometryFrames,
)

_RESYNC_S = 0.5  # real time: if the simulation falls this far behind, stop catching up
IDLE_HEARTBEAT_S = 1.0  # lockstep before the first tick message: wall s between heartbeats
_WAKE_S = 0.25  # longest wait in select: a stop signal is seen within this
FILL_MAX_S = 1.0  # lockstep, impaired downlink: most simulated s one tick message advances
_MS_STAMP_MIN_TICK_S = 0.002  # time_boot_ms tells samples apart from this control period on


def _send_due(ep: Endpoint, due: list[str], snap: Snapshot) -> None:
    """The streams ``due`` on one link, one datagram per component in :data:`ENCODERS` order:
    the autopilot's batch, then the payload tracker's own (a device of its own on a real rig).
    Each batch is encoded just before it goes out, so the client reads the first while the next
    is built."""
    batch: list[tuple[mavlink.MAVLink_message, int]] = []
    for name in due:
        _, comp, enc = ENCODERS[name]
        if batch and comp != batch[-1][1]:
            ep.send_batch(batch)
            batch = []
        batch.append((enc(snap), comp))
    ep.send_batch(batch)


class SimRunner:
    """The emulated autopilot on its links, with the real-time or lockstep clock.

    Parameters
    ----------
    autopilot : Autopilot
        The vehicle.
    endpoints : list of (Endpoint, StreamTable)
        Its links, the offboard link first (it drives the lockstep clock).
    lockstep : bool
        Lockstep clock (module docstring) instead of real time.
    grace : float
        Lockstep: wall-clock seconds without any datagram from the offboard peer after which
        the simulation free-runs.
    duration : float
        Stop after this much simulated time, s (0: run until stopped).
    impaired : mapping of Endpoint to ImpairedLink, optional
        The links whose datagrams are impaired.
    on_tick : callable, optional
        Called after each tick, once its telemetry is out (the flight log).

    Attributes
    ----------
    failure : str or None
        After :meth:`run`: why the simulation had to stop (one line), or None.
    """

    def __init__(self, autopilot: Autopilot, endpoints: list[tuple[Endpoint, StreamTable]],
                 *, lockstep: bool, grace: float, duration: float,
                 impaired: Mapping[Endpoint, ImpairedLink] | None = None,
                 on_tick: Callable[[], None] | None = None) -> None:
        self.ap = autopilot
        self.links = endpoints
        self.lockstep = lockstep
        self.grace = grace
        self.duration = duration
        self.stop = False
        self.ticks = 0
        self.failure: str | None = None
        for ep, _ in endpoints:
            autopilot.link_counters.append(ep.counters)
        self._offboard = endpoints[0][0]
        # lockstep with a core to spare: wait for the next tick message by polling, not
        # sleeping (the client on the other core answers sooner than a wake-up takes)
        self.spin_s = lockstep_spin(lockstep)
        self._odometry = {ep: OdometryFrames(ep.sysid) for ep, _ in endpoints}
        self._poller = select.poll()  # for spinning: cheaper per call than select.select
        self._by_fd = {ep.fileno(): ep for ep, _ in endpoints}
        for fd in self._by_fd:
            self._poller.register(fd, select.POLLIN)
        self._engaged = False  # lockstep: a tick message has come
        self._last_stamp: int | None = None  # lockstep: the previous tick message's stamp
        self._ms_stamps = autopilot.tick_s >= _MS_STAMP_MIN_TICK_S - 1e-12
        self._clamps_seen = TELEMETRY_CLAMPS.count
        self._impaired = dict(impaired or {})
        self._on_tick = on_tick
        self._fill_max = max(1, round(FILL_MAX_S / autopilot.tick_s))
        self._sample_sent = False
        for imp in self._impaired.values():
            if lockstep:
                imp.use_clock(lambda: autopilot.t)
                imp.timed = False  # between ticks; a tick's telemetry is timed (see _tick)

    # ------------------------------------------------------------------ sending
    def _send_pending_text(self) -> None:
        """The queued STATUSTEXTs and the autopilot's other messages for every link (mission
        progress), on every link."""
        ap = self.ap
        out = [mavlink.MAVLink_statustext_message(severity, text.encode())
               for severity, text in ap.statustext] + ap.broadcast
        for msg in out:
            for ep, _ in self.links:
                ep.send(msg, AUTOPILOT_COMPID)
        ap.statustext.clear()
        ap.broadcast.clear()

    def _fine(self) -> bool:
        """Some link has a stream due more often than once a tick."""
        for _, streams in self.links:  # noqa: SIM110 (per tick: a third of any()'s cost)
            if streams.fine:
                return True
        return False

    def _publish(self) -> None:
        """Pending STATUSTEXT, then the telemetry due now on each link, the offboard link's
        first, from one snapshot of the vehicle now (a lockstep client's usual tick, the two
        ODOMETRY alone, straight from the plant's state)."""
        ap = self.ap
        if ap.statustext or ap.broadcast:
            self._send_pending_text()
        t = ap.t
        snap = None
        for ep, streams in self.links:
            due = streams.due(t)
            if due == ODOMETRY_PAIR and not ep.signs:
                s, t_us, frames = ap.plant.raw_state(), int(round(t * 1e6)), self._odometry[ep]
                ep.send_frame(frames.vehicle(t_us, s, ep.next_seq(AUTOPILOT_COMPID)))
                ep.send_frame(frames.payload(t_us, s, ep.next_seq(PAYLOAD_COMPID)))
            elif due:
                if snap is None:
                    snap = ap.snapshot()
                _send_due(ep, due, snap)

    def _idle_heartbeat(self) -> None:
        """Lockstep before the first tick message: the autopilot's HEARTBEAT on every link, the
        clock untouched."""
        snap = self.ap.snapshot()
        _, comp, enc = ENCODERS["HEARTBEAT"]
        for ep, _ in self.links:
            ep.send(enc(snap), comp)
        self._flush()

    def _flush(self) -> None:
        """Send what the downlink impairments let through now; in lockstep between ticks only
        what takes no simulated time (telemetry leaves at the ticks)."""
        for imp in self._impaired.values():
            imp.flush(timed=not self.lockstep)

    def _note_clamps(self) -> None:
        if self._clamps_seen == 0:
            self.ap.say("Telemetry out of its field range: saturated",
                        mavlink.MAV_SEVERITY_WARNING)
        self._clamps_seen = TELEMETRY_CLAMPS.count

    # ------------------------------------------------------------------ the clock
    def _tick(self) -> None:
        """Advance one tick and send what is due at its end; while some stream is faster than
        the tick, also what is due at each physics substep within it, with that substep's
        state. The bookkeeping comes after the sends."""
        ap = self.ap
        imps = self._impaired
        if imps:
            self._deliver()
            if self.lockstep:  # a tick's telemetry travels as one unit
                for imp in imps.values():
                    imp.begin_tick(self.ticks)
        ap.tick(self._publish if self._fine() else None)
        self._publish()
        if imps:
            for ep, imp in imps.items():
                if self.lockstep:  # one new tick's telemetry to the client per tick
                    sent = imp.end_tick()
                    if ep is self._offboard:
                        self._sample_sent = sent
                imp.flush(one_tick=self.lockstep and ep is self._offboard)
        self.ticks += 1
        if self._on_tick is not None:
            self._on_tick()
        if TELEMETRY_CLAMPS.count != self._clamps_seen:
            self._note_clamps()
        if self.duration and ap.t >= self.duration - 1e-9:
            self.stop = True

    def _turn(self) -> None:
        """Lockstep: a tick message from the offboard peer came. One tick; with an impaired
        link, more until a lockstep sample has gone out (module docstring)."""
        self._engaged = True
        imp = self._impaired.get(self._offboard) if self._impaired else None
        if imp is None:
            self._tick()
            return
        before = imp.ticks_out
        for _ in range(self._fill_max):
            self._tick()
            if imp.ticks_out != before or not self._sample_sent or self.stop:
                return

    def _repeat(self, msg: mavlink.MAVLink_message) -> bool:
        """A tick message stamped as the previous one: a repeat (counted)."""
        stamp = getattr(msg, "time_usec", None)
        if stamp is None:
            stamp = msg.time_boot_ms * 1000 if self._ms_stamps else 0
        if stamp and stamp == self._last_stamp:
            self.ap.counters["rx_repeat"] += 1
            return True
        self._last_stamp = stamp
        return False

    # ------------------------------------------------------------------ receiving
    def _service(self, ready: Sequence[Endpoint]) -> bool:
        """Handle what arrived, datagram by datagram; True if a lockstep tick message was among
        it. A tick message is answered before the next datagram is read."""
        ticked = False
        ap = self.ap
        for ep, streams in self.links:
            if ep not in ready:
                continue
            ticks_here = self.lockstep and ep is self._offboard
            imp = self._impaired.get(ep) if self._impaired else None
            while (msgs := ep.receive_datagram()) is not None:
                if not msgs:
                    continue
                if imp is not None:
                    ticked = self._arrive(imp, msgs, ticks_here and ep.from_peer) or ticked
                    continue
                for msg in msgs:
                    tick = ticks_here and ap.is_tick_message(msg) and ep.from_peer
                    if tick and self._repeat(msg):
                        continue
                    for reply, comp in ap.handle(msg, streams):
                        ep.send(reply, comp)
                    if tick:
                        self._turn()
                        ticked = True
                    elif ap.statustext or ap.broadcast:
                        self._send_pending_text()
        return ticked

    def _arrive(self, imp: ImpairedLink, msgs: list, clock_peer: bool) -> bool:
        """A datagram on an impaired link: its messages into the uplink impairment, then a
        lockstep turn per tick message (``clock_peer``: it came from the offboard peer in
        lockstep); True if there was one."""
        turns = 0
        if clock_peer:
            kept = []
            for msg in msgs:
                if self.ap.is_tick_message(msg):
                    if self._repeat(msg):
                        continue
                    turns += 1
                kept.append(msg)
            msgs = kept
        if msgs:
            imp.arrive(msgs, timed=not self.lockstep or turns > 0)
        for _ in range(turns):
            self._turn()
        if not turns:
            self._deliver()
        return turns > 0

    def _deliver(self) -> None:
        """Hand the autopilot what the uplink impairments let through by now; send the
        answers."""
        ap = self.ap
        for ep, streams in self.links:
            imp = self._impaired.get(ep)
            if imp is None:
                continue
            for msgs in imp.delivered():
                for msg in msgs:
                    for reply, comp in ap.handle(msg, streams):
                        ep.send(reply, comp)
                if ap.statustext or ap.broadcast:
                    self._send_pending_text()
        self._flush()

    def _spin(self) -> list[Endpoint]:
        """The links with data after polling for up to :attr:`spin_s` (:func:`mavwire.spin.spin`).
        """
        return [self._by_fd[fd] for fd, _ in spin(self._poller.poll, self.spin_s)]

    # ------------------------------------------------------------------ running
    def run(self) -> int:
        """Serve until stopped (signal or ``duration``) or the simulation diverges.

        Returns
        -------
        int
            The exit status: 0, or 1 when the simulation diverged (:attr:`failure` says why).
        """
        try:
            self._loop()
        except SimulationDivergedError as exc:
            self.failure = str(exc)
            return 1
        return 0

    def _loop(self) -> None:
        dt = self.ap.tick_s
        socks = [ep for ep, _ in self.links]
        offboard = self._offboard
        now = time.monotonic()
        next_wall = next_idle = peer_wall = now
        peer_count = offboard.peer_datagrams
        was_free = False
        while not self.stop:
            now = time.monotonic()
            if offboard.peer_datagrams != peer_count:
                peer_count, peer_wall = offboard.peer_datagrams, now
            free = not self.lockstep or (self._engaged and now - peer_wall >= self.grace)
            if free and not was_free:  # free-running starts now
                next_wall = now
            was_free = free
            if free:
                deadline = next_wall
            elif not self._engaged:
                deadline = min(next_idle, now + _WAKE_S)
            else:
                deadline = min(peer_wall + self.grace, now + _WAKE_S)
            for imp in self._impaired.values():
                wake = imp.wake_at()
                if wake is not None and wake < deadline:
                    deadline = wake
            ready = self._spin() if self._engaged and not free and self.spin_s > 0.0 else None
            if not ready:
                ready, _, _ = select.select(socks, [], [], max(0.0, deadline - now))
            if ready and self._service(ready):
                next_wall = time.monotonic() + dt
                continue
            if self._impaired:
                self._deliver()
            now = time.monotonic()
            if free and now >= next_wall:
                self._tick()
                next_wall += dt
                if now - next_wall > _RESYNC_S:
                    next_wall = now
            elif self.lockstep and not self._engaged and now >= next_idle:
                self._idle_heartbeat()
                next_idle = now + IDLE_HEARTBEAT_S

    def summary(self) -> str:
        """What the links received and refused, what was saturated, dropped and repeated: one
        line.

        Returns
        -------
        str
            The line (no trailing newline).
        """
        ap = self.ap
        parts = [f"stopped at t = {ap.t:.3f} s after {self.ticks} ticks"]
        for ep, _ in self.links:
            c = ep.counters
            parts.append(f"{ep.name}: {c.datagrams} datagrams, {c.messages} messages, refused "
                         f"{c.bad_crc} bad checksum, {c.bad_data} bad data, {c.unknown_id} "
                         f"unknown id, {c.bad_signature} bad signature, {c.foreign} from "
                         "other senders")
            imp = self._impaired.get(ep)
            if imp is not None:
                parts.append(f"{ep.name} impairment: {imp.summary()}")
        k = ap.counters
        parts.append(f"telemetry values saturated {TELEMETRY_CLAMPS.count}, motor commands "
                     f"clamped {k['act_clamped']}, not finite {k['act_nonfinite']}, lockstep "
                     f"repeats dropped {k['rx_repeat']}, wrong target {k['wrong_target']}")
        return "; ".join(parts)

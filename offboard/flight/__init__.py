"""The MAVLink flight client and what it flies, one module per job.

- :mod:`~offboard.flight.link`: the UDP MAVLink 2 link (transport, its peer, frame splitting,
  parsing); :mod:`~offboard.flight.signing`: its MAVLink 2 signing.
- :mod:`~offboard.flight.telemetry`: the latest vehicle and load samples and autopilot state.
- :mod:`~offboard.flight.estimation`: the thesis state x16 from those samples;
  :mod:`~offboard.flight.cable`: the cable from the load's own motion instead.
- :mod:`~offboard.flight.companion`: the companion computer on one link (heartbeat, the stream,
  commands and their ACKs, the watchdog); :mod:`~offboard.flight.client`:
  :class:`~offboard.flight.client.MavlinkClient`, that and the flight plan (arm, take off,
  OFFBOARD, land); :mod:`~offboard.flight.params`: the parameter protocol.
- :mod:`~offboard.flight.guidance`: the load's reference plan and what turns it into commands.
- :mod:`~offboard.flight.outputs`: output stages, how a command goes out on the wire;
  :mod:`~offboard.flight.rates`: the rate-level stage (body rates and thrust) for a current PX4,
  on :mod:`~offboard.flight.px4model`, PX4's thrust model and rate loop.
- :mod:`~offboard.flight.simproc`: the embedded simulator's process;
  :mod:`~offboard.flight.px4sitl`: a real PX4 SITL and its simulator's processes;
  :mod:`~offboard.flight.px4link`: the client's two links in a flight through PX4.
- :mod:`~offboard.flight.log`, :mod:`~offboard.flight.tlog`, :mod:`~offboard.flight.summary`,
  :mod:`~offboard.flight.plots`: the flight's record and figures.

The ``sls fly`` command line is :mod:`offboard.cli.fly`.
"""

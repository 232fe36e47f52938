"""The MAVLink flight client: link, telemetry and state estimation, output stages, the flight
plan and its state machine, the flight log and tlog, plots, and ``sls fly``."""

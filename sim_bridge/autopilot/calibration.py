"""MAV_CMD_PREFLIGHT_CALIBRATION as PX4 1.18 SITL answers it, a mixin of ``Autopilot``.

The emulator has no sensors to calibrate; it answers as PX4 SITL does and sends the STATUSTEXTs
PX4's calibration sends (what QGroundControl and MAVSDK's ``calibration`` plugin read), spread
over simulated time:

* gyroscope (param1 1): ACCEPTED; "[cal] calibration started: 2 gyro", "[cal] progress <0>" to
  "<100>" in steps of 10, "[cal] calibration done: gyro";
* level horizon (param5 2): ACCEPTED; "started: 2 level", progress 0 to 100 in steps of 20 (100
  twice, as PX4), "done: level";
* barometer (param3 1): ACCEPTED; "started: 2 baro", "done: baro";
* ESC (param7 1): DENIED, "[cal] calibration failed: Disconnect battery and try again" (in two
  STATUSTEXTs, as PX4 cuts it);
* all parameters 0 cancels: a running calibration ends with "[cal] calibration cancelled" and
  TEMPORARILY_REJECTED (PX4's answer), otherwise ACCEPTED;
* armed: TEMPORARILY_REJECTED, no text; during a calibration another one is DENIED ("command
  denied during calibration: 241") and arming is refused ("Arming denied: calibrating").

Magnetometer and accelerometer calibration (param2 1, param5 1), which PX4 starts and then waits
for the vehicle to be turned on each side, and the others (airspeed, RC, temperature) are
UNSUPPORTED: the emulated vehicle cannot be turned by hand.

Uses the shared state only; extends ``ModeMachine.prearm_failure`` (arming refused while
calibrating) and ``ModeMachine._state_machine`` (the texts sent over time) through ``super()``,
so ``Autopilot`` lists it before ``Failures`` and ``ModeMachine``.
"""

from __future__ import annotations

from sim_bridge.autopilot.replies import ACCEPTED, DENIED, REJECTED, UNSUPPORTED
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink

C = mavlink
#: simulated seconds each calibration takes (PX4 SITL's, measured: docs/conformance.md)
DURATION_S = {"gyro": 1.0, "level": 0.7, "baro": 3.0}
_PROGRESS = {"gyro": list(range(0, 101, 10)), "level": [*range(0, 101, 20), 100], "baro": []}


def calibration_texts(kind: str) -> list[str]:
    """The STATUSTEXTs of one calibration, in order.

    Parameters
    ----------
    kind : str
        ``"gyro"``, ``"level"`` or ``"baro"``.

    Returns
    -------
    list of str
        "started", the progress lines, "done".
    """
    return ([f"[cal] calibration started: 2 {kind}"]
            + [f"[cal] progress <{p}>" for p in _PROGRESS[kind]]
            + [f"[cal] calibration done: {kind}"])


class Calibration(AutopilotState):
    """The preflight calibration command (module docstring)."""

    @property
    def calibrating(self) -> bool:
        """A calibration is running."""
        return bool(self._cal)

    def calibrate(self, p: list[float]) -> int:
        """MAV_CMD_PREFLIGHT_CALIBRATION (module docstring).

        Parameters
        ----------
        p : list of float
            param1..param7.

        Returns
        -------
        int
            MAV_RESULT.
        """
        flags = [round(v) for v in p]
        if not any(flags):
            if not self._cal:
                return ACCEPTED
            self._cal = []
            self.say("[cal] calibration cancelled", C.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if self._cal:
            self.say(f"command denied during calibration: {C.MAV_CMD_PREFLIGHT_CALIBRATION}",
                     C.MAV_SEVERITY_CRITICAL)
            return DENIED
        if self.armed:
            return REJECTED
        if flags[6] == 1:
            self.say("[cal] calibration failed: Disconnect battery and try again",
                     C.MAV_SEVERITY_CRITICAL)
            return DENIED
        kind = {(0, 1): "gyro", (4, 2): "level", (2, 1): "baro"}.get(
            next(((i, v) for i, v in enumerate(flags) if v), (0, 0)))
        if kind is None or sum(1 for v in flags if v) != 1:
            return UNSUPPORTED
        texts = calibration_texts(kind)
        step = DURATION_S[kind] / max(1, len(texts) - 1)
        self._cal = [(self.t + i * step, text) for i, text in enumerate(texts)]
        return ACCEPTED

    def prearm_failure(self, mode: tuple[int, int] | None = None) -> str | None:
        """As :meth:`Failures.prearm_failure`; no arming while calibrating.

        Parameters
        ----------
        mode : tuple of (int, int) or None
            PX4 (main, sub) mode to check arming in; None: the current one.

        Returns
        -------
        str or None
            The STATUSTEXT PX4 would send, or None when arming would pass.
        """
        if self._cal:
            return "Arming denied: calibrating"
        return super().prearm_failure(mode)

    def _state_machine(self) -> None:
        """As :meth:`Failures._state_machine`, then the calibration's STATUSTEXTs that are
        due."""
        super()._state_machine()
        while self._cal and self._cal[0][0] <= self.t + 1e-9:
            _, text = self._cal.pop(0)
            self.say(text, C.MAV_SEVERITY_INFO)

"""Cross-configuration mixer (thesis eq. 2.4), airframe files and the mixer calibration tool."""

from mixer.airframe import Airframe, AirframeError, Body, Rotors, load_airframe

__all__ = ["Airframe", "AirframeError", "Body", "Rotors", "load_airframe"]

"""Cross-configuration mixer (thesis eq. 2.4) with desaturation, PWM scaling, and the thrust-stand
calibration tool."""

from airframe import Airframe, AirframeError, Body, Rotors, load_airframe
from mixer.mixer import (
    ROTOR_SPIN,
    Mixer,
    MixResult,
    effectiveness_matrix,
    forward,
    inverse,
    mixer_for,
    pwm_us,
    rotor_angles_deg,
    rotor_positions,
)

__all__ = [
    "ROTOR_SPIN",
    "Airframe",
    "AirframeError",
    "Body",
    "MixResult",
    "Mixer",
    "Rotors",
    "effectiveness_matrix",
    "forward",
    "inverse",
    "load_airframe",
    "mixer_for",
    "pwm_us",
    "rotor_angles_deg",
    "rotor_positions",
]

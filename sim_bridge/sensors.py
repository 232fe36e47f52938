"""Sensor models of the PX4 simulator API: noise, bias, the Earth's field, GPS error.

PX4 refuses sensors that never change: its sensor validator marks one stale after more than 100
consecutive samples within 1e-6 of each other, and with no valid magnetometer the estimator has no
heading reference. These models give what PX4's own simulators give (SIH's IMU, PX4's simulated
barometer, magnetometer and GPS), from a seeded generator, so that the same seed and flight give
the same samples:

* accelerometer and gyro: the true specific force and body rates, plus a turn-on bias drawn once
  per run and white Gaussian noise per sample;
* magnetometer: the geomagnetic field at PX4 SITL's default home (:data:`HOME_FIELD`, from the
  World Magnetic Model, the table PX4 compares the measurement with) rotated into the body frame,
  plus white noise;
* barometer: the ISA pressure of the true altitude, plus white noise;
* GPS: the true position and velocity plus first-order Gauss-Markov errors (correlated over a
  fraction of a second, as PX4's simulated GPS), with the accuracy and fix PX4's simulated GPS
  reports.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

#: Sea-level pressure of the ISA, hPa, and the exponent of its troposphere formula.
_P0_HPA = 1013.25
_ISA_K = 2.25577e-5  # 1/m
_ISA_EXP = 5.25588


@dataclass(frozen=True)
class EarthField:
    """The geomagnetic field at one place.

    Parameters
    ----------
    declination_deg : float
        Angle of the horizontal field from true north, degrees, positive east.
    inclination_deg : float
        Angle of the field below the horizontal, degrees, positive down.
    strength_gauss : float
        Total intensity, gauss.
    """

    declination_deg: float
    inclination_deg: float
    strength_gauss: float

    def ned(self) -> np.ndarray:
        """The field vector.

        Returns
        -------
        ndarray, shape (3,)
            The field, gauss, north-east-down.
        """
        d, i = math.radians(self.declination_deg), math.radians(self.inclination_deg)
        h = self.strength_gauss * math.cos(i)
        return np.array([h * math.cos(d), h * math.sin(d), self.strength_gauss * math.sin(i)])


#: The field at PX4 SITL's default home 47.397742 N, 8.545594 E: PX4's World Magnetic Model table
#: (WMM-2020 at epoch 2023.57, 10-degree grid) interpolated bilinearly there, as PX4 looks it up.
#: The 2025 model differs by less than 0.2 degrees and 0.3 %; within the 10 km a start may be
#: placed away from home the field changes by less than 0.1 degree, so it is taken as constant.
HOME_FIELD = EarthField(declination_deg=3.27, inclination_deg=63.14, strength_gauss=0.482)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations (1 sigma) of the sensor errors; defaults near PX4's own simulators.

    Parameters
    ----------
    accel : float
        Accelerometer white noise per sample, m/s² (SIH: 0.1).
    gyro : float
        Gyro white noise per sample, rad/s (SIH: 0.01).
    mag : float
        Magnetometer white noise per sample, gauss (PX4's simulated magnetometer: 0.02).
    baro : float
        Barometer white noise per sample, Pa (PX4's simulated barometer: 1 Pa, 0.01 hPa).
    accel_bias : float
        Accelerometer turn-on bias per axis, m/s², drawn once per run.
    gyro_bias : float
        Gyro turn-on bias per axis, rad/s, drawn once per run.
    gps_position : float
        GPS horizontal position error, m (stationary sigma; vertical 1.5 times that).
    gps_velocity : float
        GPS horizontal velocity error, m/s (stationary sigma; vertical 1.2 times that).
    """

    accel: float = 0.1
    gyro: float = 0.01
    mag: float = 0.02
    baro: float = 1.0
    accel_bias: float = 0.02
    gyro_bias: float = 0.001
    gps_position: float = 0.03
    gps_velocity: float = 0.025

    def scaled(self, k: float) -> SensorNoise:
        """Every standard deviation times ``k`` (0: ideal sensors, which PX4 refuses as stale).

        Parameters
        ----------
        k : float
            Scale factor, >= 0.

        Returns
        -------
        SensorNoise
            The scaled noise.
        """
        if not (k >= 0.0 and math.isfinite(k)):
            raise ValueError(f"sensor noise scale must be a finite number >= 0, got {k}")
        return replace(self, **{f.name: getattr(self, f.name) * k for f in fields(self)})


@dataclass(frozen=True)
class GpsReport:
    """What the simulated receiver reports besides position and velocity (PX4's simulated GPS).

    Parameters
    ----------
    fix_type : int
        GPS_FIX_TYPE: 3 = 3-D fix.
    satellites : int
        Satellites used.
    eph : float
        Horizontal position accuracy, m.
    epv : float
        Vertical position accuracy, m.
    position_tau : float
        Correlation time of the position error, s.
    velocity_tau : float
        Correlation time of the velocity error, s.
    """

    fix_type: int = 3
    satellites: int = 10
    eph: float = 0.9
    epv: float = 1.78
    position_tau: float = 0.45
    velocity_tau: float = 0.2


@dataclass(frozen=True)
class ImuSample:
    """One HIL_SENSOR's worth of measurements.

    Parameters
    ----------
    accel : tuple of 3 float
        Specific force, m/s², body FRD.
    gyro : tuple of 3 float
        Body rates, rad/s, FRD.
    mag : tuple of 3 float
        Magnetic field, gauss, body FRD.
    pressure_hpa : float
        Absolute pressure, hPa.
    pressure_alt : float
        Altitude of that pressure in the ISA, m.
    """

    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    mag: tuple[float, float, float]
    pressure_hpa: float
    pressure_alt: float


def isa_pressure_hpa(altitude_m: float) -> float:
    """The pressure of the International Standard Atmosphere's troposphere at an altitude.

    Parameters
    ----------
    altitude_m : float
        Altitude, m AMSL.

    Returns
    -------
    float
        Pressure, hPa.
    """
    return _P0_HPA * (1.0 - _ISA_K * altitude_m) ** _ISA_EXP


def isa_altitude_m(pressure_hpa: float) -> float:
    """The ISA altitude of a pressure: :func:`isa_pressure_hpa` inverted.

    Parameters
    ----------
    pressure_hpa : float
        Pressure, hPa.

    Returns
    -------
    float
        Altitude, m AMSL.
    """
    return (1.0 - (pressure_hpa / _P0_HPA) ** (1.0 / _ISA_EXP)) / _ISA_K


def _body(q: Sequence[float], v: np.ndarray) -> np.ndarray:
    """``R(q)^T v``: an NED vector in the body FRD frame of the unit quaternion ``q``
    (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return R.T @ v


class _GaussMarkov:
    """A first-order Gauss-Markov process per axis, started from its stationary distribution."""

    def __init__(self, rng: np.random.Generator, sigma: np.ndarray, tau: float) -> None:
        self._rng, self._sigma, self._tau = rng, sigma, tau
        self.value = sigma * rng.standard_normal(3)

    def step(self, dt: float) -> np.ndarray:
        a = math.exp(-dt / self._tau)
        w = self._rng.standard_normal(3)
        self.value = a * self.value + math.sqrt(1.0 - a * a) * self._sigma * w
        return self.value


class SensorModel:
    """Noisy, biased measurements of the true state, from one seeded generator.

    Parameters
    ----------
    noise : SensorNoise
        Standard deviations of the errors.
    seed : int
        Seed of the generator: the same seed, the same biases and noise sequence.
    field : EarthField
        The geomagnetic field where the vehicle flies.
    gps : GpsReport
        The receiver's reported fix and accuracy and its error correlation times.
    """

    def __init__(self, noise: SensorNoise | None = None, seed: int = 0,
                 field: EarthField = HOME_FIELD, gps: GpsReport | None = None) -> None:
        self.noise = noise or SensorNoise()
        self.gps_report = gps or GpsReport()
        self.field_ned = field.ned()
        self._rng = np.random.default_rng(seed)
        n = self.noise
        self.accel_bias = n.accel_bias * self._rng.standard_normal(3)
        self.gyro_bias = n.gyro_bias * self._rng.standard_normal(3)
        g = self.gps_report
        self._gps_pos = _GaussMarkov(self._rng, n.gps_position * np.array([1.0, 1.0, 1.5]),
                                     g.position_tau)
        self._gps_vel = _GaussMarkov(self._rng, n.gps_velocity * np.array([1.0, 1.0, 1.2]),
                                     g.velocity_tau)
        self._sigmas = np.array([n.accel] * 3 + [n.gyro] * 3 + [n.mag] * 3 + [n.baro])

    def imu(self, specific_force: Sequence[float], rates: Sequence[float], quat: Sequence[float],
            altitude_m: float) -> ImuSample:
        """The accelerometer, gyro, magnetometer and barometer of one sample.

        Parameters
        ----------
        specific_force : sequence of 3 float
            True specific force, m/s², body FRD (about [0, 0, -g] at rest).
        rates : sequence of 3 float
            True body rates, rad/s, FRD.
        quat : sequence of 4 float
            Attitude (w, x, y, z), body FRD to NED.
        altitude_m : float
            True altitude, m AMSL.

        Returns
        -------
        ImuSample
            The measurements.
        """
        e = self._sigmas * self._rng.standard_normal(10)
        accel = np.asarray(specific_force, float) + self.accel_bias + e[0:3]
        gyro = np.asarray(rates, float) + self.gyro_bias + e[3:6]
        mag = _body(quat, self.field_ned) + e[6:9]
        p = isa_pressure_hpa(altitude_m) + e[9] * 0.01  # Pa -> hPa
        return ImuSample(tuple(accel.tolist()), tuple(gyro.tolist()), tuple(mag.tolist()), p,
                         isa_altitude_m(p))

    def gps(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The GPS errors of the next fix, ``dt`` seconds after the last.

        Parameters
        ----------
        dt : float
            Time since the previous fix, s.

        Returns
        -------
        position_error : ndarray (3,)
            m, NED, to add to the true position.
        velocity_error : ndarray (3,)
            m/s, NED, to add to the true velocity.
        """
        return self._gps_pos.step(dt).copy(), self._gps_vel.step(dt).copy()

"""The emulator's configuration: frozen dataclasses in SI units (or unit-suffixed names).

The bench maps a scenario file to an :class:`ImuConfig`; the emulator itself reads no files
(except its command line, which loads the JSON written by :meth:`ImuConfig.to_dict`).

Every sub-block defaults to "off", so ``ImuConfig(latitude_rad=...)`` is an ideal IMU at rest:
Earth rate and gravity, quantised, nothing else. Per-axis values are (x, y, z) in the body
frame RFU; a scalar given for a per-axis field means the same value on every axis.

Construction validates: a bad value raises :class:`ConfigError` (a ``ValueError``) whose message
names the field and the value, e.g. ``"rate_hz must be in 50..1000, got 5"``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from emulator import earth

COUNTER_BITS = 32
"""Width of the rolling gyro and accelerometer counters on the wire."""
WRAP_LIMIT_COUNTS = 2 ** (COUNTER_BITS - 1)
"""A per-sample increment must stay below half the counter range, or a receiver differencing
two consecutive rolling counts cannot tell +d from d - 2**32."""
NOISE_SIGMA_BOUND = 6.0
"""Noise terms enter the wrap check at this many sigma (probability 2e-9 per draw)."""
RATE_HZ_RANGE = (50.0, 1000.0)
SWAY_MAX_FRACTION_OF_RATE = 1.0 / 8.0
"""Sway is integrated with 4-point Gauss-Legendre quadrature per sample interval; with
``f_sway <= rate/8`` the relative quadrature error is below 1e-10 (see emulator.motion)."""
TEMPERATURE_RANGE_DEGC = (-50.0, 150.0)
"""Within the GyroTemp/AccelTemp range of the wire contract (-50..154.75 degC)."""

WARMUP_FORMS = ("decay", "rise")
DITHER_OUTPUTS = ("stripped", "raw")

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]


class ConfigError(ValueError):
    """An emulator setting is out of range or inconsistent; the message names it and its value."""


# ----------------------------------------------------------------------------- coercion helpers


def _num(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return v


def _vec(name: str, value: Any, n: int) -> tuple[float, ...]:
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        return (_num(name, value),) * n
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f"{name} must be a number or a list of {n} numbers, got {value!r}")
    return tuple(_num(f"{name}[{i}]", v) for i, v in enumerate(value))


def _set(obj: Any, attr: str, value: Any) -> None:
    object.__setattr__(obj, attr, value)


def _check_range(name: str, values: tuple[float, ...] | float, lo: float | None, hi: float | None,
                 *, lo_open: bool = False, hi_open: bool = False, text: str | None = None) -> None:
    vals = values if isinstance(values, tuple) else (values,)
    for i, v in enumerate(vals):
        bad = (lo is not None and (v <= lo if lo_open else v < lo)) or (
            hi is not None and (v >= hi if hi_open else v > hi))
        if bad:
            label = f"{name}[{i}]" if isinstance(values, tuple) else name
            if text is None:
                if lo is not None and hi is not None:
                    rng = f"in {lo:g}..{hi:g}"
                elif lo is not None:
                    rng = f"{'>' if lo_open else '>='} {lo:g}"
                else:
                    rng = f"{'<' if hi_open else '<='} {hi:g}"
                raise ConfigError(f"{label} must be {rng}, got {v!r}")
            raise ConfigError(f"{label} must be {text}, got {v!r}")


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


# ----------------------------------------------------------------------------- sensor errors

_SCALE_FACTOR_LIMIT_PPM = 1e5  # 10 %: beyond that a linear scale-factor model is meaningless
_MISALIGNMENT_LIMIT_RAD = 0.01  # 34 arcmin: the model is the small-angle one


def _check_common(prefix: str, obj: Any, bias: str, warmup: str, white: str, gm_sigma: str) -> None:
    for attr in (bias, warmup):
        _set(obj, attr, _vec(f"{prefix}.{attr}", getattr(obj, attr), 3))
    for attr in (white, gm_sigma):
        v = _vec(f"{prefix}.{attr}", getattr(obj, attr), 3)
        _check_range(f"{prefix}.{attr}", v, 0.0, None)
        _set(obj, attr, v)
    tau = _vec(f"{prefix}.gm_tau_s", obj.gm_tau_s, 3)
    _check_range(f"{prefix}.gm_tau_s", tau, 0.0, None, lo_open=True)
    _set(obj, "gm_tau_s", tau)
    if obj.warmup_tau_s is not None:
        t = _num(f"{prefix}.warmup_tau_s", obj.warmup_tau_s)
        _check_range(f"{prefix}.warmup_tau_s", t, 0.0, None, lo_open=True)
        _set(obj, "warmup_tau_s", t)
    _choice(f"{prefix}.warmup_form", obj.warmup_form, WARMUP_FORMS)
    sf = _vec(f"{prefix}.scale_factor_ppm", obj.scale_factor_ppm, 3)
    _check_range(f"{prefix}.scale_factor_ppm", sf, -_SCALE_FACTOR_LIMIT_PPM, _SCALE_FACTOR_LIMIT_PPM)
    _set(obj, "scale_factor_ppm", sf)
    mis = _vec(f"{prefix}.misalignment_rad", obj.misalignment_rad, 6)
    _check_range(f"{prefix}.misalignment_rad", mis, -_MISALIGNMENT_LIMIT_RAD, _MISALIGNMENT_LIMIT_RAD)
    _set(obj, "misalignment_rad", mis)


def misalignment_matrix(misalignment_rad: Vec6):
    """The off-diagonal matrix ``M`` of ``(m_xy, m_xz, m_yx, m_yz, m_zx, m_zy)``.

    ``M[i, j] = m_ij``: axis i senses ``m_ij`` of the input along axis j. Returns a nested list
    (no numpy here, the config module stays import-light).
    """
    m_xy, m_xz, m_yx, m_yz, m_zx, m_zy = misalignment_rad
    return [[0.0, m_xy, m_xz], [m_yx, 0.0, m_yz], [m_zx, m_zy, 0.0]]


@dataclass(frozen=True)
class GyroErrors:
    """Ring-laser-gyro errors per body axis (x, y, z). All off by default.

    The sensed angle increment over a sample interval is
    ``(I + diag(scale_factor_ppm * 1e-6) + M) @ integral(omega_ib_b) + integral(bias + warm-up
    + Gauss-Markov) + ARW noise`` (+ dither when output raw), see :mod:`emulator.generator`.

    - ``bias_rad_per_s``: constant (turn-on) bias.
    - ``warmup_rad_per_s``: warm-up magnitude ``b_v`` of the paper's eq (3);
      ``warmup_form`` ``"decay"``: ``b_v exp(-t/tau)``; ``"rise"``: ``b_v (1 - exp(-t/tau))``;
      t from power-on; ``warmup_tau_s`` the time constant (required when a magnitude is set and
      the temperature model is off; with the temperature model on it is the gyro block's
      heating time constant and must be left unset or equal).
    - ``arw_rad_per_sqrt_s``: angle random walk N (white rate noise): the angle increment over dt
      has standard deviation ``N sqrt(dt)``. 1 deg/sqrt(h) = ``units.DEG_PER_SQRT_H``.
    - ``gm_sigma_rad_per_s``, ``gm_tau_s``: bias instability, first-order Gauss-Markov,
      stationary (initial draw from N(0, sigma^2)), exactly discretised.
    - ``scale_factor_ppm``; ``misalignment_rad`` = ``(m_xy, m_xz, m_yx, m_yz, m_zx, m_zy)``,
      see :func:`misalignment_matrix`.
    """

    bias_rad_per_s: Vec3 = (0.0, 0.0, 0.0)
    warmup_rad_per_s: Vec3 = (0.0, 0.0, 0.0)
    warmup_tau_s: float | None = None
    warmup_form: str = "decay"
    arw_rad_per_sqrt_s: Vec3 = (0.0, 0.0, 0.0)
    gm_sigma_rad_per_s: Vec3 = (0.0, 0.0, 0.0)
    gm_tau_s: Vec3 = (3600.0, 3600.0, 3600.0)
    scale_factor_ppm: Vec3 = (0.0, 0.0, 0.0)
    misalignment_rad: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_common("gyro", self, "bias_rad_per_s", "warmup_rad_per_s", "arw_rad_per_sqrt_s",
                      "gm_sigma_rad_per_s")

    @property
    def warmup_magnitude(self) -> Vec3:
        return self.warmup_rad_per_s


@dataclass(frozen=True)
class AccelErrors:
    """Accelerometer errors per body axis (x, y, z). All off by default.

    Same structure as :class:`GyroErrors` on the velocity increment:
    ``bias_mps2``, ``warmup_mps2`` (eq (3) magnitude), ``warmup_tau_s``, ``warmup_form``,
    ``vrw_mps2_per_sqrt_hz`` (velocity random walk: the velocity increment over dt has standard
    deviation ``VRW sqrt(dt)``; 1 ug/sqrt(Hz) = ``units.UG_PER_SQRT_HZ``), ``gm_sigma_mps2``,
    ``gm_tau_s``, ``scale_factor_ppm``, ``misalignment_rad``.
    """

    bias_mps2: Vec3 = (0.0, 0.0, 0.0)
    warmup_mps2: Vec3 = (0.0, 0.0, 0.0)
    warmup_tau_s: float | None = None
    warmup_form: str = "decay"
    vrw_mps2_per_sqrt_hz: Vec3 = (0.0, 0.0, 0.0)
    gm_sigma_mps2: Vec3 = (0.0, 0.0, 0.0)
    gm_tau_s: Vec3 = (3600.0, 3600.0, 3600.0)
    scale_factor_ppm: Vec3 = (0.0, 0.0, 0.0)
    misalignment_rad: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_common("accel", self, "bias_mps2", "warmup_mps2", "vrw_mps2_per_sqrt_hz", "gm_sigma_mps2")

    @property
    def warmup_magnitude(self) -> Vec3:
        return self.warmup_mps2


@dataclass(frozen=True)
class TemperatureModel:
    """First-order heating of the gyro and accelerometer blocks after power-on (off by default).

    ``T(t) = T_stable - (T_stable - T_ambient) exp(-t / tau)`` per block. The status message
    reports both temperatures; its WarmingUp bit is set while either block is more than
    ``warming_threshold_degC`` away from its stabilised temperature.

    Tie to the warm-up bias (when ``enabled``): the warm-up bias of a sensor is proportional to
    its block's temperature state, with the block's heating time constant:
    ``decay``: ``b_v (T_stable - T(t)) / (T_stable - T_ambient) = b_v exp(-t/tau_block)`` (the
    residual bias of a not-yet-stable block); ``rise``: ``b_v (T(t) - T_ambient) / (T_stable -
    T_ambient) = b_v (1 - exp(-t/tau_block))``. Both are exactly the paper's eq (3) with
    ``tau = tau_block``, so ``GyroErrors.warmup_tau_s`` / ``AccelErrors.warmup_tau_s`` must be
    left unset (or equal the block's). When disabled, the blocks are reported at their
    stabilised temperatures from power-on, WarmingUp is never set, and each warm-up runs on its
    own ``warmup_tau_s``.
    """

    enabled: bool = False
    ambient_degC: float = 20.0
    gyro_stable_degC: float = 45.0
    accel_stable_degC: float = 45.0
    gyro_tau_s: float = 600.0
    accel_tau_s: float = 600.0
    warming_threshold_degC: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"temperature.enabled must be true or false, got {self.enabled!r}")
        lo, hi = TEMPERATURE_RANGE_DEGC
        for attr in ("ambient_degC", "gyro_stable_degC", "accel_stable_degC"):
            v = _num(f"temperature.{attr}", getattr(self, attr))
            _check_range(f"temperature.{attr}", v, lo, hi)
            _set(self, attr, v)
        for attr in ("gyro_tau_s", "accel_tau_s", "warming_threshold_degC"):
            v = _num(f"temperature.{attr}", getattr(self, attr))
            _check_range(f"temperature.{attr}", v, 0.0, None, lo_open=True)
            _set(self, attr, v)


@dataclass(frozen=True)
class Disturbance:
    """Base motion from wind or a running engine (off by default: all amplitudes zero).

    - Angular sway: the truth Euler angles oscillate about their nominal values,
      ``roll(t) = roll0 + A_r sin(2 pi f_r t)`` and likewise pitch and heading;
      ``sway_rph_amplitude_rad`` and ``sway_rph_frequency_hz`` are (roll, pitch, heading).
      Frequencies at most rate/8 (quadrature accuracy, see emulator.motion).
    - Linear vibration along the body axes: specific force
      ``f_vib_b,i(t) = V_i sin(2 pi f_i t)``; ``vibration_amplitude_mps2`` and
      ``vibration_frequency_hz`` are (x, y, z). Integrated analytically; any frequency.
    """

    sway_rph_amplitude_rad: Vec3 = (0.0, 0.0, 0.0)
    sway_rph_frequency_hz: Vec3 = (0.5, 0.5, 0.5)
    vibration_amplitude_mps2: Vec3 = (0.0, 0.0, 0.0)
    vibration_frequency_hz: Vec3 = (30.0, 30.0, 30.0)

    def __post_init__(self) -> None:
        for attr in ("sway_rph_amplitude_rad", "vibration_amplitude_mps2"):
            v = _vec(f"disturbance.{attr}", getattr(self, attr), 3)
            _check_range(f"disturbance.{attr}", v, 0.0, None)
            _set(self, attr, v)
        _check_range("disturbance.sway_rph_amplitude_rad", self.sway_rph_amplitude_rad, None, 0.1,
                     text="in 0..0.1 (small sway)")
        for attr in ("sway_rph_frequency_hz", "vibration_frequency_hz"):
            v = _vec(f"disturbance.{attr}", getattr(self, attr), 3)
            _check_range(f"disturbance.{attr}", v, 0.0, None, lo_open=True)
            _set(self, attr, v)

    @property
    def has_sway(self) -> bool:
        return any(a > 0.0 for a in self.sway_rph_amplitude_rad)

    @property
    def has_vibration(self) -> bool:
        return any(a > 0.0 for a in self.vibration_amplitude_mps2)


@dataclass(frozen=True)
class Dither:
    """Mechanical RLG dither per gyro axis (off by default: zero amplitude).

    The dither angle is ``A sin(phi(t))``; the instantaneous frequency is redrawn every sample
    interval uniformly in ``f0 (1 +- randomisation)`` and the phase integrates it exactly; the
    initial phase is uniform. ``output`` ``"stripped"`` (default) removes the dither from the
    counts exactly (ideal stripping, the status bit DitherRaw is 0); ``"raw"`` puts the dither
    angle into the counts (DitherRaw 1) so a DUT that must strip it can be tested.
    """

    amplitude_rad: Vec3 = (0.0, 0.0, 0.0)
    frequency_hz: Vec3 = (410.0, 430.0, 450.0)
    randomisation: float = 0.05
    output: str = "stripped"

    def __post_init__(self) -> None:
        a = _vec("dither.amplitude_rad", self.amplitude_rad, 3)
        _check_range("dither.amplitude_rad", a, 0.0, 0.01)  # 0.01 rad = 2063 arcsec, 5x a real one
        _set(self, "amplitude_rad", a)
        f = _vec("dither.frequency_hz", self.frequency_hz, 3)
        _check_range("dither.frequency_hz", f, 0.0, None, lo_open=True)
        _set(self, "frequency_hz", f)
        r = _num("dither.randomisation", self.randomisation)
        _check_range("dither.randomisation", r, 0.0, 0.5)
        _set(self, "randomisation", r)
        _choice("dither.output", self.output, DITHER_OUTPUTS)

    @property
    def enabled(self) -> bool:
        return any(a > 0.0 for a in self.amplitude_rad)

    @property
    def raw(self) -> bool:
        """True when dither is on and left in the counts."""
        return self.enabled and self.output == "raw"


# ----------------------------------------------------------------------------- the IMU

_NESTED = {"gyro": GyroErrors, "accel": AccelErrors, "temperature": TemperatureModel,
           "disturbance": Disturbance, "dither": Dither}


@dataclass(frozen=True)
class ImuConfig:
    """A strapdown RLG IMU standing still: where, how it is turned, how it samples, its errors.

    - ``latitude_rad`` (geodetic, -pi/2..pi/2), ``height_m`` (ellipsoidal, -1000..20000).
    - Truth attitude ``roll_rad`` (-pi..pi), ``pitch_rad`` (|pitch| < pi/2), ``heading_rad``
      (-2 pi..2 pi; recorded wrapped to [0, 2 pi)); conventions of physics brief section 2.
    - ``rate_hz``: output rate (50..1000); sample k covers ``[(k-1)/rate, k/rate]``.
    - ``gyro_weight_rad``: angle per gyro count; ``accel_weight_mps``: velocity per
      accelerometer count.
    - ``gyro``, ``accel``, ``temperature``, ``disturbance``, ``dither``: nested blocks, all off
      by default.
    """

    latitude_rad: float
    height_m: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    heading_rad: float = 0.0
    rate_hz: float = 400.0
    gyro_weight_rad: float = 4.84813681109536e-06  # 1 arcsec per count
    accel_weight_mps: float = 9.80665e-04  # 1e-4 g s per count
    gyro: GyroErrors = field(default_factory=GyroErrors)
    accel: AccelErrors = field(default_factory=AccelErrors)
    temperature: TemperatureModel = field(default_factory=TemperatureModel)
    disturbance: Disturbance = field(default_factory=Disturbance)
    dither: Dither = field(default_factory=Dither)

    def __post_init__(self) -> None:
        for attr in ("latitude_rad", "height_m", "roll_rad", "pitch_rad", "heading_rad", "rate_hz",
                     "gyro_weight_rad", "accel_weight_mps"):
            _set(self, attr, _num(attr, getattr(self, attr)))
        for attr, cls in _NESTED.items():
            if not isinstance(getattr(self, attr), cls):
                raise ConfigError(f"{attr} must be a {cls.__name__}, got {getattr(self, attr)!r}")
        self.validate()

    # -- validation ---------------------------------------------------------------------------

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def gyro_warmup_tau_s(self) -> float | None:
        """The time constant the gyro warm-up actually follows (block tau if temperature is on)."""
        return self.temperature.gyro_tau_s if self.temperature.enabled else self.gyro.warmup_tau_s

    def accel_warmup_tau_s(self) -> float | None:
        return self.temperature.accel_tau_s if self.temperature.enabled else self.accel.warmup_tau_s

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a bad or inconsistent value (called on construction)."""
        _check_range("latitude_rad", self.latitude_rad, -math.pi / 2, math.pi / 2)
        _check_range("height_m", self.height_m, -1000.0, 20000.0)
        _check_range("roll_rad", self.roll_rad, -math.pi, math.pi)
        _check_range("pitch_rad", self.pitch_rad, -math.pi / 2, math.pi / 2, lo_open=True, hi_open=True)
        _check_range("heading_rad", self.heading_rad, -2 * math.pi, 2 * math.pi)
        _check_range("rate_hz", self.rate_hz, *RATE_HZ_RANGE)
        _check_range("gyro_weight_rad", self.gyro_weight_rad, 0.0, None, lo_open=True)
        _check_range("accel_weight_mps", self.accel_weight_mps, 0.0, None, lo_open=True)

        sway_pitch = self.disturbance.sway_rph_amplitude_rad[1]
        if abs(self.pitch_rad) + sway_pitch >= math.pi / 2:
            raise ConfigError(
                f"disturbance.sway_rph_amplitude_rad[1] = {sway_pitch!r} with pitch_rad = {self.pitch_rad!r} "
                f"reaches |pitch| = pi/2, where roll and heading are undefined")
        for i, (a, f) in enumerate(zip(self.disturbance.sway_rph_amplitude_rad,
                                       self.disturbance.sway_rph_frequency_hz)):
            if a > 0.0 and f > self.rate_hz * SWAY_MAX_FRACTION_OF_RATE:
                raise ConfigError(
                    f"disturbance.sway_rph_frequency_hz[{i}] must be <= rate_hz/8 = "
                    f"{self.rate_hz * SWAY_MAX_FRACTION_OF_RATE:g}, got {f!r}")

        for name, errs, block_tau in (("gyro", self.gyro, "temperature.gyro_tau_s"),
                                      ("accel", self.accel, "temperature.accel_tau_s")):
            has_warmup = any(v != 0.0 for v in errs.warmup_magnitude)
            if self.temperature.enabled:
                tau_block = getattr(self.temperature, block_tau.split(".")[1])
                if errs.warmup_tau_s is not None and errs.warmup_tau_s != tau_block:
                    raise ConfigError(
                        f"{name}.warmup_tau_s = {errs.warmup_tau_s!r} conflicts with {block_tau} = "
                        f"{tau_block!r}: with the temperature model on, the warm-up follows the block "
                        f"temperature; leave {name}.warmup_tau_s unset")
            elif has_warmup and errs.warmup_tau_s is None:
                raise ConfigError(
                    f"{name}.warmup_tau_s must be set (> 0) when {name} warm-up magnitudes are non-zero, "
                    f"got None")
        self._check_wrap()

    def max_increment_counts(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Largest plausible per-sample count increment per axis, (gyro xyz, accel xyz).

        Per body axis i: the true rate ``|(C_b_n.T omega_ie_n)_i| + Omega sum(A_sway) +
        sum(2 pi f A_sway)`` (a rotation by at most ``sum(A_sway)`` moves a vector by at most that
        fraction of its length; the sway rate is bounded by the sum of the Euler rates) and the
        true specific force ``|(C_b_n.T g_n)_i| + g sum(A_sway) + sum(V_vib)``, passed through
        ``|I + S + M|`` row by row; plus ``|bias| + |warm-up| + 6 sigma_GM``, all times dt; plus
        white noise ``6 N sqrt(dt)``; plus raw dither ``min(2 A, 2 pi f (1 + r) A dt)``.
        """
        from emulator.rotation import dcm_from_euler

        dt = self.dt_s
        dist = self.disturbance
        C = dcm_from_euler(self.roll_rad, self.pitch_rad, self.heading_rad)
        sway_angle = sum(dist.sway_rph_amplitude_rad)
        sway_rate = sum(2 * math.pi * f * a for a, f in zip(dist.sway_rph_amplitude_rad, dist.sway_rph_frequency_hz))
        g = earth.gravity_mps2(self.latitude_rad, self.height_m)
        w_b = C.T @ earth.omega_ie_n(self.latitude_rad)
        f_b = C.T @ earth.gravity_n(self.latitude_rad, self.height_m)
        true_gyro = [abs(float(w_b[i])) + earth.OMEGA_IE * sway_angle + sway_rate for i in range(3)]
        true_accel = [abs(float(f_b[i])) + g * sway_angle + sum(dist.vibration_amplitude_mps2) for i in range(3)]
        k = NOISE_SIGMA_BOUND
        out = []
        for errs, true_max, white, gm, bias, weight in (
            (self.gyro, true_gyro, self.gyro.arw_rad_per_sqrt_s, self.gyro.gm_sigma_rad_per_s,
             self.gyro.bias_rad_per_s, self.gyro_weight_rad),
            (self.accel, true_accel, self.accel.vrw_mps2_per_sqrt_hz, self.accel.gm_sigma_mps2,
             self.accel.bias_mps2, self.accel_weight_mps),
        ):
            mis = misalignment_matrix(errs.misalignment_rad)
            axes = []
            for i in range(3):
                gain_row = [(1.0 + errs.scale_factor_ppm[i] * 1e-6 if j == i else mis[i][j]) for j in range(3)]
                rate = sum(abs(gain_row[j]) * true_max[j] for j in range(3))
                rate += abs(bias[i]) + abs(errs.warmup_magnitude[i]) + k * gm[i]
                inc = rate * dt + k * white[i] * math.sqrt(dt)
                if errs is self.gyro and self.dither.raw:
                    a, f = self.dither.amplitude_rad[i], self.dither.frequency_hz[i]
                    inc += min(2 * a, 2 * math.pi * f * (1 + self.dither.randomisation) * a * dt)
                axes.append(inc / weight)
            out.append(tuple(axes))
        return out[0], out[1]

    def _check_wrap(self) -> None:
        gyro, accel = self.max_increment_counts()
        for sensor, weight_name, incs in (("gyro", "gyro_weight_rad", gyro), ("accel", "accel_weight_mps", accel)):
            i = max(range(3), key=lambda j: incs[j])
            if incs[i] >= WRAP_LIMIT_COUNTS:
                raise ConfigError(
                    f"{weight_name} = {getattr(self, weight_name)!r} with rate_hz = {self.rate_hz!r} allows "
                    f"{incs[i]:.4g} {sensor} counts per sample on axis {'xyz'[i]}; a {COUNTER_BITS}-bit rolling "
                    f"counter wraps ambiguously at 2**{COUNTER_BITS - 1} = {WRAP_LIMIT_COUNTS}: raise the weight "
                    f"or the rate")

    # -- serialisation ------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples as lists) that :meth:`from_dict` turns back into this config."""
        def conv(v: Any) -> Any:
            if isinstance(v, tuple):
                return [conv(x) for x in v]
            return v
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                out[f.name] = {g.name: conv(getattr(v, g.name)) for g in dataclasses.fields(v)}
            else:
                out[f.name] = conv(v)
        return out

    @classmethod
    def from_dict(cls, data: Any) -> "ImuConfig":
        """Build and validate from a dict of the :meth:`to_dict` shape; unknown keys are errors."""
        if not isinstance(data, dict):
            raise ConfigError(f"an emulator config must be a mapping, got {type(data).__name__}")
        top = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - top)
        if unknown:
            raise ConfigError(f"unknown emulator setting {unknown[0]!r} (known: {', '.join(sorted(top))})")
        if "latitude_rad" not in data:
            raise ConfigError("latitude_rad must be given")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key in _NESTED:
                sub = _NESTED[key]
                if not isinstance(value, dict):
                    raise ConfigError(f"{key} must be a mapping, got {value!r}")
                names = {f.name for f in dataclasses.fields(sub)}
                bad = sorted(set(value) - names)
                if bad:
                    raise ConfigError(f"unknown emulator setting {key}.{bad[0]!r} (known: {', '.join(sorted(names))})")
                kwargs[key] = sub(**value)
            else:
                kwargs[key] = value
        return cls(**kwargs)


def validate(config: ImuConfig) -> ImuConfig:
    """Re-check a config (construction already does); returns it, or raises :class:`ConfigError`."""
    if not isinstance(config, ImuConfig):
        raise ConfigError(f"expected an ImuConfig, got {type(config).__name__}")
    config.validate()
    return config

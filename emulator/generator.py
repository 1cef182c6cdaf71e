"""The IMU sample generator: truth -> sensor errors -> quantised rolling counts, in chunks.

Time: t = 0 at power-on. Sample k (k = 1, 2, ...) covers ``[(k-1) dt, k dt]``; its rolling counts
are the accumulated, quantised counts at ``t = k dt``. Per sample interval and per body axis:

``dtheta = (I + S_g + M_g) @ integral(omega_ib_b) + integral(b_g + w_g(t) + x_g(t)) + N sqrt(dt) z``
(``+ A (sin phi[k] - sin phi[k-1])`` when the dither is output raw), and

``dv = (I + S_a + M_a) @ integral(f_ib_b) + integral(b_a + w_a(t) + x_a(t)) + VRW sqrt(dt) z``,

with b the constant bias, w the eq (3) warm-up (integrated analytically), x the Gauss-Markov
bias instability (integrated exactly), S and M scale factor and misalignment. The integrals of
the truth are exact (see :mod:`emulator.motion`). The quantiser
(:class:`~emulator.sensor.RollingQuantiser`) carries its remainder.

Randomness: the ``numpy.random.Generator`` passed in seeds five independent child streams (gyro
white noise, gyro Gauss-Markov, accelerometer white noise, accelerometer Gauss-Markov, dither),
each consumed in sample order, so the counts do not depend on how the run is chunked and the
same seed gives the same counts (and the same bytes on the bus).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emulator import units
from emulator.config import ImuConfig, misalignment_matrix
from emulator.motion import BaseMotion
from emulator.sensor import MAX_CHUNK, GaussMarkov, RollingQuantiser, block_temperature, warmup_integral

_N_STREAMS = 5
GEN_BLOCK = 8192
"""Samples generated at a time inside :meth:`ImuGenerator.next_chunk` (a cache-sized piece)."""


@dataclass(frozen=True)
class ImuChunk:
    """Consecutive IMU samples. Arrays are (n,) or (n, 3); counts are accumulated, unwrapped int64.

    - ``k``: sample indices (int64, from 1); ``t_s``: ``k dt``, s since power-on.
    - ``gyro_counts``, ``accel_counts``: rolling counts at ``t_s`` (wire value: mod 2**32).
    - ``truth_roll_rad``, ``truth_pitch_rad``, ``truth_heading_rad``: truth attitude at ``t_s``
      (heading in [0, 2 pi)).
    - ``gyro_temp_degC``, ``accel_temp_degC``, ``warming_up``: status per sample.
    - ``dither_raw``: the counts contain dither (constant for a run).
    """

    k: np.ndarray
    t_s: np.ndarray
    gyro_counts: np.ndarray
    accel_counts: np.ndarray
    truth_roll_rad: np.ndarray
    truth_pitch_rad: np.ndarray
    truth_heading_rad: np.ndarray
    gyro_temp_degC: np.ndarray
    accel_temp_degC: np.ndarray
    warming_up: np.ndarray
    dither_raw: bool = False

    def __len__(self) -> int:
        return int(self.k.shape[0])

    @staticmethod
    def concatenate(chunks: "list[ImuChunk]") -> "ImuChunk":
        """One chunk from consecutive chunks (for tests and short runs)."""
        if not chunks:
            raise ValueError("ImuChunk.concatenate needs at least one chunk")
        names = ("k", "t_s", "gyro_counts", "accel_counts", "truth_roll_rad", "truth_pitch_rad",
                 "truth_heading_rad", "gyro_temp_degC", "accel_temp_degC", "warming_up")
        return ImuChunk(**{n: np.concatenate([getattr(c, n) for c in chunks]) for n in names},
                        dither_raw=chunks[0].dither_raw)


class _Sensor:
    """The error model of one triad (gyro or accelerometer), carrying its state."""

    def __init__(self, *, gain: np.ndarray, bias: np.ndarray, warmup: np.ndarray, warmup_tau_s: float | None,
                 warmup_form: str, white: np.ndarray, gm: GaussMarkov, white_rng: np.random.Generator,
                 weight: float, dt: float, name: str, warmup_lag_s: float = 0.0) -> None:
        self.gain = gain
        self.warmup_lag_s = warmup_lag_s
        self.identity_gain = bool(np.array_equal(gain, np.eye(3)))
        self.bias_dt = bias * dt
        self.warmup = warmup
        self.has_warmup = bool(np.any(warmup != 0.0))
        self.warmup_tau_s = warmup_tau_s
        self.warmup_form = warmup_form
        self.white_step = white * math.sqrt(dt)
        self.has_white = bool(np.any(white > 0.0))
        self.gm = gm
        self.white_rng = white_rng
        self.quantiser = RollingQuantiser(weight)
        self.dt = dt
        self.name = name

    def increments(self, true_inc: np.ndarray, t0: np.ndarray, stationary: bool) -> np.ndarray:
        n = t0.shape[0]
        if stationary:
            row = self.gain @ true_inc[0] + self.bias_dt if n else np.zeros(3)
            inc = np.empty((n, 3))
            inc[:] = row
        else:
            if self.identity_gain:
                inc = np.array(true_inc, dtype=float)
            else:
                # elementwise, not matmul: BLAS may round a row differently depending on where it
                # sits in the matrix, and the counts must not depend on the chunking
                G = self.gain
                inc = true_inc[:, 0:1] * G[:, 0] + true_inc[:, 1:2] * G[:, 1] + true_inc[:, 2:3] * G[:, 2]
            inc += self.bias_dt
        if self.has_warmup:
            inc += warmup_integral(self.warmup, self.warmup_tau_s, self.warmup_form, t0, self.dt, self.warmup_lag_s)
        if self.gm.enabled:
            inc += self.gm.integrals(n)[0]
        else:
            self.gm.integrals(n)
        if self.has_white:
            inc += self.white_step * self.white_rng.standard_normal((n, 3))
        return inc


class ImuGenerator:
    """Generates the IMU's samples chunk by chunk, in constant memory, from power-on.

    ``ImuGenerator(config, rng).next_chunk(n)`` returns the next n samples as an
    :class:`ImuChunk`; all state (quantiser remainders, Gauss-Markov states, dither phase, the
    random streams) carries over, so chunking never changes a count.
    """

    def __init__(self, config: ImuConfig, rng: np.random.Generator) -> None:
        if not isinstance(config, ImuConfig):
            raise TypeError(f"config must be an ImuConfig, got {type(config).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.dt = config.dt_s
        self.motion = BaseMotion(config)
        seeds = np.random.SeedSequence(rng.integers(0, 2**63, size=4, dtype=np.uint64).tolist())
        streams = [np.random.Generator(np.random.PCG64(s)) for s in seeds.spawn(_N_STREAMS)]
        g, a = config.gyro, config.accel
        self.gyro = _Sensor(
            gain=np.eye(3) + np.diag(np.array(g.scale_factor_ppm) * units.PPM) + np.array(misalignment_matrix(g.misalignment_rad)),
            bias=np.array(g.bias_rad_per_s), warmup=np.array(g.warmup_rad_per_s),
            warmup_tau_s=config.gyro_warmup_tau_s(), warmup_form=g.warmup_form,
            white=np.array(g.arw_rad_per_sqrt_s),
            gm=GaussMarkov(np.array(g.gm_sigma_rad_per_s), np.array(g.gm_tau_s), self.dt, streams[1]),
            white_rng=streams[0], weight=config.gyro_weight_rad, dt=self.dt, name="gyro",
            warmup_lag_s=config.temperature.gyro_bias_lag_s if config.temperature.enabled else 0.0)
        self.accel = _Sensor(
            gain=np.eye(3) + np.diag(np.array(a.scale_factor_ppm) * units.PPM) + np.array(misalignment_matrix(a.misalignment_rad)),
            bias=np.array(a.bias_mps2), warmup=np.array(a.warmup_mps2),
            warmup_tau_s=config.accel_warmup_tau_s(), warmup_form=a.warmup_form,
            white=np.array(a.vrw_mps2_per_sqrt_hz),
            gm=GaussMarkov(np.array(a.gm_sigma_mps2), np.array(a.gm_tau_s), self.dt, streams[3]),
            white_rng=streams[2], weight=config.accel_weight_mps, dt=self.dt, name="accel",
            warmup_lag_s=config.temperature.accel_bias_lag_s if config.temperature.enabled else 0.0)
        d = config.dither
        self.dither_raw = d.raw
        self._dither_rng = streams[4]
        self._dither_amp = np.array(d.amplitude_rad)
        self._dither_f0 = np.array(d.frequency_hz)
        self._dither_r = d.randomisation
        self._dither_phase = self._dither_rng.random(3)  # cycles, uniform initial phase
        temp = config.temperature
        self._temp = temp
        self.next_k = 1
        e0 = self.motion.euler(np.zeros(1))[0]
        self._truth_rest = (float(e0[0]), float(e0[1]), float(np.mod(e0[2], 2 * np.pi)))

    @property
    def samples_generated(self) -> int:
        return self.next_k - 1

    def _dither_increments(self, n: int) -> np.ndarray:
        # f0 (1 + r (2u - 1)) dt, accumulated from the carried phase; the same operations as
        # written, in place (the counts must stay bit-identical for a seed)
        acc = np.empty((n + 1, 3))
        acc[0] = self._dither_phase
        u = acc[1:]
        self._dither_rng.random(out=u)
        u *= 2.0
        u -= 1.0
        u *= self._dither_r
        u += 1.0
        u *= self._dither_f0
        u *= self.dt
        phase = np.cumsum(acc, axis=0, out=acc)
        self._dither_phase = phase[-1].copy()
        phase *= 2.0 * np.pi
        np.sin(phase, out=phase)
        out = np.subtract(phase[1:], phase[:-1])
        out *= self._dither_amp
        return out

    def next_chunk(self, n_samples: int) -> ImuChunk:
        """The next ``n_samples`` samples (0 <= n <= 2**30).

        A large chunk is generated in pieces of :data:`GEN_BLOCK` samples (so its work arrays stay
        in the CPU's cache) and joined: chunking never changes a count, so neither does this."""
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
            raise TypeError(f"n_samples must be an int, got {n_samples!r}")
        n = int(n_samples)
        if not 0 <= n <= MAX_CHUNK:
            raise ValueError(f"n_samples must be in 0..{MAX_CHUNK}, got {n}")
        if n <= GEN_BLOCK:
            return self._next_block(n)
        return ImuChunk.concatenate([self._next_block(min(GEN_BLOCK, n - lo)) for lo in range(0, n, GEN_BLOCK)])

    def _next_block(self, n: int) -> ImuChunk:
        k = np.arange(self.next_k, self.next_k + n, dtype=np.int64)
        self.next_k += n
        dt = self.dt
        t_s = k * dt
        t0 = (k - 1) * dt
        stationary = self.motion.stationary
        dtheta_true, dv_true = self.motion.increments(k)
        dtheta = self.gyro.increments(dtheta_true, t0, stationary)
        if self.dither_raw:
            dtheta += self._dither_increments(n)
        dv = self.accel.increments(dv_true, t0, stationary)
        gyro_counts = self.gyro.quantiser.step(dtheta, "gyro increment")
        accel_counts = self.accel.quantiser.step(dv, "accelerometer increment")

        if self.motion.has_sway:
            e = self.motion.euler(t_s)
            roll, pitch, heading = e[:, 0], e[:, 1], np.mod(e[:, 2], 2 * np.pi)
        else:
            roll, pitch, heading = (np.full(n, v) for v in self._truth_rest)
        temp = self._temp
        if temp.enabled:
            gyro_temp = block_temperature(t_s, temp.ambient_degC, temp.gyro_stable_degC, temp.gyro_tau_s)
            accel_temp = block_temperature(t_s, temp.ambient_degC, temp.accel_stable_degC, temp.accel_tau_s)
            warming = ((np.abs(temp.gyro_stable_degC - gyro_temp) > temp.warming_threshold_degC)
                       | (np.abs(temp.accel_stable_degC - accel_temp) > temp.warming_threshold_degC))
        else:
            gyro_temp = np.full(n, temp.gyro_stable_degC)
            accel_temp = np.full(n, temp.accel_stable_degC)
            warming = np.zeros(n, dtype=bool)
        return ImuChunk(k=k, t_s=t_s, gyro_counts=gyro_counts, accel_counts=accel_counts,
                        truth_roll_rad=roll, truth_pitch_rad=pitch, truth_heading_rad=heading,
                        gyro_temp_degC=gyro_temp, accel_temp_degC=accel_temp, warming_up=warming,
                        dither_raw=self.dither_raw)

    def chunks(self, n_samples: int, chunk_size: int):
        """Iterate over the next ``n_samples`` samples in chunks of at most ``chunk_size``."""
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        left = int(n_samples)
        while left > 0:
            m = min(left, chunk_size)
            yield self.next_chunk(m)
            left -= m


def generate(config: ImuConfig, rng: np.random.Generator, n_samples: int) -> ImuChunk:
    """The first ``n_samples`` samples after power-on, in one chunk."""
    return ImuGenerator(config, rng).next_chunk(n_samples)

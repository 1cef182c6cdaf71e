"""An independent count generator for the shim's tests, written from the closed forms only.

A stationary IMU at latitude L with attitude ``C_b_n = Rz(-heading) Rx(pitch) Ry(roll)`` senses
``omega_ib_b = C_b_n.T [0, Omega cos L, Omega sin L]`` and ``f_ib_b = C_b_n.T [0, 0, g]``; the
sensor errors are added in b. The accumulated angle and velocity at ``t = k dt`` are integrated
in closed form (constant terms times t, warm-up terms through their exact integrals), and the
rolling counts are ``floor(accumulated / weight)`` (the quantiser carries its remainder) plus an
offset, modulo 2^32. Nothing here comes from the emulator package or from the shim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

OMEGA = 7.292115e-5
UG = 9.80665e-6
DEG_PER_H = math.pi / 180.0 / 3600.0
ARCSEC = math.pi / 180.0 / 3600.0


def gravity(lat: float) -> float:
    s2 = math.sin(lat) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def c_b_n(roll: float, pitch: float, heading: float) -> np.ndarray:
    return rz(-heading) @ rx(pitch) @ ry(roll)


def wrap_pi(a):
    """Wrap to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


@dataclass
class Scene:
    """Truth, sensor errors in b, the IMU's rate and weights."""

    lat: float
    roll: float = 0.0
    pitch: float = 0.0
    heading: float = 0.0
    rate_hz: float = 100.0
    gyro_weight: float = 1e-9
    accel_weight: float = 1e-7
    accel_bias_b: tuple = (0.0, 0.0, 0.0)  # m/s^2, constant
    gyro_bias_b: tuple = (0.0, 0.0, 0.0)  # rad/s, constant
    warmup_accel_b: tuple = (0.0, 0.0, 0.0)  # m/s^2 amplitude
    warmup_T: float = 300.0
    warmup_form: str = "decay"  # "decay": b_v exp(-t/T); "rise": b_v (1 - exp(-t/T))
    dither_amp: float = 0.0  # rad, each gyro axis
    dither_hz: float = 0.0
    dither_phase: tuple = (0.3, 1.1, 2.0)
    offsets: tuple = (0, 0, 0, 0, 0, 0)  # the contract: counts accumulate from zero at power-on

    @property
    def C(self) -> np.ndarray:
        return c_b_n(self.roll, self.pitch, self.heading)

    @property
    def g(self) -> float:
        return gravity(self.lat)

    def omega_b(self) -> np.ndarray:
        return self.C.T @ np.array([0.0, OMEGA * math.cos(self.lat), OMEGA * math.sin(self.lat)])

    def f_b(self) -> np.ndarray:
        return self.C.T @ np.array([0.0, 0.0, self.g])

    def accumulated(self, k: np.ndarray):
        """(theta (n,3) rad, v (n,3) m/s): exact integrals from power-on to t = k dt."""
        t = (np.asarray(k, dtype=float) / self.rate_hz)[:, None]
        theta = t * (self.omega_b() + np.asarray(self.gyro_bias_b))[None, :]
        v = t * (self.f_b() + np.asarray(self.accel_bias_b))[None, :]
        T = self.warmup_T
        if self.warmup_form == "decay":
            iw = T * (1.0 - np.exp(-t / T))
        else:
            iw = t - T * (1.0 - np.exp(-t / T))
        v = v + iw * np.asarray(self.warmup_accel_b)[None, :]
        if self.dither_amp:
            ph = np.asarray(self.dither_phase)[None, :]
            theta = theta + self.dither_amp * (np.sin(2 * math.pi * self.dither_hz * t + ph) - np.sin(ph))
        return theta, v

    def counts(self, k: np.ndarray) -> np.ndarray:
        """(n, 6) uint32 rolling counts (gyro x, y, z, accel x, y, z) at samples k."""
        theta, v = self.accumulated(k)
        c = np.concatenate([np.floor(theta / self.gyro_weight), np.floor(v / self.accel_weight)], axis=1)
        c = c.astype(np.int64) + np.asarray(self.offsets, dtype=np.int64)[None, :]
        return np.mod(c, 2**32).astype(np.int64)


NAMES = ("GyroCountX", "GyroCountY", "GyroCountZ", "AccelCountX", "AccelCountY", "AccelCountZ")


def sample_signals(k: int, row) -> dict:
    d = {"SampleCounter": k % 65536}
    for n, v in zip(NAMES, row):
        d[n] = int(v)
    return d


def status_signals(t_s: float, *, dither_raw: int = 0, gyro_bit: int = 0, accel_bit: int = 0) -> dict:
    return {"TimeTag": int(round(t_s * 1000)) % 2**24, "GyroTemp": 40.0, "AccelTemp": 40.0, "WarmingUp": 1,
            "GyroBitFail": gyro_bit, "AccelBitFail": accel_bit, "DitherRaw": dither_raw}


@dataclass
class Run:
    """What a lock-step run saw: every published INS record by stream, decoded."""

    states: list = field(default_factory=list)
    attitudes: list = field(default_factory=list)
    diags: list = field(default_factory=list)


def decode_outputs(contract, frames, run: Run) -> None:
    """Decode the shim's INS frames with a fresh checker of our own (bench side)."""
    chk = getattr(run, "_checker", None)
    if chk is None:
        chk = run._checker = contract.checker()
    parts = getattr(run, "_parts", None)
    if parts is None:
        parts = run._parts = {}
    for f in frames:
        r = chk.check(f)
        assert r.usable, r
        key = (r.stream, r.signals["SampleCounter"])
        rec = parts.setdefault(key, {})
        rec.update(r.signals)
        n_msgs = len(contract.streams[r.stream])
        rec.setdefault("_n", 0)
        rec["_n"] += 1
        if rec["_n"] == n_msgs:
            del parts[key]
            rec.pop("_n")
            {"ins_state": run.states, "ins_attitude": run.attitudes, "ins_diag": run.diags}[r.stream].append(rec)


def run_lockstep(shim, contract, scene: Scene, n_samples: int, *, k0: int = 1, status_every: int = 10,
                 status_kw: dict | None = None, mutate=None, run: Run | None = None) -> Run:
    """Feed samples k0 .. k0+n-1 (and a status every ``status_every`` samples) in lock-step.

    ``mutate(k, frames) -> frames`` may drop, corrupt or reorder a sample's frames (fault injection).
    """
    enc = getattr(shim, "_test_encoder", None)
    if enc is None:
        enc = shim._test_encoder = contract.encoder()
    run = run or Run()
    ks = np.arange(k0, k0 + n_samples)
    counts = scene.counts(ks)
    dt = 1.0 / scene.rate_hz
    for k, row in zip(ks.tolist(), counts):
        t = k * dt
        frames = enc.encode_stream("imu_sample", sample_signals(k, row), timestamp=t)
        if status_every and k % status_every == 0:
            frames.append(enc.encode("IMU_STATUS", status_signals(t, **(status_kw or {})), timestamp=t))
        if mutate is not None:
            frames = mutate(k, frames)
        for f in frames:
            shim.on_frame(f, t)
        decode_outputs(contract, shim.tick(t), run)
    return run

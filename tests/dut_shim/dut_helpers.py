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
        if not r.stream.startswith("ins_"):  # a monitor on a shared bus also sees the IMU's frames
            continue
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
    skw = {"dither_raw": 1 if scene.dither_amp else 0}  # the IMU says whether its counts carry dither
    skw.update(status_kw or {})
    for k, row in zip(ks.tolist(), counts):
        t = k * dt
        frames = enc.encode_stream("imu_sample", sample_signals(k, row), timestamp=t)
        if status_every and k % status_every == 0:
            frames.append(enc.encode("IMU_STATUS", status_signals(t, **skw), timestamp=t))
        if mutate is not None:
            frames = mutate(k, frames)
        for f in frames:
            shim.on_frame(f, t)
        decode_outputs(contract, shim.tick(t), run)
    return run


# --------------------------------------------------------------------------------------------
# The oracle: expected alignment errors from the closed forms of the physics brief, section 3
# --------------------------------------------------------------------------------------------

def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def euler(C):
    """(roll, pitch, heading) of C_b_n as the conventions recover them."""
    return (math.atan2(-C[2, 0], C[2, 2]), math.asin(C[2, 1]), math.atan2(C[0, 1], C[1, 1]))


@dataclass
class Timeline:
    """Sample-exact alignment times for a start, coarse and fine duration at a rate."""

    rate_hz: float
    start_s: float
    coarse_s: float
    fine_s: float
    settle_s: float

    @property
    def n_a(self):
        return math.ceil(self.start_s * self.rate_hz - 1e-9)

    @property
    def n_f(self):
        return self.n_a + round(self.coarse_s * self.rate_hz)

    @property
    def n_end(self):
        return self.n_f + round(self.fine_s * self.rate_hz)

    @property
    def t_fine(self):
        return self.n_f / self.rate_hz

    @property
    def t_avg(self):
        return (self.n_f + round(self.settle_s * self.rate_hz)) / self.rate_hz


def bias_n(scene: Scene, t: float) -> np.ndarray:
    """Accelerometer bias resolved in n at time t (constant plus warm-up)."""
    T = scene.warmup_T
    wf = math.exp(-t / T) if scene.warmup_form == "decay" else 1.0 - math.exp(-t / T)
    return scene.C @ (np.asarray(scene.accel_bias_b) + wf * np.asarray(scene.warmup_accel_b))


def expected_phi(scene: Scene, zeta: float, corner_hz: float, t_avg: float, t_end: float) -> np.ndarray:
    """Attitude error vector phi in n (C_est = (I - [phi x]) C_b_n) from the brief's closed forms.

    Level (instantaneous at t_end): phi_E = -b_N/g - (2 zeta/w) eps_E,
    phi_N = b_E/g - (2 zeta/w)(Omega cos L + eps_N), i.e. roll_err ~ -b_E/g + (2 zeta/w) Omega cos L
    and pitch_err ~ +b_N/g for a level body. Heading (averaged over [t_avg, t_end]):
    phi_U = mean{[(db_N/dt)/g - eps_E] / (Omega cos L) + tan L phi_N}; the mean of db_N/dt over
    the window is (b_N(t_end) - b_N(t_avg)) / (t_end - t_avg) exactly.
    """
    L, g = scene.lat, scene.g
    w = 2 * math.pi * corner_hz
    s = 2 * zeta / w
    eps = scene.C @ np.asarray(scene.gyro_bias_b)
    oc = OMEGA * math.cos(L)
    b_end = bias_n(scene, t_end)
    phi_E = -b_end[1] / g - s * eps[0]
    phi_N = b_end[0] / g - s * (oc + eps[1])
    tau = t_end - t_avg
    dbN = (b_end[1] - bias_n(scene, t_avg)[1]) / tau
    ts = np.linspace(t_avg, t_end, 4001)
    mean_bE = float(np.mean([bias_n(scene, t)[0] for t in ts]))  # smooth integrand: 4001 points, error < 1e-12
    phi_N_mean = mean_bE / g - s * (oc + eps[1])
    phi_U = (dbN / g - eps[0]) / oc + math.tan(L) * phi_N_mean
    return np.array([phi_E, phi_N, phi_U])


def expected_errors(scene: Scene, phi: np.ndarray):
    """(roll, pitch, heading) errors of C_est = (I - [phi x]) C_b_n, heading wrapped to (-pi, pi]."""
    C = scene.C
    Ce = (np.eye(3) - skew(phi)) @ C
    r, p, h = euler(Ce)
    r0, p0, h0 = euler(C)
    return r - r0, p - p0, wrap_pi(h - h0)


def discrete_loop_tv(corner_hz: float, zeta: float, rate_hz: float, g: float) -> tuple[float, float]:
    """Total variations of the documented discrete loop's responses (brief's loop equations).

    Returns (TV_v, TV_s): TV_v of the tilt response to a unit velocity-increment impulse, TV_s
    of the tilt response to a unit attitude-error step (including its initial jump). A bounded
    input u with |u - c| <= U then gives |tilt| <= U TV (linear superposition).
    """
    w = 2 * math.pi * corner_hz
    kb, k, dt = w * w / g, 2 * zeta * w, 1.0 / rate_hz
    n = int(40 / (zeta * w) * rate_hz) + 10

    def run(dv0, th0):
        v, th, out = 0.0, th0, []
        for i in range(n):
            dv = g * th * dt + (dv0 if i == 0 else 0.0)
            v = v + dv - k * v * dt
            th = th - kb * v * dt
            out.append(th)
        return np.array(out)

    h = run(1.0, 0.0)
    tv_v = float(np.sum(np.abs(np.diff(np.concatenate([[0.0], h])))))
    s = run(0.0, 1.0)
    tv_s = float(1.0 + np.sum(np.abs(np.diff(np.concatenate([[1.0], s])))))
    return tv_v, tv_s


@dataclass
class Tolerance:
    tilt: float
    heading: float
    why: str


def tolerance(scene: Scene, *, zeta: float, corner_hz: float, t_fine: float, t_avg: float, t_end: float,
              phi: np.ndarray, phi0: float, rel: float = 0.0) -> Tolerance:
    """Derived tolerances (rad) for the tilt and heading errors of a fine alignment.

    - accelerometer quantisation (remainder carried, weight q_v): the accumulated velocity error
      per axis lies in [0, q_v); resolved in c a horizontal component deviates from its mean by at
      most (sqrt(3)/2) q_v; only its changes drive the loop, so tilt_q <= (sqrt(3)/2) q_v TV_v.
    - gyro quantisation (weight q_g): an attitude error within (sqrt(3)/2) q_g of its mean,
      tilt <= (sqrt(3)/2) q_g TV_s; the mean control rate over tau errs by < sqrt(3) q_g / tau.
    - heading: the mean control rate also carries the tilt change over the window (<= 2 tilt_q)/tau
      and tan L times the tilt ripple: H = (sqrt(3) q_g + 2 tilt_q)/(tau Omega cos L) + |tan L| tilt_q.
    - start-up transient: decays at least as exp(-zeta w t) from an initial tilt offset phi0 and the
      Earth-rate step Omega cos L the control must build; envelope factor 2 (zeta >= 0.5):
      tilt 2 phi0 exp(-zeta w (t_end - t_fine)); heading 2 (w phi0 + 2 Omega cos L)
      exp(-zeta w (t_avg - t_fine)) / (zeta w tau Omega cos L).
    - linearisation: the closed forms are first order; `rel` (the caller's stated second-order
      terms) times the expected value, plus 3 |phi|^2 for products of attitude errors (the factor
      covers tan L <= 2.75, i.e. |L| <= 70 deg).
    """
    L, g = scene.lat, scene.g
    w = 2 * math.pi * corner_hz
    tv_v, tv_s = discrete_loop_tv(corner_hz, zeta, scene.rate_hz, g)
    oc = OMEGA * math.cos(L)
    tau = t_end - t_avg
    r3 = math.sqrt(3.0)
    tilt_q = 0.5 * r3 * scene.accel_weight * tv_v + 0.5 * r3 * scene.gyro_weight * tv_s
    tilt_tr = 2 * phi0 * math.exp(-zeta * w * (t_end - t_fine))
    head_q = (r3 * scene.gyro_weight + 2 * tilt_q) / (tau * oc) + abs(math.tan(L)) * tilt_q
    head_tr = 2 * (w * phi0 + 2 * oc) * math.exp(-zeta * w * (t_avg - t_fine)) / (zeta * w * tau * oc)
    phimax = float(np.max(np.abs(phi)))
    tilt = tilt_q + tilt_tr + rel * float(np.max(np.abs(phi[:2]))) + 3 * phimax ** 2
    heading = head_q + head_tr + rel * abs(float(phi[2])) + 3 * phimax ** 2
    why = (f"tilt: quantisation {tilt_q:.2e} + transient {tilt_tr:.2e}; heading: quantisation {head_q:.2e} "
           f"+ transient {head_tr:.2e} + relative {rel:.1e}")
    return Tolerance(tilt, heading, why)


# --------------------------------------------------------------------------------------------
# A whole alignment and its check against the closed forms
# --------------------------------------------------------------------------------------------

WIRE_LSB = 1e-8  # Roll/Pitch/Heading resolution on the wire: rounding <= 0.5e-8 per angle, 3 angles


def measured_phi(scene: Scene, att: dict) -> np.ndarray:
    """phi with C_est = (I - [phi x]) C_b_n from a published attitude (antisymmetric part)."""
    Ce = c_b_n(att["Roll"], att["Pitch"], att["Heading"])
    M = np.eye(3) - Ce @ scene.C.T
    A = 0.5 * (M - M.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def align(scene: Scene, *, initial="coarse", start_s=0.0, coarse_s=10.0, fine_s=20.0, corner_hz=2.0,
          damping=1 / math.sqrt(2), settle_s=None, given=None, layout="classic", dither=None, status_kw=None):
    """A full lock-step alignment of `scene`; returns (shim, run, timeline, alignment config)."""
    import dbc
    from dut_shim import AlignmentConfig, DitherConfig, Shim, ShimConfig

    contract = dbc.load(layout)
    al = AlignmentConfig(start_s=start_s, initial=initial, coarse_s=coarse_s if initial == "coarse" else None,
                         fine_s=fine_s, corner_hz=corner_hz, damping=damping, settle_s=settle_s,
                         **({} if given is None else dict(zip(("initial_roll_rad", "initial_pitch_rad",
                                                                 "initial_heading_rad"), given))))
    cfg = ShimConfig(latitude_rad=scene.lat, rate_hz=scene.rate_hz, gyro_weight_rad=scene.gyro_weight,
                     accel_weight_mps=scene.accel_weight, alignment=al, dither=dither or DitherConfig())
    shim = Shim(cfg, contract)
    tl = Timeline(scene.rate_hz, start_s, al.coarse_duration_s, fine_s, al.settle_duration_s)
    run = run_lockstep(shim, contract, scene, tl.n_end, status_kw=status_kw)
    return shim, run, tl, al


def check_against_closed_form(scene, shim, run, tl, al, *, phi0, rel=0.0):
    """Assert the last published attitude matches the closed forms within the derived tolerance."""
    from dut_shim import AlignState

    last_state, last_att = run.states[-1], run.attitudes[-1]
    assert last_state["AlignState"] == AlignState.ALIGNED
    assert last_state["HeadingAveraged"] == 1
    assert last_att["SampleCounter"] == tl.n_end % 65536 == last_state["SampleCounter"]
    t_end = tl.n_end / scene.rate_hz
    phi = expected_phi(scene, al.damping, al.corner_hz, tl.t_avg, t_end)
    tol = tolerance(scene, zeta=al.damping, corner_hz=al.corner_hz, t_fine=tl.t_fine, t_avg=tl.t_avg,
                    t_end=t_end, phi=phi, phi0=phi0, rel=rel)
    got = measured_phi(scene, last_att)
    err = got - phi
    assert abs(err[0]) <= tol.tilt + 2 * WIRE_LSB, (got, phi, tol.why)
    assert abs(err[1]) <= tol.tilt + 2 * WIRE_LSB, (got, phi, tol.why)
    assert abs(err[2]) <= tol.heading + 2 * WIRE_LSB, (got, phi, tol.why)
    # the same in the published angles (first-order mapping; 2 % covers the tilt/heading coupling
    # of a body tilted by <= 0.05 rad)
    exp = expected_errors(scene, phi)
    r = last_att["Roll"] - scene.roll
    p = last_att["Pitch"] - scene.pitch
    h = wrap_pi(last_att["Heading"] - scene.heading)
    assert abs(r - exp[0]) <= 1.02 * (tol.tilt + tol.heading * 0.05) + 2 * WIRE_LSB
    assert abs(p - exp[1]) <= 1.02 * (tol.tilt + tol.heading * 0.05) + 2 * WIRE_LSB
    assert abs(h - exp[2]) <= 1.02 * (tol.heading + tol.tilt * 0.05) + 2 * WIRE_LSB
    return got, phi, tol

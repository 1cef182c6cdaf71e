"""Stationary self-alignment: analytic coarse alignment, then the paper's fixed-gain fine loop.

Frames and signs (docs/conventions.md): n is ENU, the body b is RFU, ``C_b_n = Rz(-heading)
Rx(pitch) Ry(roll)``. The fine loop works in a *computed level frame* c, the INS's estimate of
n; it is carried as the unit quaternion ``q_b_c`` (``x_c = C(q_b_c) x_b``).

Timeline (IMU time base: sample k covers ``[(k-1) dt, k dt]``; everything counts in samples,
so a lock-step run and a paced run give the same numbers):

- WAIT until a step's interval starts at or after ``start_s``: the alignment start index
  ``n_a = max(ceil(start_s rate), first step - 1)``.
- COARSE over ``n_coarse = round(coarse_s rate)`` steps, then FINE from index ``n_f``; with
  ``initial = "given"`` FINE starts at ``n_a`` from the given attitude.
- FINE for ``n_fine = round(fine_s rate)`` steps, then ALIGNED (the loop keeps running and the
  attitude keeps being published). FAULT is set from outside (the receiver's supervision).
- The state reported with sample k is the state after sample k's step: WAIT for ``k <= n_a``,
  COARSE for ``n_a < k < n_f``, FINE for ``n_f <= k < n_f + n_fine``, then ALIGNED.

Coarse alignment (analytic, double vector / TRIAD): with the mean specific force ``f`` and the
mean angular rate ``w`` in b over the coarse window, the n axes in body coordinates are
``u = f / |f|`` (Up), ``e = (w x f) / |w x f|`` (East), ``n = u x e`` (North), and
``C_b_n`` has the rows ``e, n, u``. Its errors are the closed forms of the physics brief
without the loop's standing tilt: tilt ``-b_E/g``, ``+b_N/g``; heading
``-eps_E/(Omega cos L) + tan L b_E/g``.

Fine loop, per IMU step with increments ``dtheta_b`` (gyro) and ``dv_b`` (accelerometer) over
``dt`` (the paper's Fig. 3 and 4, in c):

    dv_c = C_b_c dv_b
    v_E += dv_E - k v_E dt ;  v_N += dv_N - k v_N dt
    w_E_c = -k_b v_N ;  w_N_c = +k_b v_E
    dtheta_c = (w_E_c, w_N_c, Omega sin L) dt
    C_b_c <- exp(-[dtheta_c x]) C_b_c exp(+[dtheta_b x])     (exact quaternions, renormalised)

with ``w_c = 2 pi corner_hz``, ``k_b = w_c^2 / g``, ``k = 2 zeta w_c``. The c frame rotates (with
respect to inertial space) at the commanded rate: the horizontal Earth rate is not fed forward,
the control signals carry it. Signs: a rotation of c about its North axis by ``theta`` puts
``-g theta`` into f_E, so ``v_E'' + k v_E' + k_b g v_E = g Omega_N`` (stable) with the steady
state ``w_N_c = Omega_N``; about East, ``+g theta`` goes into f_N and ``w_E_c = -k_b v_N``
closes the loop with the same polynomial ``s^2 + k s + k_b g``.

Heading (eq 22). When the c frame's North axis points at azimuth ``alpha`` (clockwise from true
North), the Earth rate in c is ``Omega cos L (-sin alpha, cos alpha, .)`` and in steady state the
control rates equal it, so ``alpha = atan2(-mean w_E_c, mean w_N_c)``. The published heading is
the body's yaw in c plus ``alpha`` (exactly: ``C_b_n = Rz(-alpha) C_b_c``). Ignoring alpha would
give the heading error ``-alpha ~ w_E_c / (Omega cos L)``, which is eq (22)
``d_psi = d_w_E_c / (Omega cos L)`` with our signs. The means run from ``fine start + settle_s``
to now; before that the instantaneous control rates are used and ``heading_averaged`` is False.
Roll and pitch come from ``C_b_c`` directly (c is level to the loop's accuracy).
"""

from __future__ import annotations

import enum
import math

from dut_shim.config import ShimConfig
from dut_shim.constants import OMEGA_IE


# INS_STATE fault bits (bit values of Shim.fault_bits)
FAULT_IMU_INVALID = 1
FAULT_SAMPLE_LOSS = 2
FAULT_IMPLAUSIBLE = 4
FAULT_TIMEOUT = 8
FAULT_IMU_BIT = 16
FAULT_SIGNALS = (
    (FAULT_IMU_INVALID, "FaultImuInvalid"),
    (FAULT_SAMPLE_LOSS, "FaultSampleLoss"),
    (FAULT_IMPLAUSIBLE, "FaultImplausible"),
    (FAULT_TIMEOUT, "FaultTimeout"),
    (FAULT_IMU_BIT, "FaultImuBit"),
)


class AlignState(enum.IntEnum):
    """The alignment state as published in INS_STATE.AlignState."""

    WAIT = 0
    COARSE = 1
    FINE = 2
    ALIGNED = 3
    FAULT = 4


_FINE, _ALIGNED = AlignState.FINE, AlignState.ALIGNED


def dcm_from_euler(roll: float, pitch: float, heading: float) -> tuple[tuple[float, ...], ...]:
    """``C_b_n = Rz(-heading) @ Rx(pitch) @ Ry(roll)`` as nested tuples (rows)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sh, ch = math.sin(heading), math.cos(heading)
    # Rz(-h) = [[ch, sh, 0], [-sh, ch, 0], [0, 0, 1]]
    # Rx(p) @ Ry(r) = [[cr, 0, sr], [sp sr, cp, -sp cr], [-cp sr, sp, cp cr]]
    a = ((cr, 0.0, sr), (sp * sr, cp, -sp * cr), (-cp * sr, sp, cp * cr))
    return (
        (ch * a[0][0] + sh * a[1][0], ch * a[0][1] + sh * a[1][1], ch * a[0][2] + sh * a[1][2]),
        (-sh * a[0][0] + ch * a[1][0], -sh * a[0][1] + ch * a[1][1], -sh * a[0][2] + ch * a[1][2]),
        a[2],
    )


def euler_from_dcm(c) -> tuple[float, float, float]:
    """(roll, pitch, heading) of a ``C_b_n``; heading in [0, 2 pi)."""
    pitch = math.asin(max(-1.0, min(1.0, c[2][1])))
    roll = math.atan2(-c[2][0], c[2][2])
    heading = math.atan2(c[0][1], c[1][1]) % (2.0 * math.pi)
    return roll, pitch, heading


def quat_from_dcm(c) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = c[0][0] + c[1][1] + c[2][2]
    if t > 0.0:
        s = math.sqrt(t + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (c[2][1] - c[1][2]) / s, (c[0][2] - c[2][0]) / s, (c[1][0] - c[0][1]) / s
    elif c[0][0] > c[1][1] and c[0][0] > c[2][2]:
        s = math.sqrt(1.0 + c[0][0] - c[1][1] - c[2][2]) * 2.0
        w, x, y, z = (c[2][1] - c[1][2]) / s, 0.25 * s, (c[0][1] + c[1][0]) / s, (c[0][2] + c[2][0]) / s
    elif c[1][1] > c[2][2]:
        s = math.sqrt(1.0 + c[1][1] - c[0][0] - c[2][2]) * 2.0
        w, x, y, z = (c[0][2] - c[2][0]) / s, (c[0][1] + c[1][0]) / s, 0.25 * s, (c[1][2] + c[2][1]) / s
    else:
        s = math.sqrt(1.0 + c[2][2] - c[0][0] - c[1][1]) * 2.0
        w, x, y, z = (c[1][0] - c[0][1]) / s, (c[0][2] + c[2][0]) / s, (c[1][2] + c[2][1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return w / n, x / n, y / n, z / n


def dcm_from_quat(w: float, x: float, y: float, z: float) -> tuple[tuple[float, ...], ...]:
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def coarse_dcm(dtheta_sum_b, dv_sum_b) -> tuple[tuple[float, ...], ...]:
    """Analytic coarse ``C_b_n`` from summed gyro and accelerometer increments (rows e, n, u).

    Raises ValueError when the sums give no direction (no gravity or rate parallel to it).
    """
    fx, fy, fz = dv_sum_b
    wx, wy, wz = dtheta_sum_b
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    if nf == 0.0:
        raise ValueError("coarse alignment: the summed specific force is zero")
    ux, uy, uz = fx / nf, fy / nf, fz / nf
    ex, ey, ez = wy * fz - wz * fy, wz * fx - wx * fz, wx * fy - wy * fx
    ne = math.sqrt(ex * ex + ey * ey + ez * ez)
    if ne == 0.0:
        raise ValueError("coarse alignment: the summed angular rate is parallel to gravity (or zero)")
    ex, ey, ez = ex / ne, ey / ne, ez / ne
    nx, ny, nz = uy * ez - uz * ey, uz * ex - ux * ez, ux * ey - uy * ex
    return ((ex, ey, ez), (nx, ny, nz), (ux, uy, uz))


def _rotvec_quat(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Exact quaternion of a rotation vector (series below 1e-4 rad: error < 1e-20)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-8:
        c = 1.0 - t2 / 8.0 + t2 * t2 / 384.0
        s = 0.5 - t2 / 48.0
    else:
        t = math.sqrt(t2)
        c = math.cos(0.5 * t)
        s = math.sin(0.5 * t) / t
    return c, s * x, s * y, s * z


class Alignment:
    """The alignment state machine and estimator, fed one IMU step at a time.

    ``step(k, gx, gy, gz, ax, ay, az)`` takes sample k's increments (rad, m/s in b) over one
    sample period. The caller (the receiver) splits bridged gaps into single-period steps.
    ``on_status(signals)`` gets every usable IMU_STATUS (the fixed-gain loop ignores it). This
    class is the ``fixed-gain`` mode; the others (dut_shim/modes) derive from it.
    """

    mode = "fixed-gain"
    mode_code = 0
    """INS_STATE.AlignMode of this algorithm (dut_shim.config.ALIGNMENT_MODES index)."""

    def on_status(self, signals: dict) -> None:
        """A usable IMU_STATUS frame's signals (temperatures, time tag); unused by fixed-gain."""

    def __init__(self, config: ShimConfig):
        a = config.alignment
        self.config = config
        self.rate_hz = config.rate_hz
        self.dt = 1.0 / config.rate_hz
        self.g = config.gravity
        self.omega_c = a.omega_c
        self.k_b = self.omega_c ** 2 / self.g
        self.k = 2.0 * a.damping * self.omega_c
        lat = config.latitude_rad
        self.omega_up = OMEGA_IE * math.sin(lat)
        self.omega_horizontal = OMEGA_IE * math.cos(lat)
        self.n_start_min = max(0, math.ceil(a.start_s * config.rate_hz - 1e-9))
        self.n_coarse = max(1, round(a.coarse_duration_s * config.rate_hz)) if a.initial == "coarse" else 0
        self.n_fine = max(1, round(a.fine_s * config.rate_hz))
        self.n_settle = round(a.settle_duration_s * config.rate_hz)
        self._given = dcm_from_euler(a.initial_roll_rad, a.initial_pitch_rad, a.initial_heading_rad)
        self.restarts = 0
        self._reset(self.n_start_min)

    # ----------------------------------------------------------------- timeline
    def _reset(self, n_start_min: int) -> None:
        self.state = AlignState.WAIT
        self._n_start_min = n_start_min
        self.n_a: int | None = None  # alignment start index (interval start)
        self.n_f: int | None = None  # fine start index
        self.k_last: int | None = None  # last step's sample index
        self._sum_g = [0.0, 0.0, 0.0]
        self._sum_a = [0.0, 0.0, 0.0]
        self._n_coarse_done = 0
        self.q = quat_from_dcm(self._given)
        self.v_E = self.v_N = 0.0
        self.w_E_c = self.w_N_c = 0.0
        self._sum_wE = self._sum_wN = 0.0
        self._n_avg = 0
        self._fine_started = False
        self.fault_bits = 0

    def restart(self, k_now: int) -> None:
        """A fresh alignment whose first step is the one after sample ``k_now`` (restart policy)."""
        self.restarts += 1
        self._reset(k_now)

    def fault(self, bits: int) -> None:
        """Enter FAULT (latched here; the restart policy lives with the caller)."""
        self.state = AlignState.FAULT
        self.fault_bits |= bits

    @property
    def active(self) -> bool:
        return self.state in (AlignState.COARSE, AlignState.FINE, AlignState.ALIGNED)

    def elapsed_s(self) -> float:
        """IMU time since the alignment start (0 in WAIT)."""
        if self.n_a is None or self.k_last is None:
            return 0.0
        return max(0, self.k_last - self.n_a) * self.dt

    # --------------------------------------------------------------------- step
    def step(self, k: int, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> None:
        self.k_last = k
        state = self.state
        if state is _FINE or state is _ALIGNED:
            self._fine_step(gx, gy, gz, ax, ay, az)
            if state is _FINE and k - self.n_f >= self.n_fine:
                self.state = _ALIGNED
            return
        if state is AlignState.WAIT:
            if k - 1 < self._n_start_min:
                return
            self.n_a = k - 1
            if self.n_coarse:
                self.state = state = AlignState.COARSE
            else:
                self._start_fine(k - 1, self._given)
                self.step(k, gx, gy, gz, ax, ay, az)
                return
        if state is AlignState.COARSE:
            s, t = self._sum_g, self._sum_a
            s[0] += gx; s[1] += gy; s[2] += gz
            t[0] += ax; t[1] += ay; t[2] += az
            self._n_coarse_done += 1
            if self._n_coarse_done >= self.n_coarse:
                try:
                    c_b_n = coarse_dcm(s, t)
                except ValueError:  # no gravity or no Earth rate in the sums: dead sensors
                    self.fault(FAULT_IMPLAUSIBLE)
                    return
                self._start_fine(k, c_b_n)
        # FAULT: nothing is processed

    def _start_fine(self, n_f: int, c_b_c) -> None:
        self.n_f = n_f
        self.q = quat_from_dcm(c_b_c)
        self.v_E = self.v_N = 0.0
        self.w_E_c = self.w_N_c = 0.0
        self._sum_wE = self._sum_wN = 0.0
        self._n_avg = 0
        self._cyc_wE = self._cyc_wN = 0.0
        self._cyc_n = 0
        self._fine_started = True
        self.state = AlignState.FINE

    def _fine_step(self, gx, gy, gz, ax, ay, az) -> None:
        w, x, y, z = self.q
        dt = self.dt
        # dv_c = C_b_c dv_b (rows East and North of C(q))
        dvE = (1.0 - 2.0 * (y * y + z * z)) * ax + 2.0 * (x * y - w * z) * ay + 2.0 * (x * z + w * y) * az
        dvN = 2.0 * (x * y + w * z) * ax + (1.0 - 2.0 * (x * x + z * z)) * ay + 2.0 * (y * z - w * x) * az
        k = self.k
        vE = self.v_E + dvE - k * self.v_E * dt
        vN = self.v_N + dvN - k * self.v_N * dt
        self.v_E, self.v_N = vE, vN
        wE = -self.k_b * vN
        wN = self.k_b * vE
        self.w_E_c, self.w_N_c = wE, wN
        self._cyc_wE += wE
        self._cyc_wN += wN
        self._cyc_n += 1
        if self.k_last - 1 >= self.n_f + self.n_settle:
            self._sum_wE += wE
            self._sum_wN += wN
            self._n_avg += 1
        # q <- q(dtheta_c)* (x) q (x) q(dtheta_b)
        t2 = gx * gx + gy * gy + gz * gz
        if t2 < 1e-8:  # b = _rotvec_quat(gx, gy, gz), inlined (the same operations)
            bw, s = 1.0 - t2 / 8.0 + t2 * t2 / 384.0, 0.5 - t2 / 48.0
        else:
            t = math.sqrt(t2)
            bw, s = math.cos(0.5 * t), math.sin(0.5 * t) / t
        bx, by, bz = s * gx, s * gy, s * gz
        # p = q (x) b
        pw = w * bw - x * bx - y * by - z * bz
        px = w * bx + x * bw + y * bz - z * by
        py = w * by - x * bz + y * bw + z * bx
        pz = w * bz + x * by - y * bx + z * bw
        cw, cx, cy, cz = _rotvec_quat(wE * dt, wN * dt, self.omega_up * dt)
        # r = conj(c) (x) p, conj(c) = (cw, -cx, -cy, -cz)
        rw = cw * pw + cx * px + cy * py + cz * pz
        rx = cw * px - cx * pw - cy * pz + cz * py
        ry = cw * py + cx * pz - cy * pw - cz * px
        rz = cw * pz - cx * py + cy * px - cz * pw
        n = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        self.q = (rw * n, rx * n, ry * n, rz * n)

    # ------------------------------------------------------------------ outputs
    @property
    def heading_averaged(self) -> bool:
        return self._fine_started and self._n_avg > 0

    def azimuth_c(self) -> float:
        """Azimuth alpha of c's North axis (clockwise from true North) from the control rates."""
        if self._n_avg > 0:
            return math.atan2(-self._sum_wE / self._n_avg, self._sum_wN / self._n_avg)
        return math.atan2(-self.w_E_c, self.w_N_c)

    def mean_control_rates(self) -> tuple[float, float] | None:
        if self._n_avg == 0:
            return None
        return self._sum_wE / self._n_avg, self._sum_wN / self._n_avg

    def dcm_b_c(self):
        return dcm_from_quat(*self.q)

    def attitude(self) -> tuple[float, float, float]:
        """Current (roll, pitch, heading) estimate in rad, heading in [0, 2 pi).

        WAIT: the given attitude (zero unless configured). COARSE: the analytic solution from the
        sums so far (the given attitude before the first step). FINE/ALIGNED: the loop's C_b_c
        with heading = yaw in c + alpha. FAULT: whatever the failed alignment last had.
        """
        if self._fine_started:
            c = self.dcm_b_c()
            alpha = self.azimuth_c()
            sa, ca = math.sin(alpha), math.cos(alpha)
            # C_b_n = Rz(-alpha) C_b_c; Rz(-alpha) = [[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]]
            c = (
                (ca * c[0][0] + sa * c[1][0], ca * c[0][1] + sa * c[1][1], ca * c[0][2] + sa * c[1][2]),
                (-sa * c[0][0] + ca * c[1][0], -sa * c[0][1] + ca * c[1][1], -sa * c[0][2] + ca * c[1][2]),
                c[2],
            )
            return euler_from_dcm(c)
        if self._n_coarse_done > 0:
            try:
                return euler_from_dcm(coarse_dcm(self._sum_g, self._sum_a))
            except ValueError:  # degenerate sums (dead sensors): nothing better than the given attitude
                pass
        return euler_from_dcm(self._given)

    def diag(self) -> tuple[float, float, float, float]:
        """(w_E_c, w_N_c, v_E, v_N) of the last step (zero before FINE)."""
        return self.w_E_c, self.w_N_c, self.v_E, self.v_N

    def take_cycle_mean(self) -> tuple[float, float]:
        """Mean (w_E_c, w_N_c) over the fine steps since the previous call (the publish cycle).

        A rate published at a lower rate than it is computed is published as its mean over the
        cycle (decimation with averaging): the per-step control rates carry the accelerometer
        quantisation at k_b q_v, far above the Earth-rate signal, while their mean over a cycle
        telescopes to the tilt change over the cycle. The means of consecutive cycles tile
        time, so a receiver can average them over any window of whole cycles exactly.
        Without a fine step since the last call: the last step's instantaneous rates.
        """
        if self._cyc_n == 0:
            return self.w_E_c, self.w_N_c
        m = self._cyc_wE / self._cyc_n, self._cyc_wN / self._cyc_n
        self._cyc_wE = self._cyc_wN = 0.0
        self._cyc_n = 0
        return m

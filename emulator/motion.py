"""Truth kinematics of the IMU's base: stationary, optionally swaying and vibrating.

:class:`BaseMotion` gives, for sample indices k (sample k covers ``[(k-1) dt, k dt]``):

- the truth attitude at ``t = k dt`` (Euler angles, physics brief section 2), and
- the exact integrals over each sample interval of the body's inertial rate ``omega_ib_b``
  (the angle increment a perfect gyro triad senses) and specific force ``f_ib_b`` (the velocity
  increment a perfect accelerometer triad senses).

At rest both integrands are constant (``C_b_n.T @ omega_ie_n`` and ``C_b_n.T @ [0, 0, g]``), so
the integrals are ``value * dt`` exactly. Linear vibration along the body axes,
``V sin(w t)``, integrates in closed form, ``(V/w) (cos w t0 - cos w t1)``, written as
``(2V/w) sin(w t_mid) sin(w dt/2)`` so that nothing cancels. Angular sway
(``euler(t) = euler0 + A sin(w t)``) makes the integrands products of sines of sines, which have
no elementary antiderivative (Bessel series); they are integrated with 4-point Gauss-Legendre
quadrature per interval. Its error is ``h^9 (4!)^4 / (9 (8!)^3) max|f^(8)|``, i.e. relative
``5.6e-10 (w h)^8``; with ``f <= rate/8`` (``w h <= pi/4``, enforced by the config) that is below
1e-10 of the increment, far under one count. The quadrature keeps the second-order (coning)
part of the body rate, whose mean does not vanish: a swaying base makes integrated gyro
output drift along the cone axis even though the attitude is periodic, as a real one does.
"""

from __future__ import annotations

import numpy as np

from emulator import earth
from emulator.config import ImuConfig
from emulator.rotation import dcm_from_euler

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)
SWAY_BLOCK = 4096
"""Samples per block of the sway quadrature: its (block, 4) work arrays stay in the CPU's cache.
Every operation is elementwise per sample, so the block size changes no result."""


class BaseMotion:
    """Truth for one :class:`~emulator.config.ImuConfig` (its position, attitude, disturbance)."""

    def __init__(self, config: ImuConfig) -> None:
        self.dt = config.dt_s
        self.euler0 = np.array([config.roll_rad, config.pitch_rad, config.heading_rad])
        self.omega_ie_n = earth.omega_ie_n(config.latitude_rad)
        self.g_n = earth.gravity_n(config.latitude_rad, config.height_m)
        C0 = dcm_from_euler(*self.euler0)
        self.omega_ib_b_rest = C0.T @ self.omega_ie_n
        self.f_ib_b_rest = C0.T @ self.g_n
        dist = config.disturbance
        self.sway_amp = np.array(dist.sway_rph_amplitude_rad)
        self.sway_w = 2 * np.pi * np.array(dist.sway_rph_frequency_hz)
        self.vib_amp = np.array(dist.vibration_amplitude_mps2)
        self.vib_w = 2 * np.pi * np.array(dist.vibration_frequency_hz)
        self.has_sway = dist.has_sway
        self.has_vibration = dist.has_vibration

    @property
    def stationary(self) -> bool:
        return not (self.has_sway or self.has_vibration)

    # -- attitude -------------------------------------------------------------------------------

    def euler(self, t: np.ndarray) -> np.ndarray:
        """Truth (roll, pitch, heading) at times ``t`` (s since power-on), shape (n, 3); unwrapped."""
        t = np.asarray(t, dtype=float)
        if not self.has_sway:
            return np.broadcast_to(self.euler0, t.shape + (3,)).copy()
        return self.euler0 + self.sway_amp * np.sin(np.multiply.outer(t, self.sway_w))


    def _body_vectors(self, t: np.ndarray, sin_arg: np.ndarray | None = None,
                      cos_arg: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(omega_ib_b, f_ib_b without vibration)`` at times t under sway, elementwise
        (``sin_arg``, ``cos_arg``: ``sin``/``cos`` of ``w_sway t`` if the caller has them).

        ``C_b_n.T v = Ry(-roll) Rx(-pitch) Rz(heading) v`` applied to ``omega_ie_n`` and ``g_n``,
        plus ``omega_nb_b = [h' sr cp + p' cr, r' - h' sp, -h' cr cp + p' sr]`` (r, p, h = roll,
        pitch, heading; s, c = sin, cos), i.e. :func:`emulator.rotation.omega_nb_b_from_euler_rates`
        written out (the tests check one against the other and against finite differences).
        """
        if sin_arg is None:
            arg = np.multiply.outer(t, self.sway_w)
            sin_arg, cos_arg = np.sin(arg), np.cos(arg)
        e = self.euler0 + self.sway_amp * sin_arg
        rates = (self.sway_amp * self.sway_w) * cos_arg
        sr, cr = np.sin(e[..., 0]), np.cos(e[..., 0])
        sp, cp = np.sin(e[..., 1]), np.cos(e[..., 1])
        sh, ch = np.sin(e[..., 2]), np.cos(e[..., 2])
        r_dot, p_dot, h_dot = rates[..., 0], rates[..., 1], rates[..., 2]
        # omega_ie_n = [0, w_N, w_U]: Rz(heading) v = [-sh w_N, ch w_N, w_U]
        w_n, w_u = self.omega_ie_n[1], self.omega_ie_n[2]
        a0 = -sh * w_n
        a1 = ch * w_n
        b1 = cp * a1 + sp * w_u  # Rx(-pitch)
        b2 = cp * w_u - sp * a1
        out = np.empty(e.shape)
        out[..., 0] = cr * a0 - sr * b2 + h_dot * sr * cp + p_dot * cr  # Ry(-roll), plus omega_nb_b
        out[..., 1] = b1 + r_dot - h_dot * sp
        out[..., 2] = sr * a0 + cr * b2 - h_dot * cr * cp + p_dot * sr
        # g_n = [0, 0, g]: heading drops out, C_b_n.T g_n = g [-sr cp, sp, cr cp]
        g = self.g_n[2]
        f_b = np.empty(e.shape)
        f_b[..., 0] = -g * sr * cp
        f_b[..., 1] = g * sp
        f_b[..., 2] = g * cr * cp
        return out, f_b

    def omega_ib_b(self, t: np.ndarray) -> np.ndarray:
        """Instantaneous ``omega_ib_b`` at times t, (..., 3) rad/s."""
        t = np.asarray(t, dtype=float)
        if not self.has_sway:
            return np.broadcast_to(self.omega_ib_b_rest, t.shape + (3,)).copy()
        return self._body_vectors(t)[0]

    def f_ib_b(self, t: np.ndarray) -> np.ndarray:
        """Instantaneous ``f_ib_b`` at times t, (..., 3) m/s^2."""
        t = np.asarray(t, dtype=float)
        if self.has_sway:
            f = self._body_vectors(t)[1]
        else:
            f = np.broadcast_to(self.f_ib_b_rest, t.shape + (3,)).copy()
        if self.has_vibration:
            f = f + self.vib_amp * np.sin(np.multiply.outer(t, self.vib_w))
        return f

    def _sway_increments(self, k: np.ndarray, dtheta: np.ndarray, dv: np.ndarray, work: np.ndarray) -> None:
        """The quadrature of :meth:`increments` under sway for one block, into ``dtheta``, ``dv`` (n, 3).

        The same floating-point operations, in the same order, as :meth:`_body_vectors` at the
        4 Gauss-Legendre nodes (each step's expression is in its comment), laid out axis by axis on
        contiguous node-major (4, n) arrays of ``work`` (13, 4, >= n) instead of strided (n, 4, 3) temporaries:
        every element is computed exactly as before, only faster."""
        n = k.shape[0]
        dt = self.dt
        t_mid = (k - 0.5) * dt
        w = (0.5 * dt) * _GL_WEIGHTS
        off = np.multiply.outer((0.5 * dt) * _GL_NODES, self.sway_w)  # (4, 3)
        s_off, c_off = np.sin(off), np.cos(off)
        amp, sw = self.sway_amp, self.sway_w
        amp_w = amp * sw
        e0 = self.euler0
        sr, sp, sh, cr, cp, ch, r_dot, p_dot, h_dot, b1, b2, x, tmp = (work[i, :, :n] for i in range(13))
        c_off, s_off = c_off[:, :, None], s_off[:, :, None]  # (4, 3, 1): node i, axis j, broadcast over samples
        s_e, c_e, rate = (sr, sp, sh), (cr, cp, ch), (r_dot, p_dot, h_dot)
        for j in range(3):  # roll, pitch, heading: angle addition from the interval midpoint
            a_mid = t_mid * sw[j]
            s_mid, c_mid = np.sin(a_mid), np.cos(a_mid)
            arg = x
            np.multiply(s_mid, c_off[:, j], out=arg)  # sin(w t) = s_mid c_off + c_mid s_off
            np.multiply(c_mid, s_off[:, j], out=tmp)
            arg += tmp
            ca = rate[j]
            np.multiply(c_mid, c_off[:, j], out=ca)  # cos(w t) = c_mid c_off - s_mid s_off
            np.multiply(s_mid, s_off[:, j], out=tmp)
            ca -= tmp
            arg *= amp[j]  # e = euler0 + amp sin(w t)
            arg += e0[j]
            np.sin(arg, out=s_e[j])
            np.cos(arg, out=c_e[j])
            ca *= amp_w[j]  # the Euler rate (amp w) cos(w t)
        w_n, w_u = self.omega_ie_n[1], self.omega_ie_n[2]
        a0, a1 = sh, ch  # sh and ch are not needed after: a0 = -sh w_N, a1 = ch w_N in their place
        a0 *= w_n
        np.negative(a0, out=a0)
        a1 *= w_n
        np.multiply(cp, a1, out=b1)  # b1 = cp a1 + sp w_U
        np.multiply(sp, w_u, out=tmp)
        b1 += tmp
        np.multiply(cp, w_u, out=b2)  # b2 = cp w_U - sp a1
        np.multiply(sp, a1, out=tmp)
        b2 -= tmp
        g = self.g_n[2]
        col = np.empty(n)

        def node_sum(out: np.ndarray) -> None:  # sum_i x[i] w[i] over the 4 nodes, in order
            np.multiply(x[0], w[0], out=col)
            for i in (1, 2, 3):
                np.add(col, x[i] * w[i], out=col)
            out[:] = col

        np.multiply(cr, a0, out=x)  # omega_x = cr a0 - sr b2 + h' sr cp + p' cr
        np.multiply(sr, b2, out=tmp)
        x -= tmp
        np.multiply(h_dot, sr, out=tmp)
        tmp *= cp
        x += tmp
        np.multiply(p_dot, cr, out=tmp)
        x += tmp
        node_sum(dtheta[:, 0])
        np.add(b1, r_dot, out=x)  # omega_y = b1 + r' - h' sp
        np.multiply(h_dot, sp, out=tmp)
        x -= tmp
        node_sum(dtheta[:, 1])
        np.multiply(sr, a0, out=x)  # omega_z = sr a0 + cr b2 - h' cr cp + p' sr
        np.multiply(cr, b2, out=tmp)
        x += tmp
        np.multiply(h_dot, cr, out=tmp)
        tmp *= cp
        x -= tmp
        np.multiply(p_dot, sr, out=tmp)
        x += tmp
        node_sum(dtheta[:, 2])
        np.multiply(sr, -g, out=x)  # f = g [-sr cp, sp, cr cp]
        x *= cp
        node_sum(dv[:, 0])
        np.multiply(sp, g, out=x)
        node_sum(dv[:, 1])
        np.multiply(cr, g, out=x)
        x *= cp
        node_sum(dv[:, 2])

    # -- interval integrals ---------------------------------------------------------------------

    def increments(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dtheta, dv)``: integrals of ``omega_ib_b`` (rad) and ``f_ib_b`` (m/s) over each
        sample interval ``[(k-1) dt, k dt]``, both (n, 3). At rest these are broadcast views of
        one row; callers must not write into them."""
        k = np.asarray(k, dtype=np.int64)
        n = k.shape[0]
        dt = self.dt
        if not self.has_sway:
            dtheta = np.broadcast_to(self.omega_ib_b_rest * dt, (n, 3))
            dv = np.broadcast_to(self.f_ib_b_rest * dt, (n, 3))
        else:
            dtheta = np.empty((n, 3))
            dv = np.empty((n, 3))
            work = np.empty((13, 4, min(n, SWAY_BLOCK)))
            for lo in range(0, n, SWAY_BLOCK):  # elementwise per sample: blocking changes no result
                hi = min(n, lo + SWAY_BLOCK)
                self._sway_increments(k[lo:hi], dtheta[lo:hi], dv[lo:hi], work)
        if self.has_vibration:  # dv + ((2V/w) sin(w t_mid)) sin(w dt/2), in place, operation for operation
            t_mid = (k - 0.5) * dt
            x = np.multiply.outer(t_mid, self.vib_w)
            np.sin(x, out=x)
            x *= 2.0 * self.vib_amp / self.vib_w
            x *= np.sin(0.5 * self.vib_w * dt)
            x += dv
            dv = x
        return dtheta, dv

"""The oracle's loop solution: both horizontal axes of the alignment loop as one complex system,
solved exactly and evaluated in forms that stay finite over the whole envelope.

With ``z = x_A + i x_B`` (``x_A = phi_E``, ``x_B = -phi_N``) and ``u = v_N + i v_E`` the two axes
of docs/theory.md section 1, including their ``Omega sin L`` cross-coupling
(``D_A += -Os x_B``, ``D_B += +Os x_A``), are

    z' = -k_b u + i Os z + D(t),      u' = G z - k u + B(t)

so ``z'' + p z' + q0 z = (s + k) D - k_b B`` with ``p = k - i Os``, ``q0 = w^2 - i k Os`` and
``w^2 = k_b G``. Inputs are sums of ``B e^(lambda t)``, ``D e^(lambda t)`` (real lambda, complex
amplitudes ``B = b_N + i b_E``, ``D = D_A + i D_B``); the particular solution is
``Z e^(lambda t)`` with ``Z = [(lambda + k) D - k_b B] / P(lambda)``, ``P(lambda) = (lambda - i Os)
(lambda + k) + w^2``; the homogeneous transient from ``z(t_f) = z0``, ``u(t_f) = 0`` is

    z_h(s) = a E(s) + b F(s),  E = e^(-sc s) cos(sqrt(qc) s),  F = e^(-sc s) sin(sqrt(qc) s)/sqrt(qc)

with ``sc = p/2`` and ``qc = q0 - sc^2 = (w^2 - k^2/4) + Os^2/4 - i k Os / 2``. E and F are entire
functions of ``qc``: they are evaluated by their power series in ``qc s^2`` where that is small
(near-critical damping, where ``sin(sqrt(qc) s)/sqrt(qc)`` would lose its digits, and exactly at
``zeta = 1``), and otherwise as the two exponentials ``e^(r1 s)``, ``e^(r2 s)`` (``r1,2 = -sc +/-
gamma``, ``gamma = sqrt(-qc)``, ``Re gamma >= 0``), never as ``e^(-sigma s) cosh(beta s)``, which
overflows to 0 x inf for an overdamped loop. ``r1 = q0 / r2`` avoids the cancellation in the
slow root of a strongly overdamped loop. Nothing here depends on the rest of the oracle.
"""

from __future__ import annotations

import math

import numpy as np

_SERIES = 0.05
"""|qc s^2| below which E and F are summed as series (12 terms: truncation < 0.05^12/24! < 1e-39)."""


def m1(z):
    """(e^z - 1)/z, accurate near 0 (real or complex arrays)."""
    z = np.asarray(z)
    small = np.abs(z) < 1e-5
    zs = np.where(small, 1.0, z)
    return np.where(small, 1.0 + z / 2.0 + z * z / 6.0, np.expm1(zs) / zs)


def m2(z):
    """(z e^z - (e^z - 1))/z^2 = integral_0^1 u e^(z u) du, accurate near 0."""
    z = np.asarray(z)
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    return np.where(small, 0.5 + z / 3.0 + z * z / 8.0 + z ** 3 / 30.0, (zs * np.exp(zs) - np.expm1(zs)) / zs ** 2)


def damped_basis(s, sc: complex, qc: complex, q0: complex):
    """(E(s), F(s)) for s >= 0 (arrays): ``e^(-sc s) cos(sqrt(qc) s)`` and ``e^(-sc s) sin(sqrt(qc) s) /
    sqrt(qc)``, finite and accurate for every damping (see the module docstring)."""
    s = np.asarray(s, float)
    x = qc * s * s
    small = np.abs(x) < _SERIES
    E = np.empty(s.shape, complex)
    F = np.empty(s.shape, complex)
    if small.any():
        xs, ss = x[small], s[small]
        c = np.zeros(xs.shape, complex)
        f = np.zeros(xs.shape, complex)
        term_c = np.ones(xs.shape, complex)
        term_f = np.ones(xs.shape, complex)
        for n in range(12):
            c = c + term_c
            f = f + term_f
            term_c = term_c * (-xs) / ((2 * n + 1) * (2 * n + 2))
            term_f = term_f * (-xs) / ((2 * n + 2) * (2 * n + 3))
        dec = np.exp(-sc * ss)
        E[small] = dec * c
        F[small] = dec * ss * f
    big = ~small
    if big.any():
        sb = s[big]
        gamma = np.sqrt(-complex(qc))
        if gamma.real < 0.0:
            gamma = -gamma
        r2 = -sc - gamma
        r1 = q0 / r2 if r2 != 0 else -sc + gamma
        e1 = np.exp(r1 * sb)
        e2 = np.exp(r2 * sb)
        E[big] = 0.5 * (e1 + e2)
        F[big] = (e1 - e2) / (2.0 * gamma)
    return E, F


class Loop:
    """Both axes of the loop (complex form), exact for t >= t_f; see the module docstring.

    ``terms``: ``(label, lambda, B, D)`` with real lambda and complex B, D; ``q_real``: the
    uncoupled ``w^2 - k^2/4``, passed in when the caller can compute it without cancellation
    (``w_c^2 ((G - g_dut)/g_dut + (1 - zeta)(1 + zeta))`` is exactly 0 at critical damping).
    """

    def __init__(self, terms, *, k: float, k_b: float, G: float, Os: float, t_f: float, z0: complex,
                 q_real: float | None = None):
        self.k, self.k_b, self.G, self.Os, self.t_f = k, k_b, G, Os, t_f
        self.w2 = k_b * G
        self.sigma = k / 2.0
        self.q_real = self.w2 - self.sigma ** 2 if q_real is None else q_real
        self.p = complex(k, -Os)
        self.q0 = complex(self.w2, -k * Os)
        self.sc = self.p / 2.0
        self.qc = complex(self.q_real + Os * Os / 4.0, -k * Os / 2.0)
        self.terms = []
        self.terms0 = []  # the uncoupled (Os = 0) particular coefficients, for attributing components
        for label, lam, B, D in terms:
            P = (lam - 1j * Os) * (lam + k) + self.w2
            self.terms.append((label, float(lam), ((lam + k) * D - k_b * B) / P, complex(D)))
            P0 = lam * lam + k * lam + self.w2
            self.terms0.append((label, float(lam), ((lam + k) * D - k_b * B) / P0, complex(D)))
        self.z0 = complex(z0)
        tf = np.array([t_f])
        self.a = complex(self.z0 - self.zp(tf)[0])
        # z'(t_f) = -k_b u(t_f) + i Os z0 + D(t_f), u(t_f) = 0
        self.zd0 = complex(1j * Os * self.z0 + self.D(tf)[0] - self.zpd(tf)[0])
        self.b = self.zd0 + self.sc * self.a

    # particular solution and the inputs, optionally restricted to labels
    def _sum(self, t, which: str, labels=None, order: int = 0, uncoupled: bool = False):
        t = np.asarray(t, float)
        out = np.zeros(t.shape, complex)
        for label, lam, Z, D in (self.terms0 if uncoupled else self.terms):
            if labels is not None and label not in labels:
                continue
            amp = Z if which == "z" else D
            out = out + amp * lam ** order * np.exp(lam * t)
        return out

    def zp(self, t, labels=None):
        return self._sum(t, "z", labels)

    def zpd(self, t, labels=None):
        return self._sum(t, "z", labels, order=1)

    def D(self, t, labels=None):
        return self._sum(t, "D", labels)

    def zp0(self, t, labels=None, order: int = 0):
        """The particular solution without the cross-coupling (each axis alone)."""
        return self._sum(t, "z", labels, order=order, uncoupled=True)

    def _basis(self, t):
        """(E, F) at t: ``zh`` and ``zhd`` (and the integrals built from them) ask for the same t in
        turn, so the last few are kept on this loop (read-only arrays: the very same numbers)."""
        s = np.maximum(np.asarray(t, float) - self.t_f, 0.0)
        key = (s.shape, s.tobytes())
        memo = self.__dict__.setdefault("_basis_memo", {})
        got = memo.get(key)
        if got is None:
            got = damped_basis(s, self.sc, self.qc, self.q0)
            for a in got:
                a.flags.writeable = False
            if len(memo) >= 8:  # bounded: a loop evaluated at many different times keeps the latest
                memo.pop(next(iter(memo)))
            memo[key] = got
        return got

    def zh(self, t):
        E, F = self._basis(t)
        return self.a * E + self.b * F

    def zhd(self, t):
        E, F = self._basis(t)
        return (self.b - self.sc * self.a) * E - (self.sc * self.b + self.qc * self.a) * F

    def z(self, t):
        return self.zp(t) + self.zh(t)

    def zd(self, t):
        return self.zpd(t) + self.zhd(t)

    # window integrals over [ta, t]
    def _int_terms(self, ta, t, which: str, labels=None, moment: int = 0, uncoupled: bool = False):
        ta = np.asarray(ta, float)
        tau = np.asarray(t, float) - ta
        out = np.zeros(tau.shape, complex)
        for label, lam, Z, D in (self.terms0 if uncoupled else self.terms):
            if labels is not None and label not in labels:
                continue
            amp = Z if which == "z" else D
            if moment == 0:
                out = out + amp * np.exp(lam * ta) * tau * m1(lam * tau)
            else:
                out = out + amp * np.exp(lam * ta) * tau * tau * m2(lam * tau)
        return out

    def _int_h(self, ta, t):
        """integral_ta^t z_h du by the ODE: q0 int z_h = -[z_h' + p z_h]."""
        return -((self.zhd(t) - self.zhd(ta)) + self.p * (self.zh(t) - self.zh(ta))) / self.q0

    def int_z(self, ta, t, labels=None, transient: bool = True):
        out = self._int_terms(ta, t, "z", labels)
        return out + self._int_h(ta, t) if transient else out

    def int_zh(self, ta, t):
        return self._int_h(ta, t)

    def moment_z(self, ta, t):
        """integral_ta^t (u - ta) z du (transient by parts on the ODE)."""
        tau = np.asarray(t, float) - np.asarray(ta, float)
        ih = self._int_h(ta, t)
        mh = (-tau * (self.zhd(t) + self.p * self.zh(t)) + (self.zh(t) - self.zh(ta)) + self.p * ih) / self.q0
        return self._int_terms(ta, t, "z", moment=1) + mh

    def int_D(self, ta, t, labels=None):
        return self._int_terms(ta, t, "D", labels)

    # control rates resolved in n: -k_b u = z' - i Os z - D, w_E = -k_b v_N, w_N = k_b v_E
    def rates(self, t):
        """(w_E, w_N) at t."""
        c = self.zd(t) - 1j * self.Os * self.z(t) - self.D(t)
        return c.real, -c.imag

    def mean_rates(self, ta, t):
        """(mean w_E, mean w_N) over [ta, t] (t > ta): the telescoped sums of the DUT."""
        tau = np.asarray(t, float) - np.asarray(ta, float)
        c = (self.z(t) - self.z(ta)) - 1j * self.Os * self.int_z(ta, t) - self.int_D(ta, t)
        return c.real / tau, -c.imag / tau

    # envelope of a transient whose shape is not trusted (see the tolerance): decay slowed by (1 - w dt)
    def envelope(self, s, A: float, B: float, dt: float, deriv: bool = False):
        """Bound on one axis' ``|x_h(s)|`` (or ``|x_h'(s)|``) of the uncoupled loop for ``|a| <= A``,
        ``|x_h'(0) + sigma a| <= B`` with a conservative decay; finite for every damping.

        ``|e^(-sigma s) C| <= e^(-slow s)`` and ``|e^(-sigma s) S| <= e^(-slow s) min(s, 1/sqrt(|q|))``
        underdamped (slow = sigma), ``<= e^(-slow s) min(s, 1/(2 beta))`` overdamped
        (slow = sigma - beta = w^2 / (sigma + beta), the slow root, without cancellation).
        """
        s = np.maximum(np.asarray(s, float), 0.0)
        w = math.sqrt(self.w2)
        q = self.q_real
        if q > 0:
            slow, smax = self.sigma, np.minimum(s, 1.0 / math.sqrt(q))
        elif q < 0:
            beta = math.sqrt(-q)
            slow, smax = self.w2 / (self.sigma + beta), np.minimum(s, 1.0 / (2.0 * beta))
        else:
            slow, smax = self.sigma, s
        decay = np.exp(-slow * max(0.0, 1.0 - w * dt) * s)
        if not deriv:
            return decay * (A + B * smax)
        return decay * ((B + self.sigma * A) + (self.sigma * B + abs(q) * A) * smax)

    def slow_rate(self) -> float:
        """Decay rate of the slowest mode of the uncoupled loop, 1/s."""
        q = self.q_real
        if q >= 0:
            return self.sigma
        return self.w2 / (self.sigma + math.sqrt(-q))

"""An independent reference for the oracle: the DUT's own alignment algorithm (dut_shim.alignment,
nonlinear, discrete, quaternions) fed with exact increments of a stationary IMU, with no
quantisation and no noise, and an RK4 integration of the linear loop ODE.

Used by tests/bench/test_oracle_envelope.py. Only accelerometer and gyro constant biases and
decaying/rising warm-ups are modelled (what the envelope tests use)."""

from __future__ import annotations

import math

import numpy as np

from bench.oracle.conventions import DEG, DPH, OMEGA_IE, UG, dcm_from_euler, gravity_mps2, wrap_pi


def _warm_integral(v, tau_s, form, t0, t1):
    """integral_t0^t1 of the warm-up v e^(-t/tau) (decay) or v (1 - e^(-t/tau)) (rise)."""
    d = tau_s * (math.exp(-t0 / tau_s) - math.exp(-t1 / tau_s))
    return v * d if form == "decay" else v * ((t1 - t0) - d)


def simulate_dut(s, t_out_s):
    """Run the DUT's Alignment on exact increments; returns dict of arrays at the sample times
    nearest ``t_out_s``: roll/pitch/heading errors (published), the point and cycle-mean
    instantaneous headings, with heading_cycle from the means over the DUT's 0.1 s cycle."""
    from bench.run.wiring import shim_config
    from dut_shim.alignment import Alignment

    cfg = shim_config(s)
    al = Alignment(cfg)
    rate = s.imu.rate_hz
    dt = 1.0 / rate
    lat = s.site.latitude_deg * DEG
    g = gravity_mps2(lat, s.site.height_m)
    truth = (s.truth.roll_deg * DEG, s.truth.pitch_deg * DEG, s.truth.heading_deg * DEG)
    C = dcm_from_euler(*truth)
    f_b = C.T @ np.array([0.0, 0.0, g])
    w_b = C.T @ np.array([0.0, OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)])
    ab = np.asarray(s.imu.accel.bias_ug) * UG
    aw = np.asarray(s.imu.accel.warmup_ug) * UG
    gb = np.asarray(s.imu.gyro.bias_dph) * DPH
    gw = np.asarray(s.imu.gyro.warmup_dph) * DPH
    n_out = sorted({int(round(t * rate)) for t in np.atleast_1d(t_out_s)})
    rec = {}
    cyc_we = cyc_wn = 0.0
    cyc_n = 0
    period = 0.1
    next_j = 0
    for k in range(1, n_out[-1] + 1):
        t0, t1 = (k - 1) * dt, k * dt
        dv = f_b * dt + ab * dt + np.array([_warm_integral(v, s.imu.accel.warmup_tau_s, s.imu.accel.warmup_form, t0, t1)
                                            for v in aw])
        dth = w_b * dt + gb * dt + np.array([_warm_integral(v, s.imu.gyro.warmup_tau_s, s.imu.gyro.warmup_form, t0, t1)
                                             for v in gw])
        al.step(k, *dth, *dv)
        if al._fine_started and al.state.name in ("FINE", "ALIGNED"):
            cyc_we += al.w_E_c
            cyc_wn += al.w_N_c
            cyc_n += 1
        pub = t1 >= next_j * period - 1e-9
        if pub:
            next_j = math.floor(t1 / period + 1e-9) + 1
        if k in n_out:
            r, p, h = al.attitude()
            azc = al.azimuth_c()
            h_point = h - azc + math.atan2(-al.w_E_c, al.w_N_c)
            h_cyc = h - azc + math.atan2(-cyc_we / cyc_n, cyc_wn / cyc_n) if cyc_n else math.nan
            rec[k] = (r - truth[0], p - truth[1], h - truth[2], h_point - truth[2], h_cyc - truth[2])
        if pub:
            cyc_we = cyc_wn = 0.0
            cyc_n = 0
    ks = [int(round(t * rate)) for t in np.atleast_1d(t_out_s)]
    arr = np.array([rec[k] for k in ks])
    return {"t_s": np.array(ks) * dt, "roll": wrap_pi(arr[:, 0]), "pitch": arr[:, 1], "heading": wrap_pi(arr[:, 2]),
            "heading_point": wrap_pi(arr[:, 3]), "heading_cycle": wrap_pi(arr[:, 4])}


def rk4_loop(*, k, k_b, G, Os, t_f, z0, B, D, t_out_s, h_s):
    """RK4 of the complex loop z' = -k_b u + i Os z + D(t), u' = G z - k u + B(t) from z(t_f) = z0,
    u = 0, step h_s; B, D callables of t (complex). Returns (z, w_E, w_N) at t_out_s (on the grid).

    The state is two Python complex numbers, not a numpy array: the same double-precision
    arithmetic step for step, without numpy's per-call overhead on a 2-vector (about 8 times faster
    over the 1e4-1e5 steps a check takes)."""
    iOs = 1j * Os

    def f(t, z, u):
        return -k_b * u + iOs * z + D(t), G * z - k * u + B(t)

    z, u = complex(z0), 0j
    t = t_f
    h2, h6 = h_s / 2, h_s / 6
    outs = sorted(np.atleast_1d(t_out_s))
    res = []
    for to in outs:
        n = int(round((to - t) / h_s))
        for _ in range(n):
            a1, b1 = f(t, z, u)
            a2, b2 = f(t + h2, z + h2 * a1, u + h2 * b1)
            a3, b3 = f(t + h2, z + h2 * a2, u + h2 * b2)
            a4, b4 = f(t + h_s, z + h_s * a3, u + h_s * b3)
            z = z + h6 * (a1 + 2 * a2 + 2 * a3 + a4)
            u = u + h6 * (b1 + 2 * b2 + 2 * b3 + b4)
            t = t + h_s
        c = -k_b * u
        res.append((z, c.real, -c.imag))
    z, we, wn = (np.array(v) for v in zip(*res))
    return z, we, wn

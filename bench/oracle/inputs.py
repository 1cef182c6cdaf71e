"""The scenario as the oracle's model sees it: everything the predictions and the tolerance need,
in SI, derived once (``inputs_of``).

The sensor errors become the loop's inputs resolved in n (``sensor_terms``: constant bias,
warm-up of either form, scale factor and misalignment on the true specific force and Earth rate,
the DUT's count-weight mismatch); the DUT's sample grid fixes fine start and the averaging start
(``sample_times``); the initial tilt at fine start is the given attitude's or the coarse
alignment's; both axes go into one complex ``Loop`` (bench/oracle/model.py). ``tilt_errors`` and
``jacobian`` map the computed frame's tilt to roll, pitch and heading errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bench.oracle.conventions import (ARCSEC, DEG, DPH, OMEGA_IE, UG, UGPRHZ, dcm_from_euler, euler_from_dcm,
                                      gravity_mps2, misalignment_matrix, rot_small, wrap_pi)
from bench.oracle.model import Loop, m1
from bench.oracle.thermal import dut_compensation_terms, warmup_shape
from bench.scenario import Scenario


@dataclass(frozen=True)
class Inputs:
    """Everything the predictions need, in SI, derived once from a scenario."""

    lat: float
    lat_dut: float
    g: float
    G: float
    rate_hz: float
    dt: float
    k: float
    k_b: float
    w2: float
    t_f: float
    t_a: float
    C: np.ndarray
    truth: tuple[float, float, float]
    L: Loop
    eps_u: tuple  # ((lambda, amplitude), ...) of eps_U(t)
    dut_up_error: float  # Omega (sin L_dut - sin L)
    x0_coarse_sigma: tuple[float, float]
    x0_coarse_bound: tuple[float, float]
    scenario: Scenario = field(repr=False)
    t_cycle_s: float = 0.1
    """The DUT's publish cycle of its control rates (INS_DIAG), s."""


def sensor_terms(s: Scenario, C: np.ndarray, g: float, lat: float):
    """Accelerometer and gyro error inputs resolved in n as {label: (lambda, vector)} lists.

    Includes constant bias, warm-up (both forms), scale factor and misalignment (on the true f
    and omega) and the DUT's count-weight mismatch r = w_dut / w_imu (measured = r x sensed).
    """
    imu, al = s.imu, s.alignment
    f_b = C.T @ np.array([0.0, 0.0, g])
    w_b = C.T @ np.array([0.0, OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)])
    out = {}
    for sensor, unit, vec, r, bias, warm, errs in (
        ("accel", UG, f_b, al.accel_weight_mps / imu.accel_weight_mps, imu.accel.bias_ug, imu.accel.warmup_ug, imu.accel),
        ("gyro", DPH, w_b, al.gyro_weight_arcsec / imu.gyro_weight_arcsec, imu.gyro.bias_dph, imu.gyro.warmup_dph, imu.gyro),
    ):
        M = np.diag(np.asarray(errs.scale_factor_ppm) * 1e-6) + misalignment_matrix(np.asarray(errs.misalignment_arcsec) * ARCSEC)
        const_b = (r * (np.eye(3) + M) - np.eye(3)) @ vec + r * np.asarray(bias) * unit
        terms = [("const", 0.0, C @ const_b)]
        wv = r * np.asarray(warm) * unit
        if np.any(wv):
            if errs.warmup_form != "decay":
                terms.append(("warmup", 0.0, C @ wv))
            sign = 1.0 if errs.warmup_form == "decay" else -1.0
            for lam, coef in warmup_shape(s, sensor):  # e^(-t/tau), or two terms through a thermal lag
                terms.append(("warmup", lam, sign * coef * (C @ wv)))
        if sensor == "accel":
            terms += dut_compensation_terms(s, C)  # alignment.mode = "thermal": minus the DUT's model
        out[sensor] = terms
    return out


def sample_times(s: Scenario) -> tuple[float, float, float, float]:
    """(t_coarse_start, coarse duration, t_fine, t_avg) on the DUT's sample grid (issue 4: the
    DUT counts samples: start ceil(start_s rate), coarse round(coarse_s rate), settle
    round(settle_s rate))."""
    rate = s.imu.rate_hz
    n_a = max(0, math.ceil(s.alignment.start_s * rate - 1e-9))
    n_c = max(1, round(s.alignment.coarse_s * rate)) if s.alignment.initial == "coarse" else 0
    n_s = round(s.alignment.settle_s * rate)
    return n_a / rate, n_c / rate, (n_a + n_c) / rate, (n_a + n_c + n_s) / rate


def inputs_of(s: Scenario, *, t_shift: float = 0.0) -> Inputs:
    """The model of a scenario; ``t_shift`` moves fine start and the averaging start (s)."""
    lat = s.site.latitude_deg * DEG
    lat_dut = s.alignment.latitude_deg * DEG
    g = gravity_mps2(lat, s.site.height_m)
    g_dut = gravity_mps2(lat_dut, s.site.height_m)
    truth = (s.truth.roll_deg * DEG, s.truth.pitch_deg * DEG, s.truth.heading_deg * DEG)
    C = dcm_from_euler(*truth)
    w_c = s.alignment.omega_c_radps
    k = 2.0 * s.alignment.damping * w_c
    k_b = w_c ** 2 / g_dut
    sens = sensor_terms(s, C, g, lat)
    b_up = sum(v[2] for _, lam, v in sens["accel"] if lam == 0.0)
    G = g + b_up
    t_c0, T_c, t_f, t_a = sample_times(s)
    t_f, t_a = t_f + t_shift, t_a + t_shift
    OcL, OsL = OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)

    # initial tilt at fine start
    if s.alignment.initial == "given":
        cg = dcm_from_euler(s.alignment.initial_roll_deg * DEG, s.alignment.initial_pitch_deg * DEG,
                            s.alignment.initial_heading_deg * DEG)
        u = C @ cg[2, :]  # the computed frame's Up axis in n
        phi_e0, phi_n0 = -u[1], u[0]
        sig0 = bnd0 = (0.0, 0.0)
    else:
        def mean_b(axis):
            tot = 0.0
            for _, lam, v in sens["accel"]:
                tot += v[axis] * math.exp(lam * t_c0) * float(m1(lam * T_c))
            return tot
        phi_e0, phi_n0 = -mean_b(1) / G, mean_b(0) / G
        vrw = np.asarray(s.imu.accel.vrw_ugprhz) * UGPRHZ
        gm = np.asarray(s.imu.accel.gm_sigma_ug) * UG
        sig0 = tuple(math.sqrt(float(np.sum((C[row] * vrw) ** 2)) / T_c + float(np.sum((C[row] * gm) ** 2))) / g
                     for row in (1, 0))
        q_v = s.imu.accel_weight_mps
        bnd0 = tuple(float(np.sum(np.abs(C[row]))) * q_v / (g * T_c) for row in (1, 0))

    # both axes in one complex system, the Omega sin L cross-coupling included exactly
    # (bench/oracle/model.py): B = b_N + i b_E, D = (-eps_E) + i (eps_N [+ Omega cos L])
    terms = [(f"accel_{lab}", lam, complex(v[1], v[0]), 0j) for lab, lam, v in sens["accel"]]
    terms += [(f"gyro_{lab}", lam, 0j, complex(-v[0], v[1])) for lab, lam, v in sens["gyro"]]
    terms += [("earth_rate", 0.0, 0j, complex(0.0, OcL))]
    zeta = s.alignment.damping
    # w^2 - k^2/4 = w_c^2 (G/g_dut - zeta^2), written so that it is exactly 0 at zeta = 1, G = g_dut
    q_real = w_c ** 2 * ((G - g_dut) / g_dut + (1.0 - zeta) * (1.0 + zeta))
    L = Loop(terms, k=k, k_b=k_b, G=G, Os=OsL, t_f=t_f, z0=complex(phi_e0, -phi_n0), q_real=q_real)
    eps_u = tuple((lam, v[2]) for _, lam, v in sens["gyro"])
    return Inputs(lat=lat, lat_dut=lat_dut, g=g, G=G, rate_hz=s.imu.rate_hz, dt=1.0 / s.imu.rate_hz, k=k, k_b=k_b,
                  w2=k_b * G, t_f=t_f, t_a=t_a, C=C, truth=truth, L=L, eps_u=eps_u,
                  dut_up_error=OMEGA_IE * (math.sin(lat_dut) - math.sin(lat)), x0_coarse_sigma=sig0,
                  x0_coarse_bound=bnd0, scenario=s, t_cycle_s=diag_cycle_s(s))


def diag_cycle_s(s: Scenario) -> float:
    """The cycle time of the DUT's diagnostic output (control rates) in the scenario's contract."""
    try:
        from dbc.cycles import stream_cycles_ms  # the DBC's numbers without cantools

        return stream_cycles_ms(s.imu.layout)["ins_diag"][0] / 1000.0
    except Exception:  # a contract without the stream: the shipped cycle (docs/architecture.md)
        return 0.1


def tilt_errors(m: Inputs, phi_e, phi_n):
    """(roll, pitch, heading) errors of the tilted computed frame (exact composition)."""
    rot = rot_small(np.asarray(phi_e, float), np.asarray(phi_n, float))
    r, p, h = euler_from_dcm(rot @ m.C)
    r0, p0, h0 = m.truth
    return wrap_pi(r - r0), p - p0, wrap_pi(h - h0)


def jacobian(m: Inputs) -> np.ndarray:
    """d(roll, pitch, heading) / d(phi_E, phi_N) at the truth (central differences, step 1e-6)."""
    d = 1e-6
    cols = []
    for e, n in ((d, 0.0), (0.0, d)):
        hi = np.array(tilt_errors(m, np.array([e]), np.array([n]))).ravel()
        lo = np.array(tilt_errors(m, np.array([-e]), np.array([-n]))).ravel()
        cols.append((hi - lo) / (2 * d))
    return np.array(cols).T  # (3, 2)

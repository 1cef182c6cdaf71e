"""Predictions: the loop's exact solution evaluated for a scenario at given times.

Everything follows from the physics brief (section 3), the wire contract's resolutions and the
scenario; conventions in bench/oracle/conventions.py, t is seconds after IMU power-on. The
computed level frame c of the DUT is tilted by ``phi = (phi_E, phi_N)`` (a physical rotation, n
coordinates: ``C_b_c = Rz(..) (I - [phi x]) C_b_n``) and turned by an azimuth the DUT removes
using its averaged control rates.

The model, per horizontal axis (x = phi_E with v_N; x = -phi_N with v_E), is the paper's loop:
``x' = -k_b v + D``, ``v' = G x - k v + B`` with the accelerometer input B (``b_N``, ``b_E``), the
gyro-like input D (``-eps_E + Omega sin L phi_N`` and ``Omega cos L + eps_N + Omega sin L
phi_E``), ``G = g + b_U`` and the DUT's ``k = 2 zeta w_c``, ``k_b = w_c^2 / g_dut``. Inputs are
constants and exponentials (warm-up), so the solution is exact (bench/oracle/model.py: both axes as
one complex system, the Omega sin L coupling included, in forms finite for every damping):
particular terms ``H(lambda) e^(lambda t)`` (the loop lag is in H) plus the homogeneous transient
from the initial state at fine start (v = 0, tilt = given minus truth, or the coarse alignment's
tilt; bench/oracle/inputs.py). The control rates are ``w_E = x_A' - D_A``, ``w_N = D_B - x_B'``;
the DUT's heading error is ``dh_tilt - atan2(w_E, w_N)`` (instantaneous; once the DUT averages,
from the means of the rates over its publish cycle, as it publishes them) or, averaged from fine
start + settle_s, the same with the window means of the rates plus the computed frame's azimuth
drift during the window ``alpha(t) - mean(alpha)``, ``alpha' = Omega (sin L_dut - sin L) + Omega
cos L phi_E - eps_U``. The derivation is in docs/theory.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.oracle.conventions import OMEGA_IE, wrap_pi
from bench.oracle.inputs import Inputs, inputs_of, jacobian, sample_times, tilt_errors
from bench.oracle.model import Loop, m2
from bench.oracle.modes import kalman_prediction_arrays, ratefit_fit, uses_loop_model
from bench.scenario import Scenario, load_scenario


@dataclass(frozen=True)
class Prediction:
    """The oracle's prediction at the times ``t_s`` (s after power-on); NaN before fine start.

    ``heading_err_rad`` is what the DUT publishes: the averaged heading once the averaging
    window (fine start + settle_s) has begun, the instantaneous one before.
    ``ctrl_rate_*``/``vel_*`` are the loop's control rates and velocities resolved in n (the DUT
    publishes them in its computed frame, turned by its azimuth error).
    """

    t_s: np.ndarray
    roll_err_rad: np.ndarray
    pitch_err_rad: np.ndarray
    heading_err_rad: np.ndarray
    heading_inst_err_rad: np.ndarray
    heading_avg_err_rad: np.ndarray
    averaged: np.ndarray
    phi_e_rad: np.ndarray
    phi_n_rad: np.ndarray
    ctrl_rate_e_radps: np.ndarray
    ctrl_rate_n_radps: np.ndarray
    vel_e_mps: np.ndarray
    vel_n_mps: np.ndarray
    t_fine_start_s: float
    t_avg_start_s: float
    components: dict[str, np.ndarray] = field(default_factory=dict)
    """First-order contributions (they sum to the prediction to first order), e.g.
    ``heading_inst.north_accel_rate``, ``heading_avg.azimuth_drift``, ``roll.standing_tilt``."""
    heading_point_err_rad: np.ndarray | None = None
    """The instantaneous heading from point values of the control rates (``heading_inst_err_rad``
    is what the DUT publishes: from its cycle means once it averages, docs/theory.md section 3)."""


def _cycle_start(m: Inputs, t: np.ndarray) -> np.ndarray:
    """Start of the DUT's publish cycle that ends at t (the control rates' cycle means): the
    previous INS_DIAG publication on the sample grid (the first sample with k dt >= j T), not
    before fine start (the cycle sums restart there)."""
    dt, T = m.dt, m.t_cycle_s
    n = np.round(np.asarray(t, float) * m.rate_hz)
    kp = lambda j: np.ceil((j * T - 1e-9) / dt - 1e-9)  # noqa: E731 - publication sample of multiple j
    j = np.floor(n * dt / T + 1e-9)
    start = np.where(kp(j) >= n, kp(j - 1.0), kp(j))
    return np.maximum(start, round(m.t_f * m.rate_hz)) * dt


def _drift(m: Inputs, ta, te):
    """alpha(t) - mean alpha over [ta, te] (te > ta): (1/tau) int (u - ta) alpha'(u) du."""
    OcL = OMEGA_IE * math.cos(m.lat)
    ta = np.broadcast_to(np.asarray(ta, float), np.shape(te))
    tau = te - ta
    mom_eps_u = np.zeros_like(tau)
    for lam, amp in m.eps_u:
        mom_eps_u = mom_eps_u + amp * np.exp(lam * ta) * tau ** 2 * m2(lam * tau)
    return (m.dut_up_error * tau ** 2 / 2.0 + OcL * m.L.moment_z(ta, te).real - mom_eps_u) / tau


def evaluate(m: Inputs, t: np.ndarray, with_components: bool = False, cycle_shift: float = 0.0) -> dict[str, Any]:
    """Every output of the model at ``t`` (s after power-on) as arrays by name (NaN before fine
    start), with the masks ``on`` (after fine start), ``avg`` (averaging), ``cyc`` (cycle means);
    ``cycle_shift`` moves the DUT's publish cycle with a shifted ``t`` (the timing term)."""
    L = m.L
    on = t >= m.t_f - 1e-12
    te = np.where(on, t, m.t_f)
    z = L.z(te)
    phi_e, phi_n = z.real, -z.imag
    w_e, w_n = L.rates(te)
    roll, pitch, dh = tilt_errors(m, phi_e, phi_n)
    h_point = wrap_pi(dh - np.arctan2(w_e, w_n))
    avg = te > m.t_a + 0.5 * m.dt
    tau = np.where(avg, te - m.t_a, 1.0)
    te_avg = np.where(avg, te, m.t_a + 1.0)
    mean_we, mean_wn = L.mean_rates(np.full_like(te, m.t_a), te_avg)
    drift = np.where(avg, _drift(m, m.t_a, te_avg), 0.0)
    h_avg = wrap_pi(dh - np.arctan2(mean_we, mean_wn) + drift)
    # the instantaneous heading as the DUT publishes it once it averages: the control rates'
    # means over its publish cycle (dut_shim: take_cycle_mean), plus the azimuth change in it
    tc0 = _cycle_start(m, te - cycle_shift) + cycle_shift  # a time shift moves the whole cycle
    cyc = avg & (te - tc0 > 0.5 * m.dt)
    te_c = np.where(cyc, te, tc0 + m.dt)
    cwe, cwn = L.mean_rates(tc0, te_c)
    h_cyc = wrap_pi(dh - np.arctan2(cwe, cwn) + np.where(cyc, _drift(m, tc0, te_c), 0.0))
    h_inst = np.where(cyc, h_cyc, h_point)
    nan = np.nan
    out = {
        "on": on, "avg": avg & on, "cyc": cyc & on, "t_cycle0": tc0,
        "roll": np.where(on, roll, nan), "pitch": np.where(on, pitch, nan),
        "heading_inst": np.where(on, h_inst, nan), "heading_point": np.where(on, h_point, nan),
        "heading_avg": np.where(avg & on, h_avg, nan),
        "phi_e": np.where(on, phi_e, nan), "phi_n": np.where(on, phi_n, nan),
        "w_e": np.where(on, w_e, nan), "w_n": np.where(on, w_n, nan),
        "v_e": np.where(on, w_n / m.k_b, nan), "v_n": np.where(on, -w_e / m.k_b, nan),
        "dh_tilt": dh, "drift": drift, "tau": tau,
    }
    out["heading"] = np.where(avg & on, h_avg, out["heading_inst"])
    if with_components:
        out["components"] = _components(m, te, on, avg & on, tau, drift, dh, cyc & on, tc0)
    return out


def _labels(loop: Loop, prefix: str) -> set[str]:
    """The loop's input labels that start with ``prefix`` (one source group)."""
    return {lab for lab, *_ in loop.terms if lab.startswith(prefix)}


def _components(m, te, on, avg, tau, drift, dh, cyc=None, tc0=None) -> dict[str, np.ndarray]:
    """First-order contributions by source (n-frame tilts and heading parts).

    ``heading_point.*`` are the point values of the control rates, ``heading_inst.*`` what the DUT
    publishes (the cycle means once it averages), ``heading_avg.*`` the means over [t_a, t].
    ``tan_lat_tilt`` is the cross-coupling ``Omega sin L x_B`` in w_E (the particular part; the
    transient's share is in ``transient``).
    """
    L = m.L
    OcL = OMEGA_IE * math.cos(m.lat)
    Os = L.Os
    J = jacobian(m)
    nan = np.nan
    comp: dict[str, np.ndarray] = {}
    groups = {"accel": "accel_", "gyro": "gyro_", "earth_rate": "earth_rate"}
    keys = {"accel": "north_accel_rate", "gyro": "east_gyro", "earth_rate": "earth_rate"}
    if cyc is None:
        cyc = np.zeros(te.shape, bool)
        tc0 = te - 1.0
    ta = np.full_like(te, m.t_a)
    te_avg = np.where(avg, te, m.t_a + 1.0)
    te_c = np.where(cyc, te, tc0 + m.dt)
    tau_c = te_c - tc0

    def win_we0(labels, t0, t1, span):
        """mean over [t0, t1] of the labelled uncoupled particular part of w_E."""
        c = (L.zp0(t1, labels) - L.zp0(t0, labels)) - L.int_D(t0, t1, labels)
        return c.real / span

    def win_wep(t0, t1, span):
        """mean over [t0, t1] of the whole (coupled) particular part of w_E."""
        c = (L.zp(t1) - L.zp(t0)) - 1j * Os * L.int_z(t0, t1, transient=False) - L.int_D(t0, t1)
        return c.real / span

    sums = {"pe": 0.0, "pn": 0.0, "point": 0.0, "inst": 0.0, "avg": 0.0}
    for name, pre in groups.items():
        lab = _labels(L, pre)
        zpg = L.zp0(te, lab)
        pe, pn = zpg.real, -zpg.imag
        for ang, row in (("roll", 0), ("pitch", 1)):
            comp[f"{ang}.{'standing_tilt' if name == 'earth_rate' else name}"] = np.where(on, J[row, 0] * pe + J[row, 1] * pn, nan)
        tilt_h = J[2, 0] * pe + J[2, 1] * pn
        we = (L.zp0(te, lab, order=1) - L.D(te, lab)).real
        wi = np.where(cyc, win_we0(lab, tc0, te_c, tau_c), we)
        wa = win_we0(lab, ta, te_avg, tau)
        comp[f"heading_point.{keys[name]}"] = np.where(on, -we / OcL + tilt_h, nan)
        comp[f"heading_inst.{keys[name]}"] = np.where(on, -wi / OcL + tilt_h, nan)
        comp[f"heading_avg.{keys[name]}"] = np.where(avg, -wa / OcL + tilt_h, nan)
        for key, v in (("pe", pe), ("pn", pn), ("point", we), ("inst", wi), ("avg", wa)):
            sums[key] = sums[key] + v
    # what the Omega sin L cross-coupling adds to the particular solution (the coupled solution
    # minus the sum of the uncoupled parts): mostly tan L phi_N in the heading
    zp = L.zp(te)
    pe, pn = zp.real - sums["pe"], -zp.imag - sums["pn"]
    for ang, row in (("roll", 0), ("pitch", 1)):
        comp[f"{ang}.coupling"] = np.where(on, J[row, 0] * pe + J[row, 1] * pn, nan)
    tilt_h = J[2, 0] * pe + J[2, 1] * pn
    we = (L.zpd(te) - L.D(te)).real + Os * zp.imag
    wi = np.where(cyc, win_wep(tc0, te_c, tau_c), we)
    wa = win_wep(ta, te_avg, tau)
    comp["heading_point.tan_lat_tilt"] = np.where(on, -(we - sums["point"]) / OcL + tilt_h, nan)
    comp["heading_inst.tan_lat_tilt"] = np.where(on, -(wi - sums["inst"]) / OcL + tilt_h, nan)
    comp["heading_avg.tan_lat_tilt"] = np.where(avg, -(wa - sums["avg"]) / OcL + tilt_h, nan)
    zh = L.zh(te)
    he, hn = zh.real, -zh.imag
    tilt_h = J[2, 0] * he + J[2, 1] * hn
    for ang, row in (("roll", 0), ("pitch", 1)):
        comp[f"{ang}.transient"] = np.where(on, J[row, 0] * he + J[row, 1] * hn, nan)
    point = -(L.zhd(te).real + Os * zh.imag) / OcL + tilt_h

    def win_h(t0, t1, span):
        return ((L.zh(t1) - L.zh(t0)).real + Os * L.int_zh(t0, t1).imag) / span

    comp["heading_point.transient"] = np.where(on, point, nan)
    comp["heading_inst.transient"] = np.where(cyc, -win_h(tc0, te_c, tau_c) / OcL + tilt_h, np.where(on, point, nan))
    comp["heading_avg.transient"] = np.where(avg, -win_h(ta, te_avg, tau) / OcL + tilt_h, nan)
    comp["heading_avg.azimuth_drift"] = np.where(avg, drift, nan)
    return comp


def take_rows(obj, idx):
    """``obj`` (a :class:`Prediction` or a tolerance) at the rows ``idx`` of its ``t_s`` (a mask or
    indices): every array along t, in dicts too, indexed; the rest as it is. The oracle is
    evaluated element by element in t, so this is ``predict(s, t_s[idx])`` (or the tolerance's)
    without evaluating it again (tests/bench/test_oracle_rows.py holds it bit for bit)."""
    import dataclasses

    n = np.shape(obj.t_s)

    def cut(v):
        if isinstance(v, np.ndarray) and v.shape == n:
            return v[idx]
        if isinstance(v, dict):
            return {k: cut(x) for k, x in v.items()}
        return v

    return dataclasses.replace(obj, **{f.name: cut(getattr(obj, f.name)) for f in dataclasses.fields(obj)})


def predict(scenario: Scenario | str, t_s) -> Prediction:
    """Predict the DUT's errors at ``t_s`` (seconds after IMU power-on), any shape (1-d out)."""
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    t = np.atleast_1d(np.asarray(t_s, float)).ravel()
    if not uses_loop_model(s):  # alignment.mode = "kalman": the filter's error model (bench/oracle/modes.py)
        return Prediction(t_s=t, **kalman_prediction_arrays(s, t))
    m = inputs_of(s)
    o = evaluate(m, t, with_components=True)
    if s.alignment.mode == "rate-fit":  # the azimuth from the fitted constant parts, not the means
        fit = ratefit_fit(m, s, t)
        h = wrap_pi(o["dh_tilt"] - np.arctan2(fit["a_e"], fit["a_n"]) + o["drift"])
        o["heading_avg"] = np.where(o["avg"], h, np.nan)
        o["heading"] = np.where(o["avg"], h, o["heading_inst"])
    return Prediction(t_s=t, roll_err_rad=o["roll"], pitch_err_rad=o["pitch"], heading_err_rad=o["heading"],
                      heading_inst_err_rad=o["heading_inst"], heading_avg_err_rad=o["heading_avg"], averaged=o["avg"],
                      phi_e_rad=o["phi_e"], phi_n_rad=o["phi_n"], ctrl_rate_e_radps=o["w_e"], ctrl_rate_n_radps=o["w_n"],
                      vel_e_mps=o["v_e"], vel_n_mps=o["v_n"], t_fine_start_s=m.t_f, t_avg_start_s=m.t_a,
                      components=o["components"], heading_point_err_rad=o["heading_point"])


def quasi_static(scenario: Scenario | str, t_s) -> dict[str, np.ndarray]:
    """The closed forms without the loop transient, valid as formulas at any t (even before fine
    start): level parts (``roll.accel``, ``roll.standing_tilt``, ``pitch.accel``, ...) and the
    instantaneous heading parts (``heading.north_accel_rate``, ``heading.east_gyro``,
    ``heading.tan_lat_tilt``, ``heading.earth_rate`` (atan2's second order, ~0)), first order.
    """
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    t = np.atleast_1d(np.asarray(t_s, float)).ravel()
    m = inputs_of(s, t_shift=float(np.min(t)) - sample_times(s)[2] - 1.0)  # fine start before every t
    comp = _components(m, t, np.ones(t.shape, bool), np.zeros(t.shape, bool), np.ones_like(t), np.zeros_like(t), 0.0)
    out = {k: v for k, v in comp.items()
           if not k.startswith(("heading_avg", "heading_point")) and not k.endswith("transient")}
    return {k.replace("heading_inst.", "heading."): v for k, v in out.items()}

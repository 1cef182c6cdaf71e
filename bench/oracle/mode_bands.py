"""The band terms the alignment modes add to the loop's tolerance (bench/oracle/tolerances.py):
``thermal_model`` (mode 'thermal': the reported temperature's resolution and hold) and
``ratefit_terms`` (mode 'rate-fit': the fit's amplification and the temperature's quantisation).
Each takes the tolerance's evaluation context (``c.s``, ``c.t``, ``c.m``, ``c.C``, ``c.J``,
``c.norms``, ``c.wdt``, ``c.tau``, ``c.OcL``, ``c.tanL``); derivations in docs/theory.md section 9.
"""

from __future__ import annotations

import numpy as np

from bench.oracle.conventions import UG
from bench.oracle.modes import ratefit_fit
from bench.oracle.noise import OUTPUTS

__all__ = ["TEMPERATURE_LSB_DEGC", "ratefit_terms", "thermal_model"]


TEMPERATURE_LSB_DEGC = 0.05
"""Resolution of IMU_STATUS.AccelTemp on the wire (the DUT's thermal model sees it quantised)."""


def thermal_model(c) -> dict[str, np.ndarray]:
    """The DUT's thermal compensation (mode 'thermal') from the reported temperature: half an LSB
    of AccelTemp plus the temperature's largest change over one status cycle (the DUT holds the
    last report), times |coefficient|: a bounded accelerometer bias error ``B`` per body axis,
    ``sum_j |C_ij| B_j`` in n. A bias through ``k_b / P`` tilts by at most ``||w^2/P|| B / G`` and
    moves the control rate by at most ``||k_b s/P|| B``; its window mean telescopes (<= twice
    the tilt bound over tau). Zero in the other modes."""
    s, t = c.s, c.t
    th = getattr(s.alignment, "thermal", None)
    zero = {o_: np.zeros_like(t) for o_ in OUTPUTS}
    if getattr(s.alignment, "mode", "fixed-gain") != "thermal" or th is None:
        return zero
    temp = s.imu.temperature
    rate_max = 0.0 if temp is None else abs(temp.accel_stable_degC - temp.ambient_degC) / temp.accel_tau_s
    t_status = 0.1
    try:
        from dbc.cycles import stream_cycles_ms  # the DBC's numbers without cantools

        t_status = stream_cycles_ms(s.imu.layout)["imu_status"][0] / 1000.0
    except Exception:  # pragma: no cover - the shipped contracts have the stream
        pass
    coef = np.abs(np.asarray(th.coefficient_ug_per_degC, float) * th.coefficient_scale) * UG
    B_b = coef * (0.5 * TEMPERATURE_LSB_DEGC + rate_max * t_status)
    B_n = np.abs(c.C) @ B_b
    m, norms, J, f = c.m, c.norms, c.J, 1.0 + c.wdt
    pe = f * norms["lp"] * B_n[1] / m.G  # phi_E from b_N
    pn = f * norms["lp"] * B_n[0] / m.G
    we = f * norms["accel_tilt"] * B_n[1]
    tilt_h = abs(J[2, 0]) * pe + abs(J[2, 1]) * pn
    mean_we = np.minimum(2.0 * pe / c.tau, we)
    return {"roll": abs(J[0, 0]) * pe + abs(J[0, 1]) * pn + 0.0 * t, "pitch": abs(J[1, 0]) * pe + abs(J[1, 1]) * pn + 0.0 * t,
            "heading_inst": we / c.OcL + abs(c.tanL) * pn + tilt_h + 0.0 * t,
            "heading_avg": mean_we / c.OcL + abs(c.tanL) * pn + tilt_h}



def ratefit_terms(c, terms: dict, sig: dict) -> dict:
    """The rate-fit azimuth (docs/theory.md, "rate-fit"): its constant part is ``a = sum g_i W_i``
    over the window's integrated control rates, where the plain mean has ``W_n / tau``; an error
    bounded by ``beta`` in every ``W_i`` moves a by at most ``beta sum |g_i|`` against the mean's
    ``beta / tau``. Every averaged-heading term of the loop (they bound such errors, and the
    random ones' sigmas scale no faster) is multiplied by the amplification ``tau sum |g_i|``
    (>= 1), and ``ratefit_temperature`` adds the reported temperature's quantisation: ``dT_i`` is
    within one LSB (two half-LSB readings), ``|c_E| LSB sum |g_i| / (Omega cos L)``."""
    fit = ratefit_fit(c.m, c.s, c.t)
    amp = np.where(np.isfinite(fit["amplification"]), np.maximum(fit["amplification"], 1.0), 1.0)
    for name in list(terms["heading_avg"]):
        terms["heading_avg"][name] = terms["heading_avg"][name] * amp
    terms["heading_avg"]["ratefit_temperature"] = np.nan_to_num(
        np.abs(fit["c_e"]) * TEMPERATURE_LSB_DEGC * fit["gain"] / c.OcL)
    for o_ in OUTPUTS:
        terms[o_].setdefault("ratefit_temperature", np.zeros_like(c.t))
    sig = {o_: dict(v) for o_, v in sig.items()}
    sig["heading_avg"] = {n: v * amp for n, v in sig["heading_avg"].items()}
    return sig

"""The oracle's limits for a scenario: what error a run can see, what effect the scenario tests,
and where the model is out of its validity (issue 12).

- ``minimum_detectable(s, t, k_sigma)``: per published angle the band's half-width, the sum of
  the bounded tolerance terms plus ``k_sigma`` standard deviations of the random ones (an error
  smaller than that cannot be told from a correct DUT).
- ``effect(s, t)``: the predicted error itself, per angle (signed, estimate minus truth). It is
  what the scenario tests: a DUT that does not show the effect at all (error 0) differs from the
  prediction by ``|effect|``, so a band at least that wide cannot tell it from a correct one.
- ``validity(s, t)``: one-line reasons where the model's own assumptions fail (empty when valid).
"""

from __future__ import annotations

import math

import numpy as np

from bench.oracle.conventions import DEG, OMEGA_IE
from bench.oracle.noise import OUTPUTS
from bench.oracle.prediction import Prediction, predict
from bench.oracle.thresholds import ANGLES, band_parts
from bench.oracle.tolerances import Tolerance, tolerance
from bench.scenario import Scenario, load_scenario

SMALL_ANGLE_LIMIT = 0.05
"""``(1 + |tan L|) |phi|`` above which the tilt model's linearisation is not trusted: its
neglected terms are ``(1 + |tan L|) |phi|^2``, i.e. 5 % of the first-order tan L term there."""


def _scenario(s) -> Scenario:
    return load_scenario(s) if isinstance(s, str) else s


def _published_parts(tol: Tolerance, pred: Prediction) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per published angle (bounded sum, sigma), the heading switching from the instantaneous to
    the averaged output where the DUT averages."""
    out = {o: band_parts(tol, o) for o in OUTPUTS}
    avg = np.asarray(pred.averaged, bool)
    b_h = np.where(avg, out["heading_avg"][0], out["heading_inst"][0])
    s_h = np.where(avg, out["heading_avg"][1], out["heading_inst"][1])
    return {"roll": out["roll"], "pitch": out["pitch"], "heading": (b_h, s_h)}


def _at(s: Scenario, t: np.ndarray, pred: Prediction | None, tol: Tolerance | None, *, need_tol: bool = True):
    """``predict(s, t)`` and ``tolerance(s, t)``, or the caller's own where they were taken at ``t``
    (the same numbers: the oracle is a pure function of the scenario and t)."""
    if pred is None or not np.array_equal(np.asarray(pred.t_s, float), t):
        pred = predict(s, t)
    if need_tol and (tol is None or not np.array_equal(np.asarray(tol.t_s, float), t)):
        tol = tolerance(s, t)
    return pred, tol


def minimum_detectable(scenario, t_s, k_sigma: float = 3.0, *, pred: Prediction | None = None,
                       tol: Tolerance | None = None) -> dict[str, np.ndarray]:
    """Half-width of the band per published angle at ``t_s``: ``sum(bounded) + k_sigma sigma``
    (a heading band never exceeds pi); NaN before fine start. ``pred``, ``tol``: the caller's
    ``predict(s, t_s)`` and ``tolerance(s, t_s)``, if it has them (else computed here)."""
    s = _scenario(scenario)
    t = np.atleast_1d(np.asarray(t_s, float)).ravel()
    pred, tol = _at(s, t, pred, tol)
    on = np.isfinite(pred.roll_err_rad)
    out = {}
    for a, (b, sd) in _published_parts(tol, pred).items():
        v = np.where(on, b + k_sigma * np.nan_to_num(sd), np.nan)
        out[a] = np.minimum(v, math.pi) if a == "heading" else v
    return out


def effect(scenario, t_s, *, pred: Prediction | None = None) -> dict[str, np.ndarray]:
    """The predicted error per published angle at ``t_s`` (signed, rad; NaN before fine start);
    ``pred``: the caller's ``predict(s, t_s)``, if it has it."""
    s = _scenario(scenario)
    p = _at(s, np.atleast_1d(np.asarray(t_s, float)).ravel(), pred, None, need_tol=False)[0]
    return {"roll": p.roll_err_rad, "pitch": p.pitch_err_rad, "heading": p.heading_err_rad}


def _fmt(angle: str, v: float) -> str:
    return f"{v * 1e3:.4g} mrad" if angle.startswith("heading") else f"{v * 1e6:.4g} urad"


def validity(scenario, t_s, *, pred: Prediction | None = None, tol: Tolerance | None = None) -> tuple[str, ...]:
    """Reasons the model is out of its validity at ``t_s`` (empty tuple when valid).

    - the loop has not settled: at the latest time the transient term of an angle's band exceeds
      the effect the scenario predicts there (the prediction is then mostly the start-up
      transient, whose shape the oracle bounds instead of trusting);
    - the small-angle model: ``(1 + |tan L|) |phi| > SMALL_ANGLE_LIMIT`` at some time;
    - the heading is not observable: its band reaches pi (Omega cos L too small for the errors);
    - no finite prediction after fine start.

    ``pred``, ``tol``: the caller's ``predict(s, t_s)`` and ``tolerance(s, t_s)``, if it has them.
    """
    s = _scenario(scenario)
    t = np.atleast_1d(np.asarray(t_s, float)).ravel()
    if t.size == 0:
        return ()
    pred, tol = _at(s, t, pred, tol)
    reasons: list[str] = []
    on = t >= pred.t_fine_start_s - 1e-12
    if not on.any():
        return ()
    for a in ANGLES:
        v = getattr(pred, f"{a}_err_rad")[on]
        w = getattr(tol, f"{a}_rad")[on]
        bad = ~(np.isfinite(v) & np.isfinite(w))
        if bad.any():
            reasons.append(f"{a}: the model gives no finite prediction at t = {t[on][bad][0]:.2f} s")
    if reasons:
        return tuple(reasons)
    i = int(np.argmax(np.where(on, t, -np.inf)))
    tl = float(t[i])
    avg = bool(pred.averaged[i])
    for a, o in (("roll", "roll"), ("pitch", "pitch"), ("heading", "heading_avg" if avg else "heading_inst")):
        tr = float(tol.terms[o]["transient"][i])
        eff = abs(float(getattr(pred, f"{a}_err_rad")[i]))
        if tr > eff and tr > 1e-12:
            reasons.append(f"{a}: the loop has not settled by t = {tl:.2f} s (transient {_fmt(a, tr)} against a "
                           f"predicted {_fmt(a, eff)})")
    lat = s.site.latitude_deg * DEG
    tan_l = abs(math.tan(lat))
    phi = np.abs(pred.phi_e_rad[on]) + np.abs(pred.phi_n_rad[on])
    lin = (1.0 + tan_l) * phi
    j = int(np.argmax(lin))
    if lin[j] > SMALL_ANGLE_LIMIT:
        reasons.append(f"tilt: (1 + |tan L|) |phi| = {lin[j]:.3g} at t = {t[on][j]:.2f} s (L = {s.site.latitude_deg:g} deg, "
                       f"|phi| = {phi[j] * 1e3:.3g} mrad) exceeds {SMALL_ANGLE_LIMIT:g}: the small-angle model is out of its validity")
    wh = tol.heading_rad[on]
    if np.any(wh >= math.pi - 1e-12):
        k = int(np.argmax(wh >= math.pi - 1e-12))
        ocl = OMEGA_IE * math.cos(lat)
        reasons.append(f"heading: the band reaches pi at t = {t[on][k]:.2f} s: the heading is not observable "
                       f"(Omega cos L = {ocl:.3g} rad/s against the errors of this scenario)")
    return tuple(reasons)

"""The verdict: pass, fail or inconclusive, with a stated false-alarm rate.

Every check's band is ``bounded + k sigma`` of the oracle's tolerance, ``k`` from the stated
false-alarm rate (bench/oracle/thresholds.py). Inconclusive when the run is incomplete or the host
fell behind real time (bench/oracle/facts.py), the oracle's model is out of its validity, or
(instead of a pass) no band is narrower than the predicted effect. Derivation and rules:
docs/theory.md, "How a verdict is reached".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from bench.oracle.conventions import wrap_pi
from bench.oracle.facts import RunFacts, cannot_judge, end_short
from bench.oracle.prediction import Prediction, predict, take_rows
from bench.oracle.thresholds import (ANGLES, DISCRIMINATION_FACTOR, FALSE_ALARM_RATE, FINAL_SHARE, TIMELINE_OUTPUTS,
                                     band, band_parts, correlation_time_s, k_for, n_eff, sidak)
from bench.oracle.tolerances import Tolerance, tolerance
from bench.scenario import Scenario, load_scenario

_STATE_NAMES = {0: "wait", 1: "coarse", 2: "fine", 3: "aligned", 4: "fault"}


def _fmt(angle: str, v: float) -> str:
    return f"{v * 1e3:.4f} mrad" if angle.startswith("heading") else f"{v * 1e6:.3f} urad"


@dataclass(frozen=True)
class AngleCheck:
    """One angle's final check: the error, the prediction, the band and its parts, pass or not."""

    angle: str
    error_rad: float
    predicted_rad: float
    tolerance_rad: float
    ok: bool
    k: float = float("nan")
    bounded_rad: float = float("nan")
    sigma_rad: float = float("nan")


@dataclass(frozen=True)
class Verdict:
    """pass / fail / inconclusive with reasons; ``checks`` per angle at the final time."""

    verdict: str
    reasons: tuple[str, ...]
    checks: dict[str, AngleCheck]
    t_final_s: float
    timeline_rows_checked: int = 0
    timeline_rows_outside: dict[str, int] = field(default_factory=dict)
    thresholds: dict[str, Any] = field(default_factory=dict)
    sensitivity: dict[str, Any] = field(default_factory=dict)
    false_alarm_rate: float = FALSE_ALARM_RATE

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"

    @property
    def inconclusive(self) -> bool:
        return self.verdict == "inconclusive"

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "reasons": list(self.reasons), "t_final_s": self.t_final_s,
                "false_alarm_rate": self.false_alarm_rate,
                "checks": {a: {"error_rad": c.error_rad, "predicted_rad": c.predicted_rad, "tolerance_rad": c.tolerance_rad,
                               "k": c.k, "bounded_rad": c.bounded_rad, "sigma_rad": c.sigma_rad, "ok": c.ok}
                           for a, c in self.checks.items()},
                "thresholds": self.thresholds, "sensitivity": self.sensitivity,
                "timeline_rows_checked": self.timeline_rows_checked, "timeline_rows_outside": dict(self.timeline_rows_outside)}


def _final_outputs(pred) -> dict[str, str]:
    """The oracle output behind each headline angle (the published heading: averaged once averaging began)."""
    return {"roll": "roll", "pitch": "pitch", "heading": "heading_avg" if bool(pred.averaged[0]) else "heading_inst"}


def sensitivity(scenario: Scenario | str, t_final_s: float | None = None, *, timeline_judged: bool = True,
                at: tuple[Prediction, Tolerance] | None = None) -> dict[str, Any]:
    """Per angle at ``t_final_s`` (default the scenario's end): the minimum detectable error (the final
    check's band half-width), the predicted effect, and whether the band can tell the effect from zero.
    ``at``: the caller's ``(predict, tolerance)`` at some times; its row at ``t_final_s`` is used
    if it has one (:func:`bench.oracle.prediction.take_rows`), else they are evaluated here."""
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    t = s.t_end_s if t_final_s is None else float(t_final_s)
    tf = np.array([t])
    hit = np.flatnonzero(np.asarray(at[0].t_s, float) == t) if at is not None and _at_times(at, at[0].t_s) else ()
    if len(hit):
        row = slice(int(hit[0]), int(hit[0]) + 1)
        pred, tol = take_rows(at[0], row), take_rows(at[1], row)
    else:
        pred, tol = predict(s, tf), tolerance(s, tf)
    k = k_for(sidak(FALSE_ALARM_RATE * (FINAL_SHARE if timeline_judged else 1.0), len(ANGLES)))
    out = {}
    for a, o in _final_outputs(pred).items():
        p = float(getattr(pred, f"{a}_err_rad")[0])
        mde = float(band(tol, o, k, 0))
        out[a] = {"min_detectable_rad": mde, "predicted_effect_rad": p, "k": k,
                  "discriminates": bool(np.isfinite(p) and np.isfinite(mde) and abs(p) > DISCRIMINATION_FACTOR * mde)}
    return out


def swallow_warning(scenario: Scenario | str, t_final_s: float | None = None, *,
                    sens: dict[str, Any] | None = None) -> str | None:
    """One line when no angle's final band is narrower than its predicted effect: a run can then
    fail but never pass (inconclusive). The verdict's own rule and bands (``sensitivity``);
    ``imu-bench run`` and ``imu-bench oracle`` print it. Per-angle figures: ``sensitivity``
    (``sens``: the caller's ``sensitivity(scenario, t_final_s)``, if it has it)."""
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if sens is None:
        sens = sensitivity(s, t_final_s)
    if any(v["discriminates"] for v in sens.values()):
        return None
    parts = ", ".join(f"{a} {_fmt(a, abs(v['predicted_effect_rad']))} vs {_fmt(a, v['min_detectable_rad'])}"
                      for a, v in sens.items())
    return (f"warning: {s.name}: the band swallows the predicted effect on every angle (effect vs minimum detectable "
            f"error: {parts}); a run can fail but not pass (inconclusive)")


def judge(scenario: Scenario | str, final_errors: Mapping[str, float] | None, timeline: Mapping[str, Any] | None = None,
          alignment_state: str | None = None, t_final_s: float | None = None, *, facts: RunFacts | None = None,
          model_notes: Sequence[str] = (), at_timeline: tuple[Prediction, Tolerance] | None = None) -> Verdict:
    """Judge a run: pass, fail or inconclusive (docs/theory.md, "How a verdict is reached").

    ``final_errors``: ``roll_rad``, ``pitch_rad``, ``heading_rad`` of the last attitude output
    (None: no output at all); ``timeline``: columns ``t_s``, ``roll_err_rad``, ``pitch_err_rad``,
    ``heading_err_rad`` (optional ``heading_inst_err_rad``, ``state``); ``t_final_s``: the time of
    the final errors (default: the timeline's last t, else the scenario's end); ``facts``: the
    run's completeness and timing; ``model_notes``: the oracle's validity notes (any -> inconclusive);
    ``at_timeline``: the caller's ``(predict(s, t), tolerance(s, t))`` at the timeline's ``t_s``, if
    it has them (the same numbers, not evaluated again: :func:`bench.oracle.prediction.take_rows`).
    """
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    fails: list[str] = []
    blocked = cannot_judge(s, facts) + [f"oracle out of its validity: {n}" for n in model_notes]
    has_tl = timeline is not None and len(np.asarray(timeline.get("t_s", [])))
    if t_final_s is None:
        t_final_s = float(np.asarray(timeline["t_s"], float)[-1]) if has_tl else s.t_end_s
    short = end_short(facts)
    if short is not None:
        # on a complete recording the DUT stopped publishing: its failure; otherwise already blocked
        fails.append(short)
    tf = np.array([t_final_s])
    tl_t = np.asarray(timeline["t_s"], float) if has_tl else None
    at = at_timeline if has_tl and at_timeline is not None and _at_times(at_timeline, tl_t) else None
    if at is not None and tl_t[-1] == tf[0]:
        pred, tol = take_rows(at[0], slice(-1, None)), take_rows(at[1], slice(-1, None))
    else:
        pred, tol = predict(s, tf), tolerance(s, tf)
    a_final = FALSE_ALARM_RATE * (FINAL_SHARE if has_tl else 1.0)
    k_final = k_for(sidak(a_final, len(ANGLES)))
    outs = _final_outputs(pred)
    checks: dict[str, AngleCheck] = {}
    thresholds: dict[str, Any] = {"final": {}, "timeline": {}}
    if final_errors is None:
        fails.append("no INS attitude output was received")
        final_errors = {}
    for a in ANGLES:
        o = outs[a]
        bnd, sig = band_parts(tol, o, 0)
        w = float(band(tol, o, k_final, 0))
        thresholds["final"][a] = {"output": o, "k": k_final, "alpha": sidak(a_final, len(ANGLES)), "band_rad": w,
                                  "bounded_rad": float(bnd), "sigma_rad": float(sig)}
        e = final_errors.get(f"{a}_rad") if final_errors else None
        p = float(getattr(pred, f"{a}_err_rad")[0])
        extra = dict(k=k_final, bounded_rad=float(bnd), sigma_rad=float(sig))
        if e is None or not np.isfinite(e):
            checks[a] = AngleCheck(a, float("nan"), p, w, False, **extra)
            if final_errors:
                fails.append(f"{a}: no estimate (error is {e!r})")
            continue
        e = float(e)
        if not np.isfinite(p):
            checks[a] = AngleCheck(a, e, p, w, False, **extra)
            fails.append(f"{a}: no prediction at t = {t_final_s:.2f} s (before fine start {pred.t_fine_start_s:.2f} s)")
            continue
        dev = float(wrap_pi(e - p)) if a == "heading" else e - p
        ok = abs(dev) <= w
        checks[a] = AngleCheck(a, e, p, w, ok, **extra)
        if not ok:
            fails.append(f"{a}: error {_fmt(a, e)} is outside the predicted {_fmt(a, p)} +/- {_fmt(a, w)} "
                         f"at t = {t_final_s:.2f} s (off by {abs(dev) / w:.1f} x the band, k = {k_final:.2f})")
    acc = s.run.accuracy
    if acc is not None:
        for a, lim in (("roll", acc.level_urad), ("pitch", acc.level_urad), ("heading", acc.heading_mrad)):
            if lim is None:
                continue
            lim_rad = lim * (1e-3 if a == "heading" else 1e-6)
            c = checks[a]
            if np.isfinite(c.predicted_rad) and abs(c.predicted_rad) > lim_rad:
                fails.append(f"{a}: the predicted error {_fmt(a, c.predicted_rad)} already exceeds the requested "
                             f"accuracy {_fmt(a, lim_rad)} (run.accuracy)")
            if np.isfinite(c.error_rad) and abs(c.error_rad) > lim_rad:
                fails.append(f"{a}: |error| {_fmt(a, abs(c.error_rad))} exceeds the requested accuracy {_fmt(a, lim_rad)}")
    t_aligned = _t_aligned_on_grid(s)
    expected = "aligned" if t_final_s >= t_aligned - 1e-9 else "fine"
    if alignment_state is not None and str(alignment_state).lower() != expected:
        fails.append(f"alignment state is {alignment_state!r} at t = {t_final_s:.2f} s, expected {expected!r}")
    rows, outside = _judge_timeline(s, timeline, pred.t_avg_start_s, thresholds, fails, at) if has_tl else (0, {})
    sens = {}
    for a in ANGLES:
        c = checks[a]
        sens[a] = {"min_detectable_rad": c.tolerance_rad, "predicted_effect_rad": c.predicted_rad,
                   "discriminates": bool(np.isfinite(c.predicted_rad) and np.isfinite(c.tolerance_rad)
                                         and abs(c.predicted_rad) > DISCRIMINATION_FACTOR * c.tolerance_rad)}
    blind = None
    if not any(v["discriminates"] for v in sens.values()):
        blind = ("the scenario cannot discriminate: on every angle the band is wider than the predicted effect ("
                 + ", ".join(f"{a} {_fmt(a, abs(v['predicted_effect_rad']))} vs {_fmt(a, v['min_detectable_rad'])}"
                             for a, v in sens.items()) + "); a DUT showing no effect at all would pass too")
    if blocked:
        # every reason the bench cannot judge, then what would have failed (not judged)
        verdict = "inconclusive"
        reasons = blocked + ([blind] if blind else []) + [f"(not judged) {r}" for r in fails]
    elif fails:
        verdict, reasons = "fail", fails
    elif blind:
        verdict, reasons = "inconclusive", [blind]
    else:
        verdict, reasons = "pass", []
    return Verdict(verdict=verdict, reasons=tuple(reasons), checks=checks, t_final_s=float(t_final_s),
                   timeline_rows_checked=rows, timeline_rows_outside=outside, thresholds=thresholds, sensitivity=sens)


def _t_aligned_on_grid(s: Scenario) -> float:
    """When the DUT reports ALIGNED, on its sample grid (it counts samples: start ceil(start_s rate),
    coarse round(coarse_s rate), fine round(fine_s rate))."""
    rate = s.imu.rate_hz
    n_a = max(0, math.ceil(s.alignment.start_s * rate - 1e-9))
    n_c = max(1, round(s.alignment.coarse_s * rate)) if s.alignment.initial == "coarse" else 0
    return (n_a + n_c + round(s.alignment.fine_s * rate)) / rate


def _at_times(at, t) -> bool:
    return all(np.shape(x.t_s) == np.shape(t) and np.array_equal(np.asarray(x.t_s, float), t) for x in at)


def _judge_timeline(s: Scenario, timeline, t_avg_start_s: float, thresholds: dict, fails: list[str], at=None):
    t = np.asarray(timeline["t_s"], float)
    settled = t > t_avg_start_s + 0.5 / s.imu.rate_hz
    if not settled.any():
        return 0, {}
    ts = t[settled]
    if at is not None:  # the caller's, at these very times
        pr, tl = take_rows(at[0], settled), take_rows(at[1], settled)
    else:
        pr = predict(s, ts)
        tl = tolerance(s, ts)
    rows = int(settled.sum())
    spacing = float(np.median(np.diff(ts))) if rows > 1 else 1.0 / s.imu.rate_hz
    present = [(a, col) for a, col in TIMELINE_OUTPUTS if col in timeline]
    a_out = sidak(FALSE_ALARM_RATE * (1.0 - FINAL_SHARE), len(TIMELINE_OUTPUTS))
    outside: dict[str, int] = {}
    for a, col in present:
        o = {"heading": "heading_avg"}.get(a, a)
        pv = {"roll": pr.roll_err_rad, "pitch": pr.pitch_err_rad, "heading": pr.heading_err_rad,
              "heading_inst": pr.heading_inst_err_rad}[a]
        ev = np.asarray(timeline[col], float)[settled]
        fin = np.isfinite(ev)
        n_rows = int(fin.sum())
        span = float(ts[fin][-1] - ts[fin][0]) if n_rows > 1 else 0.0
        corr = correlation_time_s(s, o, spacing)
        n, k = n_eff(a_out, n_rows, span, corr)
        tv = band(tl, o, k)
        thresholds["timeline"][a] = {"output": o, "rows": n_rows, "span_s": span, "correlation_time_s": corr,
                                     "n_eff": n, "alpha": a_out, "k": k, "band_final_rad": float(tv[-1])}
        dev = wrap_pi(ev - pv) if a.startswith("heading") else ev - pv
        bad = fin & ~(np.abs(dev) <= tv)
        outside[a] = int(bad.sum())
        if bad.any():
            i = int(np.argmax(np.where(bad, np.abs(dev) / tv, -1.0)))
            fails.append(f"{a}: {outside[a]} of {n_rows} settled timeline rows outside the band (k = {k:.2f}, "
                         f"N_eff {n:.0f}); worst at t = {ts[i]:.2f} s: error {_fmt(a, ev[i])}, predicted "
                         f"{_fmt(a, pv[i])} +/- {_fmt(a, tv[i])}")
    if "state" in timeline:
        st = np.asarray(timeline["state"], dtype=object)[settled]
        names = np.array([_STATE_NAMES.get(x, str(x)) if not isinstance(x, str) else x.lower() for x in st])
        badst = ~np.isin(names, ("fine", "aligned", "2", "3"))
        if badst.any():
            i = int(np.argmax(badst))
            fails.append(f"state {str(names[i])!r} at t = {ts[i]:.2f} s after the loop had settled "
                         f"({int(badst.sum())} rows not FINE/ALIGNED)")
    return rows, outside

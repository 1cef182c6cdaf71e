"""`imu-bench oracle SCENARIO [--at T ...] [--json] [--terms]`: predictions and tolerances, no run."""

from __future__ import annotations

import argparse
import json
import math
import sys

NAME = "oracle"
HELP = "print the oracle's predicted errors and derived tolerances for a scenario (nothing is run)"


def _time(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--at must be a time in s after power-on, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f"--at must be a time >= 0 s after power-on, got {text!r}")
    return v


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario file (TOML) or the name of a shipped scenario")
    p.add_argument("--at", type=_time, nargs="+", metavar="T",
                   help="times in s after IMU power-on (default: a few points from fine start to the end)")
    p.add_argument("--json", action="store_true", help="print JSON (radians) instead of the table")
    p.add_argument("--terms", action="store_true", help="also print every tolerance term (bounded ones, and sigmas)")


def default_times(scenario) -> list[float]:
    """The first averaged output, 30 s and 60 s later, the middle and the end of the run."""
    from bench import oracle

    t_a = oracle.sample_times(scenario)[3]
    dt = 1.0 / scenario.imu.rate_hz
    cands = [t_a + dt, t_a + 30.0, t_a + 60.0, 0.5 * (t_a + scenario.t_end_s), scenario.t_end_s]
    out: list[float] = []
    for t in cands:
        if t <= scenario.t_end_s + 1e-9 and all(abs(t - u) > 1e-6 for u in out):
            out.append(round(t, 6))
    return out


def run(args) -> int:
    import numpy as np

    from bench import oracle
    from bench.scenario import load_scenario

    s = load_scenario(args.scenario)
    times = sorted(args.at) if args.at else default_times(s)
    t = np.array(times, float)
    p = oracle.predict(s, t)
    tol = oracle.tolerance(s, t)
    mde = oracle.minimum_detectable(s, t, tol.confidence_sigma, pred=p, tol=tol)  # the same numbers, not computed again
    eff = oracle.effect(s, t, pred=p)
    # the scenario as loaded: does its band swallow its own effect at the end, is the model valid there
    # the verdict's own rule and bands: every angle swallowed (a run cannot pass), else the heading
    # alone (what every shipped scenario tests: a DUT without the heading effect would pass too)
    sens = oracle.sensitivity(s, s.t_end_s, at=(p, tol))  # its row at the end, if t has one
    warn = oracle.swallow_warning(s, s.t_end_s, sens=sens)
    if warn is None and not sens["heading"]["discriminates"]:
        h = sens["heading"]
        warn = (f"warning: {s.name}: at t = {s.t_end_s:.2f} s the heading band +/- {h['min_detectable_rad'] * 1e3:.4g} mrad "
                f"(k = {h['k']:.2f}) swallows the predicted effect {abs(h['predicted_effect_rad']) * 1e3:.4g} mrad: "
                f"this scenario cannot tell a correct DUT from one without the heading effect")
    invalid = oracle.validity(s, sorted(set(times) | {s.t_end_s}), pred=p, tol=tol)  # reused where t is the same
    if warn:
        print(warn, file=sys.stderr)
    for r in invalid:
        print(f"warning: {s.name}: the model is out of its validity: {r}", file=sys.stderr)
    if args.json:
        doc = {"scenario": s.name, "t_fine_start_s": p.t_fine_start_s, "t_avg_start_s": p.t_avg_start_s,
               "t_end_s": s.t_end_s, "confidence_sigma": tol.confidence_sigma, "validity": list(invalid),
               "band_swallows_effect": warn is not None, "rows": []}
        for i, ti in enumerate(t):
            row = {"t_s": float(ti), "averaged": bool(p.averaged[i])}
            for a in ("roll", "pitch", "heading", "heading_inst"):
                row[f"pred_{a}_err_rad"] = _num(getattr(p, f"{a}_err_rad")[i])
                row[f"tol_{a}_rad"] = _num(getattr(tol, f"{a}_rad")[i])
            for a in ("roll", "pitch", "heading"):
                row[f"min_detectable_{a}_rad"] = _num(mde[a][i])
                row[f"effect_{a}_rad"] = _num(eff[a][i])
            if args.terms:
                row["terms"] = {o: {n: _num(v[i]) for n, v in tol.terms[o].items()} for o in tol.terms}
            doc["rows"].append(row)
        print(json.dumps(doc, indent=2))
        return 0
    print(f"scenario {s.name}: fine start {p.t_fine_start_s:.2f} s, heading averaged from {p.t_avg_start_s:.2f} s, "
          f"end {s.t_end_s:.2f} s, latitude {s.site.latitude_deg:g} deg (DUT {s.alignment.latitude_deg:g})")
    print(f"prediction +/- tolerance (bounded terms + {tol.confidence_sigma:g} sigma); errors are estimate minus truth")
    print(f"{'t [s]':>9s} {'heading':>8s} {'roll [urad]':>20s} {'pitch [urad]':>20s} {'heading [mrad]':>20s} "
          f"{'inst. heading [mrad]':>22s}")
    for i, ti in enumerate(t):
        kind = "averaged" if p.averaged[i] else ("inst." if math.isfinite(p.roll_err_rad[i]) else "-")
        print(f"{ti:9.2f} {kind:>8s} {_pm(p.roll_err_rad[i], tol.roll_rad[i], 1e6):>20s} "
              f"{_pm(p.pitch_err_rad[i], tol.pitch_rad[i], 1e6):>20s} {_pm(p.heading_err_rad[i], tol.heading_rad[i], 1e3):>20s} "
              f"{_pm(p.heading_inst_err_rad[i], tol.heading_inst_rad[i], 1e3):>22s}")
    print(f"sensitivity ({tol.confidence_sigma:g} sigma): minimum detectable error (the band's half-width) next to "
          f"the predicted effect |error| it tests")
    print(f"{'t [s]':>9s} {'roll [urad]':>24s} {'pitch [urad]':>24s} {'heading [mrad]':>24s}")
    for i, ti in enumerate(t):
        cells = [_sens(mde[a][i], eff[a][i], 1e3 if a == "heading" else 1e6) for a in ("roll", "pitch", "heading")]
        print(f"{ti:9.2f} " + " ".join(f"{c:>24s}" for c in cells))
    if args.terms:
        for i, ti in enumerate(t):
            print(f"tolerance terms at t = {ti:.2f} s (urad for roll/pitch, mrad for heading; sigma_* are 1 sigma):")
            for o, terms in tol.terms.items():
                scale = 1e3 if o.startswith("heading") else 1e6
                parts = ", ".join(f"{n} {v[i] * scale:.4g}" for n, v in terms.items() if np.isfinite(v[i]) and v[i] != 0.0)
                print(f"  {o}: {parts or 'all zero'}")
    return 0


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _sens(mde: float, eff: float, scale: float) -> str:
    if not (math.isfinite(mde) and math.isfinite(eff)):
        return "n/a"
    return f"{mde * scale:.4g} vs {abs(eff) * scale:.4g}"


def _pm(v: float, w: float, scale: float) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v * scale:9.4f} +/- {w * scale:.4f}"

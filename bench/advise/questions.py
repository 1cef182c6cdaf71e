"""The inverse oracle: the settings of a scenario that make a correct DUT meet an accuracy spec.

A spec is met when, at the end of the alignment (``start_s + coarse_s + fine_s``; precisely the
run's last attitude output, which the final check judges), every specified angle's **predicted error plus its band** is within it:
``|predicted| + band <= spec``. The band is the one the bench judges the final check with
(``oracle.sensitivity``: bounded terms + k sigma, k from the false-alarm rate), so a run of a
correct DUT at an advised setting meets the spec whatever its noise, at the stated false-alarm
rate; ``|predicted|`` alone would be met by the model but not by every run.

Four questions, each varying one setting with every other held at the scenario's value
(:func:`advise`): the earliest alignment start, the largest accelerometer warm-up amplitude (the
scenario's pattern of axes and signs scaled), the acceptable accelerometer warm-up time constants
for the scenario's amplitude, and the shortest fine alignment. Each is a scan of a stated horizon
and a bracketing root finder (bench/advise/solve.py). Derivation and limits: docs/theory.md,
"The inverse problem".
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench import oracle
from bench.advise.solve import Interval, Region, horizon_grid, solve
from bench.errors import BenchError, InputError
from bench.scenario import Scenario, load_scenario, override

SCAN_POINTS = 32
"""Grid points per question before the root finder narrows each sign change."""
ASSUMPTION = ("the oracle's linear error model (closed forms of the loop, lag and transient included), every other "
              "setting as in the scenario; the spec holds with the band: |predicted| + band <= spec at the end of "
              "alignment, the band being the bench's own final check (bounded terms + k sigma)")
_TERM_NAMES = {
    "north_accel_rate": "North accelerometer rate (warm-up; acts as an East gyro drift)",
    "east_gyro": "East gyro term",
    "tan_lat_tilt": "tan L x tilt (East accelerometer bias and standing tilt)",
    "earth_rate": "Earth-rate second order",
    "transient": "loop transient",
    "azimuth_drift": "azimuth drift (the DUT's latitude, vertical gyro)",
    "accel": "accelerometer bias / g",
    "gyro": "gyro term",
    "standing_tilt": "the loop's standing tilt",
    "coupling": "Omega sin L coupling",
}


class SpecUnattainable(BenchError):
    """No setting in the horizon searched meets the spec (exit status 1): a bad question, not a bad input."""

    exit_status = 1


@dataclass(frozen=True)
class Spec:
    """Accuracy to meet at the end of alignment: heading, and optionally roll and pitch (level)."""

    heading_rad: float
    level_rad: float | None = None

    def __post_init__(self):
        for name, v in (("heading spec", self.heading_rad), ("level spec", self.level_rad)):
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise InputError(f"{name} must be a number > 0 rad, got {v!r}")

    def limits(self) -> dict[str, float]:
        out = {"heading": self.heading_rad}
        if self.level_rad is not None:
            out.update(roll=self.level_rad, pitch=self.level_rad)
        return out


@functools.lru_cache(maxsize=None)
def _attitude_cycle_s(layout: str) -> float:
    from dbc.cycles import stream_cycles_ms  # the DBC's numbers without cantools

    return stream_cycles_ms(layout)["ins_attitude"][0] / 1000.0


def final_output_s(s: Scenario) -> float:
    """The time of the run's last attitude output, which the final check judges: the DUT publishes
    at the first sample k with ``k dt >= j T`` (T the contract's attitude cycle), the run's last
    sample is ``round(t_end rate)``; so 52.6 s for an alignment that ends at 52.69 s."""
    rate = float(s.imu.rate_hz)
    n = round(s.t_end_s * rate)
    T = _attitude_cycle_s(s.imu.layout)
    j = math.floor(n / rate / T + 1e-9)
    while j > 0 and math.ceil((j * T - 1e-9) * rate - 1e-9) > n:
        j -= 1
    return math.ceil((j * T - 1e-9) * rate - 1e-9) / rate


def judged(s: Scenario) -> dict[str, tuple[float, float]]:
    """Per angle (predicted error, band) of the final check: at the run's last attitude output."""
    sens = oracle.sensitivity(s, final_output_s(s))
    return {a: (float(v["predicted_effect_rad"]), float(v["min_detectable_rad"])) for a, v in sens.items()}


def excess(j: dict[str, tuple[float, float]], spec: Spec) -> float:
    """``max_angle (|predicted| + band) / spec - 1``: <= 0 where the spec is met (NaN: not met)."""
    worst = -math.inf
    for a, lim in spec.limits().items():
        p, b = j[a]
        v = (abs(p) + b) / lim - 1.0
        worst = max(worst, v if math.isfinite(v) else math.inf)
    return worst


def _fmt(angle: str, v: float) -> str:
    return f"{v * 1e3:.4g} mrad" if angle.startswith("heading") else f"{v * 1e6:.4g} urad"


def limiting_term(s: Scenario, spec: Spec) -> str:
    """One clause naming what keeps ``s`` from the spec: the worst angle, its prediction and band,
    and its largest term (a prediction component, or the band's largest term when the band dominates)."""
    t = np.array([final_output_s(s)])
    j = judged(s)
    a = max(spec.limits(), key=lambda k: (abs(j[k][0]) + j[k][1]) / spec.limits()[k])
    p, b = j[a]
    pred = oracle.predict(s, t)
    head = f"{a} {_fmt(a, p)} + band {_fmt(a, b)} against {_fmt(a, spec.limits()[a])}"
    if b >= abs(p):
        tol = oracle.tolerance(s, t)
        out = ("heading_avg" if bool(pred.averaged[0]) else "heading_inst") if a == "heading" else a
        name, v = max(((n, float(x[0])) for n, x in tol.terms[out].items() if np.isfinite(x[0])), key=lambda kv: abs(kv[1]))
        return f"{head}: the band is the limit (its largest term: {name} {_fmt(a, v)})"
    prefix = (("heading_avg." if bool(pred.averaged[0]) else "heading_inst.") if a == "heading" else f"{a}.")
    comps = {k[len(prefix):]: float(v[0]) for k, v in pred.components.items() if k.startswith(prefix) and np.isfinite(v[0])}
    name, v = max(comps.items(), key=lambda kv: abs(kv[1]))
    what = _TERM_NAMES.get(name, name)
    if name == "east_gyro" and s.imu.gyro.bias_dph[0] != 0.0:
        what += " (a constant East gyro bias: it does not decay)"
    return f"{head}: the largest term is the {what}, {_fmt(a, v)}"


@dataclass(frozen=True)
class Answer:
    """One question's answer: ``value`` (None: none in the horizon) of ``setting`` and the region."""

    question: str
    setting: str
    unit: str
    kind: str
    scenario_value: float
    value: float | None
    region: Region
    at_answer: dict[str, dict[str, float]] | None
    at_scenario: dict[str, dict[str, float]]
    note: str
    limiting: str | None = None
    other: float | None = None
    """time constant: the shortest acceptable time constant above the error's peak (``value`` is the
    longest below it); start and fine: where the spec stops holding again (None: not in the horizon)."""

    def to_dict(self) -> dict[str, Any]:
        r = self.region
        return {"question": self.question, "setting": self.setting, "unit": self.unit, "kind": self.kind,
                "value": self.value, "other_value": self.other, "scenario_value": self.scenario_value,
                "at_answer": self.at_answer, "at_scenario": self.at_scenario, "note": self.note,
                "limiting": self.limiting,
                "horizon": [r.lo, r.hi], "monotone": r.monotone, "evaluations": r.evaluations,
                "intervals_met": [[i.lo, i.hi] for i in r.intervals],
                "scan": {"x": [float(v) for v in r.x], "excess": [float(v) if math.isfinite(v) else None for v in r.g]}}


def _state(j: dict[str, tuple[float, float]], spec: Spec) -> dict[str, dict[str, float]]:
    return {a: {"predicted_rad": j[a][0], "band_rad": j[a][1], "spec_rad": lim,
                "margin_rad": lim - abs(j[a][0]) - j[a][1]} for a, lim in spec.limits().items()}


class Question:
    """One setting to vary: ``key`` (a dotted scenario key), how a value maps to the scenario."""

    def __init__(self, s: Scenario, spec: Spec, name: str, key: str, unit: str, kind: str, current: float, to_value=None):
        self.s, self.spec, self.name, self.key, self.unit, self.kind = s, spec, name, key, unit, kind
        self.current = float(current)
        self.to_value = to_value or (lambda x: float(x))
        self.cache: dict[float, dict[str, tuple[float, float]]] = {}

    def scenario(self, x: float) -> Scenario:
        return override(self.s, {self.key: self.to_value(x), "run.duration_s": None})

    def judged(self, x: float) -> dict[str, tuple[float, float]]:
        x = float(x)
        if x not in self.cache:
            self.cache[x] = judged(self.scenario(x))
        return self.cache[x]

    def g(self, x: float) -> float:
        return excess(self.judged(x), self.spec)

    def answer(self, grid, pick) -> Answer:
        region = solve(self.g, grid, xtol_rel=1e-4, xtol_abs=1e-3 if self.unit == "s" else 1e-4)
        value, other, note = pick(region)
        limiting = None
        if value is None and (other is None or self.kind != "longest"):
            probe = region.hi if self.kind in ("earliest", "shortest") else region.lo
            limiting = limiting_term(self.scenario(probe), self.spec)
        at = _state(self.judged(value), self.spec) if value is not None else None
        mono = {"no": "not monotone"}.get(region.monotone, f"monotone ({region.monotone})")
        note = (f"{note}; searched {region.lo:.6g}-{region.hi:.6g} {self.unit} ({region.x.size} points, {mono}, "
                f"{region.evaluations} evaluations)")
        return Answer(self.name, self.key, self.unit, self.kind, self.current, value, region, at,
                      _state(self.judged(self.current), self.spec), note, limiting, other)


def _first_from_start(region: Region) -> Interval | None:
    iv = region.intervals
    return iv[0] if iv and not iv[0].lo_edge else None


def _last_to_end(region: Region) -> Interval | None:
    iv = region.intervals
    return iv[-1] if iv and not iv[-1].hi_edge else None


def _windows(region: Region, keep: Interval | None) -> str:
    rest = [i for i in region.intervals if i is not keep]
    return "".join(f"; also met on {i.lo:.4g}-{i.hi:.4g} (a window, not a bound)" for i in rest)


def _earliest(region: Region):
    """The first interval's start; ``other`` its end when the spec stops holding again inside the horizon."""
    if not region.intervals:
        return None, None, "not met anywhere in the horizon"
    first = region.intervals[0]
    note = "met from the start of the horizon" if not first.lo_edge else "met from here"
    note += f" until {first.hi:.6g} only" if first.hi_edge else " to the end of the horizon"
    return first.lo, (first.hi if first.hi_edge else None), note + _windows(region, first)


def _largest(region: Region):
    first = _first_from_start(region)
    if first is None:
        return None, None, "not met even without the setting's contribution" + _windows(region, None)
    note = "met up to here from zero" if first.hi_edge else "met over the whole horizon (the bound lies beyond it)"
    return first.hi, None, note + _windows(region, first)


def _tau_sides(region: Region):
    first, last = _first_from_start(region), _last_to_end(region)
    if first is not None and last is first:
        return first.hi, first.lo, "met over the whole horizon"
    lo = first.hi if first is not None else None
    hi = last.lo if last is not None else None
    if lo is None and hi is None:
        return None, None, "not met at either end of the horizon" + _windows(region, None)
    note = ("the warm-up's heading error is largest for a time constant near the alignment window and falls on "
            "both sides: acceptable up to the first value or from the second on")
    keep = [i for i in (first, last) if i is not None]
    rest = [i for i in region.intervals if i not in keep]
    return lo, hi, note + "".join(f"; also met on {i.lo:.4g}-{i.hi:.4g}" for i in rest)


def _warmup_shape(s: Scenario) -> tuple[float, np.ndarray]:
    """(amplitude, pattern): the largest horizontal |warm-up| (ug) and the vector divided by it;
    the paper's (1, 1, 0) when the scenario has no accelerometer warm-up."""
    w = np.asarray(s.imu.accel.warmup_ug, float)
    a0 = float(np.max(np.abs(w[:2])))
    return (a0, w / a0) if a0 > 0.0 else (0.0, np.array([1.0, 1.0, 0.0]))


def _warm_taus(s: Scenario) -> list[float]:
    out = []
    if np.any(np.asarray(s.imu.accel.warmup_ug)):
        out.append(s.imu.accel.warmup_tau_s)
    if np.any(np.asarray(s.imu.gyro.warmup_dph)):
        out.append(s.imu.gyro.warmup_tau_s)
    return out


@dataclass(frozen=True)
class Advice:
    scenario: Scenario
    spec: Spec
    start: Answer
    amplitude: Answer
    time_constant: Answer | None
    fine: Answer

    @property
    def answers(self) -> tuple[Answer, ...]:
        return tuple(a for a in (self.start, self.amplitude, self.time_constant, self.fine) if a is not None)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario.name, "spec": {"heading_rad": self.spec.heading_rad, "level_rad": self.spec.level_rad},
                "judged_at": "end of alignment: start_s + coarse_s + fine_s", "criterion": "|predicted| + band <= spec",
                "assumption": ASSUMPTION, "answers": {a.question: a.to_dict() for a in self.answers},
                "unattainable": unattainable_line(self)}


QUESTIONS = ("start", "amplitude", "time_constant", "fine")


def answer(scenario: Scenario | str, spec: Spec, question: str, *, scan_points: int = SCAN_POINTS) -> Answer | None:
    """One of ``QUESTIONS`` for ``scenario`` (None: the time constant of a scenario without an
    accelerometer warm-up). Horizons: start and fine alignment up to max(3600 s, 10 x the longest
    warm-up time constant); amplitude up to max(1000 ug, 10 x the scenario's); time constant
    1 s to max(36000 s, 100 x the scenario's)."""
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    al, acc = s.alignment, s.imu.accel
    n = int(scan_points)
    h_t = max(3600.0, 10.0 * max(_warm_taus(s), default=0.0))
    a0, shape = _warmup_shape(s)
    if question == "start":
        q = Question(s, spec, "start", "alignment.start_s", "s", "earliest", al.start_s)
        return q.answer(horizon_grid(0.0, max(h_t, al.start_s), n, geometric_from=1.0), _earliest)
    if question == "amplitude":
        q = Question(s, spec, "amplitude", "imu.accel.warmup_ug", "ug", "largest", a0,
                     to_value=lambda x: [float(v) for v in shape * x])
        h_a = max(1000.0, 10.0 * a0)
        return q.answer(horizon_grid(0.0, h_a, n, geometric_from=h_a / 1000.0), _largest)
    if question == "time_constant":
        if a0 == 0.0:
            return None
        key = "imu.temperature.accel_tau_s" if s.imu.temperature is not None else "imu.accel.warmup_tau_s"
        q = Question(s, spec, "time_constant", key, "s", "longest", acc.warmup_tau_s)
        return q.answer(horizon_grid(1.0, max(36000.0, 100.0 * acc.warmup_tau_s), n, geometric_from=1.0), _tau_sides)
    if question == "fine":
        q = Question(s, spec, "fine", "alignment.fine_s", "s", "shortest", al.fine_s)
        lo_f = max(al.settle_s + 1.0, 1.0)
        return q.answer(horizon_grid(lo_f, max(h_t, al.fine_s), n, geometric_from=lo_f), _earliest)
    raise ValueError(f"question must be one of {', '.join(QUESTIONS)}, got {question!r}")


def advise(scenario: Scenario | str, spec: Spec, *, scan_points: int = SCAN_POINTS) -> Advice:
    """Answer the four questions for ``scenario`` (see the module docstring and :func:`answer`);
    never raises for a spec it cannot meet (see :func:`unattainable_line`)."""
    s = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return Advice(s, spec, *(answer(s, spec, q, scan_points=scan_points) for q in QUESTIONS))


def unattainable_line(adv: Advice) -> str | None:
    """One line when no alignment start in the horizon meets the spec (the headline question), else None."""
    a = adv.start
    if a.value is not None:
        return None
    return (f"spec not attainable: no alignment start in {a.region.lo:g}-{a.region.hi:g} s after power-on meets "
            f"{_spec_text(adv.spec)} at the end of alignment (with the band); at {a.region.hi:g} s: {a.limiting}")


def _spec_text(spec: Spec) -> str:
    t = f"|heading| <= {spec.heading_rad * 1e3:g} mrad"
    return t + (f", |roll|, |pitch| <= {spec.level_rad * 1e6:g} urad" if spec.level_rad is not None else "")


def _worst(state: dict[str, dict[str, float]] | None) -> str:
    if not state:
        return ""
    a = min(state, key=lambda k: state[k]["margin_rad"] / state[k]["spec_rad"])
    v = state[a]
    return (f"{a} {_fmt(a, v['predicted_rad'])} + band {_fmt(a, v['band_rad'])}, margin {_fmt(a, v['margin_rad'])}")


def report_lines(adv: Advice) -> list[str]:
    """The answers as text, one paragraph per question."""
    s = adv.scenario
    out = [f"advise {s.name}: {_spec_text(adv.spec)} at the end of alignment (start + {s.alignment.coarse_s:g} s coarse "
           f"+ fine), met when |predicted| + band <= spec",
           f"assumption: {ASSUMPTION}"]
    labels = {"start": "earliest alignment start after power-on", "amplitude": "largest accelerometer warm-up amplitude",
              "time_constant": f"accelerometer warm-up time constant at {adv.amplitude.scenario_value:g} ug",
              "fine": f"shortest fine alignment, start {s.alignment.start_s:g} s"}
    for a in adv.answers:
        sc = f"scenario {a.scenario_value:.6g} {a.unit}: {_worst(a.at_scenario)}"
        if a.question == "time_constant":
            parts = []
            if a.value is not None:
                parts.append(f"<= {a.value:.4g} s")
            if a.other is not None:
                parts.append(f">= {a.other:.4g} s")
            val = " or ".join(parts) if parts else "none"
        elif a.value is None:
            val = "none"
        else:
            val = f"{a.value:.6g} {a.unit}" + (f" (until {a.other:.6g} {a.unit})" if a.other is not None else "")
        out.append(f"{labels[a.question]}: {val}")
        if a.at_answer:
            out.append(f"  at the answer: {_worst(a.at_answer)}")
        out.append(f"  {sc}")
        out.append(f"  {a.note}")
        if a.limiting:
            out.append(f"  limit: {a.limiting}")
    return out

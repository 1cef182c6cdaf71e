"""The finalisation evaluates the oracle once over the timeline and hands the verdict and the
validity their rows of it (bench.oracle.prediction.take_rows) instead of evaluating it again.
That is only right if the oracle is evaluated element by element in t: the rows taken must be the
very numbers a fresh evaluation at those times gives, bit for bit (no tolerance: result.json must
not change), and the verdict the same, for every shipped scenario."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bench import oracle
from bench.oracle.prediction import take_rows
from bench.scenario import list_scenarios, load_scenario

SCENARIOS = [name for name, _, _ in list_scenarios()]


def _grid(s):
    """The timeline's own grid: the DUT's 10 Hz attitude rows, t rounded as the monitor has them."""
    return np.round(np.arange(0.1, s.t_end_s + 1e-9, 0.1), 6)


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


def _assert_rows_equal(full, fresh, idx, what):
    n = np.shape(full.t_s)
    for f in dataclasses.fields(full):
        a, b = getattr(take_rows(full, idx), f.name), getattr(fresh, f.name)
        if isinstance(getattr(full, f.name), np.ndarray) and getattr(full, f.name).shape == n:
            assert _same(a, b), f"{what}.{f.name}"
        elif isinstance(a, dict):
            for k, v in a.items():
                if isinstance(v, dict):
                    for kk, vv in v.items():
                        assert _same(vv, b[k][kk]), f"{what}.{f.name}[{k}][{kk}]"
                else:
                    assert _same(v, b[k]), f"{what}.{f.name}[{k}]"
        elif isinstance(a, float) and math.isnan(a):
            assert math.isnan(b), f"{what}.{f.name}"
        else:
            assert a == b or a is b, f"{what}.{f.name}"


@pytest.mark.parametrize("name", SCENARIOS)
def test_rows_taken_are_a_fresh_evaluation_bit_for_bit(name):
    s = load_scenario(name)
    t = _grid(s)
    pred, tol = oracle.predict(s, t), oracle.tolerance(s, t)
    settled = t > pred.t_avg_start_s + 0.5 / s.imu.rate_hz
    for idx in (settled, slice(-1, None), np.arange(0, len(t), 7)):
        ts = t[idx]
        _assert_rows_equal(pred, oracle.predict(s, ts), idx, f"{name} prediction")
        _assert_rows_equal(tol, oracle.tolerance(s, ts), idx, f"{name} tolerance")


@pytest.mark.parametrize("name", SCENARIOS)
def test_verdict_with_the_callers_rows_is_the_same(name):
    s = load_scenario(name)
    t = _grid(s)
    pred, tol = oracle.predict(s, t), oracle.tolerance(s, t)
    # a DUT that is the prediction plus a small offset: some rows in the band, possibly some out
    timeline = {"t_s": t, "roll_err_rad": pred.roll_err_rad + 1e-7, "pitch_err_rad": pred.pitch_err_rad,
                "heading_err_rad": pred.heading_err_rad - 2e-5, "heading_inst_err_rad": pred.heading_inst_err_rad}
    final = {"roll_rad": float(timeline["roll_err_rad"][-1]), "pitch_rad": float(timeline["pitch_err_rad"][-1]),
             "heading_rad": float(timeline["heading_err_rad"][-1])}
    fresh = oracle.judge(s, final, timeline=timeline, t_final_s=float(t[-1]))
    reused = oracle.judge(s, final, timeline=timeline, t_final_s=float(t[-1]), at_timeline=(pred, tol))
    assert reused.to_dict() == fresh.to_dict()
    # and rows taken at other times than the timeline's are not used (evaluated afresh instead)
    shifted = (oracle.predict(s, t + 0.05), oracle.tolerance(s, t + 0.05))
    assert oracle.judge(s, final, timeline=timeline, t_final_s=float(t[-1]), at_timeline=shifted).to_dict() == fresh.to_dict()


def test_validity_with_the_callers_rows_is_the_same():
    s = load_scenario("paper-fig6-8")
    t = _grid(s)
    pred, tol = oracle.predict(s, t), oracle.tolerance(s, t)
    last = slice(-1, None)
    assert oracle.validity(s, [float(t[-1])], pred=take_rows(pred, last), tol=take_rows(tol, last)) == \
        oracle.validity(s, [float(t[-1])])


@pytest.mark.parametrize("name", ["paper-fig6-8", "paper-fd", "late-start"])
def test_sensitivity_with_the_callers_rows_is_the_same(name):
    s = load_scenario(name)
    t = np.array([s.t_end_s / 3.0, s.t_end_s])
    at = (oracle.predict(s, t), oracle.tolerance(s, t))
    assert oracle.sensitivity(s, s.t_end_s, at=at) == oracle.sensitivity(s, s.t_end_s)
    # rows without the end time: evaluated afresh, the same answer
    early = (oracle.predict(s, t[:1]), oracle.tolerance(s, t[:1]))
    assert oracle.sensitivity(s, s.t_end_s, at=early) == oracle.sensitivity(s, s.t_end_s)

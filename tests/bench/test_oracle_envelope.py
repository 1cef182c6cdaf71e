"""The oracle over the envelope the bench supports (issue 12): damping 0.3-3 (overdamped and
exactly critical loops), corner 0.002-10 Hz, latitude up to the schema's limit; its predictions
against independent references (an RK4 integration of the loop ODE written here, the DUT's own
algorithm fed with exact increments in tests/bench/dut_reference.py, in-process bench runs).

Every tolerance is derived next to its assertion."""

import math
from pathlib import Path

import numpy as np
import pytest

from bench import oracle
from bench.run import runner
from bench.oracle.conventions import DEG, OMEGA_IE, UG, gravity_mps2
from bench.report.artifacts import read_timeline
from bench.scenario import load_scenario, override
from tests.bench.dut_reference import rk4_loop, simulate_dut

PAPER = load_scenario("paper-fig6-8")
FINE = load_scenario("paper-fine")
LAT_LIMIT = 88.99  # the scenario schema's |latitude| < 89 (bench/scenario/schema.py), as close as it allows


def _loop_of(s):
    """The loop ODE's constants from the scenario, derived here (physics brief section 3), not
    from the oracle: w = 2 pi f_c, k = 2 zeta w, k_b = w^2 / g, Os = Omega sin L."""
    lat = s.site.latitude_deg * DEG
    g = gravity_mps2(lat, s.site.height_m)
    w = 2 * math.pi * s.alignment.corner_hz
    return dict(k=2 * s.alignment.damping * w, k_b=w * w / g, G=g, Os=OMEGA_IE * math.sin(lat)), lat, g


def _rk4_paper_like(s, t_out, h_s):
    """RK4 of the loop for the paper's inputs: decaying 30 ug warm-up on b_E and b_N (level,
    zero heading), Earth rate Omega cos L into the B axis, zero initial tilt (given attitude)."""
    c, lat, g = _loop_of(s)
    a = s.imu.accel
    bE, bN = a.warmup_ug[0] * UG, a.warmup_ug[1] * UG
    T = a.warmup_tau_s
    OcL = OMEGA_IE * math.cos(lat)
    B = lambda t: complex(bN, bE) * math.exp(-t / T)  # noqa: E731  b_N + i b_E
    D = lambda t: complex(0.0, OcL)  # noqa: E731  Earth rate into the B axis
    return rk4_loop(**c, t_f=s.t_fine_start_s, z0=0j, B=B, D=D, t_out_s=t_out, h_s=h_s), OcL


# ------------------------------------------------------------------ overdamped loops (item 2)


@pytest.mark.parametrize("zeta", [1.01, 1.05, 1.1, 1.2])  # each well under a second (the RK4: tests/bench/dut_reference.py)
def test_overdamped_loop_is_finite_and_matches_an_rk4_integration(zeta):
    # issue 12 item 2: at 2 Hz the old e^(-sigma s) cosh(beta s) overflowed to 0 x inf and NaN began
    # at 398, 176, 123, 85 s for these dampings: run to 500 s so every one of them is crossed
    s = override(PAPER, {"alignment.damping": zeta, "alignment.settle_s": None, "alignment.fine_s": 500.0})
    t = np.concatenate([np.linspace(s.t_fine_start_s + 0.01, 2.0, 40), np.linspace(2.0, s.t_end_s, 200)])
    p = oracle.predict(s, t)
    tol = oracle.tolerance(s, t)
    for v in (p.roll_err_rad, p.pitch_err_rad, p.heading_inst_err_rad, tol.roll_rad, tol.pitch_rad, tol.heading_inst_rad):
        assert np.all(np.isfinite(v))
    late = t > s.t_avg_start_s + 0.01
    assert np.all(np.isfinite(p.heading_avg_err_rad[late])) and np.all(np.isfinite(tol.heading_rad[late]))
    # against RK4 over the first 3 s (the transient; h = 1e-4 s, w h = 1.3e-3: RK4's global error
    # ~ (w h)^4 ~ 3e-12 relative of the 3e-5 rad tilt, 1e-16 rad) and at 3 checkpoints late
    tq = np.array([0.05, 0.3, 1.0, 3.0])
    (z, w_e, w_n), OcL = _rk4_paper_like(s, tq, 1e-4)
    pq = oracle.predict(s, tq)
    # tilts: float round-off of 3e4 RK4 steps on 3e-5 rad (~1e-16 each) plus RK4 truncation: 1e-12
    assert np.allclose(pq.phi_e_rad, z.real, rtol=0, atol=1e-12)
    assert np.allclose(pq.phi_n_rad, -z.imag, rtol=0, atol=1e-12)
    # control rates ~ 1e-7 rad/s from differences of states: same relative accuracy, 1e-14 rad/s
    assert np.allclose(pq.ctrl_rate_e_radps, w_e, rtol=0, atol=1e-14)
    assert np.allclose(pq.ctrl_rate_n_radps, w_n, rtol=0, atol=1e-14)


def test_overdamped_late_times_match_rk4():
    # zeta = 1.2 beyond 85 s (where the old forms gave NaN): RK4 with h = 2.5e-3 s over 100 s.
    # The fast root is (1.2 + 0.66) w = 23 1/s, h |lambda| = 0.06 (stable; per-step error
    # (h lambda)^5 / 120 = 6e-9 of what excites it); by 90 s the start-up transient is e^(-90 w/1.86)
    # = 0 and what excites the loop is the slow warm-up (1/T = 3e-3 1/s), whose forced response
    # RK4 follows to (h/T)^4 ~ 1e-19 relative: far below 1e-12 rad
    s = override(PAPER, {"alignment.damping": 1.2, "alignment.settle_s": None})
    tq = np.array([90.0, 100.0])
    (z, w_e, w_n), OcL = _rk4_paper_like(s, tq, 2.5e-3)
    pq = oracle.predict(s, tq)
    assert np.allclose(pq.phi_e_rad, z.real, rtol=0, atol=1e-12)
    assert np.allclose(pq.ctrl_rate_e_radps, w_e, rtol=0, atol=1e-14)


def test_critical_damping_is_continuous():
    # zeta = 1 exactly (the double root, evaluated by the series form) between 1 -+ 1e-9: the
    # solution is analytic in zeta, so the value at 1 is the mean of its neighbours up to the
    # second difference f'' (1e-9)^2 (~1e-18 for f'' ~ 1) plus float round-off of the heading
    # (eps x 0.78 rad ~ 2e-16); a wrong critical form would leave a jump of its own error
    t = np.array([0.01, 0.1, 0.5, 2.0, 50.0])
    ps = [oracle.predict(override(PAPER, {"alignment.damping": z, "alignment.settle_s": 1.0}), t) for z in (1 - 1e-9, 1.0, 1 + 1e-9)]
    for a in ("phi_e_rad", "phi_n_rad", "heading_err_rad", "ctrl_rate_e_radps"):
        v0, v1, v2 = (getattr(p, a) for p in ps)
        assert np.all(np.isfinite(v1))
        assert np.all(np.abs(v0 + v2 - 2 * v1) <= 1e-14 + 8 * np.finfo(float).eps * np.abs(v1)), a


# -------------------------------------------------- cycle-mean instantaneous heading (item 8)


@pytest.mark.parametrize("tau_s", [1.0, 2.0])
def test_short_warmup_cycle_mean_heading_passes_a_noiseless_run(tmp_path, tau_s):
    # issue 12 item 8: the DUT builds the instantaneous heading from 0.1 s cycle means of its
    # control rates; for a warm-up e^(-t/tau) the mean over T exceeds the point value by
    # (e^(T/tau) - 1)/(T/tau) - 1 = 5.2 % (tau = 1 s) and 2.5 % (2 s). The old point prediction
    # put 16 of 68 settled rows outside the band at tau = 1 s (a correct DUT failed).
    bias = (math.exp(0.1 / tau_s) - 1) / (0.1 / tau_s) - 1
    assert 0.024 < bias < 0.053
    s = override(FINE, {"imu.accel.warmup_tau_s": tau_s, "alignment.fine_s": 8.0, "imu.accel.warmup_ug": [3.0, 3.0, 0.0]})
    out = tmp_path / "run"
    result = runner.run(s, runner.RunOptions(out_dir=out, plot=False))
    assert result.verdict == "pass", result.reasons
    tl = read_timeline(out / "timeline.csv")
    sel = tl["t_s"] > s.t_avg_start_s + 0.05
    p = oracle.predict(s, tl["t_s"][sel])
    tol = oracle.tolerance(s, tl["t_s"][sel])
    dev = np.abs(tl["heading_inst_err_rad"][sel] - p.heading_inst_err_rad)
    assert np.all(dev <= tol.heading_inst_rad)
    # the effect is resolved, not merely covered: the settled rows' deviation stays below the
    # cycle-mean bias itself (bias x |heading|) plus the quantisation bound of the rates' mean
    # (paper-fine's counts: the oracle's quantisation term, a hard bound)
    q = oracle.tolerance(s, tl["t_s"][sel]).terms["heading_inst"]["quantisation"]
    assert np.all(dev <= 0.5 * bias * np.abs(p.heading_inst_err_rad) + q)


# ------------------------------------------------------------------ the envelope grid (item 6)

DAMPINGS = (0.3, 0.7, 1.0, 1.5, 2.0, 3.0)
CORNERS_HZ = (0.002, 0.1, 2.0, 10.0)
LATITUDES = (0.0, 36.0, -36.0, 60.0, -60.0, 85.0, -85.0, LAT_LIMIT, -LAT_LIMIT)


def _grid_scenario(zeta, f_c, lat):
    """paper-fig6-8 with the loop and site changed; the IMU rate is the lowest of 100, 500, 1000 Hz
    that keeps the DUT's discrete loop stable (scenario.py: 2 pi f_c / rate <= 0.5 and
    2 zeta w_c / rate <= 0.8); settle_s at most half the fine phase (the default 10 / (zeta w_c)
    exceeds it for the slowest loops, which then do not settle: see validity)."""
    w = 2 * math.pi * f_c
    rate = next(r for r in (100, 500, 1000) if w / r <= 0.5 and 2 * zeta * w / r <= 0.8)
    settle = min(10.0 / (zeta * w), 150.0)
    return override(PAPER, {"alignment.damping": zeta, "alignment.corner_hz": f_c, "alignment.settle_s": settle,
                            "imu.rate_hz": rate, "site.latitude_deg": lat, "alignment.fine_s": 300.0})


@pytest.mark.parametrize("f_c", CORNERS_HZ)
@pytest.mark.parametrize("zeta", [pytest.param(z, marks=pytest.mark.slow) if z in (0.7, 1.0, 1.5, 2.0) else z for z in DAMPINGS])  # check: 0.3, 3
def test_envelope_grid_predictions_are_finite(zeta, f_c):
    for lat in LATITUDES:
        s = _grid_scenario(zeta, f_c, lat)
        t = np.concatenate([np.linspace(s.t_fine_start_s, s.t_fine_start_s + 1.0, 5), np.linspace(1.0, s.t_end_s, 12)])
        p = oracle.predict(s, t)
        tol = oracle.tolerance(s, t)
        for name in ("roll_err_rad", "pitch_err_rad", "heading_inst_err_rad", "phi_e_rad", "ctrl_rate_e_radps"):
            assert np.all(np.isfinite(getattr(p, name))), (zeta, f_c, lat, name)
        for name in ("roll_rad", "pitch_rad", "heading_inst_rad"):
            assert np.all(np.isfinite(getattr(tol, name))), (zeta, f_c, lat, name)
        late = p.averaged
        assert np.all(np.isfinite(p.heading_err_rad[late])) and np.all(np.isfinite(tol.heading_rad[late]))
        # the sensitivity: every band half-width finite and positive (a band is a sum of
        # non-negative terms), computed here from the terms as the verdict does
        for o in ("roll", "pitch", "heading_inst"):
            assert all(np.all(v >= 0) for v in tol.terms[o].values()), (zeta, f_c, lat, o)
    s = _grid_scenario(zeta, f_c, LAT_LIMIT)
    assert isinstance(oracle.validity(s, [s.t_end_s]), tuple)
    mde = oracle.minimum_detectable(s, [s.t_end_s])
    assert all(np.isfinite(mde[a][0]) and mde[a][0] > 0 for a in ("roll", "pitch", "heading"))


# corners of the grid against RK4 of the coupled loop ODE (the Omega sin L coupling included):
# step h with |lambda_max| h <= 0.01, so RK4's global error (T |lambda|)(h |lambda|)^4 / 120 is
# below 1e-9 relative for T |lambda_slow| <= 20; the check spans 20 slow time constants or 300 s
RK4_CELLS = [(0.3, 0.002, 85.0), (3.0, 0.002, -60.0), (0.3, 10.0, LAT_LIMIT), (3.0, 10.0, 36.0),
             (1.0, 2.0, -85.0), (1.5, 0.1, 60.0), (2.0, 0.1, 0.0)]


@pytest.mark.parametrize("zeta,f_c,lat", RK4_CELLS)  # the costliest (3.0, 10.0, 36.0): 2e4 RK4 steps, 0.3 s
def test_envelope_corners_match_rk4(zeta, f_c, lat):
    s = _grid_scenario(zeta, f_c, lat)
    c, _, _ = _loop_of(s)
    w = 2 * math.pi * f_c
    lam_max = zeta * w + w * math.sqrt(max(zeta * zeta - 1.0, 0.0)) + w
    lam_slow = w / (zeta + math.sqrt(max(zeta * zeta - 1.0, 0.0))) if zeta >= 1 else zeta * w
    span = min(300.0, 20.0 / lam_slow)
    h = min(0.01 / lam_max, span / 200.0)
    tq = s.t_fine_start_s + span * np.array([0.05, 0.3, 1.0])
    tq = np.round(tq / h) * h
    (z, w_e, w_n), OcL = _rk4_paper_like(s, tq, h)
    p = oracle.predict(s, tq)
    scale = np.max(np.abs(z))
    # 1e-9 relative (RK4, above) plus float round-off of the steps (n eps |z|, n <= 2e5: 4e-11)
    assert np.allclose(p.phi_e_rad, z.real, rtol=0, atol=2e-9 * scale), (p.phi_e_rad, z.real)
    assert np.allclose(p.phi_n_rad, -z.imag, rtol=0, atol=2e-9 * scale)
    # the heading's control rate: w_E ~ (z' terms); the same relative accuracy on its scale,
    # Omega cos L (w_N) and the rates' own size
    rs = max(np.max(np.abs(w_e)), OcL)
    assert np.allclose(p.ctrl_rate_e_radps, w_e, rtol=0, atol=2e-9 * rs)
    assert np.allclose(p.ctrl_rate_n_radps, w_n, rtol=0, atol=2e-9 * rs)


# ------------------------------------------------------------------- near the pole (item 3)


@pytest.mark.parametrize("lat", [85.0, -85.0, LAT_LIMIT])
def test_near_the_pole_the_dut_sits_in_a_band_that_is_computed_not_bounded(lat):
    # issue 12 item 3: the old second-order bound (1 + |tan L|)(|phi| + |h|)^2 made the band at
    # 85 deg 2.5 mrad (paper-fine, 60 s) where the error is known to the urad; now only the truly
    # neglected terms are bounded. The DUT's own algorithm on exact increments (no quantisation,
    # no noise) must sit inside the band at every checked time, and the band at 60 s must be
    # below 1 % of the predicted effect (old: 18 % at 85 deg, 360 % at the schema limit)
    s = override(FINE, {"site.latitude_deg": lat, "alignment.fine_s": 60.0})
    t = np.array([3.0, 10.0, 30.0, 60.0])
    ref = simulate_dut(s, t)
    p, tol = oracle.predict(s, t), oracle.tolerance(s, t)
    assert np.all(np.abs(wrap(ref["heading"] - p.heading_err_rad)) <= tol.heading_rad)
    assert np.all(np.abs(wrap(ref["heading_cycle"] - p.heading_inst_err_rad)) <= tol.heading_inst_rad)
    assert np.all(np.abs(ref["roll"] - p.roll_err_rad) <= tol.roll_rad)
    assert np.all(np.abs(ref["pitch"] - p.pitch_err_rad) <= tol.pitch_rad)
    assert tol.heading_rad[-1] < 0.01 * abs(p.heading_err_rad[-1])
    # so a DUT 2 mrad off (the case) is far outside: the band at 60 s is below 0.1 mrad
    assert tol.heading_rad[-1] < 0.1e-3
    assert oracle.validity(s, t) == ()


def wrap(a):
    return oracle.wrap_pi(a)


# ------------------------------------------------------------ unsettled slow loops (item 4)


def test_slow_unsettled_loop_is_predicted_exactly_and_flagged():
    # issue 12 item 4: a 0.002 Hz loop averaged from 30 s: the old oracle's heading was 105 % off
    # (it left out the Omega sin L coupling of the start-up transient: tan L times the 6.6 mrad
    # standing-tilt transient) and its 12 mrad band still covered the DUT: PASS, no warning.
    s = override(PAPER, {"alignment.corner_hz": 0.002, "alignment.settle_s": 30.0})
    t = np.array([60.0, s.t_end_s])
    ref = simulate_dut(s, t)
    p = oracle.predict(s, t)
    # the DUT's discrete loop differs from the continuous model in its poles by O(w dt) = 1.3e-4
    # relative; over w s = 3.8 rad of loop time its transient (~20 mrad in the heading) moves by
    # at most ~ w dt w s 20 mrad = 10 urad: 1 % of the 1.6 mrad effect, 2 % allowed
    assert np.all(np.abs(ref["heading"] - p.heading_err_rad) <= 0.02 * np.abs(ref["heading"]))
    assert np.all(np.abs(ref["roll"] - p.roll_err_rad) <= 0.02 * np.abs(ref["roll"]))
    reasons = oracle.validity(s, [s.t_end_s])
    assert any(r.startswith("heading: the loop has not settled by t = 300.00 s") for r in reasons), reasons
    # and the band says it cannot discriminate: wider than the effect
    mde = oracle.minimum_detectable(s, [s.t_end_s])
    assert mde["heading"][0] > abs(oracle.effect(s, [s.t_end_s])["heading"][0])


def test_validity_is_empty_for_the_shipped_paper_case_and_names_the_small_angle_limit():
    assert oracle.validity(PAPER, [30.0, PAPER.t_end_s]) == ()
    # a given attitude 2 deg off at 85 deg: (1 + tan 85) 0.035 rad = 0.43 > 0.05 at fine start
    s = override(PAPER, {"site.latitude_deg": 85.0, "alignment.initial_roll_deg": 2.0})
    reasons = oracle.validity(s, [0.0, 1.0, s.t_end_s])
    assert any(r.startswith("tilt: (1 + |tan L|) |phi|") for r in reasons), reasons


def test_minimum_detectable_is_the_band_from_the_terms():
    # the contract the verdict uses: bounded terms summed, random ones as sigma_* standard
    # deviations, band = sum(bounded) + k sigma; navgrade has both kinds
    s = load_scenario("navgrade")
    t = np.array([100.0, s.t_end_s])
    tol = oracle.tolerance(s, t)
    for o in ("roll", "pitch", "heading_inst", "heading_avg"):
        sig = [v for n, v in tol.terms[o].items() if n.startswith("sigma_")]
        assert np.allclose(np.sqrt(sum(v ** 2 for v in sig)), tol.sigma[o], rtol=1e-12, atol=0)
    mde = oracle.minimum_detectable(s, t, k_sigma=3.0)
    assert np.allclose(mde["roll"], tol.roll_rad, rtol=1e-12, atol=0)
    assert np.allclose(mde["heading"], tol.heading_rad, rtol=1e-12, atol=0)
    m1 = oracle.minimum_detectable(s, t, k_sigma=1.0)
    assert np.allclose(mde["roll"] - m1["roll"], 2.0 * tol.sigma["roll"], rtol=1e-9, atol=0)


def test_cli_prints_the_sensitivity_and_warns_when_the_band_swallows_the_effect(tmp_path, capsys):
    from bench.cli import main as cli

    assert cli.main(["oracle", "paper-fig6-8", "--at", "300"]) == 0
    out = capsys.readouterr()
    assert "minimum detectable" in out.out and out.err == ""
    row = [ln for ln in out.out.splitlines() if ln.strip().startswith("300.00") and " vs " in ln]
    mde = oracle.minimum_detectable(PAPER, [300.0])["heading"][0]
    assert row and f"{mde * 1e3:.4g} vs {abs(oracle.effect(PAPER, [300.0])['heading'][0]) * 1e3:.4g}" in row[0]
    text = (Path(oracle.__file__).parents[1] / "scenario" / "shipped" / "paper-fig6-8.toml").read_text()
    slow = tmp_path / "slow.toml"
    slow.write_text(text.replace("corner_hz = 2.0 ", "corner_hz = 0.002 ").replace("settle_s = 1.2 ", "settle_s = 30.0 "))
    assert cli.main(["oracle", str(slow), "--at", "300"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any("swallows the predicted effect" in ln for ln in err), err
    assert any("has not settled" in ln for ln in err), err


# cells of the envelope against the DUT's own (nonlinear, discrete) algorithm on exact
# increments: no quantisation and no noise there, so the band must cover the difference
DUT_CELLS = [(3.0, 0.1, 60.0), (0.3, 2.0, -85.0), (1.0, 10.0, 36.0), (2.0, 2.0, LAT_LIMIT)]


@pytest.mark.parametrize("zeta,f_c,lat", DUT_CELLS)
def test_envelope_cells_against_the_dut_algorithm(zeta, f_c, lat):
    s = _grid_scenario(zeta, f_c, lat)
    s = override(s, {"imu.gyro_weight_arcsec": 1e-4, "imu.accel_weight_mps": 1e-10, "alignment.fine_s": 40.0,
                     "alignment.settle_s": min(s.alignment.settle_s, 20.0)})
    t = np.array([s.t_avg_start_s + 1.0, s.t_avg_start_s + 5.0, s.t_end_s])
    ref = simulate_dut(s, t)
    p, tol = oracle.predict(s, t), oracle.tolerance(s, t)
    assert np.all(np.abs(wrap(ref["heading"] - p.heading_err_rad)) <= tol.heading_rad), (ref["heading"], p.heading_err_rad, tol.heading_rad)
    assert np.all(np.abs(ref["roll"] - p.roll_err_rad) <= tol.roll_rad)
    assert np.all(np.abs(ref["pitch"] - p.pitch_err_rad) <= tol.pitch_rad)
    assert np.all(np.abs(wrap(ref["heading_cycle"] - p.heading_inst_err_rad)) <= tol.heading_inst_rad)

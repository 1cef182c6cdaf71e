"""The alignment against the closed forms of the physics brief (section 3), end to end.

Counts come from the independent generator in dut_helpers (closed-form truth, quantised with the
remainder carried), are encoded by the wire codec and fed frame by frame in lock-step; the
attitude is read back from the shim's published INS frames. Each expected error is the brief's
closed form; each tolerance is derived in dut_helpers.tolerance (quantisation bounds, start-up
transient, stated second-order terms) plus the wire's 1e-8 rad LSB.
"""

import math

import numpy as np
import pytest

from dut_helpers import ARCSEC, DEG_PER_H, OMEGA, UG, Scene, align, c_b_n, check_against_closed_form, wrap_pi
from dut_shim import AlignState, AlignmentConfig, coarse_dcm

# Error-free counts: several latitudes (both hemispheres), headings in all quadrants, tilts.
# Expected: the deterministic loop errors only (standing tilt (2 zeta/w) Omega cos L and its
# tan L heading term); the tolerance is the quantisation bound.
@pytest.mark.parametrize("lat_deg,heading_deg,roll,pitch", [
    (36.37, 30.0, 0.01, -0.02),
    (-45.0, 135.0, -0.03, 0.01),
    (10.0, 225.0, 0.0, 0.04),
    (-70.0, 315.0, 0.02, 0.0),
    (60.0, 0.0, 0.0, 0.0),
])
def test_error_free_attitude_within_quantisation_bound(lat_deg, heading_deg, roll, pitch):
    scene = Scene(lat=math.radians(lat_deg), heading=math.radians(heading_deg), roll=roll, pitch=pitch,
                  rate_hz=100.0, gyro_weight=5e-11, accel_weight=5e-11)
    shim, run, tl, al = align(scene, coarse_s=5.0, fine_s=15.0, settle_s=2.5)
    # phi0: the coarse tilt errors are ~q_v/(g T) (negligible) but the loop has to build its
    # standing tilt (2 zeta/w) Omega cos L (<= 6.6 urad): 1e-5 covers both.
    got, phi, tol = check_against_closed_form(scene, shim, run, tl, al, phi0=1e-5)
    assert tol.heading < 2e-6  # the bound is tight enough to mean something


@pytest.mark.parametrize("weights", [(1e-8, 1e-7), (ARCSEC / 20, 1e-6)])
def test_coarser_quantisation_stays_within_its_bound(weights):
    # Realistic fringe-interpolated RLG counts and a fine I/F converter: the derived bound grows
    # with the weights and still holds.
    qg, qv = weights
    scene = Scene(lat=math.radians(45.0), heading=math.radians(100.0), roll=0.005, pitch=0.01, rate_hz=100.0,
                  gyro_weight=qg, accel_weight=qv)
    shim, run, tl, al = align(scene, coarse_s=5.0, fine_s=20.0, settle_s=2.5)
    check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4)


def fine_scene(**kw):
    base = dict(lat=math.radians(36.37), rate_hz=50.0, gyro_weight=1e-10, accel_weight=1e-10)
    base.update(kw)
    return Scene(**base)


@pytest.mark.parametrize("heading_deg", [0.0, 200.0])
def test_constant_north_and_east_accelerometer_bias(heading_deg):
    # b_N tilts about East (pitch), b_E about North (roll) and adds tan L b_E/g to the heading.
    h = math.radians(heading_deg)
    C = c_b_n(0.0, 0.0, h)
    b_b = C.T @ np.array([30 * UG, -50 * UG, 0.0])  # b_E = +30 ug, b_N = -50 ug
    scene = fine_scene(heading=h, accel_bias_b=tuple(b_b))
    shim, run, tl, al = align(scene, coarse_s=5.0, fine_s=15.0, settle_s=2.5)
    got, phi, tol = check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4)
    # the closed form itself, in the brief's words, for this level body
    g, L = scene.g, scene.lat
    s = 2 * al.damping / al.omega_c
    assert phi[0] == pytest.approx(50 * UG / g)  # pitch_err = +b_N/g  <=>  phi_E = -b_N/g
    assert phi[1] == pytest.approx(30 * UG / g - s * OMEGA * math.cos(L))
    assert phi[2] == pytest.approx(math.tan(L) * (30 * UG / g - s * OMEGA * math.cos(L)))


def test_east_gyro_bias_sets_the_heading():
    # heading_err = -eps_E / (Omega cos L): 0.01 deg/h at 36.37 deg is -0.83 mrad
    scene = fine_scene(gyro_bias_b=(0.01 * DEG_PER_H, 0.0, 0.0))
    shim, run, tl, al = align(scene, coarse_s=5.0, fine_s=15.0, settle_s=2.5)
    got, phi, tol = check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4)
    assert phi[2] == pytest.approx(-0.01 * DEG_PER_H / (OMEGA * math.cos(scene.lat))
                                   - math.tan(scene.lat) * (2 * al.damping / al.omega_c) * OMEGA * math.cos(scene.lat),
                                   rel=1e-3)
    assert got[2] < -8e-4


@pytest.mark.parametrize("form,lat_deg,heading_deg", [("decay", 36.37, 0.0), ("rise", 36.37, 0.0),
                                                       ("decay", -36.37, 300.0)])
def test_warmup_bias_as_in_the_paper(form, lat_deg, heading_deg):
    # The paper's case: 30 ug warm-up bias, T = 300 s, on both horizontal axes, 2 Hz loop, fine
    # alignment from a given (true) attitude. A changing b_N acts as an East drift -(db_N/dt)/g.
    h = math.radians(heading_deg)
    scene = fine_scene(lat=math.radians(lat_deg), heading=h, warmup_accel_b=(30 * UG, 30 * UG, 0.0), warmup_form=form)
    fine_s = 40.0
    _, _, _, al0 = None, None, None, AlignmentConfig(fine_s=fine_s, settle_s=2.5)
    w, T = al0.omega_c, scene.warmup_T
    g, oc = scene.g, OMEGA * math.cos(scene.lat)
    # second-order terms, stated: the loop's quasi-static lag for an exponential input,
    # w^2/(w^2 - k/T + 1/T^2) - 1 ~ 2 zeta/(w T); the N-equivalent drift db_E/dt/g changes the
    # magnitude of the averaged w_N_c by at most (30 ug / T)/(g Omega cos L) relative.
    rel = 2 * al0.damping / (w * T) + (30 * UG / T) / (g * oc)
    shim, run, tl, al = align(scene, initial="given", fine_s=fine_s, settle_s=2.5, given=(0.0, 0.0, h))
    got, phi, tol = check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4, rel=rel)
    # the size the brief quotes: about -1.5 mrad (decaying form) / +1.5 mrad (rising form) at 30-40 s
    if form == "decay" and lat_deg > 0:
        assert -1.7e-3 < got[2] < -1.4e-3
    if form == "rise":
        assert 1.4e-3 < got[2] < 1.7e-3


def test_heading_published_instantaneous_before_settle_then_averaged():
    scene = fine_scene(heading=math.radians(60.0))
    shim, run, tl, al = align(scene, initial="given", fine_s=5.0, settle_s=2.0, given=(0.0, 0.0, math.radians(60.0)))
    for st in run.states:
        k = st["SampleCounter"]
        averaged = st["HeadingAveraged"] == 1
        # averaging starts with the step whose interval begins at fine start + settle_s
        assert averaged == (k - 1 >= tl.n_f + round(2.0 * scene.rate_hz)), st
        if k <= tl.n_a:  # published before the first step (E2E INIT: held samples), still WAIT
            assert st["AlignState"] == AlignState.WAIT
            continue
        assert st["AlignState"] == (AlignState.ALIGNED if k >= tl.n_end else AlignState.FINE)
        assert st["ElapsedTime"] == pytest.approx((k - tl.n_a) / scene.rate_hz, abs=0.006)


def test_azimuth_from_the_control_rates_has_the_documented_sign():
    # Start fine alignment with a 5 deg heading error: the c frame's North axis then points at
    # alpha = true - given = +5 deg; the averaged control rates must satisfy
    # mean w_E_c = -Omega cos L sin(alpha), mean w_N_c = +Omega cos L cos(alpha) (eq 22 with our
    # signs), and the published heading must nevertheless be the true one.
    truth = math.radians(100.0)
    scene = fine_scene(heading=truth)
    shim, run, tl, al = align(scene, initial="given", fine_s=12.0, settle_s=2.5, given=(0.0, 0.0, truth - math.radians(5)))
    mean = shim.alignment.mean_control_rates()
    oc = OMEGA * math.cos(scene.lat)
    tilt = (2 * al.damping / al.omega_c) * oc  # the standing tilt couples tan L * tilt * Omega sin L
    assert mean[0] == pytest.approx(-oc * math.sin(math.radians(5)), abs=2 * tilt * OMEGA)
    assert mean[1] == pytest.approx(oc * math.cos(math.radians(5)), abs=2 * tilt * OMEGA)
    h = run.attitudes[-1]["Heading"]
    got, phi, tol = check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4)
    assert abs(wrap_pi(h - truth)) < 1e-5


def test_coarse_alignment_formula_matches_its_closed_form():
    # TRIAD from mean f and omega: tilt -b_E/g, +b_N/g; heading -eps_E/(Omega cos L) + tan L b_E/g
    lat = math.radians(50.0)
    scene = Scene(lat=lat, heading=math.radians(250.0), roll=0.02, pitch=-0.01)
    b_n = np.array([40 * UG, -20 * UG, 0.0])
    eps_n = np.array([0.005 * DEG_PER_H, 0.0, 0.0])
    C = scene.C
    f_b = scene.f_b() + C.T @ b_n
    w_b = scene.omega_b() + C.T @ eps_n
    Ce = np.array(coarse_dcm(tuple(w_b * 30.0), tuple(f_b * 30.0)))
    M = np.eye(3) - Ce @ C.T
    phi = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / 2
    g, oc = scene.g, OMEGA * math.cos(lat)
    psi = -eps_n[0] / oc + math.tan(lat) * b_n[0] / g
    tilt = np.hypot(b_n[0], b_n[1]) / g
    # first-order closed forms; the neglected terms are products of the errors: heading x tilt
    # for the level part, heading^2 (+ tilt^2) for the heading (e.g. 2.4e-8 and 2.3e-7 here)
    assert phi[0] == pytest.approx(-b_n[1] / g, abs=abs(psi) * tilt + 1e-12)
    assert phi[1] == pytest.approx(b_n[0] / g, abs=abs(psi) * tilt + 1e-12)
    assert phi[2] == pytest.approx(psi, abs=psi ** 2 + tilt ** 2)
    assert abs(psi) > 3e-4  # the bias terms are far above the tolerance
    assert np.allclose(Ce @ Ce.T, np.eye(3), atol=1e-15)


def test_coarse_then_fine_timeline_and_fd_layout():
    scene = fine_scene(heading=math.radians(330.0))
    shim, run, tl, al = align(scene, start_s=2.0, coarse_s=4.0, fine_s=6.0, settle_s=2.5, layout="fd")
    # the state published with sample k is the state after sample k's step (interval
    # [(k-1) dt, k dt]): WAIT up to n_a, COARSE until the coarse window (n_a, n_f] is complete,
    # FINE from n_f, ALIGNED from n_end = n_f + fine_s rate
    states = {st["SampleCounter"]: st["AlignState"] for st in run.states}
    for k, s in states.items():
        if k <= tl.n_a:
            assert s == AlignState.WAIT
        elif k < tl.n_f:
            assert s == AlignState.COARSE
        elif k < tl.n_end:
            assert s == AlignState.FINE
        else:
            assert s == AlignState.ALIGNED
    assert {AlignState.WAIT, AlignState.COARSE, AlignState.FINE, AlignState.ALIGNED} <= set(states.values())
    check_against_closed_form(scene, shim, run, tl, al, phi0=1e-4)


def test_attitude_outputs_refer_to_their_sample_and_cycle():
    scene = fine_scene()
    shim, run, tl, al = align(scene, initial="given", fine_s=4.0, settle_s=2.5)
    ks = [a["SampleCounter"] for a in run.attitudes]
    # one attitude per 100 ms of IMU time (the DBC cycle time) at 50 Hz: every 5th sample
    assert ks == list(range(ks[0], ks[-1] + 1, 5))
    assert all(k % 5 == 0 for k in ks)
    assert [d["SampleCounter"] for d in run.diags] == ks
    assert all(0.0 <= a["Heading"] < 2 * math.pi for a in run.attitudes)
    # diag: the control rates carry the Earth rate (w_N_c -> Omega cos L) after the transient
    assert run.diags[-1]["CtrlRateN"] == pytest.approx(OMEGA * math.cos(scene.lat), rel=1e-3)
    w_E, w_N, v_E, v_N = shim.diag()
    k_b = al.omega_c ** 2 / shim.config.gravity
    assert w_N == pytest.approx(k_b * v_E) and w_E == pytest.approx(-k_b * v_N)

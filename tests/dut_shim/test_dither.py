"""Raw (un-stripped) RLG counts: the shim strips the dither before use."""

import math

import numpy as np
import pytest

from dut_helpers import ARCSEC, Scene, align, check_against_closed_form, discrete_loop_tv
from dut_shim import AlignState, DitherConfig
from dut_shim.dither import DitherStripper, choose_window, dirichlet_gain


def moving_average_gain(n, ratio):
    """Amplitude gain of an n-sample moving average on a sampled sinusoid, measured numerically
    (least-squares amplitude of the filtered samples)."""
    k = np.arange(4000)
    w = 2 * np.pi * ratio
    x = np.sin(w * k + 0.4)
    y = np.convolve(x, np.ones(n) / n, mode="valid")
    kk = k[n - 1:]
    A = np.stack([np.sin(w * kk), np.cos(w * kk)], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return math.hypot(a, b)


@pytest.mark.parametrize("n,ratio", [(1, 0.3), (4, 4.27), (8, 4.125), (7, 0.13), (10, 3.3)])
def test_dirichlet_gain_is_the_moving_average_gain(n, ratio):
    assert dirichlet_gain(n, ratio) == pytest.approx(moving_average_gain(n, ratio), abs=2e-3)


def test_window_spans_whole_dither_periods_when_it_can():
    n, g = choose_window(412.5, 100.0, 0.1)  # 8 samples = 33 dither periods exactly
    assert n == 8 and g < 1e-12
    n, g = choose_window(400.0, 100.0, 0.1)  # one sample = 4 periods: nothing to strip
    assert n == 1 and g == 0.0
    n, g = choose_window(427.0, 100.0, 0.1)
    assert 1 <= n <= 10 and g == min(dirichlet_gain(m, 4.27) for m in range(1, 11))


def test_stripper_removes_a_sinusoid_and_keeps_a_ramp():
    rate, f_d, amp = 100.0, 427.0, 1e5  # counts
    n, g = choose_window(f_d, rate, 0.1)
    k = np.arange(0, 600)
    acc = 12345.0 * k + amp * np.sin(2 * np.pi * f_d / rate * k + 0.7)
    s = DitherStripper(n)
    prev = s.start((acc[0],) * 3)
    incs = []
    for j in range(1, len(k)):
        cur = s.push((acc[j],) * 3, 1)
        incs.append(cur[0] - prev[0])
        prev = cur
    incs = np.array(incs[4 * n:])  # after the pre-filled windows have flushed
    # the double moving average leaves at most amp * g^2 of the sinusoid on the angle, so an
    # increment deviates from the ramp's 12345 counts by at most 2 amp g^2
    assert np.max(np.abs(incs - 12345.0)) <= 2 * amp * g * g + 1e-6
    assert 2 * amp * g * g < 0.01 * amp  # and that is a real reduction


def test_stripper_bridges_a_lost_sample_exactly_for_the_ramp():
    s = DitherStripper(4)
    s.start((0.0, 0.0, 0.0))
    out = [s.push((100.0 * j,) * 3, 1)[0] for j in range(1, 20)]
    bridged = s.push((100.0 * 21,) * 3, 2)[0]  # sample 20 lost
    assert bridged - out[-1] == pytest.approx(200.0)


def test_raw_dither_on_whole_periods_aligns_like_stripped_counts():
    # 400 arcsec dither at 412.5 Hz, 100 Hz samples: 8 samples hold 33 periods, so the stripper
    # is exact and the closed-form tolerance of the error-free case applies unchanged.
    kw = dict(lat=math.radians(40.0), heading=math.radians(75.0), roll=0.01, pitch=0.02, rate_hz=100.0,
              gyro_weight=5e-11, accel_weight=5e-11)
    scene = Scene(dither_amp=400 * ARCSEC, dither_hz=412.5, **kw)
    dither = DitherConfig(mode="raw", frequency_hz=412.5)
    shim, run, tl, al = align(scene, coarse_s=5.0, fine_s=15.0, settle_s=2.5, dither=dither)
    assert shim.dither_window == 8 and shim.dither_residual_gain < 1e-20
    assert shim.counters["implausible"] == 0
    check_against_closed_form(scene, shim, run, tl, al, phi0=1e-5)


def test_raw_dither_off_whole_periods_leaves_a_bounded_wobble():
    # 427 Hz: no window of <= 10 samples spans whole periods; the residual dither on the angle is
    # at most A D(N)^2 per axis, which the loop passes to the tilt with a gain of at most TV_s.
    kw = dict(lat=math.radians(40.0), heading=math.radians(75.0), rate_hz=100.0, gyro_weight=5e-11,
              accel_weight=5e-11)
    amp = 400 * ARCSEC
    clean = Scene(**kw)
    raw = Scene(dither_amp=amp, dither_hz=427.0, **kw)
    dither = DitherConfig(mode="raw", frequency_hz=427.0)
    ref, ref_run, _, _ = align(clean, initial="given", fine_s=6.0, settle_s=2.5, given=(0, 0, kw["heading"]))
    shim, run, tl, al = align(raw, initial="given", fine_s=6.0, settle_s=2.5, given=(0, 0, kw["heading"]),
                              dither=dither)
    assert shim.state is AlignState.ALIGNED and shim.counters["implausible"] == 0
    g2 = shim.dither_residual_gain
    _, tv_s = discrete_loop_tv(al.corner_hz, al.damping, raw.rate_hz, raw.g)
    bound = math.sqrt(3) * amp * g2 * tv_s
    # from 4 s on: the start-up transient (the pre-filled window holds the first sample's dither
    # phase, an attitude offset <= A that the loop removes as exp(-zeta w t)) is below 2 A e^-35
    late = [(a, b) for a, b in zip(run.attitudes, ref_run.attitudes) if a["SampleCounter"] > tl.n_end - 100]
    assert late
    for a, b in late:
        assert abs(a["Roll"] - b["Roll"]) <= bound and abs(a["Pitch"] - b["Pitch"]) <= bound
    assert amp * g2 < 0.02 * amp


def test_unstripped_dither_is_implausible_when_configured_stripped():
    # an IMU whose status wrongly says "stripped": plausibility still catches the dither motion
    # (2 A sin(pi f_d / rate) = 2.9 mrad per 10 ms = 0.29 rad/s > 10 deg/s)
    scene = Scene(lat=math.radians(40.0), rate_hz=100.0, dither_amp=400 * ARCSEC, dither_hz=427.0)
    shim, run, tl, al = align(scene, coarse_s=2.0, fine_s=3.0, settle_s=1.0, status_kw={"dither_raw": 0})
    assert shim.counters["implausible"] > 0 and shim.state is not AlignState.ALIGNED

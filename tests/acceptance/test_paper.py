"""Acceptance 1: the paper reproduced (Kim & Lyoo 2011, Fig. 6-8).

The reported values are the paper's own (1.6, 1.5, 1.4 mrad at 0, 30, 60 s; roll and pitch
about 30 urad, decreasing, opposite signs). Our sign conventions make the decaying form's
heading error negative (docs/conventions.md, docs/theory.md).
"""

import math

import numpy as np
import pytest

# three whole paper runs, one with its plot (about 9 s of CPU), shared by every test here: one xdist
# group, so one worker makes them; check keeps the paper case at 60 s in test_envelope.py
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("paper_runs")]


def at(tl, t):
    return int(np.argmin(np.abs(tl["t_s"] - t)))


def test_verdict_and_band_over_the_whole_run(paper_runs):
    for name in ("paper-fig6-8", "paper-fine"):
        s, result, tl = paper_runs[name]
        assert result["verdict"] == "pass", (name, result["reasons"])
        assert result["alignment_state"] == "aligned"
        settled = tl["t_s"] >= s.alignment.start_s + s.alignment.settle_s
        for a in ("roll", "pitch", "heading"):
            dev = np.abs(tl[f"{a}_err_rad"] - tl[f"pred_{a}_err_rad"])[settled]
            assert np.all(dev <= tl[f"tol_{a}_rad"][settled]), (name, a, float(dev.max()))


def test_instantaneous_heading_rounds_to_the_papers_values(paper_runs):
    # The paper's simulation has no quantisation, so its instantaneous heading (from the control
    # signals, eq 22/23) is compared on paper-fine (1e-10 m/s, 1e-4 arcsec counts). With the
    # 1e-6 m/s counts of paper-fig6-8 the control rates carry k_b q_v (~5e-6 rad/s RMS) against a
    # signal of 9e-8 rad/s: see docs/theory.md.
    s, result, tl = paper_runs["paper-fine"]
    for t, reported_mrad in ((30.0, -1.5), (60.0, -1.4)):
        i = at(tl, t)
        v_mrad = tl["heading_inst_err_rad"][i] * 1e3
        assert round(v_mrad, 1) == reported_mrad, (t, v_mrad)
        tol = max(tl["tol_heading_rad"][i], 1e-6)
        # and the oracle's instantaneous prediction agrees with the measurement
        assert abs(tl["heading_inst_err_rad"][i] - tl["pred_heading_inst_err_rad"][i]) < 0.05e-3


def test_averaged_heading_over_the_first_minute(paper_runs):
    # on paper-fine: with 1e-6 m/s counts the first seconds of the average hold only a few
    # quantisation-dominated samples (-23 to +3.6 mrad at 1.3 s; the oracle's band covers them,
    # see test_verdict_and_band_over_the_whole_run)
    s, result, tl = paper_runs["paper-fine"]
    t = tl["t_s"]
    t_a = s.alignment.start_s + s.alignment.settle_s
    first_minute = (t > t_a) & (t <= 60.0)
    avg = tl["heading_err_rad"][first_minute]
    assert tl["heading_averaged"][first_minute].all()
    assert np.all(avg >= -1.75e-3) and np.all(avg <= -1.5e-3), (avg.min(), avg.max())


def test_averaged_heading_decreases_more_slowly_than_the_instantaneous(paper_runs):
    s, result, tl = paper_runs["paper-fine"]
    i30, i60 = at(tl, 30.0), at(tl, 60.0)
    d_avg = tl["heading_err_rad"][i60] - tl["heading_err_rad"][i30]
    d_inst = tl["heading_inst_err_rad"][i60] - tl["heading_inst_err_rad"][i30]
    assert d_inst > 0 and d_avg > 0  # both magnitudes decrease (negative errors rise towards zero)
    assert d_avg < d_inst


@pytest.mark.parametrize("name", ["paper-fig6-8", "paper-fine"])
def test_level_errors_decay_like_the_bias(paper_runs, name):
    s, result, tl = paper_runs[name]
    t = tl["t_s"]
    settled = t >= 5.0
    roll, pitch = tl["roll_err_rad"][settled], tl["pitch_err_rad"][settled]
    ts = t[settled]
    # pitch ~ +b_N/g = +30 urad exp(-t/300 s); roll ~ -b_E/g plus the loop's standing tilt
    # (2 zeta / w_c) Omega cos L = 6.6 urad at 2 Hz (physics brief section 3). The size check is
    # the oracle's (test_verdict_and_band_over_the_whole_run); here the shape: opposite signs,
    # both magnitudes decreasing, pitch following 30 urad exp(-t/300 s) within the level tolerance.
    assert np.all(pitch > 0) and np.all(roll < 0)
    assert pitch[-1] < pitch[0] and abs(roll[-1]) < abs(roll[0])
    expected_pitch = 30e-6 * np.exp(-ts / 300.0)
    assert np.all(np.abs(pitch - expected_pitch) <= tl["tol_pitch_rad"][settled] + 0.2e-6)
    tilt = 2 * 0.707 / (2 * math.pi * 2.0) * 7.292115e-5 * math.cos(math.radians(36.37))
    assert np.all(np.abs(roll - (-30e-6 * np.exp(-ts / 300.0) + tilt)) <= tl["tol_roll_rad"][settled] + 0.2e-6)


def test_rise_form_flips_the_heading_and_grows_the_level(paper_runs):
    s, result, tl = paper_runs["paper-rise"]
    assert result["verdict"] == "pass", result["reasons"]
    t = tl["t_s"]
    late = t > 5.0
    assert np.all(tl["heading_err_rad"][late] > 0)  # sign flipped against the decaying form
    pitch = tl["pitch_err_rad"][late]
    assert pitch[-1] > pitch[0] > 0  # b_N/g grows as the bias rises
    assert abs(tl["roll_err_rad"][late][-1]) > abs(tl["roll_err_rad"][late][0])


def test_plot_written(paper_runs):
    from pathlib import Path

    s, result, tl = paper_runs["paper-fig6-8"]
    png = Path(result["artifacts"]["plot"])
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""A stationary IMU's counts against the closed forms, for several attitudes and latitudes.

The quantiser carries its remainder: counts[k] = floor(theta(k dt) / q) for the accumulated
true angle theta, so 0 <= theta/q - counts < 1 for every k, up to the fixed-point rounding of
each increment (at most 2**-33 count per sample). That is the bound used throughout.
"""

import math

import numpy as np
import pytest

import emu_testref as ref
from emulator import AccelErrors, GyroErrors, ImuConfig, generate

LATS_DEG = [0.0, 36.37, -60.0, 80.0]
ATTITUDES_DEG = [(0, 0, 0), (5, -3, 123), (-20, 10, 300), (179, 45, 10), (-90, -60, 200)]
N = 4000  # 10 s at 400 Hz
SLACK = N * 2.0**-33 + 1e-9  # fixed-point rounding per sample plus float slack in the reference


def _assert_floor_of_accumulated(counts, per_sample_counts):
    """0 <= k x - counts[k] < 1 for all k (x: the exact per-sample increment in counts)."""
    k = np.arange(1, counts.shape[0] + 1)[:, None]
    resid = k * per_sample_counts[None, :] - counts
    assert resid.min() >= -SLACK - 1e-12 * np.abs(k * per_sample_counts).max()
    assert resid.max() < 1 + SLACK + 1e-12 * np.abs(k * per_sample_counts).max()


@pytest.mark.parametrize("lat_deg", LATS_DEG)
@pytest.mark.parametrize("att_deg", ATTITUDES_DEG)
def test_stationary_counts_are_the_floor_of_the_closed_form(lat_deg, att_deg):
    lat = math.radians(lat_deg)
    roll, pitch, heading = (math.radians(a) for a in att_deg)
    q_g, q_a = 1e-9, 1e-7  # fine weights so the test resolves Earth rate to 1e-9 rad / 10 s
    cfg = ImuConfig(latitude_rad=lat, roll_rad=roll, pitch_rad=pitch, heading_rad=heading, rate_hz=400,
                    gyro_weight_rad=q_g, accel_weight_mps=q_a)
    chunk = generate(cfg, np.random.default_rng(1), N)
    w, f = ref.at_rest(lat, roll, pitch, heading)
    dt = 1 / 400
    _assert_floor_of_accumulated(chunk.gyro_counts, w * dt / q_g)
    _assert_floor_of_accumulated(chunk.accel_counts, f * dt / q_a)
    # mean rate and specific force to the quantisation bound q / T
    T = N * dt
    assert np.all(np.abs(chunk.gyro_counts[-1] * q_g / T - w) <= q_g / T * (1 + SLACK))
    assert np.all(np.abs(chunk.accel_counts[-1] * q_a / T - f) <= q_a / T * (1 + SLACK))
    # truth attitude is recorded (heading wrapped to [0, 2 pi))
    assert np.all(chunk.truth_roll_rad == roll) and np.all(chunk.truth_pitch_rad == pitch)
    assert np.allclose(chunk.truth_heading_rad, heading % (2 * math.pi), atol=1e-15)


def test_sample_indices_and_times():
    cfg = ImuConfig(latitude_rad=0.5, rate_hz=200)
    c = generate(cfg, np.random.default_rng(0), 10)
    assert c.k.tolist() == list(range(1, 11)) and c.k.dtype == np.int64
    assert np.allclose(c.t_s, np.arange(1, 11) / 200, rtol=0, atol=1e-15)
    assert c.gyro_counts.dtype == np.int64 and c.gyro_counts.shape == (10, 3)


def test_height_lowers_gravity_by_the_free_air_term():
    q = 1e-8
    a = generate(ImuConfig(latitude_rad=0.7, accel_weight_mps=q), np.random.default_rng(0), 4000)
    b = generate(ImuConfig(latitude_rad=0.7, height_m=2000.0, accel_weight_mps=q), np.random.default_rng(0), 4000)
    T = 10.0
    dg = (a.accel_counts[-1, 2] - b.accel_counts[-1, 2]) * q / T
    # 3.086e-6 * 2000 = 6.172e-3 m/s^2; two quantised ends -> 2 q / T
    assert dg == pytest.approx(3.086e-6 * 2000, abs=2 * q / T)


def test_bias_scale_factor_and_misalignment_enter_as_documented():
    lat, roll, pitch, heading = math.radians(45), math.radians(3), math.radians(-7), math.radians(250)
    sf_g, sf_a = (1000.0, -2000.0, 500.0), (3000.0, 1500.0, -800.0)  # ppm, large to be visible
    mis_g = (1e-3, -2e-3, 3e-3, -4e-3, 5e-3, -6e-3)
    mis_a = (-1e-3, 2e-3, -3e-3, 4e-3, -5e-3, 6e-3)
    b_g, b_a = (1e-7, -2e-7, 3e-7), (1e-3, -2e-3, 5e-4)
    q_g, q_a = 1e-10, 1e-8
    cfg = ImuConfig(latitude_rad=lat, roll_rad=roll, pitch_rad=pitch, heading_rad=heading,
                    gyro_weight_rad=q_g, accel_weight_mps=q_a,
                    gyro=GyroErrors(bias_rad_per_s=b_g, scale_factor_ppm=sf_g, misalignment_rad=mis_g),
                    accel=AccelErrors(bias_mps2=b_a, scale_factor_ppm=sf_a, misalignment_rad=mis_a))
    chunk = generate(cfg, np.random.default_rng(0), N)
    w, f = ref.at_rest(lat, roll, pitch, heading)

    def gain(sf, m):
        # documented: M[i, j] = m_ij for (m_xy, m_xz, m_yx, m_yz, m_zx, m_zy)
        m_xy, m_xz, m_yx, m_yz, m_zx, m_zy = m
        return np.eye(3) + np.diag(np.array(sf) * 1e-6) + np.array([[0, m_xy, m_xz], [m_yx, 0, m_yz], [m_zx, m_zy, 0]])

    dt = 1 / 400
    _assert_floor_of_accumulated(chunk.gyro_counts, (gain(sf_g, mis_g) @ w + b_g) * dt / q_g)
    _assert_floor_of_accumulated(chunk.accel_counts, (gain(sf_a, mis_a) @ f + b_a) * dt / q_a)

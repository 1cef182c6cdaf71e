"""Base sway and vibration: the counts against analytic and independent numerical integrals."""

import math

import numpy as np

import emu_testref as ref
from emulator import Disturbance, ImuConfig, generate

LAT = math.radians(36.37)
RATE = 200.0
DT = 1 / RATE
N = 2000  # 10 s


def _cfg(q_g=1e-10, q_a=1e-8, **kw):
    return ImuConfig(latitude_rad=LAT, rate_hz=RATE, gyro_weight_rad=q_g, accel_weight_mps=q_a,
                     disturbance=Disturbance(**kw))


def test_pitch_sway_about_a_fixed_axis_gives_the_angle_itself():
    a, f = 2e-3, 1.3
    c = generate(_cfg(sway_rph_amplitude_rad=(0, a, 0), sway_rph_frequency_hz=(1, f, 1)), np.random.default_rng(0), N)
    theta = a * np.sin(2 * np.pi * f * c.t_s)
    # rotation about body x (East at heading 0): Earth rate has no x component, so the x gyro
    # accumulates exactly theta(t); floor -> [0, q) below, plus quadrature error < 1e-10 relative
    resid = theta - c.gyro_counts[:, 0] * 1e-10
    assert resid.min() >= -1e-13 and resid.max() < 1e-10 + 1e-13
    assert np.allclose(c.truth_pitch_rad, theta, atol=1e-15) and np.all(c.truth_roll_rad == 0)


def test_heading_sway_level_gives_minus_the_angle_plus_earth_rate_on_z():
    a, f = 3e-3, 0.7
    c = generate(_cfg(sway_rph_amplitude_rad=(0, 0, a), sway_rph_frequency_hz=(1, 1, f)), np.random.default_rng(0), N)
    psi = a * np.sin(2 * np.pi * f * c.t_s)
    expected_z = -psi + ref.OMEGA * math.sin(LAT) * c.t_s
    resid = expected_z - c.gyro_counts[:, 2] * 1e-10
    assert resid.min() >= -1e-12 and resid.max() < 1e-10 + 1e-12
    assert np.allclose(c.truth_heading_rad, np.mod(psi, 2 * np.pi), atol=1e-15)


def _sway_reference(amp, freq, e0):
    w = 2 * np.pi * np.asarray(freq)

    def euler(t):
        return np.asarray(e0) + np.asarray(amp) * np.sin(t[..., None] * w)

    def omega(t):
        e = euler(t)
        d = np.asarray(amp) * w * np.cos(t[..., None] * w)
        out = ref.omega_nb_b(e[..., 0], e[..., 1], d[..., 0], d[..., 1], d[..., 2])
        flat_e = e.reshape(-1, 3)
        w_ie = np.array([ref.C_b_n(*x).T @ ref.omega_ie_n(LAT) for x in flat_e]).reshape(out.shape)
        return out + w_ie

    def force(t):
        e = euler(t).reshape(-1, 3)
        g = np.array([0, 0, ref.gravity(LAT)])
        return np.array([ref.C_b_n(*x).T @ g for x in e]).reshape(t.shape + (3,))

    return omega, force


def test_three_axis_sway_matches_an_independent_fine_integration_including_coning():
    amp, freq, e0 = (2e-3, 3e-3, 1e-3), (1.7, 1.1, 0.4), (0.05, -0.1, 2.0)
    cfg = ImuConfig(latitude_rad=LAT, roll_rad=e0[0], pitch_rad=e0[1], heading_rad=e0[2], rate_hz=RATE,
                    gyro_weight_rad=1e-10, accel_weight_mps=1e-8,
                    disturbance=Disturbance(sway_rph_amplitude_rad=amp, sway_rph_frequency_hz=freq))
    n = 400  # 2 s; the reference loops in Python over every node
    c = generate(cfg, np.random.default_rng(0), n)
    omega, force = _sway_reference(amp, freq, e0)
    # composite Simpson, 8 steps per sample interval: error h^4/180 max|f''''| ~ (w h)^4 / 180
    # relative ~ 1e-14 of each increment, far below one count of 1e-10 rad
    theta = ref.simpson_cumulative(omega, n * DT, 8, n)
    vel = ref.simpson_cumulative(force, n * DT, 8, n)
    g_res = theta - c.gyro_counts * 1e-10
    a_res = vel - c.accel_counts * 1e-8
    assert g_res.min() > -1e-12 and g_res.max() < 1e-10 + 1e-12
    assert a_res.min() > -1e-10 and a_res.max() < 1e-8 + 1e-10
    # the coning part is really present: integrated body rate differs from the change of the
    # Euler angles projected naively (omega_nb_b ~ [p', r', -h'] at small angles) by more than q
    naive_x = amp[1] * np.sin(2 * np.pi * freq[1] * c.t_s)
    assert np.abs((theta[:, 0] - ref.at_rest(LAT, *e0)[0][0] * c.t_s) - naive_x).max() > 1e-8


def test_vibration_integrates_analytically():
    V, f = (0.3, 0.0, 1.5), (37.0, 10.0, 91.0)
    c = generate(_cfg(vibration_amplitude_mps2=V, vibration_frequency_hz=f), np.random.default_rng(0), N)
    grav = ref.at_rest(LAT, 0, 0, 0)[1]
    w = 2 * np.pi * np.array(f)
    expected = np.outer(c.t_s, grav) + np.array(V) / w * (1 - np.cos(np.outer(c.t_s, w)))
    resid = expected - c.accel_counts * 1e-8
    # floor into [0, q) plus float error of the reference (|v| ~ 100 m/s -> 3e-14)
    assert resid.min() > -1e-12 and resid.max() < 1e-8 + 1e-12
    assert np.all(c.truth_roll_rad == 0)  # vibration does not rotate the body

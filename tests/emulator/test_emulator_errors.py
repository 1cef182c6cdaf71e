"""Sensor errors recovered from the counts: warm-up (eq 3, both forms, and tied to the
temperature model), white noise (ARW, VRW), Gauss-Markov bias instability, RLG dither.

Each statistical bound is stated at 5 sigma of the estimator for the fixed seed."""

import math

import numpy as np
import pytest

import emu_testref as ref
from emulator import AccelErrors, Dither, GyroErrors, ImuConfig, TemperatureModel, generate
from emulator.sensor import GaussMarkov, _ou_integral_var_factor

LAT = math.radians(36.37)


def _residual_rates(chunk, cfg, sensor):
    """Per-window mean error (measured minus true) from the counts, and the window edges."""
    w, f = ref.at_rest(cfg.latitude_rad, cfg.roll_rad, cfg.pitch_rad, cfg.heading_rad)
    if sensor == "gyro":
        return chunk.gyro_counts, cfg.gyro_weight_rad, w
    return chunk.accel_counts, cfg.accel_weight_mps, f


@pytest.mark.parametrize("form", ["decay", "rise"])
@pytest.mark.parametrize("sensor", ["accel", "gyro"])
def test_warmup_recovered_from_counts_follows_eq3(form, sensor):
    rate, tau, n = 100.0, 20.0, 6000  # 60 s = 3 tau
    if sensor == "accel":
        b_v = np.array([30.0, -30.0, 10.0]) * ref.UG
        cfg = ImuConfig(latitude_rad=LAT, rate_hz=rate, accel_weight_mps=1e-9,
                        accel=AccelErrors(warmup_mps2=b_v, warmup_tau_s=tau, warmup_form=form))
    else:
        b_v = np.array([0.01, -0.02, 0.03]) * 4.8481368e-6  # deg/h
        cfg = ImuConfig(latitude_rad=LAT, rate_hz=rate, gyro_weight_rad=1e-13,
                        gyro=GyroErrors(warmup_rad_per_s=b_v, warmup_tau_s=tau, warmup_form=form))
    chunk = generate(cfg, np.random.default_rng(0), n)
    counts, q, truth = _residual_rates(chunk, cfg, sensor)
    W = 100  # 1 s windows
    dt = 1 / rate
    c = np.vstack([np.zeros(3), counts])
    k1 = np.arange(0, n, W)
    k2 = k1 + W
    t1, t2 = k1 * dt, k2 * dt
    measured = (c[k2] - c[k1]) * q / (W * dt) - truth
    # window average of eq (3): decay b_v tau (e^-t1/tau - e^-t2/tau) / (t2 - t1); rise b_v - that
    decay = b_v * (tau * (np.exp(-t1 / tau) - np.exp(-t2 / tau)) / (t2 - t1))[:, None]
    expected = decay if form == "decay" else b_v - decay
    # two floored ends: |error| < q / (W dt) per window (plus rounding slack)
    assert np.abs(measured - expected).max() < q / (W * dt) * 1.001
    # and the shape is really there: first window near b_v (decay) or near 0 (rise)
    assert np.allclose(measured[0], (b_v if form == "decay" else 0 * b_v), atol=0.03 * np.abs(b_v).max())


def test_temperature_model_drives_status_and_warmup():
    tm = TemperatureModel(enabled=True, ambient_degC=20.0, gyro_stable_degC=50.0, accel_stable_degC=40.0,
                          gyro_tau_s=30.0, accel_tau_s=10.0, warming_threshold_degC=0.5)
    b_v = np.array([20.0, 20.0, 20.0]) * ref.UG
    cfg = ImuConfig(latitude_rad=LAT, rate_hz=100, accel_weight_mps=1e-9, temperature=tm,
                    accel=AccelErrors(warmup_mps2=b_v, warmup_form="decay"))
    n = 20000  # 200 s
    chunk = generate(cfg, np.random.default_rng(0), n)
    t = chunk.t_s
    assert np.allclose(chunk.gyro_temp_degC, 50.0 - 30.0 * np.exp(-t / 30.0), atol=1e-12)
    assert np.allclose(chunk.accel_temp_degC, 40.0 - 20.0 * np.exp(-t / 10.0), atol=1e-12)
    # WarmingUp clears when both blocks are within 0.5 degC: the gyro's 30 exp(-t/30) <= 0.5
    t_clear = 30.0 * math.log(30.0 / 0.5)
    first_clear = t[np.argmax(~chunk.warming_up)]
    assert chunk.warming_up[0] and not chunk.warming_up[-1]
    assert t_clear <= first_clear < t_clear + 0.01 + 1e-9  # the first sample at or after t_clear
    assert np.all(chunk.warming_up[t < t_clear]) and not np.any(chunk.warming_up[t >= first_clear])
    # the warm-up follows the accelerometer block's tau (10 s): mean bias over [0, 10 s]
    _, f = ref.at_rest(LAT, 0, 0, 0)
    measured = chunk.accel_counts[999] * 1e-9 / 10.0 - f
    expected = b_v * 10.0 * (1 - math.exp(-1.0)) / 10.0
    assert np.allclose(measured, expected, atol=1e-9 / 10.0 * 1.001)


def test_temperature_off_reports_stable_temperatures_and_no_warming():
    c = generate(ImuConfig(latitude_rad=LAT), np.random.default_rng(0), 50)
    assert np.all(c.gyro_temp_degC == TemperatureModel().gyro_stable_degC)
    assert np.all(c.accel_temp_degC == TemperatureModel().accel_stable_degC)
    assert not c.warming_up.any()


def _increments(counts, q):
    return np.diff(np.vstack([np.zeros(3), counts]), axis=0) * q


@pytest.mark.parametrize("sensor", ["gyro", "accel"])
def test_white_noise_matches_arw_and_vrw(sensor):
    rate, n = 400.0, 40000
    dt = 1 / rate
    if sensor == "gyro":
        N = np.array([0.002, 0.004, 0.001]) * math.pi / 180 / 60  # deg/sqrt(h) -> rad/sqrt(s)
        q = N.min() * math.sqrt(dt) / 1000  # quantisation noise 1000x below the white noise
        cfg = ImuConfig(latitude_rad=LAT, rate_hz=rate, gyro_weight_rad=q, gyro=GyroErrors(arw_rad_per_sqrt_s=N))
        chunk = generate(cfg, np.random.default_rng(11), n)
        inc = _increments(chunk.gyro_counts, q)
        truth = ref.at_rest(LAT, 0, 0, 0)[0] * dt
    else:
        N = np.array([10.0, 20.0, 5.0]) * ref.UG  # ug/sqrt(Hz)
        q = N.min() * math.sqrt(dt) / 1000
        cfg = ImuConfig(latitude_rad=LAT, rate_hz=rate, accel_weight_mps=q, accel=AccelErrors(vrw_mps2_per_sqrt_hz=N))
        chunk = generate(cfg, np.random.default_rng(11), n)
        inc = _increments(chunk.accel_counts, q)
        truth = ref.at_rest(LAT, 0, 0, 0)[1] * dt
    e = inc - truth
    sigma = N * math.sqrt(dt)
    # sample std: relative standard error 1/sqrt(2 n) = 0.35 %; 5 sigma -> 1.8 %
    # (quantisation adds at most q^2/6 to the variance: 1.7e-7 relative, negligible)
    assert np.all(np.abs(e.std(axis=0) / sigma - 1) < 5 / math.sqrt(2 * n))
    # mean zero: standard error sigma / sqrt(n) (plus the q/n quantisation bias)
    assert np.all(np.abs(e.mean(axis=0)) < 5 * sigma / math.sqrt(n) + q)
    # white: lag-1 correlation has standard error 1/sqrt(n)
    r1 = np.array([np.corrcoef(e[:-1, i], e[1:, i])[0, 1] for i in range(3)])
    assert np.all(np.abs(r1) < 5 / math.sqrt(n))


def test_gauss_markov_interval_variance_and_correlation_match_the_ou_closed_forms():
    rate, tau, sigma = 400.0, 0.05, 1e-3
    dt = 1 / rate
    n = 400_000  # 1000 s = 20000 tau
    q = sigma * dt / 1e4
    cfg = ImuConfig(latitude_rad=LAT, rate_hz=rate, gyro_weight_rad=q,
                    gyro=GyroErrors(gm_sigma_rad_per_s=sigma, gm_tau_s=tau))
    chunk = generate(cfg, np.random.default_rng(5), n)
    r = _increments(chunk.gyro_counts, q)[:, 0] / dt - ref.at_rest(LAT, 0, 0, 0)[0][0]
    # interval averages of an OU process (closed forms, independent of the emulator's factorisation):
    # var = 2 s^2 tau^2 (h/tau - 1 + e^-h/tau) / h^2, cov(lag m >= 1) = s^2 tau^2 (1 - e^-h/tau)^2 e^-(m-1)h/tau / h^2
    a = math.exp(-dt / tau)
    var = 2 * sigma**2 * tau**2 * (dt / tau - 1 + a) / dt**2
    m = np.arange(0, 2000)
    rho = np.where(m == 0, 1.0, sigma**2 * tau**2 * (1 - a) ** 2 * a ** np.maximum(m - 1, 0) / dt**2 / var)
    # variance of the (known-mean) second moment: 2 var^2 sum_m rho_m^2 / n
    sd_var = var * math.sqrt(2 * (1 + 2 * np.sum(rho[1:] ** 2)) / n)
    assert abs(np.mean(r**2) - var) < 5 * sd_var
    # correlation at lag L = tau/dt: Bartlett's variance, rho symmetric in m
    L = int(round(tau / dt))
    rr = np.concatenate([rho[::-1], rho[1:]])
    idx = np.arange(-len(rho) + 1, len(rho))

    def rho_at(j):
        j = np.abs(j)
        return np.where(j < len(rho), rho[np.minimum(j, len(rho) - 1)], 0.0)

    bart = np.sum(rr**2 + rho_at(idx + L) * rho_at(idx - L) - 4 * rho[L] * rr * rho_at(idx - L)
                  + 2 * rr**2 * rho[L] ** 2) / n
    r_hat = np.mean(r[:-L] * r[L:]) / np.mean(r**2)
    assert abs(r_hat - rho[L]) < 5 * math.sqrt(bart)
    assert 0.3 < rho[L] < 0.4  # the lag is one tau: the test really probes the correlation time


def test_gauss_markov_starts_stationary_at_power_on():
    # the first interval's bias average has the stationary OU variance: the state at t=0 is a
    # N(0, sigma^2) draw, not zero. 2000 independent seeds -> relative std of the variance
    # estimate sqrt(2/2000) = 3.2 %; 5 sigma = 16 %
    sigma, tau, dt = 1e-4, 3600.0, 1 / 400
    vals = []
    for seed in range(2000):
        gm = GaussMarkov(np.full(3, sigma), np.full(3, tau), dt, np.random.default_rng(seed))
        vals.append(gm.integrals(1)[0][0] / dt)
    vals = np.array(vals)
    var = 2 * sigma**2 * tau**2 * (dt / tau - 1 + math.exp(-dt / tau)) / dt**2
    assert np.all(np.abs(np.mean(vals**2, axis=0) / var - 1) < 5 * math.sqrt(2 / 2000))


def test_ou_integral_variance_factor_is_continuous_across_its_two_branches():
    x = np.array([1e-8, 1e-4, 0.1, 0.4999999, 0.5, 0.5000001, 2.0, 50.0])
    f = _ou_integral_var_factor(x)
    direct = x - 2 * (1 - np.exp(-x)) + (1 - np.exp(-2 * x)) / 2
    # away from cancellation (x >= 0.1) the direct formula is accurate to ~1e-15 / x^3
    assert np.allclose(f[2:], direct[2:], rtol=1e-12)
    # small x: the leading term x^3 / 3 dominates (next term -x^4/4)
    assert f[0] == pytest.approx(x[0] ** 3 / 3, rel=1e-7)
    assert f[1] == pytest.approx(x[1] ** 3 / 3 - x[1] ** 4 / 4, rel=1e-8)


def _dither_cfg(output, randomisation, rate=1000.0):
    A = np.array([100.0, 200.0, 300.0]) * ref.ARCSEC
    return A, ImuConfig(latitude_rad=LAT, rate_hz=rate, gyro_weight_rad=1e-9,
                        dither=Dither(amplitude_rad=A, frequency_hz=(410.0, 430.0, 450.0),
                                      randomisation=randomisation, output=output))


def test_raw_dither_is_a_sinusoid_of_the_set_amplitude_and_frequency():
    A, cfg = _dither_cfg("raw", 0.0)
    n = 5000
    chunk = generate(cfg, np.random.default_rng(2), n)
    w = ref.at_rest(LAT, 0, 0, 0)[0]
    t = chunk.t_s
    resid = chunk.gyro_counts * 1e-9 - np.outer(t, w)  # = A (sin phi_k - sin phi_0) - [0, q)
    for i, f0 in enumerate((410.0, 430.0, 450.0)):
        X = np.column_stack([np.ones(n), np.sin(2 * np.pi * f0 * t), np.cos(2 * np.pi * f0 * t)])
        coef, *_ = np.linalg.lstsq(X, resid[:, i], rcond=None)
        fit_rms = np.sqrt(np.mean((resid[:, i] - X @ coef) ** 2))
        # unrandomised: an exact sinusoid up to quantisation (uniform in [0, q): rms <= q)
        assert fit_rms <= 1e-9
        assert math.hypot(coef[1], coef[2]) == pytest.approx(A[i], abs=2e-9)


def test_randomised_dither_keeps_its_mean_frequency_and_amplitude_bound():
    A, cfg = _dither_cfg("raw", 0.05)
    n = 20000  # 20 s
    chunk = generate(cfg, np.random.default_rng(2), n)
    w = ref.at_rest(LAT, 0, 0, 0)[0]
    resid = chunk.gyro_counts * 1e-9 - np.outer(chunk.t_s, w)
    for i, f0 in enumerate((410.0, 430.0, 450.0)):
        x = resid[:, i] - resid[:, i].mean()
        # peak-to-peak within 2A (+ quantisation q), and the phase covers the circle
        assert np.ptp(resid[:, i]) <= 2 * A[i] + 2e-9
        assert np.ptp(resid[:, i]) >= 2 * A[i] * 0.99
        # zero crossings: 2 f0 per second on average; the randomised phase walk over 20 s has
        # std f0 r sqrt(T dt / 3) = 1.7 cycles of 8200 (0.02 %); sampling at 1 kHz can miss a
        # crossing pair per cycle only when |sin| stays small over two samples: allow 2 %
        f_est = np.count_nonzero(np.diff(np.signbit(x))) / 2 / 20.0
        assert f_est == pytest.approx(f0, rel=0.02)
        # and it is no longer one sinusoid (the unrandomised fit above leaves rms <= q)
        t = chunk.t_s
        X = np.column_stack([np.ones(n), np.sin(2 * np.pi * f0 * t), np.cos(2 * np.pi * f0 * t)])
        coef, *_ = np.linalg.lstsq(X, resid[:, i], rcond=None)
        assert np.sqrt(np.mean((resid[:, i] - X @ coef) ** 2)) > 0.3 * A[i]


def test_stripped_dither_leaves_the_counts_untouched():
    _, cfg = _dither_cfg("stripped", 0.05)
    a = generate(cfg, np.random.default_rng(4), 3000)
    b = generate(ImuConfig(latitude_rad=LAT, rate_hz=1000.0, gyro_weight_rad=1e-9), np.random.default_rng(4), 3000)
    assert np.array_equal(a.gyro_counts, b.gyro_counts) and not a.dither_raw
    raw = generate(_dither_cfg("raw", 0.05)[1], np.random.default_rng(4), 10)
    assert raw.dither_raw

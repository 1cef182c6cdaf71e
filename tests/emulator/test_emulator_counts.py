"""Quantiser (remainder carried, exact long-run mean), counter wrap, and chunk invariance."""

import math

import numpy as np
import pytest

import emu_testref as ref
from emulator import (AccelErrors, Disturbance, Dither, GyroErrors, ImuChunk, ImuConfig, ImuGenerator,
                      TemperatureModel, generate)
from emulator.sensor import GM_BLOCK, RollingQuantiser


@pytest.mark.parametrize("x", [0.3 + 1e-7, 1 / 3, -0.7071067811865476, 12345.678901, 1e-6, -2.5])
def test_quantiser_carries_the_remainder_so_the_long_run_mean_is_exact(x):
    n = 200_000
    qz = RollingQuantiser(1e-6)
    counts = np.concatenate([qz.step(np.full((m, 3), x * 1e-6)) for m in (1, 7, 50_000, 149_992)])
    k = np.arange(1, n + 1)[:, None]
    resid = k * x - counts
    # floor of the accumulated value at every k: 0 <= k x - c_k < 1, up to the fixed-point
    # rounding of each increment (2**-33 count) and the float error of k * x (|k x| * 2e-16)
    slack = n * 2.0**-33 + abs(n * x) * 4e-16
    assert resid.min() >= -slack and resid.max() < 1 + slack
    # long-run mean: |c_n / n - x| < 1/n (+ slack / n)
    assert abs(counts[-1, 0] / n - x) < (1 + slack) / n


def test_a_quantiser_without_carry_would_fail_this_test():
    # rounding each increment independently (no carry) biases the mean by up to half a count per
    # sample; the floor property above catches it after a few samples
    x = 0.3
    naive = np.cumsum(np.full(100, np.floor(x)))
    assert (np.arange(1, 101) * x - naive).max() > 1


def test_quantiser_refuses_an_increment_that_would_wrap_ambiguously():
    q = RollingQuantiser(1.0)
    with pytest.raises(OverflowError, match="reaches 2\\*\\*31"):
        q.step(np.array([[0.0, 2.0**31, 0.0]]))
    with pytest.raises(OverflowError):
        q.step(np.array([[np.nan, 0.0, 0.0]]))


def test_counters_wrap_modulo_2_32_and_consecutive_differences_stay_unambiguous():
    # accel z at ~0.9 * 2**31 counts per sample: the unwrapped count passes 2**32 within 3 samples;
    # roll 180 deg flips z so that it runs negative too (x is level, y runs both ways by misalignment)
    rate = 50.0
    for roll in (0.0, math.pi):
        f_z = ref.at_rest(0.0, roll, 0.0, 0.0)[1][2]
        q = abs(f_z) / rate / (0.9 * 2**31)
        cfg = ImuConfig(latitude_rad=0.0, roll_rad=roll, rate_hz=rate, accel_weight_mps=q)
        c = generate(cfg, np.random.default_rng(0), 20).accel_counts
        assert np.abs(c[:, 2]).max() > 2**32  # it really wraps
        wire = c % 2**32
        assert wire.min() >= 0 and wire.max() < 2**32
        prev = np.vstack([np.zeros(3, dtype=np.int64), wire[:-1]])
        d = (wire - prev) % 2**32
        d = np.where(d >= 2**31, d - 2**32, d)  # a receiver's signed 32-bit difference
        assert np.array_equal(d, np.diff(np.vstack([np.zeros(3, dtype=np.int64), c]), axis=0))


def _full_config():
    return ImuConfig(
        latitude_rad=math.radians(36.37), roll_rad=0.01, pitch_rad=-0.02, heading_rad=1.0, rate_hz=400,
        gyro_weight_rad=1e-8, accel_weight_mps=1e-6,
        gyro=GyroErrors(bias_rad_per_s=1e-7, warmup_rad_per_s=5e-8, arw_rad_per_sqrt_s=1e-6,
                        gm_sigma_rad_per_s=(1e-6, 2e-6, 3e-6), gm_tau_s=(0.3, 1.0, 100.0), scale_factor_ppm=10,
                        misalignment_rad=1e-5),
        accel=AccelErrors(bias_mps2=2e-4, warmup_mps2=3e-4, warmup_form="rise", vrw_mps2_per_sqrt_hz=1e-4,
                          gm_sigma_mps2=5e-5, gm_tau_s=0.5, scale_factor_ppm=100, misalignment_rad=2e-5),
        temperature=TemperatureModel(enabled=True, gyro_tau_s=5.0, accel_tau_s=3.0),
        disturbance=Disturbance(sway_rph_amplitude_rad=(1e-4, 2e-4, 3e-4), sway_rph_frequency_hz=(1.0, 2.0, 0.5),
                                vibration_amplitude_mps2=(0.1, 0.2, 0.3), vibration_frequency_hz=(20, 33, 77)),
        dither=Dither(amplitude_rad=4e-4, output="raw", randomisation=0.1),
    )


FIELDS = ("k", "t_s", "gyro_counts", "accel_counts", "truth_roll_rad", "truth_pitch_rad", "truth_heading_rad",
          "gyro_temp_degC", "accel_temp_degC", "warming_up")


@pytest.mark.parametrize("sizes", [
    [1] * 300 + [2700],
    [GM_BLOCK - 1, 1, GM_BLOCK, GM_BLOCK + 1, 2 * GM_BLOCK - 1, 3000 - (5 * GM_BLOCK)],
    "random",
])
def test_chunking_never_changes_a_bit(sizes):
    cfg = _full_config()
    n = 3000
    whole = generate(cfg, np.random.default_rng(42), n)
    if sizes == "random":
        r = np.random.default_rng(9)
        sizes = []
        while sum(sizes) < n:
            sizes.append(int(min(r.integers(1, 400), n - sum(sizes))))
    gen = ImuGenerator(cfg, np.random.default_rng(42))
    parts = [gen.next_chunk(m) for m in sizes]
    assert sum(len(p) for p in parts) == n
    joined = ImuChunk.concatenate(parts)
    for name in FIELDS:
        assert np.array_equal(getattr(joined, name), getattr(whole, name)), name
    assert gen.samples_generated == n


def test_same_seed_same_counts_other_seed_other_counts():
    cfg = _full_config()
    a = generate(cfg, np.random.default_rng(1), 500)
    b = generate(cfg, np.random.default_rng(1), 500)
    c = generate(cfg, np.random.default_rng(2), 500)
    assert np.array_equal(a.gyro_counts, b.gyro_counts) and np.array_equal(a.accel_counts, b.accel_counts)
    assert not np.array_equal(a.gyro_counts, c.gyro_counts)


def test_zero_sample_chunk_and_bad_sizes():
    gen = ImuGenerator(ImuConfig(latitude_rad=0.2), np.random.default_rng(0))
    assert len(gen.next_chunk(0)) == 0
    assert gen.next_chunk(3).k.tolist() == [1, 2, 3]
    with pytest.raises(ValueError, match="n_samples must be in 0..1073741824, got -1"):
        gen.next_chunk(-1)
    with pytest.raises(TypeError):
        gen.next_chunk(2.5)
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        ImuGenerator(ImuConfig(latitude_rad=0.2), 42)

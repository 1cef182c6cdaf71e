"""The vectorised generator (issue 19) gives the same counts, bit for bit, as before it.

Two ways: against references that are the code as it was (the sway quadrature through
``BaseMotion._body_vectors`` on strided (n, 4, 3) arrays, the dither and the quantiser as written
before), compared with ``array_equal``; and against SHA-256 fingerprints of whole chunk sequences
recorded from main at 91661b9 (before the change) on this project's reference platform, checked only
there, since the last bit of ``sin`` depends on the platform's libm.
"""

import hashlib
import platform

import numpy as np
import pytest

from emulator.benchmark import disturbed_config, nav_grade_config
from emulator.config import ImuConfig
from emulator.generator import ImuGenerator
from emulator.motion import _GL_NODES, _GL_WEIGHTS, BaseMotion
from emulator.sensor import RollingQuantiser

FIELDS = ("k", "t_s", "gyro_counts", "accel_counts", "truth_roll_rad", "truth_pitch_rad", "truth_heading_rad",
          "gyro_temp_degC", "accel_temp_degC", "warming_up")
SIZES = [1, 7, 64, 100, 1000, 4096, 12345]  # across GM blocks (64), sway blocks (4096) and generator pieces (8192)

# recorded with numpy 2.4.6 on x86_64 Linux from main at 91661b9, seed 7, chunks of SIZES in turn
RECORDED = {
    "ideal": "18d7bc96de4f55db06c37b85bc4df0c030b52b1ca00395e540c85608e3dc252e",
    "nav": "c07a7405c7a0aa8d4e75b9f4d8149821c2230eb7a138092de557c7a6398c60fe",
    "disturbed": "2811379668a6e54af2cdaea5cfcf13ed019334f7a59eff9106708592c5e8b96c",
    "disturbed100": "5dedb57b1f22e3702ef8aab08c0d52b2b2b69275bca6de0dc890f2bade9004ca",
}
CONFIGS = {"ideal": lambda: ImuConfig(latitude_rad=0.6), "nav": nav_grade_config, "disturbed": disturbed_config,
           "disturbed100": lambda: disturbed_config(100.0)}


def _fingerprint(cfg) -> str:
    h = hashlib.sha256()
    g = ImuGenerator(cfg, np.random.default_rng(7))
    for m in SIZES:
        c = g.next_chunk(m)
        for f in FIELDS:
            h.update(np.ascontiguousarray(getattr(c, f)).tobytes())
    return h.hexdigest()


@pytest.mark.skipif(not (np.__version__ == "2.4.6" and platform.machine() == "x86_64" and platform.system() == "Linux"),
                    reason="fingerprints recorded with numpy 2.4.6 on x86_64 Linux (libm's last bit is platform's)")
@pytest.mark.parametrize("name", sorted(RECORDED))
def test_chunks_match_the_fingerprints_from_before(name):
    assert _fingerprint(CONFIGS[name]()) == RECORDED[name]


def _old_sway_increments(m: BaseMotion, k):
    """BaseMotion.increments under sway as it was: strided (n, 4, 3) arrays through _body_vectors."""
    dt = m.dt
    t_mid = (k - 0.5) * dt
    t_nodes = t_mid[:, None] + (0.5 * dt) * _GL_NODES[None, :]
    w = (0.5 * dt) * _GL_WEIGHTS
    a_mid = np.multiply.outer(t_mid, m.sway_w)[:, None, :]
    off = np.multiply.outer((0.5 * dt) * _GL_NODES, m.sway_w)[None, :, :]
    s_mid, c_mid = np.sin(a_mid), np.cos(a_mid)
    s_off, c_off = np.sin(off), np.cos(off)
    w_b, f_b = m._body_vectors(t_nodes, s_mid * c_off + c_mid * s_off, c_mid * c_off - s_mid * s_off)
    dtheta = w_b[:, 0] * w[0] + w_b[:, 1] * w[1] + w_b[:, 2] * w[2] + w_b[:, 3] * w[3]
    dv = f_b[:, 0] * w[0] + f_b[:, 1] * w[1] + f_b[:, 2] * w[2] + f_b[:, 3] * w[3]
    arg = np.multiply.outer(t_mid, m.vib_w)
    dv = dv + (2.0 * m.vib_amp / m.vib_w) * np.sin(arg) * np.sin(0.5 * m.vib_w * dt)
    return dtheta, dv


@pytest.mark.parametrize("first,n", [(1, 1), (1, 5000), (123456, 9000), (10**7, 3)])
def test_sway_and_vibration_increments_equal_the_strided_reference(first, n):
    m = BaseMotion(disturbed_config())
    k = np.arange(first, first + n, dtype=np.int64)
    dtheta, dv = m.increments(k)
    ref_theta, ref_v = _old_sway_increments(m, k)
    assert np.array_equal(dtheta, ref_theta) and np.array_equal(dv, ref_v)


def test_dither_increments_equal_the_reference():
    cfg = disturbed_config()
    g = ImuGenerator(cfg, np.random.default_rng(3))
    rng = np.random.default_rng(0)
    phase0 = rng.random(3)
    g._dither_phase = phase0.copy()
    g._dither_rng = np.random.default_rng(11)
    got = np.concatenate([g._dither_increments(m) for m in (1, 500, 4999)])
    # as it was written: u, f0 (1 + r (2u - 1)) dt, cumsum from the carried phase, amp diff sin
    ref_rng, phase, out = np.random.default_rng(11), phase0.copy(), []
    for m in (1, 500, 4999):
        u = ref_rng.random((m, 3))
        acc = np.vstack([phase, g._dither_f0 * (1.0 + g._dither_r * (2.0 * u - 1.0)) * g.dt])
        p = np.cumsum(acc, axis=0)
        phase = p[-1].copy()
        out.append(g._dither_amp * np.diff(np.sin(2.0 * np.pi * p), axis=0))
    assert np.array_equal(got, np.concatenate(out))


def test_quantiser_equals_the_reference_and_still_refuses_overflow():
    inc = np.random.default_rng(5).normal(0.0, 1e-3, (7000, 3))
    q = RollingQuantiser(1e-6)
    got = q.step(inc)
    X = np.rint(inc / 1e-6 * float(1 << 32)).astype(np.int64)  # the fixed point of the old code
    ref = np.cumsum(X >> 32, axis=0) + (np.cumsum(X & ((1 << 32) - 1), axis=0) >> 32)
    assert np.array_equal(got, ref)
    for bad in (np.full((2, 3), 2.0**31 * 1e-6), np.full((2, 3), -(2.0**31) * 1e-6), np.full((2, 3), np.nan)):
        with pytest.raises(OverflowError, match="reaches 2\\*\\*31"):
            RollingQuantiser(1e-6).step(bad)

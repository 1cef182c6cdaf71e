"""Earth model and rotations of the emulator against closed forms and the conventions."""

import math

import numpy as np
import pytest

import emu_testref as ref
from emulator import earth, rotation


def test_gravity_at_equator_and_pole_are_the_wgs84_values():
    # Somigliana gives exactly g_e at L = 0 and g_p = g_e (1 + k) / sqrt(1 - e^2) at the pole;
    # WGS-84 publishes g_p = 9.8321849378 m/s^2 (10 significant digits -> 1e-9 tolerance)
    assert earth.gravity_mps2(0.0) == 9.7803253359
    assert earth.gravity_mps2(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-9)


@pytest.mark.parametrize("lat_deg", [-80, -36.37, 0, 12.5, 45, 89])
def test_gravity_matches_the_conventions_formula_with_height(lat_deg):
    lat = math.radians(lat_deg)
    for h in (0.0, 250.0, 3000.0):
        # same formula evaluated independently: agreement to float rounding (1e-15 relative)
        assert earth.gravity_mps2(lat, h) == pytest.approx(ref.gravity(lat, h), rel=1e-14)
    assert np.allclose(earth.gravity_mps2(np.array([lat, lat]), 100.0), ref.gravity(lat, 100.0), rtol=1e-14)


def test_earth_rate_in_enu():
    lat = math.radians(36.37)
    assert np.allclose(earth.omega_ie_n(lat), ref.omega_ie_n(lat), rtol=0, atol=1e-20)


ANGLES = [(0, 0, 0), (0.1, -0.2, 0.3), (-2.5, 1.2, 5.9), (3.0, -1.5, 1.0), (0.7, 0.4, 3.2)]


@pytest.mark.parametrize("roll,pitch,heading", ANGLES)
def test_dcm_matches_the_conventions_and_round_trips(roll, pitch, heading):
    C = rotation.dcm_from_euler(roll, pitch, heading)
    assert np.allclose(C, ref.C_b_n(roll, pitch, heading), atol=1e-15)
    # orthonormal with det +1: 1e-15 is a few ulps of the products of cosines
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-15)
    r, p, h = rotation.euler_from_dcm(C)
    # angles back to a few ulps (1e-12 covers asin/atan2 conditioning away from |pitch| = pi/2)
    assert r == pytest.approx(math.remainder(roll, 2 * math.pi), abs=1e-12)
    assert p == pytest.approx(pitch, abs=1e-12)
    assert h == pytest.approx(heading % (2 * math.pi), abs=1e-12)


def test_dcm_axes_point_where_the_conventions_say():
    # heading 90 deg: forward (body y) points East
    assert np.allclose(rotation.dcm_from_euler(0, 0, math.pi / 2) @ [0, 1, 0], [1, 0, 0], atol=1e-15)
    # pitch +30 deg: nose up
    assert np.allclose(rotation.dcm_from_euler(0, math.radians(30), 0) @ [0, 1, 0], [0, math.cos(math.radians(30)), 0.5])
    # roll +30 deg: right wing (body x) down
    assert (rotation.dcm_from_euler(math.radians(30), 0, 0) @ [1, 0, 0])[2] == pytest.approx(-0.5)


def test_dcm_vectorised_shapes():
    r = np.array([0.1, 0.2, 0.3])
    C = rotation.dcm_from_euler(r, -r, 2 * r)
    assert C.shape == (3, 3, 3)
    for i in range(3):
        assert np.allclose(C[i], ref.C_b_n(r[i], -r[i], 2 * r[i]), atol=1e-15)
    rr, pp, hh = rotation.euler_from_dcm(C)
    assert np.allclose(rr, r) and np.allclose(pp, -r) and np.allclose(hh, 2 * r)


def test_body_rate_from_euler_rates_matches_finite_differences_and_the_hand_formula():
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = rng.uniform([-3, -1.4, 0], [3, 1.4, 6.2])
        d = rng.uniform(-1, 1, 3)  # Euler rates, rad/s
        h = 1e-6
        Cp = ref.C_b_n(*(e + h * d))
        Cm = ref.C_b_n(*(e - h * d))
        C = ref.C_b_n(*e)
        W = C.T @ (Cp - Cm) / (2 * h)  # skew(omega_nb_b) + O(h^2)
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        w = rotation.omega_nb_b_from_euler_rates(e[0], e[1], d[0], d[1], d[2])
        # central difference: truncation ~ h^2 |d|^3 ~ 1e-12, rounding ~ eps/h ~ 2e-10
        assert np.allclose(w, w_fd, atol=1e-8)
        assert np.allclose(w, ref.omega_nb_b(e[0], e[1], d[0], d[1], d[2]), atol=1e-15)

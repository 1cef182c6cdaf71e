"""Predictions of the alignment modes that are not the fixed-gain loop on (compensated) inputs.

``fixed-gain`` and ``thermal`` are the loop's exact solution (bench/oracle/prediction.py; the
thermal mode through the residual inputs of bench/oracle/thermal.py). ``kalman`` is predicted here
by integrating the linear error model of the DUT's filter (docs/theory.md, "kalman"):

- deterministic part: the error state ``x = (phi_E, phi_N, phi_U, dv_E, dv_N, r_E, r_N)`` with
  ``r = b_true - b_hat`` obeys ``x' = F_true x + u(t)``, ``u = (-eps_n, -(phi x b_n)_E,N, db_E/dt,
  db_N/dt)`` (the one second-order term kept: the heading error turning the horizontal bias)
  (the sensor errors resolved in n, from the scenario), per update interval T (``Phi_T x + Gamma_T
  u(t_mid) T`` per update interval T, the inputs at its midpoint); at each of the DUT's updates the
  correction is ``x <- (I - K_j H) x`` with the DUT's gains ``K_j`` (the same Riccati recursion
  from the DUT's design in [alignment.kalman]; the gains do not depend on the data);
- random part: the covariance of the same closed-loop error with the velocity counts'
  quantisation (uniform, ``q_v^2 / 12`` per measurement) and the scenario's white sensor noise
  (VRW, ARW) as process noise: ``P <- (I - K H)(Phi P Phi' + Q_true)(I - K H)' + K R_q K'``.

``kalman_response(s, t)`` returns both per output (roll, pitch, heading) at the sample nearest t.
"""

from __future__ import annotations

import math

import numpy as np

from bench.oracle.conventions import DPRH, OMEGA_IE, UGPRHZ, DEG, wrap_pi
from bench.oracle.inputs import inputs_of, sample_times, sensor_terms, tilt_errors
from bench.oracle.model import m1

__all__ = ["kalman_response", "uses_loop_model"]


def uses_loop_model(s) -> bool:
    """True when the mode's errors are the loop's solution (fixed-gain, thermal; rate-fit with its
    own azimuth from the loop's control rates, :func:`ratefit_fit`)."""
    return getattr(s.alignment, "mode", "fixed-gain") in ("fixed-gain", "thermal", "rate-fit")


def _status_period_samples(s) -> int:
    try:
        from dbc.cycles import stream_cycles_ms  # the DBC's numbers without cantools

        ms = stream_cycles_ms(s.imu.layout)["imu_status"][0]
    except Exception:  # pragma: no cover - the shipped contracts have the stream
        ms = 100.0
    return max(1, round(ms / 1000.0 * s.imu.rate_hz))


def reported_temperature(s, k: np.ndarray) -> np.ndarray:
    """The accelerometer temperature the DUT holds after sample k: the block's at the last
    IMU_STATUS (every status cycle, from the contract), NaN before the first; unquantised."""
    n_s = _status_period_samples(s)
    ks = (np.asarray(k) // n_s) * n_s
    temp = s.imu.temperature
    if temp is None:
        T = np.full(ks.shape, 45.0)
    else:
        T = temp.accel_stable_degC - (temp.accel_stable_degC - temp.ambient_degC) * np.exp(-ks / s.imu.rate_hz / temp.accel_tau_s)
    return np.where(ks > 0, T, np.nan)


def ratefit_fit(m, s, t: np.ndarray) -> dict[str, np.ndarray]:
    """The rate-fit DUT's least squares on the loop's integrated control rates (docs/theory.md,
    "rate-fit"): ``W(t_i) = a tau_i + c dT_i`` over every sample of the window, at the samples of t.

    Returns ``a_e``, ``a_n`` (the constant parts, rad/s; the plain means where the fit is
    singular), ``c_e`` (rad per degC), ``gain`` (sum |g_i| of the weights giving a_E from the
    W_i, 1/s) and ``amplification`` (``tau sum |g_i|``: 1 for the plain mean).
    """
    rate, dt = m.rate_hz, m.dt
    n0 = round(m.t_a * rate)
    k_t = np.round(t * rate).astype(np.int64)
    k_max = int(max(k_t.max(), n0 + 1))
    ks = np.arange(n0 + 1, k_max + 1)
    tau = (ks - n0) * dt
    we, wn = m.L.mean_rates(np.full(ks.shape, m.t_a), ks * dt)
    WE, WN = we * tau, wn * tau
    T = reported_temperature(s, ks)
    T0 = T[0] if np.isfinite(T[0]) else np.nan
    dT = np.where(np.isfinite(T) & np.isfinite(T0), T - T0, 0.0)
    S = {n: np.cumsum(v) for n, v in (("tt", tau * tau), ("tT", tau * dT), ("TT", dT * dT), ("tWE", tau * WE),
                                      ("TWE", dT * WE), ("tWN", tau * WN), ("TWN", dT * WN))}
    out = {n: np.full(t.shape, np.nan) for n in ("a_e", "a_n", "c_e", "gain", "amplification")}
    for i, k in enumerate(k_t):
        j = int(k - n0 - 1)
        if j < 0:
            continue
        stt, stT, sTT = S["tt"][j], S["tT"][j], S["TT"][j]
        det = stt * sTT - stT * stT
        if det > 1e-9 * stt * sTT and det > 0.0:
            out["a_e"][i] = (sTT * S["tWE"][j] - stT * S["TWE"][j]) / det
            out["a_n"][i] = (sTT * S["tWN"][j] - stT * S["TWN"][j]) / det
            out["c_e"][i] = (stt * S["TWE"][j] - stT * S["tWE"][j]) / det
            g = (sTT * tau[:j + 1] - stT * dT[:j + 1]) / det
            out["gain"][i] = float(np.sum(np.abs(g)))
        else:
            out["a_e"][i], out["a_n"][i] = WE[j] / tau[j], WN[j] / tau[j]
            out["c_e"][i] = 0.0
            out["gain"][i] = 1.0 / tau[j]
        out["amplification"][i] = out["gain"][i] * tau[j]
    return out


def _transition(g: float, omega_n: float, omega_u: float, T: float):
    F = np.zeros((7, 7))
    F[0, 1], F[0, 2] = omega_u, -omega_n
    F[1, 0] = -omega_u
    F[2, 0] = omega_n
    F[3, 1], F[3, 5] = -g, 1.0
    F[4, 0], F[4, 6] = g, 1.0
    Phi = np.eye(7)
    Gam = np.eye(7)  # sum (F T)^n / (n + 1)!
    term = np.eye(7)
    for n in range(1, 30):
        term = term @ (F * T) / n
        Phi = Phi + term
        Gam = Gam + term / (n + 1)
    return F, Phi, Gam


def _terms_value(terms, t, order: int = 0) -> np.ndarray:
    """sum vec lambda^order e^(lambda t) over (label, lambda, vec) terms, (3,)."""
    out = np.zeros(3)
    for _, lam, v in terms:
        out = out + np.asarray(v) * lam ** order * math.exp(lam * t)
    return out


def _window_mean(terms, t0: float, T: float) -> np.ndarray:
    out = np.zeros(3)
    for _, lam, v in terms:
        out = out + np.asarray(v) * math.exp(lam * t0) * float(m1(lam * T))
    return out


def kalman_response(s, t_s) -> dict[str, np.ndarray]:
    """Deterministic errors and their sigmas (``sigma_roll`` ...) of the kalman mode at ``t_s``."""
    t = np.atleast_1d(np.asarray(t_s, float)).ravel()
    m = inputs_of(s)
    kc = s.alignment.kalman
    lat, lat_dut = m.lat, m.lat_dut
    rate, dt = m.rate_hz, m.dt
    from bench.oracle.conventions import gravity_mps2

    g_dut = gravity_mps2(lat_dut, s.site.height_m)
    sens = sensor_terms(s, m.C, m.g, lat)
    acc, gyr = sens["accel"], sens["gyro"]
    OcL, OsL = OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)
    # the DUT's filter
    n_upd = max(1, round(kc.update_s * rate))
    T = n_upd * dt
    _, Phi_T, _ = _transition(g_dut, OMEGA_IE * math.cos(lat_dut), OMEGA_IE * math.sin(lat_dut), T)
    qg, qa = kc.gyro_noise_rad_per_sqrt_s ** 2 * T, kc.accel_noise_mps2_per_sqrt_hz ** 2 * T
    Q = np.diag([qg, qg, qg, qa, qa, 0.0, 0.0])
    R = np.eye(2) * kc.velocity_sigma_mps ** 2
    P = np.diag([kc.tilt_sigma_rad ** 2] * 2 + [kc.heading_sigma_rad ** 2] + [kc.velocity_sigma_mps ** 2] * 2
                + [kc.bias_sigma_mps2 ** 2] * 2)
    # the truth's error dynamics (f = G up; the DUT removes its own latitude's Earth rate)
    _, Phi_dt, Gam_dt = _transition(m.G, OcL, OsL, dt)
    _, Phi_true_T, _ = _transition(m.G, OcL, OsL, T)
    q_v = s.alignment.accel_weight_mps
    R_q = np.eye(2) * q_v ** 2 / 12.0
    vrw = np.asarray(s.imu.accel.vrw_ugprhz) * UGPRHZ
    arw = np.asarray(s.imu.gyro.arw_dprh) * DPRH
    C = m.C
    qv_n = (C ** 2) @ (vrw ** 2) * T
    qw_n = (C ** 2) @ (arw ** 2) * T
    Q_true = np.diag([qw_n[0], qw_n[1], qw_n[2], qv_n[0], qv_n[1], 0.0, 0.0])
    # initial state at fine start
    t_c0, T_c, t_f, _ = sample_times(s)
    n_f = round(t_f * rate)
    phi_e0, phi_n0 = m.L.z0.real, -m.L.z0.imag
    if s.alignment.initial == "given":
        phi_u0 = float(wrap_pi(s.alignment.initial_heading_deg * DEG - m.truth[2]))
    else:  # the analytic coarse alignment's heading: -eps_E / (Omega cos L) + tan L b_E / g (means)
        mb, me = _window_mean(acc, t_c0, T_c), _window_mean(gyr, t_c0, T_c)
        phi_u0 = -me[0] / OcL + math.tan(lat) * mb[0] / m.G
    b0 = _terms_value(acc, t_f)
    x = np.array([phi_e0, phi_n0, phi_u0, 0.0, 0.0, b0[0], b0[1]])
    X = np.stack([x, x], axis=1)  # column 0: the linear model; column 1: with the second-order input
    Pt = np.zeros((7, 7))
    k_want = np.round(t * rate).astype(np.int64)
    n_end = int(max(k_want.max(), n_f))
    states = {}
    sig = {}
    want = set(int(k) for k in k_want if k > n_f)
    I7 = np.eye(7)
    # integrate update interval by update interval (inputs at the interval's midpoint: they change on
    # the warm-up's time scale, the interval is n_upd samples); a requested sample between updates
    # is reached from the last update with the partial-interval transition
    part = [_transition(m.G, OcL, OsL, j * dt)[1:] for j in range(1, n_upd + 1)]
    want_by_interval: dict[int, list[int]] = {}
    for kk in sorted(want):
        want_by_interval.setdefault((kk - n_f - 1) // n_upd, []).append(kk)

    def inputs(X, tm):
        eps = _terms_value(gyr, tm)
        bd = _terms_value(acc, tm, order=1)
        b = _terms_value(acc, tm)
        U = np.zeros((7, 2))
        U[:, 0] = U[:, 1] = (-eps[0], -eps[1], -eps[2], 0.0, 0.0, bd[0], bd[1])
        x2 = X[:, 1]
        # the bias as the DUT resolves it, C_est b_b = b_n - phi x b_n (second order: the heading
        # error turning the horizontal bias), along the second trajectory only
        U[3, 1] += -(x2[1] * b[2] - x2[2] * b[1])
        U[4, 1] += -(x2[2] * b[0] - x2[0] * b[2])
        return U

    n_int = (n_end - n_f + n_upd - 1) // n_upd
    env = np.zeros(7)  # running maximum of |second-order trajectory - linear one| per state
    envs = {}
    for j in range(n_int):
        k0 = n_f + j * n_upd
        for kk in want_by_interval.get(j, ()):
            span = kk - k0
            Ph, Gm = part[span - 1]
            Xk = Ph @ X + (Gm @ inputs(X, (k0 + 0.5 * span) * dt)) * (span * dt)
            if span == n_upd:
                continue  # reached after the update below
            states[kk] = Xk
            sig[kk] = np.sqrt(np.maximum(np.diag(Pt)[:3], 0.0))
            envs[kk] = np.maximum(env, np.abs(Xk[:, 1] - Xk[:, 0]))
        Ph, Gm = part[n_upd - 1]
        X = Ph @ X + (Gm @ inputs(X, (k0 + 0.5 * n_upd) * dt)) * T
        P = Phi_T @ P @ Phi_T.T + Q
        K = P[:, 3:5] @ np.linalg.inv(P[3:5, 3:5] + R)
        IKH = I7.copy()
        IKH[:, 3:5] -= K
        P = IKH @ P @ IKH.T + K @ R @ K.T
        X = IKH @ X
        Pt = IKH @ (Phi_true_T @ Pt @ Phi_true_T.T + Q_true) @ IKH.T + K @ R_q @ K.T
        kk = k0 + n_upd
        env = np.maximum(env, np.abs(X[:, 1] - X[:, 0]))
        if kk in want:
            states[kk] = X.copy()
            sig[kk] = np.sqrt(np.maximum(np.diag(Pt)[:3], 0.0))
            envs[kk] = env.copy()
    nan = np.full(t.shape, np.nan)
    out = {n: nan.copy() for n in ("roll", "pitch", "heading", "sigma_roll", "sigma_pitch", "sigma_heading",
                                   "phi_e", "phi_n", "phi_u", "second_roll", "second_pitch", "second_heading")}
    for i, k in enumerate(k_want):
        if k not in states:
            continue
        xs, x2 = states[k][:, 0], states[k][:, 1]
        r, p, h = tilt_errors(m, np.array([xs[0], x2[0]]), np.array([xs[1], x2[1]]))
        out["roll"][i], out["pitch"][i] = float(r[0]), float(p[0])
        out["heading"][i] = float(wrap_pi(h[0] + xs[2]))
        # the neglected input's response is bounded by its running maximum so far (its shape is not
        # trusted: the DUT's own second-order terms partly cancel it), per output
        e = envs[k]
        out["second_roll"][i] = max(abs(float(r[1] - r[0])), e[0] + e[1])
        out["second_pitch"][i] = max(abs(float(p[1] - p[0])), e[0] + e[1])
        out["second_heading"][i] = max(abs(float(wrap_pi(h[1] + x2[2] - h[0] - xs[2]))), e[2])
        out["phi_e"][i], out["phi_n"][i], out["phi_u"][i] = xs[0], xs[1], xs[2]
        se, sn, su = sig[k]
        out["sigma_roll"][i] = math.hypot(se, sn)
        out["sigma_pitch"][i] = math.hypot(se, sn)
        out["sigma_heading"][i] = su
    out["t_fine_start_s"] = t_f
    out["n_update"] = n_upd
    return out


def kalman_prediction_arrays(s, t: np.ndarray) -> dict[str, np.ndarray]:
    """The kalman mode's prediction as the Prediction's fields (the heading is published directly:
    instantaneous = averaged = the solution's heading; no control rates)."""
    o = kalman_response(s, t)
    _, _, t_f, t_a = sample_times(s)
    avg = np.isfinite(o["heading"]) & (t > t_a + 0.5 / s.imu.rate_hz)
    nan = np.full(t.shape, np.nan)
    return {"roll_err_rad": o["roll"], "pitch_err_rad": o["pitch"], "heading_err_rad": o["heading"],
            "heading_inst_err_rad": o["heading"], "heading_avg_err_rad": np.where(avg, o["heading"], np.nan),
            "averaged": avg, "phi_e_rad": o["phi_e"], "phi_n_rad": o["phi_n"], "ctrl_rate_e_radps": nan,
            "ctrl_rate_n_radps": nan, "vel_e_mps": nan, "vel_n_mps": nan, "t_fine_start_s": t_f, "t_avg_start_s": t_a,
            "heading_point_err_rad": o["heading"]}


def kalman_tolerance_terms(s, t: np.ndarray) -> tuple[dict[str, dict[str, np.ndarray]], np.ndarray]:
    """``(terms[output][name], on)`` of the kalman mode's band (docs/theory.md, "kalman"):

    - ``wire``: 1 LSB of the attitude signals;
    - ``quantisation_gyro``: the gyro counts' accumulated angle is within one weight of the truth
      (the remainder is carried): ``q_g`` on every angle, directly (the strapdown solution
      integrates the angle);
    - ``second_order``: the response to the neglected input ``-phi x b_n`` (the heading error
      turning the horizontal bias), computed along the trajectory: its running maximum of
      ``|x_2 - x|`` so far (a bound, not a shape: the DUT's run shows a smaller effect);
    - ``timing``: the largest change of the prediction when t moves by one sample either way;
    - ``sigma_kalman``: the covariance of the closed-loop error from the velocity counts'
      quantisation (white, ``q_v^2/12`` per update) and the white sensor noise (VRW, ARW).
    """
    from bench.oracle.conventions import ARCSEC

    dt = 1.0 / s.imu.rate_hz
    n = t.shape[0]
    o = kalman_response(s, np.concatenate([t, t - dt, t + dt]))
    on = np.isfinite(o["heading"][:n])
    q_g = s.alignment.gyro_weight_arcsec * ARCSEC
    terms: dict[str, dict[str, np.ndarray]] = {}
    for out_name, key in (("roll", "roll"), ("pitch", "pitch"), ("heading_inst", "heading"), ("heading_avg", "heading")):
        v = o[key]
        d = [np.abs(np.nan_to_num(v[n * j:n * (j + 1)] - v[:n])) for j in (1, 2)]
        if key == "heading":
            d = [np.abs(np.nan_to_num(wrap_pi(v[n * j:n * (j + 1)] - v[:n]))) for j in (1, 2)]
        terms[out_name] = {
            "wire": np.full(n, 1e-8), "quantisation_gyro": np.full(n, q_g),
            "second_order": np.nan_to_num(o[f"second_{key}"][:n]), "timing": np.maximum(d[0], d[1]),
            "transient": np.zeros(n),  # the response from the known initial state is computed, not bounded
            "sigma_kalman": np.nan_to_num(o[f"sigma_{key}"][:n]),
        }
    return terms, on

"""Scenario -> the emulator's and the DUT shim's own configurations (the only such mapping).

The emulator and the shim never see a scenario file: each has its own frozen configuration in
SI units. Unit conversions happen here, once, with the factors of :mod:`emulator.units`
(docs/conventions.md).
"""

from __future__ import annotations

from bench.errors import ScenarioError
from bench.faults import build_faults, fault_records as _fault_records
from emulator.units import ARCSEC, DEG, DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ


def _v(x, f):
    return tuple(float(a) * f for a in x)


def run_end_s(scenario) -> float:
    """The run ends at start_s + coarse_s + fine_s after power-on (or at run.duration_s when set)."""
    if scenario.run.duration_s is not None:
        return float(scenario.run.duration_s)
    a = scenario.alignment
    return float(a.start_s + (a.coarse_s or 0.0) + a.fine_s)


def imu_config(scenario):
    """The emulator's ImuConfig; an inconsistent scenario raises ScenarioError naming the field."""
    import emulator

    try:
        return _imu_config(scenario)
    except emulator.ConfigError as err:
        raise ScenarioError(f"{scenario.name}: emulator: {err}") from err


def _imu_config(scenario):
    import emulator

    s = scenario
    g, a = s.imu.gyro, s.imu.accel
    temp = s.imu.temperature
    tm = emulator.TemperatureModel()
    if temp is not None:
        tm = emulator.TemperatureModel(enabled=True, ambient_degC=temp.ambient_degC, gyro_stable_degC=temp.gyro_stable_degC,
                                       accel_stable_degC=temp.accel_stable_degC, gyro_tau_s=temp.gyro_tau_s,
                                       accel_tau_s=temp.accel_tau_s, warming_threshold_degC=temp.warming_threshold_degC,
                                       gyro_bias_lag_s=temp.gyro_bias_lag_s, accel_bias_lag_s=temp.accel_bias_lag_s)
    gyro = emulator.GyroErrors(
        bias_rad_per_s=_v(g.bias_dph, DEG_PER_H), warmup_rad_per_s=_v(g.warmup_dph, DEG_PER_H),
        warmup_tau_s=None if temp is not None else g.warmup_tau_s, warmup_form=g.warmup_form,
        arw_rad_per_sqrt_s=_v(g.arw_dprh, DEG_PER_SQRT_H), gm_sigma_rad_per_s=_v(g.gm_sigma_dph, DEG_PER_H), gm_tau_s=tuple(g.gm_tau_s),
        scale_factor_ppm=tuple(g.scale_factor_ppm), misalignment_rad=_v(g.misalignment_arcsec, ARCSEC))
    accel = emulator.AccelErrors(
        bias_mps2=_v(a.bias_ug, UG), warmup_mps2=_v(a.warmup_ug, UG),
        warmup_tau_s=None if temp is not None else a.warmup_tau_s, warmup_form=a.warmup_form,
        vrw_mps2_per_sqrt_hz=_v(a.vrw_ugprhz, UG_PER_SQRT_HZ), gm_sigma_mps2=_v(a.gm_sigma_ug, UG), gm_tau_s=tuple(a.gm_tau_s),
        scale_factor_ppm=tuple(a.scale_factor_ppm), misalignment_rad=_v(a.misalignment_arcsec, ARCSEC))
    dist = emulator.Disturbance()
    if s.imu.disturbance is not None:
        d = s.imu.disturbance
        dist = emulator.Disturbance(sway_rph_amplitude_rad=_v(d.sway_rph_amplitude_deg, DEG),
                                    sway_rph_frequency_hz=tuple(d.sway_rph_frequency_hz),
                                    vibration_amplitude_mps2=tuple(d.vibration_amplitude_mps2),
                                    vibration_frequency_hz=tuple(d.vibration_frequency_hz))
    dither = emulator.Dither()
    if s.imu.dither is not None:
        d = s.imu.dither
        dither = emulator.Dither(amplitude_rad=_v(d.amplitude_arcsec, ARCSEC), frequency_hz=tuple(d.frequency_hz),
                                 randomisation=d.randomisation, output=d.output)
    return emulator.ImuConfig(
        latitude_rad=s.site.latitude_deg * DEG, height_m=s.site.height_m,
        roll_rad=s.truth.roll_deg * DEG, pitch_rad=s.truth.pitch_deg * DEG, heading_rad=s.truth.heading_deg * DEG,
        rate_hz=float(s.imu.rate_hz), gyro_weight_rad=s.imu.gyro_weight_arcsec * ARCSEC,
        accel_weight_mps=s.imu.accel_weight_mps, gyro=gyro, accel=accel, temperature=tm, disturbance=dist,
        dither=dither)


def shim_config(scenario):
    """The DUT shim's ShimConfig; an inconsistent scenario raises ScenarioError naming the field."""
    import dut_shim

    try:
        return _shim_config(scenario)
    except dut_shim.ConfigError as err:
        raise ScenarioError(f"{scenario.name}: dut shim: {err}") from err


def _shim_config(scenario):
    import dut_shim
    import dut_shim.config

    s = scenario
    al = s.alignment
    alignment = dut_shim.AlignmentConfig(
        start_s=al.start_s, initial=al.initial, initial_roll_rad=al.initial_roll_deg * DEG,
        initial_pitch_rad=al.initial_pitch_deg * DEG, initial_heading_rad=al.initial_heading_deg * DEG,
        coarse_s=al.coarse_s if al.initial == "coarse" else None, fine_s=al.fine_s, corner_hz=al.corner_hz,
        damping=al.damping, settle_s=al.settle_s, mode=al.mode)
    thermal = dut_shim.config.ThermalConfig()
    if al.thermal is not None:
        th = al.thermal
        thermal = dut_shim.config.ThermalConfig(
            coefficient_mps2_per_degC=_v(th.coefficient_ug_per_degC, UG * th.coefficient_scale),
            reference_degC=tuple(th.reference_degC), lag_s=th.lag_s)
    kalman = dut_shim.config.KalmanConfig()
    if getattr(al, "kalman", None) is not None:
        kalman = dut_shim.config.KalmanConfig(**al.kalman.to_config())
    fk = {}
    if al.max_lost_samples is not None:
        fk["max_lost_samples"] = al.max_lost_samples
    if al.max_invalid_s is not None:
        fk["max_invalid_s"] = al.max_invalid_s
    if al.restart is not None:
        fk["restart"] = al.restart
    faults = dut_shim.FaultConfig(**fk)
    dither = dut_shim.DitherConfig()
    d = s.imu.dither
    if d is not None and d.output == "raw" and any(x > 0 for x in d.amplitude_arcsec):
        dither = dut_shim.DitherConfig(mode="raw", frequency_hz=sum(d.frequency_hz) / 3.0,
                                       amplitude_rad=max(d.amplitude_arcsec) * ARCSEC)
    return dut_shim.ShimConfig(
        latitude_rad=al.latitude_deg * DEG, rate_hz=float(s.imu.rate_hz),
        gyro_weight_rad=al.gyro_weight_arcsec * ARCSEC, accel_weight_mps=al.accel_weight_mps,
        height_m=s.site.height_m, alignment=alignment, faults=faults, dither=dither, thermal=thermal, kalman=kalman)


def faults(scenario, contract, manifest) -> list:
    """The scenario's [[faults]] as frame-stream hooks for the transmitter (empty without faults)."""
    if not scenario.faults:
        return []
    return build_faults(scenario, contract, manifest)


def fault_records(fault_list) -> list[dict]:
    """The injected faults as the manifest's records (empty without faults): fault objects (the
    in-process run), or records already made (a run across processes: the gateway's fault log)."""
    if not fault_list:
        return []
    if all(isinstance(f, dict) for f in fault_list):
        return [dict(f) for f in fault_list]
    return _fault_records(fault_list)


def shim_counters(shim) -> dict:
    return dict(shim.counters)


def tx_stats(tx) -> dict:
    st = tx.stats
    return (st() if callable(st) else st).to_dict()

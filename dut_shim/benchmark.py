"""Per-sample cost of the DUT shim: receive + check + assemble + align (+ publish).

    python -m dut_shim.benchmark [--quick]

Frames of a stationary IMU (100 Hz, 36.37 deg N, tilted and turned) are encoded once; the
shim then processes them in lock-step (``on_frame`` for every frame, ``tick`` once per sample)
through WAIT, COARSE and FINE. The baseline is the wire codec's own check/decode of the *same*
frames, measured in the same run, so the ratio says what the shim adds on top of decoding.
Each figure is the best of several repeats (the least disturbed by other load on the machine).
Target: <= 20 us per IMU sample in the classic layout (>= 50,000 samples/s): half of the 40 us
per sample that the lock-step loop's target of 250x real time leaves at 100 Hz (issue 19; it was
30 us, issue 4); the other half is the emulator's, the transport's, the monitor's and the recorder's.

    python -m dut_shim.benchmark --modes [--quick]

The cost per sample of each alignment mode (``alignment.mode``) at 400 Hz, the whole shim in the
classic layout: the mean, and the mean of the samples at multiples of 0.1 s (the Kalman filter's
update samples, ``kalman.update_s``; a single worst sample measures the machine's scheduler, not
the shim), against the tick budget of one sample period (2500 us at 400 Hz).
"""

from __future__ import annotations

import argparse
import math
import time

import dbc
from dut_shim.alignment import dcm_from_euler
from dut_shim.config import AlignmentConfig, ShimConfig, ThermalConfig
from dut_shim.constants import OMEGA_IE, gravity
from dut_shim.shim import Shim

TARGET_US = 20.0
TARGET_WHY = ("half of the 40 us per sample that 250x real time leaves at 100 Hz (issue 19): the DUT is one of "
              "the two receivers that check every frame and also aligns and publishes; the other half is for "
              "the emulator, the transport, the bench's monitor and the recorder")
RATE_HZ = 100.0
LAT = math.radians(36.37)
GYRO_WEIGHT = 1e-8
ACCEL_WEIGHT = 1e-6
NAMES = ("GyroCountX", "GyroCountY", "GyroCountZ", "AccelCountX", "AccelCountY", "AccelCountZ")


def _frames(contract, n: int) -> list[list]:
    """Encoded frames of n samples of a stationary IMU (counts floor(accumulated / weight))."""
    c = dcm_from_euler(0.01, -0.02, 0.6)
    w_n = (0.0, OMEGA_IE * math.cos(LAT), OMEGA_IE * math.sin(LAT))
    f_n = (0.0, 0.0, gravity(LAT))
    w_b = [sum(c[j][i] * w_n[j] for j in range(3)) for i in range(3)]  # C_b_n.T @ w_n
    f_b = [sum(c[j][i] * f_n[j] for j in range(3)) for i in range(3)]
    enc = contract.encoder()
    out = []
    for k in range(1, n + 1):
        t = k / RATE_HZ
        sig = {"SampleCounter": k % 65536}
        for i in range(3):
            sig[NAMES[i]] = math.floor(w_b[i] * t / GYRO_WEIGHT) % (1 << 32)
            sig[NAMES[3 + i]] = math.floor(f_b[i] * t / ACCEL_WEIGHT) % (1 << 32)
        out.append(enc.encode_stream("imu_sample", sig, timestamp=t))
    return out


def _time_shim(contract, frames, publish_period_ms) -> float:
    cfg = ShimConfig(latitude_rad=LAT, rate_hz=RATE_HZ, gyro_weight_rad=GYRO_WEIGHT, accel_weight_mps=ACCEL_WEIGHT,
                     publish_period_ms=publish_period_ms, alignment=AlignmentConfig(start_s=1.0, coarse_s=5.0, fine_s=60.0))
    shim = Shim(cfg, contract)
    on_frame, tick = shim.on_frame, shim.tick
    t0 = time.perf_counter()
    for k, fs in enumerate(frames, 1):
        t = k / RATE_HZ
        for f in fs:
            on_frame(f, t)
        tick(t)
    dt = time.perf_counter() - t0
    if shim.counters["imu_samples_valid"] < len(frames) - 1:
        raise RuntimeError(f"benchmark run lost samples: {shim.counters}")
    return dt / len(frames) * 1e6


def _time_decode(contract, frames) -> float:
    chk = contract.checker()
    check = chk.check
    t0 = time.perf_counter()
    for fs in frames:
        for f in fs:
            check(f)
    return (time.perf_counter() - t0) / len(frames) * 1e6


def run_benchmark(quick: bool = False) -> list[dict]:
    """Rows {"name", "value", "unit", "baseline", "ratio"}: us per IMU sample vs the codec's decode."""
    n = 1500 if quick else 12000
    repeats = 2 if quick else 5
    rows = []
    for layout in ("classic", "fd"):
        contract = dbc.load(layout)
        frames = _frames(contract, n)
        base = min(_time_decode(contract, frames) for _ in range(repeats))
        full = min(_time_shim(contract, frames, None) for _ in range(repeats))
        align = min(_time_shim(contract, frames, 10000.0) for _ in range(repeats))
        rows.append({"name": f"dut_shim.{layout}.us_per_sample", "value": round(full, 2), "unit": "us",
                     "baseline": round(base, 2), "ratio": round(full / base, 2)})
        rows.append({"name": f"dut_shim.{layout}.us_per_sample_without_publishing", "value": round(align, 2),
                     "unit": "us", "baseline": round(base, 2), "ratio": round(align / base, 2)})
        rows.append({"name": f"dut_shim.{layout}.samples_per_s", "value": round(1e6 / full),
                     "unit": "1/s", "baseline": round(1e6 / base), "ratio": round(base / full, 3)})
    return rows


MODE_RATE_HZ = 400.0
TICK_BUDGET_US = 1e6 / MODE_RATE_HZ


def _mode_frames(contract, n: int, rate_hz: float) -> list[list]:
    """Frames of n samples at rate_hz (and an IMU_STATUS every 10 samples, AccelTemp rising)."""
    c = dcm_from_euler(0.01, -0.02, 0.6)
    w_n = (0.0, OMEGA_IE * math.cos(LAT), OMEGA_IE * math.sin(LAT))
    f_n = (0.0, 0.0, gravity(LAT))
    w_b = [sum(c[j][i] * w_n[j] for j in range(3)) for i in range(3)]
    f_b = [sum(c[j][i] * f_n[j] for j in range(3)) for i in range(3)]
    enc = contract.encoder()
    out = []
    for k in range(1, n + 1):
        t = k / rate_hz
        sig = {"SampleCounter": k % 65536}
        for i in range(3):
            sig[NAMES[i]] = math.floor(w_b[i] * t / GYRO_WEIGHT) % (1 << 32)
            sig[NAMES[3 + i]] = math.floor(f_b[i] * t / ACCEL_WEIGHT) % (1 << 32)
        fs = enc.encode_stream("imu_sample", sig, timestamp=t)
        if k % 10 == 0:
            fs = fs + enc.encode_stream("imu_status", {"TimeTag": round(t * 1000), "GyroTemp": 40.0, "AccelTemp": 20.0 + t,
                                                       "WarmingUp": 1, "GyroBitFail": 0, "AccelBitFail": 0,
                                                       "DitherRaw": 0}, timestamp=t)
        out.append(fs)
    return out


def _time_mode(contract, frames, mode: str, rate_hz: float) -> tuple[float, float]:
    """(mean us per sample, mean us of the samples at multiples of 0.1 s) of the whole shim in one
    alignment mode; the second is the Kalman filter's update sample (kalman.update_s = 0.1 s)."""
    cfg = ShimConfig(latitude_rad=LAT, rate_hz=rate_hz, gyro_weight_rad=GYRO_WEIGHT, accel_weight_mps=ACCEL_WEIGHT,
                     alignment=AlignmentConfig(initial="given", fine_s=60.0, corner_hz=2.0, mode=mode),
                     thermal=ThermalConfig(coefficient_mps2_per_degC=(1e-6, 1e-6, 0.0), lag_s=5.0))
    shim = Shim(cfg, contract)
    on_frame, tick, clock = shim.on_frame, shim.tick, time.perf_counter
    every = max(1, round(0.1 * rate_hz))
    upd, n_upd = 0.0, 0
    t_start = clock()
    for k, fs in enumerate(frames, 1):
        t = k / rate_hz
        t0 = clock()
        for f in fs:
            on_frame(f, t)
        tick(t)
        if k % every == 0:
            upd += clock() - t0
            n_upd += 1
    total = clock() - t_start
    if shim.counters["imu_samples_valid"] < len(frames) - 1:
        raise RuntimeError(f"benchmark run lost samples: {shim.counters}")
    return total / len(frames) * 1e6, upd / max(1, n_upd) * 1e6


def mode_benchmark(quick: bool = False) -> list[dict]:
    """Rows {"name", "value", "unit", "baseline", "ratio"} per mode: mean and worst us per sample at
    400 Hz (classic layout); baseline: the fixed-gain mode's mean, resp. the tick budget (for the
    update samples)."""
    from dut_shim.config import ALIGNMENT_MODES

    n = 2000 if quick else 8000
    repeats = 2 if quick else 3
    contract = dbc.load("classic")
    frames = _mode_frames(contract, n, MODE_RATE_HZ)
    res = {}
    for mode in ALIGNMENT_MODES:
        runs = [_time_mode(contract, frames, mode, MODE_RATE_HZ) for _ in range(repeats)]
        res[mode] = (min(r[0] for r in runs), min(r[1] for r in runs))
    base = res["fixed-gain"][0]
    rows = []
    for mode, (mean, worst) in res.items():
        rows.append({"name": f"dut_shim.mode.{mode}.us_per_sample", "value": round(mean, 2), "unit": "us",
                     "baseline": round(base, 2), "ratio": round(mean / base, 2)})
        rows.append({"name": f"dut_shim.mode.{mode}.update_us_per_sample", "value": round(worst, 2), "unit": "us",
                     "baseline": round(TICK_BUDGET_US, 2), "ratio": round(worst / TICK_BUDGET_US, 3)})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dut_shim.benchmark", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer samples and repeats")
    p.add_argument("--modes", action="store_true", help="the cost per sample of each alignment mode at 400 Hz")
    args = p.parse_args(argv)
    if args.modes:
        rows = mode_benchmark(args.quick)
        w = max(len(r["name"]) for r in rows)
        for r in rows:
            print(f"{r['name']:<{w}}  {r['value']:>10} {r['unit']:<4}  {r['baseline']:>10}  {r['ratio']}")
        worst = max(r["value"] for r in rows if r["name"].endswith("update_us_per_sample"))
        verdict = "within" if worst <= TICK_BUDGET_US else "beyond"
        print(f"costliest sample (the Kalman update sample, mean) {worst} us: {verdict} the tick budget of "
              f"{TICK_BUDGET_US:g} us at {MODE_RATE_HZ:g} Hz")
        return 0
    rows = run_benchmark(args.quick)
    w = max(len(r["name"]) for r in rows)
    print(f"{'name':<{w}}  {'value':>10} {'unit':<4}  {'baseline':>10}  ratio")
    for r in rows:
        print(f"{r['name']:<{w}}  {r['value']:>10} {r['unit']:<4}  {r['baseline']:>10}  {r['ratio']}")
    classic = next(r for r in rows if r["name"] == "dut_shim.classic.us_per_sample")
    verdict = "meets" if classic["value"] <= TARGET_US else "misses"
    print(f"classic layout: {classic['value']} us per IMU sample {verdict} the target of {TARGET_US:g} us "
          f"(baseline = the codec's check/decode of the same frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

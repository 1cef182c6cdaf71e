"""Emulator benchmarks: each figure with a baseline measured in the same run.

    python -m emulator.benchmark [--quick]

Rows (``run_benchmark(quick) -> list[dict]``, keys ``name, value, unit, baseline``
(what the baseline is), ``baseline_value``, ``ratio`` (value / baseline_value), ``target``,
``note``):

- sample generation, samples/s, for an ideal IMU, for a navigation-grade error model
  (warm-up, Gauss-Markov, white noise, scale factor, misalignment, temperature) and for a
  disturbed base (sway, vibration, raw dither). Baseline: numpy's own random generation of the
  arrays the disturbed configuration draws, in the same chunks (18 standard normals and 3 uniforms
  per sample: the part no implementation avoids). Target >= 1,000,000 samples/s.
- transmitter throughput in lock-step on the python-can virtual bus, frames/s, per layout:
  ``frames_for_sample`` + ``send`` (E2E counters and CRCs filled by the dbc codec). Baseline:
  raw cantools ``Message.encode`` of the same signal values (counter and CRC taken from our
  frames) + ``can.Message`` + python-can virtual ``send``. Target >= 20,000 frames/s.

Timing uses the best of a few repeats (``time.perf_counter``), so a loaded machine inflates
neither figure much; both sides of each ratio run back to back in the same process.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from emulator import units
from emulator.config import AccelErrors, Disturbance, Dither, GyroErrors, ImuConfig, TemperatureModel
from emulator.generator import ImuGenerator

GEN_TARGET = 1_000_000.0
TX_TARGET = 20_000.0


def nav_grade_config(rate_hz: float = 400.0) -> ImuConfig:
    """Navigation-grade RLG IMU (physics brief section 4), temperature-tied warm-up."""
    return ImuConfig(
        latitude_rad=36.37 * units.DEG, heading_rad=30 * units.DEG, rate_hz=rate_hz,
        gyro=GyroErrors(bias_rad_per_s=0.003 * units.DEG_PER_H, warmup_rad_per_s=0.01 * units.DEG_PER_H,
                        arw_rad_per_sqrt_s=0.002 * units.DEG_PER_SQRT_H,
                        gm_sigma_rad_per_s=0.001 * units.DEG_PER_H, gm_tau_s=3600.0,
                        scale_factor_ppm=5.0, misalignment_rad=5 * units.ARCSEC),
        accel=AccelErrors(bias_mps2=25 * units.UG, warmup_mps2=30 * units.UG,
                          vrw_mps2_per_sqrt_hz=10 * units.UG_PER_SQRT_HZ, gm_sigma_mps2=5 * units.UG,
                          gm_tau_s=3600.0, scale_factor_ppm=100.0, misalignment_rad=10 * units.ARCSEC),
        temperature=TemperatureModel(enabled=True, gyro_tau_s=300.0, accel_tau_s=300.0),
    )


def disturbed_config(rate_hz: float = 400.0) -> ImuConfig:
    base = nav_grade_config(rate_hz)
    return ImuConfig.from_dict(dict(
        base.to_dict(),
        disturbance=Disturbance(sway_rph_amplitude_rad=(2e-4, 1e-4, 5e-5), sway_rph_frequency_hz=(1.1, 0.7, 0.3),
                                vibration_amplitude_mps2=(0.05, 0.05, 0.2),
                                vibration_frequency_hz=(23.0, 31.0, 47.0)).__dict__,
        dither=Dither(amplitude_rad=(100 * units.ARCSEC,) * 3, output="raw").__dict__,
    ))


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _baseline_draws(n: int, chunk: int) -> None:
    """numpy's own random generation of the arrays the disturbed configuration draws per chunk of m
    samples: white noise (m, 3) and Gauss-Markov (m, 2, 3) standard normals for each triad, the
    dither's (m, 3) uniforms: 18 normals and 3 uniforms per sample, the irreducible part of it."""
    rng = np.random.default_rng(1)
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        for _ in range(2):
            rng.standard_normal((m, 3))
            rng.standard_normal((m, 2, 3))
        rng.random((m, 3))


BASELINE = "numpy's random generation of the same arrays (18 normals + 3 uniforms per sample), same chunks"


def generation_rows(quick: bool) -> list[dict]:
    """Samples/s of three configurations against :func:`_baseline_draws`, all timed in turn in each of
    ``repeats`` rounds (best of the rounds), so a change of load falls on every figure alike."""
    n = 200_000 if quick else 2_000_000
    chunk = 100_000
    repeats = 2 if quick else 5
    configs = (("ideal IMU", ImuConfig(latitude_rad=0.6)),
               ("nav-grade errors (warm-up, GM, ARW/VRW, SF, misalignment, temperature)", nav_grade_config()),
               ("disturbed base (sway, vibration, raw dither) + nav-grade errors", disturbed_config()))

    def run(cfg):
        g = ImuGenerator(cfg, np.random.default_rng(7))
        for _ in g.chunks(n, chunk):
            pass

    def timed(fn) -> tuple[float, float]:  # (wall s, CPU s of this process)
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        return time.perf_counter() - w0, time.process_time() - c0

    inf = float("inf")
    base = [inf, inf]
    best = [[inf, inf] for _ in configs]
    for _ in range(repeats):
        base = [min(a, b) for a, b in zip(base, timed(lambda: _baseline_draws(n, chunk)))]
        for i, (_label, cfg) in enumerate(configs):
            best[i] = [min(a, b) for a, b in zip(best[i], timed(lambda cfg=cfg: run(cfg)))]
    base_rate = n / base[0]
    rows = []
    for (label, _cfg), (wall_s, cpu_s) in zip(configs, best):
        rate = n / wall_s
        rows.append({"name": f"sample generation, {label}, chunks of {chunk}", "value": rate, "unit": "samples/s",
                     "baseline": BASELINE, "baseline_value": base_rate,
                     "ratio": rate / base_rate, "target": f">= {GEN_TARGET:,.0f} samples/s",
                     "note": "PASS" if rate >= GEN_TARGET else "below target",
                     "detail": (f"{n:,} samples, best of {repeats} rounds; per CPU second (time.process_time, "
                                f"what a loaded host's preemption does not count) {n / cpu_s:,.0f} samples/s "
                                f"against the baseline's {n / base[1]:,.0f}")})
    return rows


def transmitter_rows(quick: bool) -> list[dict]:
    import can

    import dbc
    from emulator.transmitter import Transmitter

    n_samples = 2_000 if quick else 20_000
    repeats = 2 if quick else 3
    cfg = nav_grade_config()
    chunk = ImuGenerator(cfg, np.random.default_rng(3)).next_chunk(n_samples)
    rows = []
    for layout in ("classic", "fd"):
        contract = dbc.load(layout)
        channel = f"emulator-benchmark-{os.getpid()}-{layout}"
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            tx = Transmitter(bus, contract, cfg)
            frames_all = [tx.frames_for_sample(chunk, i) for i in range(len(chunk))]
            n_frames = sum(len(f) for f in frames_all)

            def ours():
                t = Transmitter(bus, contract, cfg)
                for i in range(len(chunk)):
                    t.send(t.frames_for_sample(chunk, i))

            # the same frames as cantools signal dicts, E2E fields taken from our frames
            jobs = []
            for frames in frames_all:
                for f in frames:
                    m = contract.db.get_message_by_frame_id(f.arbitration_id)
                    jobs.append((m, m.decode(f.data, decode_choices=False, scaling=False), f.is_fd, f.timestamp))

            def theirs():
                for m, sig, is_fd, ts in jobs:
                    data = m.encode(sig, scaling=False, strict=False)
                    bus.send(can.Message(timestamp=ts, arbitration_id=m.frame_id, is_extended_id=False, data=data,
                                         is_fd=is_fd))

            s_ours = _best(ours, repeats)
            s_theirs = _best(theirs, repeats)
        finally:
            bus.shutdown()
        rate, base = n_frames / s_ours, n_frames / s_theirs
        rows.append({"name": f"transmitter lock-step, {layout} layout, virtual bus", "value": rate, "unit": "frames/s",
                     "baseline": "cantools Message.encode + python-can virtual send, same frames",
                     "baseline_value": base, "ratio": rate / base, "target": f">= {TX_TARGET:,.0f} frames/s",
                     "note": "PASS" if rate >= TX_TARGET else "below target"})
    return rows


def run_benchmark(quick: bool = False) -> list[dict]:
    """All emulator benchmark rows (see the module docstring)."""
    return generation_rows(quick) + transmitter_rows(quick)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m emulator.benchmark", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer samples and repeats")
    args = p.parse_args(argv)
    rows = run_benchmark(args.quick)
    w = max(len(r["name"]) for r in rows)
    print(f"{'benchmark':<{w}}  {'value':>14}  {'baseline':>14}  {'ratio':>6}  target")
    for r in rows:
        print(f"{r['name']:<{w}}  {r['value']:>14,.0f}  {r['baseline_value']:>14,.0f}  {r['ratio']:>6.2f}  "
              f"{r['target']} {r['note']}  [{r['unit']}; baseline: {r['baseline']}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())

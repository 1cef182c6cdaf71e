"""The emulator's case of ``imu-bench perf`` (issues 3 and 19): sample generation and the lock-step transmitter.

Rows from :mod:`emulator.benchmark`, each beside its same-run baseline:

- sample generation, samples/s, for an ideal IMU, a navigation-grade error model and a disturbed
  base (sway, vibration, raw dither): against numpy's own random generation of the arrays the
  disturbed configuration draws (18 normals and 3 uniforms per sample), timed in turn in each
  round; target >= 1,000,000 samples/s (issue 19: with the disturbed base);
- the transmitter in lock-step on python-can's virtual bus, frames/s, per layout: against cantools
  encode + python-can send of the same frames; target >= 20,000 frames/s.
"""

from __future__ import annotations

from bench.perf.rows import row


def emulator_rows(quick: bool) -> list[dict]:
    from emulator import benchmark

    rows = []
    for r in benchmark.run_benchmark(quick):
        met = None
        if not quick and r.get("target"):
            met = r.get("note") == "PASS"
        note = r.get("detail", "")
        rows.append(row("emulator", r["name"], r["value"], r["unit"], r["baseline"], r["baseline_value"],
                         target=r.get("target", ""), met=met, note=note))
    return rows

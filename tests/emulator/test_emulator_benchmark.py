"""The benchmark entry point returns well-formed rows (figures are not asserted: no timed tests)."""

import math

from emulator.benchmark import run_benchmark, transmitter_rows


def test_benchmark_rows_are_well_formed():
    rows = transmitter_rows(quick=True)
    assert [r["unit"] for r in rows] == ["frames/s", "frames/s"]
    for r in rows:
        assert set(r) >= {"name", "value", "unit", "baseline", "baseline_value", "ratio", "target", "note"}
        assert r["value"] > 0 and r["baseline_value"] > 0
        assert math.isclose(r["ratio"], r["value"] / r["baseline_value"])
    assert callable(run_benchmark)

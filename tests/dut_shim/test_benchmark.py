"""The benchmark command reports figures with a same-run baseline (no timing is asserted)."""

from dut_shim.benchmark import TARGET_US, main, run_benchmark


def test_rows_have_value_baseline_and_ratio():
    rows = run_benchmark(quick=True)
    names = {r["name"] for r in rows}
    assert {"dut_shim.classic.us_per_sample", "dut_shim.fd.us_per_sample"} <= names
    for r in rows:
        assert set(r) == {"name", "value", "unit", "baseline", "ratio"}
        assert r["value"] > 0 and r["baseline"] > 0
        if r["unit"] == "us":
            assert abs(r["ratio"] - r["value"] / r["baseline"]) < 0.02 * r["ratio"] + 0.01


def test_command_prints_the_classic_verdict(capsys):
    assert main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "dut_shim.classic.us_per_sample" in out and f"target of {TARGET_US:g} us" in out

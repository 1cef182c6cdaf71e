"""The DUT's alignment modes across processes on a real kernel CAN stack (issue 16).

The paper-thermal scenario (the paper's 30 ug warm-up following the reported block temperature)
is run by ``imu-bench run -i socketcan -c vcan0`` (emulator, DUT shim and the bench's recorder as
separate processes, where the provider's channels live) with ``alignment.mode`` = ``thermal``
and = ``kalman``, shortened with ``--duration``. For each:

- the DUT process got the mode and its configuration: the ``dut-config.json`` it was started
  with holds the mode and the thermal model or Kalman design the bench derives from the scenario,
  and every INS_STATE frame in the recording says the mode (``AlignMode``);
- the verdict is pass, and on a run that kept up the estimate is the in-process run's (same
  scenario and seed), to one LSB of the wire: the child aligned with the same algorithm and the
  same configuration.

Pacing as in test_tier_scenarios.py: a host probe first (short paced runs at rising speeds, the
runs go at half the highest speed kept, never below 1x); a run the verdict calls inconclusive
because the host could not keep real time (or the kernel dropped frames) is a skip with the reason.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

import dbc
from bench.pytest_plugin import wrap_pi
from socketcan_helpers import PROBE_EXTRA, host_figures, kept_up, read_json

pytestmark = pytest.mark.socketcan

SHIPPED = Path(__file__).resolve().parents[2] / "bench" / "scenario" / "shipped" / "paper-thermal.toml"
MODE_LINE = 'mode = "fixed-gain"'
DURATION_S = 8.0  # IMU time per run: 6 x the loop's settling time (settle_s = 1.2 s), 80 Kalman updates: converged
LSB_RAD = 1e-8  # INS attitude resolution on the wire (DBC scale of Roll/Pitch/Heading)
ANGLES = ("roll_rad", "pitch_rad", "heading_rad")
JUDGED = (0, 1, 3)  # pass, fail, inconclusive: exit statuses of a judged run
# The thermal mode subtracts the model's bias at the temperature last reported when a sample is
# *used*. A sample that arrives while the DUT's input stream is not VALID is held and used at a
# later tick, by when the next IMU_STATUS may have arrived: the 0.05 degC steps of the
# compensation then fall on other samples and the averaged heading moves (fixed-gain and
# kalman do not use the temperature). Over SocketCAN at 1x with the host keeping up the DUT held 6 of
# 800 samples, as in process, and the estimates were equal to the bit; a run of the same scenario
# over udp_multicast at 0.5x held 794 and its heading moved by 20 urad (roll and pitch equal).
# So the thermal heading is compared to a bound that still tells the thermal model apart from
# none: uncompensated, the warm-up costs 1.7 mrad of heading at 8 s (paper-thermal, fixed-gain),
# which the oracle's tolerance at 8 s (3.8 mrad) alone would not catch.
THERMAL_HEADING_RAD = 1e-4
HOST_REASONS = ("host could not keep real time", "recording incomplete: the kernel dropped")


def _scenario(mode: str, where: Path) -> Path:
    """paper-thermal with alignment.mode = mode (the shipped file, its one mode line changed)."""
    text = SHIPPED.read_text()
    lines = [ln for ln in text.splitlines() if ln.split("#")[0].strip() == MODE_LINE]
    assert len(lines) == 1, f"{SHIPPED.name}: expected one line {MODE_LINE!r}"
    path = where / f"paper-thermal-{mode}.toml"
    path.write_text(text.replace(lines[0], f'mode = "{mode}"'))
    return path


def _run_args(scenario: Path, out: Path, *, channel: str | None = None, speed: float = 1.0) -> list[str]:
    args = [sys.executable, "-m", "bench.cli.main", "run", str(scenario), "--duration", repr(DURATION_S),
            "--out", str(out / "run"), "--json", str(out / "result.json"), "--quiet", "--no-plot"]
    if channel is not None:  # in real-time mode, as the probe was (socketcan_helpers.PROBE_EXTRA)
        args += ["-i", "socketcan", "-c", channel, "--speed", repr(speed), *PROBE_EXTRA]
    return args


@pytest.fixture(scope="module")
def probe(probes):
    # the tier's classic probe (tests/socketcan/conftest.py): paper-thermal is the paper's case with a
    # DUT mode, the same processes and frames per sample; each run's own facts (kept_up) still decide
    return probes("classic")


@pytest.mark.parametrize("mode", ["thermal", "kalman"])
def test_mode_reaches_the_dut_process_and_the_run_passes(mode, socketcan_session, probe, tmp_path):
    from bench.run import wiring
    from bench.scenario import load_scenario
    from dut_shim.config import ALIGNMENT_MODES

    scenario = _scenario(mode, tmp_path)
    ref_dir, sc_dir = tmp_path / "inprocess", tmp_path / "socketcan"
    ref_dir.mkdir()
    sc_dir.mkdir()
    ch = socketcan_session.channels[0]
    run = socketcan_session.run(_run_args(scenario, sc_dir, channel=ch, speed=probe.speed),
                                timeout_s=1.5 * DURATION_S / probe.speed + 120.0)
    assert run.returncode in JUDGED, run.stdout + run.stderr
    res = read_json(sc_dir / "result.json")
    figures = f"{probe.line()}; run: {host_figures(res)}"

    # (a) the DUT process was started with the mode and its configuration ...
    expected = wiring.shim_config(load_scenario(str(scenario))).to_dict()
    child = json.loads((sc_dir / "run" / "dut-config.json").read_text())
    assert child["alignment"]["mode"] == mode
    section = "thermal" if mode == "thermal" else "kalman"
    assert child[section] == json.loads(json.dumps(expected[section])), (child[section], expected[section])
    if mode == "thermal":  # the exact model of the IMU's warm-up: a coefficient to work with
        assert any(c != 0.0 for c in child["thermal"]["coefficient_mps2_per_degC"]), child["thermal"]
    # ... and says so on the wire: every INS_STATE frame of the recording carries the mode
    ins_state = dbc.load("classic").db.get_message_by_name("INS_STATE")
    modes = [ins_state.decode(m.data, decode_choices=False)["AlignMode"]
             for m in can.LogReader(res["artifacts"]["log"]) if m.arbitration_id == ins_state.frame_id]
    assert modes, f"no INS_STATE frame in the recording; {figures}"
    assert set(modes) == {ALIGNMENT_MODES.index(mode)}, f"AlignMode {sorted(set(modes))} for {mode!r}"
    got = f"the DUT process ran {mode!r} (AlignMode {ALIGNMENT_MODES.index(mode)} in all {len(modes)} INS_STATE frames)"

    # (b) the verdict
    if res["verdict"] == "inconclusive":
        host = [r for r in res["reasons"] if r.startswith(HOST_REASONS)]
        assert host, f"{mode}: inconclusive for a reason that is not the host's: {res['reasons']}; {figures}"
        pytest.skip(f"{got}; the verdict is inconclusive, the host could not keep up at {probe.speed:g}x: "
                    f"{'; '.join(host)}; {figures}")
    assert res["verdict"] == "pass", f"{mode}: {res['reasons']}; {figures}"
    ok, why = kept_up(res, probe.speed)
    if not ok:  # a DUT whose ticks ran late holds or regroups samples: its estimate need not be the in-process one
        pytest.skip(f"{got} and passed, but the run did not keep up at {probe.speed:g}x ({why}), so the estimate "
                    f"is not compared with the in-process run; {figures}")
    # the in-process run of the same scenario and seed (run now: not beside the paced run)
    ref = subprocess.run(_run_args(scenario, ref_dir), capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stdout + ref.stderr
    ref_res = read_json(ref_dir / "result.json")
    assert ref_res["verdict"] == "pass", ref_res["reasons"]
    f = res["frames"]
    assert (f["imu_samples_lost"], f["crc_errors"], f["counter_errors"]) == (0, 0, 0), f
    assert f["imu_samples_valid"] == ref_res["frames"]["imu_samples_valid"]
    for axis in ANGLES:
        d = wrap_pi(res["estimate"][axis] - ref_res["estimate"][axis])
        # the same samples in the same order through the same algorithm and configuration: the same
        # estimate, to one LSB of the wire; the thermal mode's heading to THERMAL_HEADING_RAD (see there)
        bound = THERMAL_HEADING_RAD if (mode, axis) == ("thermal", "heading_rad") else LSB_RAD
        assert abs(d) <= bound, f"{mode} {axis}: SocketCAN {res['estimate'][axis]!r} vs in-process " \
                                f"{ref_res['estimate'][axis]!r} (bound {bound:g} rad)"
